"""Bad input: each error is a DataError naming the file, the line, and what was expected."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from savo import kitti
from savo.errors import DataError, SavoError


def test_missing_files(tmp_path):
    for reader in (kitti.read_poses, kitti.read_odometry_calib, kitti.read_times, kitti.read_timestamps,
                   kitti.read_cam_to_cam, kitti.read_velo_to_cam, kitti.read_imu_to_velo, kitti.read_oxts,
                   kitti.read_velodyne, kitti.read_image):
        with pytest.raises(DataError, match=r"nowhere\.txt: file not found; expected ") as err:
            reader(tmp_path / "nowhere.txt")
        assert isinstance(err.value, SavoError) and str(tmp_path) in str(err.value)


def test_pose_row_of_11_numbers(tmp_path, odometry_snippet):
    lines = (odometry_snippet / "poses/s1.txt").read_text().splitlines()
    lines[2] = " ".join(lines[2].split()[:11])
    (tmp_path / "s1.txt").write_text("\n".join(lines))
    with pytest.raises(DataError, match=r"s1\.txt, line 3: pose row has 11 numbers; expected 12\.$"):
        kitti.read_poses(tmp_path / "s1.txt")


def test_pose_not_a_number(tmp_path):
    (tmp_path / "p.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 x\n")
    with pytest.raises(DataError, match=r"p\.txt, line 1: pose row holds a value that is not a number"):
        kitti.read_poses(tmp_path / "p.txt")


def test_odometry_calib_malformed_key(tmp_path, odometry_snippet):
    lines = (odometry_snippet / "sequences/s2/calib.txt").read_text().splitlines()
    lines[1] = lines[1].rsplit(" ", 1)[0]  # P1 with 11 numbers
    (tmp_path / "calib.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"calib\.txt, line 2: key P1 has 11 numbers; expected 12"):
        kitti.read_odometry_calib(tmp_path / "calib.txt")
    (tmp_path / "calib.txt").write_text("P0 7.0 0 0\n")
    with pytest.raises(DataError, match=r"calib\.txt, line 1: line is not of the form 'KEY: values'"):
        kitti.read_odometry_calib(tmp_path / "calib.txt")
    (tmp_path / "calib.txt").write_text("Q9: 1 2 3\n")
    with pytest.raises(DataError, match=r"calib\.txt: holds none of the keys P0, P1, P2, P3, Tr"):
        kitti.read_odometry_calib(tmp_path / "calib.txt")


def test_odometry_calib_missing_camera_key(odometry_snippet, tmp_path):
    root = tmp_path / "odo"
    (root / "sequences/s1/image_2").mkdir(parents=True)
    shutil.copy(odometry_snippet / "sequences/s1/calib.txt", root / "sequences/s1/calib.txt")
    kitti.write_png(root / "sequences/s1/image_2/000000.png", np.zeros((4, 6, 3), np.uint8))
    (stream,) = kitti.discover(root, "odometry")
    with pytest.raises(DataError, match=r"s1/calib\.txt: key P2 is missing; expected a line 'P2: <numbers>'"):
        kitti.stream_intrinsics(stream)


def test_raw_calib_missing_and_malformed_keys(tmp_path, raw_calib):
    lines = (raw_calib / "calib_velo_to_cam.txt").read_text().splitlines()
    (tmp_path / "calib_velo_to_cam.txt").write_text("\n".join(ln for ln in lines if not ln.startswith("T:")))
    with pytest.raises(DataError, match=r"calib_velo_to_cam\.txt: key T is missing; expected a line 'T: <3 numbers>'"):
        kitti.read_velo_to_cam(tmp_path / "calib_velo_to_cam.txt")
    lines = (raw_calib / "calib_imu_to_velo.txt").read_text().splitlines()
    lines[1] = lines[1] + " 1.0"  # R with 10 numbers
    (tmp_path / "calib_imu_to_velo.txt").write_text("\n".join(lines))
    with pytest.raises(DataError, match=r"calib_imu_to_velo\.txt, line 2: key R has 10 numbers; expected 9"):
        kitti.read_imu_to_velo(tmp_path / "calib_imu_to_velo.txt")
    lines = (raw_calib / "calib_cam_to_cam.txt").read_text().splitlines()
    idx = next(i for i, ln in enumerate(lines) if ln.startswith("P_rect_02:"))
    lines[idx] = "P_rect_02: 7.2e+02 0 six"
    (tmp_path / "calib_cam_to_cam.txt").write_text("\n".join(lines))
    with pytest.raises(DataError, match=rf"calib_cam_to_cam\.txt, line {idx + 1}: key P_rect_02 holds a value "):
        kitti.read_cam_to_cam(tmp_path / "calib_cam_to_cam.txt")


def test_oxts_wrong_count(tmp_path, raw_calib):
    text = (raw_calib / "2011_09_26_drive_0001_sync/oxts/data/0000000000.txt").read_text()
    (tmp_path / "0000000000.txt").write_text(" ".join(text.split()[:29]))
    with pytest.raises(DataError, match=r"0000000000\.txt, line 1: OXTS packet has 29 numbers; expected 30"):
        kitti.read_oxts(tmp_path / "0000000000.txt")


def test_bad_timestamp(tmp_path):
    (tmp_path / "timestamps.txt").write_text("2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26,0743\n")
    with pytest.raises(DataError, match=r"timestamps\.txt, line 2: .*expected 'YYYY-MM-DD HH:MM:SS\.nnnnnnnnn'"):
        kitti.read_timestamps(tmp_path / "timestamps.txt")


def test_truncated_and_unreadable_png(tmp_path):
    kitti.write_png(tmp_path / "ok.png", np.full((16, 16, 3), 7, np.uint8))
    data = (tmp_path / "ok.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match=r"cut\.png: PNG is truncated"):
        kitti.read_image(tmp_path / "cut.png")
    (tmp_path / "junk.png").write_bytes(b"not an image at all")
    with pytest.raises(DataError, match=r"junk\.png: cannot be decoded as an image"):
        kitti.read_image(tmp_path / "junk.png")


def test_discover_nothing(tmp_path):
    with pytest.raises(DataError, match=r"holds no KITTI images; expected sequences/NN/image_X/\*\.png"):
        kitti.discover(tmp_path, "odometry")
    with pytest.raises(DataError, match=r"folder not found"):
        kitti.discover(tmp_path / "absent", "raw")
