"""``savo ablate``: train every preset once per seed under a wall-clock and/or step budget, score the snapshot
each budget ends at, and write the paper's two tables as mean ± spread over the seeds, the report's claims
(:mod:`savo.commands.claims`) and a plot. Spread = half the range of the seeds' values. How to run it and read it:
docs/ablation.md.

Under ``out``: ``<preset>/seed<k>/`` (a ``savo train`` run folder with ``checkpoints/at_minutes.pt`` and
``at_steps.pt``, the snapshots, and ``ablate_run.json``, the record that lets a rerun reuse or resume it),
``<preset>/seed<k>/eval_<budget>/`` (savo eval's ``<seq>.json``, ``pred_<seq>.txt``, ``trajectory_<seq>.png``,
``depth.json``), ``orb/``, ``tables.md``, ``tables.csv``, ``ablation.json``, ``ablation.png``.
It sits beside :mod:`savo.commands.demo` rather than in :mod:`savo.eval` because, like the demo, it trains.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from savo.commands.claims import claims_table, judge_all
from savo.errors import ConfigError, DataError, file_error
from savo.train.progress import NO_STEP_LIMIT
from savo.util.tables import DEPTH_COLUMNS as ALL_DEPTH_COLUMNS
from savo.util.tables import Row, is_number, markdown_table, tables_csv

#: The depth table's columns: those of the published tables and the report's Table I.
DEPTH_COLUMNS = tuple(c for c in ALL_DEPTH_COLUMNS if c[0] != "rmse_log")
POSE_METRICS = (("snippet_ate", "5-frame ATE"), ("ate", "ATE (m)"), ("t_err", "t_err (%)"),
                ("r_err", "r_err (°/100 m)"))
#: The budgets, in the order of the tables: the wall clock (``--minutes``), the step count (``--steps``).
BUDGETS = ("minutes", "steps")
#: The record's name, while a raised ``--minutes`` trains on, for the snapshot of the earlier wall-clock budget.
EARLIER_MINUTES = "earlier_minutes"
#: TrainConfig fields savo ablate sets itself, with the option that sets each.
OWN_FIELDS = {"steps": "--steps", "max_seconds": "--minutes", "epochs": "--steps", "seed": "--seeds",
              "threads": "--threads", "out": "--out", "ablation": "--presets", "resume": "(reruns resume)"}
REPORT = "Sequential Adversarial Learning report"


def _published_depth() -> List[Row]:
    keys = ("abs_rel", "sq_rel", "rmse", "a1", "a2", "a3")
    published = (("SfMLearner (Zhou et al. 2017), updated model", (0.183, 1.595, 6.709, 0.734, 0.902, 0.959)),
                 ("SfmLearner-Pytorch pretrained", (0.181, 1.341, 6.236, 0.733, 0.901, 0.964)),
                 ("SAVO (Li et al. 2019), as cited by later work", (0.150, 1.127, 5.564, 0.823, 0.936, 0.974)),
                 ("Monodepth2, mono 640×192", (0.115, 0.903, 4.863, 0.877, 0.959, 0.981)))
    rows = [Row(f"published: {name} [KITTI Eigen]", "published", dict(zip(keys, v))) for name, v in published]
    report_keys = ("abs_diff", "abs_rel", "sq_rel", "a1", "a2", "a3")
    report = (("SfmLearner", (5.12, 0.443, 4.24, 0.517, 0.765, 0.811)),
              ("+ flow code + LSTM", (4.74, 0.243, 2.27, 0.518, 0.761, 0.857)),
              ("+ flow code + LSTM + WGAN", (5.08, 0.259, 2.7, 0.519, 0.736, 0.83)),
              ("+ flow code + LSTM + PatchGAN", (4.50, 0.237, 2.25, 0.56, 0.775, 0.861)),
              ("+ flow code + WGAN", (5.361, 0.266, 3.0, 0.507, 0.717, 0.815)),
              ("+ flow code + LSTM + WGAN + trajectory", (4.089, 0.295, 2.18, 0.461, 0.706, 0.821)),
              ("+ flow code + LSTM + PatchGAN + trajectory", (4.874, 0.248, 2.55, 0.539, 0.745, 0.837)))
    rows += [Row(f"{REPORT}, Table I: {name} [KITTI]", "report", dict(zip(report_keys, v))) for name, v in report]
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
    report = (("SFMLearner", 0.006, 0.0054), ("B + flow + LSTM", 0.0048, 0.0046),
              ("B + flow + LSTM + WGAN", 0.0045, 0.0044), ("B + flow + LSTM + PatchGAN", 0.0041, 0.0037),
              ("B + flow + WGAN", 0.0052, 0.0050), ("B + flow + LSTM + WGAN + TC", 0.0039, 0.0037),
              ("B + flow + LSTM + PatchGAN + TC", 0.0034, 0.0031))
    rows += [Row(f"{REPORT}, Table II: {name} (ATE, protocol not stated) [KITTI]", "report",
                 {"snippet_ate_09": a, "snippet_ate_10": b}) for name, a, b in report]
    return rows


# --------------------------------------------------------------------------- options
def parse_presets(text: Optional[str]) -> List[str]:
    """Preset names from ``a,b`` (None: every preset); ConfigError for an unknown name."""
    from savo.train.presets import PRESETS, get_preset

    if not text:
        return list(PRESETS)
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise ConfigError(f"--presets {text!r} names no preset; write e.g. sfmlearner,full.")
    return [get_preset(n).name for n in dict.fromkeys(names)]


def parse_seeds(text: str) -> List[int]:
    """Seeds from ``0,1``; ConfigError naming ``--seeds`` for an empty list, a non-integer or a repeat."""
    items = [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise ConfigError(f"--seeds {text!r} names no seed; write whole numbers separated by commas, e.g. 0,1.")
    if not all(t.isdigit() for t in items):
        raise ConfigError(f"--seeds {text!r} is not a list of whole numbers from 0; write e.g. 0,1.")
    seeds = [int(t) for t in items]
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {text!r} names a seed twice; name each seed once, e.g. 0,1.")
    return seeds


def check_budgets(steps: Optional[int], minutes: Optional[float]) -> None:
    """ConfigError naming the option when neither budget is given or one is not positive."""
    if steps is None and minutes is None:
        raise ConfigError("savo ablate needs a budget: --minutes M (wall clock per preset and seed), --steps N, "
                          "or both.")
    if steps is not None and steps < 1:
        raise ConfigError(f"--steps {steps} is not a positive number of steps; pass e.g. --steps 1000.")
    if minutes is not None and not minutes > 0:
        raise ConfigError(f"--minutes {minutes} is not a positive number of minutes; pass e.g. --minutes 20.")


def jobs_threads(jobs: int, threads: Optional[int]) -> Tuple[int, int]:
    """(jobs, threads per job): threads default to the machine's threads (:func:`savo.util.runtime.resolve_threads`)
    // jobs; ConfigError when they oversubscribe the cores."""
    from savo.util.runtime import available_cores, check_threads, default_threads

    if threads is not None:
        check_threads(threads)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"--jobs {jobs} is not a positive number of trainings at once; pass e.g. --jobs 2.")
    cores = available_cores()
    if threads is None and default_threads() < jobs:
        raise ConfigError(f"--jobs {jobs} needs at least {jobs} threads and this machine gives savo "
                          f"{default_threads()} (OMP_NUM_THREADS or its cores); lower --jobs or raise the thread count.")
    per_job = threads if threads is not None else default_threads() // jobs
    if per_job < 1 or jobs * per_job > cores:
        raise ConfigError(f"--jobs {jobs} with {per_job} thread{'s' if per_job != 1 else ''} each needs "
                          f"{jobs * max(per_job, 1)} cores and savo has {cores} here; lower --jobs or --threads.")
    return jobs, per_job


