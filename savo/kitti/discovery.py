"""Finding KITTI raw drives and odometry sequences on disk, and what each stream holds.

Layouts (``root`` is the folder the user gives):

- raw: ``root/<date>/<date>_drive_<NNNN>_sync/image_0X/data/*.png``, calibration in
  ``root/<date>/calib_*.txt``, OXTS in ``<drive>/oxts/data/*.txt``, frame times in
  ``<drive>/image_0X/timestamps.txt``;
- odometry: ``root/sequences/NN/image_X/*.png`` with ``sequences/NN/calib.txt``,
  optional ``sequences/NN/times.txt`` and ``root/poses/NN.txt``.

Conventions: poses are ``T_w_c`` (camera to world, world = the stream's first
camera, metres); intrinsics are 3x3 at the original image size, pixel centres at
integer coordinates.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import numpy as np

from savo.errors import file_error
from savo.kitti.calib import (CAM_TO_CAM_FILE, projection_offset, raw_T_cam_imu, read_cam_to_cam,
                              read_odometry_calib, require)
from savo.kitti.images import png_size
from savo.kitti.oxts import oxts_to_poses, read_oxts
from savo.kitti.poses import read_poses
from savo.kitti.times import read_times, read_timestamps

_DRIVE_RE = re.compile(r"^(\d{4}_\d{2}_\d{2})_drive_(\d{4})_sync$")
_DATE_RE = re.compile(r"^\d{4}_\d{2}_\d{2}$")
_RAW_CAM_RE = re.compile(r"^image_0([0-3])$")
_ODO_CAM_RE = re.compile(r"^image_([0-3])$")
ODOMETRY_CAMERA_PREFERENCE = ("image_2", "image_0")


@dataclass(frozen=True)
class Stream:
    """One camera of one raw drive or odometry sequence."""

    layout: Literal["raw", "odometry"]
    root: Path
    sequence: str
    camera: str
    image_paths: tuple[Path, ...]
    calib_path: Path
    date: Optional[str]
    drive: Optional[str]
    frame_numbers: tuple[int, ...]

    @property
    def cam_index(self) -> int:
        """The KITTI camera number (0..3) of ``camera``."""
        return int(self.camera[-1])

    def __len__(self) -> int:
        return len(self.image_paths)


def _frames(folder: Path) -> tuple[tuple[Path, ...], tuple[int, ...]]:
    paths = sorted((p for p in folder.glob("*.png") if p.stem.isdigit()), key=lambda p: int(p.stem))
    return tuple(paths), tuple(int(p.stem) for p in paths)


def find_raw_drives(root: "Path | str") -> list[Stream]:
    """List every camera stream of the raw drives under ``root`` (sorted by drive, then camera)."""
    root = Path(root)
    streams = []
    if not root.is_dir():
        return streams
    for date_dir in sorted(p for p in root.iterdir() if p.is_dir() and _DATE_RE.match(p.name)):
        for drive_dir in sorted(date_dir.iterdir()):
            m = _DRIVE_RE.match(drive_dir.name)
            if not (drive_dir.is_dir() and m and m.group(1) == date_dir.name):
                continue
            for cam_dir in sorted(drive_dir.iterdir()):
                if not (_RAW_CAM_RE.match(cam_dir.name) and (cam_dir / "data").is_dir()):
                    continue
                paths, numbers = _frames(cam_dir / "data")
                if paths:
                    streams.append(Stream("raw", root, drive_dir.name, cam_dir.name, paths, date_dir,
                                          date_dir.name, f"{m.group(1)}_drive_{m.group(2)}", numbers))
    return streams


def find_odometry_sequences(root: "Path | str") -> list[Stream]:
    """List every camera stream of the odometry sequences under ``root/sequences`` (sorted)."""
    seq_root = Path(root) / "sequences"
    streams = []
    if not seq_root.is_dir():
        return streams
    for seq_dir in sorted(p for p in seq_root.iterdir() if p.is_dir()):
        for cam_dir in sorted(seq_dir.iterdir()):
            if not (cam_dir.is_dir() and _ODO_CAM_RE.match(cam_dir.name)):
                continue
            paths, numbers = _frames(cam_dir)
            if paths:
                streams.append(Stream("odometry", Path(root), seq_dir.name, cam_dir.name, paths,
                                      seq_dir / "calib.txt", None, None, numbers))
    return streams


def discover(root: "Path | str", layout: str = "auto") -> list[Stream]:
    """Streams of ``root`` in ``layout`` ("raw", "odometry" or "auto" = both); DataError when none."""
    root = Path(root)
    if layout not in ("raw", "odometry", "auto"):
        raise ValueError(f"layout must be 'raw', 'odometry' or 'auto', got {layout!r}")
    if not root.is_dir():
        raise file_error(root, "folder not found", fix="give the root of a KITTI raw or odometry tree")
    streams: list[Stream] = []
    if layout in ("raw", "auto"):
        streams += find_raw_drives(root)
    if layout in ("odometry", "auto"):
        streams += find_odometry_sequences(root)
    if not streams:
        looked = {"raw": ["<date>/<date>_drive_<NNNN>_sync/image_0X/data/*.png"],
                  "odometry": ["sequences/NN/image_X/*.png"]}
        wanted = looked.get(layout, looked["raw"] + looked["odometry"])
        raise file_error(root, "holds no KITTI images", fix="expected " + " or ".join(wanted))
    return streams


def tree_layouts(root: "Path | str") -> tuple[str, ...]:
    """Which KITTI layouts ``root`` holds, from its folder structure alone: ``("raw",)``,
    ``("odometry",)``, both, or none (frames are not listed, so this is cheap on a full tree)."""
    root = Path(root)
    found = []
    if root.is_dir():
        for date_dir in (p for p in root.iterdir() if p.is_dir() and _DATE_RE.match(p.name)):
            drives = (d for d in date_dir.iterdir() if _DRIVE_RE.match(d.name) and d.is_dir())
            if any((c / "data").is_dir() for d in drives for c in d.iterdir() if _RAW_CAM_RE.match(c.name)):
                found.append("raw")
                break
        seq_root = root / "sequences"
        if seq_root.is_dir() and any(c.is_dir() and _ODO_CAM_RE.match(c.name)
                                     for s in seq_root.iterdir() if s.is_dir() for c in s.iterdir()):
            found.append("odometry")
    return tuple(found)


def default_odometry_camera(streams: list[Stream], sequence: str) -> Optional[Stream]:
    """The stream of ``sequence`` to use by default: the first of image_2, image_0 that exists."""
    by_cam = {s.camera: s for s in streams if s.layout == "odometry" and s.sequence == sequence}
    for cam in ODOMETRY_CAMERA_PREFERENCE:
        if cam in by_cam:
            return by_cam[cam]
    return None


def _odometry_projection(stream: Stream) -> np.ndarray:
    key = f"P{stream.cam_index}"
    return require(read_odometry_calib(stream.calib_path), key, stream.calib_path)


def stream_intrinsics(stream: Stream) -> np.ndarray:
    """3x3 K of the stream at its original image size (raw: ``P_rect_0X[:, :3]``; odometry: ``P_X[:, :3]``)."""
    if stream.layout == "raw":
        path = stream.calib_path / CAM_TO_CAM_FILE
        P = require(read_cam_to_cam(path), f"P_rect_0{stream.cam_index}", path)
    else:
        P = _odometry_projection(stream)
    return np.array(P[:, :3], dtype=np.float64)


def stream_image_size(stream: Stream) -> tuple[int, int]:
    """(W, H) of the stream's first image."""
    return png_size(stream.image_paths[0])


