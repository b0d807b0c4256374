"""Benchmark `savo prep` against the bound set by the flow itself.

The bound: the same frames through decode + area resize + flow alone (each
frame decoded as stored, a gray frame resized on its one channel; no HDF5,
no checksums, no RGB copies), split over one process per core in a pool
started before the clock. `savo prep` is timed three ways (``--split test``, so
every frame is stored), with 1 worker and with all cores: in this process
(``prep()``; its worker start-up included), and as a whole ``savo prep``
command (interpreter start-up, imports, scanning, workers, manifest: the wall
time a user sees) with the default backend (``auto``: forked workers on
Linux) and with ``--backend loky``. Figures are frames per second of source
frames, each the median of ``--trials`` runs; the ratios are wall time over
the bound's, the median of each trial's ratio (the four runs of a trial are
made in turn, so a change of machine speed hits them alike).

Data: by default the real KITTI odometry snippets in tests/data (two runs of
21 frames, 1226x370 and 1241x376 gray), or any odometry tree of gray
``image_0`` sequences given with ``--data``, linked ``--repeat`` times into a
temporary odometry tree so there are enough frames to keep every core busy.

    python bench/prep.py [--data DIR] [--size 416x128] [--repeat 7] [--flows farneback,coarse2fine] [--trials 3]
                         [--json FILE]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SNIPPET = REPO / "tests" / "data" / "kitti_odometry_snippet"


def build_tree(root: Path, repeat: int, data: Path = SNIPPET) -> Path:
    """Odometry tree whose sequences link the frames of ``data`` (``repeat`` copies of each sequence)."""
    for seq in sorted((data / "sequences").iterdir()):
        for r in range(repeat):
            dst = root / "sequences" / f"{seq.name}r{r}"
            (dst / "image_0").mkdir(parents=True)
            shutil.copy(seq / "calib.txt", dst / "calib.txt")
            for png in sorted((seq / "image_0").glob("*.png")):
                (dst / "image_0" / png.name).symlink_to(png)
    return root


def _flow_only(args) -> int:
    """Decode, resize, gray and flow over consecutive frames of one chunk; return the frame count."""
    import cv2

    from savo.kitti import decode_image
    from savo.prep.flow import load_backend
    from savo.prep.frames import resize_frame, to_gray

    paths, size, flow = args
    cv2.setNumThreads(1)
    backend = load_backend(flow)
    last = None
    for p in paths:
        small = resize_frame(decode_image(p), size)
        gray = small if small.ndim == 2 else to_gray(small)
        if last is not None:
            backend(last, gray)
        last = gray
    return len(paths)


def _warm(_: int) -> int:
    import cv2  # noqa: F401

    import savo.kitti  # noqa: F401
    import savo.prep.flow  # noqa: F401
    import savo.prep.frames  # noqa: F401
    return 0


def bound_fps(root: Path, size, flow: str, processes: int) -> float:
    """Frames/s of decode + resize + flow alone, streams split into one chunk per process.

    The pool is started and its imports done before the clock starts, so the
    bound is the flow's own cost (prep's figure includes its worker start-up).
    """
    streams = [sorted((d / "image_0").glob("*.png")) for d in sorted((root / "sequences").iterdir())]
    chunks = []
    per = -(-sum(len(s) for s in streams) // processes)
    for s in streams:
        for a in range(0, len(s), per):
            chunks.append((s[a:a + per], size, flow))
    with mp.get_context("spawn").Pool(processes) as pool:
        pool.map(_warm, range(processes), chunksize=1)
        start = time.perf_counter()
        n = sum(pool.map(_flow_only, chunks, chunksize=1))
        return n / (time.perf_counter() - start)


def prep_fps(root: Path, size, flow: str, workers: int, out: Path) -> float:
    """Frames/s of `savo prep` run in this process (test split, every frame stored)."""
    from savo.prep import PrepConfig, prep

    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    summary = prep(PrepConfig(data_root=root, layout="odometry", out=out, split="test", size=size, flow=flow,
                              workers=workers, shard_frames=60), progress=False)
    return summary.counts["frames"] / (time.perf_counter() - start)


def command_fps(root: Path, size, flow: str, workers: int, out: Path, frames: int, backend: str = "auto") -> float:
    """Frames/s of a whole `savo prep --backend BACKEND` command (a new Python process), wall time."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "savo.cli", "prep", "--data-root", str(root), "--layout", "odometry",
           "--out", str(out), "--split", "test", "--size", f"{size[0]}x{size[1]}", "--flow", flow,
           "--workers", str(workers), "--backend", backend]
    env = dict(os.environ, SAVO_CONFIG=os.devnull)
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    return frames / (time.perf_counter() - start)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=SNIPPET, help="odometry tree of gray image_0 sequences")
    ap.add_argument("--size", default="416x128")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--flows", default="farneback,coarse2fine")
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--trials", type=int, default=3, help="median of N runs of each figure")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here (bench/record.py)")
    args = ap.parse_args()
    load_before = os.getloadavg()
    size = tuple(int(v) for v in args.size.split("x"))
    records = []
    with tempfile.TemporaryDirectory() as tmp:
        root = build_tree(Path(tmp) / "odo", args.repeat, args.data)
        n = sum(1 for _ in root.rglob("*.png"))
        print(f"{n} frames ({args.data.name} x{args.repeat}) -> {size[0]}x{size[1]}, "
              f"{os.cpu_count()} cores, {args.workers} workers; medians of {args.trials} runs")
        print(f"{'flow':12s} {'workers':>7s} {'bound f/s':>10s} {'prep() f/s':>10s} {'command f/s':>11s} "
              f"{'loky cmd f/s':>12s} {'prep()/bound':>12s} {'command/bound':>13s} {'loky cmd/bound':>14s}")
        for flow in args.flows.split(","):
            rows = {}
            for w in sorted({1, args.workers}):
                trials = []   # the four figures measured in turn, so a change of machine speed hits them alike
                for _ in range(args.trials):
                    trials.append((bound_fps(root, size, flow, w), prep_fps(root, size, flow, w, Path(tmp) / "out"),
                                   command_fps(root, size, flow, w, Path(tmp) / "out", n),
                                   command_fps(root, size, flow, w, Path(tmp) / "out", n, "loky")))
                b, p, c, lk = (statistics.median(col) for col in zip(*trials))
                ratio = [statistics.median(t[0] / t[k] for t in trials) for k in (1, 2, 3)]  # time over bound time
                rows[w] = c
                records.append({"flow": flow, "workers": w, "bound_fps": b, "prep_fps": p, "command_fps": c,
                                "loky_command_fps": lk, "prep_over_bound": ratio[0],
                                "command_over_bound": ratio[1], "loky_command_over_bound": ratio[2]})
                print(f"{flow:12s} {w:7d} {b:10.1f} {p:10.1f} {c:11.1f} {lk:12.1f} {ratio[0]:11.2f}x "
                      f"{ratio[1]:12.2f}x {ratio[2]:13.2f}x")
            if len(rows) > 1:
                print(f"{flow:12s} speed-up 1 -> {args.workers} workers (command): "
                      f"{rows[args.workers] / rows[1]:.2f}x")
    if args.json:
        import record

        record.write(args.json, "prep", {"frames": n, "data": args.data.name, "repeat": args.repeat,
                                         "size": list(size), "trials": args.trials, "rows": records},
                     load_before=load_before)


if __name__ == "__main__":
    main()