def _check_overrides(overrides: Sequence[str]) -> None:
    from savo.train.config import parse_overrides

    for key in parse_overrides(overrides):
        if key in OWN_FIELDS:
            raise ConfigError(f"--set {key}=... is set by savo ablate itself; use {OWN_FIELDS[key]} instead.")


def budget_label(budget: str, steps: Optional[int], minutes: Optional[float]) -> str:
    return f"{minutes:g} minutes" if budget == "minutes" else f"{steps} steps"


# --------------------------------------------------------------------------- one run
@dataclass
class RunSpec:
    """One (preset, seed) training and its evaluations: what a worker process needs (picklable)."""

    preset: str
    seed: int
    run_dir: Path
    config: Any                          # the TrainConfig of the run (budget fields set per phase)
    steps: Optional[int]
    minutes: Optional[float]
    key: Dict[str, Any]                  # what must match for a rerun to reuse or resume the run
    budgets: Tuple[str, ...]             # the snapshots it needs, of BUDGETS
    eval_options: Dict[str, Any]
    threads: int
    progress: bool = False


def _record_path(spec: RunSpec) -> Path:
    return spec.run_dir / "ablate_run.json"


def _write_record(spec: RunSpec, snapshots: Dict[str, Any]) -> None:
    from savo.eval.run import write_json

    write_json(_record_path(spec), {"key": spec.key, "snapshots": snapshots})


