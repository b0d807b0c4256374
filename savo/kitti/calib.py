"""KITTI calibration files: odometry ``calib.txt`` and the raw date-folder files
``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt``, ``calib_imu_to_velo.txt``.

Conventions: ``T_a_b`` (4x4 float64) maps points from frame b into frame a; metres.
``P0..P3`` / ``P_rect_0X`` are 3x4 projections from the rectified camera-0 frame
into the pixels of camera X (pixel centres at integer coordinates). Odometry ``Tr`` is
``T_cam0_velo``; raw ``R``/``T`` pairs become 4x4 with ``[R T; 0 0 0 1]``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping

import numpy as np

from savo.errors import file_error
from savo.kitti._io import atomic_write_text, format_row, parse_floats, parse_key_values, read_lines

ODOMETRY_KEYS = ("P0", "P1", "P2", "P3", "Tr")
CAM_TO_CAM_FILE = "calib_cam_to_cam.txt"
VELO_TO_CAM_FILE = "calib_velo_to_cam.txt"
IMU_TO_VELO_FILE = "calib_imu_to_velo.txt"

_CAM_SHAPES = {"S": (2,), "K": (3, 3), "D": (5,), "R": (3, 3), "T": (3,),
               "S_rect": (2,), "R_rect": (3, 3), "P_rect": (3, 4)}


def _to_4x4(values12: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :] = values12.reshape(3, 4)
    return T


def rt_to_4x4(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Build a 4x4 rigid transform from a 3x3 rotation and a 3-vector translation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64).reshape(3, 3)
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def read_odometry_calib(path: "os.PathLike[str] | str") -> dict[str, np.ndarray]:
    """Read an odometry ``calib.txt``: any subset of ``P0..P3`` (3x4) and ``Tr`` (4x4 T_cam0_velo).

    Other keys are ignored. A present key with other than 12 numbers, or a file with
    none of the keys, is a DataError naming the file (and line).
    """
    entries = parse_key_values(path, read_lines(path, "a KITTI odometry calib.txt (P0..P3, Tr lines)"))
    out: dict[str, np.ndarray] = {}
    for key in ODOMETRY_KEYS:
        if key in entries:
            line_no, text = entries[key]
            vals = parse_floats(path, line_no, text.split(), 12, f"key {key}")
            out[key] = _to_4x4(vals) if key == "Tr" else vals.reshape(3, 4)
    if not out:
        raise file_error(path, "holds none of the keys P0, P1, P2, P3, Tr",
                         fix="expected lines such as 'P0: <12 numbers>'")
    return out


def write_odometry_calib(path: "os.PathLike[str] | str", calib: Mapping[str, np.ndarray]) -> None:
    """Write an odometry ``calib.txt`` from ``{"P0".."P3": 3x4, "Tr": 4x4 or 3x4}`` (atomic, %.12e)."""
    lines = []
    for key in ODOMETRY_KEYS:
        if key in calib:
            lines.append(f"{key}: " + format_row(np.asarray(calib[key], dtype=np.float64)[:3, :4].ravel(), 12))
    atomic_write_text(path, lines)


def _shape_of(key: str) -> tuple[int, ...] | None:
    base, sep, cam = key.rpartition("_")
    if sep and len(cam) == 2 and cam.isdigit():
        return _CAM_SHAPES.get(base)
    return None


def read_cam_to_cam(path: "os.PathLike[str] | str") -> dict[str, "np.ndarray | str"]:
    """Read a raw ``calib_cam_to_cam.txt``.

    Camera keys are reshaped: ``S_xx, S_rect_xx`` (2,), ``K_xx, R_xx, R_rect_xx`` 3x3,
    ``D_xx`` (5,), ``T_xx`` (3,), ``P_rect_xx`` 3x4. ``calib_time`` stays a string; other
    numeric keys (``corner_dist``) are 1-D arrays. A wrong count is a DataError naming key and line.
    """
    entries = parse_key_values(path, read_lines(path, "a KITTI raw calib_cam_to_cam.txt"))
    out: dict[str, np.ndarray | str] = {}
    for key, (line_no, text) in entries.items():
        if key == "calib_time":
            out[key] = text
            continue
        shape = _shape_of(key)
        expected = int(np.prod(shape)) if shape else None
        vals = parse_floats(path, line_no, text.split(), expected, f"key {key}")
        out[key] = vals.reshape(shape) if shape else vals
    return out


def write_cam_to_cam(path: "os.PathLike[str] | str", calib: Mapping[str, "np.ndarray | str"]) -> None:
    """Write a raw ``calib_cam_to_cam.txt`` (keys in the given order, %e with 6 decimals, atomic)."""
    lines = []
    for key, value in calib.items():
        if isinstance(value, str):
            lines.append(f"{key}: {value}")
        else:
            lines.append(f"{key}: " + format_row(np.asarray(value, dtype=np.float64).ravel()))
    atomic_write_text(path, lines)


def require(calib: Mapping[str, object], key: str, path: "os.PathLike[str] | str") -> np.ndarray:
    """Return ``calib[key]`` or raise a DataError naming the file and the missing key."""
    if key not in calib:
        raise file_error(path, f"key {key} is missing", fix=f"expected a line '{key}: <numbers>'")
    return calib[key]  # type: ignore[return-value]


def _read_rt(path: "os.PathLike[str] | str", what: str) -> np.ndarray:
    entries = parse_key_values(path, read_lines(path, what))
    parts = {}
    for key, count in (("R", 9), ("T", 3)):
        if key not in entries:
            raise file_error(path, f"key {key} is missing", fix=f"expected a line '{key}: <{count} numbers>'")
        line_no, text = entries[key]
        parts[key] = parse_floats(path, line_no, text.split(), count, f"key {key}")
    return rt_to_4x4(parts["R"], parts["T"])


def _write_rt(path: "os.PathLike[str] | str", T: np.ndarray, extra: list[str]) -> None:
    T = np.asarray(T, dtype=np.float64)
    atomic_write_text(path, ["calib_time: written by savo",
                             "R: " + format_row(T[:3, :3].ravel()),
                             "T: " + format_row(T[:3, 3])] + extra)


def read_velo_to_cam(path: "os.PathLike[str] | str") -> np.ndarray:
    """Read ``calib_velo_to_cam.txt`` into 4x4 ``T_cam0_velo`` (unrectified camera 0)."""
    return _read_rt(path, "a KITTI raw calib_velo_to_cam.txt (R: and T: lines)")


def write_velo_to_cam(path: "os.PathLike[str] | str", T: np.ndarray) -> None:
    """Write 4x4 ``T_cam0_velo`` as ``calib_velo_to_cam.txt`` (atomic)."""
    _write_rt(path, T, ["delta_f: " + format_row([0.0, 0.0]), "delta_c: " + format_row([0.0, 0.0])])


def read_imu_to_velo(path: "os.PathLike[str] | str") -> np.ndarray:
    """Read ``calib_imu_to_velo.txt`` into 4x4 ``T_velo_imu``."""
    return _read_rt(path, "a KITTI raw calib_imu_to_velo.txt (R: and T: lines)")


def write_imu_to_velo(path: "os.PathLike[str] | str", T: np.ndarray) -> None:
    """Write 4x4 ``T_velo_imu`` as ``calib_imu_to_velo.txt`` (atomic)."""
    _write_rt(path, T, [])


def projection_offset(P: np.ndarray) -> np.ndarray:
    """4x4 ``T_camX_rect0`` encoded by a 3x4 rectified projection ``P = K [I | t]``.

    ``t = inv(K) @ P[:, 3]``; for KITTI this is mainly the stereo baseline along x.
    """
    P = np.asarray(P, dtype=np.float64)
    T = np.eye(4)
    T[:3, 3] = np.linalg.solve(P[:, :3], P[:, 3])
    return T


def raw_rect_projection(date_dir: "os.PathLike[str] | str", cam: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Return (``P_rect_0{cam}`` 3x4, ``R_rect_00`` as 4x4) of a raw date folder."""
    path = Path(date_dir) / CAM_TO_CAM_FILE
    c2c = read_cam_to_cam(path)
    P = require(c2c, f"P_rect_0{cam}", path)
    R_rect = np.eye(4)
    R_rect[:3, :3] = require(c2c, "R_rect_00", path)
    return P, R_rect


def raw_T_cam_imu(date_dir: "os.PathLike[str] | str", cam: int = 2) -> np.ndarray:
    """4x4 ``T_camX_imu``: maps IMU (OXTS) points into the rectified frame of camera ``cam``.

    Conventions: ``T_camX_imu = T_camX_rect0 @ R_rect_00 @ T_cam0_velo @ T_velo_imu``, where
    ``T_camX_rect0`` is the offset encoded in ``P_rect_0X`` (see :func:`projection_offset`).
    """
    d = Path(date_dir)
    P, R_rect = raw_rect_projection(d, cam)
    T_cam0_velo = read_velo_to_cam(d / VELO_TO_CAM_FILE)
    T_velo_imu = read_imu_to_velo(d / IMU_TO_VELO_FILE)
    return projection_offset(P) @ R_rect @ T_cam0_velo @ T_velo_imu
