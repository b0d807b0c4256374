"""Frame preparation: resize to the stored size and scale the intrinsics to match.

Conventions: sizes are (W, H) pixels; K is 3×3 in pixels of the image it
belongs to. Resizing W×H → W'×H' scales fx by W'/W and fy by H'/H and moves
the principal point by the pixel-centre rule ``(c + 0.5)·s − 0.5``
(docs/conventions.md, "Intrinsics and resizing").
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

from savo.intrinsics import scale_intrinsics as rescale


def resize_frame(image: np.ndarray, size: Tuple[int, int]) -> np.ndarray:
    """Area-interpolation resize of a uint8 H×W×3 (or H×W gray) image to ``size`` = (W', H')."""
    import cv2

    if (image.shape[1], image.shape[0]) == tuple(size):
        return np.ascontiguousarray(image)
    return cv2.resize(image, tuple(size), interpolation=cv2.INTER_AREA)


def scale_intrinsics(K: np.ndarray, orig_size: Tuple[int, int], size: Tuple[int, int]) -> np.ndarray:
    """K at ``orig_size`` (W, H) → K of the frame INTER_AREA-resized to ``size`` (W', H').

    fx × W'/W, fy × H'/H, principal point by the pixel-centre rule ``(c + 0.5)·s − 0.5``
    (:func:`savo.intrinsics.scale_intrinsics`; docs/conventions.md).
    """
    return rescale(np.array(K, dtype=np.float64), size[0] / orig_size[0], size[1] / orig_size[1])


def to_gray(rgb: np.ndarray) -> np.ndarray:
    """uint8 H×W grayscale of a uint8 H×W×3 RGB frame (ITU-R 601 weights, as cv2)."""
    import cv2

    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def load_frame(path, size: Tuple[int, int]) -> Tuple[np.ndarray, np.ndarray]:
    """(uint8 H'×W'×3 RGB, uint8 H'×W' gray) of an image file at ``size`` = (W', H').

    A gray source is resized on its one channel and replicated afterwards: the
    same bytes as resizing three identical channels (INTER_AREA treats channels
    alike, and RGB→gray of equal channels returns the value), at a third of the
    cost; it is what makes prep of KITTI's gray odometry frames cheap.
    """
    from savo.kitti import as_rgb, decode_image

    small = resize_frame(decode_image(path), size)
    return (as_rgb(small), small) if small.ndim == 2 else (small, to_gray(small))
