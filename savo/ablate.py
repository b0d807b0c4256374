"""``savo ablate``: train every preset with one budget and seed, evaluate each, print the paper's two tables.

For each preset the run goes to ``<out>/<preset>/`` (the ``savo train`` run
folder; a run already there is resumed, or reused when it has its steps) and
its evaluation to ``<out>/<preset>/eval/`` (``<seq>.json``, ``pred_<seq>.txt``,
``trajectory_<seq>.png`` of :func:`savo.eval.run.evaluate_sequence`, and
``depth.json``). The ORB baseline goes to ``<out>/orb/``. The tables are written
to ``<out>/tables.md`` and ``<out>/tables.csv`` (:mod:`savo.tables`).

Depth is scored with the Eigen protocol when ``split_file`` is given (frames
under ``depth_root``, LiDAR ground truth), otherwise against the dense depth
PNGs beside the test sequences (``savo synth`` writes them;
:data:`savo.eval.infer.DENSE_CROP`). Pose is scored on the odometry sequences
``seqs`` of ``test_root``. The best value of each column among savo's rows and
the baseline is bold. Reference rows follow (KITTI numbers, comparable only
with a KITTI run): published results of SfMLearner, SfmLearner-Pytorch, SAVO
(Li et al. 2019), Monodepth2 and SC-Depth, and the ablation tables (Table I,
depth; Table II, pose) of the *seed report*, the technical report on
sequential adversarial VO that savo was started from (its pose ATE protocol is
not stated there); they are printed as given, not recomputed.

This module sits beside :mod:`savo.demo` rather than in :mod:`savo.eval`
because, like the demo, it trains.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from savo.errors import ConfigError
from savo.tables import DEPTH_COLUMNS as ALL_DEPTH_COLUMNS
from savo.tables import Row, markdown_table, tables_csv

#: The depth table's columns: those of the published tables and the seed report's Table I.
DEPTH_COLUMNS = tuple(c for c in ALL_DEPTH_COLUMNS if c[0] != "rmse_log")
POSE_METRICS = (("snippet_ate", "5-frame ATE"), ("ate", "ATE (m)"), ("t_err", "t_err (%)"),
                ("r_err", "r_err (°/100 m)"))


def _published_depth() -> List[Row]:
    keys = ("abs_rel", "sq_rel", "rmse", "a1", "a2", "a3")
    published = (("SfMLearner (Zhou et al. 2017), updated model", (0.183, 1.595, 6.709, 0.734, 0.902, 0.959)),
                 ("SfmLearner-Pytorch pretrained", (0.181, 1.341, 6.236, 0.733, 0.901, 0.964)),
                 ("SAVO (Li et al. 2019), as cited by later work", (0.150, 1.127, 5.564, 0.823, 0.936, 0.974)),
                 ("Monodepth2, mono 640×192", (0.115, 0.903, 4.863, 0.877, 0.959, 0.981)))
    rows = [Row(f"published: {name} [KITTI Eigen]", "published", dict(zip(keys, v))) for name, v in published]
    seed_keys = ("abs_diff", "abs_rel", "sq_rel", "a1", "a2", "a3")
    seed = (("SfmLearner", (5.12, 0.443, 4.24, 0.517, 0.765, 0.811)),
            ("+ flow code + LSTM", (4.74, 0.243, 2.27, 0.518, 0.761, 0.857)),
            ("+ flow code + LSTM + WGAN", (5.08, 0.259, 2.7, 0.519, 0.736, 0.83)),
            ("+ flow code + LSTM + PatchGAN", (4.50, 0.237, 2.25, 0.56, 0.775, 0.861)),
            ("+ flow code + WGAN", (5.361, 0.266, 3.0, 0.507, 0.717, 0.815)),
            ("+ flow code + LSTM + WGAN + trajectory", (4.089, 0.295, 2.18, 0.461, 0.706, 0.821)),
            ("+ flow code + LSTM + PatchGAN + trajectory", (4.874, 0.248, 2.55, 0.539, 0.745, 0.837)))
    rows += [Row(f"seed report Table I: {name} [KITTI]", "seed report", dict(zip(seed_keys, v))) for name, v in seed]
    return rows


def _published_pose() -> List[Row]:
    rows = [
        Row("published: SfMLearner paper [KITTI]", "published",
            {"snippet_ate_09": 0.021, "snippet_ate_10": 0.020, "t_err_09": 17.84, "r_err_09": 6.78,
             "t_err_10": 37.91, "r_err_10": 17.78}, {"snippet_ate_09": 0.017, "snippet_ate_10": 0.015}),
        Row("published: SfmLearner-Pytorch [KITTI]", "published", {"snippet_ate_09": 0.0179, "snippet_ate_10": 0.0141}),
        Row("published: Monodepth2 (M) [KITTI]", "published", {"snippet_ate_09": 0.017, "snippet_ate_10": 0.015},
            {"snippet_ate_09": 0.008, "snippet_ate_10": 0.010}),
        Row("published: SC-Depth (network only) [KITTI]", "published",
            {"t_err_09": 7.31, "r_err_09": 3.05, "t_err_10": 7.79, "r_err_10": 4.90}),
    ]
    seed = (("SFMLearner", 0.006, 0.0054), ("B + flow + LSTM", 0.0048, 0.0046),
            ("B + flow + LSTM + WGAN", 0.0045, 0.0044), ("B + flow + LSTM + PatchGAN", 0.0041, 0.0037),
            ("B + flow + WGAN", 0.0052, 0.0050), ("B + flow + LSTM + WGAN + TC", 0.0039, 0.0037),
            ("B + flow + LSTM + PatchGAN + TC", 0.0034, 0.0031))
    rows += [Row(f"seed report Table II: {name} (ATE, protocol not stated) [KITTI]", "seed report",
                 {"snippet_ate_09": a, "snippet_ate_10": b}) for name, a, b in seed]
    return rows


# --------------------------------------------------------------------------- tables
def pose_columns(seqs: Sequence[str]) -> List[Tuple[str, str]]:
    """Column (key, heading) pairs of the pose table for the test sequences."""
    return [(f"{m}_{s}", f"{h} {s}") for s in seqs for m, h in POSE_METRICS]


def pose_row(label: str, kind: str, results: Dict[str, Dict[str, Any]]) -> Row:
    """A pose-table row from ``{seq: score_trajectory result}``."""
    values, std = {}, {}
    for seq, res in results.items():
        values[f"snippet_ate_{seq}"] = res.get("snippet_ate_mean")
        std[f"snippet_ate_{seq}"] = res.get("snippet_ate_std")
        for key in ("ate", "t_err", "r_err"):
            values[f"{key}_{seq}"] = res.get(key)
    return Row(label, kind, values, std)


# --------------------------------------------------------------------------- running
def parse_presets(text: Optional[str]) -> List[str]:
    """Preset names from ``a,b`` (None: every preset); ConfigError for an unknown name."""
    from savo.train.presets import PRESETS, get_preset

    if not text:
        return list(PRESETS)
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise ConfigError(f"--presets {text!r} names no preset; write e.g. sfmlearner,full.")
    return [get_preset(n).name for n in dict.fromkeys(names)]


def _train_preset(preset: str, run_dir: Path, train_options: Dict[str, Any], config_file, overrides,
                  progress: bool) -> Path:
    """Train (or resume, or reuse) one preset's run; return the checkpoint to evaluate (best, else last)."""
    from savo.train.checkpoint import checkpoint_step
    from savo.train.config import build_config
    from savo.train.trainer import train

    config = build_config(cli={**train_options, "ablation": preset, "out": run_dir}, config_file=config_file,
                          overrides=overrides)
    last = run_dir / "checkpoints" / "last.pt"
    done = last.is_file() and checkpoint_step(last) >= config.steps and config.epochs is None
    if not done:
        train(config.replace(resume=last.is_file()), progress=progress)
    best = run_dir / "checkpoints" / "best.pt"
    return best if best.is_file() else last


