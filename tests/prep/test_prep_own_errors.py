"""Bad own footage and bad camera options: one sentence naming the file and the fix, exit 2, nothing half-written."""

from __future__ import annotations

import pytest

from savo.cli import main
from savo.errors import ConfigError, DataError
from savo.prep import PrepConfig, prep

from footage import S1_K, S1_SIZE, frames_folder, write_k_txt, write_video, write_yaml

SIZE = (104, 32)


def _cfg(root, out, layout="video", **kw):
    base = dict(data_root=root, layout=layout, out=out, size=SIZE, workers=1, split="test")
    base.update(kw)
    return PrepConfig(**base)


def _cli_error(capsys, args) -> str:
    with pytest.raises(SystemExit) as info:
        main(["prep", "--workers", "1", "--size", "104x32", *map(str, args)])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("savo: error: ") and err.count("\n") == 1, err
    return err


def _leftovers(out):
    """Files under ``out`` that are not a finished shard or the manifest (temporary or half-written)."""
    return [p for p in out.rglob("*") if p.is_file() and not (p.suffix == ".h5" and not p.name.startswith("."))
            and p.name != "manifest.json"]


def test_no_intrinsics_says_why_and_how(tmp_path, capsys):
    video = write_video(tmp_path / "drive.mp4")
    err = _cli_error(capsys, ["--data-root", video, "--layout", "video", "--out", tmp_path / "o"])
    assert err == ("savo: error: --layout video needs the camera's intrinsics, since savo learns depth and motion by "
                   "warping frames through them and a wrong K bends both; calibrate the camera once with OpenCV's "
                   "chessboard calibration (docs/own-data.md) and pass --intrinsics calib.yaml, or give --fx --fy "
                   "--cx --cy in pixels, or accept the error of a stated horizontal field of view with "
                   "--guess-intrinsics DEGREES.\n")
    assert not (tmp_path / "o").exists()


def test_a_video_opencv_cannot_open(tmp_path, capsys):
    bad = tmp_path / "broken.mp4"
    bad.write_text("not a video")
    err = _cli_error(capsys, ["--data-root", bad, "--layout", "video", "--guess-intrinsics", "70",
                              "--out", tmp_path / "o"])
    assert f"{bad}: cannot be opened as a video by OpenCV" in err and "ffmpeg -i broken.mp4" in err
    assert not (tmp_path / "o").exists()


def test_a_video_cut_short_names_the_frame_and_keeps_finished_shards(tmp_path):
    """An .avi whose end is lost still opens (its header declares 21 frames); reading stops early."""
    whole = write_video(tmp_path / "whole.avi", fourcc="MJPG").read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(whole[:int(len(whole) * 0.6)])
    with pytest.raises(DataError, match=r"cut\.avi: frame 1[0-4] cannot be decoded although the video declares 21 "
                                        r"frames .*--skip-bad-frames"):
        prep(_cfg(cut, tmp_path / "a", guess_intrinsics=70.0, shard_frames=7), progress=False)
    finished = sorted(p.name for p in (tmp_path / "a" / "shards" / "test").glob("*.h5"))
    assert finished == ["cut_cam_000000.h5"] and not _leftovers(tmp_path / "a")
    s = prep(_cfg(cut, tmp_path / "b", guess_intrinsics=70.0, skip_bad_frames=True), progress=False)
    assert s.counts["frames"] == 21 and s.counts["kept"] + s.counts["bad_frame"] == 21 and s.counts["bad_frame"] > 5


def test_a_corrupt_frame_in_the_middle_of_a_folder(tmp_path):
    folder = frames_folder(tmp_path / "frames")
    bad = folder / "000010.png"
    bad.write_bytes(bad.read_bytes()[:300])
    with pytest.raises(DataError, match="000010.png: PNG is truncated"):
        prep(_cfg(folder, tmp_path / "a", layout="frames", intrinsics=write_k_txt(tmp_path / "K.txt")),
             progress=False)
    assert not list((tmp_path / "a" / "shards").rglob("*.h5")) and not _leftovers(tmp_path / "a")
    s = prep(_cfg(folder, tmp_path / "b", layout="frames", intrinsics=tmp_path / "K.txt", skip_bad_frames=True),
             progress=False)
    assert s.counts["bad_frame"] == 1 and s.shards == 2


def test_a_frame_of_another_size(tmp_path):
    import cv2

    folder = frames_folder(tmp_path / "frames")
    cv2.imwrite(str(folder / "000007.png"), cv2.imread(str(folder / "000007.png"))[:300])
    with pytest.raises(DataError, match="000007.png: is a 1226x300 frame in a sequence of 1226x370 ones"):
        prep(_cfg(folder, tmp_path / "o", layout="frames", intrinsics=write_k_txt(tmp_path / "K.txt")),
             progress=False)


@pytest.mark.parametrize("text, problem", [
    ("707 0 601\n0 707 183\n", "holds 6 numbers, but a 3x3 camera matrix has 9"),
    ("707 0 601 0\n0 707 183 0\n0 0 1 0\n", "holds 12 numbers, but a 3x3 camera matrix has 9"),
    ("fx = 707\n", "is neither a KITTI calibration"),
    ("707 0 601\n0 707 183\n0 0 2\n", "is not a camera matrix"),
])
def test_intrinsics_of_the_wrong_shape(tmp_path, capsys, text, problem):
    video = write_video(tmp_path / "drive.mp4")
    k_txt = tmp_path / "K.txt"
    k_txt.write_text(text)
    err = _cli_error(capsys, ["--data-root", video, "--layout", "video", "--intrinsics", k_txt, "--out", tmp_path / "o"])
    assert f"{k_txt}" in err and problem in err and "fx 0 cx / 0 fy cy / 0 0 1" in err
    assert not (tmp_path / "o").exists()