def _open_record(spec: RunSpec) -> Dict[str, Any]:
    """The snapshots the run folder already has; a new record for a new folder; ConfigError for another run."""
    path, last = _record_path(spec), spec.run_dir / "checkpoints" / "last.pt"
    if not path.is_file():
        if last.is_file():
            raise file_error(spec.run_dir, "holds a training run savo ablate did not start",
                             fix="choose another --out or remove that folder", cls=ConfigError)
        _write_record(spec, {})
        return {}
    try:
        record = json.loads(path.read_text())
        saved, snapshots = record["key"], record["snapshots"]
    except (ValueError, KeyError, TypeError) as exc:
        raise file_error(path, f"is not a savo ablate record ({exc})", fix="remove that run folder to train it "
                         "again", cls=DataError) from exc
    if any(not RESOLVED_SINCE[n] <= set(saved.get(n) or {}) for n in RESOLVED_SINCE):
        raise file_error(spec.run_dir, "was trained by an earlier savo, whose record does not hold the networks' and "
                         "the loss's options as resolved (so its defaults cannot be compared)",
                         fix="remove that folder to train it again, or use another --out", cls=ConfigError)
    for name, was, now in _key_differences(_with_later_options(saved, spec.key), spec.key):
        if not (name == "minutes" and _raised(saved, spec)):
            raise file_error(spec.run_dir, f"was trained with {name} = {was!r}, not {now!r}",
                             fix="use another --out, or remove that folder to train it again", cls=ConfigError)
    if saved.get("minutes") != spec.key.get("minutes"):
        if set(snapshots) != set(spec.budgets):
            raise file_error(spec.run_dir, f"has not finished its run of --minutes {saved['minutes']:g}",
                             fix="finish it with that budget first, or remove that folder to train it again",
                             cls=ConfigError)
        snapshots[EARLIER_MINUTES] = snapshots.pop("minutes")  # the wall-clock phase trains on from it
    return snapshots


#: Fields that every record of resolved options holds (a record of an earlier savo, which kept only the typed
#: options, lacks them): the networks' and the loss's options that existed when the records began to hold them.
RESOLVED_SINCE = {"model": {"width_mult", "scales", "lstm_hidden", "input_norm"},
                  "loss": {"appearance", "smooth", "ssim_alpha", "mask_reg"}}


def _with_later_options(saved: Dict[str, Any], key: Dict[str, Any]) -> Dict[str, Any]:
    """``saved`` with the networks' and the loss's options of ``key`` that were added since it was written, at
    their defaults: a new option's default is the behaviour savo had before it (so a run of an earlier savo is
    the run of today's default), and a run asked for with another value differs from it by that field."""
    from dataclasses import fields

    from savo.train.config import LossWeights, ModelConfig

    filled = dict(saved)
    for name, cls in (("model", ModelConfig), ("loss", LossWeights)):
        defaults = {f.name: list(f.default) if isinstance(f.default, tuple) else f.default for f in fields(cls)}
        later = {k: defaults[k] for k in key[name] if k not in saved[name] and k in defaults}
        filled[name] = {**saved[name], **later}
    return filled


def _key_differences(saved: Dict[str, Any], key: Dict[str, Any]) -> List[Tuple[str, Any, Any]]:
    """(name, saved value, this run's value) of every entry that differs; a dict entry (``model``, ``loss``) by
    its own fields, named ``model.<field>``."""
    out = []
    for name in sorted(set(saved) | set(key)):
        was, now = saved.get(name), key.get(name)
        if isinstance(was, dict) and isinstance(now, dict):
            out += [(f"{name}.{k}", was.get(k), now.get(k)) for k in sorted(set(was) | set(now))
                    if was.get(k) != now.get(k)]
        elif was != now:
            out.append((name, was, now))
    return out


def _raised(saved: Dict[str, Any], spec: RunSpec) -> bool:
    """Whether ``spec`` only raises the wall-clock budget of the run recorded with ``saved`` (the learning-rate
    schedule of a ``--minutes`` run does not depend on the step count, so training on from the earlier
    snapshot is the same run as one given the larger budget at the start)."""
    before, now = saved.get("minutes"), spec.key.get("minutes")
    return before is not None and now is not None and now > before


def _train(spec: RunSpec, steps: int, seconds: Optional[float], resume: bool):
    from savo.train.trainer import train

    config = spec.config.replace(steps=steps, max_seconds=seconds, resume=resume)
    return train(config, progress=spec.progress)


def _snapshot(spec: RunSpec, snapshots: Dict[str, Any], budget: str, result, seconds: float, complete: bool) -> None:
    """Copy checkpoints/last.pt to checkpoints/at_<budget>.pt (atomic) and note its step and seconds."""
    from savo.util.atomic import atomic_path

    ckpt = spec.run_dir / "checkpoints"
    with atomic_path(ckpt / f"at_{budget}.pt") as tmp:
        shutil.copyfile(ckpt / "last.pt", tmp)
    snapshots[budget] = {"step": int(result.steps), "seconds": float(seconds), "seconds_complete": bool(complete)}


