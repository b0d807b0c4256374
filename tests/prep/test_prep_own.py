"""savo prep on your own footage (layouts frames and video): the real KITTI frames of tests/data as a folder
of frames and as videos, against the shards of the same frames prepped from the KITTI tree."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from savo.cli import main
from savo.errors import ShardError
from savo.intrinsics import scale_intrinsics
from savo.prep import PrepConfig, prep, verify
from savo.synth import synthesize

from footage import S1_K, S1_SIZE, SNIPPET, frames_folder, write_k_txt, write_video, write_yaml
from prep_helpers import read_shard

SIZE = (208, 64)


def _prep(root, out, layout, **kw):
    base = dict(data_root=root, layout=layout, out=out, size=SIZE, workers=1, split="test")
    base.update(kw)
    return prep(PrepConfig(**base), progress=False)


def _only_shard(out):
    (path,) = sorted((out / "shards").rglob("*.h5"))
    return read_shard(path)


@pytest.fixture(scope="module")
def kitti_shard(tmp_path_factory):
    """Sequence s1 prepped from the KITTI odometry tree: what every own-footage path is held against."""
    out = tmp_path_factory.mktemp("odo")
    prep(PrepConfig(data_root=SNIPPET, layout="odometry", seqs=("s1",), out=out, size=SIZE, workers=1,
                    split="test"), progress=False)
    return read_shard(out / "shards" / "test" / "s1_image_0_000000.h5")


@pytest.fixture(scope="module")
def lossless(tmp_path_factory):
    """s1 as a lossless FFV1 video at 10 fps: its frames decode to the PNGs' bytes."""
    return write_video(tmp_path_factory.mktemp("video") / "drive.avi", fourcc="FFV1")


@pytest.fixture(scope="module")
def phone_like(tmp_path_factory):
    """s1 as an MPEG-4 .mp4 at 10 fps (lossy, as a phone's video)."""
    return write_video(tmp_path_factory.mktemp("video") / "drive.mp4", fourcc="mp4v")


def test_frames_folder_gives_the_kitti_shard(tmp_path, kitti_shard):
    """Frames named f1.png … f21.png: natural order (f2 before f10), K from a 3x3 text file."""
    folder = frames_folder(tmp_path / "my_frames", names=[f"f{i + 1}.png" for i in range(21)])
    _prep(folder, tmp_path / "o", "frames", intrinsics=write_k_txt(tmp_path / "K.txt"))
    sh = _only_shard(tmp_path / "o")
    for key in ("rgb", "flow", "K", "frame_index"):
        np.testing.assert_array_equal(sh[key], kitti_shard[key], err_msg=key)
    assert np.isnan(sh["timestamps"]).all() and "poses" not in sh
    assert sh["attrs"]["sequence"] == "my_frames" and sh["attrs"]["camera"] == "cam"


def test_lossless_video_gives_the_kitti_shard(tmp_path, lossless, kitti_shard):
    _prep(lossless, tmp_path / "o", "video", intrinsics=write_yaml(tmp_path / "calib.yaml", size=S1_SIZE))
    sh = _only_shard(tmp_path / "o")
    for key in ("rgb", "flow", "K", "frame_index"):
        np.testing.assert_array_equal(sh[key], kitti_shard[key], err_msg=key)
    np.testing.assert_allclose(sh["timestamps"], np.arange(21) / 10.0)
    assert sh["attrs"]["source"] == "drive.avi" and sh["attrs"]["sequence"] == "drive"


def test_lossy_video_is_close_to_the_kitti_shard(tmp_path, phone_like, kitti_shard):
    _prep(phone_like, tmp_path / "o", "video", intrinsics=write_k_txt(tmp_path / "K.txt"))
    sh = _only_shard(tmp_path / "o")
    np.testing.assert_array_equal(sh["frame_index"], kitti_shard["frame_index"])
    np.testing.assert_array_equal(sh["K"], kitti_shard["K"])
    diff = np.abs(sh["rgb"].astype(float) - kitti_shard["rgb"]).mean()
    epe = np.median(np.hypot(*(sh["flow"].astype(float) - kitti_shard["flow"]).reshape(-1, 2).T))
    print(f"mp4v at 10 fps: mean |rgb difference| {diff:.2f} grey levels, median flow difference {epe:.3f} px")
    assert diff < 3.0 and epe < 0.2


