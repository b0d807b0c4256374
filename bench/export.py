"""Benchmark `savo export` of `full` at the training size 416x128, width 1 (issue target: under 30 s).

A `full` checkpoint is made first (savo synth: one drive of 6 frames at 416x128,
savo prep, savo train for one step; not timed). Then the whole command
``savo export --checkpoint ... --out ...`` runs ``--trials`` times in a fresh
Python process each (interpreter, imports, loading the checkpoint, exporting
the three models, onnxruntime's checks: what a user waits for), with torch on
``--threads`` threads (``OMP_NUM_THREADS``); the figure is the median wall time.

    python bench/export.py [--trials 3] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _savo(*argv: str, env: dict) -> str:
    done = subprocess.run([sys.executable, "-m", "savo.cli", *argv], capture_output=True, text=True, env=env)
    if done.returncode:
        raise SystemExit(done.stderr)
    return done.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    args = ap.parse_args()
    env = dict(os.environ, SAVO_CONFIG=os.devnull, OMP_NUM_THREADS=str(args.threads))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        _savo("synth", "--out", str(tmp / "odo"), "--layout", "odometry", "--frames", "6", "--size", "416x128",
              env=env)
        _savo("prep", "--data-root", str(tmp / "odo"), "--layout", "odometry", "--out", str(tmp / "cache"),
              "--window", "3", "--min-flow", "0", "--val-fraction", "0", "--workers", "1", env=env)
        _savo("train", "--data", str(tmp / "cache"), "--ablation", "full", "--out", str(tmp / "run"), "--steps", "1",
              "--batch-size", "1", "--seq-len", "3", "--device", "cpu", "--tensorboard", "off",
              "--threads", str(args.threads), env=env)
        checkpoint = tmp / "run" / "checkpoints" / "last.pt"
        print(f"full at 416x128, width 1 ({checkpoint.stat().st_size / 1e6:.0f} MB checkpoint); torch on "
              f"{args.threads} threads; {args.trials} trials, each a new process")
        seconds = []
        for t in range(args.trials):
            start = time.perf_counter()
            out = _savo("export", "--checkpoint", str(checkpoint), "--out", str(tmp / f"export{t}"), env=env)
            seconds.append(time.perf_counter() - start)
            print(f"  trial {t + 1}: {seconds[-1]:.1f} s wall; {out.strip()}")
        print(f"median: {statistics.median(seconds):.1f} s wall (target: under 30 s)")


if __name__ == "__main__":
    main()
