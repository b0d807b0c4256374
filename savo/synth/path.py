"""The camera's drive: a speed profile with stops along the right lane, at 10 Hz.

Conventions: poses are ``T_w_c`` (camera-to-world, 4x4 float64) of a level
camera in KITTI camera axes (x right, y down, z forward) whose optical centre
is ``CAM_HEIGHT`` metres above the road; the world frame is that of
:mod:`savo.synth.world` (x east, y north, z up).
"""

from __future__ import annotations

import numpy as np

from savo.synth.world import LANE, World

RATE_HZ = 10.0
CAM_HEIGHT = 1.65
START_S = 60.0          # arc length where the drive starts (world behind it is populated)


def speed_profile(rng: np.random.Generator, frames: int) -> np.ndarray:
    """Speed (m/s) of each frame interval: cruising at 4-11 m/s, smooth changes, stops of 0.8-2 s.

    Interval k is the motion between frame k and k + 1; a stop is a run of
    intervals with speed exactly 0, so those frames are exactly static.
    """
    v = np.empty(frames + 200)
    cur = rng.uniform(5, 10)
    i = 0
    while i < frames:
        if rng.random() < 0.3 and i > 0:            # slow down, stand still, pull away
            ramp = int(rng.integers(10, 20))
            hold = int(rng.integers(8, 21))
            v[i:i + ramp] = cur * 0.5 * (1 + np.cos(np.linspace(0, np.pi, ramp)))
            v[i + ramp:i + ramp + hold] = 0.0
            i += ramp + hold
            nxt = rng.uniform(4, 11)
            v[i:i + ramp] = nxt * 0.5 * (1 - np.cos(np.linspace(0, np.pi, ramp)))
            i += ramp
            cur = nxt
        else:                                         # cruise, then ease to a new speed
            run = int(rng.integers(15, 40))
            nxt = rng.uniform(4, 11)
            blend = 0.5 * (1 - np.cos(np.linspace(0, np.pi, run)))
            v[i:i + run] = cur + (nxt - cur) * blend
            i += run
            cur = nxt
    v = v[:frames]
    v[np.abs(v) < 1e-9] = 0.0
    return v


def camera_poses(world: World, speeds: np.ndarray) -> np.ndarray:
    """``T_w_c`` of the len(speeds) + 1 frames, driving the right lane from ``START_S``."""
    s = START_S + np.concatenate([[0.0], np.cumsum(speeds / RATE_HZ)])
    poses = np.empty((len(s), 4, 4))
    for k, sk in enumerate(s):
        p, h = world.pose_at(float(sk), -LANE / 2)
        fwd = np.array([np.cos(h), np.sin(h), 0.0])
        right = np.array([np.sin(h), -np.cos(h), 0.0])
        down = np.array([0.0, 0.0, -1.0])
        poses[k] = np.eye(4)
        poses[k, :3, :3] = np.stack([right, down, fwd], 1)
        poses[k, :3, 3] = [p[0], p[1], CAM_HEIGHT]
    return poses
