"""Wall clock or steps: a preset's wall-clock runs beside the reference preset trained to the same step counts.

    python bench/matched_steps.py --runs runs/ablation --preset flow-lstm \
        --matched runs/sfm_steps/seed0,runs/sfm_steps/seed1 --json matched_steps.json

``--runs`` is a finished ``savo ablate`` folder with a wall-clock budget (its ablation.json) that holds the
reference preset (``--reference``, default ``sfmlearner``) and ``--preset``. ``--matched`` names ``savo ablate``
folders of the reference alone trained with a step budget, one per seed, each ``--steps`` the count
``--preset`` reached in its wall-clock budget on that seed (`savo ablate --presets sfmlearner --seeds K
--steps N`); a folder whose steps or test sequences differ is refused by name. The record holds, per seed,
the steps, seconds, depth and 5-frame ATE of three rows: the reference at the wall clock, the reference at
the preset's steps, and the preset at the wall clock. It separates what a preset learns per step from what
its steps cost (docs/ablation.md, "Why the sequential depth trails at an hour").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

sys.path.insert(0, str(Path(__file__).resolve().parent))

import record as bench_record  # noqa: E402
from screen import folder_record, run_line, variant_runs  # noqa: E402


def _runs(record: Dict[str, Any], preset: str, budget: str) -> List[Dict[str, Any]]:
    return sorted((r for r in variant_runs(record, budget) if r["preset"] == preset), key=lambda r: r["seed"])


def matched(runs: str, preset: str, matched_folders: Sequence[str], reference: str = "sfmlearner",
            options: str = "") -> Dict[str, Any]:
    """The record's figures (ValueError naming the folder that does not fit); ``options`` (e.g.
    ``"pair_warp=both"``) names what ``runs`` set beyond the defaults, for the labels."""
    base = folder_record(runs)
    if not base.get("minutes"):
        raise ValueError(f"{Path(runs) / 'ablation.json'}: has no wall-clock budget (--minutes).")
    rows = {name: _runs(base, name, "minutes") for name in (reference, preset)}
    for name, got in rows.items():
        if not got:
            raise ValueError(f"{Path(runs) / 'ablation.json'}: holds no {name} run of its wall-clock budget.")
    steps_of = {r["seed"]: r["steps"] for r in rows[preset]}
    at_steps: List[Dict[str, Any]] = []
    for folder in matched_folders:
        record, path = folder_record(folder), Path(folder) / "ablation.json"
        if record.get("test_sequences") != base.get("test_sequences"):
            raise ValueError(f"{path}: its test sequences {record.get('test_sequences')} are not "
                             f"{base.get('test_sequences')}.")
        got = _runs(record, reference, "steps")
        if not got:
            raise ValueError(f"{path}: holds no {reference} run of a step budget.")
        for r in got:
            want = steps_of.get(r["seed"])
            if want is None:
                raise ValueError(f"{path}: seed {r['seed']} has no {preset} run in {runs}.")
            if r["steps"] != want:
                raise ValueError(f"{path}: seed {r['seed']} trained {r['steps']} steps, not the {want} {preset} "
                                 f"reached; run it with --steps {want}.")
        at_steps += got
    seeds = sorted(r["seed"] for r in at_steps)
    if seeds != sorted(steps_of):
        raise ValueError(f"the --matched folders hold seeds {seeds}; {runs} has {preset} on seeds "
                         f"{sorted(steps_of)}: give one folder per seed.")
    name = f"{preset} ({options})" if options else preset
    return {"reference": reference, "preset": preset, "options": options, "minutes": base["minutes"], "seeds": seeds,
            "test_sequences": base["test_sequences"], "runs_command": base["command"],
            "matched_commands": [folder_record(f)["command"] for f in matched_folders],
            "rows": [{"label": f"{reference}, {base['minutes']:g} minutes", "preset": reference,
                      "runs": rows[reference]},
                     {"label": f"{reference}, {name}'s steps", "preset": reference,
                      "runs": sorted(at_steps, key=lambda r: r["seed"])},
                     {"label": f"{name}, {base['minutes']:g} minutes", "preset": preset, "runs": rows[preset]}]}


def main(argv: Optional[List[str]] = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", required=True, help="a finished savo ablate folder with a wall-clock budget")
    ap.add_argument("--preset", required=True, help="the preset whose step counts the reference is trained to")
    ap.add_argument("--matched", required=True, help="comma-separated savo ablate folders, the reference per seed")
    ap.add_argument("--reference", default="sfmlearner")
    ap.add_argument("--options", default="", help="what --runs set beyond the defaults, for the labels (e.g. pair_warp=both)")
    ap.add_argument("--json", type=Path, help="write the record here")
    args = ap.parse_args(argv)
    try:
        record = matched(args.runs, args.preset, args.matched.split(","), args.reference, args.options)
    except ValueError as e:
        print(f"bench/matched_steps.py: {e}", file=sys.stderr)
        return 2
    for row in record["rows"]:
        for r in row["runs"]:
            print(run_line(f"{row['label']:36s}", r))
    if args.json:
        bench_record.write(args.json, "matched_steps", record, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
