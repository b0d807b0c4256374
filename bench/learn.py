"""Benchmark learning: train presets on synthetic drives for a fixed CPU budget, score held-out drives.

1. ``savo synth`` renders ``--train-drives`` odometry sequences spread over the worlds
   ``--seed`` … ``--seed`` + ``--train-worlds`` − 1 (by default one drive of each of
   ``--train-drives`` worlds; drives numbered in that order)
   and ``--test-drives`` of ``--seed`` + 1000 (dense depth and poses beside
   them; with ``--score-on val``, as many validation drives of ``--seed`` + 2000, on which
   defaults are chosen before the held-out drives are scored) at ``--supersample`` times the training size; the training ones are
   prepped into shards at ``--size`` (``savo prep``: INTER_AREA resize, so each
   pixel averages N×N rendered samples as a camera pixel integrates light, and
   as KITTI's 1242×375 frames are prepped to 416×128; train split, one drive
   set aside for validation).
2. Each preset of ``--presets`` trains for ``--minutes`` of wall clock on this
   machine (``max_seconds``), all else equal (width, batch, seed), in
   ``--chunks`` slices: after each slice the run is resumed and its last
   checkpoint scored, which gives a learning curve (``learn_curve.png``).
3. On the held-out drives: depth errors after per-image median scaling
   (dense synthetic depth at the rendered size, KITTI's Garg crop by default
   as ``savo eval`` scores it, ``--crop none`` for every pixel, cap 80 m) and the
   5-frame snippet ATE (SfMLearner protocol) of the composed trajectory, the
   direction error, the yaw gain and the step-length jitter (savo.eval.pose), from
   the last checkpoint (the end of the budget), and the Abs Rel split by band of true
   depth (savo.eval.depth.abs_rel_by_depth, a second table). The held-out drives are
   rendered from another seed (other streets) and are longer
   (``--test-frames``, default 400), so that they hold curves and stops as
   the training drives and KITTI 09/10 do: a straight held-out drive makes the
   mean-motion baseline exact by construction.
4. Baselines that learn nothing: zero motion (every pose the identity), the
   mean training motion (the mean consecutive ground-truth motion of the
   training drives, repeated), and a constant depth map (after median scaling,
   every pixel at the image's median depth).

    python bench/learn.py [--out bench_learn] [--minutes 10] [--chunks 1] [--presets sfmlearner,full]
                          [--train-drives 20] [--train-worlds N = train drives] [--test-drives 2] [--frames 150]
                          [--test-frames 400] [--size 128x64]
                          [--supersample 3] [--width-mult 0.5] [--crop garg] [--batch 4] [--threads 2] [--seq-len 5]
                          [--sfm-seq-len 3] [--set KEY=VALUE ...]

``--set`` passes a training option (as ``savo train --set``) to every preset.
docs/learning.md has the training recipe this measures; bench/ceiling.py measures
what the photometric loss itself can resolve at a resolution (with the true depth).

Writes ``<out>/learn.md`` (the table), ``<out>/learn.json`` (rows, budgets, curves; bench/record.py)
and, with ``--chunks`` > 1, ``<out>/learn_curve.png``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np


def mean_motion(poses_list) -> np.ndarray:
    """The mean consecutive motion inv(T_w_c[t-1]) @ T_w_c[t] of the drives, as one 4×4.

    Averaged as pose vectors (translation, axis-angle), which is exact enough for the
    small per-frame rotations of a drive.
    """
    import torch

    from savo.geometry import mat_to_pose_vec, pose_vec_to_mat

    rel = [np.linalg.inv(p[:-1]) @ p[1:] for p in poses_list]
    vec = mat_to_pose_vec(torch.from_numpy(np.concatenate(rel)).double()).mean(0, keepdim=True)
    return pose_vec_to_mat(vec)[0].numpy()


def heading_change_deg(poses: np.ndarray) -> float:
    """Sum of the absolute per-frame rotation angles of a trajectory, in degrees (how much it turns)."""
    rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    cos = np.clip((np.trace(rel[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1)
    return float(np.degrees(np.arccos(cos)).sum())


def repeat_motion(T: np.ndarray, n: int) -> np.ndarray:
    poses = [np.eye(4)]
    for _ in range(n - 1):
        poses.append(poses[-1] @ T)
    return np.stack(poses)


def plot_curves(budgets, rows, path: Path) -> None:
    """learn_curve.png: held-out 5-frame ATE and Abs Rel of each preset against its steps, baselines as lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from savo.util.atomic import atomic_path

    base = {r["method"]: r for r in rows}
    fig, (ax_a, ax_d) = plt.subplots(1, 2, figsize=(10, 3.8))
    for preset, b in budgets.items():
        steps = [c["steps"] for c in b["curve"]]
        ax_a.plot(steps, [c["ate5"] for c in b["curve"]], "o-", label=preset)
        ax_d.plot(steps, [c["abs_rel"] for c in b["curve"]], "o-", label=preset)
    for label, style in (("zero motion / constant depth", ":"), ("mean training motion", "--")):
        if label in base:
            ax_a.axhline(base[label]["ate5"], color="k", ls=style, lw=1, label=label)
    if base.get("zero motion / constant depth", {}).get("depth"):
        ax_d.axhline(base["zero motion / constant depth"]["depth"]["abs_rel"], color="k", ls=":", lw=1,
                     label="constant depth")
    ax_a.set(xlabel="training steps", ylabel="5-frame ATE (m)", yscale="log", title="held-out pose")
    ax_d.set(xlabel="training steps", ylabel="Abs Rel (median-scaled)", title="held-out depth")
    ax_a.legend(fontsize=8)
    ax_d.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def training_worlds(seed: int, train_drives: int, train_worlds=None):
    """(world seeds, drives of each world) of the training drives: ``train_worlds`` worlds from ``seed``.

    Default: one drive of each of ``train_drives`` worlds. The count must divide ``train_drives`` and stay
    below 1000, since the held-out world is ``seed`` + 1000; otherwise ValueError."""
    n = min(train_drives, 999) if train_worlds is None else train_worlds
    if not 1 <= n <= min(train_drives, 999) or train_drives % n:
        raise ValueError(f"--train-worlds must divide --train-drives ({train_drives}) and stay below 1000 "
                         f"(the held-out world is --seed + 1000), got {n}")
    return list(range(seed, seed + n)), train_drives // n


