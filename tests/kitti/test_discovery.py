"""Discovery and stream_* on small trees built around the real KITTI calibration files."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from savo import kitti
from savo.errors import DataError

DATE = "2011_09_26"
DRIVE = f"{DATE}_drive_0001_sync"
R_EARTH = 6378137.0


def tiny(value):
    return np.full((8, 16, 3), value, np.uint8)


@pytest.fixture()
def raw_root(tmp_path, raw_calib):
    """A raw tree: the real 2011_09_26 calibration, 3 tiny frames of image_02 and 2 of image_03."""
    root = tmp_path / "raw"
    date_dir = root / DATE
    date_dir.mkdir(parents=True)
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
        shutil.copy(raw_calib / name, date_dir / name)
    drive = date_dir / DRIVE
    for i in range(3):
        kitti.write_png(drive / f"image_02/data/{i:010d}.png", tiny(i))
    for i in range(2):
        kitti.write_png(drive / f"image_03/data/{i:010d}.png", tiny(i))
    real_ts = (raw_calib / DRIVE / "image_02/timestamps.txt").read_text().splitlines()
    (drive / "image_02/timestamps.txt").write_text("\n".join(real_ts[:3]) + "\n")
    (drive / "image_03/timestamps.txt").write_text("\n".join(real_ts[:3]) + "\n")  # 3 lines, 2 images
    (root / "README.txt").write_text("not a drive")
    (date_dir / "2011_09_26_drive_0002_extract").mkdir()  # not a _sync drive: ignored
    return root


def test_find_raw_drives(raw_root):
    streams = kitti.find_raw_drives(raw_root)
    assert [(s.camera, len(s.image_paths)) for s in streams] == [("image_02", 3), ("image_03", 2)]
    s = streams[0]
    assert (s.layout, s.sequence, s.date, s.drive) == ("raw", DRIVE, DATE, "2011_09_26_drive_0001")
    assert s.calib_path == raw_root / DATE and s.frame_numbers == (0, 1, 2)
    assert kitti.discover(raw_root, "raw") == streams == kitti.discover(raw_root, "auto")
    assert kitti.find_odometry_sequences(raw_root) == []
    with pytest.raises(DataError, match="sequences/NN/image_X"):
        kitti.discover(raw_root, "odometry")


def test_raw_stream_values(raw_root):
    s2, s3 = kitti.find_raw_drives(raw_root)
    np.testing.assert_array_equal(kitti.stream_intrinsics(s2),
                                  [[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]])
    assert kitti.stream_image_size(s2) == (16, 8)
    ts = kitti.stream_timestamps(s2)
    assert ts[1] - ts[0] == pytest.approx(26.064785152 - 25.961661696, abs=1e-6)
    assert kitti.stream_poses(s2) is None  # no oxts folder
    with pytest.raises(DataError, match=r"image_03/timestamps\.txt: holds 3 timestamps but .*image_03/data "
                                        r"holds 2 images"):
        kitti.stream_timestamps(s3)


def test_raw_stream_poses_from_oxts(raw_root, raw_calib):
    """The vehicle moves 10 m along its own forward axis: the camera moves 10 m along T_cam_imu's x column."""
    first = kitti.read_oxts(raw_calib / DRIVE / "oxts/data/0000000000.txt")
    first.update(roll=0.0, pitch=0.0)
    oxts = raw_root / DATE / DRIVE / "oxts/data"
    scale = math.cos(math.radians(first["lat"]))
    for i, step in enumerate((0.0, 10.0, 20.0)):
        p = dict(first)
        east, north = step * math.cos(first["yaw"]), step * math.sin(first["yaw"])
        p["lon"] += math.degrees(east / (R_EARTH * scale))
        p["lat"] += math.degrees(north / R_EARTH)  # first-order Mercator, ~1e-4 m at 20 m
        kitti.write_oxts(oxts / f"{i:010d}.txt", p)
    s2 = kitti.find_raw_drives(raw_root)[0]
    poses = kitti.stream_poses(s2)
    assert poses.shape == (3, 4, 4)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    T_cam_imu = kitti.raw_T_cam_imu(raw_root / DATE, cam=2)
    for i, step in enumerate((0.0, 10.0, 20.0)):
        np.testing.assert_allclose(poses[i][:3, :3], np.eye(3), atol=1e-6)
        np.testing.assert_allclose(poses[i][:3, 3], step * T_cam_imu[:3, 0], atol=1e-3)
        np.testing.assert_allclose(poses[i][:3, 3], [0, 0, step], atol=0.01 * step + 1e-9)  # camera looks ahead
    (oxts / "0000000002.txt").unlink()
    with pytest.raises(DataError, match=r"0000000002\.txt: file not found"):
        kitti.stream_poses(s2)


