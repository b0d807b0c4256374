"""The procedural street world: roads on rolling terrain and the boxes that line them.

Conventions: world frame x east, y north, z up, metres. The ground is the
terrain of :mod:`savo.synth.terrain`; roads are those of
:mod:`savo.synth.roads`. Every object is an oriented box: centre (x, y),
heading, half-lengths along and across its heading (local axes a1, a2), and
a bottom and top face that are planes ``z = z_c + g1 l1 + g2 l2`` in the
local coordinates (l1, l2): things resting on the ground (pavement slabs,
cars, hedges, crates) take the terrain's tangent plane at their centre,
buildings, poles and trees stand level and reach below the ground.
``zref`` is the ground height a box's texture counts storeys from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from savo.synth.roads import DS, PAVE_H, PAVE_W, RoadNet
from savo.synth.terrain import Terrain, make_terrain
from savo.synth.texture import Textures, make_textures

# materials of boxes (the ground is no box: savo.synth.rays.GROUND)
PAVEMENT, BUILDING, CAR, POLE, TRUNK, CANOPY, CRATE, HEDGE, SIGN = range(1, 10)
# facade styles (BUILDING); a CAR box of style 1 is a cabin
BRICK, PLASTER, CONCRETE, GLASS = range(4)
MAX_GRADE = 0.03
SETBACK = (0.5, 6.0)    # m between the pavement and a facade
P_PARKED = 0.55         # share of kerb slots with a parked car


@dataclass(frozen=True)
class Boxes:
    """Struct of arrays of N boxes (see the module docstring)."""
    c: np.ndarray         # (N, 2) centres
    cs: np.ndarray        # (N, 2) cos, sin of heading (axis a1)
    h: np.ndarray         # (N, 2) half-lengths along a1, a2
    z: np.ndarray         # (N, 2) bottom and top plane heights at the centre
    g: np.ndarray         # (N, 2) slope of both planes along a1, a2
    zref: np.ndarray      # (N,) ground height for texture coordinates
    mat: np.ndarray       # (N,) material
    style: np.ndarray     # (N,) style within the material
    color: np.ndarray     # (N, 3) base albedo
    ident: np.ndarray     # (N,) texture seed
    params: np.ndarray    # (N, 4) material parameters (facades: storey, window width, window period, sill)

    def __len__(self) -> int:
        return len(self.mat)

    @staticmethod
    def concat(parts: list["Boxes"]) -> "Boxes":
        return Boxes(*(np.concatenate([getattr(p, f) for p in parts]) for f in Boxes.__dataclass_fields__))

    def take(self, keep: np.ndarray) -> "Boxes":
        return Boxes(*(getattr(self, f)[keep] for f in Boxes.__dataclass_fields__))


class BoxList:
    """Collects boxes before they become a :class:`Boxes`."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, c, heading, ha, hc, z0, z1, mat, color, *, g=(0.0, 0.0), zref=0.0, style=0, ident=0,
            params=(0.0, 0.0, 0.0, 0.0)) -> None:
        self.rows.append((c[0], c[1], heading, ha, hc, z0, z1, g[0], g[1], zref, mat, style,
                          *color, ident, *params))

    def build(self) -> Boxes:
        a = np.array(self.rows, np.float64).reshape(-1, 20)
        return Boxes(c=a[:, 0:2], cs=np.stack([np.cos(a[:, 2]), np.sin(a[:, 2])], 1), h=a[:, 3:5],
                     z=a[:, 5:7], g=a[:, 7:9], zref=a[:, 9], mat=a[:, 10].astype(np.int16),
                     style=a[:, 11].astype(np.int16), color=a[:, 12:15].astype(np.float32),
                     ident=a[:, 15].astype(np.int64), params=a[:, 16:20].astype(np.float32))


@dataclass(frozen=True)
class World:
    """Everything static about one drive's world."""
    seed: int
    roads: RoadNet
    terrain: Terrain
    boxes: Boxes
    textures: Textures
    sun: np.ndarray           # (3,) unit vector towards the sun
    asphalt: float            # base albedo of the road surface


