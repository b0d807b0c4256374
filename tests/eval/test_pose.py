"""Pose metrics against hand-computed values, evo, and similarity invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from savo.errors import SavoError
from savo.eval import pose as P


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def se3(R=np.eye(3), t=(0, 0, 0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def straight(n: int, step: float = 1.0) -> np.ndarray:
    """Camera moving along +z, `step` metres per frame, no rotation."""
    return np.stack([se3(t=(0, 0, step * i)) for i in range(n)])


def random_traj(rng: np.random.Generator, n: int = 60) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    poses = [np.eye(4)]
    for _ in range(n - 1):
        step = se3(Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix(), rng.normal([0, 0, 1], 0.2))
        poses.append(poses[-1] @ step)
    return np.stack(poses)


def similarity(s: float, rotvec, t) -> tuple:
    from scipy.spatial.transform import Rotation

    return s, Rotation.from_rotvec(rotvec).as_matrix(), np.asarray(t, float)


def test_straight_line_with_scale_error():
    gt, pred = straight(31), straight(31, 0.5)
    # none: position error 0.5·i, RMSE = 0.5·sqrt(mean(i²))
    assert P.ate(gt, pred, "none") == pytest.approx(0.5 * math.sqrt(np.mean(np.arange(31.0) ** 2)))
    for align in ("scale", "sim3"):
        assert P.ate(gt, pred, align) == pytest.approx(0.0, abs=1e-9)
    # se3 cannot fix scale: best shift leaves 0.5·(i − 15) → RMSE 0.5·std(i)
    assert P.ate(gt, pred, "se3") == pytest.approx(0.5 * np.std(np.arange(31.0)))
    # devkit segments of 5 and 10 m, a start every 10 frames: the segment ends at the first frame
    # strictly beyond the length, so it spans L+1 metres; error 0.5·(L+1)/L → 0.6, 0.55, 0.6, 0.55, 0.6
    k = P.kitti_errors(gt, pred, align="none", lengths=(5, 10))
    assert k["segments"] == 5
    assert k["t_err"] == pytest.approx(58.0)
    assert k["r_err"] == pytest.approx(0.0, abs=1e-9)
    assert P.kitti_errors(gt, pred, align="sim3", lengths=(5, 10))["t_err"] == pytest.approx(0.0, abs=1e-7)
    r = P.rpe(gt, pred, align="none")
    assert r["trans_rmse"] == pytest.approx(0.5) and r["trans_mean"] == pytest.approx(0.5)
    assert P.rpe(gt, pred, align="sim3")["trans_rmse"] == pytest.approx(0.0, abs=1e-9)
    # snippet ATE has its own scale per snippet
    assert P.snippet_ate(gt, pred) == pytest.approx((0.0, 0.0), abs=1e-12)


def test_constant_rotation_drift():
    theta = math.radians(0.5)
    step = se3(rot_y(theta), (0, 0, 1))
    pred = [np.eye(4)]
    for _ in range(30):
        pred.append(pred[-1] @ step)
    gt, pred = straight(31), np.stack(pred)
    r = P.rpe(gt, pred, align="none")
    assert r["rot_rmse"] == pytest.approx(0.5) and r["rot_mean"] == pytest.approx(0.5)
    assert r["trans_rmse"] == pytest.approx(0.0, abs=1e-12)
    # segments spanning k = L+1 steps rotate by k·θ: (3·6/5 + 2·11/10)/5 θ per metre
    k = P.kitti_errors(gt, pred, align="none", lengths=(5, 10))
    assert k["r_err"] == pytest.approx(1.16 * 0.5 * 100)


def test_snippet_ate_hand_case():
    gt = straight(4)
    pred = np.stack([se3(t=p) for p in [(0, 0, 0), (1, 0, 1), (0, 0, 2), (0, 0, 3)]])
    # snippet 0: scale 5/6, squared error 5/6; snippet 1 (relative to frame 1): scale 5/7, squared error 10/7
    e1, e2 = math.sqrt(5 / 6) / 3, math.sqrt(10 / 7) / 3
    mean, std = P.snippet_ate(gt, pred, length=3)
    assert mean == pytest.approx((e1 + e2) / 2)
    assert std == pytest.approx(abs(e1 - e2) / 2)


def test_snippet_is_relative_to_first_frame():
    gt = straight(8)
    offset = se3(rot_y(1.0), (5, -2, 7))
    # the same motion, started from another pose: relative snippets are identical
    assert P.snippet_ate(gt, offset @ gt) == pytest.approx((0.0, 0.0), abs=1e-9)


def test_gt_as_prediction_is_zero():
    gt = random_traj(np.random.default_rng(0))
    for align in P.ALIGNMENTS:
        assert P.ate(gt, gt, align) == pytest.approx(0.0, abs=1e-9)
        k = P.kitti_errors(gt, gt, align, lengths=(10, 20))
        assert k["t_err"] == pytest.approx(0.0, abs=1e-6) and k["r_err"] == pytest.approx(0.0, abs=1e-4)
    assert P.rpe(gt, gt)["rot_rmse"] == pytest.approx(0.0, abs=1e-5)
    assert P.snippet_ate(gt, gt) == pytest.approx((0.0, 0.0), abs=1e-9)


def test_aligned_metrics_invariant_to_similarity():
    rng = np.random.default_rng(1)
    gt = random_traj(rng)
    pred = random_traj(rng)
    s, R, t = similarity(3.7, [0.3, -1.2, 0.5], [10, -4, 2])
    moved = P.apply_alignment(pred, s, R, t)
    assert P.ate(gt, moved) == pytest.approx(P.ate(gt, pred), rel=1e-9)
    assert P.ate(gt, P.apply_alignment(pred, 1.0, R, t), "se3") == pytest.approx(P.ate(gt, pred, "se3"), rel=1e-9)
    a, b = P.kitti_errors(gt, moved, lengths=(10, 20)), P.kitti_errors(gt, pred, lengths=(10, 20))
    assert a["t_err"] == pytest.approx(b["t_err"], rel=1e-7) and a["r_err"] == pytest.approx(b["r_err"], rel=1e-7)
    assert P.rpe(gt, moved, align="sim3") == pytest.approx(P.rpe(gt, pred, align="sim3"), rel=1e-7)
    assert P.snippet_ate(gt, moved) == pytest.approx(P.snippet_ate(gt, pred), rel=1e-9)
    # and the un-aligned ATE does change
    assert abs(P.ate(gt, moved, "none") - P.ate(gt, pred, "none")) > 1.0


def test_umeyama_recovers_known_similarity():
    rng = np.random.default_rng(2)
    pred = rng.normal(size=(40, 3)) * 5
    s, R, t = similarity(0.25, [0.1, 2.0, -0.4], [1, 2, 3])
    gt = s * pred @ R.T + t
    s2, R2, t2 = P.align_umeyama(gt, pred, "sim3")
    assert s2 == pytest.approx(0.25) and np.allclose(R2, R) and np.allclose(t2, t)


@pytest.mark.parametrize("seed", [3, 4])
def test_agrees_with_evo(seed):
    from evo.core import metrics
    from evo.core.trajectory import PosePath3D

    rng = np.random.default_rng(seed)
    gt = random_traj(rng)
    pred = gt @ np.stack([random_traj(rng, 2)[1] @ se3(t=(0, 0, -1)) for _ in gt])  # noisy copy
    pred = P.apply_alignment(pred, *similarity(2.0, [0.2, 0.4, 0.1], [1, 1, 1]))

    def evo_ate(correct_scale: bool) -> float:
        ref, est = PosePath3D(poses_se3=list(gt)), PosePath3D(poses_se3=list(pred))
        est.align(ref, correct_scale=correct_scale)
        ape = metrics.APE(metrics.PoseRelation.translation_part)
        ape.process_data((ref, est))
        return ape.get_statistic(metrics.StatisticsType.rmse)

    assert P.ate(gt, pred, "sim3") == pytest.approx(evo_ate(True), rel=1e-6)
    assert P.ate(gt, pred, "se3") == pytest.approx(evo_ate(False), rel=1e-6)

    def evo_rpe(relation, delta, all_pairs) -> tuple:
        rel = metrics.RPE(relation, delta=delta, delta_unit=metrics.Unit.frames, all_pairs=all_pairs)
        rel.process_data((PosePath3D(poses_se3=list(gt)), PosePath3D(poses_se3=list(pred))))
        return rel.get_statistic(metrics.StatisticsType.rmse), rel.get_statistic(metrics.StatisticsType.mean)

    for delta, all_pairs in ((1, False), (3, True)):
        ours = P.rpe(gt, pred, delta=delta, align="none")
        t_rmse, t_mean = evo_rpe(metrics.PoseRelation.translation_part, delta, all_pairs)
        r_rmse, r_mean = evo_rpe(metrics.PoseRelation.rotation_angle_deg, delta, all_pairs)
        assert ours["trans_rmse"] == pytest.approx(t_rmse, rel=1e-6)
        assert ours["trans_mean"] == pytest.approx(t_mean, rel=1e-6)
        assert ours["rot_rmse"] == pytest.approx(r_rmse, rel=1e-5)
        assert ours["rot_mean"] == pytest.approx(r_mean, rel=1e-5)


def test_short_trajectory_gives_nan_and_note():
    k = P.kitti_errors(straight(20), straight(20))
    assert math.isnan(k["t_err"]) and math.isnan(k["r_err"]) and k["segments"] == 0
    assert "shorter than the shortest segment" in k["note"]


def test_bad_input():
    gt = straight(10)
    with pytest.raises(SavoError, match="10 poses and the prediction 9"):
        P.ate(gt, gt[:9])
    bad = gt.copy()
    bad[3, :3, :3] *= 1.01
    with pytest.raises(SavoError, match="Pose 3 of the predicted trajectory is not SE"):
        P.rpe(gt, bad)
    reflect = gt.copy()
    reflect[2, 0, 0] = -1.0
    with pytest.raises(SavoError, match="Pose 2 of the ground-truth trajectory is not SE"):
        P.snippet_ate(reflect, gt)
    with pytest.raises(SavoError, match="shape"):
        P.ate(gt[:, :2], gt[:, :2])
    with pytest.raises(SavoError, match="shape"):
        P.ate(np.zeros((0, 4, 4)), np.zeros((0, 4, 4)))
    nan = gt.copy()
    nan[4, 0, 3] = np.nan
    with pytest.raises(SavoError, match="NaN"):
        P.ate(gt, nan)
    with pytest.raises(SavoError, match="alignment"):
        P.ate(gt, gt, "affine")
    with pytest.raises(SavoError, match="snippet length"):
        P.snippet_ate(gt[:3], gt[:3], length=5)
    # KITTI files' 3x4 rows are accepted, and rounding at 7 digits passes the tolerance
    rounded = np.round(P.check_trajectory(np.stack([se3(rot_y(0.3))] * 3)), 6)
    assert P.check_trajectory(rounded[:, :3]).shape == (3, 4, 4)


def test_direction_error_by_hand():
    from savo.eval.pose import direction_error_deg

    def drive(step):
        poses = [np.eye(4)]
        for _ in range(6):
            T = np.eye(4)
            T[:3, 3] = step
            poses.append(poses[-1] @ T)
        return np.stack(poses)

    gt = drive([0.0, 0.0, 1.0])
    a = np.radians(10.0)
    assert direction_error_deg(gt, drive([np.sin(a), 0.0, np.cos(a)]) * 1) == pytest.approx(10.0)
    assert direction_error_deg(gt, drive([0.0, 0.0, 0.03])) == pytest.approx(0.0, abs=1e-9)  # scale-free
    assert direction_error_deg(gt, drive([0.0, 0.0, -1.0])) == pytest.approx(180.0)
    assert direction_error_deg(gt, drive([0.0, 0.0, 0.0])) == pytest.approx(90.0)
    assert np.isnan(direction_error_deg(drive([0.0, 0.0, 0.01]), gt))  # every true step is a stop


def test_direction_bias_by_hand():
    """Signed azimuth and elevation offsets of the step direction, camera frame x right, y down, z forward."""
    from savo.eval.pose import direction_bias_deg

    def drive(steps):
        poses = [np.eye(4)]
        for step in steps:
            T = np.eye(4)
            T[:3, 3] = step
            poses.append(poses[-1] @ T)
        return np.stack(poses)

    a = np.radians(2.0)
    gt = drive([[0.0, 0.0, 1.0]] * 4)
    up = drive([[0.0, -np.sin(a), np.cos(a)]] * 4)  # y down: a negative y lifts the motion
    assert direction_bias_deg(gt, up) == pytest.approx((0.0, 2.0), abs=1e-9)
    assert direction_bias_deg(up, gt) == pytest.approx((0.0, -2.0), abs=1e-9)
    right = drive(0.5 * np.array([[np.sin(3 * a), 0.0, np.cos(3 * a)]] * 2 + [[-np.sin(a), 0.0, np.cos(a)]] * 2))
    assert direction_bias_deg(gt, right) == pytest.approx((2.0, 0.0), abs=1e-9)  # (6 + 6 − 2 − 2) / 4, scale-free
    backwards = drive([[0.0, 0.0, -1.0]] * 4)  # azimuth wraps: 180° off, not −180° or 540°
    assert abs(direction_bias_deg(gt, backwards)[0]) == pytest.approx(180.0)
    stops = drive([[0.0, 0.0, 1.0], [0.0, 0.0, 0.01], [0.0, 0.0, 1.0]])
    lifted_stop = drive([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    assert direction_bias_deg(stops, lifted_stop) == pytest.approx((0.0, 0.0), abs=1e-9)  # the stop is skipped
    assert all(np.isnan(direction_bias_deg(drive([[0.0, 0.0, 0.01]] * 3), gt[:4])))


def test_step_length_noise_by_hand():
    """Known step lengths: a constant scale gives 0, alternating ±10 % gives the std of the jumps, stops are skipped."""
    from savo.eval.pose import step_length_noise

    def drive(lengths):
        poses = [np.eye(4)]
        for length in lengths:
            poses.append(poses[-1] @ se3(rot_y(0.01), (0.0, 0.0, length)))
        return np.stack(poses)

    true = np.array([1.0, 1.2, 0.9, 1.1, 1.0, 0.8])
    assert step_length_noise(drive(true), drive(0.37 * true)) == pytest.approx(0.0, abs=1e-12)
    wobble = np.array([1.1, 0.9, 1.1, 0.9, 1.1, 0.9])  # log ratio alternates: jumps of ±log(1.1/0.9)
    jumps = np.diff(np.log(wobble))
    assert step_length_noise(drive(true), drive(true * wobble)) == pytest.approx(np.std(jumps))
    stopped = true.copy()
    stopped[3] = 0.0  # a stop: the pairs (2, 3) and (3, 4) are left out, whatever is predicted there
    pred = true * wobble
    pred[3] = 5.0
    assert step_length_noise(drive(stopped), drive(pred)) == pytest.approx(np.std(jumps[[0, 1, 4]]))
    assert np.isnan(step_length_noise(drive([0.0] * 6), drive(true)))


def test_rotation_gain_by_hand():
    """Steps turning about the camera's y axis by known angles: gain, offset and correlation come back exactly."""

    def drive(yaw_deg, pitch_deg=0.0):
        poses = [np.eye(4)]
        for a in yaw_deg:
            c, s = math.cos(math.radians(pitch_deg)), math.sin(math.radians(pitch_deg))
            pitch = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
            poses.append(poses[-1] @ se3(rot_y(math.radians(a)) @ pitch, (0.1, 0.0, 1.0)))
        return np.stack(poses)

    true = np.array([0.0, 2.0, -1.0, 5.0, 3.0, -4.0, 0.5, 10.0])
    gt = drive(true)
    exact = P.rotation_gain(gt, gt)
    assert exact["gain"] == pytest.approx(1.0) and exact["offset_deg"] == pytest.approx(0.0, abs=1e-9)
    assert exact["corr"] == pytest.approx(1.0)
    half = P.rotation_gain(gt, drive(0.5 * true - 0.3))  # half of every turn, 0.3°/frame to the other side
    assert half["gain"] == pytest.approx(0.5) and half["offset_deg"] == pytest.approx(-0.3)
    assert half["corr"] == pytest.approx(1.0)
    none = P.rotation_gain(gt, drive(np.zeros_like(true)))
    assert none["gain"] == pytest.approx(0.0, abs=1e-12) and np.isnan(none["corr"])
    # a pitch about x leaves the yaw gain alone and is measured on axis 0
    assert P.rotation_gain(gt, drive(true, pitch_deg=1.0))["gain"] == pytest.approx(1.0, abs=1e-3)
    assert P.rotation_gain(gt, drive(true, pitch_deg=1.0), axis=0)["offset_deg"] == pytest.approx(1.0, abs=1e-3)
    assert np.isnan(P.rotation_gain(straight(5), straight(5))["gain"])  # no turn: no gain to measure
    with pytest.raises(ValueError):
        P.rotation_gain(gt, gt, axis=3)


def test_rotation_vectors_agree_with_the_torch_log_map():
    """The numpy axis-angle map of rotation_gain against savo.geometry's torch one, on random rotations."""
    torch = pytest.importorskip("torch")
    from savo.geometry import axis_angle_to_rotation, rotation_to_axis_angle

    w = torch.randn(50, 3, dtype=torch.float64)
    w = w / w.norm(dim=1, keepdim=True) * torch.linspace(1e-9, 3.0, 50, dtype=torch.float64)[:, None]
    R = axis_angle_to_rotation(w)
    np.testing.assert_allclose(P._rotation_vectors(R.numpy()), rotation_to_axis_angle(R).numpy(), atol=1e-9)
    np.testing.assert_allclose(P._rotation_vectors(R.numpy()), w.numpy(), atol=1e-9)