def test_a_video_split_into_tasks_seeks_to_the_right_frames(tmp_path, phone_like):
    """Tasks after the first seek into the video: their frames are those of one pass from the start."""
    intr = write_k_txt(tmp_path / "K.txt")
    _prep(phone_like, tmp_path / "one", "video", intrinsics=intr)
    s = _prep(phone_like, tmp_path / "three", "video", intrinsics=intr, shard_frames=8)
    assert s.shards == 3
    whole = _only_shard(tmp_path / "one")
    parts = [read_shard(p) for p in sorted((tmp_path / "three" / "shards" / "test").glob("*.h5"))]
    np.testing.assert_array_equal(np.concatenate([p["frame_index"] for p in parts]), np.arange(21))
    np.testing.assert_array_equal(np.concatenate([p["rgb"] for p in parts]), whole["rgb"])


@pytest.mark.parametrize("how, stride", [({"fps_stride": 3}, 3), ({"target_fps": 5.0}, 2)])
def test_stride_keeps_every_nth_frame(tmp_path, lossless, kitti_shard, how, stride):
    _prep(lossless, tmp_path / "o", "video", intrinsics=write_k_txt(tmp_path / "K.txt"), **how)
    sh = _only_shard(tmp_path / "o")
    np.testing.assert_array_equal(sh["frame_index"], np.arange(0, 21, stride))
    np.testing.assert_array_equal(sh["rgb"], kitti_shard["rgb"][::stride])
    np.testing.assert_allclose(sh["timestamps"], np.arange(0, 21, stride) / 10.0)
    (source,) = json.loads((tmp_path / "o" / "manifest.json").read_text())["config"]["footage"]["sources"]
    assert source == {"sequence": "drive", "path": "drive.avi", "frames": 21, "fps": 10.0, "stride": stride,
                      "kept": len(range(0, 21, stride)), "size": list(S1_SIZE)}


def test_30_fps_drive_at_stride_3_selects_the_10_fps_frames(tmp_path):
    """savo synth renders the same drive at 10 and 30 fps (frame 3k at 30 fps = frame k at 10 fps); prepping
    the 30 fps frames with --fps-stride 3 keeps, drops and stores exactly what the 10 fps frames give."""
    for fps, frames in ((10, 10), (30, 28)):
        synthesize(tmp_path / f"s{fps}", "odometry", frames=frames, size=(160, 48), seed=5, fps=fps, progress=False)
    seq = "sequences/00"
    kw = dict(size=(80, 24), split="train", val_fraction=0.0, window=3, min_flow=2.75)  # about the median flow
    a = _prep(tmp_path / "s10" / seq / "image_2", tmp_path / "a", "frames",
              intrinsics=tmp_path / "s10" / seq / "calib.txt", **kw)
    b = _prep(tmp_path / "s30" / seq / "image_2", tmp_path / "b", "frames",
              intrinsics=tmp_path / "s30" / seq / "calib.txt", fps_stride=3, **kw)
    print(a.counts, b.counts)
    assert a.counts == {**b.counts, "frames": b.counts["frames"]} and a.counts["frames"] == 10
    assert a.counts["static"] + a.counts["short_run"] > 0 and a.counts["kept"] > 0, "some frames should go"
    sa, sb = (sorted((o / "shards" / "train").glob("*.h5")) for o in (tmp_path / "a", tmp_path / "b"))
    assert len(sa) == len(sb) > 0
    for pa, pb in zip(sa, sb):
        ra, rb = read_shard(pa), read_shard(pb)
        np.testing.assert_array_equal(rb["frame_index"], 3 * ra["frame_index"])
        for key in ("rgb", "flow", "K"):
            np.testing.assert_array_equal(rb[key], ra[key], err_msg=key)


