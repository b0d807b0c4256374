"""What prep's integrity work costs: this savo against another savo source tree, side by side in one run.

Each trial times, in a fresh process per source tree (``PYTHONPATH`` = the tree, one worker,
``OMP_NUM_THREADS=1``), ``prep()`` of the frames of bench/prep.py (``--split test``, 416x128,
farneback, tasks of 60 frames) into an empty folder, then ``prep()`` again over the finished
output (every task reused: with this savo, each shard's size and sha256 checked against the
manifest). The two trees run in turn within a trial, so a change of machine speed hits both
alike; the ratios are medians of each trial's ratio of seconds. On a busy machine
single trials scatter by ±10 %, so the script also times the three additions one by
one on a real shard of the run, alternately with and without each (medians of
``--reps``): the fletcher32 checksums written with the frames, the fsync of a
finished shard, and the sha256 a re-run reads; each is given per frame and as a
share of this tree's fresh prep time per frame.

    git archive HEAD~1 | tar -x -C /tmp/savo_base      # the tree to compare with
    python bench/prep_integrity.py --base /tmp/savo_base [--repeat 7] [--trials 5]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))

from prep import SNIPPET, build_tree  # noqa: E402  (bench/prep.py)

TIMED = """
import json, shutil, sys, time
from pathlib import Path
from savo.prep import PrepConfig, prep
root, out = Path(sys.argv[1]), Path(sys.argv[2])
shutil.rmtree(out, ignore_errors=True)
config = PrepConfig(data_root=root, layout="odometry", out=out, split="test", size=(416, 128), flow="farneback",
                    workers=1, shard_frames=60)
t0 = time.perf_counter(); first = prep(config, progress=False); t1 = time.perf_counter()
again = prep(config, progress=False); t2 = time.perf_counter()
print(json.dumps({"fresh": t1 - t0, "rerun": t2 - t1, "frames": first.counts["frames"],
                  "reused": again.shards_reused, "shards": again.shards}))
"""


def timed(tree: Path, root: Path, out: Path) -> dict:
    """Seconds of a fresh prep and of its re-run, with savo imported from ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1", SAVO_CONFIG=os.devnull)
    done = subprocess.run([sys.executable, "-c", TIMED, str(root), str(out)], env=env, check=True,
                          capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def components(shard: Path, tmp: Path, reps: int) -> dict:
    """Seconds per frame of writing ``shard``'s frames with and without fletcher32, and of its fsync and sha256."""
    import time

    import h5py

    from savo.util.atomic import fsync_file
    from savo.prep.shards import sha256_file

    with h5py.File(shard, "r") as fh:
        arrays = {k: fh[k][()] for k in fh}
    n = len(arrays["rgb"])

    def write(path: Path, checksums: bool) -> float:
        start = time.perf_counter()
        with h5py.File(path, "w") as fh:
            for key, data in arrays.items():
                chunks = (1, *data.shape[1:]) if key in ("rgb", "flow") else True
                fh.create_dataset(key, data=data, chunks=chunks, fletcher32=checksums)
        return time.perf_counter() - start

    times = {"plain": [], "fletcher32": [], "fsync": [], "sha256": []}
    for _ in range(reps):
        times["plain"].append(write(tmp / "plain.h5", False))
        times["fletcher32"].append(write(tmp / "sums.h5", True))
        start = time.perf_counter()
        fsync_file(tmp / "sums.h5")  # its pages were just written: what the commit of a shard syncs
        times["fsync"].append(time.perf_counter() - start)
        start = time.perf_counter()
        sha256_file(tmp / "sums.h5")
        times["sha256"].append(time.perf_counter() - start)
    med = {k: statistics.median(v) / n for k, v in times.items()}
    return {"frames": n, "fletcher32": med["fletcher32"] - med["plain"], "fsync": med["fsync"],
            "sha256": med["sha256"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", type=Path, required=True, help="savo source tree to compare with (holds savo/)")
    ap.add_argument("--repeat", type=int, default=7, help="copies of each snippet sequence (bench/prep.py)")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--reps", type=int, default=9, help="repetitions of each component's timing")
    args = ap.parse_args()
    trees = {"base": args.base.resolve(), "this": REPO}
    with tempfile.TemporaryDirectory() as tmp:
        root = build_tree(Path(tmp) / "odo", args.repeat, SNIPPET)
        rows = []
        for _ in range(args.trials):
            rows.append({name: timed(tree, root, Path(tmp) / "out") for name, tree in trees.items()})
        frames, shards = rows[0]["this"]["frames"], rows[0]["this"]["shards"]
        assert all(r[n]["reused"] == r[n]["shards"] for r in rows for n in trees), "a re-run rebuilt a shard"
        # the last trial's last prep (this tree's) left its shards in out/
        largest = max((Path(tmp) / "out").rglob("*.h5"), key=lambda q: q.stat().st_size)
        parts = components(largest, Path(tmp), args.reps)
    print(f"{frames} frames -> {shards} shards at 416x128, farneback, 1 worker, OMP_NUM_THREADS=1; "
          f"{args.trials} trials, base = {trees['base']}")
    print("| | base s | this s | this / base |\n|---|---|---|---|")
    for key, what in (("fresh", "prep into an empty folder"), ("rerun", "re-run over the finished output")):
        base = statistics.median(r["base"][key] for r in rows)
        this = statistics.median(r["this"][key] for r in rows)
        ratio = statistics.median(r["this"][key] / r["base"][key] for r in rows)
        print(f"| {what} | {base:.2f} | {this:.2f} | {ratio:.3f}x |")
    whole = statistics.median((r["this"]["fresh"] + r["this"]["rerun"]) / (r["base"]["fresh"] + r["base"]["rerun"])
                              for r in rows)
    print(f"| both | | | {whole:.3f}x |")
    print("per trial (fresh this/base): " + ", ".join(f"{r['this']['fresh'] / r['base']['fresh']:.3f}" for r in rows))
    per_frame = statistics.median(r["this"]["fresh"] for r in rows) / frames
    print(f"\nthe additions one by one, on a shard of {parts['frames']} frames (medians of {args.reps}), against "
          f"{per_frame * 1e3:.1f} ms of fresh prep per frame:")
    print("| addition | ms per frame | share of prep |\n|---|---|---|")
    for key, what in (("fletcher32", "fletcher32 checksums written with the frames"),
                      ("fsync", "fsync of the finished shard"), ("sha256", "sha256 a re-run reads (was: size only)")):
        print(f"| {what} | {parts[key] * 1e3:.3f} | {parts[key] / per_frame:.1%} |")


if __name__ == "__main__":
    main()
