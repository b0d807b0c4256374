"""Prep on the real KITTI odometry snippets (gray, 1226x370 and 1241x376): frames, K, flow, poses."""

import cv2
import numpy as np
import pytest

from savo.errors import ShardError
from savo.prep import PrepConfig, prep, verify

from prep_helpers import read_shard

SIZE = (96, 32)


@pytest.fixture(scope="module")
def real_out(odometry_snippet, tmp_path_factory):
    out = tmp_path_factory.mktemp("real")
    summary = prep(PrepConfig(data_root=odometry_snippet, layout="odometry", out=out, split="test", size=SIZE,
                              workers=2, shard_frames=12), progress=False)
    return out, summary


def test_frames_k_flow_and_poses_match_an_independent_computation(real_out, odometry_snippet):
    out, summary = real_out
    assert summary.counts["frames"] == summary.counts["kept"] == 42
    # hand-computed K: s1 fx=707.0912 cx=601.8873 fy=707.0912 cy=183.1104 at 1226x370;
    # s2 fx=718.856 cx=607.1928 cy=185.2157 at 1241x376; the principal point by the
    # pixel-centre rule c' = (c + 0.5) s - 0.5
    def k(f, cx, cy, w, h):
        sx, sy = 96 / w, 32 / h
        return np.array([[f * sx, 0, (cx + 0.5) * sx - 0.5], [0, f * sy, (cy + 0.5) * sy - 0.5], [0, 0, 1]])

    expected_K = {"s1": k(707.0912, 601.8873, 183.1104, 1226, 370), "s2": k(718.856, 607.1928, 185.2157, 1241, 376)}
    shards = sorted((out / "shards" / "test").glob("*.h5"))
    # 21 frames a run in two near-equal parts of at most 12: frames 0-9 and 10-20 (10.5 rounds to even)
    assert [p.name for p in shards] == ["s1_image_0_000000.h5", "s1_image_0_000010.h5",
                                        "s2_image_0_000000.h5", "s2_image_0_000010.h5"]
    for path in shards:
        sh = read_shard(path)
        seq = sh["attrs"]["sequence"]
        np.testing.assert_allclose(sh["K"], expected_K[seq], rtol=1e-6)
        assert list(sh["attrs"]["orig_size"]) == ([1226, 370] if seq == "s1" else [1241, 376])
        assert list(sh["attrs"]["size"]) == list(SIZE)
        idx = sh["frame_index"]
        assert sh["rgb"].shape == (len(idx), 32, 96, 3) and sh["flow"].shape == (len(idx) - 1, 32, 96, 2)
        for k, i in enumerate(idx[:3]):
            src = cv2.imread(str(odometry_snippet / "sequences" / seq / "image_0" / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
            small = cv2.resize(src, SIZE, interpolation=cv2.INTER_AREA)
            np.testing.assert_array_equal(sh["rgb"][k], np.dstack([small] * 3))
        for k in range(2):
            fresh = cv2.calcOpticalFlowFarneback(sh["rgb"][k, ..., 0], sh["rgb"][k + 1, ..., 0], None,
                                                 0.5, 3, 15, 3, 5, 1.2, 0)
            np.testing.assert_allclose(sh["flow"][k].astype(np.float32), fresh, atol=2e-3 + 1e-3 * np.abs(fresh).max())
        gt = np.loadtxt(odometry_snippet / "poses" / f"{seq}.txt").reshape(-1, 3, 4)
        np.testing.assert_allclose(sh["poses"][:, :3], gt[idx])
        assert np.isnan(sh["timestamps"]).all()      # the snippets have no times.txt


def test_verify_passes_then_catches_a_corrupted_shard(real_out, tmp_path):
    import shutil

    out, _ = real_out
    assert verify(out).shards == 4
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    victim = copy / "shards" / "test" / "s2_image_0_000000.h5"
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    with pytest.raises(ShardError, match="s2_image_0_000000.h5.*checksum"):
        verify(copy)


def test_gray_frames_resized_on_one_channel_give_the_same_bytes(odometry_snippet):
    """load_frame resizes a gray source before replicating it: identical to resizing the RGB copy."""
    from savo.kitti import decode_image, read_image
    from savo.prep.frames import load_frame, resize_frame, to_gray

    path = odometry_snippet / "sequences" / "s2" / "image_0" / "000007.png"
    assert decode_image(path).ndim == 2  # the source is gray
    for size in ((416, 128), (128, 64), (333, 101)):
        rgb, gray = load_frame(path, size)
        want = resize_frame(read_image(path), size)
        assert rgb.shape == (size[1], size[0], 3) and rgb.dtype == np.uint8
        np.testing.assert_array_equal(rgb, want)
        np.testing.assert_array_equal(gray, to_gray(want))
