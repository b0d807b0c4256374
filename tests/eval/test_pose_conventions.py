"""Pose metrics pin docs/conventions.md: relative poses in the camera frame, fitted scales never negative.

The drive turns about y and pitches about x by amounts that change from step
to step, so its rotations do not commute (the powers of one constant step
would): a relative pose taken in the world frame (``T_b @ inv(T_a)``) instead
of the camera frame (``inv(T_a) @ T_b``) changes the errors, rotations
included.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from savo.eval import pose as P

from test_pose import rot_y, se3


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def turn(i: int) -> np.ndarray:
    """The rotation of step i: a turn about y of 3° ± 1.5°, then a pitch about x of ±2°."""
    return rot_y(math.radians(3.0 + 1.5 * math.sin(i / 3))) @ rot_x(math.radians(2.0 * math.cos(i / 4)))


def turn_and_pitch(n: int, step=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_w_c of a camera that moves ``step`` (camera frame; 1 m forward) and turns and pitches every frame."""
    poses = [np.eye(4)]
    for i in range(n - 1):
        poses.append(poses[-1] @ se3(turn(i), step))
    return np.stack(poses)


def world_frame_kitti_errors(gt, pred, first_last):
    """The devkit's segment errors with the relative pose taken in the world frame (a wrong implementation)."""
    t_errs, r_errs = [], []
    for a, b, length in first_last:
        d_gt, d_pred = gt[b] @ np.linalg.inv(gt[a]), pred[b] @ np.linalg.inv(pred[a])
        err = np.linalg.inv(d_pred) @ d_gt
        t_errs.append(np.linalg.norm(err[:3, 3]) / length)
        r_errs.append(np.arccos(np.clip((np.trace(err[:3, :3]) - 1) / 2, -1, 1)) / length)
    return 100 * np.mean(t_errs), 100 * np.degrees(np.mean(r_errs))


# every start at 0, 10, 20 (step 10); a segment of L m at 1 m a frame ends L + 1 frames later
SEGMENTS = [(0, 6, 5), (10, 16, 5), (20, 26, 5), (0, 11, 10), (10, 21, 10)]


def test_the_drive_rotations_do_not_commute():
    gt = turn_and_pitch(31)
    a, b = gt[10, :3, :3], gt[16, :3, :3]
    assert not np.allclose(a.T @ b, b @ a.T, atol=1e-4)


def test_kitti_errors_take_relative_poses_in_the_camera_frame():
    gt = turn_and_pitch(31)
    # the same drive expressed in another world frame: every camera-frame relative pose is unchanged
    W = se3(rot_x(0.4) @ rot_y(-0.7), (3.0, -1.0, 2.0))
    pred = W @ gt
    k = P.kitti_errors(gt, pred, align="none", lengths=(5, 10))
    assert k["segments"] == len(SEGMENTS)
    assert k["t_err"] == pytest.approx(0.0, abs=1e-9) and k["r_err"] == pytest.approx(0.0, abs=1e-7)
    r = P.rpe(gt, pred, align="none")
    assert r["trans_rmse"] == pytest.approx(0.0, abs=1e-9) and r["rot_rmse"] == pytest.approx(0.0, abs=1e-5)
    # the inputs discriminate: world-frame relative poses give errors in both translation and rotation
    t_world, r_world = world_frame_kitti_errors(gt, pred, SEGMENTS)
    assert t_world > 10 and r_world > 1


def test_kitti_t_err_of_a_prediction_short_by_a_fifth_by_hand():
    gt = turn_and_pitch(31)
    pred = turn_and_pitch(31, step=(0.0, 0.0, 0.8))  # the same rotations, every step 20% short
    # camera-frame segment error: the rotations cancel, the translation is 0.2 of the segment's chord
    chords = [np.linalg.norm(gt[b, :3, 3] - gt[a, :3, 3]) / length for a, b, length in SEGMENTS]
    expected = 100 * 0.2 * np.mean(chords)
    k = P.kitti_errors(gt, pred, align="none", lengths=(5, 10))
    assert k["t_err"] == pytest.approx(expected, rel=1e-9)
    assert k["r_err"] == pytest.approx(0.0, abs=1e-6)
    assert world_frame_kitti_errors(gt, pred, SEGMENTS)[0] != pytest.approx(expected, rel=1e-3)


def test_a_trajectory_driven_backwards_scores_badly():
    gt = turn_and_pitch(31)
    backwards = turn_and_pitch(31, step=(0.0, 0.0, -1.0))  # same turns, every step 1 m backwards
    still = np.tile(np.eye(4), (31, 1, 1))
    # snippet ATE: the per-snippet scale may not flip the prediction, so backwards is no better than standing still
    assert P.snippet_ate(gt, backwards) == pytest.approx(P.snippet_ate(gt, still), rel=1e-9)
    assert P.snippet_ate(gt, backwards)[0] > 0.5
    # whole-trajectory scale: not negative, so the scale-aligned ATE is that of standing still too
    assert P.least_squares_scale(gt[:, :3, 3], backwards[:, :3, 3]) == 0.0
    assert P.ate(gt, backwards, "scale") == pytest.approx(P.ate(gt, still, "scale"), rel=1e-9)
    # sim3: the fitted scale is positive, and the relative-pose errors see the reversed motion
    s, _, _ = P.align_umeyama(gt[:, :3, 3], backwards[:, :3, 3], "sim3")
    assert s > 0
    assert P.kitti_errors(gt, backwards, align="sim3", lengths=(5, 10))["t_err"] > 150
    assert P.rpe(gt, backwards, align="sim3")["trans_rmse"] > 1.5
    # forward, the same scales are 1 and the errors 0
    assert P.snippet_ate(gt, gt) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert P.least_squares_scale(gt[:, :3, 3], gt[:, :3, 3]) == pytest.approx(1.0)