def test_a_yaml_matrix_of_the_wrong_shape(tmp_path):
    import numpy as np

    video = write_video(tmp_path / "drive.mp4")
    yaml = write_yaml(tmp_path / "c.yaml", K=np.array([[707.0, 0, 601], [0, 707, 183]]))
    with pytest.raises(ConfigError, match=r"c\.yaml: the camera matrix has 6 numbers \(2x3\), not 3x3"):
        prep(_cfg(video, tmp_path / "o", intrinsics=yaml), progress=False)


def test_a_principal_point_outside_the_image(tmp_path):
    video = write_video(tmp_path / "drive.mp4")
    k_txt = write_k_txt(tmp_path / "K.txt", S1_K + [[0, 0, 1000], [0, 0, 0], [0, 0, 0]])
    with pytest.raises(ConfigError) as info:
        prep(_cfg(video, tmp_path / "o", intrinsics=k_txt), progress=False)
    assert str(info.value) == (f"{k_txt}: the principal point (1601.89, 183.11) lies outside the 1226x370 frames of "
                               f"{video}, so the calibration is for another resolution or orientation; calibrate at "
                               "the footage's resolution (or state image_width and image_height in the file, and "
                               "savo scales it).")
    assert not (tmp_path / "o").exists()


def test_a_calibration_of_another_aspect_ratio(tmp_path):
    video = write_video(tmp_path / "drive.mp4")
    yaml = write_yaml(tmp_path / "c.yaml", size=(S1_SIZE[1], S1_SIZE[0]))  # portrait
    with pytest.raises(ConfigError, match="calibration is for 370x1226 frames but .* holds 1226x370 ones"):
        prep(_cfg(video, tmp_path / "o", intrinsics=yaml), progress=False)


def test_a_stride_that_leaves_less_than_a_window(tmp_path, capsys):
    video = write_video(tmp_path / "drive.mp4")
    err = _cli_error(capsys, ["--data-root", video, "--layout", "video", "--guess-intrinsics", "70",
                              "--fps-stride", "5", "--out", tmp_path / "o"])
    assert err == (f"savo: error: {video}: gives 5 frames at a stride of 5 (21 in all), fewer than a training "
                   "window of 9; lower --fps-stride or raise --target-fps (or lower --window).\n")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("options, message", [
    (["--fps-stride", "2", "--target-fps", "10"], "give --fps-stride N or --target-fps F, not both."),
    (["--fps-stride", "0"], "--fps-stride 0 is below 1"),
    (["--fx", "700", "--fy", "700"], "--fx --fy --cx --cy go together; --cx, --cy missing"),
    (["--fx", "700", "--fy", "700", "--cx", "600", "--cy", "180", "--intrinsics", "K.txt"], "give the camera one way"),
    (["--guess-intrinsics", "200"], "is not a horizontal field of view in degrees between 10 and 170"),
    (["--target-fps", "10", "--layout", "frames"], "--target-fps needs the source's frame rate, and a folder of "
                                                  "frames has no frame rate; give --fps-stride N instead"),
])
def test_camera_and_stride_options_that_do_not_fit(tmp_path, capsys, options, message):
    folder = frames_folder(tmp_path / "frames")
    layout = ["--layout", "video"] if "--layout" not in options else []
    data = folder if "frames" in options else write_video(tmp_path / "drive.mp4")
    if "--guess-intrinsics" not in options and "--fx" not in options:
        options = options + ["--guess-intrinsics", "70"]
    err = _cli_error(capsys, ["--data-root", data, *layout, *options, "--out", tmp_path / "o"])
    assert message in err
    assert not (tmp_path / "o").exists()


def test_camera_options_do_not_apply_to_kitti_trees(tmp_path, capsys, odometry_snippet):
    err = _cli_error(capsys, ["--data-root", odometry_snippet, "--layout", "odometry", "--fps-stride", "2",
                              "--out", tmp_path / "o"])
    assert err == ("savo: error: --fps-stride applies to --layout frames or video; a KITTI odometry tree brings its "
                   "own calibration and frame rate.\n")


def test_own_layouts_need_data_root(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    err = _cli_error(capsys, ["--layout", "frames", "--guess-intrinsics", "70"])
    assert err == "savo: error: --layout frames needs --data-root: a folder of frames (or of such folders).\n"


def test_a_folder_without_frames_and_a_file_that_is_no_video(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="holds no frames .* expected FOLDER/\\*.png or FOLDER/<sequence>/\\*.png"):
        prep(_cfg(tmp_path / "empty", tmp_path / "o", layout="frames", guess_intrinsics=70.0), progress=False)
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(DataError, match="notes.txt: is not a video savo reads"):
        prep(_cfg(tmp_path / "notes.txt", tmp_path / "o", guess_intrinsics=70.0), progress=False)
    with pytest.raises(DataError, match="holds no video"):
        prep(_cfg(tmp_path / "empty", tmp_path / "o", guess_intrinsics=70.0), progress=False)
    assert not (tmp_path / "o").exists()
