"""OXTS GPS/IMU packets of KITTI raw drives (``oxts/data/NNNNNNNNNN.txt``) and their
conversion to poses (KITTI devkit ``convertOxtsToPose``).

Conventions: the IMU frame is x forward, y left, z up. The world of
:func:`oxts_to_poses` is a local Mercator frame (x east, y north, z up, metres)
moved so that the first pose is the identity: it returns ``T_w_imu`` with
``w`` = the first IMU frame.
"""

from __future__ import annotations

import math
import os
from typing import Mapping, Sequence

import numpy as np

from savo.errors import file_error
from savo.kitti._io import atomic_write_text, parse_floats, read_lines

OXTS_FIELDS: tuple[str, ...] = (
    "lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu",
    "ax", "ay", "az", "af", "al", "au", "wx", "wy", "wz", "wf", "wl", "wu",
    "pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode", "velmode", "orimode",
)
_INT_FIELDS = frozenset(("navstat", "numsats", "posmode", "velmode", "orimode"))
EARTH_RADIUS_M = 6378137.0


def read_oxts(path: "os.PathLike[str] | str") -> dict[str, float]:
    """Read one OXTS packet (one line of 30 numbers) into ``{field: value}`` (see OXTS_FIELDS).

    Units as in KITTI's dataformat.txt: degrees for lat/lon, metres, radians, m/s, m/s^2, rad/s.
    """
    lines = [(i, ln) for i, ln in enumerate(read_lines(path, "a KITTI OXTS packet (30 numbers)"), 1)
             if ln.strip()]
    if len(lines) != 1:
        raise file_error(path, f"has {len(lines)} non-blank lines", fix="expected one line of 30 numbers")
    line_no, text = lines[0]
    vals = parse_floats(path, line_no, text.split(), len(OXTS_FIELDS), "OXTS packet")
    return dict(zip(OXTS_FIELDS, (float(v) for v in vals)))


def write_oxts(path: "os.PathLike[str] | str", packet: Mapping[str, float]) -> None:
    """Write one OXTS packet (all 30 fields required; status fields as integers; atomic)."""
    missing = [f for f in OXTS_FIELDS if f not in packet]
    if missing:
        raise ValueError(f"OXTS packet lacks fields {missing}")
    parts = [str(int(round(packet[f]))) if f in _INT_FIELDS else repr(float(packet[f])) for f in OXTS_FIELDS]
    atomic_write_text(path, [" ".join(parts)])


def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def oxts_to_poses(packets: Sequence[Mapping[str, float]]) -> np.ndarray:
    """Convert OXTS packets to (N,4,4) float64 ``T_w_imu`` with the first pose the identity.

    Conventions (KITTI devkit): Mercator scale ``s = cos(lat0)`` of the first packet;
    ``t = [s*lon*pi*r/180, s*r*log(tan(pi*(90+lat)/360)), alt]`` with r = 6378137 m;
    ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``; poses are then ``inv(T_0) @ T_i``.
    """
    if not packets:
        raise ValueError("oxts_to_poses needs at least one packet")
    scale = math.cos(math.radians(packets[0]["lat"]))
    poses = np.empty((len(packets), 4, 4))
    for i, p in enumerate(packets):
        T = np.eye(4)
        T[:3, :3] = _rotation(p["roll"], p["pitch"], p["yaw"])
        T[0, 3] = scale * p["lon"] * math.pi * EARTH_RADIUS_M / 180.0
        T[1, 3] = scale * EARTH_RADIUS_M * math.log(math.tan(math.pi * (90.0 + p["lat"]) / 360.0))
        T[2, 3] = p["alt"]
        poses[i] = T
    return np.linalg.inv(poses[0]) @ poses