def resting(terrain: Terrain, c, heading: float, z0: float, z1: float):
    """(z0, z1, g) of a box resting on the terrain's tangent plane at c, z0/z1 above the ground."""
    h, gx, gy = terrain.height_grad(np.array([c[0]]), np.array([c[1]]))
    a1 = np.array([np.cos(heading), np.sin(heading)])
    g = (float(gx[0] * a1[0] + gy[0] * a1[1]), float(-gx[0] * a1[1] + gy[0] * a1[0]))
    return float(h[0]) + z0, float(h[0]) + z1, g, float(h[0])


def _standing(terrain: Terrain, c, radius: float, height: float):
    """(z0, z1, zref) of a level box standing on the ground at c and reaching below it."""
    h = float(terrain.height(np.array([c[0]]), np.array([c[1]]))[0])
    return h - 0.6 - MAX_GRADE * radius, h + height, h


def _facade(rng, boxes: BoxList, terrain, c, heading, ha, hc, height, ident) -> None:
    """A building of a random facade style, colour and window grid."""
    style = int(rng.choice([BRICK, PLASTER, CONCRETE, GLASS], p=[0.35, 0.3, 0.2, 0.15]))
    if style == BRICK:
        base = rng.choice([[0.55, 0.27, 0.18], [0.62, 0.42, 0.28], [0.75, 0.63, 0.45], [0.45, 0.22, 0.17]])
    elif style == PLASTER:
        base = rng.uniform([0.6, 0.55, 0.45], [0.95, 0.9, 0.85])
    elif style == CONCRETE:
        base = np.full(3, rng.uniform(0.45, 0.7)) * rng.uniform(0.95, 1.05, 3)
    else:
        base = rng.choice([[0.25, 0.35, 0.42], [0.3, 0.38, 0.35], [0.35, 0.36, 0.42]])
    base = np.clip(np.asarray(base) * rng.uniform(0.85, 1.1), 0, 1)
    storey = rng.uniform(2.9, 3.6)
    params = (storey, rng.uniform(0.9, 1.6), rng.uniform(2.2, 3.6), rng.uniform(0.8, 1.0))
    z0, z1, zref = _standing(terrain, c, np.hypot(ha, hc), height)
    boxes.add(c, heading, ha, hc, z0, z1, BUILDING, base, zref=zref, style=style, ident=ident, params=params)


def _line_point(net: RoadNet, idx: np.ndarray, d: float):
    """The point at offset d (left positive) from centre-line sample ``idx``."""
    left = np.stack([-np.sin(net.heading[idx]), np.cos(net.heading[idx])], -1)
    return net.xy[idx] + d * left


def _place_along(seed: list, net: RoadNet, terrain: Terrain, road: int, side: int, reach: float, boxes: BoxList,
                 ident_base: int) -> None:
    """Pavement, facades, parked cars, trees, poles, signs, hedges and crates on one side of ``road``,
    up to arc length ``reach``; each kind from its own random stream ``seed + [kind]`` drawn along the
    road, so a longer reach only adds boxes."""
    line = _Kerbside(net, terrain, road, side, reach, boxes)
    for kind, place in enumerate((_pavement, _facades, _parked_cars, _furniture)):
        line.count = ident_base + kind * 100_000     # texture seeds: kinds apart by 10**5, so a longer reach keeps them
        place(line, np.random.default_rng([*seed, kind]))


class _Kerbside:
    """One side (``side`` = ±1) of one road up to arc length ``reach``, and the boxes placed along it."""

    def __init__(self, net: RoadNet, terrain: Terrain, road: int, side: int, reach: float, boxes: BoxList):
        self.net, self.terrain, self.side, self.boxes = net, terrain, side, boxes
        self.sec = net.section
        self.sel = np.nonzero(net.road == road)[0]
        self.length = min((len(self.sel) - 1) * DS, reach)
        self.count = 0

    def idx_at(self, s: float) -> int:
        """The road sample at arc length ``s``."""
        return self.sel[min(int(round(s / DS)), len(self.sel) - 1)]

    def near_junction(self, s: float, r: float = 25.0) -> bool:
        jxy = self.net.junction_xy
        return len(jxy) > 0 and np.abs(jxy - self.net.xy[self.idx_at(s)]).max(1).min() < r

    def ident(self) -> int:
        """The next texture seed."""
        self.count += 1
        return self.count

    def point(self, i: int, offset: float) -> np.ndarray:
        """The point ``offset`` m from road sample ``i`` towards this side."""
        return _line_point(self.net, i, self.side * offset)


