"""Options of one preset side by side: several `savo ablate` folders, one per variant, in one table.

    python bench/screen.py --variant "default=runs/screen/default" \
        --variant "pair_warp=both=runs/screen/both" --json screen.json

Each ``--variant NAME=DIR`` names a finished ``savo ablate`` output folder (its ablation.json) whose runs
differ from the others' only by the options the name says (``--set``, ``--seq-len``); every folder must
hold the same presets, budget and test sequences, and every variant the same seeds, or the comparison
would mix more than one change. ``NAME=DIR,DIR`` joins folders of one variant trained one seed each (the
same command but for ``--seeds``), e.g. a second seed run later.
The record keeps, per variant and seed, the steps reached and the depth and pose figures of the wall-clock
budget (the step budget where the folders have no wall-clock one), and each folder's own command.
It is how defaults are chosen on validation drives of their own seed before a held-out run
(docs/ablation.md, "Choosing the sequential training signal").
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

sys.path.insert(0, str(Path(__file__).resolve().parent))

import record as bench_record  # noqa: E402

#: The folders' settings that must agree.
SAME = ("presets", "seeds", "minutes", "steps", "test_sequences", "device", "threads")


def variant_runs(record: Dict[str, Any], budget: str) -> List[Dict[str, Any]]:
    """Per run of ``budget``: preset, seed, steps, seconds, Abs Rel, δ<1.25 and each sequence's 5-frame ATE."""
    rows = []
    for run in record["runs"]:
        if run["budget"] != budget:
            continue
        depth = run.get("depth") or {}
        rows.append({"preset": run["preset"], "seed": run["seed"], "steps": run["steps"],
                     "seconds": run.get("seconds"), "abs_rel": depth.get("abs_rel"), "a1": depth.get("a1"),
                     "snippet_ate": {q: p.get("snippet_ate_mean") for q, p in (run.get("pose") or {}).items()}})
    return rows


def folder_record(folder: str) -> Dict[str, Any]:
    """The ablation.json of a finished ``savo ablate`` folder (ValueError naming it when there is none)."""
    path = Path(folder) / "ablation.json"
    if not path.is_file():
        raise ValueError(f"{path}: no ablation.json; run savo ablate into {folder} first.")
    return json.loads(path.read_text())


def screen(variants: Sequence[str]) -> Dict[str, Any]:
    """The figures of the ``NAME=DIR[,DIR...]`` variants (ValueError naming the folder whose settings differ).

    A variant of several folders joins their runs: one folder per seed, each the same command but for
    ``--seeds``; together they must hold the seeds every other variant holds."""
    out: List[Dict[str, Any]] = []
    first: Optional[Dict[str, Any]] = None
    first_seeds: Optional[List[int]] = None
    for spec in variants:
        name, sep, folders = spec.rpartition("=")
        if not sep or not name or not folders:
            raise ValueError(f"--variant {spec!r} is not NAME=DIR (or NAME=DIR,DIR,... one folder per seed).")
        runs: List[Dict[str, Any]] = []
        seeds: List[int] = []
        command: Optional[str] = None
        for folder in folders.split(","):
            record = folder_record(folder)
            if first is None:
                first = record
            differs = [k for k in SAME if k != "seeds" and record.get(k) != first.get(k)]
            if differs:
                raise ValueError(f"{Path(folder) / 'ablation.json'}: its {', '.join(differs)} differ from the first "
                                 "variant's; a screen compares folders that differ only in the options the names say.")
            if set(record["seeds"]) & set(seeds):
                raise ValueError(f"{Path(folder) / 'ablation.json'}: seed {sorted(set(record['seeds']) & set(seeds))[0]} "
                                 f"is in two of the folders of variant {name!r}; give each seed once.")
            seeds += record["seeds"]
            budget = "minutes" if record.get("minutes") else "steps"
            runs += variant_runs(record, budget)
            command = command or record["command"]  # the first folder's
        if first_seeds is None:
            first_seeds = sorted(seeds)
        elif sorted(seeds) != first_seeds:
            raise ValueError(f"variant {name!r} holds seeds {sorted(seeds)}, the first variant {first_seeds}; "
                             "a screen compares every variant on the same seeds.")
        out.append({"name": name, "folder": folders, "command": command, "budget": budget,
                    "folders": len(folders.split(",")), "runs": sorted(runs, key=lambda r: (r["preset"], r["seed"]))})
    assert first is not None and first_seeds is not None
    return {"presets": first["presets"], "seeds": first_seeds, "minutes": first.get("minutes"),
            "steps": first.get("steps"), "test_sequences": first["test_sequences"], "variants": out}


def run_line(label: str, run: Dict[str, Any]) -> str:
    """One run of :func:`variant_runs` as a line: label, seed, steps, Abs Rel and each sequence's 5-frame ATE."""
    return (f"{label} seed {run['seed']} steps {run['steps']:6d} Abs Rel {run['abs_rel']:.3f}  "
            + "  ".join(f"ATE {q} {a:.4f}" for q, a in run["snippet_ate"].items()))


def main(argv: Optional[List[str]] = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variant", action="append", required=True,
                    help="NAME=DIR of a finished savo ablate folder (NAME=DIR,DIR,...: one folder per seed)")
    ap.add_argument("--json", type=Path, help="write the record here")
    args = ap.parse_args(argv)
    try:
        record = screen(args.variant)
    except ValueError as e:
        print(f"bench/screen.py: {e}", file=sys.stderr)
        return 2
    for v in record["variants"]:
        for r in v["runs"]:
            print(run_line(f"{v['name']:32s} {r['preset']:12s}", r))
    if args.json:
        bench_record.write(args.json, "screen", record, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
