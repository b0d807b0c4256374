"""savo.synth's world and motion: drives turn at junctions, stop, climb; moving cars; the shortest drive turns.

Expectations come from the generator's own ground truth read independently:
the road network's junctions and terrain (world frame, z up), the traffic
plan's car positions, and back-projection of rendered depth into the world.
"""

from __future__ import annotations

import numpy as np
import pytest

from savo.synth.drive import make_drive, plan_drive, render_frame
from savo.synth.path import A_LAT, A_MAX
from savo.synth.roads import Pieces

# a held-out drive of bench/learn.py: 400 frames (40 s) of seed 1000
SEED, DRIVE, FRAMES = 1000, 0, 400


@pytest.fixture(scope="module")
def plan():
    return plan_drive(SEED, DRIVE, FRAMES)


def _heading(T: np.ndarray) -> np.ndarray:
    """Heading (rad, world frame) of the camera's forward axis."""
    return np.unwrap(np.arctan2(T[:, 1, 2], T[:, 0, 2]))


def test_drive_turns_ninety_degrees_at_a_junction(plan):
    T = plan.T_w_c2
    net = plan.roads
    h = _heading(T)
    turned = []
    for X, e1, turn, s_j in zip(net.junction_xy, net.junction_e1, net.junction_turn, net.junction_s):
        if turn == 0 or not (plan.s[0] + 1 < s_j < plan.s[-1] - 40):
            continue
        before = np.nonzero(plan.s < s_j - 2.0)[0][-1]          # on the approach, before the arc
        after = np.nonzero(plan.s > s_j + 25.0)[0][0]            # past the arc (radius <= 13 m)
        change = np.degrees(h[after] - h[before])
        a1 = (T[:, :2, 3] - X) @ e1
        a2 = (T[:, :2, 3] - X) @ np.array([-e1[1], e1[0]])
        inside = (np.abs(a1) < net.section.half) & (np.abs(a2) < net.section.half)   # the junction's square
        turned.append((turn, change, inside.any()))
    assert turned, "the drive should reach a junction where it turns"
    for turn, change, inside in turned:
        assert change == pytest.approx(90.0 * turn, abs=6.0)    # lane wander and lane offset bend it a little
        assert inside                                            # it turns through the junction itself


def test_drive_stops_and_keeps_kitti_speeds(plan):
    T = plan.T_w_c2
    step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    still = np.all(T[1:] == T[:-1], axis=(1, 2))                 # a stop: exactly the same pose
    runs = np.diff(np.concatenate([[0], still.astype(int), [0]]))
    lengths = np.nonzero(runs == -1)[0] - np.nonzero(runs == 1)[0]
    assert lengths.size and lengths.max() >= 10                  # stands still for at least a second
    assert step.max() * 10 <= 15.0 + 1e-6                        # KITTI's range: 0-15 m/s at 10 Hz
    along = np.diff(step) * 100                                  # m/s^2 along the way
    assert np.abs(along).max() <= A_MAX + 0.2                    # accelerating and braking at up to 3 m/s^2
    assert along.max() > 1.5 and along.min() < -1.5
    total = np.linalg.norm(np.diff(T[:, :3, 3], 2, axis=0), axis=1) * 100
    assert total.max() <= np.hypot(A_MAX, A_LAT) + 0.3           # and A_LAT across, in bends
    assert 5.0 < step.mean() * 10 < 12.0


def test_drive_climbs_and_descends_with_the_terrain(plan):
    T = plan.T_w_c2
    z = T[:, 2, 3]
    fwd = T[:, :3, 2]
    grade = fwd[:, 2] / np.hypot(fwd[:, 0], fwd[:, 1])           # slope of the camera's forward axis
    ground = plan.terrain.height(T[:, 0, 3], T[:, 1, 3])
    np.testing.assert_allclose(z - ground, 1.65, atol=0.05)     # the camera rides 1.65 m above the road
    assert np.abs(grade).max() > 0.01                            # pitched: not always level
    assert np.abs(grade).max() < 0.03 + 0.02                     # slopes up to 3 % (plus the body's pitch)
    assert np.ptp(z) > 0.5                                       # it climbs (or descends) half a metre or more


