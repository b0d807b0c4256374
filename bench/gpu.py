"""GPU readiness: images/s, s/step and peak memory of real training steps, with mixed precision on and off.

    python bench/gpu.py                                 # CUDA: sfmlearner and full, 416x128, batch 4, 8, 16, AMP on/off
    python bench/gpu.py --data cache/kitti --out bench_gpu.json
    python bench/gpu.py --device cpu --tiny             # 64x32, width 0.25, windows of 3, 2 steps: the CI check

A small synthetic shard set is rendered (``savo.synth``) and prepped (``savo.prep``)
into a temporary folder unless ``--data`` names one. For each preset, batch size
and AMP setting a :class:`savo.train.trainer.Trainer` is built exactly as
``savo train`` builds it (a fresh run folder in the temporary folder, the
preset's network, Adam, the GAN critic and its optimiser, AMP as ``--set
amp=...``) and ``Trainer.train_step`` — the real training step: losses,
backward, gradient clipping, optimiser steps, the critic's steps — runs
``--warmup`` times and then ``--steps`` timed times on one batch fetched
beforehand (so data loading is not timed; docs/train.md measures the loader).
images/s = batch × frames per window / (s/step). Peak memory is
``torch.cuda.max_memory_allocated`` over the timed steps on CUDA, the process's
peak resident set on CPU (which only grows, so later rows carry earlier ones).
On the CPU AMP is off whatever is asked (savo trains with autocast on CUDA
only); the rows say so in ``amp_effective``.

Writes a JSON (``--out``, default ``bench_gpu.json``) and prints a table and a
README row. ``--device cuda`` on a machine without a GPU is one sentence, exit 2.
A configuration that runs out of GPU memory is recorded as ``"oom": true``.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

FULL = dict(size=(416, 128), batches=(4, 8, 16), steps=10, warmup=3, width=1.0, frames=48, seq_len=9)
TINY = dict(size=(64, 32), batches=(2,), steps=2, warmup=0, width=0.25, frames=8, seq_len=3)


def make_shards(folder: Path, size, frames: int, window: int) -> Path:
    """Render one synthetic raw drive of ``frames`` frames at ``size`` and prep it (train split, every frame)."""
    from savo.prep.config import PrepConfig
    from savo.prep.pipeline import prep
    from savo.synth import synthesize

    synthesize(folder / "raw", layout="raw", drives=1, frames=frames, size=size, seed=0, progress=False)
    prep(PrepConfig(data_root=folder / "raw", layout="raw", out=folder / "shards", size=tuple(size), min_flow=0.0,
                    window=window, val_fraction=0.0, workers=1), progress=False)
    return folder / "shards"


def measure(data: Path, run_dir: Path, preset: str, batch_size: int, seq_len: int, amp: bool, size, width: float,
            device: str, steps: int, warmup: int) -> Dict[str, Any]:
    """One configuration through ``Trainer.train_step``: s/step, images/s, peak memory."""
    import torch

    from savo.train.config import build_config
    from savo.train.data import collate_windows
    from savo.train.distributed import setup
    from savo.train.trainer import Trainer

    config = build_config(cli=dict(data=data, out=run_dir, ablation=preset, steps=warmup + steps,
                                   batch_size=batch_size, seq_len=seq_len, size=tuple(size), width_mult=width,
                                   device=device, log_every=10 ** 6, tensorboard="off"),
                          overrides=[f"amp={'true' if amp else 'false'}", "val_split=none"])
    ctx = setup(config.device)
    row: Dict[str, Any] = {"preset": preset, "batch": batch_size, "seq_len": seq_len, "amp": amp,
                           "size": f"{size[0]}x{size[1]}", "steps": steps, "warmup": warmup}
    trainer = None
    try:
        trainer = Trainer(config, ctx, progress=False)
        row["amp_effective"] = bool(trainer.use_amp)
        row["amp_dtype"] = str(trainer.amp_dtype).replace("torch.", "") if trainer.use_amp else None
        loader = torch.utils.data.DataLoader(trainer.train_set, batch_size=batch_size, shuffle=False,
                                             drop_last=True, collate_fn=collate_windows)
        batch = next(iter(loader))
        trainer.system.train()

        def sync() -> None:
            if trainer.device.type == "cuda":
                torch.cuda.synchronize(trainer.device)

        for _ in range(warmup):
            trainer.train_step(batch)
        sync()
        if trainer.device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(trainer.device)
        t0 = time.perf_counter()
        for _ in range(steps):
            trainer.train_step(batch)
        sync()
        seconds = (time.perf_counter() - t0) / steps
        if trainer.device.type == "cuda":
            peak = torch.cuda.max_memory_allocated(trainer.device) / 2 ** 20
        else:
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        row.update({"s_per_step": seconds, "images_per_s": batch_size * seq_len / seconds, "peak_mib": peak,
                    "oom": False})
    except torch.cuda.OutOfMemoryError:
        row.update({"s_per_step": None, "images_per_s": None, "peak_mib": None, "oom": True})
    finally:
        del trainer
        if torch.cuda.is_available():
            torch.cuda.empty_cache()
    return row


def device_name(device: str) -> str:
    import platform

    import torch

    if device.startswith("cuda"):
        return torch.cuda.get_device_name(torch.device(device))
    return f"{platform.processor() or platform.machine()} CPU, {os.cpu_count()} cores"


def readme_row(result: Dict[str, Any]) -> str:
    """A Markdown table (header + this machine's row): images/s per preset and batch, AMP on / off, peak memory."""
    rows = result["rows"]
    presets = sorted({r["preset"] for r in rows}, key=[r["preset"] for r in rows].index)
    batches = sorted({r["batch"] for r in rows})

    def cell(preset: str, batch: int) -> str:
        got = {r["amp"]: r for r in rows if r["preset"] == preset and r["batch"] == batch}
        parts = []
        for amp in (True, False):
            r = got.get(amp)
            parts.append("–" if r is None else "OOM" if r["oom"] else f"{r['images_per_s']:.0f}")
        return " / ".join(parts)

    def peak(preset: str) -> str:
        done = [r for r in rows if r["preset"] == preset and not r["oom"]]
        return f"{max(r['peak_mib'] for r in done) / 1024:.1f}" if done else "–"

    head = ["machine", "torch", "size"] + [f"{p} b{b} img/s (AMP on / off)" for p in presets for b in batches]
    head += [f"{p} peak GiB" for p in presets]
    cells = [result["device_name"], result["torch"], result["size"]]
    cells += [cell(p, b) for p in presets for b in batches] + [peak(p) for p in presets]
    return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head), "| " + " | ".join(cells) + " |"])


