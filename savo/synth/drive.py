"""One synthetic drive: its world, its trajectory, and its rendered frames.

Conventions: ``T_w_c`` (4x4 float64, camera-to-world) of rectified camera
``cam`` (2 = left colour, 3 = right colour) in KITTI camera axes; world
frame of :mod:`savo.synth.world`; depth in metres along the camera z axis,
0 where the ray sees sky; frames at 10 Hz.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from savo.synth import calib
from savo.synth.path import START_S, camera_poses, speed_profile
from savo.synth.render import MAX_RANGE, render_view
from savo.synth.world import World, build_world


@dataclass(frozen=True)
class Drive:
    """World, camera-2 trajectory and intrinsics of drive ``drive`` of seed ``seed``."""
    seed: int
    drive: int
    size: tuple[int, int]
    world: World
    T_w_c2: np.ndarray           # (N, 4, 4)
    K: np.ndarray                # (3, 3)

    def poses(self, cam: int = 2) -> np.ndarray:
        """(N, 4, 4) ``T_w_c`` of camera ``cam`` (2 or 3)."""
        T_c2_cx = calib.T_cam_rect0(self.size, 2) @ np.linalg.inv(calib.T_cam_rect0(self.size, cam))
        return self.T_w_c2 @ T_c2_cx

    def frames(self, cam: int = 2, noise: bool = True) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Yield (rgb uint8 HxWx3, depth float32 HxW) of every frame of camera ``cam``."""
        for i, T in enumerate(self.poses(cam)):
            yield render_frame(self, i, T, cam, noise)


def render_frame(drive: Drive, index: int, T_w_c: np.ndarray, cam: int, noise: bool = True):
    """Render frame ``index`` of ``drive`` from pose ``T_w_c``; sensor noise seeded by (seed, drive, frame, cam)."""
    seed = (drive.seed, drive.drive, index, cam) if noise else None
    return render_view(drive.world, T_w_c, drive.K, drive.size, seed)


def make_drive(seed: int, drive: int, frames: int, size: tuple[int, int]) -> Drive:
    """Build the world and trajectory of one drive (``frames`` frames at 10 Hz)."""
    rng = np.random.default_rng([seed, drive, 1])
    speeds = speed_profile(rng, max(frames - 1, 0))
    length = START_S + speeds.sum() / 10.0 + MAX_RANGE + 40.0
    world = build_world(int(np.random.default_rng([seed, drive, 2]).integers(2**31)), length)
    return Drive(seed, drive, tuple(size), world, camera_poses(world, speeds), calib.intrinsics(size))


def render_drive(world_seed: int, frames: int, size: tuple[int, int] = (416, 128), drive: int = 0,
                 cam: int = 2, noise: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Render a drive in memory: (rgb (N,H,W,3) uint8, depth (N,H,W) float32 m, T_w_c (N,4,4), K (3,3)).

    Same arguments, same arrays (what ``savo synth`` writes for that drive and camera).
    """
    d = make_drive(world_seed, drive, frames, size)
    rgb, depth = zip(*d.frames(cam, noise))
    return np.stack(rgb), np.stack(depth), d.poses(cam), d.K.copy()
