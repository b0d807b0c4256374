"""``savo synth``: render drives and write them in KITTI's raw or odometry layout.

Conventions: the files are what ``savo.kitti`` and real-KITTI tools read (raw: a
``2011_09_26/`` date folder with its three calibration files and ``*_drive_NNNN_sync``
drives; odometry: ``sequences/NN/`` and ``poses/NN.txt`` of image_2 poses, camera 0
coinciding with camera 2), plus dense depth (uint16 PNG, depth × 256, 0 = sky) and, with
``masks``, uint8 masks of the moving cars (255). Poses ``T_w_c`` with the first frame's
camera as world. Each drive is written into a temporary folder and renamed when complete.
Every file and folder: docs/synth.md, "Ground truth and conventions".
"""

from __future__ import annotations

import calendar
import contextlib
import os
import shutil
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from savo import kitti
from savo.util.atomic import atomic_write_text
from savo.errors import ConfigError, file_error
from savo.synth import calib
from savo.synth.drive import Drive, make_drive, render_frame, subframes_of
from savo.synth.path import RATE_HZ
from savo.synth.sensors import OXTS_DATAFORMAT, oxts_packets, scan

COARSE_TEXTURE = 0.3            # m: paving stones, window frames, groups of brick courses
TEXTURE_DISTANCE = 10.0         # m at which a pixel must still resolve COARSE_TEXTURE
MIN_SIZE = tuple(int(np.ceil(TEXTURE_DISTANCE / COARSE_TEXTURE * base / f))
                 for base, f in zip(calib.BASE_SIZE, (calib.FX, calib.FY)))     # (58, 18)
RAW_DATE = "2011_09_26"
_START_POSIX = calendar.timegm((2011, 9, 26, 13, 0, 0))


@dataclass(frozen=True)
class SynthSummary:
    """What ``synthesize`` wrote."""
    out: Path
    layout: str
    names: tuple[str, ...]
    frames: int
    size: tuple[int, int]
    stereo: bool

    def __str__(self) -> str:
        cams = "left and right cameras" if self.stereo else "left camera"
        what = "raw drive(s)" if self.layout == "raw" else "odometry sequence(s)"
        return (f"wrote {len(self.names)} synthetic {what} of {self.frames} frames at "
                f"{self.size[0]}x{self.size[1]} ({cams}) to {self.out}: {', '.join(self.names)}")


def _check(out: Path, layout: str, drives: int, frames: int, size, overwrite: bool) -> tuple[int, int]:
    if layout not in ("raw", "odometry"):
        raise ConfigError(f"--layout {layout!r} is not a KITTI layout; use raw or odometry.")
    if drives < 1:
        raise ConfigError(f"--drives {drives} asks for no drive; give 1 or more.")
    if drives > 9999 or (layout == "odometry" and drives > 100):
        raise ConfigError(f"--drives {drives} is more than the layout can number; give at most "
                          f"{100 if layout == 'odometry' else 9999}.")
    if frames < 1:
        raise ConfigError(f"--frames {frames} asks for no frame; give 1 or more (10 per second of driving).")
    W, H = (int(size[0]), int(size[1]))
    if W < MIN_SIZE[0] or H < MIN_SIZE[1]:
        raise ConfigError(f"--size {W}x{H} is too small for the world's textures (a pixel {TEXTURE_DISTANCE:g} m "
                          f"ahead would cover more than {COARSE_TEXTURE:g} m, the size of its paving stones and "
                          f"window frames); give at least {MIN_SIZE[0]}x{MIN_SIZE[1]} (KITTI is 1242x375, training "
                          "uses 416x128).")
    if out.exists() and not out.is_dir():
        raise file_error(out, "is a file, not a folder", fix="give a folder for --out", cls=ConfigError)
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise file_error(out, "is not empty", fix="give an empty or new folder, or pass --overwrite to replace "
                         "its contents", cls=ConfigError)
    return W, H


