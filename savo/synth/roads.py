"""The street network of a world: the route a drive follows, the side streets at its junctions.

Conventions: world frame x east, y north, metres (heights are the terrain's,
:mod:`savo.synth.terrain`). Every road is a centre line sampled every ``DS``
metres with its heading (rad, 0 = +x) and arc length ``s``; ``d`` is the
signed lateral offset (positive to the left of the direction of travel).
Road 0 is the route (straight runs, curves of radius ``CURVE_RADIUS``,
junctions); side streets ("arms") are roads 1, 2, ... All roads of a world
share one cross-section. What the network looks like: docs/synth.md, "The world".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

DS = 0.5                # centre-line sampling step, m
PAVE_W = 3.0            # pavement width, m
PAVE_H = 0.15           # kerb height, m
TURN_RADIUS = (9.0, 13.0)       # centre-line radius of a 90-degree turn at a junction, m
CURVE_RADIUS = (15.0, 120.0)    # radius of a bend between junctions, m (log-uniform)
STRAIGHT = (5.0, 30.0)          # length of the straight between two junctions or bends, m
P_JUNCTION = 0.3                # share of junctions (the rest are bends)
P_STRAIGHT_ON = 0.15            # chance of going straight on at a junction (left, right: half the rest each)
BEND_ANGLE = ((50.0, 90.0), (40.0, 90.0))   # degrees, radius under / over 40 m


@dataclass(frozen=True)
class CrossSection:
    """Lanes per direction, lane width, and the kerb's offset from the centre line (m)."""
    lanes: int
    lane: float
    half: float

    @property
    def carriageway(self) -> float:
        """Offset of the outer edge of the driving lanes (beyond it: the parking strip)."""
        return self.lanes * self.lane


NARROW = CrossSection(lanes=1, lane=3.5, half=6.0)
WIDE = CrossSection(lanes=2, lane=3.25, half=8.7)


@dataclass(frozen=True)
class Pieces:
    """Straight lines (kappa = 0) and circular arcs of every road: start point, start heading, length,
    curvature (1/m, positive to the left), arc length at the start along its road, and road id."""
    x0: np.ndarray
    y0: np.ndarray
    h0: np.ndarray
    length: np.ndarray
    kappa: np.ndarray
    s0: np.ndarray
    road: np.ndarray

    def at(self, i: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, heading) at distance u along pieces i."""
        k, h0 = self.kappa[i], self.h0[i]
        h = h0 + k * u
        straight = np.abs(k) < 1e-12
        ks = np.where(straight, 1.0, k)
        x = self.x0[i] + np.where(straight, u * np.cos(h0), (np.sin(h) - np.sin(h0)) / ks)
        y = self.y0[i] + np.where(straight, u * np.sin(h0), (np.cos(h0) - np.cos(h)) / ks)
        return x, y, h

    def project(self, x: np.ndarray, y: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, d, distance) of points relative to piece i (s clamped to the piece; distance to the piece)."""
        k, h0, L = self.kappa[i], self.h0[i], self.length[i]
        if abs(k) < 1e-12:
            rx, ry = x - self.x0[i], y - self.y0[i]
            along = rx * np.cos(h0) + ry * np.sin(h0)
            d = -rx * np.sin(h0) + ry * np.cos(h0)
            u = np.clip(along, 0.0, L)
            return self.s0[i] + u, d, np.hypot(along - u, d)
        R = 1.0 / k                              # signed: centre at start + R * left(h0)
        ox, oy = self.x0[i] - R * np.sin(h0), self.y0[i] + R * np.cos(h0)
        wx, wy = x - ox, y - oy
        r = np.hypot(wx, wy)
        # angle swept from the start radius (-left(h0) * R) to w, in the direction of travel
        sx, sy = self.x0[i] - ox, self.y0[i] - oy
        ang = np.arctan2(sx * wy - sy * wx, sx * wx + sy * wy) * np.sign(k)
        sweep = abs(k) * L
        ang = np.where(ang < -0.5 * (2 * np.pi - sweep), ang + 2 * np.pi, ang)
        u = np.clip(ang, 0.0, sweep) / abs(k)
        d = (abs(R) - r) * np.sign(k)
        ex, ey, _ = self.at(np.array([i]), np.array([L]))
        inside = (ang >= 0) & (ang <= sweep)
        ends = np.minimum(np.hypot(x - self.x0[i], y - self.y0[i]), np.hypot(x - ex[0], y - ey[0]))
        return self.s0[i] + u, d, np.where(inside, np.abs(d), ends)


