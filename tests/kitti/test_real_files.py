"""Readers on the real KITTI extracts in tests/data, checked against numbers read off the files by hand."""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np
import pytest

from savo import kitti

DRIVE = "2011_09_26_drive_0001_sync"


def test_odometry_calib_of_both_snippets(odometry_snippet):
    s1 = kitti.read_odometry_calib(odometry_snippet / "sequences/s1/calib.txt")
    s2 = kitti.read_odometry_calib(odometry_snippet / "sequences/s2/calib.txt")
    assert set(s1) == set(s2) == {"P0", "P1"}  # no P2, P3, Tr in the snippet
    assert s1["P0"].shape == (3, 4)
    # fx, cx, cy read off the P0 lines
    assert s1["P0"][0, 0] == 707.0912 and s1["P0"][0, 2] == 601.8873 and s1["P0"][1, 2] == 183.1104
    assert s2["P0"][0, 0] == 718.856 and s2["P0"][0, 2] == 607.1928 and s2["P0"][1, 2] == 185.2157
    # stereo baseline from P1[0,3] = -fx * b
    assert -s1["P1"][0, 3] / s1["P1"][0, 0] == pytest.approx(379.8145 / 707.0912)
    assert -s2["P1"][0, 3] / s2["P1"][0, 0] == pytest.approx(0.5372, abs=1e-4)


def test_poses_of_both_snippets(odometry_snippet):
    s1 = kitti.read_poses(odometry_snippet / "poses/s1.txt")  # no final newline
    s2 = kitti.read_poses(odometry_snippet / "poses/s2.txt")
    assert s1.shape == s2.shape == (21, 4, 4)
    np.testing.assert_array_equal(s1[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (21, 1)))
    # second row: 12 numbers, translation at positions 4, 8, 12
    np.testing.assert_array_equal(s1[1, :3, 3], [-1.401751e-02, -2.820321e-02, 1.198998e+00])
    assert s1[1, 0, 1] == 7.196824e-04 and s1[1, 2, 0] == 6.869946e-04
    # last row of s1 (the one without a newline)
    np.testing.assert_array_equal(s1[-1, :3, 3], [-2.887908e-01, -5.527301e-01, 2.385296e+01])
    np.testing.assert_array_equal(s2[-1, :3, 3], [8.824947e+00, -6.652783e-01, 1.672174e+01])
    assert s2[-1, 2, 2] == 5.984773e-01


def test_odometry_discovery_and_streams(odometry_snippet):
    streams = kitti.discover(odometry_snippet, "odometry")
    assert [(s.sequence, s.camera, len(s.image_paths)) for s in streams] == [("s1", "image_0", 21),
                                                                           ("s2", "image_0", 21)]
    s1, s2 = streams
    assert s1.frame_numbers == tuple(range(21)) and s1.image_paths[-1].name == "000020.png"
    assert kitti.default_odometry_camera(streams, "s2") is s2
    assert kitti.stream_image_size(s1) == (1226, 370)
    assert kitti.stream_image_size(s2) == (1241, 376)
    np.testing.assert_array_equal(kitti.stream_intrinsics(s2),
                                  [[718.856, 0, 607.1928], [0, 718.856, 185.2157], [0, 0, 1]])
    assert np.isnan(kitti.stream_timestamps(s1)).all() and kitti.stream_timestamps(s1).shape == (21,)
    poses = kitti.stream_poses(s1)
    assert poses.shape == (21, 4, 4) and poses[1, 2, 3] == 1.198998


def test_read_image_gray_snippet(odometry_snippet):
    import cv2

    path = odometry_snippet / "sequences/s2/image_0/000007.png"
    img = kitti.read_image(path)
    gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (376, 1241, 3) and img.dtype == np.uint8
    for c in range(3):
        np.testing.assert_array_equal(img[:, :, c], gray)


def test_cam_to_cam(raw_calib):
    c = kitti.read_cam_to_cam(raw_calib / "calib_cam_to_cam.txt")
    assert c["calib_time"] == "09-Jan-2012 13:57:47"
    assert c["K_00"].shape == (3, 3) and c["K_00"][1, 1] == 9.808141e+02 and c["K_00"][1, 2] == 2.331966e+02
    assert c["D_02"].shape == (5,) and c["D_02"][4] == -6.770705e-02
    np.testing.assert_array_equal(c["S_rect_00"], [1242, 375])
    assert c["R_rect_00"][0, 1] == 9.837760e-03 and c["R_rect_00"][1, 0] == -9.869795e-03
    P2 = c["P_rect_02"]
    assert P2.shape == (3, 4) and P2[0, 3] == 4.485728e+01 and P2[2, 3] == 2.745884e-03
    np.testing.assert_array_equal(c["T_03"], [-4.731050e-01, 5.551470e-03, -5.250882e-03])
    # rectified baseline of camera 1: -P_rect_01[0,3] / fx
    assert -c["P_rect_01"][0, 3] / c["P_rect_01"][0, 0] == pytest.approx(387.5744 / 721.5377)