def _depth_png(depth: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(depth.astype(np.float64) * 256.0), 0, 65535).astype(np.uint16)


def _frame_times(seed: int, drive: int, n: int, fps: float) -> np.ndarray:
    """POSIX seconds of the frames: ``fps`` Hz with sub-millisecond seeded jitter, drives 10 min apart."""
    jitter = np.random.default_rng([seed, drive, 4]).uniform(-3e-4, 3e-4, n)
    return _START_POSIX + 600.0 * drive + 25.0 + np.arange(n) * (1.0 / fps) + jitter


def _render_chunk(d: Drive, cams: tuple[int, ...], indices: list[int]) -> list[dict]:
    """Render frames ``indices`` of drive ``d`` for cameras ``cams`` (runs in a worker process)."""
    poses = {c: d.poses(c) for c in cams}
    return [{c: render_frame(d, i, poses[c][i], c) for c in cams} for i in indices]


def _render_all(d: Drive, cams: tuple[int, ...], bar, pool):
    """Yield (index, {cam: (rgb, depth)}) for every frame, in order (rendered by ``pool`` when given)."""
    n = len(d.T_w_c2)
    chunks = [list(range(i, min(i + 8, n))) for i in range(0, n, 8)]
    results = pool.map(partial(_render_chunk, d, cams), chunks) if pool else (
        _render_chunk(d, cams, c) for c in chunks)
    for chunk, views in zip(chunks, results):
        for i, v in zip(chunk, views):
            yield i, v
            bar.update(1)


def _mask_png(moving: np.ndarray) -> np.ndarray:
    return np.where(moving, 255, 0).astype(np.uint8)


def _write_raw_drive(tmp: Path, d: Drive, cams: tuple[int, ...], masks: bool, bar, pool) -> None:
    n = len(d.T_w_c2)
    folders = {c: tmp / f"image_0{c}" / "data" for c in cams}
    extra = [tmp / "moving_02" / "data"] if masks else []
    for f in (*folders.values(), tmp / "depth_02" / "data", tmp / "oxts" / "data", tmp / "velodyne_points" / "data",
              *extra):
        f.mkdir(parents=True)
    fps = frame_rate(d)
    times = _frame_times(d.seed, d.drive, n, fps)
    for i, views in _render_all(d, cams, bar, pool):
        name = f"{i:010d}"
        for c, (rgb, _, _) in views.items():
            kitti.write_png(folders[c] / f"{name}.png", rgb)
        rgb2, depth2, moving2 = views[2]
        kitti.write_png(tmp / "depth_02" / "data" / f"{name}.png", _depth_png(depth2))
        if masks:
            kitti.write_png(tmp / "moving_02" / "data" / f"{name}.png", _mask_png(moving2))
        kitti.write_velodyne(tmp / "velodyne_points" / "data" / f"{name}.bin", scan(depth2, rgb2, d.size))
    for i, packet in enumerate(oxts_packets(d.T_w_c2, d.size, d.seed, d.drive, rate_hz=fps)):
        kitti.write_oxts(tmp / "oxts" / "data" / f"{i:010d}.txt", packet)
    atomic_write_text(tmp / "oxts" / "dataformat.txt", OXTS_DATAFORMAT)
    for sub in [f"image_0{c}" for c in cams] + ["depth_02", "oxts", "velodyne_points"] + (["moving_02"] if masks else []):
        kitti.write_timestamps(tmp / sub / "timestamps.txt", times)


def _write_odometry_sequence(tmp: Path, d: Drive, cams: tuple[int, ...], masks: bool, bar, pool) -> None:
    folders = {c: tmp / f"image_{c}" for c in cams}
    for f in (*folders.values(), tmp / "depth_2", *([tmp / "moving_2"] if masks else [])):
        f.mkdir(parents=True)
    for i, views in _render_all(d, cams, bar, pool):
        for c, (rgb, _, _) in views.items():
            kitti.write_png(folders[c] / f"{i:06d}.png", rgb)
        kitti.write_png(tmp / "depth_2" / f"{i:06d}.png", _depth_png(views[2][1]))
        if masks:
            kitti.write_png(tmp / "moving_2" / f"{i:06d}.png", _mask_png(views[2][2]))
    kitti.write_odometry_calib(tmp / "calib.txt", calib.odometry_calib(d.size))
    kitti.write_times(tmp / "times.txt", np.arange(len(d.T_w_c2)) * (1.0 / frame_rate(d)))