def train_run(spec: RunSpec) -> Dict[str, Dict[str, Any]]:
    """Train one (preset, seed) until it has every budget of ``spec``; ``{budget: {step, seconds, ...}}``.

    Phase A trains to whichever budget comes first (``steps=N, max_seconds=M·60``) and snapshots it; phase B
    resumes for the other (to N steps, or for M·60 minus phase A's seconds). A complete run is reused; an
    interrupted step phase resumes from last.pt (its seconds then count only the calls that finished:
    ``seconds_complete`` false); an interrupted wall-clock phase starts again from its start, since a
    checkpoint does not hold the seconds trained. A finished run given a larger ``--minutes`` trains on from
    its earlier wall-clock snapshot.
    """
    from savo.train.checkpoint import checkpoint_step

    snapshots = _open_record(spec)
    last = spec.run_dir / "checkpoints" / "last.pt"
    limit = spec.minutes * 60.0 if spec.minutes is not None else None
    if not snapshots:
        resume = last.is_file()
        if resume and limit is not None:
            shutil.rmtree(spec.run_dir)
            _write_record(spec, {})
            resume = False
        res = _train(spec, spec.steps or NO_STEP_LIMIT, limit, resume)
        if spec.steps is not None and res.steps >= spec.steps:
            _snapshot(spec, snapshots, "steps", res, res.seconds, complete=not resume)
            if limit is not None and res.seconds >= limit:  # the N-th step passed the clock: the same snapshot
                _snapshot(spec, snapshots, "minutes", res, res.seconds, complete=True)
        else:
            _snapshot(spec, snapshots, "minutes", res, res.seconds, complete=True)
        _write_record(spec, snapshots)
    if spec.steps is not None and "steps" not in snapshots:
        base = snapshots["minutes"]
        interrupted = checkpoint_step(last) != base["step"]
        res = _train(spec, spec.steps, None, True)
        _snapshot(spec, snapshots, "steps", res, base["seconds"] + res.seconds, complete=not interrupted)
        _write_record(spec, snapshots)
    if limit is not None and "minutes" not in snapshots:
        earlier = snapshots.pop(EARLIER_MINUTES, None)
        base, start = (earlier, "at_minutes.pt") if earlier is not None else (snapshots["steps"], "at_steps.pt")
        if checkpoint_step(last) != base["step"]:  # an interrupted wall-clock phase: again from its snapshot
            from savo.util.atomic import atomic_path

            with atomic_path(last) as tmp:
                shutil.copyfile(spec.run_dir / "checkpoints" / start, tmp)
        res = _train(spec, NO_STEP_LIMIT, limit - base["seconds"], True)
        _snapshot(spec, snapshots, "minutes", res, base["seconds"] + res.seconds, complete=base["seconds_complete"])
        _write_record(spec, snapshots)
    for budget in spec.budgets:
        path = spec.run_dir / "checkpoints" / f"at_{budget}.pt"
        if not path.is_file() or checkpoint_step(path) != snapshots[budget]["step"]:
            raise file_error(path, f"is missing or not at step {snapshots[budget]['step']} as "
                             f"{_record_path(spec).name} says", fix="remove that run folder to train it again")
    return {b: snapshots[b] for b in spec.budgets}


def _evaluate(checkpoint: Path, preset: str, eval_dir: Path, options: Dict[str, Any],
              progress: bool) -> Tuple[Dict[str, Dict[str, Any]], Optional[Dict[str, Any]]]:
    """Pose results per sequence and the depth result (None when no depth ground truth is at hand)."""
    from savo.eval import infer
    from savo.eval.depth import evaluate_depth_maps
    from savo.eval.run import evaluate_sequence, find_sequence, run_depth_eval, write_json
    from savo.kitti import stream_image_size

    system, source = infer.load(checkpoint, options["device"])
    pose, gts, preds = {}, [], []
    for seq in options["seqs"]:
        stream = find_sequence(options["test_root"], seq)
        depth_dir = None if options["split_file"] else infer.dense_depth_dir(stream)
        run = infer.run_system(system, source, stream.image_paths, want_depth=depth_dir is not None,
                               progress=progress)
        pose[seq] = evaluate_sequence(stream, lambda s: run.poses, preset, eval_dir, options["align"],
                                      options["lengths"])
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


