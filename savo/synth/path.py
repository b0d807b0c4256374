"""The camera's drive along the route: speed, lane, and a car's attitude on the terrain, at 10 Hz.

Frame rates of ``m`` × 10 Hz (``subframes`` m) sample the same drive at ``m``
frames per 10 Hz frame: every m-th frame is the 10 Hz drive's, exactly, and the
frames between are interpolated along the driver model's 100 Hz steps (speed,
arc length, acceleration) and between 10 Hz frames (the body's roll).

Conventions: poses are ``T_w_c`` (camera-to-world, 4x4 float64) in KITTI
camera axes (x right, y down, z forward); the world frame is that of
:mod:`savo.synth.world` (x east, y north, z up). The car keeps to a lane at
lateral offset ``d(s)`` of the route (:mod:`savo.synth.roads`), its body in
the terrain's tangent plane, pitched by its acceleration (``PITCH_PER_ACC``)
and rolled in bends (``ROLL_PER_ACC``, lag ``ROLL_LAG``); the camera sits
``CAM_HEIGHT`` m above the road. A stop is a run of frames with exactly the
same pose. The driver model: docs/synth.md, "How the car drives".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from savo.synth.roads import DS, RoadNet
from savo.synth.terrain import Terrain

RATE_HZ = 10.0
CAM_HEIGHT = 1.65
START_S = 60.0          # route arc length where every drive starts (the world behind it is populated)
A_LAT = 3.3             # lateral acceleration in bends, m/s^2
CRUISE = (11.0, 15.0)   # cruising speed of a street, m/s
A_BRAKE = 2.0           # planned braking, m/s^2
A_MAX = 3.0             # hardest acceleration or braking, m/s^2
PITCH_PER_ACC = 0.003   # rad of nose-up pitch per m/s^2 of acceleration
ROLL_PER_ACC = 0.004    # rad of roll (towards the outside of a bend) per m/s^2 of lateral acceleration
ROLL_LAG = 0.4          # s: time constant of the body's roll
SUBSTEPS = 10
LOOKAHEAD = 1.0                 # s: the driver brakes for where the car will be this much later
WANDER_AMP = (0.05, 0.12)       # m, each of two sinusoids of the driver's weaving within the lane
WANDER_LENGTH = (50.0, 150.0)   # m, their wavelengths (under 0.5 m/s^2 across at 15 m/s)
BOUNCE = 0.0012                 # m of body bounce per m/s of speed (suspension on a rough road)
BOUNCE_PITCH = 0.00012          # rad of pitch oscillation per m/s of speed
P_STOP_AT_JUNCTION = 0.2        # share of junctions where the car stops at the stop line
TRAFFIC_STOP_EVERY = (400.0, 900.0)   # m between stops in traffic


@dataclass(frozen=True)
class Lanes:
    """Lateral offset d(s) = d0 + sum_k delta_k ramp((s - s0_k) / length_k) + wander(s): lane changes as
    cosine ramps from 0 to 1, and a driver's weaving within the lane (two sinusoids of s)."""
    d0: float
    s0: np.ndarray
    length: np.ndarray
    delta: np.ndarray
    wander_amp: np.ndarray
    wander_len: np.ndarray
    wander_phase: np.ndarray

    def offset(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(d, dd/ds) at arc lengths s."""
        s = np.asarray(s, np.float64)
        x = np.clip((s[..., None] - self.s0) / self.length, 0.0, 1.0)
        d = self.d0 + (self.delta * 0.5 * (1 - np.cos(np.pi * x))).sum(-1)
        inside = (x > 0) & (x < 1)
        dd = (self.delta * 0.5 * np.pi / self.length * np.sin(np.pi * x) * inside).sum(-1)
        k = 2 * np.pi / self.wander_len
        arg = s[..., None] * k + self.wander_phase
        return d + (self.wander_amp * np.sin(arg)).sum(-1), dd + (self.wander_amp * k * np.cos(arg)).sum(-1)


def plan_lanes(rng: np.random.Generator, net: RoadNet, end_s: float) -> Lanes:
    """Right-hand lane all the way (one-lane streets), or lane changes on two-lane streets."""
    sec = net.section
    inner, outer = -sec.lane / 2, -sec.lane * 1.5
    wander = (rng.uniform(*WANDER_AMP, 2), rng.uniform(*WANDER_LENGTH, 2), rng.uniform(0, 2 * np.pi, 2))
    if sec.lanes == 1:
        return Lanes(inner, np.zeros(0), np.ones(0), np.zeros(0), *wander)
    lane = inner if rng.random() < 0.5 else outer
    d0 = lane
    s0, length, delta = [], [], []
    pos = START_S
    events = sorted((float(s), int(t)) for s, t in zip(net.junction_s, net.junction_turn) if t != 0)
    while pos < end_s:
        nxt = pos + rng.uniform(60.0, 200.0)
        turn = next(((s, t) for s, t in events if pos + 40 < s <= nxt + 60), None)
        L = rng.uniform(30.0, 50.0)
        if turn is not None:            # get into the lane of the turn in time
            want = outer if turn[1] < 0 else inner
            start = turn[0] - 20.0 - L
            pos = turn[0] + 30.0
        else:
            want = outer if lane == inner else inner
            start = nxt
            pos = nxt + L
        if want != lane and start > START_S - L:
            s0.append(start)
            length.append(L)
            delta.append(want - lane)
            lane = want
    return Lanes(d0, np.array(s0), np.array(length), np.array(delta), *wander)


def _speed_limits(rng: np.random.Generator, net: RoadNet, lanes: Lanes) -> tuple[np.ndarray, np.ndarray]:
    """(cruise, cap) at each route sample: the street's cruising speed, and the bends' limit
    sqrt(A_LAT / curvature) with the braking envelope in front of every bend."""
    n = net.n_route
    s = np.arange(n) * DS
    cruise = np.empty(n)
    cuts = np.concatenate([[0.0], np.sort(net.junction_s), [s[-1] + 1]])
    for a, b in zip(cuts[:-1], cuts[1:]):
        cruise[(s >= a) & (s < b)] = rng.uniform(*CRUISE)
    k = np.abs(net.curvature[:n])
    d, _ = lanes.offset(s)
    k_path = k / np.maximum(1 - k * np.abs(d), 0.3)
    cap = np.minimum(np.sqrt(A_LAT / np.maximum(k_path, 1e-9)), CRUISE[1] * 1.2)
    for i in range(n - 2, -1, -1):       # brake in time for every bend
        cap[i] = min(cap[i], np.sqrt(cap[i + 1] ** 2 + 2 * A_BRAKE * DS))
    return cruise, cap


def _stops(rng: np.random.Generator, rng_traffic: np.random.Generator, net: RoadNet) -> list[tuple[float, float]]:
    """(route arc length, seconds) of every stop: at some junctions' stop lines, and now and then in traffic."""
    sec = net.section
    stops = []
    for s, turn in zip(net.junction_s, net.junction_turn):
        if rng.random() < P_STOP_AT_JUNCTION:
            radius = 0.0 if turn == 0 else 1.0 / max(abs(float(net.route_curvature(s + 1.0))), 1e-9)
            stops.append((float(s + radius - sec.half - 6.5), rng.uniform(1.0, 4.0)))
    s = START_S + rng_traffic.uniform(20, 150)
    end = (net.n_route - 1) * DS
    while s < end:
        stops.append((float(s), rng_traffic.uniform(1.0, 3.0)))
        s += rng_traffic.uniform(*TRAFFIC_STOP_EVERY)
    return sorted(stops)


def resample(values: np.ndarray, num: int, den: int, count: int) -> np.ndarray:
    """Rows ``j · num / den`` (j < ``count``) of ``values``: row i exactly where the position is a whole i,
    else linear between its two neighbours (NaN where one of them is)."""
    j = np.arange(count) * num
    i0, r = j // den, j % den
    out = np.array(values[i0], dtype=np.float64)
    part = r > 0
    if part.any():
        w = (r[part] / den).reshape(-1, *([1] * (values.ndim - 1)))
        out[part] = values[i0[part]] + w * (values[i0[part] + 1] - values[i0[part]])
    return out


def plan_motion(seed: tuple, net: RoadNet, lanes: Lanes, frames: int, subframes: int = 1):
    """Route arc length s, speed v along the car's own path and longitudinal acceleration a of the frames
    (``frames`` at 10 Hz; with ``subframes`` m, the ``(frames − 1)·m + 1`` frames at m × 10 Hz).

    A driver model at 100 Hz: the wanted speed is the street's cruising speed (varied by +-10 % over
    tens of seconds), never above the bends' limit where the car will be ``LOOKAHEAD`` s later, and
    the stop envelope of the next stop; acceleration follows it with a lag, within the drive's
    limit (2-3 m/s^2) and ``A_MAX`` braking.
    """
    rng = np.random.default_rng([*seed, 2])           # one stream each, so a longer drive keeps its start
    cruise, cap = _speed_limits(np.random.default_rng([*seed, 3]), net, lanes)
    stops = [st for st in _stops(np.random.default_rng([*seed, 4]), np.random.default_rng([*seed, 5]), net)
             if st[0] > START_S + 3.0]
    a_max = rng.uniform(2.0, A_MAX)
    wobble_f = rng.uniform(0.02, 0.08, 3)
    wobble_p = rng.uniform(0, 2 * np.pi, 3)
    grid = np.arange(len(cap)) * DS
    fine = np.arange(0.0, grid[-1], 0.05)
    d, dd = lanes.offset(fine)
    stretch = np.maximum(np.hypot(1 - net.route_curvature(fine) * d, dd), 0.3)   # own path per centre-line metre
    s, a = START_S, 0.0
    v = float(min(rng.uniform(4.0, 10.0), np.interp(s, grid, cap)))
    dt = 1.0 / RATE_HZ / SUBSTEPS
    hold = 0.0
    trace = np.empty(((frames - 1) * SUBSTEPS + 1, 3))   # the state before every 100 Hz step
    time = 0.0
    for k in range(frames):
        for step in range(SUBSTEPS if k < frames - 1 else 0):
            trace[k * SUBSTEPS + step] = s, v, a
            time += dt
            if hold > 0:                                   # standing still: exactly the same pose
                hold -= dt
                if hold <= 0:
                    stops.pop(0)
                continue
            wobble = 0.035 * np.sum(np.sin(2 * np.pi * wobble_f * time + wobble_p))
            target = min(float(np.interp(s, grid, cruise)) * (1 + wobble),
                         float(np.interp(s + v * LOOKAHEAD, grid, cap)), float(np.interp(s, grid, cap)))
            if stops:
                gap = stops[0][0] - s
                target = min(target, np.sqrt(2 * A_BRAKE * max(gap - v * LOOKAHEAD, 0.0)), max(gap, 0.0) * 2.0)
                if gap < 0.05 and v < 0.08:
                    v, a, hold = 0.0, 0.0, stops[0][1]
                    continue
            want = np.clip((target - v) / 0.8, -A_MAX, a_max)
            a += (want - a) * min(dt / 0.25, 1.0)
            a = float(np.clip(a, -A_MAX, a_max))
            v = max(v + a * dt, 0.0)
            s += v * dt / float(np.interp(s, fine, stretch))
    trace[-1] = s, v, a
    out = resample(trace, SUBSTEPS, subframes, (frames - 1) * subframes + 1)
    return out[:, 0], out[:, 1], out[:, 2]


@dataclass(frozen=True)
class Bounce:
    """The body's oscillation on its suspension: two sinusoids of time (Hz, phases) for height and pitch,
    their amplitudes proportional to the speed (``BOUNCE``, ``BOUNCE_PITCH``), so a car at rest is still."""
    freq: np.ndarray
    phase: np.ndarray

    @staticmethod
    def draw(rng: np.random.Generator) -> "Bounce":
        return Bounce(rng.uniform(1.0, 2.2, 4), rng.uniform(0, 2 * np.pi, 4))

    def at(self, k: np.ndarray, v: np.ndarray, rate: float = RATE_HZ) -> tuple[np.ndarray, np.ndarray]:
        """(height offset m, pitch rad) at frames k (at ``rate`` Hz) with speeds v."""
        w = np.sin(2 * np.pi * self.freq * (np.asarray(k)[:, None] / rate) + self.phase)
        return BOUNCE * v * 0.5 * (w[:, 0] + w[:, 1]), BOUNCE_PITCH * v * 0.5 * (w[:, 2] + w[:, 3])


def camera_poses(net: RoadNet, terrain: Terrain, lanes: Lanes, s: np.ndarray, v: np.ndarray,
                 a: np.ndarray, bounce: Bounce | None = None, subframes: int = 1) -> np.ndarray:
    """``T_w_c`` of the frames (at ``subframes`` × 10 Hz) at route arc lengths s with speeds v and
    accelerations a."""
    d, dd = lanes.offset(s)
    centre, h = net.route_point(s, np.zeros_like(s))
    left_c = np.stack([-np.sin(h), np.cos(h)], 1)
    p = centre + d[:, None] * left_c
    kappa = net.route_curvature(s)
    psi = h + np.arctan2(dd, 1 - kappa * d)
    zg, gx, gy = terrain.height_grad(p[:, 0], p[:, 1])
    fwd = np.stack([np.cos(psi), np.sin(psi), np.cos(psi) * gx + np.sin(psi) * gy], 1)
    lft = np.stack([-np.sin(psi), np.cos(psi), -np.sin(psi) * gx + np.cos(psi) * gy], 1)
    up = np.cross(fwd, lft)
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    lft = np.cross(up, fwd)
    lift, nod = bounce.at(np.arange(len(s)), v, RATE_HZ * subframes) if bounce is not None else (0.0, 0.0)
    beta = PITCH_PER_ACC * a + nod                               # nose up when accelerating
    lateral = (v ** 2 * kappa / np.maximum(1 - kappa * d, 0.3))[::subframes]
    base_v = v[::subframes]
    gamma = np.zeros(len(base_v))                                # lean out of the bend, with the body's lag
    keep = 1.0 - np.exp(-1.0 / (RATE_HZ * ROLL_LAG))
    for k in range(1, len(base_v)):                              # frozen while the car stands still
        gamma[k] = gamma[k - 1] + (-ROLL_PER_ACC * lateral[k] - gamma[k - 1]) * keep * (base_v[k] > 0)
    if subframes > 1:                                            # the 10 Hz frames' roll, interpolated between
        gamma = resample(gamma, 1, subframes, len(s))
    f2 = np.cos(beta)[:, None] * fwd + np.sin(beta)[:, None] * up
    u1 = -np.sin(beta)[:, None] * fwd + np.cos(beta)[:, None] * up
    u2 = np.cos(gamma)[:, None] * u1 + np.sin(gamma)[:, None] * lft
    l2 = np.cross(u2, f2)
    poses = np.tile(np.eye(4), (len(s), 1, 1))
    poses[:, :3, 0] = -l2
    poses[:, :3, 1] = -u2
    poses[:, :3, 2] = f2
    poses[:, :3, 3] = np.concatenate([p, zg[:, None]], 1) + (CAM_HEIGHT + np.asarray(lift)[..., None]) * u2
    return poses
