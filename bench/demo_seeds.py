"""Does `savo demo`'s ranking of the methods hold across seeds? Run its plan once per seed and record it.

Each seed is a whole `savo demo` (its own rendered worlds, split and training) at the plan's fixed steps,
in ``OUT/seed<k>/``; the record holds every method's held-out pose and depth per seed, each metric's mean
± half the range, and whether the methods' order by each metric is the same on every seed. bench/report.py
turns it into the README's demo table. A seed's folder is reused as `savo demo` reuses it.

    python bench/demo_seeds.py --seeds 0,1 --out runs/demo_seeds [--minutes 10] [--threads N] [--json OUT.json]
                               [--docs docs/demo]

``--docs DIR`` also writes the first seed's report and pictures there (docs/demo/: what the README shows).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Dict, List, Sequence

#: Methods of the demo's tables, in its order, and the figures recorded of each (pose keys of savo eval's
#: <seq>.json, depth keys of depth.json; None where a method has no depth).
METHODS = ("full", "sfmlearner", "orb", "zero_motion")
POSE_KEYS = ("snippet_ate_mean", "ate", "t_err", "r_err")
DEPTH_KEYS = ("abs_rel", "sq_rel", "rmse", "a1")
#: The metrics whose order of the methods must hold on every seed; lower is better except δ<1.25.
RANKED = (("snippet_ate_mean", True), ("abs_rel", True), ("a1", False))


def seed_figures(folder: Path) -> Dict[str, Dict[str, float]]:
    """``{method: {key: value}}`` of one finished demo folder."""
    out = {}
    for method in METHODS:
        pose = json.loads((folder / "results" / method / "00.json").read_text())
        figures = {k: pose.get(k) for k in POSE_KEYS}
        depth_file = folder / "results" / method / "depth.json"
        if depth_file.is_file():
            depth = json.loads(depth_file.read_text())
            figures.update({k: depth.get(k) for k in DEPTH_KEYS})
        out[method] = figures
    return out


def order(figures: Dict[str, Dict[str, float]], key: str, lower: bool) -> List[str]:
    """The methods with a value of ``key``, best first."""
    have = [m for m in METHODS if figures[m].get(key) is not None]
    return sorted(have, key=lambda m: figures[m][key] if lower else -figures[m][key])


def summarise(per_seed: Dict[int, Dict[str, Dict[str, float]]]) -> dict:
    """Mean and half the range of every figure over the seeds, and each ranked metric's order per seed."""
    summary = {}
    for method in METHODS:
        keys = [k for k in POSE_KEYS + DEPTH_KEYS if all(per_seed[s][method].get(k) is not None for s in per_seed)]
        summary[method] = {}
        for k in keys:
            values = [per_seed[s][method][k] for s in per_seed]
            summary[method][k] = {"mean": sum(values) / len(values), "spread": (max(values) - min(values)) / 2,
                                  "values": values}
    rankings = {}
    for key, lower in RANKED:
        orders = {str(s): order(per_seed[s], key, lower) for s in per_seed}
        rankings[key] = {"orders": orders, "stable": len({tuple(o) for o in orders.values()}) == 1}
    return {"summary": summary, "rankings": rankings}


#: The pictures of a demo's report, as its report.md links them, and their names in a --docs folder.
PICTURES = {"trajectories.png": "trajectories.png", "depth_strip.png": "depth_strip.png",
            "runs/full/loss_curves.png": "loss_curves_full.png",
            "runs/sfmlearner/loss_curves.png": "loss_curves_sfmlearner.png"}


def write_docs(folder: Path, docs: Path) -> None:
    """The demo ``folder``'s report.md and its pictures in ``docs``, the report's links renamed to match."""
    import shutil

    docs.mkdir(parents=True, exist_ok=True)
    report = (folder / "report.md").read_text()
    for source, name in PICTURES.items():
        shutil.copyfile(folder / source, docs / name)
        report = report.replace(f"]({source})", f"]({name})")
    (docs / "report.md").write_text(report)


def main(argv: Sequence[str] = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1", help="comma-separated seeds, each a whole demo")
    ap.add_argument("--out", type=Path, required=True, help="the folder of the seeds' demo folders")
    ap.add_argument("--minutes", type=float, default=10.0, help="savo demo's --minutes (the plan and its cap)")
    ap.add_argument("--threads", type=int, default=None, help="torch's CPU threads (default: savo's)")
    ap.add_argument("--json", type=Path, default=None, help="also write the record here (bench/record.py)")
    ap.add_argument("--docs", type=Path, default=None, help="write the first seed's report and pictures here")
    args = ap.parse_args(argv)
    from savo.commands.demo import run_demo

    load_before = os.getloadavg()
    seeds = [int(s) for s in args.seeds.split(",")]
    per_seed, plans = {}, {}
    for seed in seeds:
        folder = args.out / f"seed{seed}"
        run_demo(out=folder, minutes=args.minutes, device="cpu", seed=seed, threads=args.threads)
        per_seed[seed] = seed_figures(folder)
        plans[seed] = json.loads((folder / "plan.json").read_text())
        print(f"seed {seed}: " + ", ".join(f"{m} 5-frame ATE {per_seed[seed][m]['snippet_ate_mean']:.4f}"
                                           for m in METHODS))
    if args.docs:
        write_docs(args.out / f"seed{seeds[0]}", args.docs)
    result = summarise(per_seed)
    for key, r in result["rankings"].items():
        print(f"{key}: " + ("the same order on every seed: " if r["stable"] else "the order changes: ")
              + "; ".join(f"seed {s}: {' < '.join(o) if key != 'a1' else ' > '.join(o)}"
                          for s, o in r["orders"].items()))
    if args.json:
        sys.path.insert(0, str(Path(__file__).parent))
        import record

        plan = {k: v for k, v in plans[seeds[0]].items() if k != "seed"}
        record.write(args.json, "demo_seeds", {"seeds": seeds, "plan": plan, "per_seed": {str(s): v for s, v in
                                                                                        per_seed.items()},
                                               **result}, load_before=load_before)


if __name__ == "__main__":
    main()
