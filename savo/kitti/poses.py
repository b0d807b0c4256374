"""KITTI odometry pose files (``poses/NN.txt``): one 3x4 ``T_w_c`` per row.

Conventions: row i holds the 12 numbers of the top 3x4 of ``T_w_c`` (camera i to
world, the world being the first camera), row-major, as in the KITTI devkit.
Translations are in metres.
"""

from __future__ import annotations

import os

import numpy as np

from savo.errors import file_error
from savo.kitti._io import atomic_write_text, parse_floats, read_lines, format_row


def read_poses(path: "os.PathLike[str] | str") -> np.ndarray:
    """Read a KITTI pose file into an (N,4,4) float64 array of ``T_w_c``.

    Blank lines (e.g. a trailing newline, or its absence) are accepted; a row with
    other than 12 numbers is a DataError naming the line.
    """
    lines = read_lines(path, "a KITTI pose file (12 numbers per row)")
    rows = []
    for i, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        rows.append(parse_floats(path, i, line.split(), 12, "pose row"))
    if not rows:
        raise file_error(path, "holds no poses", fix="expected rows of 12 numbers (3x4 T_w_c)")
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = np.stack(rows).reshape(-1, 3, 4)
    return poses


def write_poses(path: "os.PathLike[str] | str", poses: np.ndarray, precision: int = 9) -> None:
    """Write (N,4,4) or (N,3,4) ``T_w_c`` poses as KITTI rows of 12 ``%e`` numbers (atomic).

    ``precision`` is the number of digits after the decimal point (KITTI's own files use 6).
    """
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] not in ((4, 4), (3, 4)):
        raise ValueError(f"poses must be (N,4,4) or (N,3,4), got {arr.shape}")
    atomic_write_text(path, [format_row(p[:3, :].ravel(), precision) for p in arr])
