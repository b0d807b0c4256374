"""Exact optical flow of a static scene from depth and camera poses.

Conventions (docs/conventions.md): ``flow`` (H, W, 2) float32, (du, dv) in pixels,
moves pixel p of frame t to p + flow in frame t+1. Pixel (u, v) is the ray
K^-1 (u, v, 1). Poses are ``T_w_c`` (camera-to-world). Pixels with depth 0
(sky) are points at infinity: their flow is that of the rotation alone.
"""

from __future__ import annotations

import numpy as np


def gt_flow(depth_t: np.ndarray, T_w_c_t: np.ndarray, T_w_c_t1: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Flow from frame t to frame t+1 given frame t's depth (m along z, 0 = infinitely far)."""
    H, W = depth_t.shape
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T          # (H, W, 3), z = 1
    T = np.linalg.inv(np.asarray(T_w_c_t1, np.float64)) @ np.asarray(T_w_c_t, np.float64)   # T_t1_t
    d = depth_t.astype(np.float64)[..., None]
    far = d[..., 0] <= 0
    X = rays @ T[:3, :3].T + np.where(far[..., None], 0.0, T[:3, 3] / np.where(far, 1.0, d[..., 0])[..., None])
    # X is the point in frame t+1 divided by its depth in frame t; the division cancels in projection
    p = X @ np.asarray(K, np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        u1 = p[..., 0] / p[..., 2]
        v1 = p[..., 1] / p[..., 2]
    return np.stack([u1 - u, v1 - v], -1).astype(np.float32)
