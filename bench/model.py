"""Forward+backward time per step and peak memory of every ablation preset.

    python bench/model.py                       # 416×128, batch 4, seq len 9, CPU (+ CUDA when present)
    python bench/model.py --reps 1 --warmup 0 --presets sfmlearner,full --device cpu

One step = ``compute_losses`` + backward of the total, plus the critic's loss
and backward for GAN presets (no optimiser update). Inputs are random images
and flows (the cost does not depend on the content). On CPU every preset runs
in its own subprocess and the memory column is that process's peak resident
set size (weights, activations and the Python/torch runtime together); on
CUDA it is ``torch.cuda.max_memory_allocated``. ``sfmlearner`` runs one
snippet of ``seq_len`` frames (its PoseNet takes seq_len − 1 sources).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from typing import Dict, List


def _batch(b: int, n: int, w: int, h: int, device: str):
    import torch

    K = torch.tensor([[0.58 * w, 0, 0.5 * w], [0, 1.92 * h, 0.5 * h], [0, 0, 1.0]], device=device)
    return {"rgb": torch.rand(b, n, 3, h, w, device=device), "flow": torch.randn(b, n - 1, 2, h, w, device=device),
            "K": K.expand(b, 3, 3).contiguous()}


def measure(preset: str, device: str, size, batch: int, seq_len: int, width: float, reps: int,
            warmup: int) -> Dict[str, float]:
    """Seconds per step (mean over ``reps``) and peak memory (MiB) for one preset on one device."""
    import torch

    from savo.train.system import LossWeights, ModelConfig, SavoSystem, compute_losses, critic_loss

    torch.manual_seed(0)
    w, h = size
    system = SavoSystem(preset, ModelConfig(width_mult=width, size=(w, h), seq_len=seq_len)).to(device)
    weights = LossWeights()
    data = _batch(batch, seq_len, w, h, device)

    def step() -> None:
        system.zero_grad(set_to_none=True)
        out = compute_losses(system, data, weights)
        out.total.backward()
        if system.discriminator is not None:
            critic_loss(system, data, out, weights).backward()

    def sync() -> None:
        if device == "cuda":
            torch.cuda.synchronize()

    for _ in range(warmup):
        step()
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    sync()
    t0 = time.perf_counter()
    for _ in range(reps):
        step()
    sync()
    seconds = (time.perf_counter() - t0) / reps
    if device == "cuda":
        peak = torch.cuda.max_memory_allocated() / 2 ** 20
    else:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    params = sum(p.numel() for p in system.parameters()) / 1e6
    return {"preset": preset, "device": device, "s_per_step": seconds, "peak_mib": peak, "params_m": params}


def _run_cpu_subprocess(preset: str, args: argparse.Namespace) -> Dict[str, float]:
    cmd = [sys.executable, __file__, "--one", preset, "--device", "cpu", "--size", args.size,
           "--batch", str(args.batch), "--seq-len", str(args.seq_len), "--width-mult", str(args.width_mult),
           "--reps", str(args.reps), "--warmup", str(args.warmup)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def table(rows: List[Dict[str, float]]) -> str:
    """Plain-text table of the measurements."""
    lines = [f"{'preset':<20} {'device':<6} {'s/step':>8} {'peak MiB':>9} {'params M':>9}"]
    for r in rows:
        lines.append(f"{r['preset']:<20} {r['device']:<6} {r['s_per_step']:>8.3f} {r['peak_mib']:>9.0f} "
                     f"{r['params_m']:>9.2f}")
    return "\n".join(lines)


def main(argv: List[str] | None = None) -> None:
    from savo.train.presets import PRESETS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", default="416x128", help="WxH")
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--seq-len", type=int, default=9)
    p.add_argument("--width-mult", type=float, default=1.0)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--presets", default=",".join(PRESETS))
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    p.add_argument("--one", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    size = tuple(int(v) for v in args.size.lower().split("x"))
    if args.one:
        r = measure(args.one, args.device, size, args.batch, args.seq_len, args.width_mult, args.reps, args.warmup)
        print(json.dumps(r))
        return
    import torch
    from tqdm import tqdm

    devices = ["cpu"] if args.device in ("auto", "cpu") else []
    if args.device == "cuda" or (args.device == "auto" and torch.cuda.is_available()):
        devices.append("cuda")
    jobs = [(d, n) for d in devices for n in args.presets.split(",")]
    rows = []
    for device, name in tqdm(jobs, desc="bench", unit="preset"):
        if device == "cpu":
            rows.append(_run_cpu_subprocess(name, args))
        else:
            rows.append(measure(name, device, size, args.batch, args.seq_len, args.width_mult, args.reps,
                                args.warmup))
    print(f"size {args.size}, batch {args.batch}, seq len {args.seq_len}, width {args.width_mult}, "
          f"reps {args.reps}, torch {torch.__version__}, {torch.get_num_threads()} CPU threads")
    print(table(rows))


if __name__ == "__main__":
    main()
