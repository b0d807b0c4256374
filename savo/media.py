"""Your own footage on disk: folders of frames and video files, read and written with OpenCV.

Conventions: frames are uint8 H×W×3 RGB (or H×W gray, as decoded); frame
numbers count from 0 in decoding order (a folder: natural name order, so
``img2.png`` comes before ``img10.png``); sizes are (W, H). Video is read with
``cv2.VideoCapture`` (OpenCV's FFmpeg) and written with ``cv2.VideoWriter``;
every error names the file and the fix, and a video written here appears
under its final name only when whole.
"""

from __future__ import annotations

import os
import re
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, List, Optional, Sequence, Tuple

import numpy as np

from savo.errors import DataError, file_error

#: File suffixes read as frames (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")
#: File suffixes read as videos (case-insensitive).
VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm")
#: FourCC written for each video suffix: MPEG-4 part 2 and Motion JPEG, which every opencv-python build encodes.
WRITE_FOURCC = {".mp4": "mp4v", ".mov": "mp4v", ".m4v": "mp4v", ".avi": "MJPG", ".mkv": "MJPG"}
#: How to make a video OpenCV reads, and how to get frames from one it does not.
REENCODE = ("re-encode it with `ffmpeg -i {name} -c:v libx264 -pix_fmt yuv420p fixed.mp4`, or extract its frames "
            "with `ffmpeg -i {name} frames/%06d.png` and use --layout frames")


