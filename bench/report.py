"""Turn the benchmarks' JSON records into the README's results tables and docs/results.md.

    python bench/report.py                                  # regenerate both from docs/results/*.json
    python bench/report.py --collect bench_model.json ...   # copy records into docs/results/, then regenerate
    python bench/report.py --collect runs/ablate/ablation.json               # savo ablate's record
    python bench/report.py --check                          # exit 1 if README.md or docs/results.md is not what
                                                            # the records give

A record is what a benchmark writes with ``--json`` (or into its ``--out`` folder: learn.json, road.json,
synth_stats.json, oracle.json): ``{"bench": NAME, "command": ..., "machine": ..., ...}`` (bench/record.py).
``savo ablate``'s ablation.json is collected as the record of ``ablate``; a JSON without its command needs
``--command`` naming the command that wrote it. ``--collect`` replaces every record of the benchmarks it is given (several records of
one benchmark, e.g. two bench/learn.py runs made side by side, are collected together and shown as one
table). The README holds the tables between its marker lines

    <!-- results:NAME -->
    <!-- /results:NAME -->

and nothing there when no record of NAME exists; a docs/*.md page with such markers gets the whole section
(every table of the benchmark), and docs/results.md then links to that page in place of the section; it
holds every other benchmark's tables. Every table names the command that produced it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

ROOT = Path(__file__).resolve().parent.parent
RESULTS = Path("docs") / "results"
RESULTS_PAGE = Path("docs") / "results.md"
README = Path("README.md")
MARK_OPEN, MARK_CLOSE = "<!-- results:{} -->", "<!-- /results:{} -->"

Record = Dict[str, Any]


# --------------------------------------------------------------------------- formatting
def num(value: Any, digits: int = 3, signed: bool = False) -> str:
    """A number with ``digits`` decimals ('' for None or NaN; ``signed``: always a sign)."""
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return ""
    value = round(value, digits) + 0.0  # no "-0.000"
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


def table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def size_text(size: Any) -> str:
    return f"{size[0]}×{size[1]}" if isinstance(size, (list, tuple)) else str(size).replace("x", "×")


def machine_text(records: Sequence[Record], timing: bool) -> str:
    """One sentence on the machine(s) the records were measured on and, for ``timing`` records, its load
    average and whether other jobs shared it."""
    parts = []
    for r in records:
        if "machine" not in r:  # a record that does not say (savo ablate's names its jobs and threads instead)
            continue
        m = r["machine"]
        load = [v for v in (m.get("load_before", [None])[0], m.get("load_after", [None])[0]) if v is not None]
        text = f"{m.get('cores', '?')} cores ({m.get('cpu', 'unknown CPU')})"
        if m.get("torch"):
            text += f", torch {m['torch']}"
        if load and timing:
            cores = m.get("cores") or 1
            busy = max(load) > 0.5 * cores
            text += (f", load average {' → '.join(f'{v:.1f}' for v in load)}"
                     + (": a machine shared with other jobs, so read the ratios measured side by side, not the "
                        "absolute times" if busy else ""))
        if text not in parts:
            parts.append(text)
    return ("Measured on " + "; ".join(parts) + ".") if parts else ""


def commands_text(records: Sequence[Record]) -> str:
    """The command of each record, as a line (one record) or a numbered list."""
    if len(records) == 1:
        return f"`{records[0]['command']}`"
    return "\n".join(f"{i}. `{r['command']}`" for i, r in enumerate(records, 1))


# --------------------------------------------------------------------------- one renderer a benchmark
def render_synth(records: Sequence[Record]) -> List[str]:
    r = records[0]
    rows = [(f"render {size_text(x['size'])} ({x['frames']} frames, one process)",
             f"{x['frames_per_s']:.1f} frames/s ({x['frames_per_cpu_s']:.1f} by CPU time)") for x in r["render"]]
    synth = {x["workers"]: x for x in r.get("synthesize", [])}
    if synth:
        one = synth.get(1)
        for w, x in sorted(synth.items()):
            extra = f" ({one['seconds'] / x['seconds']:.2f}× 1 worker's speed)" if one and w != 1 else ""
            rows.append((f"`savo synth` raw 416×128, {x['frames']} frames with depth, LiDAR, OXTS, {w} worker(s)",
                         f"{x['seconds']:.1f} s{extra}"))
    return [table(["what", "speed"], rows)]


def render_synth_stats(records: Sequence[Record]) -> List[str]:
    r = records[0]
    rows = []
    for label, s in r["stats"].items():
        ate = s.get("mean_motion_ate5")
        drives = s.get("mean_motion_ate5_drives") or []
        ate_text = "" if ate is None else num(ate, 4) + (
            f" ({', '.join(num(a, 4) for a in drives)})" if 1 < len(drives) <= 4 else "")
        rows.append((label, s["frames"], f"{s['speed_mean']:.1f} / {s['speed_max']:.1f}",
                     f"{100 * s['static_share']:.0f} %", f"{s['acc_max']:.1f}",
                     f"{s['yaw_mean']:.2f} / {s['yaw_max']:.2f}", f"{s['turning_per_100']:.0f}",
                     f"{s['pitch_change_max']:.2f}", ate_text))
    for label, ate in r.get("published_mean_motion_ate5", {}).items():
        rows.append((f"{label}, published", "", "", "", "", "", "", "", num(ate, 3)))
    return [table(["set", "frames", "speed mean / max (m/s)", "standstill", "largest acceleration (m/s²)",
                   "yaw mean / max (°/frame, absolute)", "turning per 100 frames (°)",
                   "largest pitch change (°/frame)",
                   "mean-motion 5-frame ATE (m)"], rows)]


def render_ceiling(records: Sequence[Record]) -> List[str]:
    out = []
    main = []
    for r in records:
        main.append((size_text(r["size"]), r["intrinsics"], num(r["direction_error_deg"], 2),
                     num(r["yaw_bias_deg"], 2, True), num(r["ate5_optimum"], 4), num(r["ate5_mean_motion"], 4),
                     num(r["ate5_zero_motion"], 4), num(r["l1_true_pose"], 3),
                     f"{num(r['raise_pct'], 1, True)} % ({num(r['raise_sideways_pct'], 1, True)} %, "
                     f"{num(r['raise_vertical_pct'], 1, True)} %)"))
    out.append(table(["size", "K", "direction error of the optimum (°)", "its signed yaw (°)",
                      "5-frame ATE: optimum", "mean training motion", "zero motion", "mean L1, true pose",
                      f"L1 raise, translation turned {records[0]['turn_deg']:g}° (sideways, vertical)"], main))
    r = records[0]
    bands = [b for b in r["depth_bands"] if b["pixels"] > 0]
    if bands:
        pix = sum(b["pixels"] for b in bands)
        floor = sum(b["floor"] for b in bands)
        rise = sum(b["turned"] - b["floor"] for b in bands)
        out.append(table(["true depth (m)", "pixels", "share of the floor", "share of the raise",
                          "raise within the band"],
                         [(band_text(b["depth_m"]), f"{100 * b['pixels'] / pix:.1f} %",
                           f"{100 * b['floor'] / floor:.1f} %", f"{100 * (b['turned'] - b['floor']) / rise:.1f} %",
                           f"{num(100 * (b['turned'] / b['floor'] - 1), 1, True)} %") for b in bands]))
    steps = [b for b in r.get("step_bands", []) if b.get("pairs")]
    if steps:
        out.append(table(["step length (m a frame)", "pairs", "mean L1, true pose", "raise, turned",
                          "direction error of the optimum (°)"],
                         [(band_text(b["step_m"]), int(b["pairs"]), num(b["floor"] / b["pixels"], 3),
                           f"{num(100 * (b['turned'] / b['floor'] - 1), 1, True)} %",
                           num(b["direction_error_deg"], 2)) for b in steps]))
    return out


def band_text(band: Sequence[Optional[float]]) -> str:
    lo, hi = band
    return f"over {lo:g}" if hi is None else f"{lo:g}–{hi:g}"


def render_road(records: Sequence[Record]) -> List[str]:
    rows = []
    for f in records[0]["rows"]:
        if not f.get("pairs"):
            rows.append((f["frames"], f.get("depth", ""), 0, "", "", "", "", ""))
            continue
        rows.append((f["frames"], f["depth"], f["pairs"], f"{f['mean_step_m']:.2f}",
                     f"{num(f['raise_pct'], 1, True)} % ({num(f['raise_side_pct'], 1, True)} %, "
                     f"{num(f['raise_vertical_pct'], 1, True)} %)", f"{f['brightness_change_pct']:.2f} %",
                     f"{num(f['raise_matched_pct'], 1, True)} %", f"{f['direction_error_deg']:.2f}"))
    args = records[0].get("args", {})
    turn = args.get("turn", 1.0)
    return [table(["frames", "road depth", "pairs", "mean step (m)",
                   f"lane's L1 raise, translation turned {turn:g}° (sideways, vertical)",
                   "brightness change a frame", "raise, brightness matched", "direction error of the L1 optimum (°)"],
                  rows)]


def render_prep(records: Sequence[Record]) -> List[str]:
    r = records[0]
    rows = [(x["flow"], x["workers"], f"{x['bound_fps']:.1f}", f"{x['prep_fps']:.1f}", f"{x['command_fps']:.1f}",
             f"{x['prep_over_bound']:.2f}×", f"{x['command_over_bound']:.2f}×",
             f"{x['loky_command_over_bound']:.2f}×")
            for x in r["rows"]]
    out = [table(["flow", "workers", "bound (frames/s)", "`prep()` (frames/s)", "`savo prep` command (frames/s)",
                  "`prep()` time / bound", "command time / bound", "command with `--backend loky` / bound"], rows)]
    speedups = []
    for flow in dict.fromkeys(x["flow"] for x in r["rows"]):
        by_w = {x["workers"]: x for x in r["rows"] if x["flow"] == flow}
        if 1 in by_w and len(by_w) > 1:
            w = max(by_w)
            speedups.append(f"{flow} {by_w[w]['command_fps'] / by_w[1]['command_fps']:.2f}×")
    if speedups:
        out[0] += f"\n\nSpeed-up of the command from 1 to {w} workers: " + ", ".join(speedups) + "."
    return out


def render_loader(records: Sequence[Record]) -> List[str]:
    r = records[0]
    fly = r["on_the_fly_windows_per_s"]
    rows = [(f"shards (`ShardWindows`, augmentation, {r['workers']} workers)", f"{r['shards_windows_per_s']:.1f}",
             f"{r['shards_windows_per_s'] / fly:.1f}×"),
            ("on the fly (PNG decode, resize, Farnebäck)", f"{fly:.2f}", "1.0×"),
            (f"what training consumes (`{r['preset']}`, width {r['width_mult']:g}, batch {r['batch']})",
             f"{r['model_windows_per_s']:.2f}", f"{r['model_windows_per_s'] / fly:.2f}×")]
    return [table([f"windows of {r['seq_len']} frames at {size_text(r['size'])}, {r['threads']} thread(s)",
                   "windows/s", "× on the fly"], rows)]


def render_model(records: Sequence[Record]) -> List[str]:
    r = records[0]
    rows = r["rows"]

    def key(x):
        return x["size"], x["threads"], x.get("compiled", False), x.get("code", "this")

    base = {key(x): x["s_per_step"] for x in rows if x["preset"] == "sfmlearner"}
    ratios: Dict[Tuple, List[float]] = {}
    per_round = r.get("per_round") or []
    round_base = {(x["round"],) + key(x): x["s_per_step"] for x in per_round if x["preset"] == "sfmlearner"}
    for x in per_round:
        ref = round_base.get((x["round"],) + key(x))
        if ref and x["preset"] != "sfmlearner":
            ratios.setdefault((x["preset"],) + key(x), []).append(x["s_per_step"] / ref)
    out_rows = []
    for x in rows:
        ref = base.get(key(x))
        ratio = f"{x['s_per_step'] / ref:.2f}×" if ref and x["preset"] != "sfmlearner" else ""
        per = ratios.get((x["preset"],) + key(x))
        if per:
            ratio = f"{sorted(per)[(len(per) - 1) // 2]:.2f}× (rounds {min(per):.2f}–{max(per):.2f})"
        label = f"`{x['preset']}`" + (" (before)" if x.get("code") == "before" else "") + \
            (" (torch.compile)" if x.get("compiled") else "")
        out_rows.append((label, x["size"].replace("x", "×"), x["seq_len"], x["threads"], f"{x['s_per_step']:.3f}",
                         ratio, f"{x['peak_mib']:.0f}", f"{x['params_m']:.2f}"))
    rounds = r.get("rounds", 1)
    head = "s/step" + (f" (median of {rounds} interleaved rounds)" if rounds > 1 else "")
    note = (f"Batch {r['batch']}, width {r['width_mult']:g}, "
            f"{'with' if r.get('optimizer') else 'without'} the optimiser update; × `sfmlearner`: the same "
            "size and threads" + (", the median of each round's ratio" if per_round else "") + ".")
    return [table(["preset", "size", "frames a window", "threads", head, "× `sfmlearner`", "peak MiB",
                   "parameters (M)"], out_rows) + "\n\n" + note]


def render_infer(records: Sequence[Record]) -> List[str]:
    r = records[0]
    rows = r["rows"]
    one = next((x for x in rows if x["batch"] == 1), None)
    out_rows = [(x["batch"], f"{x['inference_s']:.2f}", f"{x['frames_per_s']:.1f}", f"{x['total_s']:.1f}",
                 f"{x['cpu_s']:.1f}", f"{one['inference_s'] / x['inference_s']:.2f}×" if one else "") for x in rows]
    return [table([f"batch (`{r['preset']}`, width {r['width_mult']:g}, {r['frames']} frames at "
                   f"{size_text(r['size'])}, {r['threads']} thread(s))", "inference (s)", "frames/s",
                   "whole scoring (s)", "whole scoring, CPU (s)", "inference × batch 1's speed"], out_rows)]


def render_learn(records: Sequence[Record]) -> List[str]:
    header = ["method", "run", "steps", "5-frame ATE (m) (per drive)", "direction (°)", "yaw gain",
              "step-length jitter", "Abs Rel", "Sq Rel", "δ<1.25", "depth ρ"]
    rows, seen = [], set()
    for i, r in enumerate(records, 1):
        budgets = r.get("budgets", {})
        for row in r["rows"]:
            d = row.get("depth") or {}
            preset = row["method"].split(" (")[0]
            is_baseline = preset not in budgets
            if is_baseline and row["method"] in seen:
                continue
            seen.add(row["method"])
            steps = budgets.get(preset, {}).get("steps", "")
            rows.append((row["method"].split(" (")[0] if not is_baseline else row["method"],
                         "" if is_baseline else i, steps,
                         f"{num(row['ate5'], 4)} ({', '.join(num(a, 4) for a in row['ate5_drives'])})",
                         num(row["dir_err_deg"], 2), ", ".join(num(g, 2) for g in row["yaw_gain_drives"]),
                         ", ".join(num(j, 3) for j in row["length_noise_drives"]),
                         num(d.get("abs_rel")), num(d.get("sq_rel")), num(d.get("a1")),
                         num(d.get("spearman"), 2, True)))
    return [table(header, rows)]


def _pm(stat: Optional[Dict[str, Any]], digits: int) -> str:
    """``mean ± spread`` of an ablation.json summary entry (the spread left out for one seed)."""
    if not stat or stat.get("mean") is None:
        return ""
    spread = stat.get("spread")
    return num(stat["mean"], digits) + (f" ± {num(spread, digits)}" if spread is not None else "")


def render_ablate(records: Sequence[Record]) -> List[str]:
    """Per record (one savo ablate run), per budget of its ablation.json: the presets' depth and pose as
    mean ± spread over the seeds (with each seed's steps and ORB's row), then the report's claims judged at
    that budget."""
    return [part for r in records for part in _ablate_tables(r)]


def _ablate_tables(r: Record) -> List[str]:
    from savo.commands.claims import claims_table

    seqs = r["test_sequences"]
    header = ["preset", "steps (per seed)", "Abs Rel", "Sq Rel", "RMSE", "δ<1.25"]
    for q in seqs:
        header += [f"5-frame ATE {q} (m)", f"t_err {q} (%)", f"r_err {q} (°/100 m)"]
    budgets = list(r["summary"])
    label = {"minutes": f"{r['minutes']:g} minutes a run" if r.get("minutes") else "",
             "steps": f"{r['steps']} steps a run" if r.get("steps") else ""}
    out = []
    for budget in budgets:
        rows = []
        for preset in r["presets"]:
            stat = r["summary"][budget][preset]
            steps = ", ".join(str(x["steps"]) for x in r["runs"] if x["preset"] == preset and x["budget"] == budget)
            row = [f"`{preset}`", steps] + [_pm(stat.get(k), 3) for k in ("abs_rel", "sq_rel", "rmse", "a1")]
            for q in seqs:
                row += [_pm(stat.get(f"snippet_ate_{q}"), 4), _pm(stat.get(f"t_err_{q}"), 2),
                        _pm(stat.get(f"r_err_{q}"), 2)]
            rows.append(row)
        orb = r.get("orb") or {}
        if orb:
            row = ["ORB (classical)", "", "", "", "", ""]
            for q in seqs:
                o = orb.get(q, {})
                row += [num(o.get("snippet_ate_mean"), 4), num(o.get("t_err"), 2), num(o.get("r_err"), 2)]
            rows.append(row)
        out.append(f"**{label[budget]}**, seeds {', '.join(str(x) for x in r['seeds'])} (mean ± half the range):"
                   + "\n\n" + table(header, rows))
    for budget in budgets:
        judged = [c for c in r["claims"][budget] if c["verdict"] != "not run"]
        left_out = len(r["claims"][budget]) - len(judged)
        note = (f" ({left_out} comparison{'s' if left_out != 1 else ''} of presets not run left out)"
                if left_out else "")
        out.append(f"**The report's claims at {label[budget]}**{note}\n\n"
                   + (claims_table(judged) if judged else "No claim compares presets of this run."))
    return out


def render_demo_seeds(records: Sequence[Record]) -> List[str]:
    """savo demo's methods on its held-out sequence, each figure as mean ± half the range (each seed's value),
    then whether each ranked metric orders the methods alike on every seed."""
    r = records[0]
    names = {"zero_motion": "zero motion", "orb": "ORB (classical)"}
    header = ["method", "5-frame ATE (m)", "ATE (m)", "t_err (%)", "Abs Rel", "δ<1.25"]
    rows = []
    for method, stats in r["summary"].items():
        cells = [_seeds_cell(stats[k]["values"], d) if k in stats else "–"
                 for k, d in (("snippet_ate_mean", 4), ("ate", 2), ("t_err", 1), ("abs_rel", 3), ("a1", 3))]
        rows.append([names.get(method, f"`{method}`"), *cells])
    plan = r["plan"]
    steps = ", ".join(f"`{k}` {v}" for k, v in plan["steps"].items())
    lines = []
    for key, label, better in (("snippet_ate_mean", "5-frame ATE", "<"), ("abs_rel", "Abs Rel", "<"),
                               ("a1", "δ<1.25", ">")):
        ranking = r["rankings"][key]
        orders = {s: f" {better} ".join(names.get(m, m) for m in o) for s, o in ranking["orders"].items()}
        if ranking["stable"]:
            lines.append(f"{label}: the same order on every seed ({next(iter(orders.values()))})")
        else:
            lines.append(f"{label}: the order changes ({'; '.join(f'seed {s}: {o}' for s, o in orders.items())})")
    text = (f"Seeds {', '.join(map(str, r['seeds']))}, each a whole demo (its worlds, split and training) at the "
            f"plan's fixed steps ({steps}; {size_text(plan['size'])}, width ×{plan['width_mult']}): mean ± half "
            "the range (each seed's value).\n\n" + table(header, rows) + "\n\n" + ". ".join(lines) + ".")
    return [text]


def _share(value: float) -> str:
    """A relative change as a percentage (one decimal), or in scientific notation when under 0.1 %."""
    return f"{value:.1%}" if value >= 1e-3 else f"{value:.1e}"


def _seeds_cell(values: Sequence[float], digits: int, signed: bool = False) -> str:
    """``mean ± half the range (each value)`` of one figure over the seeds; the value itself for one seed."""
    if len(values) == 1:
        return num(values[0], digits, signed)
    mean, half = sum(values) / len(values), (max(values) - min(values)) / 2
    return f"{num(mean, digits, signed)} ± {num(half, digits)} ({', '.join(num(v, digits, signed) for v in values)})"


def render_oracle(records: Sequence[Record]) -> List[str]:
    """One table per bench/oracle.py record: each arm's depth, pose and context effect, mean ± half the range
    of the seeds, with the options that make the arm."""
    out = []
    for r in records:
        header = ["arm", "context", "options", "5-frame ATE (m)", "Abs Rel", "δ<1.25", "depth ρ",
                  "context effect (all / shape)"]
        rows = []
        for arm in r["arms"]:
            mine = [x for x in r["rows"] if x["arm"] == arm["name"]]

            effect = ""
            if mine and all("context_effect" in x for x in mine):
                effect = (", ".join(_share(x["context_effect"]["both"]) for x in mine) + " / "
                          + ", ".join(_share(x["context_effect"]["both_shape"]) for x in mine))
            options = " ".join(o.removeprefix("model.") for o in arm["options"]) or "–"
            rows.append((arm["name"], arm["context"], options, _seeds_cell([x["ate5"] for x in mine], 4),
                         _seeds_cell([x["depth"]["abs_rel"] for x in mine], 3), _seeds_cell([x["depth"]["a1"] for x in mine], 3),
                         _seeds_cell([x["depth"]["spearman"] for x in mine], 2, True), effect))
        out.append(f"**`{r['preset']}`**, {r['steps']} steps a run, width {r['width_mult']:g}, batch {r['batch']}, "
                   f"windows of {r['seq_len']}, {r['threads']} thread(s); scored on the {r['score_on']} drives "
                   f"{', '.join(r['scored_drives'])}; seeds {', '.join(str(x) for x in r['seeds'])}: mean ± half the "
                   "range (each seed). Context effect: the mean relative change of the disparity when every frame "
                   "gets the context of the frame 20 on, of all of it / of the median-scaled disparity (each seed)."
                   + "\n\n" + table(header, rows))
    return out


def _run_name(checkpoint: str) -> str:
    """``preset/seed0/at_minutes.pt`` of a checkpoint path: its last four parts less ``checkpoints``."""
    parts = [x for x in Path(checkpoint).parts if x != "checkpoints"]
    return "/".join(parts[-3:])


def render_context_effect(records: Sequence[Record]) -> List[str]:
    """Per checkpoint of bench/context_effect.py: the context's size and how much another frame's context moves
    the disparity (all of it, and the median-scaled disparity)."""
    out = []
    for r in records:
        rows = [(f"`{x['preset']}`", f"`{_run_name(x['checkpoint'])}`", num(x["code_size"], 3),
                 _share(x["code"]), _share(x["code_shape"]), _share(x["both"]), _share(x["both_shape"]))
                for x in r["rows"]]
        out.append(f"Frames 1–{r['frames']} of `{Path(r['seq']).name}`, each given the context of the frame "
                   f"{r['shift']} on: the mean relative change of the finest disparity."
                   + "\n\n" + table(["preset", "checkpoint", "mean context size", "change (code)",
                                      "change of the median-scaled disparity (code)", "change (code and flow pixels)",
                                      "median-scaled (code and flow pixels)"], rows))
    return out


def render_screen(records: Sequence[Record]) -> List[str]:
    """Per bench/screen.py record: each variant's steps, depth and 5-frame ATE as mean ± half the range over the
    seeds (each seed's value), with the ablate command of its first variant."""
    out = []
    for r in records:
        seqs = r["test_sequences"]
        header = ["variant", "preset", "steps (per seed)", "Abs Rel", "δ<1.25"] + [f"5-frame ATE {q} (m)" for q in seqs]
        rows = []
        for v in r["variants"]:
            for preset in r["presets"]:
                runs = [x for x in v["runs"] if x["preset"] == preset]
                if not runs:
                    continue
                rows.append([v["name"], f"`{preset}`", ", ".join(str(x["steps"]) for x in runs),
                             _seeds_cell([x["abs_rel"] for x in runs], 3), _seeds_cell([x["a1"] for x in runs], 3)]
                            + [_seeds_cell([x["snippet_ate"][q] for x in runs], 4) for q in seqs])
        budget = f"{r['minutes']:g} minutes a run" if r.get("minutes") else f"{r['steps']} steps a run"
        seeds = r["seeds"]
        spread = (f"seeds {', '.join(map(str, seeds))}: mean ± half the range (each seed)" if len(seeds) > 1
                  else f"seed {seeds[0]}")
        per_seed = (" (run once per seed, its `--seeds` naming the seed)" if any(v.get("folders", 1) > 1
                                                                               for v in r["variants"]) else "")
        out.append(f"**{budget}**, drives {', '.join(seqs)}, {spread}. The first variant's command: "
                   f"`{r['variants'][0]['command']}`{per_seed}; the others differ by the options their names give."
                   + "\n\n" + table(header, rows))
    return out


def render_matched_steps(records: Sequence[Record]) -> List[str]:
    """Per bench/matched_steps.py record: the reference at the wall clock, the reference at the preset's steps
    and the preset at the wall clock, each figure mean ± half the range over the seeds (each seed), and the
    commands of the runs the rows come from."""
    out = []
    for r in records:
        seqs = r["test_sequences"]
        header = ["run", "steps (per seed)", "minutes (per seed)", "Abs Rel", "δ<1.25"] + [
            f"5-frame ATE {q} (m)" for q in seqs]
        rows = [[row["label"], ", ".join(str(x["steps"]) for x in row["runs"]),
                 ", ".join(num(x["seconds"] / 60, 1) for x in row["runs"]),
                 _seeds_cell([x["abs_rel"] for x in row["runs"]], 3), _seeds_cell([x["a1"] for x in row["runs"]], 3)]
                + [_seeds_cell([x["snippet_ate"][q] for x in row["runs"]], 4) for q in seqs] for row in r["rows"]]
        runs = "; ".join(f"`{c}`" for c in [r["runs_command"], *r["matched_commands"]])
        options = f" ({r['options']})" if r.get("options") else ""
        out.append(f"**`{r['preset']}`{options} at {r['minutes']:g} minutes against `{r['reference']}` at its steps**, "
                   f"drives {', '.join(seqs)}, seeds {', '.join(map(str, r['seeds']))}: mean ± half the range "
                   f"(each seed). The runs: {runs}.\n\n" + table(header, rows))
    return out


def render_gpu(records: Sequence[Record]) -> List[str]:
    r = records[0]
    rows = [(f"`{x['preset']}`", x["batch"], "on" if x["amp"] else "off",
             "OOM" if x.get("oom") else f"{x['images_per_s']:.0f}", "" if x.get("oom") else f"{x['s_per_step']:.3f}",
             f"{x['peak_mib'] / 1024:.2f}" if x.get("peak_mib") else "") for x in r["rows"]]
    return [table([f"preset ({r.get('device_name', r.get('device'))}, {r['size'].replace('x', '×')}, width "
                   f"{r['width_mult']:g})", "batch", "AMP", "images/s", "s/step", "peak GiB"], rows)]


#: name -> (heading, renderer, timing: whether its figures are times, which a shared machine slows);
#: docs/results.md shows them in this order.
BENCHES: Dict[str, Tuple[str, Callable[[Sequence[Record]], List[str]], bool]] = {
    "learn": ("Learning on a CPU budget (bench/learn.py)", render_learn, False),
    "demo_seeds": ("savo demo across seeds (bench/demo_seeds.py)", render_demo_seeds, False),
    "ablate": ("The presets at one budget (savo ablate)", render_ablate, False),
    "screen": ("Options of the sequential presets on validation drives (bench/screen.py)", render_screen, False),
    "matched_steps": ("A preset's wall-clock runs beside the reference at the same steps (bench/matched_steps.py)",
                      render_matched_steps, False),
    "oracle": ("What a motion context gives depth and pose (bench/oracle.py)", render_oracle, False),
    "context_effect": ("How much the motion context moves depth (bench/context_effect.py)", render_context_effect,
                       False),
    "synth_stats": ("The synthetic drives' motion beside KITTI's (bench/synth_stats.py)", render_synth_stats, False),
    "ceiling": ("What the photometric loss can resolve with the true depth (bench/ceiling.py)", render_ceiling, False),
    "road": ("The lane ahead, real KITTI beside synthetic (bench/road.py)", render_road, False),
    "model": ("Training step (bench/model.py)", render_model, True),
    "loader": ("Loading training windows (bench/loader.py)", render_loader, True),
    "prep": ("Prep against the flow's own bound (bench/prep.py)", render_prep, True),
    "infer": ("Scoring a held-out drive (bench/infer.py)", render_infer, True),
    "synth": ("Rendering (bench/synth.py)", render_synth, True),
    "gpu": ("Training step on a GPU (bench/gpu.py)", render_gpu, True),
}


#: Pictures a benchmark writes beside its record, collected with it into docs/results/ (``<stem>-N<suffix>``
#: for the N-th of several records).
PICTURES = {"ablate": "ablation.png"}


# --------------------------------------------------------------------------- records
def load_records(root: Path) -> Dict[str, List[Record]]:
    """The records under ``root``/docs/results by benchmark, each benchmark's in file-name order."""
    found: Dict[str, List[Record]] = {}
    for path in sorted((root / RESULTS).glob("*.json")):
        record = json.loads(path.read_text())
        found.setdefault(record["bench"], []).append(record)
    return found


def as_record(path: Path, command: Optional[str]) -> Record:
    """The record in ``path``: a benchmark's own, or savo ablate's ablation.json."""
    data = json.loads(path.read_text())
    if isinstance(data, dict) and "bench" in data:
        record = dict(data)
    elif isinstance(data, dict) and {"runs", "summary", "claims"} <= set(data):
        record = {"bench": "ablate", **data}
    else:
        raise SystemExit(f"bench/report.py: {path} is neither a benchmark's record (bench/record.py) nor savo "
                         "ablate's ablation.json; give one of those.")
    if command:
        record["command"] = command
    if not record.get("command"):
        raise SystemExit(f"bench/report.py: {path} does not say which command wrote it; pass --command \"...\".")
    if record["bench"] not in BENCHES:
        raise SystemExit(f"bench/report.py: {path} is a record of {record['bench']!r}, which has no table here; "
                         f"the tables are {', '.join(BENCHES)}.")
    return record


def collect(root: Path, paths: Sequence[Path], command: Optional[str]) -> List[Path]:
    """Copy the records ``paths`` into ``root``/docs/results (``<bench>.json``, or ``<bench>-N.json`` for
    several of one benchmark), replacing every earlier record of those benchmarks."""
    from savo.util.atomic import atomic_write_text

    records = [as_record(Path(p), command) for p in paths]
    folder = root / RESULTS
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for bench in dict.fromkeys(r["bench"] for r in records):
        for old in list(folder.glob(f"{bench}.json")) + list(folder.glob(f"{bench}-*.json")):
            old.unlink()
        mine = [(Path(p), r) for p, r in zip(paths, records) if r["bench"] == bench]
        name = PICTURES.get(bench)
        for old in (list(folder.glob(f"{Path(name).stem}*{Path(name).suffix}")) if name else []):
            old.unlink()
        for i, (source, r) in enumerate(mine, 1):
            suffix = "" if len(mine) == 1 else f"-{i}"
            path = folder / f"{bench}{suffix}.json"
            atomic_write_text(path, json.dumps(r, indent=1) + "\n")
            written.append(path)
            if name and (source.parent / name).is_file():  # the picture the command drew beside its record
                from savo.util.atomic import atomic_write_bytes

                picture = folder / f"{Path(name).stem}{suffix}{Path(name).suffix}"
                atomic_write_bytes(picture, (source.parent / name).read_bytes())
                written.append(picture)
    return written


# --------------------------------------------------------------------------- pages
def section(name: str, records: Sequence[Record], level: str, readme: bool) -> str:
    """The heading, table(s), command(s) and machine of benchmark ``name``; the README's is its first table
    with the command and the machine on one line, the blank lines of Markdown only around the table."""
    heading, render, timing = BENCHES[name]
    tables = render(records)
    by = "Command" if len(records) == 1 else "Commands (the run column)"
    machine = machine_text(records, timing)
    if readme:
        return "\n\n".join([f"{level} {heading}", tables[0],
                             f"{by}: {commands_text(records)}"
                             + (("\n" if len(records) > 1 else " · ") + machine if machine else "")])
    return "\n\n".join([f"{level} {heading}", *tables, f"{by}: {commands_text(records)}"]
                       + ([machine] if machine else []))


def results_page(records: Dict[str, List[Record]], elsewhere: Optional[Dict[str, str]] = None) -> str:
    """docs/results.md: every benchmark's section, but a link for those in ``elsewhere`` (name -> the docs page,
    relative to docs/, that holds their whole section)."""
    elsewhere = elsewhere or {}
    parts = ["# Results",
             "",
             "Every table here is written by `python bench/report.py` from the JSON records under "
             "[results/](results/) that the benchmarks write (bench/record.py); each names the command that "
             "produced it, and `python bench/report.py --check` (a test) fails when a table is not what its "
             "record gives. To refresh one: run its command with `--json FILE` (or its `--out` folder's JSON), then "
             "`python bench/report.py --collect FILE`."]
    if not records:
        parts += ["", "No record has been collected yet."]
    for name in BENCHES:
        if name in elsewhere and name in records:
            parts += ["", f"## {BENCHES[name][0]}", "",
                      f"On [{elsewhere[name]}]({elsewhere[name]}), with the measurement it belongs to: its tables "
                      "and commands."]
        elif name in records:
            parts += ["", section(name, records[name], "##", readme=False)]
    return "\n".join(parts) + "\n"


def marked_pages(root: Path) -> Dict[str, str]:
    """The benchmarks whose whole section a docs page other than results.md holds (between its marker lines):
    name -> that page's name; the first page in name order where several mark one."""
    found: Dict[str, str] = {}
    for page in sorted((root / "docs").glob("*.md")):
        if page == root / RESULTS_PAGE:
            continue
        text = page.read_text()
        for name in BENCHES:
            if MARK_OPEN.format(name) in text:
                found.setdefault(name, page.name)
    return found


def fill_readme(text: str, records: Dict[str, List[Record]], readme: bool = True, page: str = "README.md") -> str:
    """``text`` with every marked block replaced by its benchmark's section (empty without a record); ``readme``
    False: the whole section (a docs page)."""
    for name in BENCHES:
        open_, close = MARK_OPEN.format(name), MARK_CLOSE.format(name)
        start = text.find(open_)
        if start < 0:
            continue
        end = text.find(close, start)
        if end < 0:
            raise SystemExit(f"bench/report.py: {page} opens {open_} and never closes it with {close}.")
        body = ("\n" + section(name, records[name], "###", readme=readme) + "\n") if name in records else "\n"
        text = text[:start + len(open_)] + body + text[end:]
    return text


def render_all(root: Path) -> Dict[Path, str]:
    """What README.md and docs/results.md must hold, by path."""
    records = load_records(root)
    out = {root / RESULTS_PAGE: results_page(records, marked_pages(root))}
    readme = root / README
    if readme.is_file():
        out[readme] = fill_readme(readme.read_text(), records)
    for page in sorted((root / "docs").glob("*.md")):
        if page != root / RESULTS_PAGE and "<!-- results:" in page.read_text():
            out[page] = fill_readme(page.read_text(), records, readme=False, page=str(page.relative_to(root)))
    return out


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="bench/report.py", description=__doc__.splitlines()[0])
    ap.add_argument("--collect", nargs="+", type=Path, metavar="JSON", help="records to copy into docs/results/")
    ap.add_argument("--command", help="the command that wrote the --collect files, where they do not say it")
    ap.add_argument("--check", action="store_true", help="only check that README.md and docs/results.md are up to date")
    ap.add_argument("--root", type=Path, default=ROOT, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.collect:
        for path in collect(args.root, args.collect, args.command):
            print(f"collected {path.relative_to(args.root)}")
    pages = render_all(args.root)
    if args.check:
        stale = [p for p, text in pages.items() if not p.is_file() or p.read_text() != text]
        for p in stale:
            print(f"bench/report.py: {p.relative_to(args.root)} is not what the records give; run "
                  "python bench/report.py", file=sys.stderr)
        return 1 if stale else 0
    from savo.util.atomic import atomic_write_text

    for path, text in pages.items():
        if not path.is_file() or path.read_text() != text:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(path, text)
            print(f"wrote {path.relative_to(args.root)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