def test_distortion_is_removed_before_resizing(tmp_path, lossless):
    """Against cv2.undistort (float maps) of each frame, then the same area resize; K is the new camera's."""
    dist = [-0.25, 0.08, 0.001, -0.0015, 0.0]
    _prep(lossless, tmp_path / "o", "video", intrinsics=write_yaml(tmp_path / "c.yaml", dist=dist, size=S1_SIZE))
    sh = _only_shard(tmp_path / "o")
    K_new, _ = cv2.getOptimalNewCameraMatrix(S1_K, np.array(dist), S1_SIZE, 0.0)
    np.testing.assert_allclose(sh["K"], scale_intrinsics(K_new, SIZE[0] / S1_SIZE[0], SIZE[1] / S1_SIZE[1]),
                               rtol=1e-6)
    for i in (0, 10, 20):
        gray = cv2.imread(str(SNIPPET / "sequences" / "s1" / "image_0" / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
        want = cv2.resize(cv2.undistort(gray, S1_K, np.array(dist), None, K_new), SIZE, interpolation=cv2.INTER_AREA)
        got = sh["rgb"][i, :, :, 0].astype(float)
        assert np.abs(got - want).mean() < 0.5
        assert np.abs(got - cv2.resize(gray, SIZE, interpolation=cv2.INTER_AREA)).mean() > 5  # it did change
    record = json.loads((tmp_path / "o" / "manifest.json").read_text())["config"]["footage"]["camera"][0]
    assert record["distortion"] == dist and np.allclose(record["K_undistorted"], K_new, atol=1e-5)
    # savo predict --intrinsics undistorts as prep did: the network sees the training frames' pixels
    from savo.commands.predict import Undistorter
    from savo.prep.frames import resize_frame

    undistort = Undistorter(tmp_path / "c.yaml")
    for i in (0, 20):
        rgb = cv2.cvtColor(cv2.imread(str(SNIPPET / "sequences" / "s1" / "image_0" / f"{i:06d}.png")),
                           cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(resize_frame(undistort(rgb, "frame"), SIZE), sh["rgb"][i])


def test_a_calibration_at_another_resolution_is_scaled(tmp_path, lossless, kitti_shard):
    """K of a 2452x740 calibration (the same camera at twice the size, by the pixel-centre rule) fits 1226x370."""
    K2 = scale_intrinsics(S1_K, 2.0, 2.0)
    _prep(lossless, tmp_path / "o", "video", intrinsics=write_yaml(tmp_path / "c.yaml", K=K2, size=(2452, 740)))
    np.testing.assert_allclose(_only_shard(tmp_path / "o")["K"], kitti_shard["K"], rtol=1e-6)


def test_one_sequence_gives_its_last_frames_to_validation(tmp_path):
    folder = frames_folder(tmp_path / "drive")
    s = _prep(folder, tmp_path / "o", "frames", intrinsics=write_k_txt(tmp_path / "K.txt"), split="train",
              val_fraction=0.25, window=3, min_flow=0.0)
    assert s.counts["kept"] == 21
    train = read_shard(tmp_path / "o" / "shards" / "train" / "drive_cam_000000.h5")
    val = read_shard(tmp_path / "o" / "shards" / "val" / "drive_cam_000016.h5")
    np.testing.assert_array_equal(train["frame_index"], np.arange(16))
    np.testing.assert_array_equal(val["frame_index"], np.arange(16, 21))


def test_folder_of_sequences_and_a_guessed_camera(tmp_path):
    """Two sequences of different sizes (KITTI's s1, s2): K from a 80° horizontal field of view, by hand."""
    root = tmp_path / "trip"
    for name in ("s1", "s2"):
        frames_folder(root / f"part_{name}", source=SNIPPET / "sequences" / name / "image_0")
    s = _prep(root, tmp_path / "o", "frames", guess_intrinsics=80.0, split="train", val_fraction=0.5, window=3)
    assert s.drives == {"train": 1, "val": 1}
    for path in (tmp_path / "o" / "shards").rglob("*.h5"):
        sh = read_shard(path)
        w, h = (int(v) for v in sh["attrs"]["orig_size"])
        f = (w / 2) / np.tan(np.radians(40))
        K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
        np.testing.assert_allclose(sh["K"], scale_intrinsics(K, SIZE[0] / w, SIZE[1] / h), rtol=1e-6)
    manifest = json.loads((tmp_path / "o" / "manifest.json").read_text())
    cameras = manifest["config"]["footage"]["camera"]
    assert [c["size"] for c in cameras] == [[1226, 370], [1241, 376]]
    assert all(c["source"] == "guessed from a 80° horizontal field of view" for c in cameras)


def test_resume_verify_and_a_changed_calibration(tmp_path, lossless):
    k_txt = write_k_txt(tmp_path / "K.txt")
    _prep(lossless, tmp_path / "o", "video", intrinsics=k_txt, shard_frames=8)
    again = _prep(lossless, tmp_path / "o", "video", intrinsics=k_txt, shard_frames=8)
    assert again.shards_reused == 3 and again.frames_processed == 0
    assert verify(tmp_path / "o").frames == 21
    write_k_txt(k_txt, S1_K * [[1.01], [1.01], [1]])
    with pytest.raises(ShardError, match="changed: footage"):
        _prep(lossless, tmp_path / "o", "video", intrinsics=k_txt, shard_frames=8)


def test_cli_prep_of_a_video_with_the_default_out(tmp_path, lossless, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    main(["prep", "--data-root", str(lossless), "--layout", "video", "--intrinsics", str(write_k_txt(tmp_path / "K.txt")),
          "--fps-stride", "2", "--split", "test", "--size", "208x64", "--workers", "1"])
    out = capsys.readouterr().out
    assert out.startswith(f"video {lossless} (--layout video), writing cache/drive (the default --out).")
    assert "11 seen, 11 kept" in out
    assert (tmp_path / "cache" / "drive" / "shards" / "test" / "drive_cam_000000.h5").is_file()
