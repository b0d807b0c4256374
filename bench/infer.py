"""Time to score a held-out drive with a checkpoint (poses and depths), batched against one frame at a time.

    python bench/infer.py                          # 400 frames, 128x64, sfmlearner width 1, batch 1 and 16
    python bench/infer.py --frames 200 --preset full --seq-len 3 --batches 1,4,16 --threads 1
    python bench/infer.py --data data/synth_odo_400     # a drive rendered before (sequence 00)

A synthetic odometry drive with ground-truth poses and dense depth is rendered
(``savo synth``) at ``--size``; a checkpoint of ``--preset`` with fresh (seeded)
weights is written as ``savo train`` writes one (untrained weights cost what
trained ones cost). Each row then runs what ``savo demo`` and ``savo ablate``
do to score a drive: load the checkpoint, one pass over the drive for poses and
depths (:func:`savo.eval.infer.run_system`: frames read, resized, Farnebäck
flow, the networks), the pose metrics and files (:func:`savo.eval.run.evaluate_sequence`)
and the dense-depth errors (:func:`savo.eval.infer.score_depths_on_stream`).
Rows are measured side by side in one process; the load average is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Optional


def make_checkpoint(path: Path, preset: str, size, width: float, seq_len: int) -> Path:
    """A savo checkpoint of ``preset`` with seeded initial weights, trained on shards of ``size`` with Farnebäck."""
    import torch

    from savo.train import builders
    from savo.train.checkpoint import Keys, save_checkpoint
    from savo.train.config import TrainConfig

    config = TrainConfig(data="unused", out=str(path.parent), ablation=preset, width_mult=width, seq_len=seq_len)
    description = builders.run_description(config, size, {"size": list(size), "flow": "farneback", "flow_params": {}})
    builders.seed_everything(0)
    system = builders.build_system(description)
    return save_checkpoint(path, {Keys.CONFIG: json.dumps(description), Keys.PRESET: preset, Keys.SIZE: list(size),
                                  Keys.STEP: 0, Keys.MODELS: system.state_dict()})


def score_drive(checkpoint: Path, stream, out: Path, batch: int) -> Dict[str, float]:
    """Load, one inference pass (poses + depths), pose and depth scoring; the seconds of each part."""
    from savo.eval.infer import disp_to_depth, load, run_system, score_depths_on_stream
    from savo.eval.run import evaluate_sequence
    from savo.kitti import stream_image_size

    c0, t0 = time.process_time(), time.perf_counter()
    system, source = load(checkpoint, "cpu")
    t1 = time.perf_counter()
    run = run_system(system, source, stream.image_paths, want_depth=True, progress=False, batch=batch)
    size = stream_image_size(stream)
    depths = [disp_to_depth(d, size) for d in run.disps]
    t2 = time.perf_counter()
    pose = evaluate_sequence(stream, lambda _s: run.poses, "bench", out, "sim3", (5.0, 10.0, 20.0))
    depth = score_depths_on_stream(stream, depths)
    t3, c3 = time.perf_counter(), time.process_time()
    return {"batch": batch, "load_s": t1 - t0, "inference_s": t2 - t1, "scoring_s": t3 - t2, "total_s": t3 - t0,
            "cpu_s": c3 - c0,
            "frames_per_s": len(stream.image_paths) / (t2 - t1), "ate": pose["ate"], "abs_rel": depth["abs_rel"]}


def main(argv: Optional[List[str]] = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=400)
    p.add_argument("--size", default="128x64")
    p.add_argument("--preset", default="sfmlearner")
    p.add_argument("--width-mult", type=float, default=1.0)
    p.add_argument("--seq-len", type=int, default=3)
    p.add_argument("--batches", default="1,16")
    p.add_argument("--threads", type=int, default=None, help="[default: all cores]")
    p.add_argument("--data", help="an odometry tree with sequence 00 of --frames frames at --size (savo synth "
                   "--layout odometry --frames N --size WxH) [default: render one]")
    p.add_argument("--json", help="also write the rows here")
    args = p.parse_args(argv)
    from savo.util.runtime import set_threads

    threads = set_threads(args.threads)
    size = tuple(int(v) for v in args.size.lower().split("x"))
    from savo.eval.run import find_sequence
    from savo.synth import synthesize

    load_before = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory(prefix="savo-bench-infer-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        tree = Path(args.data) if args.data else tmp / "odo"
        if not args.data:
            synthesize(tree, layout="odometry", drives=1, frames=args.frames, size=size, seed=7, progress=False)
        rendered = time.perf_counter() - t0
        checkpoint = make_checkpoint(tmp / "run" / "best.pt", args.preset, size, args.width_mult, args.seq_len)
        stream = find_sequence(tree, "00")
        for batch in (int(b) for b in args.batches.split(",")):
            rows.append(score_drive(checkpoint, stream, tmp / f"res{batch}", batch))
            print(f"  batch {batch}: {rows[-1]['total_s']:.1f} s", file=sys.stderr, flush=True)
    print(f"{args.frames} frames at {args.size}, {args.preset} width {args.width_mult} (L {args.seq_len}), "
          f"{threads} threads, rendering took {rendered:.0f} s; load average before "
          f"{', '.join(f'{v:.2f}' for v in load_before)}, after {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"{len(stream.image_paths)} frames in the drive; wall seconds, and the process's CPU seconds")
    print(f"{'batch':>5} {'load s':>7} {'inference s':>11} {'frames/s':>9} {'scoring s':>9} {'total s':>8} "
          f"{'CPU s':>7}")
    for r in rows:
        print(f"{r['batch']:>5} {r['load_s']:>7.2f} {r['inference_s']:>11.2f} {r['frames_per_s']:>9.1f} "
              f"{r['scoring_s']:>9.2f} {r['total_s']:>8.2f} {r['cpu_s']:>7.2f}")
    same = all(abs(r["ate"] - rows[0]["ate"]) <= 1e-6 * max(1.0, abs(rows[0]["ate"])) for r in rows)
    print(f"same ATE and Abs Rel in every row: {same and all(abs(r['abs_rel'] - rows[0]['abs_rel']) < 1e-6 for r in rows)}")
    if args.json:
        import record

        record.write(args.json, "infer", {"frames": args.frames, "size": args.size, "preset": args.preset,
                                          "width_mult": args.width_mult, "seq_len": args.seq_len, "threads": threads,
                                          "rows": rows}, argv, load_before)


if __name__ == "__main__":
    main()
