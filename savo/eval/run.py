"""`savo eval`: score a trajectory (from a file, a classical baseline, or a model) or depth maps.

A *trajectory predictor* is any callable ``Stream -> (N, 4, 4) T_w_c`` (one pose
per frame of the stream, in any scale), or ``Stream -> (poses, info)`` where the
dict ``info`` is added to the results JSON; :func:`predictor_for` builds the ones
of the command line (``--poses``, ``--method orb|zero``, ``--checkpoint`` via
``savo.eval.infer.predict_trajectory``). A *depth predictor* is any callable
``image_path -> H×W depth`` (metres up to scale) used by :func:`run_depth_eval`.

Outputs under ``--out``: ``<seq>.json`` (metrics), ``pred_<seq>.txt`` (KITTI
poses as predicted, before alignment), ``trajectory_<seq>.png`` (top view x–z
of the ground truth and the aligned prediction); ``depth.json`` for depth.
Every file is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any, Callable, Dict, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from savo.util.atomic import atomic_write_bytes
from savo.errors import ConfigError, DataError, file_error
from savo.eval.pose import (KITTI_LENGTHS, align_umeyama, apply_alignment, ate, check_pair, check_trajectory,
                            kitti_errors, rpe, snippet_ate)
from savo.util.tables import POSE_COLUMNS, Row, format_number, markdown_table

TrajectoryPredictor = Callable[[Any], Union[np.ndarray, Tuple[np.ndarray, Dict[str, Any]]]]
DepthPredictor = Callable[[Path], np.ndarray]


def _json_ready(value):
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def write_json(path: Path, data: dict) -> None:
    """Write ``data`` as indented JSON (NaN → null), atomically."""
    atomic_write_bytes(Path(path), (json.dumps(_json_ready(data), indent=2) + "\n").encode())


def parse_lengths(value: "str | Sequence[float] | None") -> tuple:
    """Segment lengths for :func:`kitti_errors` from ``"100,200"`` (metres); None → the devkit's 100..800."""
    if value is None:
        return KITTI_LENGTHS
    if isinstance(value, str):
        try:
            lengths = tuple(float(v) for v in value.split(",") if v.strip())
        except ValueError:
            raise ConfigError(f"--segment-lengths {value!r} is not a list of numbers; write e.g. 10,20,40.")
    else:
        lengths = tuple(float(v) for v in value)
    if not lengths or min(lengths) <= 0:
        raise ConfigError(f"--segment-lengths {value!r} needs positive lengths in metres, e.g. 10,20,40.")
    return lengths


# --------------------------------------------------------------------------- sequences and predictors
def find_sequence(data_root: "Path | str", seq: str):
    """The stream of odometry sequence ``seq`` under ``data_root`` (camera image_2, else image_0, else any).

    A raw tree works too: ``seq`` then names a drive (``2011_09_26_drive_0001_sync`` or without
    ``_sync``), camera image_02 where it exists.
    """
    from savo.kitti import default_odometry_camera, find_odometry_sequences, find_raw_drives

    root = Path(data_root)
    if not root.is_dir():
        raise file_error(root, "folder not found", fix="give --data-root the root of a KITTI odometry tree",
                         cls=ConfigError)
    streams = find_odometry_sequences(root)
    stream = default_odometry_camera(streams, seq)
    if stream is None:
        stream = next((s for s in streams if s.sequence == seq), None)
    if stream is None:
        raw = find_raw_drives(root)
        drives = [s for s in raw if seq in (s.sequence, s.drive)]
        stream = next((s for s in drives if s.camera == "image_02"), drives[0] if drives else None)
        streams = streams + raw
    if stream is None:
        names = sorted({s.sequence for s in streams})
        have = f"it has {', '.join(names)}" if names else "it holds no sequences/NN/image_X/*.png"
        raise file_error(root, f"sequence {seq!r} is missing ({have})",
                         fix="pass one of those to --seq or point --data-root at the right tree")
    return stream


def ground_truth(stream) -> np.ndarray:
    """(N, 4, 4) ground-truth T_w_c of the stream, or a DataError naming the missing pose file."""
    from savo.kitti import stream_poses

    poses = stream_poses(stream)
    if poses is None:
        raise file_error(stream.root / "poses" / f"{stream.sequence}.txt", "ground-truth poses not found",
                         fix="only sequences with poses (00-10 in KITTI) can be scored")
    return check_trajectory(poses, f"ground truth of sequence {stream.sequence}")


