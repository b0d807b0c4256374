"""The rays of a view and the ids of what they hit, shared by the caster and the shader.

Conventions: pixel (u, v) is the ray through the integer image coordinates
(u, v), direction ``R K^-1 (u, v, 1)`` in the world. A ray is its unit
horizontal direction (dx, dy) and its ``slope`` (dz per horizontal metre): a
point on it at horizontal distance t is ``C + t (dx, dy, slope)``, at depth
``t / L`` along the camera z axis (L the horizontal length of
``R K^-1 (u, v, 1)``). Nothing within ``MAX_RANGE`` horizontal metres is sky.
Shapes: every per-pixel array is (H, W).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_RANGE = 150.0       # horizontal range of the rays, m; beyond is sky
GROUND = -1             # ``box`` of a pixel that sees the ground
SKY = -2                # ``box`` of a pixel that sees nothing
# face ids: 0 / 1 side faces with normal along a box's a1 / a2 axis, 2 top plane, 3 ground, 4 bottom plane
FACE_TOP, FACE_GROUND, FACE_BOTTOM = 2, 3, 4


@dataclass
class Rays:
    """Per-pixel ray geometry of one view ((H, W) arrays) and the camera centre C (3,)."""
    C: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    slope: np.ndarray
    L: np.ndarray


def camera_rays(T_w_c: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> Rays:
    """The rays of every pixel of a ``size`` (W, H) view from pose ``T_w_c`` (4×4) with intrinsics ``K``."""
    W, H = size
    R = np.asarray(T_w_c, np.float64)[:3, :3]
    xu = (np.arange(W) - K[0, 2]) / K[0, 0]
    yv = (np.arange(H) - K[1, 2]) / K[1, 1]
    D = R[:, 0] * xu[None, :, None] + R[:, 1] * yv[:, None, None] + R[:, 2]
    L = np.hypot(D[..., 0], D[..., 1])
    return Rays(np.asarray(T_w_c, np.float64)[:3, 3].copy(), D[..., 0] / L, D[..., 1] / L, D[..., 2] / L, L)
