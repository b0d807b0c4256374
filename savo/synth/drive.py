"""One synthetic drive: its world, its trajectory, its traffic and exposure, and its rendered frames.

Conventions: ``T_w_c`` (4x4 float64, camera-to-world) of rectified camera
``cam`` (2 = left colour, 3 = right colour) in KITTI camera axes; world frame
of :mod:`savo.synth.world`; depth in metres along the camera z axis, 0 where
the ray sees sky; frame k at time k / 10 s (at ``fps`` = m × 10, frame j at
j / fps, and frame m·k is the 10 Hz drive's frame k, pixel for pixel). A
frame's ``moving`` mask marks the pixels that see an independently moving
car. Shapes: rgb (H, W, 3) uint8, depth (H, W) float32, moving (H, W) bool. A
drive of F frames is the first F frames of the same drive made longer
(docs/synth.md, "How the car drives").
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Iterator

import numpy as np

from savo.synth import calib
from savo.errors import ConfigError
from savo.synth.path import RATE_HZ, START_S, Bounce, Lanes, camera_poses, plan_lanes, plan_motion, resample
from savo.synth.rays import MAX_RANGE
from savo.synth.render import render_view
from savo.synth.roads import NARROW, WIDE, RoadNet, build_roads
from savo.synth.terrain import Terrain
from savo.synth.traffic import Traffic, plan_traffic, traffic_boxes
from savo.synth.world import Boxes, World, build_world, world_terrain

EXPOSURE_SPREAD = 0.04      # auto-exposure wanders within about +-4 %, a few tenths of a per cent a frame
MAX_SPEED = 15.5            # m/s, bounds the route length a drive can need


@dataclass(frozen=True)
class Drive:
    """World, camera-2 trajectory, intrinsics, traffic and exposure of drive ``drive`` of seed ``seed``."""
    seed: int
    drive: int
    size: tuple[int, int]
    world: World
    T_w_c2: np.ndarray           # (N, 4, 4)
    K: np.ndarray                # (3, 3)
    traffic: Traffic
    exposure: np.ndarray         # (N,) light gain of each frame
    subframes: int = 1           # frames per 10 Hz frame (fps / 10)

    def poses(self, cam: int = 2) -> np.ndarray:
        """(N, 4, 4) ``T_w_c`` of camera ``cam`` (2 or 3)."""
        T_c2_cx = calib.T_cam_rect0(self.size, 2) @ np.linalg.inv(calib.T_cam_rect0(self.size, cam))
        return self.T_w_c2 @ T_c2_cx

    def boxes(self, index: int) -> Boxes:
        """Every box of frame ``index``: the world's, then the moving cars'."""
        return Boxes.concat([self.world.boxes, traffic_boxes(self.traffic, self.world.roads, self.world.terrain,
                                                             index)])

    def frames(self, cam: int = 2, noise: bool = True) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Yield (rgb uint8 HxWx3, depth float32 HxW, moving bool HxW) of every frame of camera ``cam``."""
        for i, T in enumerate(self.poses(cam)):
            yield render_frame(self, i, T, cam, noise)


def render_frame(drive: Drive, index: int, T_w_c: np.ndarray, cam: int, noise: bool = True, K=None, size=None):
    """Render frame ``index`` of ``drive`` from pose ``T_w_c`` (at ``size`` with ``K`` when given);
    sensor noise seeded by (seed, drive, 10 Hz frame, cam), and the frames between 10 Hz frames by their
    place between them too."""
    base, between = divmod(index, drive.subframes)
    seed = ((drive.seed, drive.drive, base, cam) + ((between, drive.subframes) if between else ())) if noise else None
    return render_view(drive.world, drive.boxes(index), T_w_c, drive.K if K is None else K,
                       drive.size if size is None else size, seed, float(drive.exposure[index]),
                       moving_from=len(drive.world.boxes))


def exposure_gains(seed: int, drive: int, frames: int, subframes: int = 1) -> np.ndarray:
    """Smooth seeded light gain of each frame (three slow sinusoids, periods 4-30 s) at ``subframes`` × 10 Hz."""
    rng = np.random.default_rng([seed, drive, 6])
    period = rng.uniform(40, 300, 3)
    phase = rng.uniform(0, 2 * np.pi, 3)
    amp = rng.dirichlet(np.ones(3)) * EXPOSURE_SPREAD
    k = np.arange(frames)[:, None] / subframes  # in 10 Hz frames
    return np.exp((amp * np.sin(2 * np.pi * k / period + phase)).sum(1))