def test_arc_projection_is_exact():
    """Road coordinates of points near an arc: a point at offset d from the centre line at arc length u."""
    p = Pieces(np.array([2.0]), np.array([-1.0]), np.array([0.3]), np.array([20.0]), np.array([1 / 12.0]),
               np.array([5.0]), np.array([0]))
    u, d = np.array([3.0, 10.0, 17.0]), np.array([1.5, -2.0, 0.5])
    x, y, h = p.at(np.zeros(3, int), u)
    px, py = x - d * np.sin(h), y + d * np.cos(h)
    s, dd, dist = p.project(px, py, 0)
    np.testing.assert_allclose(s, 5.0 + u, atol=1e-9)
    np.testing.assert_allclose(dd, d, atol=1e-9)
    np.testing.assert_allclose(dist, np.abs(d), atol=1e-9)
    # the circle of radius 12 about the centre at start + 12 * left(h0)
    cx, cy = 2.0 - 12 * np.sin(0.3), -1.0 + 12 * np.cos(0.3)
    np.testing.assert_allclose(np.hypot(x - cx, y - cy), 12.0, atol=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_even_a_two_frame_drive_turns(seed):
    """Every drive starts on the arc of its route's first turn or bend (the documented fallback)."""
    T = plan_drive(seed, 0, 2).T_w_c2
    rel = np.linalg.inv(T[0]) @ T[1]
    angle = np.degrees(np.arccos(np.clip((np.trace(rel[:3, :3]) - 1) / 2, -1, 1)))
    assert np.linalg.norm(rel[:3, 3]) > 0.2 and angle > 0.3


def _car_in_view(d, frames):
    """A frame index at which a moving car is 8-40 m ahead of the camera, inside its field of view."""
    net = d.world.roads
    for k in range(frames - 1):
        live = np.isfinite(d.traffic.s[k])
        if not live.any():
            continue
        p, _ = net.route_point(d.traffic.s[k, live], d.traffic.d[live])
        T = d.T_w_c2[k]
        rel = (np.concatenate([p, np.full((len(p), 1), T[2, 3])], 1) - T[:3, 3]) @ T[:3, :3]
        ahead = (rel[:, 2] > 8) & (rel[:, 2] < 40) & (np.abs(rel[:, 0]) < 0.5 * rel[:, 2])
        if ahead.any():
            return k
    return None


def _world_points(depth, T, K, sel):
    v, u = np.nonzero(sel)
    z = depth[v, u].astype(np.float64)
    pts = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z, np.ones_like(z)])
    return (T @ pts)[:3].T


def test_moving_cars_are_in_depth_and_move_between_frames():
    size = (208, 64)
    d = make_drive(SEED, DRIVE, 160, size)
    k = _car_in_view(d, 160)
    assert k is not None, "an oncoming car should pass within 40 m in 16 s"
    T = d.poses(2)
    (rgb0, depth0, mov0), (rgb1, depth1, mov1) = (render_frame(d, i, T[i], 2) for i in (k, k + 1))
    assert mov0.sum() > 10 and mov1.sum() > 10
    assert (depth0[mov0] > 0).all() and (depth0[mov0] < 45).all()          # the car is in the depth map
    # its surface, back-projected into the world, moves about as far as the traffic plan says
    c0 = _world_points(depth0, T[k], d.K, mov0).mean(0)
    c1 = _world_points(depth1, T[k + 1], d.K, mov1).mean(0)
    car = np.nonzero(np.isfinite(d.traffic.s[k]))[0]
    travelled = np.abs(d.traffic.s[k + 1, car] - d.traffic.s[k, car])
    assert 0.3 < np.linalg.norm(c1[:2] - c0[:2]) < travelled.max() + 0.5
    # a static surface does not move: pixels off the cars, back-projected, stay put (median over pixels)
    static = (depth0 > 0) & (depth0 < 30) & ~mov0
    pts = _world_points(depth0, T[k], d.K, static)
    back = np.linalg.inv(T[k + 1]) @ np.concatenate([pts, np.ones((len(pts), 1))], 1).T
    u = d.K[0, 0] * back[0] / back[2] + d.K[0, 2]
    v = d.K[1, 1] * back[1] / back[2] + d.K[1, 2]
    inside = (u > 0) & (u < size[0] - 1) & (v > 0) & (v < size[1] - 1) & (back[2] > 0.5)
    seen = depth1[np.rint(v[inside]).astype(int), np.rint(u[inside]).astype(int)]
    assert np.median(np.abs(seen - back[2][inside]) / back[2][inside]) < 0.01
