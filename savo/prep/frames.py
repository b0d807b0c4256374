"""Frame preparation: read a task's frames, undistort and resize them to the stored size, and scale K to match.

A task's frames are an :class:`ImageFiles` (one image file each: KITTI's PNGs,
a folder of your own frames) or a :class:`VideoFrames` (frames of one video);
both are small and picklable, and ``reader()`` gives what a worker loads them
with, in order: ``load(i, size) -> (rgb, gray)``, then ``close()``.

Conventions: sizes are (W, H) pixels; K is 3×3 in pixels of the image it
belongs to. Resizing W×H → W'×H' scales fx by W'/W and fy by H'/H and moves
the principal point by the pixel-centre rule ``(c + 0.5)·s − 0.5``
(docs/conventions.md, "Intrinsics and resizing").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Tuple

import numpy as np

from savo.errors import file_error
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
    from savo.kitti import decode_image

    return prepare_frame(decode_image(path), size)


def prepare_frame(image: np.ndarray, size: Tuple[int, int], maps=None) -> Tuple[np.ndarray, np.ndarray]:
    """(uint8 H'×W'×3 RGB, uint8 H'×W' gray) of a decoded image (RGB or gray) at ``size`` = (W', H'),
    undistorted first with the ``cv2.remap`` maps ``maps`` when given (bilinear)."""
    import cv2

    from savo.kitti import as_rgb

    if maps is not None:
        image = cv2.remap(image, maps[0], maps[1], cv2.INTER_LINEAR)
    small = resize_frame(image, size)
    return (as_rgb(small), small) if small.ndim == 2 else (small, to_gray(small))


def _check_size(image: np.ndarray, expect: Optional[Tuple[int, int]], where: str) -> None:
    if expect is not None and (image.shape[1], image.shape[0]) != tuple(expect):
        raise file_error(where, f"is a {image.shape[1]}x{image.shape[0]} frame in a sequence of "
                         f"{expect[0]}x{expect[1]} ones", fix="give every frame of a sequence the same size")


@dataclass(frozen=True)
class ImageFiles:
    """Frames stored one per image file. ``intrinsics`` (a :class:`savo.calibration.Intrinsics`) with
    distortion undistorts them; ``expect`` (W, H), when given, is the size every frame must have."""

    paths: Tuple[Path, ...]
    intrinsics: object = None
    expect: Optional[Tuple[int, int]] = None

    def __len__(self) -> int:
        return len(self.paths)

    def reader(self) -> "_FileReader":
        return _FileReader(self)


class _FileReader:
    def __init__(self, frames: ImageFiles) -> None:
        self.frames = frames
        intr = frames.intrinsics
        self.maps = intr.undistort_maps() if intr is not None and intr.distorted else None

    def load(self, i: int, size: Tuple[int, int]) -> Tuple[np.ndarray, np.ndarray]:
        if self.maps is None and self.frames.expect is None:
            return load_frame(self.frames.paths[i], size)
        from savo.kitti import decode_image

        image = decode_image(self.frames.paths[i])
        _check_size(image, self.frames.expect, self.frames.paths[i])
        return prepare_frame(image, size, self.maps)

    def close(self) -> None:
        pass


@dataclass(frozen=True)
class VideoFrames:
    """Frames ``numbers`` (increasing) of the video ``path``, which declares ``declared`` frames;
    ``intrinsics`` as for :class:`ImageFiles`."""

    path: Path
    numbers: Tuple[int, ...]
    declared: int
    intrinsics: object = None

    def __len__(self) -> int:
        return len(self.numbers)

    def reader(self) -> "_VideoReader":
        from savo.media import VideoReader

        return _VideoReader(self, VideoReader(self.path, self.declared))


class _VideoReader:
    def __init__(self, frames: VideoFrames, video) -> None:
        self.frames, self.video = frames, video
        intr = frames.intrinsics
        self.maps = intr.undistort_maps() if intr is not None and intr.distorted else None
        self.expect = intr.size if intr is not None else None

    def load(self, i: int, size: Tuple[int, int]) -> Tuple[np.ndarray, np.ndarray]:
        n = self.frames.numbers[i]
        image = self.video.read(n)
        _check_size(image, self.expect, f"{self.frames.path}, frame {n}")
        return prepare_frame(image, size, self.maps)

    def close(self) -> None:
        self.video.close()
