"""Helpers for the own-footage tests: the real KITTI frames of tests/data as a folder of frames and as videos,
their calibration as a 3x3 text file and as an OpenCV YAML."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Optional, Sequence

import cv2
import numpy as np

SNIPPET = Path(__file__).resolve().parent.parent / "data" / "kitti_odometry_snippet"
S1_FRAMES = SNIPPET / "sequences" / "s1" / "image_0"
#: P0[:, :3] of sequences/s1/calib.txt (KITTI odometry 04-12), 1226x370.
S1_K = np.array([[707.0912, 0.0, 601.8873], [0.0, 707.0912, 183.1104], [0.0, 0.0, 1.0]])
S1_SIZE = (1226, 370)


def frames_folder(folder: Path, source: Path = S1_FRAMES, names: Optional[Sequence[str]] = None) -> Path:
    """Copy the PNGs of ``source`` into ``folder`` (renamed to ``names`` when given)."""
    folder.mkdir(parents=True, exist_ok=True)
    for i, png in enumerate(sorted(source.glob("*.png"))):
        shutil.copy(png, folder / (names[i] if names else png.name))
    return folder


def write_video(path: Path, source: Path = S1_FRAMES, fourcc: str = "mp4v", fps: float = 10.0) -> Path:
    """The PNGs of ``source`` (gray, replicated to 3 channels) as one video, with OpenCV's VideoWriter.

    ``mp4v`` (MPEG-4 part 2 in .mp4) is lossy, as a phone's video; ``FFV1`` (in .avi) is lossless, so its
    frames decode to the PNGs' bytes.
    """
    frames = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in sorted(source.glob("*.png"))]
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    assert writer.isOpened(), f"OpenCV cannot write {fourcc} here"
    for frame in frames:
        writer.write(frame)
    writer.release()
    return path


def write_k_txt(path: Path, K: np.ndarray = S1_K) -> Path:
    """K as three rows of three numbers."""
    path.write_text("\n".join(" ".join(f"{v:.10g}" for v in row) for row in K) + "\n")
    return path


def write_yaml(path: Path, K: np.ndarray = S1_K, dist: Optional[Sequence[float]] = None,
               size: Optional[Sequence[int]] = None) -> Path:
    """An OpenCV calibration file (camera_matrix, distortion_coefficients, image_width/height) via cv2.FileStorage."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if size is not None:
        fs.write("image_width", int(size[0]))
        fs.write("image_height", int(size[1]))
    fs.write("camera_matrix", np.asarray(K, np.float64))
    fs.write("distortion_coefficients", np.asarray(dist if dist is not None else [0.0] * 5, np.float64)[None])
    fs.release()
    return path