def _pavement(line: _Kerbside, rng: np.random.Generator) -> None:
    """Pavement slabs: short near junctions and in bends, so that the kerb follows the kerb line."""
    net, sec = line.net, line.sec
    si = 0.0
    while si < line.length:
        k = np.abs(net.curvature[line.sel[int(si / DS):int((si + 10.0) / DS) + 1]]).max(initial=0.0)
        seg = 1.5 if line.near_junction(si) else (10.0 if k < 1e-6 else float(np.clip(np.sqrt(0.16 / k), 1.5, 10.0)))
        i = line.idx_at(si + seg / 2)
        c = line.point(i, sec.half + PAVE_W / 2)
        z0, z1, g, zr = resting(line.terrain, c, net.heading[i], -0.4, PAVE_H)
        line.boxes.add(c, net.heading[i], seg / 2 + 0.05, PAVE_W / 2, z0, z1, PAVEMENT,
                       np.array([0.62, 0.6, 0.57]) * rng.uniform(0.9, 1.1), g=g, zref=zr, ident=line.ident())
        si += seg


def _facades(line: _Kerbside, rng: np.random.Generator) -> None:
    """Facades at varying set-backs, some with a hedge in front."""
    net, sec, terrain = line.net, line.sec, line.terrain
    si = rng.uniform(0, 8)
    while si < line.length:
        w = rng.uniform(8, 22)
        if rng.random() < 0.88:
            setback = rng.uniform(*SETBACK)
            depth = rng.uniform(8, 14)
            d0 = sec.half + PAVE_W + setback
            i = line.idx_at(si + w / 2)
            _facade(rng, line.boxes, terrain, line.point(i, d0 + depth / 2), net.heading[i],
                    w / 2 - 0.3, depth / 2, rng.uniform(6, 24), line.ident())
            if setback > 1.6 and rng.random() < 0.45:
                hc = rng.uniform(0.3, 0.5)
                c = line.point(i, sec.half + PAVE_W + 0.3 + hc)
                z0, z1, g, zr = resting(terrain, c, net.heading[i], -0.3, rng.uniform(0.8, 1.6))
                line.boxes.add(c, net.heading[i], w / 2 - 0.5, hc, z0, z1, HEDGE,
                               np.array([0.16, 0.3, 0.1]) * rng.uniform(0.8, 1.2, 3), g=g, zref=zr,
                               ident=line.ident())
        si += w + (rng.uniform(2, 8) if rng.random() < 0.35 else 0.6)


def _parked_cars(line: _Kerbside, rng: np.random.Generator) -> None:
    """Parked cars along the kerb."""
    si = rng.uniform(0, 12)
    while si < line.length:
        if rng.random() < P_PARKED:
            i = line.idx_at(si)
            c = line.point(i, line.sec.half - 1.15 + rng.uniform(-0.12, 0.12))
            yaw = line.net.heading[i] + rng.uniform(-0.04, 0.04) + (np.pi if rng.random() < 0.15 else 0.0)
            add_car(line.boxes, line.terrain, c, yaw, _car_colour(rng), line.ident())
        si += rng.uniform(6, 14)