def table(rows: List[Dict[str, Any]]) -> str:
    lines = [f"{'preset':<12} {'batch':>5} {'L':>2} {'amp':>5} {'s/step':>8} {'images/s':>9} {'peak MiB':>9}"]
    for r in rows:
        amp = (r.get("amp_dtype") or "on") if r.get("amp_effective") else "off" if not r["amp"] else "off*"
        if r["oom"]:
            lines.append(f"{r['preset']:<12} {r['batch']:>5} {r['seq_len']:>2} {amp:>5} {'OOM':>8}")
            continue
        lines.append(f"{r['preset']:<12} {r['batch']:>5} {r['seq_len']:>2} {amp:>5} {r['s_per_step']:>8.3f} "
                     f"{r['images_per_s']:>9.1f} {r['peak_mib']:>9.0f}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> Dict[str, Any]:
    import torch

    from savo.util.runtime import resolve_device, set_threads

    plan = dict(TINY if args.tiny else FULL)
    if args.steps is not None:
        plan["steps"] = args.steps
    if args.batches:
        plan["batches"] = tuple(int(b) for b in args.batches.split(","))
    device = resolve_device(args.device)  # --device cuda without a GPU: ConfigError, one sentence
    threads = set_threads(args.threads)
    presets = args.presets.split(",")
    seq_len = plan.get("seq_len", args.seq_len) if args.seq_len is None else args.seq_len
    seq_lens = {p: (args.sfm_seq_len if p == "sfmlearner" else seq_len) for p in presets}
    started, load_before = time.perf_counter(), os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="savo-bench-gpu-") as tmp:
        data = Path(args.data) if args.data else make_shards(Path(tmp), plan["size"], plan["frames"],
                                                             max(seq_lens.values()))
        rendered = time.perf_counter() - started
        rows = []
        for preset in presets:
            for batch in plan["batches"]:
                for amp in (True, False):
                    run_dir = Path(tmp) / f"run-{preset}-{batch}-{int(amp)}"
                    rows.append(measure(data, run_dir, preset, batch, seq_lens[preset], amp, plan["size"],
                                        plan["width"], str(device), plan["steps"], plan["warmup"]))
                    print("  " + table([rows[-1]]).splitlines()[1], file=sys.stderr, flush=True)
    return {"device": str(device), "device_name": device_name(str(device)), "torch": torch.__version__,
            "cuda": torch.version.cuda, "size": f"{plan['size'][0]}x{plan['size'][1]}", "width_mult": plan["width"],
            "threads": threads, "tiny": bool(args.tiny), "data": str(args.data) if args.data else "rendered",
            "setup_s": rendered, "seconds": time.perf_counter() - started, "load_before": load_before,
            "load_after": os.getloadavg(), "rows": rows}


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda", help="cuda (default), cuda:N or cpu")
    p.add_argument("--tiny", action="store_true",
                   help="64x32, width 0.25, batch 2, windows of 3, 2 steps without warm-up (the CI check)")
    p.add_argument("--data", help="a prep shard set to train on [default: render a small synthetic one]")
    p.add_argument("--presets", default="sfmlearner,full")
    p.add_argument("--batches", help="comma-separated batch sizes [default: 4,8,16; tiny: 2]")
    p.add_argument("--steps", type=int, help="timed steps per configuration [default: 10; tiny: 2]")
    p.add_argument("--seq-len", type=int, default=None,
                   help="window of the sequential presets [default: 9, savo train's; tiny: 3]")
    p.add_argument("--sfm-seq-len", type=int, default=3, help="snippet length of sfmlearner")
    p.add_argument("--threads", type=int, default=None, help="CPU threads [default: all cores]")
    p.add_argument("--out", default="bench_gpu.json", help="JSON file to write")
    args = p.parse_args(argv)
    from savo.errors import SavoError

    try:
        result = run(args)
    except SavoError as exc:
        print(f"bench/gpu.py: error: {exc}", file=sys.stderr)
        return 2
    import record

    record.write(args.out, "gpu", result, argv)
    print(f"{result['device_name']} ({result['device']}), torch {result['torch']}, {result['size']}, width "
          f"{result['width_mult']}, {result['threads']} CPU threads, {result['seconds']:.0f} s in all "
          f"({result['setup_s']:.0f} s making shards); load average before "
          f"{', '.join(f'{v:.2f}' for v in result['load_before'])}")
    print(table(result["rows"]))
    if any(r["amp"] and not r.get("amp_effective") for r in result["rows"]):
        print("off*: AMP asked for, but savo uses autocast on CUDA only, so these rows ran in float32.")
    print()
    print(readme_row(result))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
