"""`savo demo`: synth → prep → train (``full``, ``sfmlearner``) → eval on one machine, on data it renders.

Each stage is the library call its subcommand makes; everything lands under
``--out`` and is reused by the next run (``--fresh`` starts over). The plan
(sizes, steps) is fixed on the first run and saved as ``plan.json``; the
report (``report.md``) holds the pose and depth tables, the trajectories, a
depth strip and the loss curves.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

from savo.util.atomic import atomic_write_text
from savo.errors import ConfigError
from savo.util.runtime import resolve_device
from savo.util.tables import DEPTH_COLUMNS, POSE_COLUMNS, Row, markdown_table

PRESETS = ("full", "sfmlearner")
SFM_SNIPPET = 3  # SfMLearner's 3-frame snippet
PLAN_VERSION = 6  # 5: shard format 2 (pixel-centre K); 6: fixed steps per tier, the seed in the plan


@dataclass(frozen=True)
class DemoPlan:
    """Sizes and budgets of one demo; sizes are (W, H) pixels, times in seconds."""

    minutes: float
    device: str
    train_drives: int
    train_frames: int
    test_frames: int
    render_size: Tuple[int, int]
    size: Tuple[int, int]
    width_mult: float
    batch_size: int
    seq_len: int
    lr: float
    steps: Dict[str, int]
    seed: int = 0
    version: int = PLAN_VERSION

    def describe(self) -> str:
        return (f"{self.train_drives} training drives of {self.train_frames} frames and a held-out sequence of "
                f"{self.test_frames} frames rendered at {self.render_size[0]}x{self.render_size[1]}; trained at "
                f"{self.size[0]}x{self.size[1]}, width x{self.width_mult}, batch {self.batch_size}, windows of "
                f"{self.seq_len} frames ({SFM_SNIPPET} for sfmlearner), lr {self.lr:g}, "
                + ", ".join(f"{k} {v} steps" for k, v in self.steps.items())
                + f", seed {self.seed}, on {self.device}, capped at {self.minutes:g} minutes")


#: Learning rate of the demo's narrow networks: at the paper's 2e-4, networks of width 0.25 pass through a phase
#: of inverted depth longer than a demo's budget, which 1e-3 shortens (docs/notes/regression-test.md).
DEMO_LR = 1e-3
#: Of the time --minutes leaves when a preset starts, the share its training may take (the rest: evaluation).
TRAIN_SHARE = 0.95


def _tier(minutes: float) -> dict:
    """Dataset and model sizes and the fixed training steps for a time budget (the smallest for CI-sized
    budgets). The default tier's steps take about 230 s (``full``) and 275 s (``sfmlearner``) on a 2-core
    CPU, the demo about nine minutes in all; bench/demo_seeds.py measures how its ranking holds across seeds.

    Windows of 3 frames: in the same minutes the sequential model gets about 1.7× the steps of
    5-frame windows, and at 400 steps of 5 frames its depth was still a near-constant map.
    """
    if minutes < 2:
        return dict(train_drives=2, train_frames=24, test_frames=20, render_size=(128, 40), size=(64, 32),
                    width_mult=0.125, batch_size=2, seq_len=3, lr=DEMO_LR, steps={"full": 12, "sfmlearner": 20})
    if minutes < 6:
        return dict(train_drives=3, train_frames=80, test_frames=60, render_size=(320, 96), size=(160, 48),
                    width_mult=0.25, batch_size=4, seq_len=3, lr=DEMO_LR, steps={"full": 300, "sfmlearner": 700})
    return dict(train_drives=4, train_frames=120, test_frames=100, render_size=(416, 128), size=(208, 64),
                width_mult=0.25, batch_size=4, seq_len=3, lr=DEMO_LR, steps={"full": 700, "sfmlearner": 1500})


def _window(seq_len: int, preset: str) -> int:
    """Frames per training window of ``preset``: SfMLearner's 3-frame snippet, else the plan's ``seq_len``."""
    return SFM_SNIPPET if preset == "sfmlearner" else seq_len


def make_plan(minutes: float, device: str, seed: int = 0) -> DemoPlan:
    """The plan of a budget: the tier's sizes and fixed steps (the same on every machine; ``minutes`` then
    only caps the training, see :func:`run_demo`)."""
    if not (minutes > 0 and math.isfinite(minutes)):
        raise ConfigError(f"--minutes {minutes} must be a positive number of minutes, e.g. 10.")
    return DemoPlan(minutes=float(minutes), device=device, seed=seed, **_tier(minutes))


def _load_or_make_plan(out: Path, minutes: float, device: str, seed: int) -> DemoPlan:
    path = out / "plan.json"
    if path.is_file():
        saved = json.loads(path.read_text())
        if saved.get("version") != PLAN_VERSION:
            raise ConfigError(f"{out} holds a demo planned by another savo version (plan version "
                              f"{saved.get('version')!r}, this savo writes {PLAN_VERSION}); add --fresh to start over.")
        if (saved.get("minutes"), saved.get("device"), saved.get("seed")) == (float(minutes), device, seed):
            saved["render_size"] = tuple(saved["render_size"])
            saved["size"] = tuple(saved["size"])
            return DemoPlan(**saved)
        raise ConfigError(f"{out} holds a demo made with another --minutes, --device or --seed "
                          f"({saved.get('minutes')} min on {saved.get('device')}, seed {saved.get('seed')}); add "
                          "--fresh to start over or give the same options again.")
    plan = make_plan(minutes, device, seed)
    atomic_write_text(path, json.dumps(asdict(plan), indent=2) + "\n")
    return plan


# --------------------------------------------------------------------------- stages
def _synth(root: Path, layout: str, drives: int, frames: int, size, seed: int, log) -> None:
    """Render unless a complete earlier rendering is there (synthesize renames each drive when whole)."""
    from savo.synth import synthesize

    marker = root / ".savo-demo-complete"
    if marker.is_file():
        log(f"synth: reusing {root}")
        return
    summary = synthesize(out=root, layout=layout, drives=drives, frames=frames, size=size, seed=seed,
                         overwrite=True)
    marker.write_text("complete\n")
    log(str(summary))


def _prep(plan: DemoPlan, data_root: Path, cache: Path, log) -> None:
    from savo.prep import PrepConfig, prep

    # every drive of the synthetic tree is a training drive, also the ones named like KITTI's test scenes
    config = PrepConfig(data_root=data_root, layout="raw", out=cache, split="train", size=plan.size,
                        flow="farneback", window=plan.seq_len, val_fraction=0.25, seed=plan.seed,
                        min_flow=0.5 if plan.size[0] >= 128 else 0.25, include_test_drives=True)
    log(str(prep(config)))


def _train(plan: DemoPlan, preset: str, cache: Path, run: Path, max_seconds: float, log):
    """Train ``preset`` to the plan's steps, or until ``max_seconds`` (the --minutes cap) have passed."""
    from savo.train.config import build_config
    from savo.train.trainer import train

    steps = plan.steps[preset]
    cli = dict(data=str(cache), out=str(run), ablation=preset, steps=steps, max_seconds=max_seconds,
               batch_size=plan.batch_size,
               seq_len=_window(plan.seq_len, preset), width_mult=plan.width_mult, lr=plan.lr,
               device=plan.device, seed=plan.seed, log_every=max(1, steps // 50), ckpt_every=max(1, steps // 4),
               val_every=max(1, steps // 4), val_batches=4, resume=(run / "config.json").is_file())
    overrides = [] if preset == "sfmlearner" else ["loss.intervals=[2,4]"]
    config = build_config(cli=cli, overrides=overrides)
    result = train(config)
    log(str(result))
    return result


def _checkpoint(run: Path) -> Path:
    """The run's last checkpoint (as bench/learn.py scores). The demo's validation split is one short
    drive, and `full`'s loss on it rises while its held-out depth improves (its best.pt, at a quarter
    of the steps, was still a constant map), so the lowest validation loss picks the wrong model."""
    ckpts = run / "checkpoints"
    for name in ("last.pt", "best.pt"):
        if (ckpts / name).is_file():
            return ckpts / name
    raise ConfigError(f"{run} has no checkpoint; run the demo again with --fresh.")


def _segment_lengths(gt: np.ndarray) -> Tuple[float, ...]:
    """KITTI-style segment lengths scaled to the held-out sequence: 10%..50% of its length, in metres."""
    steps = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    total = float(steps.sum())
    return tuple(round(total * f, 1) for f in (0.1, 0.2, 0.3, 0.4, 0.5)) if total > 1 else (1.0,)


def _depth_strip(path: Path, stream, depths: Dict[str, List[np.ndarray]], gt_dir: Path) -> None:
    """Rows: input frames, ground-truth depth, then each model's predicted depth (inverse depth shown)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    from savo.eval.infer import read_depth_png
    from savo.kitti import read_image

    n = len(stream.image_paths)
    picks = [int(i) for i in np.linspace(0, n - 1, 4)]
    rows = ["input", "ground truth"] + list(depths)
    fig = Figure(figsize=(3.2 * len(picks), 1.3 * len(rows)), dpi=100)
    for c, i in enumerate(picks):
        image = read_image(stream.image_paths[i])
        gt_file = gt_dir / stream.image_paths[i].name
        gt = read_depth_png(gt_file) if gt_file.is_file() else None
        panels = [image, gt] + [depths[k][i] for k in depths]
        for r, panel in enumerate(panels):
            ax = fig.add_subplot(len(rows), len(picks), r * len(picks) + c + 1)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.imshow(panel)
                ax.set_title(f"frame {i}", fontsize=8)
            elif panel is not None:
                inv = np.where(panel > 0, 1.0 / np.maximum(panel, 1e-3), 0.0)
                ax.imshow(inv, cmap="magma", vmin=0, vmax=np.percentile(inv[inv > 0], 95) if (inv > 0).any() else 1)
            if c == 0:
                ax.set_ylabel(rows[r], fontsize=8)
    fig.savefig(path, bbox_inches="tight")


def _pose_table(results: Dict[str, dict]) -> str:
    return markdown_table(POSE_COLUMNS, [Row(name, "savo", r) for name, r in results.items()], missing="–")


def _depth_table(results: Dict[str, dict]) -> str:
    return markdown_table(DEPTH_COLUMNS, [Row(name, "savo", r) for name, r in results.items()], first="model",
                          missing="–")


def run_demo(out: "Path | str" = "demo", minutes: float = 10.0, device: str = "auto", fresh: bool = False,
             progress: bool = True, threads: Optional[int] = None, seed: int = 0) -> str:
    """Run synth → prep → train (full, sfmlearner) → eval under ``out`` and return the report (Markdown).

    Each preset trains to the plan's fixed steps; ``minutes`` caps it: a preset may take
    :data:`TRAIN_SHARE` of what the budget has left, shared among the presets still to train, and the
    report says where a capped one stopped. ``seed``: the rendered worlds, the split and the training.
    ``threads``: torch's CPU threads (None: all cores; savo.util.runtime.set_threads).
    """
    from savo.util.runtime import set_threads

    set_threads(threads)
    out = Path(out)
    if fresh and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()

    def log(msg: str) -> None:
        if progress:
            print(msg, flush=True)

    device = resolve_device(device).type
    plan = _load_or_make_plan(out, minutes, device, seed)
    log(f"savo demo plan: {plan.describe()}")

    train_root, test_root, cache = out / "data" / "train_raw", out / "data" / "test_odometry", out / "cache"
    timings: Dict[str, float] = {}
    t0 = time.perf_counter()
    _synth(train_root, "raw", plan.train_drives, plan.train_frames, plan.render_size, plan.seed, log)
    _synth(test_root, "odometry", 1, plan.test_frames, plan.render_size, plan.seed + 1000, log)
    timings["synth"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    _prep(plan, train_root, cache, log)
    timings["prep"] = time.perf_counter() - t0

    runs, reached = {}, {}
    for i, preset in enumerate(PRESETS):
        t0 = time.perf_counter()
        left = plan.minutes * 60.0 - (t0 - started)
        runs[preset] = out / "runs" / preset
        result = _train(plan, preset, cache, runs[preset], max(1e-3, TRAIN_SHARE * left / (len(PRESETS) - i)), log)
        reached[preset] = int(result.steps)
        timings[f"train {preset}"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    scores = _evaluate(out, runs, test_root, device)
    timings["eval"] = time.perf_counter() - t0
    report = _report(plan, timings, time.perf_counter() - started, scores, reached)
    atomic_write_text(out / "report.md", report)
    return report


@dataclass
class _Scores:
    """What the report shows: the held-out sequence's length (frames), its segment lengths (m) and the pose
    and depth results by method."""

    frames: int
    lengths: Tuple[float, ...]
    pose: Dict[str, dict]
    depth: Dict[str, dict]


def _evaluate(out: Path, runs: Dict[str, Path], test_root: Path, device: str) -> _Scores:
    """Score both models, ORB and zero motion on the held-out sequence (pose) and the models' depth; write
    ``results/<method>/`` (``00.json``; ``depth.json`` for the models), ``trajectories.png`` and
    ``depth_strip.png`` under ``out``."""
    from savo.eval.infer import predict_stream, score_depths_on_stream
    from savo.eval.pose import align_umeyama, apply_alignment
    from savo.eval.run import evaluate_sequence, find_sequence, ground_truth, orb_baseline, plot_trajectories, \
        write_json, zero_motion
    from savo.kitti import read_poses

    stream = find_sequence(test_root, "00")
    gt = ground_truth(stream)
    lengths = _segment_lengths(gt)
    depth_dir = stream.root / "sequences" / stream.sequence / "depth_2"
    # one pass of each model over the sequence gives both its trajectory and its depths
    model_runs = {preset: predict_stream(_checkpoint(runs[preset]), stream, device=device, progress=False)
                  for preset in PRESETS}
    predictors = {preset: (lambda _stream, poses=poses: poses) for preset, (poses, _) in model_runs.items()}
    predictors.update({"orb": orb_baseline, "zero motion": zero_motion})
    pose_results, aligned = {}, {}
    for name, predictor in predictors.items():
        folder = out / "results" / name.replace(" ", "_")
        pose_results[name] = evaluate_sequence(stream, predictor, name, folder, align="sim3",
                                               segment_lengths=lengths)
        pred = read_poses(folder / f"pred_{stream.sequence}.txt")
        s, rot, t = align_umeyama(gt[:, :3, 3], pred[:, :3, 3], "sim3")
        aligned[name] = apply_alignment(pred, s, rot, t)
    plot_trajectories(out / "trajectories.png", gt, aligned, f"held-out sequence, {len(gt)} frames, sim3 alignment")
    depths = {preset: depth for preset, (_, depth) in model_runs.items()}
    depth_results = {preset: score_depths_on_stream(stream, depths[preset], depth_dir) for preset in PRESETS}
    for preset, result in depth_results.items():
        write_json(out / "results" / preset / "depth.json", result)
    _depth_strip(out / "depth_strip.png", stream, depths, depth_dir)
    return _Scores(len(gt), lengths, pose_results, depth_results)


def _report(plan: DemoPlan, timings: Dict[str, float], total: float, scores: _Scores,
            reached: Dict[str, int]) -> str:
    """The demo's report.md: plan, stage times, the pose and depth tables and the pictures."""
    capped = [f"{p} stopped at step {reached[p]} of {plan.steps[p]}" for p in PRESETS if reached[p] < plan.steps[p]]
    cap_note = ([f"The {plan.minutes:g}-minute cap cut the plan short: {'; '.join(capped)}. Give a larger "
                 "--minutes for the planned steps.", ""] if capped else [])
    lines = ["# savo demo report", "",
             f"Plan: {plan.describe()}.", "", *cap_note,
             "Stage times: " + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()) + f"; total {total:.0f} s "
             "(a re-run reuses what is there).", "",
             f"## Pose: held-out sequence ({scores.frames} frames, sim3 alignment; segments "
             f"{', '.join(map(str, scores.lengths))} m)",
             "", _pose_table(scores.pose), "",
             "![trajectories](trajectories.png)", "",
             "## Depth: held-out sequence against the rendered depth (Garg crop as on KITTI, per-image median "
             "scaling, cap 80 m)", "",
             _depth_table(scores.depth), "",
             "![input frames and predicted depth](depth_strip.png)", "",
             "## Loss curves", ""]
    for preset in PRESETS:
        lines.append(f"![{preset} loss curves](runs/{preset}/loss_curves.png)")
    lines += ["", "Artefacts: synthetic data in `data/`, shards in `cache/`, run folders in `runs/`, "
              "results JSON and trajectories in `results/`."]
    return "\n".join(lines) + "\n"
