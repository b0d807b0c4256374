"""The ``frames`` and ``video`` layouts of `savo prep`: your own footage as streams.

Layouts (``--data-root``):

- ``frames``: a folder of frames (one sequence, named after the folder), or a
  folder of such folders (one sequence each); frames in natural name order;
- ``video``: a video file (one sequence, named after the file) or a folder of
  videos (one sequence each), read with OpenCV.

One camera films everything: its intrinsics (:mod:`savo.calibration`) are
given once, at the footage's resolution or scaled to it. ``fps_stride`` N
keeps every Nth frame (frame numbers 0, N, 2N, … of the source); ``target_fps``
F picks ``N = round(fps / F)`` from each video's frame rate. Frame numbers and
timestamps (``frame / fps``; NaN for frames) are those of the source.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from savo.errors import ConfigError, file_error

#: The layouts of your own footage (beside KITTI's raw and odometry).
OWN_LAYOUTS = ("frames", "video")
#: The ``camera`` of every own-footage stream (shard names ``<sequence>_cam_<frame>.h5``).
CAMERA = "cam"


@dataclass(frozen=True)
class OwnStream:
    """One sequence of your own footage: the frames ``frame_numbers`` (after the stride) of ``path``
    (a folder of frames, ``image_paths``, or a video of ``declared`` frames at ``fps``)."""

    layout: str
    root: Path
    sequence: str
    path: Path
    frame_numbers: Tuple[int, ...]
    image_paths: Tuple[Path, ...]
    declared: int
    fps: Optional[float]
    stride: int
    intrinsics: Any                      # savo.calibration.Intrinsics at ``intrinsics.size``

    camera = CAMERA

    def __len__(self) -> int:
        return len(self.frame_numbers)

    def part(self, a: int, b: int) -> "OwnStream":
        """The stream of frames ``a:b`` of this one."""
        return replace(self, frame_numbers=self.frame_numbers[a:b],
                       image_paths=self.image_paths[a:b] if self.image_paths else ())

    def info(self) -> Tuple[np.ndarray, Tuple[int, int], np.ndarray, None]:
        """(K of the frames as stored before resizing, their size, timestamps, no poses), as KITTI streams give."""
        times = (np.asarray(self.frame_numbers, np.float64) / self.fps if self.fps
                 else np.full(len(self), np.nan))
        return np.array(self.intrinsics.K_new, np.float64), tuple(self.intrinsics.size), times, None

    def frames(self, a: int, b: int):
        """What a prep task reads for frames ``a:b`` (savo.prep.frames)."""
        from savo.prep.frames import ImageFiles, VideoFrames

        if self.layout == "video":
            return VideoFrames(self.path, tuple(self.frame_numbers[a:b]), self.declared, self.intrinsics)
        return ImageFiles(tuple(self.image_paths[a:b]), self.intrinsics, tuple(self.intrinsics.size))

    def record(self) -> Dict[str, Any]:
        """The manifest's record of this source."""
        rel = self.path.name if self.path == self.root else self.path.relative_to(self.root).as_posix()
        return {"sequence": self.sequence, "path": rel, "frames": self.declared, "fps": self.fps,
                "stride": self.stride, "kept": len(self), "size": list(self.intrinsics.size)}


def camera_of(config):
    """The :class:`savo.calibration.Camera` the options of ``config`` describe (checked by PrepConfig)."""
    from savo import calibration

    if config.intrinsics is not None:
        return calibration.read_calibration(config.intrinsics)
    if config.guess_intrinsics is not None:
        return calibration.guessed(config.guess_intrinsics)
    return calibration.from_values(config.fx, config.fy, config.cx, config.cy)


def _sources(root: Path, layout: str) -> List[Path]:
    """The frame folders or video files under ``root``, one per sequence."""
    from savo.media import is_image, is_video, list_files

    if layout == "video":
        if root.is_file():
            if not is_video(root):
                raise file_error(root, "is not a video savo reads", fix="give an .mp4, .mov, .avi, .mkv, .m4v or "
                                 ".webm file, or a folder of them")
            return [root]
        if not root.is_dir():
            raise file_error(root, "not found", fix="give --data-root a video file or a folder of videos")
        videos, _ = list_files(root, is_video)
        if not videos:
            raise file_error(root, "holds no video (.mp4, .mov, .avi, .mkv, .m4v, .webm)",
                             fix="give a video file or a folder of them, or --layout frames for a folder of frames")
        return videos
    if not root.is_dir():
        raise file_error(root, "is not a folder", fix="give --data-root a folder of frames or a folder of such "
                         "folders (--layout video for a video file)")
    if list_files(root, is_image)[0]:
        return [root]
    folders = sorted((p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")
                      and list_files(p, is_image)[0]), key=lambda p: p.name)
    if not folders:
        raise file_error(root, "holds no frames (.png, .jpg, …) and no folders of them",
                         fix="expected FOLDER/*.png or FOLDER/<sequence>/*.png")
    return folders


