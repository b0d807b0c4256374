"""Independently moving cars: oncoming traffic on the route's other side, frame by frame.

Conventions: a car drives the route backwards (towards smaller arc length)
in the lane at ``+lane/2`` (or, on two-lane streets, ``+3 lane/2``) at its
own cruising speed, slowing in bends as the camera's car does; it rests on
the terrain's tangent plane. :func:`traffic_boxes` gives the boxes of all
cars at one frame; frame k is at time k / 10 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from savo.synth.path import A_LAT, RATE_HZ, START_S
from savo.synth.roads import DS, RoadNet
from savo.synth.terrain import Terrain
from savo.synth.world import Boxes, BoxList, _car_colour, add_car


@dataclass(frozen=True)
class Traffic:
    """Route arc length (frames, cars) of every car (nan: off the map), their lane offsets, colours and seeds."""
    s: np.ndarray
    d: np.ndarray
    colour: np.ndarray
    ident: np.ndarray


def plan_traffic(rng: np.random.Generator, net: RoadNet, frames: int) -> Traffic:
    """Oncoming cars every 50-180 m along the route, each at its own speed in one of the oncoming lanes."""
    sec = net.section
    end = (net.n_route - 2) * DS
    s0, speed, d, colour = [], [], [], []
    pos = START_S + rng.uniform(20.0, 80.0)
    while pos < end:                    # drawn along the route: a longer route keeps the same first cars
        s0.append(pos)
        speed.append(rng.uniform(7.0, 13.0))
        d.append(sec.lane * (1.5 if sec.lanes > 1 and rng.random() < 0.5 else 0.5))
        colour.append(_car_colour(rng))
        pos += rng.uniform(50.0, 180.0)
    s0, speed = np.array(s0), np.array(speed)
    grid = np.arange(net.n_route) * DS
    bend = np.sqrt(A_LAT / np.maximum(np.abs(net.curvature[:net.n_route]), 1e-9))
    s = np.empty((frames, len(s0)))
    cur = s0.copy()
    dt = 1.0 / RATE_HZ / 4
    for k in range(frames):
        s[k] = cur
        for _ in range(4):
            cur = cur - np.minimum(speed, np.interp(cur, grid, bend)) * dt
    s[s < 3.0] = np.nan
    return Traffic(s=s, d=np.array(d), colour=np.array(colour).reshape(-1, 3),
                   ident=2 * 10**9 + np.arange(len(s0)))


def traffic_boxes(traffic: Traffic, net: RoadNet, terrain: Terrain, frame: int) -> Boxes:
    """The boxes of every car on the map at ``frame`` (body and cabin each)."""
    boxes = BoxList()
    live = np.nonzero(np.isfinite(traffic.s[frame]))[0]
    if live.size:
        p, h = net.route_point(traffic.s[frame, live], traffic.d[live])
        for j, k in enumerate(live):
            add_car(boxes, terrain, p[j], float(h[j]) + np.pi, traffic.colour[k], int(traffic.ident[k]))
    return boxes.build()
