"""ShardWriter: what goes in comes out (across block boundaries), and a frame of the wrong size is refused."""

import h5py
import numpy as np
import pytest

from savo.prep.shards import ShardWriter, write_shard


def _frames(n, h=6, w=10, seed=0):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (n, h, w, 3), dtype=np.uint8)
    flow = (rng.normal(0, 30, (n - 1, h, w, 2))).astype(np.float32)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = np.arange(n) * 0.9
    return rgb, flow, poses


def test_frames_and_flows_round_trip_across_blocks(tmp_path):
    n = 2 * ShardWriter.BLOCK + 5  # two full blocks and a partial one
    rgb, flow, poses = _frames(n)
    K = np.array([[7.0, 0, 4.5], [0, 6.0, 2.5], [0, 0, 1]])
    rec = write_shard(tmp_path / "s.h5", rgb, flow, K, np.arange(n) + 100, np.arange(n) * 0.1, {"split": "test"},
                      poses)
    assert rec["frames"] == n
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert f["rgb"].dtype == np.uint8 and f["flow"].dtype == np.float16
        np.testing.assert_array_equal(f["rgb"][:], rgb)
        np.testing.assert_array_equal(f["flow"][:].view(np.uint16), flow.astype(np.float16).view(np.uint16))
        np.testing.assert_array_equal(f["frame_index"][:], np.arange(n) + 100)
        np.testing.assert_allclose(f["timestamps"][:], np.arange(n) * 0.1)
        np.testing.assert_allclose(f["poses"][:], poses)
        np.testing.assert_allclose(f["K"][:], K.astype(np.float32))


def test_a_frame_of_another_size_is_refused_and_nothing_is_left(tmp_path):
    rgb, flow, _ = _frames(3)
    with pytest.raises(ValueError, match="do not match"):
        with ShardWriter(tmp_path / "s.h5", (10, 6), np.eye(3), {}, False) as w:
            w.append(rgb[0], None, 0, 0.0, None)
            w.append(rgb[1][:, :9], flow[0][:, :9], 1, 0.1, None)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="do not match"):
        with ShardWriter(tmp_path / "s.h5", (10, 6), np.eye(3), {}, False) as w:
            w.append(rgb[0][..., 0], None, 0, 0.0, None)  # a gray frame where RGB belongs
    assert list(tmp_path.iterdir()) == []


def _awkward_floats(shape, seed=1):
    """float32 values across the half range and past it, with signed zeros, subnormals, ties, NaN and inf."""
    rng = np.random.default_rng(seed)
    scale = rng.choice([1e-8, 1e-6, 1e-3, 1.0, 40.0, 3e4, 1e5], shape)
    x = (rng.standard_normal(shape) * scale).astype(np.float32)
    special = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 65504.0, 65519.0, 65520.0, 2.0 ** -24, 2.0 ** -25,
                        1.0 + 2.0 ** -11, 1.0 + 3 * 2.0 ** -11], np.float32)  # the last two: ties to even
    x.reshape(-1)[:special.size] = special
    return x


def test_every_opencv_half_conversion_this_build_runs_matches_numpy_bit_for_bit():
    import cv2

    from savo.prep.shards import half_candidates

    src = _awkward_floats((128, 416, 2))
    with np.errstate(over="ignore"):
        want = src.astype(np.float16).view(np.uint16)
    ran = []
    for name, convert in half_candidates().items():
        block = np.zeros((3,) + src.shape, np.float16)
        try:
            convert(src, block[1])  # into a slot of a block, as the writer does
        except cv2.error:
            continue
        ran.append(name)
        np.testing.assert_array_equal(block[1].view(np.uint16), want, err_msg=name)
        assert not block[0].any() and not block[2].any(), name
    assert ran, "no OpenCV half conversion ran (OpenCV 4 has convertFp16, OpenCV 5 CV_16F arithmetic)"


def test_to_float16_matches_numpy_and_refuses_another_shape():
    from savo.prep.shards import to_float16

    for shape in [(7, 9), (7, 9, 2), (2, 3, 4, 2)]:  # gray, flow, and a stack numpy converts itself
        src = _awkward_floats(shape, seed=len(shape))
        dst = np.empty(shape, np.float16)
        with np.errstate(over="ignore"):
            to_float16(src, dst)
            np.testing.assert_array_equal(dst.view(np.uint16), src.astype(np.float16).view(np.uint16))
    with pytest.raises(ValueError, match="cannot convert"):
        to_float16(np.zeros((4, 5, 2), np.float32), np.empty((5, 4, 2), np.float16))