@dataclass(frozen=True)
class RoadNet:
    """Every road as lines and arcs (route first), its samples every DS m, junctions, side-street ends."""
    pieces: Pieces
    n_route_pieces: int
    xy: np.ndarray            # (M, 2) samples of every road
    heading: np.ndarray       # (M,)
    curvature: np.ndarray     # (M,) 1/m, positive to the left
    s: np.ndarray             # (M,) arc length along its own road
    road: np.ndarray          # (M,) road id, 0 = route
    n_route: int
    section: CrossSection
    junction_xy: np.ndarray   # (J, 2) centres
    junction_e1: np.ndarray   # (J, 2) unit direction in which the route arrives
    junction_turn: np.ndarray  # (J,) +1 left, -1 right, 0 straight on
    junction_s: np.ndarray    # (J,) route arc length where the junction's turn (or crossing) starts
    arm_ends: np.ndarray      # (A, 4) end point and unit direction of side street a (road a + 1)
    arm_junction: np.ndarray  # (A,) the junction of each side street
    arm_key: np.ndarray       # (A,) 2 x junction + its side street's number there (seeds its furniture)
    tree: cKDTree             # over the samples

    @property
    def route_length(self) -> float:
        p = self.pieces
        i = self.n_route_pieces - 1
        return float(p.s0[i] + p.length[i])

    def _route_piece(self, s: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.pieces.s0[:self.n_route_pieces], s, side="right") - 1, 0,
                       self.n_route_pieces - 1)

    def route_point(self, s: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (n, 2) at route arc lengths ``s`` and offsets ``d``, and the centre-line heading there."""
        s = np.atleast_1d(np.asarray(s, np.float64))
        i = self._route_piece(s)
        x, y, h = self.pieces.at(i, s - self.pieces.s0[i])
        d = np.broadcast_to(np.asarray(d, np.float64), s.shape)
        return np.stack([x - d * np.sin(h), y + d * np.cos(h)], 1), h

    def route_curvature(self, s: np.ndarray) -> np.ndarray:
        """Centre-line curvature of the route at arc lengths ``s`` (1/m, positive to the left)."""
        return self.pieces.kappa[self._route_piece(np.asarray(s, np.float64))]

    def coords(self, x: np.ndarray, y: np.ndarray, centre: np.ndarray, radius: float):
        """(s, d, heading) of points relative to the nearest road among the pieces within ``radius`` of
        ``centre`` (d = inf where none is). Pieces are tried nearest first, and each only on the points
        that its bounding circle could bring closer."""
        p = self.pieces
        mx, my, _ = p.at(np.arange(len(p.x0)), 0.5 * p.length)
        half = 0.5 * p.length                     # a piece lies within half its length of its midpoint
        gap = np.hypot(mx - centre[0], my - centre[1]) - half
        if np.size(x):                            # and no farther from the points' box than ``radius``
            bx = np.maximum(np.maximum(x.min() - mx, mx - x.max()), 0)
            by = np.maximum(np.maximum(y.min() - my, my - y.max()), 0)
            gap = np.where(np.hypot(bx, by) - half < radius, gap, np.inf)
        near = np.nonzero(gap < radius)[0]
        near = near[np.argsort(gap[near])]
        best = np.full(np.shape(x), np.inf)
        s = np.zeros(np.shape(x))
        d = np.full(np.shape(x), np.inf)
        hd = np.zeros(np.shape(x))
        for i in near:
            reach = best + half[i]                 # a point can only come closer where its box distance allows
            sel = np.nonzero((np.abs(x - mx[i]) < reach) & (np.abs(y - my[i]) < reach))[0]
            if sel.size == 0:
                continue
            si, di, dist = p.project(x[sel], y[sel], int(i))
            closer = dist < best[sel]
            idx = sel[closer]
            best[idx] = dist[closer]
            s[idx] = si[closer]
            d[idx] = di[closer]
            hd[idx] = p.h0[i] + p.kappa[i] * (si[closer] - p.s0[i])
        return s, d, hd

    def junction_coords(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Coordinates (a1, a2) of points in the axes (e1, left of e1) of their nearest junction (inf: none)."""
        best = np.full(np.shape(x), np.inf)
        a1 = np.full(np.shape(x), np.inf)
        a2 = np.full(np.shape(x), np.inf)
        for X, e in zip(self.junction_xy, self.junction_e1):
            rx, ry = x - X[0], y - X[1]
            u1, u2 = rx * e[0] + ry * e[1], -rx * e[1] + ry * e[0]
            dist = np.maximum(np.abs(u1), np.abs(u2))
            closer = dist < best
            best = np.where(closer, dist, best)
            a1 = np.where(closer, u1, a1)
            a2 = np.where(closer, u2, a2)
        return a1, a2


def _route(rng: np.random.Generator, length: float, first_event: float, h0: float) -> tuple[list, list]:
    """Pieces [(kind-free: x0, y0, h0, length, kappa)] of the route and its junctions [(piece, turn)]."""
    pieces, junctions = [], []
    x, y, h = 0.0, 0.0, h0
    total = 0.0
    rel = 0.0                                 # heading relative to the first heading

    def add(L, k):
        nonlocal x, y, h, total
        pieces.append((x, y, h, L, k))
        if abs(k) < 1e-12:
            x, y = x + L * np.cos(h), y + L * np.sin(h)
        else:
            x, y = x + (np.sin(h + k * L) - np.sin(h)) / k, y + (np.cos(h) - np.cos(h + k * L)) / k
        h += k * L
        total += L

    add(first_event, 0.0)
    first = True
    while total < length:
        if not first:
            add(rng.uniform(*STRAIGHT), 0.0)
            if total >= length:
                break
        left_ok, right_ok = rel <= 1e-6, rel >= -1e-6
        if rng.random() < (0.7 if first else P_JUNCTION):    # a junction
            turns = ([0] if not first else []) + ([1] if left_ok else []) + ([-1] if right_ok else [])
            weights = np.array([P_STRAIGHT_ON if t == 0 else 0.5 * (1 - P_STRAIGHT_ON) for t in turns])
            turn = int(rng.choice(turns, p=weights / weights.sum()))
            junctions.append((len(pieces), turn))
            if turn == 0:
                add(20.0, 0.0)
            else:
                radius = rng.uniform(*TURN_RADIUS)
                add(radius * np.pi / 2, turn / radius)          # exactly 90 degrees
                rel += turn * np.pi / 2
        else:                                                   # a bend
            radius = float(np.exp(rng.uniform(np.log(CURVE_RADIUS[0]), np.log(CURVE_RADIUS[1]))))
            angle = np.deg2rad(rng.uniform(*BEND_ANGLE[0 if radius < 40 else 1]))
            if first:
                angle = max(angle, np.deg2rad(45))
            sign = float(rng.choice([-1.0, 1.0]))
            if abs(rel + sign * angle) > np.pi / 2:
                sign = -sign
            angle = max(min(angle, np.pi / 2 - sign * rel), np.deg2rad(5))   # never beyond 90 degrees off
            add(radius * angle, sign / radius)
            rel += sign * angle
        first = False
    return pieces, junctions


def build_roads(seed: int, length: float, first_event: float, section: CrossSection) -> RoadNet:
    """The route (at least ``length`` m; its first turn or bend starts at ``first_event`` m) and its side
    streets. The route is drawn event by event and each junction's side streets from their own seed, so a
    longer route begins with the same streets (but may shorten a side street that it comes close to)."""
    rng = np.random.default_rng([seed, 1])
    h0 = rng.uniform(-np.pi, np.pi)
    plist, events = _route(rng, length, first_event, h0)
    P = np.array(plist, np.float64)
    route = Pieces(P[:, 0], P[:, 1], P[:, 2], P[:, 3], P[:, 4],
                   np.concatenate([[0.0], np.cumsum(P[:-1, 3])]), np.zeros(len(P), np.int64))
    total = float(route.s0[-1] + route.length[-1])
    s_route = np.arange(0.0, total, DS)
    i = np.clip(np.searchsorted(route.s0, s_route, side="right") - 1, 0, len(P) - 1)
    rx, ry, rh = route.at(i, s_route - route.s0[i])
    xy = np.stack([rx, ry], 1)
    jxy, je1, jturn, js, arms = _junctions(seed, route, events)
    kept, keys = _side_streets(arms, xy, cKDTree(xy), 2 * (section.half + PAVE_W) + 6.0, section)
    arm_p = [(p[0, 0], p[0, 1], float(np.arctan2(p[1, 1] - p[0, 1], p[1, 0] - p[0, 0])), (len(p) - 1) * DS, 0.0)
             for _, p in kept]
    A = np.array(arm_p, np.float64).reshape(-1, 5)
    pieces = Pieces(np.concatenate([route.x0, A[:, 0]]), np.concatenate([route.y0, A[:, 1]]),
                    np.concatenate([route.h0, A[:, 2]]), np.concatenate([route.length, A[:, 3]]),
                    np.concatenate([route.kappa, A[:, 4]]), np.concatenate([route.s0, np.zeros(len(A))]),
                    np.concatenate([route.road, np.arange(1, len(A) + 1)]))
    parts_xy = [xy] + [p for _, p in kept]
    parts_h = [rh] + [np.full(len(p), a[2]) for (_, p), a in zip(kept, arm_p)]
    parts_k = [route.kappa[i]] + [np.zeros(len(p)) for _, p in kept]
    parts_s = [s_route] + [np.arange(len(p)) * DS for _, p in kept]
    parts_r = [np.zeros(len(xy), np.int32)] + [np.full(len(p), r + 1, np.int32) for r, (_, p) in enumerate(kept)]
    ends = np.array([np.concatenate([p[-1], (p[-1] - p[0]) / np.linalg.norm(p[-1] - p[0])]) for _, p in kept]
                    ).reshape(-1, 4)
    all_xy = np.concatenate(parts_xy)
    return RoadNet(pieces=pieces, n_route_pieces=len(P), xy=all_xy, heading=np.concatenate(parts_h),
                   curvature=np.concatenate(parts_k), s=np.concatenate(parts_s), road=np.concatenate(parts_r),
                   n_route=len(xy), section=section, junction_xy=np.array(jxy).reshape(-1, 2),
                   junction_e1=np.array(je1).reshape(-1, 2), junction_turn=np.array(jturn, np.int64),
                   junction_s=np.array(js), arm_ends=ends, arm_junction=np.array([j for j, _ in kept], np.int64),
                   arm_key=np.array(keys, np.int64),
                   tree=cKDTree(all_xy))


def _junctions(seed: int, route: Pieces, events: list):
    """Each junction of the route's ``events`` (piece, turn): its centre, the unit direction the route arrives
    in, its turn, the route arc length where it starts, and its side streets drawn from their own seed
    as (junction, start, unit direction, length, key)."""
    jxy, je1, jturn, js, arms = [], [], [], [], []
    for j, (piece, turn) in enumerate(events):
        rng = np.random.default_rng([seed, 2, j])
        h = route.h0[piece]
        e1 = np.array([np.cos(h), np.sin(h)])
        left = np.array([-e1[1], e1[0]])
        start = np.array([route.x0[piece], route.y0[piece]])
        if turn == 0:
            X = start + 10.0 * e1
            dirs = [left, -left]
            if rng.random() < 0.35:
                dirs = [dirs[int(rng.integers(2))]]
        else:
            X = start + e1 / abs(route.kappa[piece])
            dirs = [d for d in (e1, -turn * left) if rng.random() > 0.25]
        jxy.append(X)
        je1.append(e1)
        jturn.append(turn)
        js.append(route.s0[piece] + (10.0 if turn == 0 else 0.0))
        for k, e in enumerate(dirs):
            arms.append((len(jxy) - 1, X, e, rng.uniform(40.0, 100.0), 2 * j + k))
    return jxy, je1, jturn, js, arms


def _side_streets(arms: list, xy: np.ndarray, route_tree: cKDTree, clear: float, section: CrossSection):
    """The side streets kept, as (junction, samples every DS m), and their keys: each shortened where it
    would come within ``clear`` m of the route (samples ``xy``) or of an earlier side street, and dropped
    when too short to leave its junction."""
    kept, keys = [], []
    for j, X, e, L, key in arms:
        pts = X + np.arange(0.0, L + 1e-9, DS)[:, None] * e
        stop = len(pts)
        for k, hits in enumerate(route_tree.query_ball_point(pts, clear)):
            if any(np.hypot(*(xy[q] - X)) > clear + 15.0 for q in hits):
                stop = k
                break
        for j2, pts2 in kept:
            if j2 != j and stop:
                dist = np.hypot(*(pts[:stop, None] - pts2[None]).transpose(2, 0, 1)).min(1)
                close = np.nonzero(dist < clear)[0]
                if close.size:
                    stop = min(stop, int(close[0]))
        if stop < len(pts):
            stop = int(stop - np.ceil(PAVE_W / DS))
        if stop * DS >= section.half + PAVE_W + 10.0:
            kept.append((j, pts[:stop]))
            keys.append(key)
    return kept, keys
