"""Velodyne scans: .bin round trip and projection to depth on hand-placed points."""

from __future__ import annotations

import numpy as np
import pytest

from savo import kitti
from savo.errors import DataError

H, W = 32, 64
# Velodyne -> camera 0: x_cam = -y_velo, y_cam = -z_velo, z_cam = x_velo
R_VELO_TO_CAM = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
# P_rect_02: f = 100, c = (32, 16), and a horizontal offset of 10 px*m (t_x = 0.1 m)
P_RECT_02 = np.array([[100.0, 0.0, 32.0, 10.0], [0.0, 100.0, 16.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


@pytest.fixture()
def calib_dir(tmp_path):
    d = tmp_path / "2011_01_01"
    T = np.eye(4)
    T[:3, :3] = R_VELO_TO_CAM
    kitti.write_velo_to_cam(d / "calib_velo_to_cam.txt", T)
    kitti.write_cam_to_cam(d / "calib_cam_to_cam.txt", {
        "calib_time": "01-Jan-2011 00:00:00",
        "R_rect_00": np.eye(3),
        "P_rect_00": np.hstack([P_RECT_02[:, :3], np.zeros((3, 1))]),
        "P_rect_02": P_RECT_02,
    })
    return d


def scan(*xyz):
    return np.array([[x, y, z, 0.5] for x, y, z in xyz], dtype=np.float32)


# velodyne point -> (row, col, depth), by hand: u = (100*xc + 32*zc + 10) / zc, v = (100*yc + 16*zc) / zc
A = (10.0, 0.0, 0.0)     # cam (0, 0, 10): u = 33, v = 16
B = (20.0, 0.0, 0.0)     # cam (0, 0, 20): u = 32.5 -> pixel 33 (covers [32.5, 33.5)), farther than A
C = (5.0, -0.5, 0.2)     # cam (0.5, -0.2, 5): u = 44, v = 12
F = (8.0, 0.2, -0.1)     # cam (-0.2, 0.1, 8): u = 30.75 -> 31, v = 17.25 -> 17
BEHIND = (-10.0, 0.0, 0.0)  # z_cam = -10 (would land on u = 31, v = 16)
OUTSIDE = (1.0, 5.0, 0.0)   # u = -458


def test_depth_of_known_points(calib_dir):
    depth = kitti.velodyne_depth(scan(B, A, C, F, BEHIND, OUTSIDE), calib_dir, cam=2, shape=(H, W))
    assert depth.shape == (H, W) and depth.dtype == np.float32
    expected = np.zeros((H, W), np.float32)
    expected[16, 33] = 10.0  # nearest of A and B
    expected[12, 44] = 5.0
    expected[17, 31] = 8.0
    np.testing.assert_array_equal(depth, expected)


def test_depth_matlab_offset(calib_dir):
    depth = kitti.velodyne_depth(scan(A, C, F), calib_dir, cam=2, shape=(H, W), matlab_offset=True)
    expected = np.zeros((H, W), np.float32)
    expected[15, 32] = 10.0  # round(x) - 1, round(y) - 1
    expected[11, 43] = 5.0
    expected[16, 30] = 8.0   # round(30.75) - 1, round(17.25) - 1
    np.testing.assert_array_equal(depth, expected)


def test_depth_needs_the_camera_key(calib_dir):
    with pytest.raises(DataError, match=r"calib_cam_to_cam\.txt: key P_rect_03 is missing"):
        kitti.velodyne_depth(scan(A), calib_dir, cam=3, shape=(H, W))


def test_bin_round_trip(tmp_path):
    pts = np.random.default_rng(0).normal(size=(100, 4)).astype(np.float32)
    kitti.write_velodyne(tmp_path / "0000000000.bin", pts)
    assert (tmp_path / "0000000000.bin").stat().st_size == 1600
    np.testing.assert_array_equal(kitti.read_velodyne(tmp_path / "0000000000.bin"), pts)
    raw = np.fromfile(tmp_path / "0000000000.bin", dtype="<f4").reshape(-1, 4)  # independent reading
    np.testing.assert_array_equal(raw, pts)


def test_truncated_bin(tmp_path):
    path = tmp_path / "0000000007.bin"
    path.write_bytes(np.zeros(10, "<f4").tobytes()[:38])
    with pytest.raises(DataError, match=r"0000000007\.bin: has 38 bytes, not a multiple of 16"):
        kitti.read_velodyne(path)
