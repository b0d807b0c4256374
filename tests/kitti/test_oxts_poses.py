"""OXTS packets -> poses (KITTI devkit convertOxtsToPose) on hand-made packets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from savo import kitti

R_EARTH = 6378137.0


def packet(lat, lon, alt, roll=0.0, pitch=0.0, yaw=0.0):
    p = {f: 0.0 for f in kitti.OXTS_FIELDS}
    p.update(lat=lat, lon=lon, alt=alt, roll=roll, pitch=pitch, yaw=yaw)
    return p


def north_degrees(metres):
    """Latitude step for a northward move; first-order Mercator, error ~1e-5 m for 10 m at 49 deg."""
    return math.degrees(metres / R_EARTH)


def east_degrees(metres, lat):
    """Longitude step for an eastward move (exact for the Mercator scale of `lat`)."""
    return math.degrees(metres / (R_EARTH * math.cos(math.radians(lat))))


def test_yaw_and_northward_offset():
    poses = kitti.oxts_to_poses([packet(49.0, 8.4, 100.0),
                                 packet(49.0 + north_degrees(10.0), 8.4, 100.5, yaw=math.radians(1.0))])
    assert poses.shape == (2, 4, 4)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    c, s = math.cos(math.radians(1.0)), math.sin(math.radians(1.0))
    np.testing.assert_allclose(poses[1][:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(poses[1][:3, 3], [0.0, 10.0, 0.5], atol=1e-4)


def test_relative_to_first_heading():
    # heading north (yaw = 90 deg): moving 10 m north is 10 m along the IMU x axis
    lat = 49.0
    poses = kitti.oxts_to_poses([packet(lat, 8.4, 100.0, yaw=math.pi / 2),
                                 packet(lat + north_degrees(10.0), 8.4, 100.0, yaw=math.pi / 2)])
    np.testing.assert_allclose(poses[1], [[1, 0, 0, 10], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], atol=1e-4)
    # heading east (yaw = 0): an eastward step is exact
    poses = kitti.oxts_to_poses([packet(lat, 8.4, 100.0), packet(lat, 8.4 + east_degrees(7.0, lat), 100.0)])
    np.testing.assert_allclose(poses[1][:3, 3], [7.0, 0.0, 0.0], atol=1e-6)


def test_roll_pitch_order():
    # R = Rz(yaw) Ry(pitch) Rx(roll): a pitch of 90 deg maps the IMU x axis to world -z
    poses = kitti.oxts_to_poses([packet(49.0, 8.4, 0.0), packet(49.0, 8.4, 0.0, pitch=math.pi / 2)])
    np.testing.assert_allclose(poses[1][:3, :3] @ [1, 0, 0], [0, 0, -1], atol=1e-12)
    poses = kitti.oxts_to_poses([packet(49.0, 8.4, 0.0),
                                 packet(49.0, 8.4, 0.0, roll=math.pi / 2, yaw=math.pi / 2)])
    # roll 90 then yaw 90: IMU y (left) -> z (up) by the roll; IMU z -> -y by roll, then yaw -> x
    np.testing.assert_allclose(poses[1][:3, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(poses[1][:3, :3] @ [0, 0, 1], [1, 0, 0], atol=1e-12)


def test_write_read_packet(tmp_path):
    p = packet(49.015003823272, 8.4342971002335, 116.43032836914, 0.035752, 0.00903, -2.6087069803847)
    p.update(numsats=11, navstat=4)
    kitti.write_oxts(tmp_path / "0000000003.txt", p)
    text = (tmp_path / "0000000003.txt").read_text().split()
    assert len(text) == 30 and text[0] == "49.015003823272" and text[26] == "11"
    assert kitti.read_oxts(tmp_path / "0000000003.txt") == pytest.approx(p)
