"""Helpers for the prep tests: tiny KITTI-layout trees whose motion is known exactly.

Frames are crops of one smooth random texture; moving the crop window right
by d source pixels moves the content left by d, so the true flow of every
pixel is (-d, 0) source pixels. A frame with no window move is static.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Dict, Iterable, List

import cv2
import h5py
import numpy as np

SRC_W, SRC_H = 256, 80          # source frames; the tests store them at 128x40 (scale 1/2)
FX, CX, FY, CY = 300.0, 127.5, 310.0, 39.5


def texture(seed: int, width: int, height: int = SRC_H) -> np.ndarray:
    """Smooth uint8 gray texture (blurred noise), wide enough for the window to travel."""
    rng = np.random.default_rng(seed)
    noise = rng.random((height, width)).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 3.0)
    smooth = (smooth - smooth.min()) / (smooth.max() - smooth.min())
    return (smooth * 255).round().astype(np.uint8)


def positions(moves: Iterable[int]) -> List[int]:
    """Window x positions from per-step moves (first frame at 0)."""
    xs = [0]
    for m in moves:
        xs.append(xs[-1] + m)
    return xs


def write_frames(folder: Path, xs: List[int], seed: int, digits: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    tex = texture(seed, max(xs) + SRC_W + 1)
    for i, x in enumerate(xs):
        cv2.imwrite(str(folder / f"{i:0{digits}d}.png"), tex[:, x:x + SRC_W])


def make_odometry_tree(root: Path, sequences: Dict[str, List[int]]) -> Path:
    """sequences/NN/image_0/*.png (gray) + calib.txt with P0 = [FX 0 CX; 0 FY CY; 0 0 1]."""
    for k, (name, xs) in enumerate(sequences.items()):
        seq = root / "sequences" / name
        write_frames(seq / "image_0", xs, seed=k, digits=6)
        p0 = [FX, 0, CX, 0, 0, FY, CY, 0, 0, 0, 1, 0]
        (seq / "calib.txt").write_text("P0: " + " ".join(f"{v:.12e}" for v in p0) + "\n")
    return root


def make_raw_tree(root: Path, cam_to_cam: Path, drives: Dict[str, List[int]],
                  cameras=("image_02", "image_03")) -> Path:
    """<date>/<date>_drive_NNNN_sync/image_0X/data/*.png with the real calib_cam_to_cam.txt of that date folder."""
    for k, (drive, xs) in enumerate(drives.items()):
        date = drive[:10]
        (root / date).mkdir(parents=True, exist_ok=True)
        shutil.copy(cam_to_cam, root / date / "calib_cam_to_cam.txt")
        for c, cam in enumerate(cameras):
            write_frames(root / date / f"{drive}_sync" / cam / "data", xs, seed=10 * k + c, digits=10)
    return root


def read_shard(path: Path) -> dict:
    """Every dataset (as arrays) and attribute of a shard."""
    with h5py.File(path, "r") as fh:
        out = {k: fh[k][()] for k in fh}
        out["attrs"] = {k: fh.attrs[k] for k in fh.attrs}
    return out