def worlds_text(worlds, per_world: int) -> str:
    """The training worlds in words, for table headers: "seed 0" or "seeds 0–19, one drive each"."""
    if len(worlds) == 1:
        return f"seed {worlds[0]}"
    return f"seeds {worlds[0]}–{worlds[-1]}, " + ("one drive" if per_world == 1 else f"{per_world} drives") + " each"


def render_training_drives(synth: Path, worlds: list, per_world: int, frames: int, size, workers: int) -> None:
    """Render ``per_world`` odometry drives of each world seed into ``synth`` (sequences numbered in order).

    Each world is rendered on its own (``savo synth``) and its sequences and poses are renamed into
    place; ``synth`` appears whole or not at all, with ``worlds.json`` recording the seeds. With
    fewer drives a world than ``workers``, the worlds are rendered in parallel, one process each."""
    from joblib import Parallel, delayed

    from savo.synth import synthesize

    partial = synth.with_name(synth.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)
    (partial / "sequences").mkdir(parents=True)
    (partial / "poses").mkdir()
    across = per_world < workers  # parallel over worlds, else over each world's drives
    jobs = [delayed(synthesize)(out=partial / f"world_{seed}", layout="odometry", drives=per_world,
                                frames=frames, size=size, seed=seed, workers=1 if across else workers,
                                progress=False) for seed in worlds]
    Parallel(n_jobs=min(workers, len(worlds)) if across else 1)(jobs)
    for k, seed in enumerate(worlds):
        world = partial / f"world_{seed}"
        for d in range(per_world):
            name = f"{k * per_world + d:02d}"
            (world / "sequences" / f"{d:02d}").rename(partial / "sequences" / name)
            (world / "poses" / f"{d:02d}.txt").rename(partial / "poses" / f"{name}.txt")
        shutil.rmtree(world)
    (partial / "worlds.json").write_text(json.dumps(worlds))
    partial.rename(synth)