def zero_motion(stream) -> np.ndarray:
    """The zero-motion baseline: every pose the identity."""
    return np.tile(np.eye(4), (len(stream), 1, 1))


def orb_baseline(stream) -> "tuple[np.ndarray, dict]":
    """Monocular ORB VO over the stream's frames (unit step length), see :mod:`savo.eval.orb`.

    Returns the poses and ``{"fallback_frames": [...], "median_inliers": n}``.
    """
    from savo.eval.orb import orb_vo_run
    from savo.kitti import stream_intrinsics

    run = orb_vo_run(stream.image_paths, stream_intrinsics(stream))
    return run.poses, {"fallback_frames": list(run.fallback_frames), "still_frames": list(run.still_frames),
                       "median_inliers": float(np.median(run.inliers))}


def poses_file(path: "Path | str") -> TrajectoryPredictor:
    """A predictor that reads an existing KITTI pose file (one row per frame of the stream)."""
    path = Path(path)

    def predict(stream) -> np.ndarray:
        from savo.kitti import read_poses

        if not path.is_file():
            raise file_error(path, "pose file not found", fix="give --poses a KITTI pose file (12 numbers a row)")
        poses = read_poses(path)
        if len(poses) != len(stream):
            raise file_error(path, f"holds {len(poses)} poses but sequence {stream.sequence} has {len(stream)} frames",
                             fix="write one pose per frame of the sequence")
        return check_trajectory(poses, f"pose file {path}")

    return predict


def checkpoint_predictor(checkpoint: "Path | str", device: str = "auto", batch: Optional[int] = None
                         ) -> TrajectoryPredictor:
    """A predictor running a savo checkpoint over the stream (:func:`savo.eval.infer.run_system`, ``batch``
    frames per network pass); its info adds the inference figures (frames, seconds, frames/s, batch, threads)."""

    def predict(stream) -> "tuple[np.ndarray, dict]":
        from savo.eval.infer import DEFAULT_BATCH, load, run_system

        system, source = load(Path(checkpoint), device)
        run = run_system(system, source, stream.image_paths, batch=batch or DEFAULT_BATCH)
        return run.poses, run.info()

    return predict


def predictor_for(*, poses: Optional[Path] = None, method: Optional[str] = None,
                  checkpoint: Optional[Path] = None, device: str = "auto",
                  batch: Optional[int] = None) -> "tuple[str, TrajectoryPredictor]":
    """(method name, predictor) for exactly one of ``--poses``, ``--method``, ``--checkpoint``."""
    given = [name for name, v in (("--poses", poses), ("--method", method), ("--checkpoint", checkpoint)) if v]
    if len(given) != 1:
        raise ConfigError(f"savo eval needs exactly one of --checkpoint, --poses, --method (got "
                          f"{', '.join(given) or 'none'}); pass one.")
    if poses:
        return f"poses:{Path(poses).name}", poses_file(poses)
    if method == "orb":
        return "orb", orb_baseline
    if method == "zero":
        return "zero", zero_motion
    if method:
        raise ConfigError(f"Unknown --method {method!r}; use orb or zero.")
    return f"checkpoint:{Path(checkpoint).name}", checkpoint_predictor(checkpoint, device, batch)


# --------------------------------------------------------------------------- scoring
def score_trajectory(gt: np.ndarray, pred: np.ndarray, align: str = "sim3",
                     segment_lengths: Sequence[float] = KITTI_LENGTHS) -> Dict[str, object]:
    """Every pose metric of one trajectory under ``align`` (snippet ATE uses its own per-snippet scale)."""
    gt, pred = check_pair(gt, pred)
    length = min(5, len(gt))
    s_mean, s_std = snippet_ate(gt, pred, length=length) if len(gt) >= 2 else (float("nan"), float("nan"))
    kitti = kitti_errors(gt, pred, align=align, lengths=segment_lengths)
    rel = rpe(gt, pred, delta=1, align=align) if len(gt) >= 2 else {}
    s, _, _ = align_umeyama(gt[:, :3, 3], pred[:, :3, 3], align)
    steps = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    return {
        "frames": len(gt), "align": align, "ate": ate(gt, pred, align=align),
        "snippet_ate_mean": s_mean, "snippet_ate_std": s_std, "snippet_length": length,
        "t_err": kitti["t_err"], "r_err": kitti["r_err"], "kitti_segments": kitti["segments"],
        "kitti_note": kitti["note"], "segment_lengths": list(segment_lengths),
        "rpe_trans": rel.get("trans_rmse", float("nan")), "rpe_rot": rel.get("rot_rmse", float("nan")),
        "rpe_trans_mean": rel.get("trans_mean", float("nan")), "rpe_rot_mean": rel.get("rot_mean", float("nan")),
        "scale": s, "gt_length_m": float(steps.sum()),
    }


