"""Writers -> readers round trips, checked against the printed text."""

from __future__ import annotations

import numpy as np
import pytest

from savo import kitti


def random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = q
    T[:, :3, 3] = rng.normal(scale=50.0, size=(n, 3))
    return T


def test_poses_round_trip_exact_to_printed_precision(tmp_path):
    T = random_poses(7)
    path = tmp_path / "poses" / "09.txt"
    kitti.write_poses(path, T)
    lines = path.read_text().split("\n")
    assert lines[-1] == "" and len(lines) == 8  # one row per pose, final newline
    assert all(len(ln.split(" ")) == 12 and ln == ln.strip() for ln in lines[:-1])
    assert lines[0].split(" ")[3] == f"{T[0, 0, 3]:.9e}"
    back = kitti.read_poses(path)
    printed = np.array([[float(f"{v:.9e}") for v in p[:3].ravel()] for p in T]).reshape(-1, 3, 4)
    np.testing.assert_array_equal(back[:, :3], printed)
    np.testing.assert_array_equal(back[:, 3], np.tile([0, 0, 0, 1.0], (7, 1)))
    kitti.write_poses(tmp_path / "again.txt", back)
    assert (tmp_path / "again.txt").read_text() == path.read_text()


def test_poses_kitti_precision(tmp_path, odometry_snippet):
    # KITTI prints 6 decimals: reading and writing a real file back reproduces its numbers
    real = kitti.read_poses(odometry_snippet / "poses/s2.txt")
    kitti.write_poses(tmp_path / "s2.txt", real, precision=6)
    mine = (tmp_path / "s2.txt").read_text().split()
    theirs = (odometry_snippet / "poses/s2.txt").read_text().split()
    assert [float(a) for a in mine] == [float(b) for b in theirs]


def test_odometry_calib_round_trip(tmp_path, odometry_snippet):
    calib = kitti.read_odometry_calib(odometry_snippet / "sequences/s1/calib.txt")
    Tr = np.eye(4)
    Tr[:3, 3] = [0.1, -0.2, 0.3]
    calib["Tr"] = Tr
    kitti.write_odometry_calib(tmp_path / "calib.txt", calib)
    text = (tmp_path / "calib.txt").read_text()
    assert text.startswith("P0: 7.070912000000e+02 ")  # same format as KITTI's own file
    back = kitti.read_odometry_calib(tmp_path / "calib.txt")
    assert set(back) == {"P0", "P1", "Tr"}
    np.testing.assert_array_equal(back["P1"], calib["P1"])
    np.testing.assert_array_equal(back["Tr"], Tr)


def test_raw_calib_round_trip(tmp_path, raw_calib):
    c = kitti.read_cam_to_cam(raw_calib / "calib_cam_to_cam.txt")
    kitti.write_cam_to_cam(tmp_path / "calib_cam_to_cam.txt", c)
    assert (tmp_path / "calib_cam_to_cam.txt").read_text() == (raw_calib / "calib_cam_to_cam.txt").read_text()
    for name, read, write in (("calib_velo_to_cam.txt", kitti.read_velo_to_cam, kitti.write_velo_to_cam),
                              ("calib_imu_to_velo.txt", kitti.read_imu_to_velo, kitti.write_imu_to_velo)):
        T = read(raw_calib / name)
        write(tmp_path / name, T)
        np.testing.assert_array_equal(read(tmp_path / name), T)


def test_times_round_trip(tmp_path):
    s = np.arange(5) * 0.103627
    kitti.write_times(tmp_path / "times.txt", s)
    assert (tmp_path / "times.txt").read_text().split("\n")[1] == "1.036270e-01"
    np.testing.assert_allclose(kitti.read_times(tmp_path / "times.txt"), s, rtol=1e-6)


def test_timestamps_round_trip(tmp_path, raw_calib):
    src = raw_calib / "2011_09_26_drive_0001_sync/image_02/timestamps.txt"
    ts = kitti.read_timestamps(src)
    kitti.write_timestamps(tmp_path / "timestamps.txt", ts)
    mine = (tmp_path / "timestamps.txt").read_text().splitlines()
    theirs = src.read_text().splitlines()
    assert len(mine) == len(theirs) == 108
    # float64 POSIX seconds keep ~0.25 us: the text agrees to the microsecond
    for a, b in zip(mine, theirs):
        assert a[:19] == b[:19] and abs(int(a[20:]) - int(b[20:])) <= 500
    np.testing.assert_allclose(kitti.read_timestamps(tmp_path / "timestamps.txt"), ts, rtol=0, atol=1e-6)


def test_png_round_trip(tmp_path):
    import cv2

    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, size=(12, 20, 3), dtype=np.uint8)
    kitti.write_png(tmp_path / "rgb.png", rgb)
    np.testing.assert_array_equal(kitti.read_image(tmp_path / "rgb.png"), rgb)
    bgr = cv2.imread(str(tmp_path / "rgb.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(bgr[:, :, ::-1], rgb)  # stored as a normal colour PNG
    depth = rng.integers(0, 80 * 256, size=(12, 20), dtype=np.uint16)
    kitti.write_png(tmp_path / "depth.png", depth)
    back = cv2.imread(str(tmp_path / "depth.png"), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(back, depth)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["depth.png", "rgb.png"]  # no temp files left
    with pytest.raises(ValueError):
        kitti.write_png(tmp_path / "bad.png", np.zeros((4, 4, 3), np.float32))


def test_a_gray_frame_becomes_three_equal_channels_and_rgb_passes_through():
    gray = np.arange(7 * 9, dtype=np.uint8).reshape(9, 7).T   # not C-contiguous, asymmetric
    rgb = kitti.as_rgb(gray)
    assert rgb.shape == (7, 9, 3) and rgb.dtype == np.uint8
    for c in range(3):
        np.testing.assert_array_equal(rgb[..., c], gray)
    colour = np.random.default_rng(0).integers(0, 256, (4, 5, 3), dtype=np.uint8)
    assert kitti.as_rgb(colour) is colour
