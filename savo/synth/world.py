"""The procedural street world: a winding road and the boxes that line it.

Conventions: world frame x east, y north, z up, metres; the road surface is
the plane z = 0. The road centre line is a curve of straight runs and
constant-curvature arcs, sampled every ``DS`` metres; ``s`` is arc length
along it and ``d`` the signed lateral offset (positive to the left of the
direction of travel). Every object is an oriented box standing on (or
above) the ground: centre (x, y), heading, half-lengths along and across its
heading, and a height interval [z0, z1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

DS = 0.5                # centre-line sampling step, m
LANE = 3.5              # lane width, m; the camera drives in the right lane
ROAD_HALF = 6.0         # kerb offset from the centre line, m (two lanes + parking strips)
PAVE_W = 3.0            # pavement width, m
PAVE_H = 0.15           # kerb height, m

# materials
SKY, ROAD, PAVEMENT, BUILDING, CAR, POLE, TRUNK, CANOPY, CRATE = range(9)


@dataclass(frozen=True)
class World:
    """Centre line samples and object boxes of one drive's world."""
    seed: int
    line_xy: np.ndarray      # (M, 2) centre line points
    line_heading: np.ndarray  # (M,) heading of the tangent, rad (0 = +x)
    line_s: np.ndarray       # (M,) arc length, m
    tree: cKDTree            # over line_xy, for (s, d) of ground points
    box_c: np.ndarray        # (N, 2) centres
    box_cs: np.ndarray       # (N, 2) cos, sin of heading
    box_h: np.ndarray        # (N, 2) half-lengths along / across heading
    box_z: np.ndarray        # (N, 2) z0, z1
    box_mat: np.ndarray      # (N,) material id
    box_color: np.ndarray    # (N, 3) base albedo in [0, 1]
    box_id: np.ndarray       # (N,) texture seed

    def pose_at(self, s: float, d: float) -> tuple[np.ndarray, float]:
        """Point at arc length ``s`` and offset ``d``, and the tangent heading there."""
        i = np.clip(s / DS, 0, len(self.line_s) - 1.001)
        i0 = int(np.floor(i))
        f = i - i0
        p = self.line_xy[i0] * (1 - f) + self.line_xy[i0 + 1] * f
        h0, h1 = self.line_heading[i0], self.line_heading[i0 + 1]
        h = h0 + f * np.arctan2(np.sin(h1 - h0), np.cos(h1 - h0))
        left = np.array([-np.sin(h), np.cos(h)])
        return p + d * left, float(h)

    def road_coords(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, d) of world points (…, 2) relative to the centre line (nearest sample, projected)."""
        flat = xy.reshape(-1, 2)
        _, idx = self.tree.query(flat)
        h = self.line_heading[idx]
        rel = flat - self.line_xy[idx]
        along = rel[:, 0] * np.cos(h) + rel[:, 1] * np.sin(h)
        d = -rel[:, 0] * np.sin(h) + rel[:, 1] * np.cos(h)
        s = self.line_s[idx] + along
        return s.reshape(xy.shape[:-1]), d.reshape(xy.shape[:-1])


def _centre_line(rng: np.random.Generator, length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Straight runs and arcs (radius 35-90 m, turns of 20-80 degrees), sampled every DS."""
    n = int(np.ceil(length / DS)) + 2
    curvature = np.zeros(n)
    i = int(60 / DS)                          # start straight
    while i < n:
        run = int(rng.uniform(40, 120) / DS)
        i += run
        radius = rng.uniform(35, 90)
        turn = np.deg2rad(rng.uniform(20, 80))
        arc = int(radius * turn / DS)
        curvature[i:i + arc] = rng.choice([-1, 1]) / radius
        i += arc
    heading = np.concatenate([[0.0], np.cumsum(curvature[:-1] * DS)])
    heading += rng.uniform(-np.pi, np.pi)
    step = np.stack([np.cos(heading), np.sin(heading)], 1) * DS
    mid = 0.5 * (step[:-1] + step[1:])       # midpoint rule for smoother positions
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(mid, 0)])
    s = np.arange(n) * DS
    return xy, heading, s


