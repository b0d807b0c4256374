"""SE(3) algebra, pinhole projection and differentiable inverse warping (torch, batched).

Every function works on any device and floating dtype, is differentiable, and
builds its pixel grids on the fly (nothing is cached between calls).

Conventions
-----------
- ``T_a_b`` is a 4×4 rigid transform mapping points from frame b into frame a.
- Pose vectors hold 6 numbers: translation (x, y, z) then an axis-angle
  rotation vector (radians); ``pose_vec_to_mat`` builds ``[R(w) | t]``.
- Camera frame: x right, y down, z forward; depth is metres along z.
- Pixel coordinates: (u, v) = (column, row), the centre of pixel (i, j) is at
  the integer coordinate (u=j, v=i). ``inverse_warp`` therefore samples with
  ``grid_sample(..., align_corners=True)``, which maps -1/+1 to the centres of
  the first/last pixel, matching this convention exactly.
- ``K`` is 3×3 in pixels of the image it is used with.
- Precision: every torch function here runs with autocast off, in float32 for
  half/bfloat16 inputs (see ``full_precision``), so mixed-precision training
  does not round pixel coordinates.

What comes from where: the Rodrigues formula and its log map are written
here (with Taylor expansions near zero angle so that both the values and the
gradients stay finite at the identity, which is where visual-odometry poses
live); the warp is written here so that the valid mask (inside the source
image *and* in front of the camera) and the pixel convention are explicit.
torch's ``grid_sample`` does the bilinear sampling.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Tuple, TypeVar

import numpy as np
import torch
import torch.nn.functional as F

from savo.intrinsics import scale_intrinsics  # noqa: F401  (re-exported: part of savo.geometry's API)

Array = TypeVar("Array", np.ndarray, torch.Tensor)

_SMALL_ANGLE2 = 1e-6  # squared angle (rad²) below which Taylor series are used
_LOW = (torch.float16, torch.bfloat16)
F_ = TypeVar("F_", bound=Callable[..., Any])


def full_precision(fn: F_) -> F_:
    """Run ``fn`` with autocast off and half/bfloat16 tensor arguments promoted to float32.

    Pixel coordinates of a 416-wide image need more than bfloat16's 8 mantissa
    bits, and autocast would run every ``@`` here in low precision; so geometry
    is always computed in float32 (or float64 when given float64).
    """
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        dev = next((a.device.type for a in args if isinstance(a, torch.Tensor)), "cpu")
        args = tuple(a.float() if isinstance(a, torch.Tensor) and a.dtype in _LOW else a for a in args)
        with torch.autocast(dev, enabled=False):
            return fn(*args, **kwargs)
    return wrapper  # type: ignore[return-value]


def _skew(w: torch.Tensor) -> torch.Tensor:
    """Skew-symmetric matrices [w]_x for w of shape ...×3 (so that [w]_x v = w × v)."""
    zero = torch.zeros_like(w[..., 0])
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    return torch.stack([zero, -wz, wy, wz, zero, -wx, -wy, wx, zero], dim=-1).reshape(w.shape[:-1] + (3, 3))


@full_precision
def axis_angle_to_rotation(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ...×3×3 from axis-angle vectors ...×3 (radians), Rodrigues' formula.

    R = I + a [w]_x + b [w]_x², a = sin θ / θ, b = (1 − cos θ) / θ², with
    Taylor series for θ² < 1e-6 so values and gradients are exact at θ = 0.
    """
    theta2 = (w * w).sum(-1, keepdim=True)[..., None]  # ...×1×1
    small = theta2 < _SMALL_ANGLE2
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta_safe = theta2_safe.sqrt()
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta_safe) / theta_safe)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta_safe)) / theta2_safe)
    k = _skew(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand_as(k)
    return eye + a * k + b * (k @ k)


@full_precision
def rotation_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """Axis-angle vectors ...×3 (radians, angle in [0, π]) from rotation matrices ...×3×3.

    Uses θ = atan2(sin θ, cos θ) from the antisymmetric part and the trace, and
    w = θ / (2 sin θ) · vee(R − Rᵀ) with a Taylor series near θ = 0; for
    θ close to π (sin θ ≈ 0, cos θ < 0) the axis comes from the symmetric part.
    """
    vee = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    cos = ((R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0) * 0.5).clamp(-1.0, 1.0)[..., None]
    sin2 = (vee * vee).sum(-1, keepdim=True) * 0.25
    sin = sin2.clamp_min(1e-30).sqrt()
    theta = torch.atan2(sin, cos)
    small = sin2 < _SMALL_ANGLE2
    sin_safe = torch.where(small, torch.ones_like(sin), sin)
    # θ / sin θ = 1 + θ²/6 + ...; for small sin and cos > 0, θ ≈ sin θ.
    factor = torch.where(small, 1.0 + sin2 / 6.0, theta / sin_safe)
    w = 0.5 * factor * vee
    # Near π: R + Rᵀ = 2 cos θ I + 2 (1 − cos θ) n nᵀ; take the best-conditioned column.
    near_pi = small & (cos < 0)
    if bool(near_pi.any()):
        sym = 0.5 * (R + R.transpose(-1, -2)) - cos[..., None] * torch.eye(3, dtype=R.dtype, device=R.device)
        diag = torch.diagonal(sym, dim1=-2, dim2=-1)
        j = diag.argmax(-1, keepdim=True)
        col = torch.gather(sym, -1, j[..., None].expand(sym.shape[:-1] + (1,)))[..., 0]
        n = col / col.norm(dim=-1, keepdim=True).clamp_min(1e-30)
        # Fix the sign of n with the (small but signed) antisymmetric part.
        sign = torch.where((n * vee).sum(-1, keepdim=True) < 0, -torch.ones_like(cos), torch.ones_like(cos))
        w = torch.where(near_pi, sign * n * theta, w)
    return w


@full_precision
def pose_vec_to_mat(vec: torch.Tensor) -> torch.Tensor:
    """SE(3) matrices ...×4×4 from pose vectors ...×6 (translation then axis-angle, radians)."""
    R = axis_angle_to_rotation(vec[..., 3:])
    t = vec[..., :3, None]
    top = torch.cat([R, t], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


@full_precision
def mat_to_pose_vec(T: torch.Tensor) -> torch.Tensor:
    """Pose vectors ...×6 (translation then axis-angle, radians) from SE(3) matrices ...×4×4."""
    return torch.cat([T[..., :3, 3], rotation_to_axis_angle(T[..., :3, :3])], dim=-1)


@full_precision
def invert_se3(T: torch.Tensor) -> torch.Tensor:
    """Inverse of rigid transforms ...×4×4: [Rᵀ | −Rᵀ t] (T_a_b → T_b_a)."""
    Rt = T[..., :3, :3].transpose(-1, -2)
    t = -(Rt @ T[..., :3, 3:])
    top = torch.cat([Rt, t], dim=-1)
    return torch.cat([top, T[..., 3:, :]], dim=-2)


@full_precision
def compose(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Composition ``a @ b`` of transforms ...×4×4 (T_x_y @ T_y_z = T_x_z)."""
    return a @ b


def pixel_grid(height: int, width: int, *, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """Homogeneous pixel coordinates 3×H×W: (u, v, 1), pixel centres at integers."""
    v, u = torch.meshgrid(torch.arange(height, dtype=dtype, device=device),
                          torch.arange(width, dtype=dtype, device=device), indexing="ij")
    return torch.stack([u, v, torch.ones_like(u)], dim=0)


@full_precision
def backproject(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Camera points B×3×H×W (metres) of every pixel of ``depth`` B×1×H×W with intrinsics K B×3×3."""
    b, _, h, w = depth.shape
    pix = pixel_grid(h, w, dtype=depth.dtype, device=depth.device).reshape(1, 3, h * w)
    rays = torch.linalg.inv(K.to(depth.dtype)) @ pix  # B×3×HW, z = 1
    return rays.reshape(b, 3, h, w) * depth


@full_precision
def project(points: torch.Tensor, K: torch.Tensor, eps: float = 1e-7) -> Tuple[torch.Tensor, torch.Tensor]:
    """Pixel coordinates B×H×W×2 (u, v) and depth z B×1×H×W of camera points B×3×H×W.

    Points with z ≤ eps are divided by eps (their pixels are meaningless; the
    caller masks them out with ``z > 0``).
    """
    b, _, h, w = points.shape
    p = (K.to(points.dtype) @ points.reshape(b, 3, h * w)).reshape(b, 3, h, w)
    z = p[:, 2:3]
    uv = p[:, :2] / z.clamp_min(eps)
    return uv.permute(0, 2, 3, 1), points[:, 2:3]


@full_precision
def transform_points(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Apply transforms T B×4×4 to points B×3×H×W."""
    b, _, h, w = points.shape
    flat = points.reshape(b, 3, h * w)
    out = T[:, :3, :3].to(points.dtype) @ flat + T[:, :3, 3:].to(points.dtype)
    return out.reshape(b, 3, h, w)


@full_precision
def warp_grid(tgt_depth: torch.Tensor, T_src_tgt: torch.Tensor, K: torch.Tensor,
              size: Tuple[int, int]) -> Tuple[torch.Tensor, torch.Tensor]:
    """Where each target pixel samples a source image of ``size`` = (h, w): the grid :func:`inverse_warp` uses.

    Args:
        tgt_depth: target depth B×1×H×W (metres along z).
        T_src_tgt: B×4×4, maps target-camera points into the source camera.
        K: B×3×3 intrinsics of both images (pixels of the source's h×w).
        size: (h, w) of the source image.

    Returns:
        ``(grid, valid)``: grid B×H×W×2, the source positions normalised for
        ``F.grid_sample(..., align_corners=True)`` (−1 and 1 at the centres of the
        first and last pixels); valid B×1×H×W float, as in :func:`inverse_warp`.
    """
    h, w = size
    pts_src = transform_points(T_src_tgt, backproject(tgt_depth, K))
    uv, z = project(pts_src, K)
    u, v = uv[..., 0], uv[..., 1]
    tol = 1e-3  # px: keeps the border pixels of an identity warp despite round-off
    valid = (z[:, 0] > 1e-3) & (u >= -tol) & (u <= w - 1 + tol) & (v >= -tol) & (v <= h - 1 + tol)
    grid = torch.stack([2.0 * u / max(w - 1, 1) - 1.0, 2.0 * v / max(h - 1, 1) - 1.0], dim=-1)
    return grid, valid[:, None].to(tgt_depth.dtype)


def sample_at(images: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Bilinear samples of ``images`` (B×C×H×W) at ``grid`` (B×H'×W'×2 from :func:`warp_grid`), zeros outside."""
    return F.grid_sample(images, grid.to(images.dtype), mode="bilinear", padding_mode="zeros", align_corners=True)


@full_precision
def inverse_warp(src: torch.Tensor, tgt_depth: torch.Tensor, T_src_tgt: torch.Tensor,
                 K: torch.Tensor, with_grid: bool = False):
    """Synthesize the target view by sampling the source image at the target's projected pixels.

    Args:
        src: source image B×C×H×W.
        tgt_depth: target depth B×1×H×W (metres along z).
        T_src_tgt: B×4×4, maps target-camera points into the source camera.
        K: B×3×3 intrinsics of both images (pixels of this H×W).
        with_grid: also return the sampling grid (:func:`warp_grid`).

    Returns:
        ``(warped, valid)``, or ``(warped, valid, grid)`` with ``with_grid``: warped
        B×C×H×W (bilinear, zeros outside) and valid B×1×H×W float, 1 where the
        target pixel lands in front of the source camera and inside the source
        image (pixel centres from 0 to W−1, H−1, with a 1e-3 px tolerance for
        round-off).

    Conventions: see the module docstring (align_corners=True sampling).
    """
    grid, valid = warp_grid(tgt_depth, T_src_tgt, K, tuple(src.shape[-2:]))
    warped = sample_at(src, grid)
    valid = valid.to(src.dtype)
    return (warped, valid, grid) if with_grid else (warped, valid)


def subpixel_shift(images: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """Bilinear resampling of each image at its pixel centres moved by a sub-pixel shift.

    Args:
        images: N×C×H×W.
        shift: N×2 ``(dx, dy)`` in pixels, each in [0, 1].

    Returns:
        N×C×H×W: ``out[y, x]`` is the bilinear sample at ``(x + dx, y + dy)``, the last
        column and row repeated beyond the border. It carries the interpolation blur that
        :func:`inverse_warp` puts on a view sampled at fractional positions.

    Conventions: pixel centres at integer coordinates, as in :func:`inverse_warp`.
    """
    if images.dim() != 4 or shift.shape != (images.shape[0], 2):
        raise ValueError(f"subpixel_shift needs N×C×H×W images and N×2 shifts, got {tuple(images.shape)} "
                         f"and {tuple(shift.shape)}")
    padded = F.pad(images, (0, 1, 0, 1), mode="replicate")
    dx = shift[:, 0].to(images.dtype).view(-1, 1, 1, 1)
    dy = shift[:, 1].to(images.dtype).view(-1, 1, 1, 1)
    top = (1 - dx) * padded[..., :-1, :-1] + dx * padded[..., :-1, 1:]
    bottom = (1 - dx) * padded[..., 1:, :-1] + dx * padded[..., 1:, 1:]
    return (1 - dy) * top + dy * bottom