@pytest.fixture()
def odo_root(tmp_path, odometry_snippet):
    """An odometry tree with image_0 and image_2 (3 frames), P0..P2, times.txt and poses."""
    root = tmp_path / "odo"
    seq = root / "sequences" / "07"
    calib = kitti.read_odometry_calib(odometry_snippet / "sequences/s1/calib.txt")
    calib["P2"] = calib["P0"].copy()
    calib["P2"][0, 3] = 707.0912 * 0.06  # camera 2 is 6 cm left of camera 0
    kitti.write_odometry_calib(seq / "calib.txt", calib)
    for cam in ("image_0", "image_2"):
        for i in range(3):
            kitti.write_png(seq / cam / f"{i:06d}.png", tiny(i))
    kitti.write_times(seq / "times.txt", [0.0, 0.1, 0.2])
    Ry = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # camera 0 turns 90 deg about its y axis
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[1, :3, 3] = [0, 0, 1.0]
    poses[2, :3, :3] = Ry
    kitti.write_poses(root / "poses" / "07.txt", poses)
    return root


def test_odometry_streams(odo_root):
    streams = kitti.discover(odo_root, "auto")
    assert [(s.sequence, s.camera) for s in streams] == [("07", "image_0"), ("07", "image_2")]
    s2 = kitti.default_odometry_camera(streams, "07")
    assert s2.camera == "image_2" and s2.calib_path == odo_root / "sequences/07/calib.txt"
    assert kitti.default_odometry_camera(streams, "08") is None
    np.testing.assert_allclose(kitti.stream_timestamps(s2), [0.0, 0.1, 0.2])
    assert kitti.stream_intrinsics(s2)[0, 0] == 707.0912
    p0 = kitti.stream_poses(streams[0])
    p2 = kitti.stream_poses(s2)
    np.testing.assert_allclose(p0[1, :3, 3], [0, 0, 1])
    np.testing.assert_allclose(p2[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(p2[1, :3, 3], [0, 0, 1], atol=1e-12)  # pure translation: same for both cameras
    # camera 0 rotates in place; camera 2 (at x = -0.06 in camera 0) swings around it:
    # its centre goes from (-0.06, 0, 0) to Ry @ (-0.06, 0, 0) = (0, 0, 0.06) in camera-0 world,
    # i.e. by (0.06, 0, 0.06) in the camera-2 world
    np.testing.assert_allclose(p2[2, :3, 3], [0.06, 0, 0.06], atol=1e-12)
    np.testing.assert_allclose(p2[2, :3, :3], p0[2, :3, :3], atol=1e-12)


def test_odometry_count_mismatch(odo_root):
    kitti.write_times(odo_root / "sequences/07/times.txt", [0.0, 0.1])
    kitti.write_poses(odo_root / "poses/07.txt", np.tile(np.eye(4), (4, 1, 1)))
    s = kitti.discover(odo_root, "odometry")[0]
    with pytest.raises(DataError, match=r"times\.txt: holds 2 timestamps but .*image_0 holds 3 images"):
        kitti.stream_timestamps(s)
    with pytest.raises(DataError, match=r"07\.txt: holds 4 poses but .*image_0 holds 3 images"):
        kitti.stream_poses(s)