def format_table(results: Mapping[str, Mapping[str, object]]) -> str:
    """Markdown table: one row per method (label: its name), the columns of :data:`savo.util.tables.POSE_COLUMNS`."""
    return markdown_table(POSE_COLUMNS, [Row(name, "savo", dict(res)) for name, res in results.items()],
                          missing="n/a")


def compare(gt: np.ndarray, predictions: Mapping[str, np.ndarray], align: str = "sim3",
            segment_lengths: Sequence[float] = KITTI_LENGTHS) -> str:
    """Score several predicted trajectories of one sequence; a Markdown table, one row per method."""
    results = {name: score_trajectory(gt, pred, align, segment_lengths) for name, pred in predictions.items()}
    return format_table(results)


def plot_trajectory(path: Path, gt: np.ndarray, pred_aligned: np.ndarray, title: str) -> None:
    """Top view (x right, z forward, metres) of ground truth and aligned prediction, as a PNG (atomic)."""
    plot_trajectories(path, gt, {"prediction (aligned)": pred_aligned}, title)


def plot_trajectories(path: Path, gt: Optional[np.ndarray], aligned: Mapping[str, np.ndarray], title: str) -> None:
    """Top view (x right, z forward, metres) of ground truth and several aligned predictions (PNG, atomic).

    ``gt`` None: the predictions alone (``savo predict`` on frames without ground truth).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 5.5), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    if gt is not None:
        ax.plot(gt[:, 0, 3], gt[:, 2, 3], "k-", lw=2, label="ground truth")
    for (name, poses), style in zip(aligned.items(), ("r--", "b-", "g-.", "m:", "c--", "y-")):
        ax.plot(poses[:, 0, 3], poses[:, 2, 3], style, lw=1.5, label=name)
    first = gt if gt is not None else next(iter(aligned.values()))
    ax.plot(first[0, 0, 3], first[0, 2, 3], "go", label="start")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    atomic_write_bytes(Path(path), buf.getvalue())


def evaluate_sequence(stream, predictor: TrajectoryPredictor, method: str, out: "Path | str",
                      align: str = "sim3", segment_lengths: Sequence[float] = KITTI_LENGTHS,
                      extra: Optional[Mapping[str, object]] = None) -> Dict[str, object]:
    """Predict, score and write ``<seq>.json``, ``pred_<seq>.txt``, ``trajectory_<seq>.png``; return the metrics
    (with ``extra``'s entries, which the JSON records too)."""
    from savo.kitti import write_poses

    out = Path(out)
    gt = ground_truth(stream)
    predicted = predictor(stream)
    pred, info = predicted if isinstance(predicted, tuple) else (predicted, {})
    pred = check_trajectory(pred, f"{method} trajectory")
    if len(pred) != len(gt):
        raise DataError(f"The {method} trajectory has {len(pred)} poses and sequence {stream.sequence} "
                        f"{len(gt)} frames; the predictor must return one pose per frame.")
    result = {"sequence": stream.sequence, "method": method, "camera": stream.camera}
    result.update(score_trajectory(gt, pred, align, segment_lengths))
    result.update(info)
    result.update(extra or {})
    seq = stream.sequence
    out.mkdir(parents=True, exist_ok=True)
    write_poses(out / f"pred_{seq}.txt", pred)
    s, rot, t = align_umeyama(gt[:, :3, 3], pred[:, :3, 3], align)
    plot_trajectory(out / f"trajectory_{seq}.png", gt, apply_alignment(pred, s, rot, t),
                    f"sequence {seq}, {method}, {align} alignment: ATE {result['ate']:.3f} m")
    write_json(out / f"{seq}.json", result)
    return result


# --------------------------------------------------------------------------- depth
def depth_predictor(checkpoint: "Path | str", device: str = "auto", batch: Optional[int] = None) -> DepthPredictor:
    """A depth predictor from a savo checkpoint, :func:`savo.eval.infer.depth_predictor` (``batch`` test frames
    per network pass)."""
    from savo.eval.infer import DEFAULT_BATCH, depth_predictor as from_checkpoint

    return from_checkpoint(Path(checkpoint), device=device, batch=batch or DEFAULT_BATCH)


def format_depth_table(result: Mapping[str, object], label: str = "depth") -> str:
    """Markdown table of the depth errors of :func:`savo.eval.depth.evaluate_depth_maps` (one row, ``label``)."""
    from savo.eval.depth import DEPTH_KEYS

    columns = [(k, k) for k in DEPTH_KEYS] + [("scale_median", "scale med"), ("scale_std", "scale std")]
    return markdown_table(columns, [Row(label, "savo", dict(result))], first="model", missing="n/a")


def depth_bands_table(rows: Sequence[Tuple[str, Sequence[Mapping[str, float]]]]) -> str:
    """Markdown table of (label, bands of :func:`savo.eval.depth.abs_rel_by_depth`) rows, the same bands
    each: each band's Abs Rel, and its share of the scored pixels and of the Abs Rel."""
    def share(value) -> str:
        return f"{value:.0%}" if math.isfinite(value) else "n/a"

    lines = ["| Abs Rel by true depth | " + " | ".join(f"{b['lo']:g}–{b['hi']:g} m" for b in rows[0][1]) + " |",
             "|---|" + "---|" * len(rows[0][1])]
    for label, bands in rows:
        lines.append(f"| {label} | " + " | ".join(
            f"{format_number(b['abs_rel'], 'n/a')} ({share(b['pixels'])} / {share(b['share'])})" for b in bands) + " |")
    return "\n".join(lines + ["", "(in brackets: the band's share of the scored pixels / of the Abs Rel)"])


def format_depth_bands(result: Mapping[str, object], label: str = "depth") -> str:
    """:func:`depth_bands_table` of ``result["by_depth"]`` (one row, ``label``)."""
    return depth_bands_table([(label, result["by_depth"])])


def run_depth_eval(data_root: "Path | str", split_file: "Path | str", predict_depth: DepthPredictor,
                   out: "Path | str", crop: str = "garg",
                   extra: Optional[Mapping[str, object]] = None) -> Dict[str, object]:
    """Eigen depth protocol over a split file with ``predict_depth``; writes ``<out>/depth.json`` (with ``extra``'s
    entries).

    A predictor with a ``many(paths)`` method (savo's checkpoint predictor) is given the test
    frames in groups of its ``batch``; any other is called once per frame. The result adds
    ``inference_frames``, ``inference_s`` and ``frames_per_s`` of the predictions.
    """
    import time

    from tqdm import tqdm

    from savo.eval.depth import (abs_rel_by_depth, check_split_frames, depth_ground_truth, evaluate_depth_maps,
                                 parse_split_file)

    entries = parse_split_file(split_file)
    check_split_frames(data_root, entries, split_file)
    paths = [entry.image_path(Path(data_root)) for entry in entries]
    many = getattr(predict_depth, "many", None)
    group = int(getattr(predict_depth, "batch", 1)) if many is not None else 1
    gts, preds, seconds = [], [], 0.0
    with tqdm(total=len(entries), desc="depth", unit="frame") as bar:
        for i in range(0, len(entries), group):
            gts += [depth_ground_truth(data_root, entry) for entry in entries[i:i + group]]
            start = time.perf_counter()
            got = many(paths[i:i + group]) if many is not None else [predict_depth(paths[i])]
            preds += [np.asarray(d) for d in got]
            seconds += time.perf_counter() - start
            bar.update(len(got))
    result = evaluate_depth_maps(gts, preds, crop=crop)
    result["by_depth"] = abs_rel_by_depth(gts, preds, crop=crop)
    result.update({"split_file": str(split_file), "crop": crop, "inference_frames": len(preds),
                   "inference_s": seconds, "frames_per_s": len(preds) / seconds if seconds > 0 else float("nan")})
    result.update(extra or {})
    write_json(Path(out) / "depth.json", result)
    return result