def _furniture(line: _Kerbside, rng: np.random.Generator) -> None:
    """Trees, lamp poles, sign posts and crates on the pavement."""
    sec, terrain, boxes = line.sec, line.terrain, line.boxes
    si = rng.uniform(0, 10)
    while si < line.length:
        r = rng.random()
        i = line.idx_at(si)
        hd = line.net.heading[i]
        if r < 0.25:
            c = line.point(i, sec.half + 0.5)
            z0, z1, zr = _standing(terrain, c, 0.1, rng.uniform(5, 8))
            boxes.add(c, hd, 0.08, 0.08, z0, z1, POLE, (0.45, 0.46, 0.5), zref=zr, ident=line.ident())
        elif r < 0.35:
            c = line.point(i, sec.half + 0.45)
            z0, z1, zr = _standing(terrain, c, 0.05, rng.uniform(2.6, 3.2))
            boxes.add(c, hd, 0.04, 0.04, z0, z1, POLE, (0.55, 0.56, 0.58), zref=zr, ident=line.ident())
            boxes.add(c, hd, 0.025, 0.3, z1 - 0.75, z1, SIGN,
                      rng.choice([[0.85, 0.1, 0.1], [0.1, 0.25, 0.7], [0.9, 0.75, 0.1]]), zref=zr,
                      style=int(rng.integers(3)), ident=line.ident())
        elif r < 0.8:
            c = line.point(i, sec.half + 1.4)
            trunk_h = rng.uniform(2.2, 3.0)
            z0, z1, zr = _standing(terrain, c, 0.2, trunk_h + 0.5)
            boxes.add(c, hd, 0.16, 0.16, z0, z1, TRUNK, (0.33, 0.25, 0.17), zref=zr, ident=line.ident())
            crown = rng.uniform(1.3, 2.1)
            lo, hi = zr + trunk_h, zr + trunk_h + rng.uniform(2.5, 4.5)
            colour = np.array([0.2, 0.42, 0.13]) * rng.uniform(0.8, 1.2, 3)
            yaw = rng.uniform(0, np.pi / 2)
            for turn in (0.0, np.pi / 4):       # two boxes at 45 degrees: a rounder crown
                boxes.add(c, hd + yaw + turn, crown, crown, lo, hi, CANOPY, colour, zref=zr, ident=line.ident())
        else:
            c = line.point(i, sec.half + 2.2)
            z0, z1, g, zr = resting(terrain, c, hd, -0.2, rng.uniform(0.8, 1.2))
            boxes.add(c, hd, 0.45, 0.45, z0, z1, CRATE, rng.uniform(0.3, 0.8, 3), g=g, zref=zr, ident=line.ident())
        si += rng.uniform(6, 16)


def _end_building(rng, net: RoadNet, terrain: Terrain, arm: int, boxes: BoxList, ident: int) -> None:
    """A building across the end of side street ``arm`` (road ``arm + 1``)."""
    end = net.arm_ends[arm]
    e = end[2:]
    depth = rng.uniform(8, 14)
    c = end[:2] + e * (depth / 2 + 1.0)
    _facade(rng, boxes, terrain, c, float(np.arctan2(e[1], e[0])) + np.pi / 2,
            net.section.half + PAVE_W + rng.uniform(4, 10), depth / 2, rng.uniform(8, 24), ident)


def _car_colour(rng) -> np.ndarray:
    """Car paint: white, silver, grey or black (45 %), else any colour."""
    if rng.random() < 0.45:                             # white, silver, grey, black
        return np.full(3, rng.choice([0.85, 0.65, 0.4, 0.12])) * rng.uniform(0.95, 1.05, 3)
    return rng.uniform(0.1, 0.85, 3)


def add_car(boxes: BoxList, terrain: Terrain, c, yaw: float, colour, ident: int) -> None:
    """A car (body and cabin) resting on the ground at c, facing ``yaw``."""
    z0, z1, g, zr = resting(terrain, c, yaw, 0.22, 0.95)
    boxes.add(c, yaw, 2.2, 0.88, z0, z1, CAR, colour, g=g, zref=zr, ident=ident)
    off = np.array([np.cos(yaw), np.sin(yaw)]) * -0.25
    z0, z1, g, zr = resting(terrain, c + off, yaw, 0.95, 1.45)
    boxes.add(c + off, yaw, 1.25, 0.8, z0, z1, CAR, colour, g=g, zref=zr, style=1, ident=ident)


