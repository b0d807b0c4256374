"""Image files: reading KITTI PNGs as RGB and writing PNGs atomically.

Conventions: images are uint8 H x W x 3 RGB in memory; grayscale sources are
replicated to 3 channels. Depth PNGs are uint16 (KITTI stores metres x 256).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from savo.errors import file_error
from savo.kitti._io import atomic_write_bytes

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _check_png_complete(path: Path, data: bytes) -> None:
    if data[:8] == _PNG_SIGNATURE and b"IEND" not in data[-12:]:
        raise file_error(path, "PNG is truncated (no IEND chunk at its end)",
                         fix="re-extract or re-download the image")


def decode_image(path: "os.PathLike[str] | str") -> np.ndarray:
    """Read an image as stored: uint8 H x W (gray) or H x W x 3 RGB; DataError if missing, unreadable or truncated.

    16-bit images are scaled to 8 bits (value >> 8); alpha is dropped. Callers that
    only resize or convert a gray frame save the work on three identical channels.
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise file_error(p, "file not found", fix="expected an image (PNG)")
    data = p.read_bytes()
    _check_png_complete(p, data)
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise file_error(p, "cannot be decoded as an image", fix="expected a readable PNG; re-extract it")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise file_error(p, f"has pixel type {img.dtype}", fix="expected an 8- or 16-bit image")
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    if img.ndim == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return img


def as_rgb(image: np.ndarray) -> np.ndarray:
    """uint8 H x W x 3 RGB of a decoded image (a gray H x W frame replicated to 3 channels)."""
    if image.ndim != 2:
        return image
    import cv2

    return cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)  # 10x faster than np.repeat, the same bytes


def read_image(path: "os.PathLike[str] | str") -> np.ndarray:
    """Read an image into uint8 H x W x 3 RGB (gray replicated); DataError if missing, unreadable or truncated.

    16-bit images are scaled to 8 bits (value >> 8).
    """
    return as_rgb(decode_image(path))


def write_png(path: "os.PathLike[str] | str", image: np.ndarray) -> None:
    """Write a PNG atomically: uint8 H x W x 3 RGB, uint8 H x W gray, or uint16 H x W (depth x 256)."""
    import cv2

    img = np.asarray(image)
    if img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR)
    elif not (img.ndim == 2 and img.dtype in (np.uint8, np.uint16)):
        raise ValueError(f"write_png takes uint8 HxWx3 RGB or uint8/uint16 HxW, got {img.dtype} {img.shape}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img))
    if not ok:
        raise OSError(f"OpenCV could not encode {path} as PNG")
    atomic_write_bytes(path, buf.tobytes())


def png_size(path: "os.PathLike[str] | str") -> tuple[int, int]:
    """(W, H) of an image, from the PNG header when possible (no decoding)."""
    p = Path(path)
    if not p.is_file():
        raise file_error(p, "file not found", fix="expected an image (PNG)")
    with open(p, "rb") as fh:
        head = fh.read(24)
    if head[:8] == _PNG_SIGNATURE and head[12:16] == b"IHDR":
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    h, w = read_image(p).shape[:2]
    return w, h