def build_world(seed: int, length: float) -> World:
    """A world whose centre line is ``length`` metres long (the drive uses s >= 60 m)."""
    rng = np.random.default_rng([seed, 7])
    xy, heading, s = _centre_line(rng, length)
    curvature = np.gradient(heading, DS)
    tree = cKDTree(xy)
    boxes: list[tuple] = []           # (s, d, half_along, half_across, z0, z1, mat, colour, yaw_offset)

    def add(si, d, ha, hc, z0, z1, mat, color, yaw=0.0):
        boxes.append((si, d, ha, hc, z0, z1, mat, color, yaw))

    for side in (-1, 1):
        # pavement slabs, slightly overlapping: up to 10 m long on straights, shorter in bends so
        # that the kerb stays within 2 cm of the curve (fewer boxes along a grazing ray)
        si = 0.0
        while si < length:
            ahead = curvature[int(si / DS):int((si + 10.0) / DS) + 1]
            k = np.abs(ahead).max() if ahead.size else 0.0
            seg = 10.0 if k < 1e-6 else float(np.clip(np.sqrt(8 * 0.02 / k), 2.0, 10.0))
            add(si + seg / 2, side * (ROAD_HALF + PAVE_W / 2), seg / 2 + 0.1, PAVE_W / 2, 0.0, PAVE_H,
                PAVEMENT, (0.55, 0.55, 0.53))
            si += seg
        # facades at varying set-backs
        si = rng.uniform(0, 10)
        while si < length:
            w = rng.uniform(8, 22)
            if rng.random() < 0.85:
                setback = rng.uniform(0.5, 6.0)
                depth = rng.uniform(8, 14)
                d0 = ROAD_HALF + PAVE_W + setback
                hue = rng.uniform(0, 1)
                base = np.array([0.55 + 0.3 * hue, 0.42 + 0.2 * rng.random(), 0.30 + 0.35 * (1 - hue)])
                add(si + w / 2, side * (d0 + depth / 2), w / 2 - 0.3, depth / 2, 0.0, rng.uniform(6, 24),
                    BUILDING, tuple(np.clip(base * rng.uniform(0.7, 1.1), 0, 1)))
            si += w + (rng.uniform(1, 6) if rng.random() < 0.4 else 0.6)
        # parked cars in the parking strip
        si = rng.uniform(0, 15)
        while si < length:
            if rng.random() < 0.55:
                col = tuple(rng.uniform(0.1, 0.9, 3))
                d = side * (LANE + 1.15 + rng.uniform(-0.15, 0.15))
                yaw = rng.uniform(-0.04, 0.04)
                add(si, d, 2.2, 0.9, 0.15, 0.95, CAR, col, yaw)
                add(si - 0.2, d, 1.2, 0.8, 0.95, 1.45, CAR, tuple(0.6 * np.array(col)), yaw)
            si += rng.uniform(6, 14)
        # poles, trees and crates on the pavement
        si = rng.uniform(0, 10)
        while si < length:
            r = rng.random()
            d = side * (ROAD_HALF + 0.6)
            if r < 0.35:
                add(si, d, 0.09, 0.09, 0.0, rng.uniform(5, 8), POLE, (0.45, 0.46, 0.5))
            elif r < 0.8:
                add(si, side * (ROAD_HALF + 1.4), 0.18, 0.18, 0.0, 2.8, TRUNK, (0.35, 0.25, 0.15))
                c = rng.uniform(1.3, 2.0)
                add(si, side * (ROAD_HALF + 1.4), c, c, 2.4, 2.4 + rng.uniform(2.5, 4.0), CANOPY,
                    (0.2, 0.45 + 0.15 * rng.random(), 0.15), rng.uniform(0, 1.5))
            else:
                add(si, side * (ROAD_HALF + 2.2), 0.5, 0.5, 0.0, rng.uniform(0.8, 1.2), CRATE,
                    tuple(rng.uniform(0.3, 0.8, 3)))
            si += rng.uniform(7, 18)

    arr = np.array([b[:6] for b in boxes], np.float64)
    si, d = arr[:, 0], arr[:, 1]
    i = np.clip(np.round(si / DS).astype(int), 0, len(s) - 1)
    h = heading[i] + np.array([b[8] for b in boxes])
    c = xy[i] + d[:, None] * np.stack([-np.sin(heading[i]), np.cos(heading[i])], 1)
    cs = np.stack([np.cos(h), np.sin(h)], 1)
    half = arr[:, 2:4]
    mat = np.array([b[6] for b in boxes], np.int16)
    # drop any box that reaches into the carriageway somewhere along a bend
    corners = np.concatenate([c] + [c + a * half[:, :1] * cs + b * half[:, 1:] * np.stack([-cs[:, 1], cs[:, 0]], 1)
                                    for a in (-1, 1) for b in (-1, 1)])
    dist, _ = tree.query(corners)
    limit = np.select([mat == CAR, mat == CANOPY], [LANE + 0.1, LANE + 0.8], ROAD_HALF - 0.05)
    keep = (dist.reshape(5, -1) >= limit[None]).all(0)
    return World(seed=seed, line_xy=xy, line_heading=heading, line_s=s, tree=tree,
                 box_c=c[keep], box_cs=cs[keep], box_h=half[keep], box_z=arr[keep, 4:6],
                 box_mat=mat[keep], box_color=np.array([b[7] for b in boxes], np.float32)[keep],
                 box_id=np.arange(len(boxes))[keep] + 1000 * (seed % 1000))
