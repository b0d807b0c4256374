"""Benchmark of ``savo synth``: frames rendered per second at 416x128 and 1242x375, and the demo-sized dataset.

Run from the project root:  python bench/synth.py [--frames 40] [--demo-frames 300] [--pictures docs/images]
                                                  [--json synth.json]

Rendering is single-process numpy; on a shared machine run it when the load is low
and read the figures as upper bounds of the time taken (the CPU-time rate is what one
process gets from a whole core).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def render_rate(size: tuple[int, int], frames: int) -> tuple[float, float]:
    """Frames per second of rendering one drive (RGB, depth and moving mask, left camera) at ``size``:
    by the wall clock and by this process's CPU time (which other jobs on the machine barely change)."""
    from savo.synth.drive import make_drive

    d = make_drive(0, 0, frames, size)
    t, c = time.perf_counter(), time.process_time()
    for _ in d.frames():
        pass
    return frames / (time.perf_counter() - t), frames / (time.process_time() - c)


def demo_time(frames: int, workers: int = 1) -> float:
    """Seconds ``synthesize`` takes to write ``frames`` frames at 416x128 in the raw layout (2 drives)."""
    from savo.synth import synthesize

    out = Path(tempfile.mkdtemp(prefix="savo_synth_bench_"))
    try:
        t = time.perf_counter()
        synthesize(out, "raw", drives=2, frames=frames // 2, size=(416, 128), seed=0, progress=False,
                   workers=workers)
        return time.perf_counter() - t
    finally:
        shutil.rmtree(out)


def save_pictures(folder: Path, seed: int = 1000, drive: int = 0, frame: int = 240) -> None:
    """Write ``synth_frame.png`` (RGB) and ``synth_depth.png`` (inverse depth, sky black, moving cars
    outlined) at 1242x375: frame ``frame`` of held-out drive ``drive`` of bench/learn.py (seed 1000)."""
    import cv2

    from savo.kitti import write_png
    from savo.synth.drive import make_drive, render_frame

    d = make_drive(seed, drive, frame + 1, (1242, 375))
    rgb, depth, moving = render_frame(d, frame, d.poses(2)[frame], 2)
    inv = np.where(depth > 0, 1.0 / np.maximum(depth, 1e-3), 0.0)
    grey = np.clip(inv / inv.max() * 255.0, 0, 255).astype(np.uint8)
    colour = cv2.cvtColor(cv2.applyColorMap(grey, cv2.COLORMAP_MAGMA), cv2.COLOR_BGR2RGB)
    colour[depth == 0] = 0
    edge = moving & ~cv2.erode(moving.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    colour[edge] = (0, 255, 255)
    folder.mkdir(parents=True, exist_ok=True)
    write_png(folder / "synth_frame.png", rgb)
    write_png(folder / "synth_depth.png", colour)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40, help="frames per size for the render rate")
    ap.add_argument("--demo-frames", type=int, default=300, help="frames of the demo-sized dataset (0: skip)")
    ap.add_argument("--pictures", type=Path, default=None, help="also write the docs pictures into this folder")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here (bench/record.py)")
    args = ap.parse_args()
    load_before = os.getloadavg()
    print(f"machine: {os.cpu_count()} cores, load average {load_before[0]:.1f}")
    results = {"render": [], "synthesize": []}
    for size, n in (((416, 128), args.frames), ((1242, 375), max(3, args.frames // 8))):
        wall, cpu = render_rate(size, n)
        results["render"].append({"size": list(size), "frames": n, "frames_per_s": wall, "frames_per_cpu_s": cpu})
        print(f"render {size[0]}x{size[1]}: {wall:.1f} frames/s by the clock, {cpu:.1f} by CPU time ({n} frames)")
    if args.demo_frames:
        for workers in (1, 2):
            sec = demo_time(args.demo_frames, workers)
            results["synthesize"].append({"frames": args.demo_frames, "workers": workers, "seconds": sec})
            print(f"synthesize raw 416x128, {args.demo_frames} frames (RGB, depth, LiDAR, OXTS), "
                  f"{workers} worker(s): {sec:.1f} s")
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    if args.json:
        import record

        record.write(args.json, "synth", results, load_before=load_before)
    if args.pictures:
        save_pictures(args.pictures)
        print(f"wrote {args.pictures}/synth_frame.png and synth_depth.png")


if __name__ == "__main__":
    main()