def test_velo_to_cam_on_a_point(raw_calib):
    T_cam_velo = kitti.read_velo_to_cam(raw_calib / "calib_velo_to_cam.txt")
    # the point 10 m ahead of the Velodyne, by hand: 10 * first column of R + T
    expected = [7.533745e-03 * 10 - 4.069766e-03, 1.480249e-02 * 10 - 7.631618e-02,
                9.998621e-01 * 10 - 2.717806e-01]
    np.testing.assert_allclose(T_cam_velo @ [10, 0, 0, 1], expected + [1.0], atol=1e-12)
    np.testing.assert_allclose(expected, [0.071267684, 0.07170872, 9.7268404], atol=1e-9)
    T_velo_cam = np.linalg.inv(T_cam_velo)
    np.testing.assert_allclose(T_velo_cam @ np.append(expected, 1.0), [10, 0, 0, 1], atol=1e-6)


def test_imu_to_velo_on_a_point(raw_calib):
    T_velo_imu = kitti.read_imu_to_velo(raw_calib / "calib_imu_to_velo.txt")
    # 1 m ahead of the IMU: first column of R plus T
    np.testing.assert_allclose(T_velo_imu @ [1, 0, 0, 1],
                               [9.999976e-01 - 8.086759e-01, -7.854027e-04 + 3.195559e-01,
                                2.024406e-03 - 7.997231e-01, 1.0], atol=1e-12)


def test_raw_T_cam_imu(raw_calib):
    T0 = kitti.raw_T_cam_imu(raw_calib, cam=0)
    T2 = kitti.raw_T_cam_imu(raw_calib, cam=2)
    # IMU origin in rectified camera 0, composed by hand from the three files
    R_vc = np.array([7.533745e-03, -9.999714e-01, -6.166020e-04, 1.480249e-02, 7.280733e-04,
                     -9.998902e-01, 9.998621e-01, 7.523790e-03, 1.480755e-02]).reshape(3, 3)
    t_vc = np.array([-4.069766e-03, -7.631618e-02, -2.717806e-01])
    t_iv = np.array([-8.086759e-01, 3.195559e-01, -7.997231e-01])
    R_rect = np.array([9.999239e-01, 9.837760e-03, -7.445048e-03, -9.869795e-03, 9.999421e-01,
                       -4.278459e-03, 7.402527e-03, 4.351614e-03, 9.999631e-01]).reshape(3, 3)
    np.testing.assert_allclose(T0[:3, 3], R_rect @ (R_vc @ t_iv + t_vc), atol=1e-12)
    # IMU forward (x) is roughly camera forward (z)
    np.testing.assert_allclose(T0[:3, 0], [0, 0, 1], atol=0.02)
    # camera 2 differs by the offset of P_rect_02 = K [I | t]: t = inv(K) @ P[:, 3]
    tz = 2.745884e-03
    tx = (4.485728e+01 - 6.095593e+02 * tz) / 7.215377e+02
    ty = (2.163791e-01 - 1.728540e+02 * tz) / 7.215377e+02
    delta = T2 @ np.linalg.inv(T0)
    np.testing.assert_allclose(delta[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(delta[:3, 3], [tx, ty, tz], atol=1e-12)
    assert tx == pytest.approx(0.0598, abs=1e-4)  # camera 2 sits ~6 cm left of camera 0


def test_raw_timestamps(raw_calib):
    ts = kitti.read_timestamps(raw_calib / DRIVE / "oxts/timestamps.txt")
    assert ts.shape == (108,) and ts.dtype == np.float64
    first = datetime(2011, 9, 26, 13, 2, 25, tzinfo=timezone.utc).timestamp() + 0.964389445
    assert ts[0] == pytest.approx(first, abs=1e-6)
    assert ts[1] - ts[0] == pytest.approx(26.074347616 - 25.964389445, abs=1e-6)
    cam = kitti.read_timestamps(raw_calib / DRIVE / "image_02/timestamps.txt")
    last = datetime(2011, 9, 26, 13, 2, 36, tzinfo=timezone.utc).timestamp() + 0.998492672
    assert cam.shape == (108,) and cam[-1] == pytest.approx(last, abs=1e-6)


def test_oxts_packet(raw_calib):
    p = kitti.read_oxts(raw_calib / DRIVE / "oxts/data/0000000000.txt")
    assert list(p) == list(kitti.OXTS_FIELDS) and len(p) == 30
    assert p["lat"] == 49.015003823272 and p["lon"] == 8.4342971002335 and p["alt"] == 116.43032836914
    assert p["yaw"] == -2.6087069803847 and p["vf"] == 13.172716663769
    assert (p["navstat"], p["numsats"], p["posmode"], p["velmode"], p["orimode"]) == (4, 11, 6, 6, 6)
    # the field order matches the drive's own dataformat.txt
    names = [ln.split(":")[0] for ln in (raw_calib / DRIVE / "oxts/dataformat.txt").read_text().splitlines()]
    assert len(names) == 30
    assert [n for n in names if n != "ay"] == [n for n in kitti.OXTS_FIELDS if n not in ("ay", "az")]