def natural_key(path: "Path | str") -> Tuple:
    """Sort key of a file name with its digit runs compared as numbers (``img2`` before ``img10``)."""
    return tuple((0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", Path(path).name))


def is_image(path: Path) -> bool:
    """Whether ``path`` has one of :data:`IMAGE_SUFFIXES`."""
    return path.suffix.lower() in IMAGE_SUFFIXES


def is_video(path: Path) -> bool:
    """Whether ``path`` has one of :data:`VIDEO_SUFFIXES`."""
    return path.suffix.lower() in VIDEO_SUFFIXES


def list_files(folder: "Path | str", keep) -> Tuple[List[Path], List[Path]]:
    """(files of ``folder`` for which ``keep(path)``, the other files), both in natural order; hidden files skipped."""
    files = sorted((p for p in Path(folder).iterdir() if p.is_file() and not p.name.startswith(".")),
                   key=natural_key)
    return [p for p in files if keep(p)], [p for p in files if not keep(p)]


# --------------------------------------------------------------------------- reading video
@dataclass(frozen=True)
class VideoInfo:
    """What a video holds: ``frames`` (the count its container declares), ``fps`` (None when it states
    none) and ``size`` (W, H) of its decoded frames (rotation metadata applied, as OpenCV decodes)."""

    path: Path
    frames: int
    fps: Optional[float]
    size: Tuple[int, int]


def _capture(path: Path):
    """An open cv2.VideoCapture of ``path``; DataError naming it and the fix when OpenCV cannot open it."""
    # FFmpeg's own log (one line per damaged macroblock) is silenced unless the user set it: the errors
    # here say what is wrong in one sentence. It is read when OpenCV first opens a video in this process.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    import cv2

    if not path.is_file():
        raise file_error(path, "video file not found", fix="give the path of an .mp4, .mov or .avi file")
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if not cap.isOpened():
        cap.release()
        raise file_error(path, "cannot be opened as a video by OpenCV (damaged, cut short, or a codec its "
                         "FFmpeg lacks)", fix=REENCODE.format(name=path.name))
    return cap


def probe_video(path: "Path | str") -> VideoInfo:
    """Frame count, frame rate and frame size of a video (its first frame is decoded for the size)."""
    import cv2

    path = Path(path)
    cap = _capture(path)
    try:
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        ok, first = cap.read()
    finally:
        cap.release()
    if not ok or first is None:
        raise file_error(path, "holds no frame OpenCV can decode", fix=REENCODE.format(name=path.name))
    if frames <= 0:
        raise file_error(path, "does not declare its frame count", fix=REENCODE.format(name=path.name))
    return VideoInfo(path, frames, fps if np.isfinite(fps) and fps > 0 else None,
                     (int(first.shape[1]), int(first.shape[0])))


class VideoReader:
    """Frames of one video in increasing frame order: ``read(n)`` decodes frame n (frames between are skipped
    with ``grab``, which decodes without converting colours). Use as a context manager.

    The first read seeks (``CAP_PROP_POS_FRAMES``, frame-accurate in OpenCV's FFmpeg reader, which decodes
    forward from the key frame before). Once a frame cannot be decoded, the video is over for OpenCV: that
    read and every later one raise DataError naming the file and the frame (``declared`` frames were expected).
    """

    def __init__(self, path: "Path | str", declared: int) -> None:
        self.path = Path(path)
        self.declared = declared
        self._cap = None
        self._next = 0          # the frame the next grab decodes
        self._failed: Optional[int] = None

    def __enter__(self) -> "VideoReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _broken(self, frame: int) -> DataError:
        return file_error(self.path, f"frame {frame} cannot be decoded although the video declares {self.declared} "
                          "frames (the file is damaged or cut short there, and OpenCV reads nothing after it)",
                          fix=REENCODE.format(name=self.path.name) + ", or pass --skip-bad-frames to keep the "
                          "frames before it")

    def read(self, frame: int) -> np.ndarray:
        """uint8 H×W×3 RGB of frame ``frame`` (at least the last one read + 1)."""
        import cv2

        if self._failed is not None:
            raise self._broken(self._failed)
        if self._cap is None:
            self._cap = _capture(self.path)
            if frame > 0:
                self._cap.set(cv2.CAP_PROP_POS_FRAMES, frame)
                self._next = frame
        if frame < self._next:
            raise ValueError(f"VideoReader reads forwards: frame {frame} is before frame {self._next}")
        while self._next < frame:
            if not self._cap.grab():
                self._failed = self._next
                raise self._broken(self._next)
            self._next += 1
        ok, bgr = self._cap.read()
        self._next += 1
        if not ok or bgr is None:
            self._failed = frame
            raise self._broken(frame)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_video(path: "Path | str", frames: Sequence[int], declared: int) -> Iterator[np.ndarray]:
    """Yield uint8 RGB frames ``frames`` (increasing) of a video that declares ``declared`` frames."""
    with VideoReader(path, declared) as reader:
        for n in frames:
            yield reader.read(n)


# --------------------------------------------------------------------------- writing video
@contextmanager
def video_writer(path: "Path | str", fps: float, size: Tuple[int, int]):
    """Yield ``write(rgb uint8 H×W×3)`` for a video at ``path`` (codec from its suffix: :data:`WRITE_FOURCC`).

    Frames go to a temporary file beside ``path``, renamed to ``path`` when the block ends without error;
    a failure removes it. ConfigError for a suffix without a codec; DataError when OpenCV cannot write.
    """
    import cv2

    from savo.util.atomic import atomic_path
    from savo.errors import ConfigError

    path = Path(path)
    fourcc = WRITE_FOURCC.get(path.suffix.lower())
    if fourcc is None:
        raise file_error(path, "has no video suffix savo writes", fix=f"name it {path.stem}.mp4 or {path.stem}.avi",
                         cls=ConfigError)
    w, h = (int(v) for v in size)
    with atomic_path(path) as tmp:
        # the temporary name ends in .tmp: OpenCV picks the container from the name, so give it the real suffix
        target = tmp.with_name(tmp.name + path.suffix)
        writer = cv2.VideoWriter(str(target), cv2.VideoWriter_fourcc(*fourcc), float(fps), (w, h))
        try:
            if not writer.isOpened():
                raise file_error(path, f"cannot be written by OpenCV with the {fourcc} codec",
                                 fix="write it as .avi (Motion JPEG) instead")

            def write(rgb: np.ndarray) -> None:
                if rgb.shape[:2] != (h, w):
                    raise ValueError(f"video frames must be {w}x{h}, got {rgb.shape[1]}x{rgb.shape[0]}")
                writer.write(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))

            yield write
        except BaseException:
            writer.release()
            target.unlink(missing_ok=True)
            raise
        writer.release()
        os.replace(target, tmp)