def evaluate_snapshot(spec: RunSpec, budget: str) -> Dict[str, Any]:
    """``{"pose": {seq: result}, "depth": result or None}`` of ``at_<budget>.pt``, in ``eval_<budget>/``.

    Reused when ``eval_<budget>/evaluated.json`` names this very snapshot (size, modification time) and options.
    """
    from savo.eval.run import write_json

    checkpoint = spec.run_dir / "checkpoints" / f"at_{budget}.pt"
    eval_dir = spec.run_dir / f"eval_{budget}"
    stat = checkpoint.stat()
    identity = {"checkpoint": checkpoint.name, "bytes": stat.st_size, "mtime_ns": stat.st_mtime_ns,
                "options": {k: v for k, v in spec.eval_options.items() if k != "device"}}
    marker = eval_dir / "evaluated.json"
    if marker.is_file():
        done = json.loads(marker.read_text())
        files = [eval_dir / f"{s}.json" for s in spec.eval_options["seqs"]]
        files += [eval_dir / "depth.json"] if done.get("depth") else []
        if {k: done.get(k) for k in identity} == identity and all(f.is_file() for f in files):
            pose = {s: json.loads((eval_dir / f"{s}.json").read_text()) for s in spec.eval_options["seqs"]}
            depth = json.loads((eval_dir / "depth.json").read_text()) if done["depth"] else None
            return {"pose": pose, "depth": depth}
        marker.unlink()
    (eval_dir / "depth.json").unlink(missing_ok=True)
    pose, depth = _evaluate(checkpoint, spec.preset, eval_dir, spec.eval_options, spec.progress)
    write_json(marker, {**identity, "depth": depth is not None})
    return {"pose": pose, "depth": depth}


def run_one(spec: RunSpec) -> Dict[str, Any]:
    """Train and evaluate one (preset, seed) (the worker of ``--jobs``): ``{budget: {step, seconds, pose, depth}}``."""
    from savo.util.runtime import set_threads

    set_threads(spec.threads)
    snapshots = train_run(spec)
    return {b: {**snapshots[b], **evaluate_snapshot(spec, b)} for b in spec.budgets}


def run_all(specs: Sequence[RunSpec], jobs: int, progress: bool) -> List[Dict[str, Any]]:
    """:func:`run_one` of every spec, ``jobs`` at once in spawned processes (in this one for 1), in order."""
    from tqdm import tqdm

    results: List[Optional[Dict[str, Any]]] = [None] * len(specs)
    with tqdm(total=len(specs), desc="ablate runs", unit="run", disable=not progress, dynamic_ncols=True) as bar:
        if jobs == 1:
            for i, spec in enumerate(specs):
                bar.set_postfix_str(f"{spec.preset} seed {spec.seed}")
                results[i] = run_one(spec)
                bar.update(1)
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor, as_completed

            with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
                futures = {pool.submit(run_one, spec): i for i, spec in enumerate(specs)}
                try:
                    for future in as_completed(futures):
                        results[futures[future]] = future.result()
                        bar.update(1)
                except BaseException:  # a failed run stops the ones not started yet
                    for future in futures:
                        future.cancel()
                    raise
    return [r for r in results if r is not None]


# --------------------------------------------------------------------------- statistics and tables
def run_values(pose: Dict[str, Dict[str, Any]], depth: Optional[Dict[str, Any]]) -> Dict[str, Any]:
    """One run's metrics by table key: ``<metric>_<seq>`` for pose (5-frame ATE: its mean), depth's own keys."""
    values = {f"snippet_ate_{s}": r.get("snippet_ate_mean") for s, r in pose.items()}
    values.update({f"{k}_{s}": r.get(k) for s, r in pose.items() for k in ("ate", "t_err", "r_err")})
    values.update({k: (depth or {}).get(k) for k, _ in DEPTH_COLUMNS})
    return values


def mean_spread(values: Sequence[Any]) -> Tuple[Optional[float], Optional[float]]:
    """(mean, half the range) of the seeds' values; (None, None) when any of them is missing; the spread is
    None for a single seed (not measured)."""
    if not values or not all(is_number(v) for v in values):
        return None, None
    return sum(values) / len(values), (max(values) - min(values)) / 2 if len(values) > 1 else None


def preset_stats(runs: Sequence[Dict[str, Any]], budget: str, presets: Sequence[str]):
    """``{preset: {key: (mean, spread)}}`` over the seeds of ``runs`` (rows of ablation.json) at ``budget``."""
    stats = {}
    for preset in presets:
        mine = [r for r in runs if r["preset"] == preset and r["budget"] == budget]
        per_run = [run_values(r["pose"], r["depth"]) for r in mine]
        keys = list(per_run[0]) if per_run else []
        stats[preset] = {k: mean_spread([v[k] for v in per_run]) for k in keys}
    return stats


def pose_columns(seqs: Sequence[str]) -> List[Tuple[str, str]]:
    """Column (key, heading) pairs of the pose table for the test sequences."""
    return [(f"{m}_{s}", f"{h} {s}") for s in seqs for m, h in POSE_METRICS]