def _evaluate_preset(checkpoint: Path, preset: str, streams, eval_dir: Path, options: Dict[str, Any],
                     progress: bool) -> Tuple[Dict[str, Dict[str, Any]], Optional[Dict[str, Any]]]:
    """Pose results per sequence and the depth result (None when no depth ground truth is at hand)."""
    from savo.eval import infer
    from savo.eval.depth import evaluate_depth_maps
    from savo.eval.run import evaluate_sequence, run_depth_eval, write_json
    from savo.kitti import stream_image_size

    system, source = infer.load(checkpoint, options["device"])
    pose, gts, preds = {}, [], []
    for stream in streams:
        depth_dir = None if options["split_file"] else infer.dense_depth_dir(stream)
        run = infer.run_system(system, source, stream.image_paths, want_depth=depth_dir is not None,
                               progress=progress)
        pose[stream.sequence] = evaluate_sequence(stream, lambda s: run.poses, preset, eval_dir,
                                                  options["align"], options["lengths"])
        if depth_dir is not None:
            size = stream_image_size(stream)
            gts += infer.read_dense_depths(stream, depth_dir)[1]
            preds += [infer.disp_to_depth(d, size) for d in run.disps]
    depth = None
    if options["split_file"]:
        depth = run_depth_eval(options["depth_root"], options["split_file"],
                               infer.depth_predictor(checkpoint, options["device"]), eval_dir)
    elif gts:
        depth = evaluate_depth_maps(gts, preds, crop=infer.DENSE_CROP)
        depth.update({"ground_truth": "dense depth PNGs", "crop": infer.DENSE_CROP})
        write_json(eval_dir / "depth.json", depth)
    return pose, depth


