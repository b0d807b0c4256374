"""Benchmark the training input pipeline: shards against decoding PNGs and computing flow on the fly.

Three rates, in training windows (``--seq-len`` frames, default 9) per second:

- shards: :class:`savo.train.data.ShardWindows` over a `savo prep` output, with
  the training augmentation (flip, colour jitter), random windows, through a
  DataLoader with ``--workers`` workers (0 = the training process itself);
  and the same shards copied without their fletcher32 checksums (as savo wrote
  them before), measured in turn with them ``--trials`` times (medians), which
  gives what HDF5's check on every read costs;
- on the fly: what the shards replace, for the same windows: decode the
  ``seq_len`` PNGs, resize to the stored size, convert to gray and run
  Farnebäck on the ``seq_len - 1`` pairs (prep's code path, one process);
- model: the windows per second that training of ``--preset`` consumes
  (``batch × steps/s``, forward + backward + Adam step) at the same size.

Data: by default the real KITTI odometry snippets in tests/data (gray,
replicated to RGB), or any odometry tree given with ``--data``, prepped to
``--size`` with ``--split test`` so every frame is kept.

    python bench/loader.py [--data DIR] [--size 416x128] [--seq-len 9] [--windows 200] [--preset full]
                           [--width-mult 1.0] [--batch 4] [--steps 3] [--workers 0] [--threads 1] [--json FILE]

With the defaults every path runs on one core (torch threads 1, cv2 threads 1).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SNIPPET = REPO / "tests" / "data" / "kitti_odometry_snippet"


def shard_rate(cache: Path, seq_len: int, windows: int, workers: int) -> float:
    import torch

    from savo.train.data import Augment, ShardWindows, WindowSampler, collate_windows

    with warnings.catch_warnings():  # the copy without checksums says what it lacks
        warnings.simplefilter("ignore")
        ds = ShardWindows(cache, "test", seq_len, augment=Augment())
    sampler = WindowSampler(len(ds), seed=0)
    loader = torch.utils.data.DataLoader(ds, batch_size=1, sampler=sampler, num_workers=workers,
                                         collate_fn=collate_windows)
    served, t0 = 0, time.perf_counter()
    epoch = 0
    while served < windows:
        sampler.set_epoch(epoch)
        for _ in loader:
            served += 1
            if served >= windows:
                break
        epoch += 1
    return served / (time.perf_counter() - t0)


def without_checksums(cache: Path, out: Path) -> Path:
    """A copy of the shard set ``cache`` whose datasets carry no fletcher32 checksum (chunks and bytes as they are)."""
    import shutil

    import h5py

    shutil.copytree(cache, out)
    for path in sorted(out.rglob("*.h5")):
        plain = path.with_suffix(".plain")
        with h5py.File(path, "r") as src, h5py.File(plain, "w") as dst:
            for key in src:
                ds = src[key]
                dst.create_dataset(key, data=ds[()], chunks=ds.chunks, maxshape=ds.maxshape)
            dst.attrs.update(dict(src.attrs))
        plain.replace(path)
    return out


def on_the_fly_rate(seq_len: int, size, windows: int, data: Path = SNIPPET) -> float:
    import cv2
    import numpy as np
    import torch

    from savo.kitti import read_image
    from savo.prep.flow import load_backend
    from savo.prep.frames import resize_frame, to_gray

    cv2.setNumThreads(1)
    backend = load_backend("farneback")
    seqs = [sorted((d / "image_0").glob("*.png")) for d in sorted((data / "sequences").iterdir())]
    starts = [(s, i) for s, paths in enumerate(seqs) for i in range(len(paths) - seq_len + 1)]
    rng = np.random.default_rng(0)
    count = min(windows, 40)  # slow: a smaller sample gives the rate
    t0 = time.perf_counter()
    for j in rng.choice(len(starts), size=count):
        s, i = starts[j]
        frames = [resize_frame(read_image(p), size) for p in seqs[s][i:i + seq_len]]
        gray = [to_gray(f) for f in frames]
        flows = [backend(a, b) for a, b in zip(gray[:-1], gray[1:])]
        torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).float().div_(255)
        torch.from_numpy(np.stack(flows)).permute(0, 3, 1, 2)
    return count / (time.perf_counter() - t0)


def model_rate(cache: Path, preset: str, seq_len: int, width_mult: float, batch: int, steps: int) -> float:
    import torch

    from savo.train.data import ShardWindows, collate_windows
    from savo.train.config import LossWeights, ModelConfig
    from savo.train.kinds import make_system

    ds = ShardWindows(cache, "test", seq_len)
    system = make_system(preset, ModelConfig(width_mult=width_mult, size=ds.size, seq_len=seq_len))
    opt = torch.optim.Adam(system.generator_parameters(), lr=1e-4)
    batch_data = collate_windows([ds[i] for i in range(batch)])
    weights = LossWeights()
    for i in range(steps + 1):
        if i == 1:  # the first step warms up the allocator
            t0 = time.perf_counter()
        opt.zero_grad()
        system.losses(batch_data, weights).total.backward()
        opt.step()
    return batch * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=SNIPPET, help="KITTI odometry tree (gray image_0 sequences)")
    ap.add_argument("--size", default="416x128")
    ap.add_argument("--seq-len", type=int, default=9)
    ap.add_argument("--windows", type=int, default=200)
    ap.add_argument("--preset", default="full")
    ap.add_argument("--width-mult", type=float, default=1.0)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the main process")
    ap.add_argument("--trials", type=int, default=3, help="shard rates with and without checksums: median of N")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here (bench/record.py)")
    args = ap.parse_args()
    load_before = os.getloadavg()
    size = tuple(int(v) for v in args.size.split("x"))

    import torch

    torch.set_num_threads(args.threads)  # every path gets the same cores (cv2 runs on one)

    from savo.prep import PrepConfig, prep

    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        prep(PrepConfig(data_root=args.data, layout="odometry", out=cache, split="test", size=size, workers=1),
             progress=False)
        plain = without_checksums(cache, Path(tmp) / "plain")
        pairs = [(shard_rate(cache, args.seq_len, args.windows, args.workers),
                  shard_rate(plain, args.seq_len, args.windows, args.workers)) for _ in range(args.trials)]
        shards, unchecked = (statistics.median(col) for col in zip(*pairs))
        check_cost = statistics.median(b / a for a, b in pairs)  # time with checksums over time without
        fly = on_the_fly_rate(args.seq_len, size, args.windows, args.data)
        model = model_rate(cache, args.preset, args.seq_len, args.width_mult, args.batch, args.steps)
    print(f"windows of {args.seq_len} frames at {size[0]}x{size[1]}, torch threads {torch.get_num_threads()}, "
          f"{os.cpu_count()} cores")
    print(f"| source | windows/s | vs on the fly |\n|---|---|---|")
    print(f"| shards (ShardWindows, augment, {args.workers} workers) | {shards:.1f} | {shards / fly:.1f}x |")
    print(f"| the same shards without checksums | {unchecked:.1f} | {unchecked / fly:.1f}x |")
    print(f"| on the fly (PNG decode + resize + Farneback) | {fly:.2f} | 1.0x |")
    print(f"| model consumes ({args.preset}, width {args.width_mult}, batch {args.batch}) | {model:.2f} | "
          f"{model / fly:.1f}x |")
    print(f"reading with fletcher32 checksums takes {check_cost:.3f}x the time without (median of {args.trials} "
          "pairs)")
    if args.json:
        import record

        record.write(args.json, "loader", {
            "data": args.data.name, "size": list(size), "seq_len": args.seq_len, "threads": torch.get_num_threads(),
            "workers": args.workers, "preset": args.preset, "width_mult": args.width_mult, "batch": args.batch,
            "shards_windows_per_s": shards, "on_the_fly_windows_per_s": fly, "model_windows_per_s": model,
            "checksum_read_cost": check_cost, "trials": args.trials},
            load_before=load_before)


if __name__ == "__main__":
    main()
