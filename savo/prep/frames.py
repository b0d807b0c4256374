"""Frame preparation: resize to the stored size and scale the intrinsics to match.

Conventions: sizes are (W, H) pixels; K is 3×3 in pixels of the image it
belongs to. Resizing W×H → W'×H' scales fx, cx by W'/W and fy, cy by H'/H
(DESIGN.md), with no half-pixel shift.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np


def resize_frame(image: np.ndarray, size: Tuple[int, int]) -> np.ndarray:
    """Area-interpolation resize of a uint8 H×W×3 image to ``size`` = (W', H')."""
    import cv2

    if (image.shape[1], image.shape[0]) == tuple(size):
        return np.ascontiguousarray(image)
    return cv2.resize(image, tuple(size), interpolation=cv2.INTER_AREA)


def scale_intrinsics(K: np.ndarray, orig_size: Tuple[int, int], size: Tuple[int, int]) -> np.ndarray:
    """K at ``orig_size`` (W, H) → K at ``size`` (W', H'): rows 0 and 1 scaled by W'/W and H'/H."""
    K = np.array(K, dtype=np.float64)
    K[0] *= size[0] / orig_size[0]
    K[1] *= size[1] / orig_size[1]
    return K


def to_gray(rgb: np.ndarray) -> np.ndarray:
    """uint8 H×W grayscale of a uint8 H×W×3 RGB frame (ITU-R 601 weights, as cv2)."""
    import cv2

    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