def frame_rate(d: Drive) -> float:
    """Frames per second of a drive."""
    return RATE_HZ * d.subframes


def synthesize(out, layout: str = "raw", drives: int = 1, frames: int = 100, size=(1242, 375), seed: int = 0,
               stereo: bool = False, overwrite: bool = False, progress: bool = True,
               workers: int = 1, masks: bool = False, fps: float = 10.0) -> SynthSummary:
    """Render ``drives`` drives of ``frames`` frames at ``size`` = (W, H) and write them under ``out``.

    ``fps`` (a multiple of 10) samples the same drives that often: at 30 fps, frames 0, 3, 6, … are the
    10 fps frames 0, 1, 2, … (savo.synth.drive); times and OXTS follow the rate.

    ``workers`` > 1 renders frames in that many processes (files are still written in order,
    so the bytes do not depend on it). ``masks`` also writes the moving-object mask of every
    camera-2 frame beside its depth.

    Bad options (layout, counts, a size under ``MIN_SIZE`` = 58x18, a non-empty ``out`` without
    ``overwrite``) raise a SavoError before anything is written. Same arguments, same bytes.
    """
    from tqdm import tqdm

    out = Path(out)
    W, H = _check(out, layout, drives, frames, size, overwrite)
    subframes_of(fps)
    if workers < 1:
        raise ConfigError(f"--workers {workers} is not a number of processes; give 1 or more.")
    if out.is_dir() and overwrite:
        for child in out.iterdir():
            shutil.rmtree(child) if child.is_dir() and not child.is_symlink() else child.unlink()
    out.mkdir(parents=True, exist_ok=True)
    cams = (2, 3) if stereo else (2,)
    names = []
    pool = ProcessPoolExecutor(workers) if workers > 1 else None
    with tqdm(total=drives * frames, unit="frame", desc="savo synth", disable=not progress) as bar, \
            (pool if pool else contextlib.nullcontext()):
        if layout == "raw":
            date_dir = out / RAW_DATE
            date_dir.mkdir(exist_ok=True)
            kitti.write_cam_to_cam(date_dir / "calib_cam_to_cam.txt", calib.cam_to_cam((W, H)))
            kitti.write_velo_to_cam(date_dir / "calib_velo_to_cam.txt", calib.T_cam0_velo())
            kitti.write_imu_to_velo(date_dir / "calib_imu_to_velo.txt", calib.T_velo_imu())
        for k in range(drives):
            d = make_drive(seed, k, frames, (W, H), fps)
            if layout == "raw":
                name = f"{RAW_DATE}_drive_{k + 1:04d}_sync"
                final = out / RAW_DATE / name
            else:
                name = f"{k:02d}"
                final = out / "sequences" / name
            tmp = final.with_name(final.name + ".partial")
            if tmp.exists():
                shutil.rmtree(tmp)
            tmp.mkdir(parents=True)
            try:
                if layout == "raw":
                    _write_raw_drive(tmp, d, cams, masks, bar, pool)
                else:
                    _write_odometry_sequence(tmp, d, cams, masks, bar, pool)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)       # nothing half-written is left behind
                raise
            if layout == "odometry":
                (out / "poses").mkdir(exist_ok=True)
                kitti.write_poses(out / "poses" / f"{name}.txt", np.linalg.inv(d.T_w_c2[0]) @ d.T_w_c2)
            os.replace(tmp, final)
            names.append(name)
    return SynthSummary(out, layout, tuple(names), frames, (W, H), stereo)