def _stat_row(preset: str, stats: Dict[str, Tuple[Optional[float], Optional[float]]]) -> Row:
    return Row(preset, "savo", {k: m for k, (m, _) in stats.items()}, spread={k: s for k, (_, s) in stats.items()})


def _seed_line(preset: str, runs: Sequence[Dict[str, Any]], budget: str) -> str:
    """``- preset: seed 0: 1234, seed 1: 1250`` (steps reached, minutes budget) or ``...: 61.2 s`` (seconds taken;
    ``≥`` where an interrupted step phase lost the seconds of its cut call)."""
    mine = [r for r in runs if r["preset"] == preset and r["budget"] == budget]
    if budget == "minutes":
        return f"- {preset}: " + ", ".join(f"seed {r['seed']}: {r['steps']}" for r in mine)
    return f"- {preset}: " + ", ".join(f"seed {r['seed']}: {'≥ ' if not r['seconds_complete'] else ''}"
                                       f"{r['seconds']:.1f} s" for r in mine)


def plot_ablation(path: Path, runs: Sequence[Dict[str, Any]], budgets: Sequence[str], labels: Dict[str, str],
                  presets: Sequence[str], seqs: Sequence[str]) -> None:
    """ablation.png: a row of panels per budget, one panel per headline metric (5-frame ATE of each test
    sequence, Abs Rel, δ<1.25), presets on x, each seed's value a point and the mean a bar (atomic)."""
    import io

    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    from savo.util.atomic import atomic_write_bytes

    metrics = [(f"snippet_ate_{s}", f"5-frame ATE {s}") for s in seqs] + [("abs_rel", "Abs Rel"), ("a1", "δ<1.25")]
    values = [run_values(run["pose"], run["depth"]) for run in runs]
    metrics = [(k, t) for k, t in metrics if any(is_number(v.get(k)) for v in values)]  # no depth: no depth panels
    fig = Figure(figsize=(3.2 * len(metrics), 2.8 * len(budgets)), dpi=100)
    x = list(range(len(presets)))
    for r, budget in enumerate(budgets):
        for c, (key, title) in enumerate(metrics):
            ax = fig.add_subplot(len(budgets), len(metrics), r * len(metrics) + c + 1)
            for i, preset in enumerate(presets):
                mine = [(run["seed"], run_values(run["pose"], run["depth"]).get(key)) for run in runs
                        if run["preset"] == preset and run["budget"] == budget]
                points = [(seed, v) for seed, v in mine if is_number(v)]
                if points:
                    ax.bar(i, sum(v for _, v in points) / len(points), width=0.6, color="C0", alpha=0.35)
                    offsets = [0.0] if len(points) == 1 else [-0.15 + 0.3 * j / (len(points) - 1)
                                                              for j in range(len(points))]
                    ax.plot([i + o for o in offsets], [v for _, v in points], "k.", ms=6)
            ax.set_xticks(x)
            ax.set_xticklabels(presets, rotation=60, ha="right", fontsize=7)
            ax.set_title(f"{title}, {labels[budget]}", fontsize=9)
            ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())


# --------------------------------------------------------------------------- the command
def _check_base(base, minutes: Optional[float]) -> None:
    """ConfigError for training options savo ablate cannot budget: epochs, or a step-dependent schedule with
    --minutes."""
    if base.epochs is not None:
        raise ConfigError(f"--config sets epochs = {base.epochs}; savo ablate's step budget is --steps, so drop it.")
    if minutes is not None and (base.lr_schedule == "cosine" or (base.lr_schedule in ("step", "final")
                                                                 and not base.lr_step)):
        raise ConfigError(f"--minutes needs a learning-rate schedule that does not depend on the step count, and "
                          f"lr_schedule {base.lr_schedule!r} without lr_step does; pass --set lr_step=N, or "
                          "--set lr_schedule=constant, or --steps alone.")


def _run_spec(base, preset: str, seed: int, out: Path, steps, minutes, budgets, eval_options, jobs: int,
              threads: int, progress: bool) -> "RunSpec":
    """The RunSpec of one (preset, seed): its run folder, configuration and the key its reruns must match."""
    from savo.train.builders import make_loss_weights, make_model_config
    from savo.train.config import MIN_SIZE, dataclass_dict

    run_dir = out / preset / f"seed{seed}"
    config = base.replace(ablation=preset, seed=seed, out=str(run_dir), threads=threads, epochs=None)
    key = {k: v for k, v in dataclass_dict(config).items() if k not in OWN_FIELDS}
    # the networks and the loss as this savo resolves them, defaults included, so a folder trained under other
    # defaults is not reused (the image size is the key's own "size", the shards' when None)
    model = dataclass_dict(make_model_config(config, (MIN_SIZE, MIN_SIZE)))
    key["model"] = {k: v for k, v in model.items() if k != "size"}
    key["loss"] = dataclass_dict(make_loss_weights(config))
    key.update({"preset": preset, "seed": seed, "steps": steps, "minutes": minutes})
    if minutes is not None:  # the wall clock depends on what shares the cores
        key.update({"jobs": jobs, "threads": threads})
    return RunSpec(preset, seed, run_dir, config, steps, minutes, key, budgets, eval_options, threads,
                   progress=progress)