def _outline(b: Boxes, step: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """Points on each box's outline (every <= step m) and its centre, with the box index of each."""
    pts, owner = [b.c], [np.arange(len(b))]
    a1, a2 = b.cs, np.stack([-b.cs[:, 1], b.cs[:, 0]], 1)
    corners = [b.c + sx * b.h[:, :1] * a1 + sy * b.h[:, 1:] * a2 for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    longest = int(np.ceil(2 * b.h.max() / step)) if len(b) else 1
    for k in range(4):
        p, q = corners[k], corners[(k + 1) % 4]
        for f in np.linspace(0, 1, longest + 1)[:-1]:
            pts.append(p + f * (q - p))
            owner.append(np.arange(len(b)))
    return np.concatenate(pts), np.concatenate(owner)


def _clearance(b: Boxes, tree: cKDTree) -> np.ndarray:
    """Smallest distance of each box's outline from the centre-line samples of ``tree``."""
    pts, owner = _outline(b)
    dist, _ = tree.query(pts)
    out = np.full(len(b), np.inf)
    np.minimum.at(out, owner, dist)
    return out


def world_terrain(seed: int) -> Terrain:
    """The terrain of the world of ``seed``: slopes up to 60-100 % of ``MAX_GRADE``."""
    return make_terrain(np.random.default_rng([seed, 8]), np.random.default_rng([seed, 8, 1]).uniform(0.6, 1.0)
                        * MAX_GRADE)


def build_world(seed: int, net: RoadNet, cameras: np.ndarray, reach: float) -> World:
    """The world of road network ``net`` as far as cameras at ``cameras`` (n, 2) can see (``reach`` m):
    boxes along the route and along the side streets that come that close, terrain, sun and textures,
    all from ``seed``."""
    section = net.section
    terrain = world_terrain(seed)
    seen = cKDTree(np.asarray(cameras, np.float64).reshape(-1, 2))
    margin = reach + 2 * (section.half + PAVE_W + 25.0)       # boxes stand up to this far from their road
    route = net.road == 0
    near = np.nonzero(route & (seen.query(net.xy)[0] < margin))[0]
    reach_s = float(net.s[near].max()) + 30.0 if near.size else 0.0
    boxes = BoxList()
    arms = [a for a in range(len(net.arm_ends)) if (seen.query(net.xy[net.road == a + 1])[0] < margin).any()]
    for road in [0] + [a + 1 for a in arms]:
        key = 0 if road == 0 else 1 + int(net.arm_key[road - 1])
        for side in (-1, 1):       # one random stream per street side: a longer route keeps the same boxes
            _place_along([seed, 7, key, side + 1], net, terrain, road, side,
                         reach_s if road == 0 else np.inf, boxes, 1000 * (seed % 1000) + 10**6 * (2 * key + side + 1))
    b = boxes.build()
    limit = np.select([b.mat == PAVEMENT, b.mat == CAR, b.mat == CANOPY, b.mat == BUILDING, b.mat == HEDGE],
                      [section.half - 0.05, section.carriageway + 0.1, section.carriageway + 0.8,
                       section.half + PAVE_W + 0.3, section.half + PAVE_W - 0.05], section.half + 0.2)
    parts = [b.take(_clearance(b, net.tree) >= limit)]
    for a in arms:                 # the building that ends a side street may touch its end, no other road
        cap = BoxList()
        _end_building(np.random.default_rng([seed, 7, 1 + int(net.arm_key[a]), 9]), net, terrain, a, cap,
                      10**9 + int(net.arm_key[a]))
        cb = cap.build()
        if _clearance(cb, cKDTree(net.xy[net.road != a + 1]))[0] >= section.half + PAVE_W + 0.3:
            parts.append(cb)
    rng = np.random.default_rng([seed, 9])
    az, el = rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(25, 60))
    sun = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
    return World(seed=seed, roads=net, terrain=terrain, boxes=Boxes.concat(parts), textures=make_textures(seed),
                 sun=sun, asphalt=float(rng.uniform(0.26, 0.38)))