class Scorer:
    """Scores methods on the held-out drives: 5-frame ATE, direction error, yaw gain, depth errors and rank correlation."""

    def __init__(self, test_streams: dict, crop: str) -> None:
        from savo.eval import infer
        from savo.kitti import stream_poses

        self.streams = test_streams
        self.crop = crop
        self.names = sorted(test_streams)
        self.gt_poses = {n: stream_poses(test_streams[n]) for n in self.names}
        self.gt_depths = {n: [infer.read_depth_png(p) for p in
                              infer.depth_gt_paths(test_streams[n], infer.dense_depth_dir(test_streams[n]))]
                          for n in self.names}

    def score(self, label: str, predict) -> dict:
        """``predict(stream) -> (T_w_c N×4×4, depths or None)``; returns the table row."""
        from savo.eval.depth import abs_rel_by_depth, evaluate_depth_maps, mean_rank_correlation
        from savo.eval.pose import direction_bias_deg, direction_error_deg, rotation_gain, snippet_ate, step_length_noise

        ates, dirs, lifts, gains, jitters, gts_all, preds_all = [], [], [], [], [], [], []
        for name in self.names:
            poses, depths = predict(self.streams[name])
            ates.append(snippet_ate(self.gt_poses[name], poses, 5)[0])
            dirs.append(direction_error_deg(self.gt_poses[name], poses))
            lifts.append(direction_bias_deg(self.gt_poses[name], poses)[1])
            gains.append(rotation_gain(self.gt_poses[name], poses)["gain"])
            jitters.append(step_length_noise(self.gt_poses[name], poses))
            if depths is not None:
                gts_all += self.gt_depths[name]
                preds_all += list(depths)
        depth = None
        if preds_all:
            depth = evaluate_depth_maps(gts_all, preds_all, crop=self.crop, max_depth=80.0)
            depth["spearman"] = mean_rank_correlation(gts_all, preds_all, crop=self.crop)
            depth["by_depth"] = abs_rel_by_depth(gts_all, preds_all, crop=self.crop, max_depth=80.0)
        return {"method": label, "ate5": float(np.mean(ates)), "ate5_drives": [float(a) for a in ates],
                "dir_err_deg": float(np.nanmean(dirs)), "dir_lift_drives": [float(x) for x in lifts],
                "yaw_gain_drives": [float(g) for g in gains],
                "length_noise_drives": [float(j) for j in jitters], "depth": depth}


def reference_frames(stream, size):
    """Held-out frames as prep stores them (RGB, INTER_AREA to ``size``) for the reference SfMLearner."""
    from savo.kitti import read_image
    from savo.prep.frames import resize_frame

    return [resize_frame(read_image(p), size) for p in stream.image_paths]