def run_ablate_command(*, data: Optional[Path] = None, out: Optional[Path] = None, steps: Optional[int] = None,
                       minutes: Optional[float] = None, test_root: Optional[Path] = None, seqs: str = "09,10",
                       presets: Optional[str] = None, device: str = "auto", seeds: str = "0",
                       batch_size: Optional[int] = None, seq_len: Optional[int] = None,
                       width_mult: Optional[float] = None, size: Optional[Tuple[int, int]] = None,
                       config_file: Optional[Path] = None, overrides: Sequence[str] = (),
                       split_file: Optional[Path] = None, depth_root: Optional[Path] = None, align: str = "sim3",
                       segment_lengths: Optional[str] = None, orb: bool = True, progress: bool = True,
                       jobs: int = 1, threads: Optional[int] = None, command_line: Optional[str] = None) -> str:
    """Body of ``savo ablate``: train, evaluate, write the outputs and return the tables (module docstring).

    ``jobs`` trainings run at once, each with ``threads`` torch threads (None: the machine's threads // jobs).
    ``command_line`` is recorded in ablation.json as given.
    """
    from savo.util.runtime import set_threads

    jobs, threads = jobs_threads(jobs, threads)
    set_threads(threads)
    from savo.eval.depth import check_split_frames, parse_split_file
    from savo.eval.run import evaluate_sequence, find_sequence, orb_baseline, parse_lengths, write_json
    from savo.prep.config import parse_seqs
    from savo.train.config import build_config

    if data is None or out is None:
        raise ConfigError("savo ablate needs --data (a prep output folder) and --out (the results folder).")
    if test_root is None:
        raise ConfigError("savo ablate needs --test-root, the odometry tree holding the test sequences --seqs.")
    seed_list = parse_seeds(seeds)
    check_budgets(steps, minutes)
    _check_overrides(overrides)
    names = parse_presets(presets)
    lengths = parse_lengths(segment_lengths)
    seq_names = list(parse_seqs(seqs) or ())
    if not seq_names:
        raise ConfigError(f"--seqs {seqs!r} names no sequence; write e.g. 09,10.")
    streams = [find_sequence(test_root, s) for s in seq_names]  # fail before any training
    if split_file is not None:
        depth_root = depth_root or test_root
        check_split_frames(depth_root, parse_split_file(split_file), split_file)
    out = Path(out)
    budgets = tuple(b for b in BUDGETS if (minutes if b == "minutes" else steps) is not None)
    base = build_config(cli={"data": Path(data).absolute(), "out": out, "steps": steps, "device": device,
                             "batch_size": batch_size, "seq_len": seq_len, "width_mult": width_mult, "size": size},
                        config_file=config_file, overrides=overrides)
    _check_base(base, minutes)
    eval_options = {"device": device, "test_root": str(test_root), "seqs": seq_names, "align": align,
                    "lengths": list(lengths), "split_file": str(split_file) if split_file else None,
                    "depth_root": str(depth_root) if depth_root else None}
    specs = [_run_spec(base, preset, seed, out, steps, minutes, budgets, eval_options, jobs, threads,
                       progress and jobs == 1) for preset in names for seed in seed_list]
    results = run_all(specs, jobs, progress)

    runs = [{"preset": s.preset, "seed": s.seed, "budget": b, "steps": r[b]["step"], "seconds": r[b]["seconds"],
             "seconds_complete": r[b]["seconds_complete"], "checkpoint": str(s.run_dir / "checkpoints" / f"at_{b}.pt"),
             "pose": r[b]["pose"], "depth": r[b]["depth"]} for b in budgets for s, r in zip(specs, results)]
    orb_results = ({s.sequence: evaluate_sequence(s, orb_baseline, "orb", out / "orb", align, lengths)
                    for s in streams} if orb else {})
    labels = {b: budget_label(b, steps, minutes) for b in budgets}
    stats = {b: preset_stats(runs, b, names) for b in budgets}
    claims = {b: judge_all(stats[b], seq_names, len(seed_list)) for b in budgets}
    markdown, tables = _tables_markdown(names, seed_list, budgets, labels, stats, runs, claims, orb_results,
                                        seq_names, test_root, align, split_file, jobs, threads)
    out.mkdir(parents=True, exist_ok=True)
    from savo.util.atomic import atomic_write_bytes

    atomic_write_bytes(out / "tables.md", markdown.encode())
    atomic_write_bytes(out / "tables.csv", tables_csv(tables).encode())
    plot_ablation(out / "ablation.png", runs, budgets, labels, names, seq_names)
    write_json(out / "ablation.json", {
        "command": command_line, "presets": names, "seeds": seed_list, "steps": steps, "minutes": minutes,
        "jobs": jobs, "threads": threads, "device": device, "test_sequences": seq_names, "runs": runs,
        "orb": orb_results,
        "summary": {b: {p: {k: {"mean": m, "spread": s} for k, (m, s) in stats[b][p].items()} for p in names}
                    for b in budgets},
        "claims": claims})
    written = ", ".join(str(out / f) for f in ("tables.md", "tables.csv", "ablation.json", "ablation.png"))
    return markdown + f"\nwrote {written}"


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'s' if n != 1 else ''}"


