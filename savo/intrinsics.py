"""Intrinsics of a resized image (numpy or torch, no torch import: prep uses it too).

Conventions (docs/conventions.md, "Intrinsics and resizing"): K is 3×3 in pixels
of the image it is used with, pixel centres at integer coordinates. A resize by
(sx, sy) that maps the image's outer edges onto the new image's outer edges (what
``cv2.resize`` and ``F.interpolate(align_corners=False)`` do, area averaging
included) moves the point at old pixel coordinate u to ``(u + 0.5)·sx − 0.5``.
"""

from __future__ import annotations

from typing import Any

#: rules for the principal point: ``centre`` is exact for edge-aligned resampling; ``plain``
#: (c × s, SfMLearner's) is off by 0.5·(1 − s) px, a direction bias of that over f.
INTRINSICS_RULES = ("centre", "plain")


def scale_intrinsics(K: Any, sx: float, sy: float, rule: str = "centre") -> Any:
    """K (…×3×3, numpy array or torch tensor) for the image resized by (sx, sy); a new array of the same kind.

    fx (and skew) × sx, fy × sy; the principal point by ``rule``: ``centre`` (default)
    ``c' = (c + 0.5)·s − 0.5``, ``plain`` ``c' = c·s``. ValueError for another rule.
    """
    if rule not in INTRINSICS_RULES:
        raise ValueError(f"intrinsics rule must be one of {', '.join(INTRINSICS_RULES)}, got {rule!r}")
    out = K.clone() if hasattr(K, "clone") else K.copy()  # torch tensor or numpy array
    out[..., 0, :] = out[..., 0, :] * sx
    out[..., 1, :] = out[..., 1, :] * sy
    if rule == "centre":
        out[..., 0, 2] = out[..., 0, 2] + 0.5 * sx - 0.5
        out[..., 1, 2] = out[..., 1, 2] + 0.5 * sy - 0.5
    return out
