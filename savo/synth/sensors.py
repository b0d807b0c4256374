"""Synthetic LiDAR scans and OXTS packets consistent with the rendered ground truth.

Conventions: LiDAR points are (x, y, z, reflectance) float32 in the velodyne
frame; a scan samples the rendered camera-2 depth at the pixels of
:func:`scan_pixels` (64 beam rows, like an HDL-64E within the camera's
field of view), so projecting it with KITTI's ``P_rect_02 @ R_rect_00 @
T_cam0_velo`` lands on exactly those pixels. OXTS packets are the IMU poses
``T_w_imu = T_w_c2 @ T_c2_imu`` turned into latitude, longitude, altitude,
roll, pitch and yaw by inverting the KITTI devkit's Mercator conversion
around a seeded origin, plus velocities, accelerations (gravity included in
the up axis, as the real unit reports) and angular rates by finite differences.
"""

from __future__ import annotations

import math

import numpy as np

from savo.kitti import OXTS_FIELDS
from savo.synth import calib

EARTH_RADIUS_M = 6378137.0     # the devkit's Mercator radius
GRAVITY = 9.81


def scan_pixels(size: tuple[int, int], K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(v, u) integer pixel coordinates sampled by a scan: 64 beams from +2 to -24.8 degrees."""
    W, H = size
    elev = np.deg2rad(np.linspace(2.0, -24.8, 64))
    rows = np.unique(np.rint(K[1, 2] - K[1, 1] * np.tan(elev)).astype(int))
    rows = rows[(rows >= 0) & (rows < H)]
    cols = np.arange(0, W, 2 if W >= 600 else 1)
    v, u = np.meshgrid(rows, cols, indexing="ij")
    return v.ravel(), u.ravel()


def scan(depth: np.ndarray, rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(M, 4) float32 velodyne points from camera-2 depth at the scan pixels (sky gives no return)."""
    K = calib.intrinsics(size)
    v, u = scan_pixels(size, K)
    d = depth[v, u].astype(np.float64)
    ok = d > 0
    v, u, d = v[ok], u[ok], d[ok]
    X = np.stack([(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d, np.ones_like(d)])
    T_velo_c2 = np.linalg.inv(calib.T_cam_velo(size, 2))
    P = (T_velo_c2 @ X)[:3].T
    refl = rgb[v, u].mean(1) / 255.0
    return np.concatenate([P, refl[:, None]], 1).astype(np.float32)


def _euler(R: np.ndarray) -> tuple[float, float, float]:
    """roll, pitch, yaw with R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return (math.atan2(R[2, 1], R[2, 2]), -math.asin(max(-1.0, min(1.0, R[2, 0]))), math.atan2(R[1, 0], R[0, 0]))


def oxts_packets(T_w_c2: np.ndarray, size: tuple[int, int], seed: int, drive: int,
                 rate_hz: float = 10.0) -> list[dict[str, float]]:
    """One OXTS packet per frame (the 30 fields of ``savo.kitti.OXTS_FIELDS``)."""
    rng = np.random.default_rng([seed, drive, 3])
    lat0, lon0, alt0 = 48.95 + rng.uniform(0, 0.1), 8.35 + rng.uniform(0, 0.15), rng.uniform(110, 130)
    T_w_imu = T_w_c2 @ calib.T_cam_imu(size, 2)
    pos = T_w_imu[:, :3, 3]
    scale = math.cos(math.radians(lat0))
    x0 = scale * lon0 * math.pi * EARTH_RADIUS_M / 180.0 - pos[0, 0]
    y0 = scale * EARTH_RADIUS_M * math.log(math.tan(math.pi * (90.0 + lat0) / 360.0)) - pos[0, 1]
    dt = 1.0 / rate_hz
    vel = np.gradient(pos, dt, axis=0) if len(pos) > 1 else np.zeros_like(pos)
    acc = np.gradient(vel, dt, axis=0) if len(pos) > 1 else np.zeros_like(pos)
    acc = acc + [0.0, 0.0, GRAVITY]
    euler = np.array([_euler(T[:3, :3]) for T in T_w_imu])
    yaw = np.unwrap(euler[:, 2])
    rates = np.gradient(yaw, dt) if len(pos) > 1 else np.zeros(len(pos))
    packets = []
    for i, T in enumerate(T_w_imu):
        R = T[:3, :3]
        v_imu, a_imu = R.T @ vel[i], R.T @ acc[i]
        w_imu = R.T @ np.array([0.0, 0.0, rates[i]])
        lon = (x0 + pos[i, 0]) * 180.0 / (math.pi * EARTH_RADIUS_M * scale)
        lat = 360.0 / math.pi * math.atan(math.exp((y0 + pos[i, 1]) / (scale * EARTH_RADIUS_M))) - 90.0
        vals = [lat, lon, alt0 + pos[i, 2], *euler[i], vel[i, 1], vel[i, 0], v_imu[0], v_imu[1], v_imu[2],
                *a_imu, *a_imu, *w_imu, *w_imu, 0.02, 0.01, 4, 10, 5, 5, 6]
        packets.append(dict(zip(OXTS_FIELDS, (float(x) for x in vals))))
    return packets


OXTS_DATAFORMAT = """lat:   latitude of the oxts-unit (deg)
lon:   longitude of the oxts-unit (deg)
alt:   altitude of the oxts-unit (m)
roll:  roll angle (rad),    0 = level, positive = left side up,      range: -pi   .. +pi
pitch: pitch angle (rad),   0 = level, positive = front down,        range: -pi/2 .. +pi/2
yaw:   heading (rad),       0 = east,  positive = counter clockwise, range: -pi   .. +pi
vn:    velocity towards north (m/s)
ve:    velocity towards east (m/s)
vf:    forward velocity, i.e. parallel to earth-surface (m/s)
vl:    leftward velocity, i.e. parallel to earth-surface (m/s)
vu:    upward velocity, i.e. perpendicular to earth-surface (m/s)
ax:    acceleration in x, i.e. in direction of vehicle front (m/s^2)
ay:    acceleration in y, i.e. in direction of vehicle left (m/s^2)
az:    acceleration in z, i.e. in direction of vehicle top (m/s^2)
af:    forward acceleration (m/s^2)
al:    leftward acceleration (m/s^2)
au:    upward acceleration (m/s^2)
wx:    angular rate around x (rad/s)
wy:    angular rate around y (rad/s)
wz:    angular rate around z (rad/s)
wf:    angular rate around forward axis (rad/s)
wl:    angular rate around leftward axis (rad/s)
wu:    angular rate around upward axis (rad/s)
pos_accuracy:  velocity accuracy (north/east in m)
vel_accuracy:  velocity accuracy (north/east in m/s)
navstat:       navigation status (see navstat_to_string)
numsats:       number of satellites tracked by primary GPS receiver
posmode:       position mode of primary GPS receiver (see gps_mode_to_string)
velmode:       velocity mode of primary GPS receiver (see gps_mode_to_string)
orimode:       orientation mode of primary GPS receiver (see gps_mode_to_string)
"""