def _tables_markdown(names, seed_list, budgets, labels, stats, runs, claims, orb_results, seq_names, test_root,
                     align, split_file, jobs, threads):
    """(tables.md's text, the tables of tables.csv)."""
    from savo.eval.infer import DENSE_CROP

    depth_measured = any(r["depth"] is not None for r in runs)
    depth_note = ("Eigen split, LiDAR ground truth, Garg crop" if split_file else
                  f"dense ground-truth depth of the test sequences, {DENSE_CROP.capitalize()} crop")
    seeds_text = ", ".join(str(s) for s in seed_list)
    orb_row = ([Row("ORB monocular VO (baseline)", "baseline", run_values(orb_results, None))]
               if orb_results else [])
    kitti = bool({"09", "10"} & set(seq_names))
    columns = pose_columns(seq_names)
    text = [f"# savo ablate: {_count(len(names), 'preset')} × {_count(len(seed_list), 'seed')} ({seeds_text}), "
            + " and ".join(labels[b] for b in budgets) + f"; {_count(jobs, 'job')} at once, "
            f"{_count(threads, 'thread')} each",
            "",
            f"savo's rows: mean ± spread over seeds {seeds_text}, spread = half the range of the seeds' values. "
            "Bold: the best mean of a column, only where its interval (mean ± spread) is disjoint from every other "
            "measured row's (savo's rows and the ORB baseline, which has no spread). Reference rows are published "
            f"KITTI numbers and the tables of the {REPORT} (\"Sequential Adversarial Learning for Self-Supervised "
            "Deep Visual Odometry\"), printed as given; their ± is the published std over snippets.", ""]
    tables = []
    for b in budgets:
        where = "wall clock per preset and seed, per process" if b == "minutes" else "the same step count"
        depth_rows = [_stat_row(p, stats[b][p]) for p in names] if depth_measured else []
        pose_rows = [_stat_row(p, {k: stats[b][p][k] for k, _ in columns}) for p in names] + orb_row
        pose_reference = _published_pose() if kitti else []
        tables += [(f"depth_{b}", list(DEPTH_COLUMNS), depth_rows + _published_depth()),
                   (f"pose_{b}", columns, pose_rows + pose_reference)]
        text += [f"## At {labels[b]} ({where})", "",
                 f"### Depth ({depth_note}; median scaling, cap 80 m; mean ± spread over seeds)", "",
                 markdown_table(list(DEPTH_COLUMNS), depth_rows + _published_depth(), mark_best=True), ""]
        if not depth_measured:
            text += ["No depth ground truth: pass --split-file for the Eigen protocol.", ""]
        text += [f"### Pose (odometry {', '.join(seq_names)} of {test_root}; {align} alignment for ATE, t_err, "
                 "r_err; 5-frame ATE with its own per-snippet scale; mean ± spread over seeds)", "",
                 markdown_table(columns, pose_rows + pose_reference, mark_best=True), "",
                 f"{'Steps reached in' if b == 'minutes' else 'Seconds taken for'} {labels[b]}:", ""]
        text += [_seed_line(p, runs, b) for p in names]
        text += ["", f"### The report's claims at {labels[b]}", "",
                 "Holds: better by more than the spreads together (the intervals are disjoint in the claimed "
                 "direction); does not hold: the same the other way; within noise: the intervals overlap.", "",
                 claims_table(claims[b]), ""]
    if not kitti:
        reference = _published_pose()
        tables.append(("pose_reference", pose_columns(["09", "10"]), reference))
        text += ["## Pose, published (KITTI 09 / 10; not comparable with other sequences)", "",
                 markdown_table(pose_columns(["09", "10"]), reference, mark_best=True), ""]
    return "\n".join(text), tables
