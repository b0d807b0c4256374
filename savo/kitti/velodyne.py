"""Velodyne scans (``velodyne_points/data/*.bin``) and their projection to sparse depth.

Conventions: a scan is (M,4) float32 rows ``x, y, z, reflectance`` in the Velodyne
frame (x forward, y left, z up; metres). Depth maps are metres along the camera z axis,
0 where no return lands.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from savo.errors import file_error
from savo.kitti._io import atomic_write_bytes
from savo.kitti.calib import VELO_TO_CAM_FILE, raw_rect_projection, read_velo_to_cam


def read_velodyne(path: "os.PathLike[str] | str") -> np.ndarray:
    """Read a KITTI ``.bin`` scan into (M,4) float32; DataError if missing or truncated."""
    p = Path(path)
    if not p.is_file():
        raise file_error(p, "file not found", fix="expected a KITTI velodyne scan (.bin of float32 x,y,z,r)")
    size = p.stat().st_size
    if size % 16:
        raise file_error(p, f"has {size} bytes, not a multiple of 16 (the file is truncated)",
                         fix="expected float32 rows of x, y, z, reflectance; re-extract the scan")
    return np.fromfile(p, dtype="<f4").reshape(-1, 4)


def write_velodyne(path: "os.PathLike[str] | str", points: np.ndarray) -> None:
    """Write (M,4) points (x, y, z, reflectance) as a little-endian float32 ``.bin`` (atomic)."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 4:
        raise ValueError(f"velodyne points must be (M,4), got {pts.shape}")
    atomic_write_bytes(path, pts.astype("<f4").tobytes())


def velodyne_depth(points: np.ndarray, calib_dir: "os.PathLike[str] | str", cam: int = 2,
                   shape: tuple[int, int] = (375, 1242), *, matlab_offset: bool = False) -> np.ndarray:
    """Project a scan into rectified camera ``cam`` of a raw date folder; (H,W) float32 depth.

    Uses ``P_rect_0{cam} @ R_rect_00 @ T_cam0_velo`` from ``calib_dir``; keeps points with
    positive depth that land inside ``shape`` = (H, W) and, per pixel, the nearest return.
    This is the ground truth of the KITTI Eigen depth protocol.

    Conventions: by default pixel (u, v) covers ``[u-0.5, u+0.5) x [v-0.5, v+0.5)`` (pixel
    centres at integers, as P_rect defines them), i.e. column ``floor(x + 0.5)``. With
    ``matlab_offset=True`` the column is ``np.round(x) - 1`` (half to even), the shift of the
    published Eigen-split code (a 1-based MATLAB legacy) — use it only to reproduce
    published numbers.
    """
    d = Path(calib_dir)
    P, R_rect = raw_rect_projection(d, cam)
    T_cam0_velo = read_velo_to_cam(d / VELO_TO_CAM_FILE)
    P_velo_to_im = P @ R_rect @ T_cam0_velo
    pts = np.asarray(points, dtype=np.float64)
    hom = np.concatenate([pts[:, :3], np.ones((pts.shape[0], 1))], axis=1)
    proj = hom @ P_velo_to_im.T
    z = proj[:, 2]
    front = z > 0
    proj, z = proj[front], z[front]
    x, y = proj[:, 0] / z, proj[:, 1] / z
    if matlab_offset:
        u, v = np.round(x) - 1, np.round(y) - 1
    else:
        u, v = np.floor(x + 0.5), np.floor(y + 0.5)
    h, w = shape
    inside = (u >= 0) & (v >= 0) & (u < w) & (v < h)
    u, v, z = u[inside].astype(np.int64), v[inside].astype(np.int64), z[inside]
    depth = np.full(h * w, np.inf)
    np.minimum.at(depth, v * w + u, z)
    depth[np.isinf(depth)] = 0.0
    return depth.reshape(h, w).astype(np.float32)
