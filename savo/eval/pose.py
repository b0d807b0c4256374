"""Trajectory metrics: ATE, SfMLearner's snippet ATE, KITTI devkit errors, RPE (numpy only).

Conventions: a trajectory is an (N, 4, 4) float64 array of SE(3) poses ``T_w_c``
(camera-to-world, KITTI pose files); positions are ``T_w_c[:, :3, 3]`` in metres
(or the prediction's own unit before alignment). An alignment maps the
prediction's world frame onto the ground truth's: ``p_gt ≈ s · R · p_pred + t``.
(N, 3, 4) arrays, as in KITTI files, are accepted and padded to 4×4.
"""

from __future__ import annotations

import math
from typing import Dict, Sequence, Tuple

import numpy as np

from savo.errors import DataError

ALIGNMENTS = ("none", "se3", "scale", "sim3")
KITTI_LENGTHS = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
ROTATION_TOLERANCE = 1e-3  # max |RᵀR − I| entry; KITTI files carry 7 significant digits


def check_trajectory(poses: np.ndarray, name: str = "trajectory") -> np.ndarray:
    """Return ``poses`` as (N, 4, 4) float64 after checking that every pose is SE(3).

    Raises :class:`DataError` (one sentence naming ``name``) for a wrong shape,
    non-finite numbers, a bottom row other than [0 0 0 1], or a rotation that is
    not orthonormal with determinant +1 (tolerance :data:`ROTATION_TOLERANCE`).
    """
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] not in ((4, 4), (3, 4)) or arr.shape[0] == 0:
        raise DataError(f"The {name} has shape {arr.shape}; expected a non-empty (N, 4, 4) or (N, 3, 4) array of poses.")
    if arr.shape[1] == 3:
        bottom = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (arr.shape[0], 1, 4))
        arr = np.concatenate([arr, bottom], axis=1)
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr).all(axis=(1, 2)))[0, 0])
        raise DataError(f"Pose {bad} of the {name} holds NaN or infinite numbers; every pose must be finite.")
    bottom_err = np.abs(arr[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    rot = arr[:, :3, :3]
    ortho_err = np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(rot)
    bad = np.flatnonzero((ortho_err > ROTATION_TOLERANCE) | (det <= 0) | (bottom_err > 1e-9))
    if bad.size:
        i = int(bad[0])
        raise DataError(f"Pose {i} of the {name} is not SE(3) (|RᵀR − I| = {ortho_err[i]:.2g}, det R = {det[i]:.3g}); "
                        f"each rotation must be orthonormal within {ROTATION_TOLERANCE:g} with determinant +1.")
    return arr


def check_pair(gt: np.ndarray, pred: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Check both trajectories (see :func:`check_trajectory`) and that they have the same length."""
    gt = check_trajectory(gt, "ground-truth trajectory")
    pred = check_trajectory(pred, "predicted trajectory")
    if len(gt) != len(pred):
        raise DataError(f"The ground truth has {len(gt)} poses and the prediction {len(pred)}; "
                        "score trajectories of the same frames (one pose per frame).")
    return gt, pred


def _check_align(align: str) -> None:
    if align not in ALIGNMENTS:
        raise DataError(f"Unknown alignment {align!r}; use one of {', '.join(ALIGNMENTS)}.")


def least_squares_scale(gt_xyz: np.ndarray, pred_xyz: np.ndarray, empty: float = 1.0) -> float:
    """The scale s ≥ 0 minimising ``Σ |gt − s · pred|²``: ``max(0, Σ gt·pred / Σ |pred|²)``; ``empty`` when pred is all 0.

    A negative s would be a point reflection, under which a trajectory driven
    backwards scores as a perfect one; savo does not allow it (SfMLearner's
    ``compute_ate`` does; for a prediction that moves the right way the two agree).
    """
    denom = float(np.sum(pred_xyz * pred_xyz))
    return max(0.0, float(np.sum(gt_xyz * pred_xyz)) / denom) if denom > 0 else empty


def align_umeyama(gt_xyz: np.ndarray, pred_xyz: np.ndarray, align: str = "sim3") -> Tuple[float, np.ndarray, np.ndarray]:
    """Least-squares alignment of predicted positions onto ground-truth positions.

    Returns ``(s, R, t)`` minimising ``Σ |gt_i − (s R pred_i + t)|²`` (Umeyama 1991):

    - ``none``: s = 1, R = I, t = 0;
    - ``se3``: rotation and translation, s = 1 (Umeyama without scale);
    - ``scale``: one scale only, R = I, t = 0, ``s = max(0, Σ gt·pred / Σ |pred|²)``
      (:func:`least_squares_scale`: the least-squares scale about the origin, as
      SfMLearner's per-snippet scale but over the whole trajectory; useful when
      both start at the origin);
    - ``sim3``: rotation, translation and scale (7-DoF Umeyama, evo's ``--correct_scale``).

    The scale is never negative (``sim3``: the singular values with the reflection
    fix). A prediction with no spread (e.g. zero motion) keeps s = 1 in ``sim3`` and ``scale``.
    Inputs are (N, 3) arrays in the same order; units: metres for gt.
    """
    _check_align(align)
    gt_xyz = np.asarray(gt_xyz, dtype=np.float64)
    pred_xyz = np.asarray(pred_xyz, dtype=np.float64)
    if align == "none":
        return 1.0, np.eye(3), np.zeros(3)
    if align == "scale":
        return least_squares_scale(gt_xyz, pred_xyz), np.eye(3), np.zeros(3)
    mu_g, mu_p = gt_xyz.mean(axis=0), pred_xyz.mean(axis=0)
    dg, dp = gt_xyz - mu_g, pred_xyz - mu_p
    cov = dg.T @ dp / len(gt_xyz)
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    rot = u @ sign @ vt
    s = 1.0
    if align == "sim3":
        var_p = float(np.mean(np.sum(dp * dp, axis=1)))
        if var_p > 1e-12:
            s = float(np.trace(np.diag(d) @ sign)) / var_p
    t = mu_g - s * rot @ mu_p
    return s, rot, t


def apply_alignment(poses: np.ndarray, s: float, rot: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Map poses T_w_c into the aligned world: R_i → R R_i, p_i → s R p_i + t."""
    out = np.array(poses, dtype=np.float64, copy=True)
    out[:, :3, :3] = rot @ out[:, :3, :3]
    out[:, :3, 3] = s * out[:, :3, 3] @ rot.T + t
    return out


def aligned(gt: np.ndarray, pred: np.ndarray, align: str = "sim3") -> np.ndarray:
    """Return the prediction aligned onto the ground truth's positions (see :func:`align_umeyama`)."""
    gt, pred = check_pair(gt, pred)
    s, rot, t = align_umeyama(gt[:, :3, 3], pred[:, :3, 3], align)
    return apply_alignment(pred, s, rot, t)


def ate(gt: np.ndarray, pred: np.ndarray, align: str = "sim3") -> float:
    """Absolute trajectory error: RMSE of camera positions (metres) after alignment.

    Protocol: Sturm et al. (TUM RGB-D) ATE / evo ``ape`` on the translation part,
    over the whole trajectory, after Umeyama alignment ``none|se3|scale|sim3``.
    It differs from SfMLearner's "ATE", which is :func:`snippet_ate`.
    """
    gt, pred = check_pair(gt, pred)
    al = aligned(gt, pred, align)
    err = gt[:, :3, 3] - al[:, :3, 3]
    return float(np.sqrt(np.mean(np.sum(err * err, axis=1))))


def _relative_to_first(poses: np.ndarray) -> np.ndarray:
    return np.linalg.inv(poses[0]) @ poses


def snippet_ate(gt: np.ndarray, pred: np.ndarray, length: int = 5) -> Tuple[float, float]:
    """SfMLearner's snippet ATE: (mean, std) over snippets of ``length`` frames (metres).

    Protocol: SfMLearner ``compute_ate`` (Zhou et al. 2017; the 5-frame numbers of
    its Table 3). One snippet starts at every frame (N − length + 1 snippets);
    ground truth and prediction are each expressed relative to the snippet's first
    frame; the predicted positions are scaled by ``Σ gt·pred / Σ |pred|²``; the
    snippet's error is ``sqrt(Σ |scaled pred − gt|²) / length``. No rotation
    alignment. Differs in two ways: the snippets are taken from one whole
    trajectory (SfMLearner takes them from the pose network's per-snippet outputs,
    which for a composed trajectory is the same thing), and the scale is clamped at
    0 (:func:`least_squares_scale`), so a snippet driven backwards scores as
    standing still instead of as perfect. std is the population std (numpy's).
    """
    gt, pred = check_pair(gt, pred)
    if not isinstance(length, (int, np.integer)) or length < 2:
        raise DataError(f"Snippet length {length!r} is invalid; use an integer of at least 2 frames.")
    if len(gt) < length:
        raise DataError(f"The trajectories have {len(gt)} poses, fewer than the snippet length {length}; "
                        "use a shorter snippet or a longer sequence.")
    errors = []
    for start in range(len(gt) - length + 1):
        g = _relative_to_first(gt[start:start + length])[:, :3, 3]
        p = _relative_to_first(pred[start:start + length])[:, :3, 3]
        err = least_squares_scale(g, p, empty=0.0) * p - g
        errors.append(math.sqrt(float(np.sum(err * err))) / length)
    arr = np.asarray(errors)
    return float(arr.mean()), float(arr.std())


def _rotation_angle(rot: np.ndarray) -> np.ndarray:
    """Rotation angle(s) in radians of (…, 3, 3) matrices.

    ``atan2(|vee(R − Rᵀ)| / 2, (tr R − 1) / 2)``: the devkit's ``acos((tr R − 1) / 2)``
    without its loss of precision near zero.
    """
    skew = rot - np.swapaxes(rot, -1, -2)
    sin = 0.5 * np.linalg.norm(np.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]], axis=-1), axis=-1)
    cos = 0.5 * (np.trace(rot, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(sin, cos)


def kitti_errors(gt: np.ndarray, pred: np.ndarray, align: str = "sim3",
                 lengths: Sequence[float] = KITTI_LENGTHS, step: int = 10) -> Dict[str, object]:
    """KITTI odometry errors: ``{"t_err": %, "r_err": deg/100 m, "segments": n, "note": str}``.

    Protocol: the KITTI odometry devkit's ``calcSequenceErrors``: distances are
    accumulated along the ground truth; a segment starts every ``step`` (10)
    frames and, for each length (100, 200, …, 800 m), ends at the first frame
    whose distance exceeds the start's by more than the length; the error of a
    segment is ``inv(Δpred) · Δgt`` with Δ the relative pose over the segment;
    translation error / length and rotation angle / length are averaged over all
    segments of the sequence (the devkit's per-sequence figure), reported as % and
    deg per 100 m. Differs from the devkit in two documented ways: the prediction
    is first aligned to the ground truth (``align``; the devkit does none, which
    monocular methods without metric scale cannot use), and ``lengths`` may be
    shortened so short (synthetic, snippet) sequences get segments — numbers with
    other lengths are not comparable with published ones. A ground truth shorter
    than the shortest length gives NaN and a note.
    """
    gt, pred = check_pair(gt, pred)
    _check_align(align)
    lengths = [float(v) for v in lengths]
    if not lengths or min(lengths) <= 0 or step < 1:
        raise DataError(f"Segment lengths {lengths} or step {step} are invalid; use positive lengths in metres and step ≥ 1.")
    pred = aligned(gt, pred, align)
    steps = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    dist = np.concatenate([[0.0], np.cumsum(steps)])
    t_errs, r_errs = [], []
    for first in range(0, len(gt), step):
        for length in lengths:
            beyond = np.flatnonzero(dist[first:] > dist[first] + length)
            if beyond.size == 0:
                continue
            last = first + int(beyond[0])
            d_gt = np.linalg.inv(gt[first]) @ gt[last]
            d_pred = np.linalg.inv(pred[first]) @ pred[last]
            err = np.linalg.inv(d_pred) @ d_gt
            t_errs.append(np.linalg.norm(err[:3, 3]) / length)
            r_errs.append(float(_rotation_angle(err[:3, :3])) / length)
    if not t_errs:
        note = (f"the ground truth is {dist[-1]:.1f} m long, shorter than the shortest segment "
                f"({min(lengths):g} m), so t_err and r_err are NaN; pass shorter lengths= for short sequences")
        return {"t_err": float("nan"), "r_err": float("nan"), "segments": 0, "note": note}
    return {"t_err": float(np.mean(t_errs)) * 100.0,
            "r_err": float(np.degrees(np.mean(r_errs))) * 100.0,
            "segments": len(t_errs), "note": ""}


def rpe(gt: np.ndarray, pred: np.ndarray, delta: int = 1, align: str = "none") -> Dict[str, float]:
    """Relative pose error over ``delta`` frames: translation (m) and rotation (deg) RMSE and mean.

    Protocol: Sturm et al. RPE / evo ``rpe`` with a fixed frame delta, using every
    pair (i, i + delta) (evo's ``--all_pairs``; for delta = 1 the same as evo's
    default); the error of a pair is ``inv(Δgt) · Δpred``, its translation norm
    and rotation angle. ``align`` only matters through its scale (relative poses
    are invariant to a rigid change of world frame); use ``sim3`` or ``scale`` for
    monocular predictions without metric scale.
    """
    gt, pred = check_pair(gt, pred)
    if not isinstance(delta, (int, np.integer)) or delta < 1 or delta >= len(gt):
        raise DataError(f"RPE delta {delta!r} is invalid for {len(gt)} poses; use an integer from 1 to N − 1.")
    pred = aligned(gt, pred, align)
    d_gt = np.linalg.inv(gt[:-delta]) @ gt[delta:]
    d_pred = np.linalg.inv(pred[:-delta]) @ pred[delta:]
    err = np.linalg.inv(d_gt) @ d_pred
    trans = np.linalg.norm(err[:, :3, 3], axis=1)
    rot = np.degrees(_rotation_angle(err[:, :3, :3]))
    return {"trans_rmse": float(np.sqrt(np.mean(trans ** 2))), "trans_mean": float(trans.mean()),
            "rot_rmse": float(np.sqrt(np.mean(rot ** 2))), "rot_mean": float(rot.mean())}


def _step_translations(gt: np.ndarray, pred: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Translations (N−1)×3 of each step t−1 → t, ``inv(T_w_c[t−1]) @ T_w_c[t]``, of both checked trajectories."""
    gt, pred = check_pair(gt, pred)
    return (np.linalg.inv(gt[:-1]) @ gt[1:])[:, :3, 3], (np.linalg.inv(pred[:-1]) @ pred[1:])[:, :3, 3]


def direction_error_deg(gt: np.ndarray, pred: np.ndarray, min_step: float = 0.1) -> float:
    """Median angle (degrees) between the predicted and the true translation of each step.

    A scale-free check of the direction of motion: the step t−1 → t is
    ``inv(T_w_c[t−1]) @ T_w_c[t]`` in both trajectories; steps whose true
    translation is shorter than ``min_step`` metres (stops) are skipped. 0° for
    a perfect direction, 90° for no motion predicted, 180° for driving backwards.
    NaN when every step is a stop.
    """
    tg, tp = _step_translations(gt, pred)
    keep = np.linalg.norm(tg, axis=1) > min_step
    if not keep.any():
        return float("nan")
    tg, tp = tg[keep], tp[keep]
    cos = (tg * tp).sum(1) / np.maximum(np.linalg.norm(tg, axis=1) * np.linalg.norm(tp, axis=1), 1e-12)
    return float(np.degrees(np.median(np.arccos(np.clip(cos, -1.0, 1.0)))))


def direction_bias_deg(gt: np.ndarray, pred: np.ndarray, min_step: float = 0.1) -> Tuple[float, float]:
    """Mean signed error (degrees) of the direction of each step's translation: ``(azimuth, elevation)``.

    Steps as in :func:`direction_error_deg` (stops shorter than ``min_step`` metres skipped).
    In the camera frame of the step's first pose (x right, y down, z forward), azimuth is
    ``atan2(x, z)`` and elevation ``asin(−y / |t|)``, so +elevation points the predicted motion
    more upward than the true one and +azimuth more to the right. A constant offset that
    :func:`direction_error_deg` cannot tell from noise shows here: for example a network that
    lifts every forward step by 2° scores ``(0, +2)``. NaN, NaN when every step is a stop.
    """
    tg, tp = _step_translations(gt, pred)
    keep = np.linalg.norm(tg, axis=1) > min_step
    if not keep.any():
        return float("nan"), float("nan")
    tg, tp = tg[keep], tp[keep]

    def angles(t: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        norm = np.maximum(np.linalg.norm(t, axis=1), 1e-12)
        return np.degrees(np.arctan2(t[:, 0], t[:, 2])), np.degrees(np.arcsin(np.clip(-t[:, 1] / norm, -1.0, 1.0)))

    (az_g, el_g), (az_p, el_p) = angles(tg), angles(tp)
    d_az = (az_p - az_g + 180.0) % 360.0 - 180.0
    return float(np.mean(d_az)), float(np.mean(el_p - el_g))


def step_length_noise(gt: np.ndarray, pred: np.ndarray, min_step: float = 0.1) -> float:
    """How much the predicted step lengths jump from one step to the next, relative to the true ones.

    For each step t−1 → t (as in :func:`direction_error_deg`) the log ratio
    ``r_t = log(|t_pred| / |t_true|)``; returns the standard deviation of
    ``r_t − r_{t−1}`` over pairs of consecutive steps that both move more than
    ``min_step`` metres. Scale-free and blind to a slowly drifting scale: 0 when
    the predicted lengths are the true ones times any constant; 0.1 means the
    length ratio jumps by about 10 % a step. Short-snippet ATE (5 frames) aligns
    one scale per snippet, so this jitter is what it sees of the lengths.
    NaN when fewer than two such pairs exist (or a predicted step has zero length).
    """
    tg, tp = _step_translations(gt, pred)
    lg, lp = np.linalg.norm(tg, axis=1), np.linalg.norm(tp, axis=1)
    moving = lg > min_step
    pairs = moving[1:] & moving[:-1]
    if pairs.sum() < 2 or np.any(lp[moving] <= 0):
        return float("nan")
    r = np.log(np.where(moving, lp, 1.0) / np.where(moving, lg, 1.0))
    return float(np.std(np.diff(r)[pairs]))


def _rotation_vectors(rot: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (…, 3), radians, of (…, 3, 3) rotations with angles below π.

    numpy twin of ``savo.geometry.rotation_to_axis_angle`` (torch), so that this module needs no torch.
    """
    skew = rot - np.swapaxes(rot, -1, -2)
    sin_axis = 0.5 * np.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]], axis=-1)
    angle = _rotation_angle(rot)
    sin = np.sin(angle)
    ratio = np.divide(angle, sin, out=np.ones_like(angle), where=sin > 1e-12)  # θ / sin θ → 1 as θ → 0
    return sin_axis * ratio[..., None]


def rotation_gain(gt: np.ndarray, pred: np.ndarray, axis: int = 1) -> Dict[str, float]:
    """How much of each step's true rotation about one camera axis the prediction carries.

    Per step t−1 → t (``inv(T_w_c[t−1]) @ T_w_c[t]``, in the camera frame of
    frame t−1), the axis-angle component about ``axis`` (KITTI camera: x right,
    y down, z forward, so axis 1 is yaw) of prediction and ground truth, in
    degrees per frame, and the least-squares line ``pred = gain · true + offset``:
    a gain of 1 and an offset of 0 for a rotation learned without bias, 0 for a
    prediction that ignores the turns. Returns ``gain``, ``offset_deg``
    (°/frame) and ``corr`` (Pearson). When the true rotation does not vary,
    ``gain`` and ``corr`` are NaN and ``offset_deg`` is the mean difference.
    """
    if axis not in (0, 1, 2):
        raise ValueError(f"axis must be 0, 1 or 2, got {axis}")
    gt, pred = check_pair(gt, pred)
    rg = np.degrees(_rotation_vectors((np.linalg.inv(gt[:-1]) @ gt[1:])[:, :3, :3])[:, axis])
    rp = np.degrees(_rotation_vectors((np.linalg.inv(pred[:-1]) @ pred[1:])[:, :3, :3])[:, axis])
    var_g, var_p = float(np.var(rg)), float(np.var(rp))
    if len(rg) < 2 or var_g < 1e-18:
        return {"gain": float("nan"), "offset_deg": float(np.mean(rp - rg)) if len(rg) else float("nan"),
                "corr": float("nan")}
    cov = float(np.mean((rg - rg.mean()) * (rp - rp.mean())))
    gain = cov / var_g
    corr = cov / np.sqrt(var_g * var_p) if var_p > 0 else float("nan")
    return {"gain": gain, "offset_deg": float(rp.mean() - gain * rg.mean()), "corr": float(corr)}