def find_own_streams(config) -> List[OwnStream]:
    """The sequences of ``config.data_root`` in ``config.layout`` ("frames" or "video"), strided, with the
    camera's intrinsics at each one's frame size; SavoError naming the file and the fix for bad input."""
    from savo.kitti.images import png_size
    from savo.media import is_image, list_files, probe_video

    root = Path(config.data_root)
    camera = camera_of(config)
    streams, names = [], {}
    for path in _sources(root, config.layout):
        name = path.stem if path.is_file() else path.name
        if name in names:
            raise ConfigError(f"{path} and {names[name]} would both be sequence {name!r}; rename one of them.")
        names[name] = path
        if config.layout == "video":
            info = probe_video(path)
            paths: Tuple[Path, ...] = ()
            declared, fps, size = info.frames, info.fps, info.size
        else:
            paths = tuple(list_files(path, is_image)[0])
            declared, fps, size = len(paths), None, png_size(paths[0])
        stride = frame_stride(config.fps_stride, config.target_fps, fps, path)
        numbers = tuple(range(0, declared, stride))
        intr = camera.at(size, path)
        streams.append(OwnStream(config.layout, root if root.is_dir() else root.parent, name, path, numbers,
                                 paths[::stride], declared, fps, stride, intr))
    return streams


def check_length(stream: OwnStream, window: int) -> None:
    """ConfigError naming the source when its strided frames do not fill one training window."""
    if len(stream) < window:
        raise file_error(stream.path, f"gives {len(stream)} frames at a stride of {stream.stride} ({stream.declared} "
                         f"in all), fewer than a training window of {window}",
                         fix="lower --fps-stride or raise --target-fps (or lower --window)", cls=ConfigError)


def check_stride(fps_stride: Optional[int], target_fps: Optional[float]) -> None:
    """ConfigError unless ``--fps-stride`` and ``--target-fps`` are valid and not both given."""
    if fps_stride is not None and target_fps is not None:
        raise ConfigError("give --fps-stride N or --target-fps F, not both.")
    if fps_stride is not None and (isinstance(fps_stride, bool) or not isinstance(fps_stride, int) or fps_stride < 1):
        raise ConfigError(f"--fps-stride {fps_stride} is below 1; use e.g. 3 to keep every third frame.")
    if target_fps is not None and not target_fps > 0:
        raise ConfigError(f"--target-fps {target_fps} is not a frame rate; use e.g. 10 (KITTI's).")


def frame_stride(fps_stride: Optional[int], target_fps: Optional[float], fps: Optional[float], path: Path) -> int:
    """Keep every how-manieth frame of ``path`` (frame rate ``fps``, None when it has none): ``fps_stride``,
    else ``round(fps / target_fps)`` (at least 1), else 1."""
    if target_fps is None:
        return fps_stride or 1
    if fps is None:
        what = "a folder of frames has no frame rate" if Path(path).is_dir() else "the video states no frame rate"
        raise file_error(path, f"--target-fps needs the source's frame rate, and {what}",
                         fix="give --fps-stride N instead (keep every Nth frame)", cls=ConfigError)
    return max(1, int(round(fps / target_fps)))


def split_in_time(stream: OwnStream, val_fraction: float, window: int) -> List[Tuple[OwnStream, str]]:
    """A single sequence's train and val parts: its last ``round(val_fraction × frames)`` frames (at least
    ``window``, and only when ``window`` frames stay for training) are the validation part."""
    n = len(stream)
    n_val = max(int(round(val_fraction * n)), window) if val_fraction > 0 else 0
    if n_val == 0 or n - n_val < window:
        return [(stream, "train")]
    return [(stream.part(0, n - n_val), "train"), (stream.part(n - n_val, n), "val")]


def own_record(streams: List[OwnStream]) -> Dict[str, Any]:
    """What the manifest's configuration records of own footage, under ``footage``: the camera (its intrinsics
    at each frame size) and every source (path, declared frames, fps, stride, frames kept, size)."""
    cameras = {tuple(s.intrinsics.size): s.intrinsics.record() for s in streams}
    return {"footage": {"camera": [cameras[k] for k in sorted(cameras)], "sources": [s.record() for s in streams]}}