def train_reference(args, cache: Path, scorer: Scorer, size, budget: dict):
    """Train bench/sfm_reference.py's SfMLearner in slices; yield (steps, seconds, row) after each."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from sfm_reference import Reference

    from savo.kitti import stream_image_size

    ref = Reference(cache, seed=args.seed, batch=args.batch)
    seconds = 0.0
    for chunk in range(args.chunks):
        t0 = time.perf_counter()
        ref.train(**budget)
        seconds += time.perf_counter() - t0

        def predict(stream):
            poses, depths = ref.predict(reference_frames(stream, size))
            full = stream_image_size(stream)
            return poses, [cv2_resize(d, full) for d in depths]

        yield ref.steps, seconds, scorer.score(f"reference SfMLearner ({ref.steps} steps)", predict)


def cv2_resize(depth: np.ndarray, size) -> np.ndarray:
    import cv2

    return cv2.resize(depth.astype(np.float32), tuple(size), interpolation=cv2.INTER_LINEAR)


def train_savo(args, preset: str, cache: Path, out: Path, scorer: Scorer, budget: dict):
    """Train a savo preset in resumed slices; yield (steps, seconds, row) after each (scored on the last checkpoint)."""
    from savo.eval import infer
    from savo.train.builders import final_lr_step
    from savo.train.config import build_config
    from savo.train.trainer import train

    run = out / "runs" / preset
    seq_len = args.sfm_seq_len if preset == "sfmlearner" else args.seq_len
    intervals = [k for k in (2, 4, 8) if k < seq_len]
    overrides = ([] if preset == "sfmlearner" else [f"loss.intervals={intervals}"]) + list(args.set)
    cli = {"data": cache, "out": run, "ablation": preset, "batch_size": args.batch, "seq_len": seq_len,
           "width_mult": args.width_mult, "device": "cpu", "seed": args.seed, "log_every": 25,
           "val_every": 250, "ckpt_every": 250, "val_batches": 10, "resume": (run / "config.json").is_file()}
    if "steps" in budget:
        cli["steps"] = budget["steps"]
    else:
        cli.update(steps=10 ** 7, max_seconds=budget["seconds"])
    config = build_config(cli=cli, overrides=overrides)
    if config.lr_schedule == "final":  # each slice knows only its own budget: name the step of the whole one
        config.lr_step = final_lr_step(config, budget["steps"] * args.chunks)
    seconds = 0.0
    for chunk in range(args.chunks):
        if "steps" in budget:
            config.steps = budget["steps"] * (chunk + 1)
        t0 = time.perf_counter()
        result = train(config, progress=True)
        seconds += time.perf_counter() - t0
        config.resume = True
        ckpt = result.last_checkpoint
        predicted = {}

        def predict(stream, ckpt=ckpt, predicted=predicted):
            if stream.sequence not in predicted:
                predicted[stream.sequence] = infer.predict_stream(ckpt, stream, device="cpu", progress=False)
            return predicted[stream.sequence]

        yield result.steps, seconds, scorer.score(f"{preset} ({result.steps} steps)", predict)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_learn")
    ap.add_argument("--data", default=None,
                    help="folder holding synth/, synth_test/ and cache/ of an earlier run (default: --out)")
    budget = ap.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, default=None, help="training budget per preset (default 10)")
    budget.add_argument("--steps", type=int, default=None,
                        help="fixed step budget per preset instead of minutes (insensitive to machine load)")
    ap.add_argument("--presets", default="sfmlearner,full",
                    help="savo presets, and 'reference' for bench/sfm_reference.py's independent SfMLearner")
    ap.add_argument("--train-drives", type=int, default=20)
    ap.add_argument("--train-worlds", type=int, default=None,
                    help="spread the training drives over this many worlds (seeds --seed, --seed + 1, ...; "
                         "must divide --train-drives; default: one drive of each world, as many worlds as "
                         "--train-drives; 1: all drives of world --seed)")
    ap.add_argument("--test-drives", type=int, default=2)
    ap.add_argument("--score-on", choices=["heldout", "val"], default="heldout",
                    help="drives to score: the held-out ones (seed + 1000, the figures reported) or validation "
                         "drives of their own seed (seed + 2000, as many and as long), on which defaults are chosen")
    ap.add_argument("--frames", type=int, default=150, help="frames of each training drive")
    ap.add_argument("--test-frames", type=int, default=400,
                    help="frames of each held-out drive (long enough to hold curves and stops, as KITTI 09/10 do)")
    ap.add_argument("--size", default="128x64", help="training size WxH")
    ap.add_argument("--supersample", type=int, default=3,
                    help="render at this multiple of --size and let prep resize (INTER_AREA averages N×N samples "
                         "a pixel, as a camera integrates over its pixel; 1 = point-sampled)")
    ap.add_argument("--width-mult", type=float, default=0.5)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--crop", default=None, choices=["garg", "eigen", "none"],
                    help="crop of the depth scores (default: savo.eval.infer.DENSE_CROP, KITTI's Garg crop)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seq-len", type=int, default=5, help="window length of the sequential presets")
    ap.add_argument("--sfm-seq-len", type=int, default=3, help="snippet length of sfmlearner")
    ap.add_argument("--chunks", type=int, default=1,
                    help="split each budget into this many slices and score the last checkpoint after each "
                         "(a learning curve: learn_curve.png)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a training option for every savo preset (repeatable)")
    ap.add_argument("--no-baselines", action="store_true", help="leave the baseline rows out")
    args = ap.parse_args()
    if args.chunks < 1 or args.supersample < 1 or (args.steps is not None and args.steps < 1):
        ap.error("--chunks, --supersample and --steps must be positive integers")
    try:
        worlds, per_world = training_worlds(args.seed, args.train_drives, args.train_worlds)
    except ValueError as e:
        ap.error(str(e))
    args.train_worlds = len(worlds)
    if args.minutes is None and args.steps is None:
        args.minutes = 10.0
    from savo.errors import ConfigError
    from savo.train.config import parse_overrides

    try:
        sets = parse_overrides(args.set)
    except ConfigError as e:
        ap.error(str(e))
    named_step = sets.get("lr_step", "0").strip() != "0"
    if args.steps is None and sets.get("lr_schedule", "").strip() == "final" and not named_step:
        ap.error("--set lr_schedule=final needs --steps (or --set lr_step=N): a budget in minutes does not say at "
                 "which step the last quarter begins")

    import torch

    from savo.util.atomic import atomic_write_text
    from savo.kitti import find_odometry_sequences, stream_poses
    from savo.prep import PrepConfig, prep
    from savo.synth import synthesize

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    data = Path(args.data) if args.data else out
    size = tuple(int(v) for v in args.size.split("x"))
    render_size = (size[0] * args.supersample, size[1] * args.supersample)
    synth, cache = data / "synth", data / "cache"
    synth_test = data / ("synth_test" if args.score_on == "heldout" else "synth_val")
    test_seed = args.seed + (1000 if args.score_on == "heldout" else 2000)
    if not (synth / "sequences").is_dir():
        render_training_drives(synth, worlds, per_world, args.frames, render_size, args.threads)
    recorded = json.loads((synth / "worlds.json").read_text()) if (synth / "worlds.json").is_file() else [args.seed]
    if recorded != worlds:
        ap.error(f"{synth} holds training drives of the worlds {recorded}, not {worlds}: "
                 "pass the --seed and --train-worlds it was rendered with, or another --data")
    if not (synth_test / "sequences").is_dir():  # another seed: other streets, never seen in training
        synthesize(out=synth_test, layout="odometry", drives=args.test_drives, frames=args.test_frames,
                   size=render_size, seed=test_seed, workers=args.threads, progress=False)
    train_streams = {s.sequence: s for s in find_odometry_sequences(synth)}
    test_streams = {s.sequence: s for s in find_odometry_sequences(synth_test)}
    train_names, test_names = sorted(train_streams), sorted(test_streams)
    if not (cache / "manifest.json").is_file():
        prep(PrepConfig(data_root=synth, layout="odometry", out=cache, split="train", seqs=tuple(train_names),
                        size=size, val_fraction=1.0 / len(train_names), min_flow=0.25, window=5,
                        seed=args.seed), progress=False)

    from savo.eval.infer import DENSE_CROP
    from savo.eval.run import depth_bands_table

    args.crop = args.crop or DENSE_CROP
    scorer = Scorer(test_streams, args.crop)
    rows = []
    turning = [heading_change_deg(scorer.gt_poses[n_]) for n_ in test_names]
    if not args.no_baselines:
        T_mean = mean_motion([stream_poses(train_streams[n_]) for n_ in train_names])
        rows.append(scorer.score("zero motion / constant depth", lambda s: (
            repeat_motion(np.eye(4), len(s.image_paths)), [np.ones_like(g) for g in scorer.gt_depths[s.sequence]])))
        rows.append(scorer.score("mean training motion", lambda s: (repeat_motion(T_mean, len(s.image_paths)), None)))

    budget = {"steps": args.steps // args.chunks} if args.steps else {"seconds": args.minutes * 60 / args.chunks}
    budgets = {}
    out.mkdir(parents=True, exist_ok=True)
    for preset in filter(None, args.presets.split(",")):
        slices = (train_reference(args, cache, scorer, size, budget) if preset == "reference"
                  else train_savo(args, preset, cache, out, scorer, budget))
        curve = []
        for steps, seconds, row in slices:
            d = row["depth"]
            curve.append({"steps": steps, "train_seconds": seconds, "ate5": row["ate5"], "abs_rel": d["abs_rel"],
                          "a1": d["a1"], "spearman": d["spearman"], "dir_err_deg": row["dir_err_deg"],
                          "dir_lift_drives": row["dir_lift_drives"], "yaw_gain_drives": row["yaw_gain_drives"],
                          "length_noise_drives": row["length_noise_drives"]})
            print(f"{preset}: {steps} steps in {seconds:.0f} s, 5-frame ATE {row['ate5']:.4f}, "
                  f"Abs Rel {d['abs_rel']:.3f}, δ<1.25 {d['a1']:.3f}, ρ {d['spearman']:+.2f}, "
                  f"direction {row['dir_err_deg']:.2f}° (lift {', '.join(f'{x:+.2f}' for x in row['dir_lift_drives'])}), "
                  f"yaw gain "
                  f"{', '.join(f'{g:.2f}' for g in row['yaw_gain_drives'])}, step-length jitter "
                  f"{', '.join(f'{j:.3f}' for j in row['length_noise_drives'])}", flush=True)
        rows.append(row)
        budgets[preset] = {"steps": steps, "seconds": seconds, "curve": curve}

    budget_text = (f"{args.steps} steps" if args.steps else f"{args.minutes:g} min") + " per preset"
    runs_text = ", ".join(f"{k}: {v['steps']} steps in {v['seconds']:.0f} s" for k, v in budgets.items())
    scored = "Held-out" if args.score_on == "heldout" else "Validation"
    lines = [f"{scored} synthetic drives {', '.join(test_names)} of seed {test_seed} ({args.test_frames} frames "
             f"each, total heading change {', '.join(f'{t:.0f}°' for t in turning)}; {size[0]}x{size[1]}, rendered at "
             f"{render_size[0]}x{render_size[1]}); training on drives {', '.join(train_names)} of {worlds_text(worlds, per_world)} "
             f"({args.frames} frames each); {budget_text} on {args.threads} CPU threads, "
             f"width {args.width_mult}, batch {args.batch}, windows of {args.seq_len} frames "
             f"({args.sfm_seq_len} for sfmlearner and the reference; sfmlearner's steps: the mean of its "
             "snippets)" + (f", {' '.join(args.set)}" if args.set else "")
             + (f"; {runs_text}" if runs_text else "") + ".",
             "",
             f"Depth: {args.crop} crop, cap 80 m, per-image median scaling; ATE per held-out drive in brackets.",
             "",
             "Direction: median angle between the predicted and the true step translation; lift: mean signed "
             "elevation of the predicted direction above the true one, per drive (savo.eval.pose.direction_bias_deg). "
             "Yaw gain: slope of the predicted on the true yaw of each step (1 = turns learned in full), per drive. "
             "Step-length jitter: std of the step-to-step change of log(predicted / true step length), per drive "
             "(0 = lengths right up to a slowly varying scale).",
             "",
             "| method | 5-frame ATE (m) | direction (°) (lift) | yaw gain | step-length jitter | Abs Rel | Sq Rel | RMSE | δ<1.25 "
             "| depth ρ |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        d = r["depth"]
        cells = ([f"{d[k]:.3f}" for k in ("abs_rel", "sq_rel", "rmse", "a1")] + [f"{d['spearman']:+.2f}"]
                 if d else [""] * 5)
        per_drive = ", ".join(f"{a:.4f}" for a in r["ate5_drives"])
        gain = ", ".join("" if np.isnan(g) else f"{round(g, 2) + 0.0:.2f}" for g in r["yaw_gain_drives"])  # no "-0.00"
        jitter = ("" if all(np.isnan(r["length_noise_drives"])) else
                  ", ".join("" if np.isnan(j) else f"{j:.3f}" for j in r["length_noise_drives"]))
        lift = ", ".join("" if np.isnan(x) else f"{round(x, 2) + 0.0:+.2f}" for x in r["dir_lift_drives"])
        lines.append(f"| {r['method']} | {r['ate5']:.4f} ({per_drive}) | {r['dir_err_deg']:.2f} ({lift}) | {gain} | {jitter} | "
                     + " | ".join(cells) + " |")
    banded = [(r["method"], r["depth"]["by_depth"]) for r in rows if r["depth"]]
    if banded:  # savo.eval.depth.abs_rel_by_depth
        lines += ["", depth_bands_table(banded)]
    table = "\n".join(lines)
    print(table)
    atomic_write_text(out / "learn.md", table + "\n")
    if any(len(b["curve"]) > 1 for b in budgets.values()):
        plot_curves(budgets, rows, out / "learn_curve.png")
    import record

    record.write(out / "learn.json", "learn", {"rows": rows, "budgets": budgets, "args": vars(args)})


if __name__ == "__main__":
    main()