def _timestamps_path(stream: Stream) -> Path:
    if stream.layout == "raw":
        return stream.calib_path / stream.sequence / stream.camera / "timestamps.txt"
    return stream.calib_path.parent / "times.txt"


def stream_timestamps(stream: Stream) -> np.ndarray:
    """(N,) float64 seconds of the stream's frames; NaN when the source has no times file.

    Raw: POSIX seconds from ``image_0X/timestamps.txt``; odometry: ``times.txt``. A file
    whose count disagrees with the frames is a DataError.
    """
    path = _timestamps_path(stream)
    if not path.is_file():
        return np.full(len(stream.image_paths), np.nan)
    times = read_timestamps(path) if stream.layout == "raw" else read_times(path)
    return _select(path, times, stream, "timestamps")


def _select(path: Path, values: np.ndarray, stream: Stream, what: str) -> np.ndarray:
    """Pick the rows of ``values`` for the stream's frames; count must match the images."""
    folder = stream.image_paths[0].parent
    if len(values) != len(stream.image_paths) or (stream.frame_numbers and max(stream.frame_numbers) >= len(values)):
        raise file_error(path, f"holds {len(values)} {what} but {folder} holds {len(stream.image_paths)} images "
                         f"(frames {stream.frame_numbers[0]}..{stream.frame_numbers[-1]})",
                         fix=f"expected one line per image; re-extract the {what} or the images")
    return values[list(stream.frame_numbers)]


def stream_poses(stream: Stream) -> Optional[np.ndarray]:
    """(N,4,4) ``T_w_c`` of this camera (first pose = identity), or None when the source has none.

    Conventions: odometry ``poses/NN.txt`` holds camera-0 poses; for camera X they are
    conjugated with the P_X offset, ``T_cX_c0 @ T_w_c0 @ inv(T_cX_c0)``. Raw: OXTS packets
    give ``T_w_imu`` (:func:`oxts_to_poses`) and
    ``T_c0_ct = T_cam_imu @ inv(T_w_imu[0]) @ T_w_imu[t] @ inv(T_cam_imu)``.
    """
    if stream.layout == "odometry":
        path = stream.root / "poses" / f"{stream.sequence}.txt"
        if not path.is_file():
            return None
        poses = _select(path, read_poses(path), stream, "poses")
        if stream.cam_index == 0:
            return poses
        T = projection_offset(_odometry_projection(stream))
        return T @ poses @ np.linalg.inv(T)
    oxts_dir = stream.calib_path / stream.sequence / "oxts" / "data"
    if not oxts_dir.is_dir():
        return None
    packets = [read_oxts(oxts_dir / f"{n:010d}.txt") for n in stream.frame_numbers]
    T_w_imu = oxts_to_poses(packets)
    T_cam_imu = raw_T_cam_imu(stream.calib_path, stream.cam_index)
    return T_cam_imu @ np.linalg.inv(T_w_imu[0]) @ T_w_imu @ np.linalg.inv(T_cam_imu)