def run_ablate_command(*, data: Optional[Path] = None, out: Optional[Path] = None, steps: Optional[int] = None,
                       test_root: Optional[Path] = None, seqs: str = "09,10", presets: Optional[str] = None,
                       device: str = "auto", seed: int = 0, batch_size: Optional[int] = None,
                       seq_len: Optional[int] = None, width_mult: Optional[float] = None,
                       size: Optional[Tuple[int, int]] = None, config_file: Optional[Path] = None,
                       overrides: Sequence[str] = (), split_file: Optional[Path] = None,
                       depth_root: Optional[Path] = None, align: str = "sim3",
                       segment_lengths: Optional[str] = None, orb: bool = True, progress: bool = True,
                       threads: Optional[int] = None, **_ignored: Any) -> str:
    """Body of ``savo ablate``: train, evaluate, write and return the two tables (see the module docstring).

    ``threads``: torch's CPU threads for training and inference (None: all cores; savo.runtime.set_threads).
    """
    from savo.runtime import set_threads

    set_threads(threads)
    from savo.eval.depth import check_split_frames, parse_split_file
    from savo.eval.infer import DENSE_CROP
    from savo.eval.run import evaluate_sequence, find_sequence, orb_baseline, parse_lengths, write_json
    from savo.prep.config import parse_seqs
    from savo.atomic import atomic_write_bytes

    if data is None or out is None:
        raise ConfigError("savo ablate needs --data (a prep output folder) and --out (the results folder).")
    if test_root is None:
        raise ConfigError("savo ablate needs --test-root, the odometry tree holding the test sequences --seqs.")
    names = parse_presets(presets)
    lengths = parse_lengths(segment_lengths)
    seq_names = parse_seqs(seqs) or ()
    if not seq_names:
        raise ConfigError(f"--seqs {seqs!r} names no sequence; write e.g. 09,10.")
    streams = [find_sequence(test_root, s) for s in seq_names]  # fail before any training
    if split_file is not None:
        depth_root = depth_root or test_root
        check_split_frames(depth_root, parse_split_file(split_file), split_file)
    out = Path(out)
    train_options = {"data": data, "steps": steps, "seed": seed, "device": device, "batch_size": batch_size,
                     "seq_len": seq_len, "width_mult": width_mult, "size": size}
    options = {"device": device, "split_file": split_file, "depth_root": depth_root, "align": align,
               "lengths": lengths}

    depth_rows, pose_rows, summary = [], [], {}
    for preset in names:
        checkpoint = _train_preset(preset, out / preset, train_options, config_file, overrides, progress)
        pose, depth = _evaluate_preset(checkpoint, preset, streams, out / preset / "eval", options, progress)
        summary[preset] = {"checkpoint": str(checkpoint), "pose": pose, "depth": depth}
        pose_rows.append(pose_row(preset, "savo", pose))
        if depth is not None:
            depth_rows.append(Row(preset, "savo", {k: depth.get(k) for k, _ in DEPTH_COLUMNS}))
    if orb:
        pose_rows.append(pose_row("ORB monocular VO (baseline)", "baseline",
                                  {s.sequence: evaluate_sequence(s, orb_baseline, "orb", out / "orb", align, lengths)
                                   for s in streams}))

    columns = pose_columns([s.sequence for s in streams])
    reference = _published_pose()
    depth_note = ("Eigen split, LiDAR ground truth, Garg crop" if split_file else
                  f"dense ground-truth depth of the test sequences, {DENSE_CROP.capitalize()} crop")
    tables = [("depth", list(DEPTH_COLUMNS), depth_rows + _published_depth())]
    if {"09", "10"} & {s.sequence for s in streams}:
        tables.append(("pose", columns, pose_rows + reference))
    else:
        tables += [("pose", columns, pose_rows), ("pose_reference", pose_columns(["09", "10"]), reference)]
    headings = {"depth": f"## Depth ({depth_note}; median scaling, cap 80 m)",
                "pose": f"## Pose (odometry {', '.join(seq_names)} of {test_root}; {align} alignment for ATE, "
                        "t_err, r_err; 5-frame ATE with its own per-snippet scale)",
                "pose_reference": "## Pose, published (KITTI 09 / 10; not comparable with other sequences)"}
    text = [f"# savo ablate: {len(names)} presets, {steps if steps is not None else 'default'} steps, seed {seed}",
            "", "Bold: best of savo's rows and the baseline. Reference rows are published KITTI numbers.", ""]
    for name, cols, rows in tables:
        text += [headings[name], "", markdown_table(cols, rows, mark_best=True), ""]
    if not depth_rows:
        text += ["No depth ground truth: pass --split-file for the Eigen protocol.", ""]
    markdown = "\n".join(text)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "tables.md", markdown.encode())
    atomic_write_bytes(out / "tables.csv", tables_csv(tables).encode())
    write_json(out / "summary.json", summary)
    return markdown + f"\nwrote {out / 'tables.md'}, {out / 'tables.csv'}, {out / 'summary.json'}"