@dataclass(frozen=True)
class Plan:
    """What a drive is before its world is furnished: world seed, roads, terrain, lanes, motion, poses."""
    world_seed: int
    roads: RoadNet
    terrain: Terrain
    lanes: Lanes
    s: np.ndarray                # (N,) route arc length of each frame
    v: np.ndarray                # (N,) speed, m/s
    a: np.ndarray                # (N,) longitudinal acceleration, m/s^2
    T_w_c2: np.ndarray           # (N, 4, 4)


def plan_drive(seed: int, drive: int, frames: int, subframes: int = 1) -> Plan:
    """Roads, terrain and the camera-2 trajectory of one drive (``frames`` frames at 10 Hz; with
    ``subframes`` m the (frames − 1)·m + 1 frames at m × 10 Hz), without building its world's boxes and
    textures (cheap: what the motion statistics need)."""
    frames = max(int(frames), 1)
    world_seed = int(np.random.default_rng([seed, drive, 2]).integers(2**31))
    rng_roads = np.random.default_rng([world_seed, 3])
    length = START_S + MAX_SPEED * frames / RATE_HZ + MAX_RANGE + 60.0
    section = WIDE if rng_roads.random() < 0.4 else NARROW
    net = build_roads(world_seed, length, START_S - rng_roads.uniform(0.0, 5.0), section)
    terrain = world_terrain(world_seed)
    lanes = plan_lanes(np.random.default_rng([seed, drive, 1, 1]), net, length)
    s, v, a = plan_motion((seed, drive, 1), net, lanes, frames, subframes)
    bounce = Bounce.draw(np.random.default_rng([seed, drive, 4]))
    return Plan(world_seed, net, terrain, lanes, s, v, a,
                camera_poses(net, terrain, lanes, s, v, a, bounce, subframes))


def subframes_of(fps: float) -> int:
    """Frames per 10 Hz frame of a frame rate; ConfigError unless ``fps`` is a positive multiple of 10."""
    m = int(round(fps / RATE_HZ))
    if m < 1 or abs(m * RATE_HZ - fps) > 1e-9:
        raise ConfigError(f"--fps {fps:g} is not a multiple of 10 frames per second; use 10 (KITTI's), 20, 30 or 60.")
    return m


def make_drive(seed: int, drive: int, frames: int, size: tuple[int, int], fps: float = RATE_HZ) -> Drive:
    """Build the world, trajectory, traffic and exposure of one drive (``frames`` frames at ``fps``, a
    multiple of 10 Hz: the 10 Hz drive of the same seconds, sampled ``fps / 10`` times as often)."""
    m = subframes_of(fps)
    base = (frames - 1 + m - 1) // m + 1  # 10 Hz frames that cover the drive
    plan = plan_drive(seed, drive, base, m)
    world = build_world(plan.world_seed, plan.roads, plan.T_w_c2[::m, :2, 3], MAX_RANGE)
    traffic = plan_traffic(np.random.default_rng([seed, drive, 5]), plan.roads, base)
    if m > 1:
        traffic = replace(traffic, s=resample(traffic.s, 1, m, frames))
    return Drive(seed, drive, tuple(size), world, plan.T_w_c2[:frames], calib.intrinsics(size), traffic,
                 exposure_gains(seed, drive, frames, m), m)


def render_drive(world_seed: int, frames: int, size: tuple[int, int] = (416, 128), drive: int = 0,
                 cam: int = 2, noise: bool = True, with_moving: bool = False):
    """Render a drive in memory: (rgb (N,H,W,3) uint8, depth (N,H,W) float32 m, T_w_c (N,4,4), K (3,3)),
    plus the moving-car masks (N,H,W) bool as a fifth item with ``with_moving``.

    Same arguments, same arrays (what ``savo synth`` writes for that drive and camera).
    """
    d = make_drive(world_seed, drive, frames, size)
    rgb, depth, moving = zip(*d.frames(cam, noise))
    out = (np.stack(rgb), np.stack(depth), d.poses(cam), d.K.copy())
    return out + (np.stack(moving),) if with_moving else out
