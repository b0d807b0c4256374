"""Seconds per training step and peak memory of the ablation presets, per image size and thread count.

    python bench/model.py                                   # sfmlearner and full, 128x64 and 416x128, 1 and 2 threads
    python bench/model.py --presets all --sizes 416x128 --threads 2 --seq-len 9
    python bench/model.py --sizes 128x64 --threads 1 --compile      # eager and torch.compile side by side
    python bench/model.py --sizes 128x64 --profile                  # torch.profiler top costs of one step
    git archive OLD savo | tar -x -C /tmp/old && python bench/model.py --before /tmp/old   # before / after rows
    python bench/model.py --sizes 128x64 --threads 1 --rounds 5    # medians of 5 interleaved rounds, ratio per round
    python bench/model.py --sizes 128x64 --threads 1 --optimizer   # with the generator's Adam update in each step

One step = ``system.losses`` + backward of the total, plus the critic's loss
and backward for GAN presets; no optimiser update unless ``--optimizer``, which
adds the generator's Adam step as the trainer makes it (``savo.train.builders.adam``;
``torch.optim.Adam`` for a ``--before`` tree that has none). Inputs are random images
and flows (the cost does not depend on the content). Every measurement runs in
a fresh subprocess whose torch threads are set (savo.util.runtime.set_threads)
before its first torch operation; the memory column is that process's peak
resident set size on CPU (weights, activations and the Python/torch runtime
together), ``torch.cuda.max_memory_allocated`` on CUDA. ``sfmlearner`` runs
one snippet of ``--sfm-seq-len`` frames (3 by default, as SfMLearner), the
sequential presets windows of ``--seq-len`` frames (3 by default: the same
frames per window, so the ratio to sfmlearner compares equal inputs). The
machine's load average is printed before and after, since other work on a
shared machine slows every row. With ``--rounds N`` every preset is measured N
times, the presets interleaved (sfmlearner, full, sfmlearner, full, ...), each
row is the median over the rounds, and the ratio of each preset to the
sfmlearner step of the same round is printed per round: a ratio between two
presets moves less from round to round than either step does.
"""

from __future__ import annotations

import argparse
import json
import os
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
            warmup: int, compiled: bool = False, profile: bool = False, optimizer: bool = False) -> Dict[str, object]:
    """Seconds per step (mean over ``reps``), peak memory (MiB) and, with ``profile``, the top costs of one step;
    with ``optimizer`` each step ends with the generator's Adam update."""
    import torch

    from savo.train.config import LossWeights, ModelConfig
    from savo.train.kinds import make_system

    torch.manual_seed(0)
    w, h = size
    system = make_system(preset, ModelConfig(width_mult=width, size=(w, h), seq_len=seq_len)).to(device)
    if compiled:
        from savo.train.builders import compile_system

        compile_system(system, device)
    weights = LossWeights()
    data = _batch(batch, seq_len, w, h, device)
    opt = None
    if optimizer:
        try:
            from savo.train.builders import adam
        except ImportError:  # a --before tree from before the fused Adam
            adam = torch.optim.Adam
        opt = adam([p for p in system.generator_parameters() if p.requires_grad], lr=2e-4)

    def step() -> None:
        system.zero_grad(set_to_none=True)
        out = system.losses(data, weights)
        out.total.backward()
        if opt is not None:
            opt.step()
        if system.discriminator is not None:
            system.critic_loss(data, out, weights).backward()

    def sync() -> None:
        if device == "cuda":
            torch.cuda.synchronize()

    t0 = time.perf_counter()
    for _ in range(warmup):
        step()
    sync()
    first = (time.perf_counter() - t0) / max(1, warmup)
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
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
    row: Dict[str, object] = {"preset": preset, "device": device, "size": f"{w}x{h}", "seq_len": seq_len,
                              "threads": torch.get_num_threads(), "compiled": compiled, "optimizer": optimizer,
                              "s_per_step": seconds,
                              "first_step_s": first, "peak_mib": peak, "params_m": params}
    if profile:
        from torch.profiler import ProfilerActivity
        from torch.profiler import profile as torch_profile

        with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
            step()
        total = sum(e.self_cpu_time_total for e in prof.key_averages())
        top = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)[:8]
        row["profile"] = [{"op": e.key, "self_s": e.self_cpu_time_total / 1e6, "share": e.self_cpu_time_total / total,
                           "calls": e.count} for e in top]
        row["modules"] = module_costs(system, step)
    return row


def module_costs(system, step) -> Dict[str, float]:
    """Forward seconds of each network of ``system`` in one step (forward hooks; backward not split)."""
    spent: Dict[str, float] = {}
    handles = []
    for name, module in system.named_children():
        def pre(_m, _inp, name=name):
            spent.setdefault(name, 0.0)
            spent[name + ".t0"] = time.perf_counter()

        def post(_m, _inp, _out, name=name):
            spent[name] += time.perf_counter() - spent.pop(name + ".t0")

        handles += [module.register_forward_pre_hook(pre), module.register_forward_hook(post)]
    try:
        step()
    finally:
        for h in handles:
            h.remove()
    return spent


def _run_subprocess(preset: str, args: argparse.Namespace, size: str, threads: int, compiled: bool,
                    profile: bool, tree: "str | None" = None) -> Dict[str, object]:
    seq_len = args.sfm_seq_len if preset == "sfmlearner" else args.seq_len
    cmd = [sys.executable, __file__, "--one", preset, "--device", "cpu", "--sizes", size, "--batch", str(args.batch),
           "--seq-len", str(seq_len), "--width-mult", str(args.width_mult), "--reps", str(args.reps),
           "--warmup", str(args.warmup), "--threads", str(threads)]
    cmd += ["--compile"] if compiled else []
    cmd += ["--profile"] if profile else []
    cmd += ["--optimizer"] if args.optimizer else []
    env = dict(os.environ, PYTHONPATH=tree) if tree else None
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row["code"] = "before" if tree else "this"
    return row


def table(rows: List[Dict[str, object]]) -> str:
    """Plain-text table of the measurements, with each row's ratio to sfmlearner at the same size and threads."""
    def key(r):
        return r["size"], r["threads"], r["compiled"], r.get("code", "this")

    base = {key(r): r["s_per_step"] for r in rows if r["preset"] == "sfmlearner"}
    lines = [f"{'preset':<20} {'code':>6} {'size':>8} {'L':>2} {'thr':>3} {'compile':>7} {'s/step':>8} {'× sfm':>6} "
             f"{'1st step s':>10} {'peak MiB':>9} {'params M':>9}"]
    for r in rows:
        ref = base.get(key(r))
        ratio = f"{r['s_per_step'] / ref:6.2f}" if ref else f"{'–':>6}"
        lines.append(f"{r['preset']:<20} {r.get('code', 'this'):>6} {r['size']:>8} {r['seq_len']:>2} {r['threads']:>3} "
                     f"{'yes' if r['compiled'] else 'no':>7} {r['s_per_step']:>8.3f} {ratio} "
                     f"{r['first_step_s']:>10.2f} {r['peak_mib']:>9.0f} {r['params_m']:>9.2f}")
    return "\n".join(lines)


def _row_key(r: Dict[str, object]):
    return r["preset"], r["size"], r["threads"], r["compiled"], r.get("code", "this")


def median_rows(rows: List[Dict[str, object]]) -> List[Dict[str, object]]:
    """One row per preset, size, threads, compilation and code: the round with the median s/step
    (of an even count, the faster middle one), its ``rounds`` field the number of rounds."""
    groups: Dict[object, List[Dict[str, object]]] = {}
    for r in rows:
        groups.setdefault(_row_key(r), []).append(r)
    out = []
    for group in groups.values():
        ranked = sorted(group, key=lambda r: r["s_per_step"])
        out.append(dict(ranked[(len(ranked) - 1) // 2], rounds=len(group)))
    return out


def round_ratios(rows: List[Dict[str, object]]) -> str:
    """Each preset's s/step over sfmlearner's in the same round, size, threads and code, round by round."""
    base = {(r["round"], r["size"], r["threads"], r["compiled"], r.get("code", "this")): r["s_per_step"]
            for r in rows if r["preset"] == "sfmlearner"}
    ratios: Dict[object, List[float]] = {}
    for r in rows:
        ref = base.get((r["round"], r["size"], r["threads"], r["compiled"], r.get("code", "this")))
        if ref and r["preset"] != "sfmlearner":
            ratios.setdefault(_row_key(r), []).append(r["s_per_step"] / ref)
    lines = ["ratio to the same round's sfmlearner step (preset, size, threads, code: per round; median):"]
    for (preset, size, threads, compiled, code), vals in ratios.items():
        lines.append(f"  {preset} {size} {threads} thr {code}{' compiled' if compiled else ''}: "
                     + " ".join(f"{v:.2f}" for v in vals) + f"; median {sorted(vals)[(len(vals) - 1) // 2]:.2f}")
    return "\n".join(lines)


def profile_text(rows: List[Dict[str, object]]) -> str:
    """The profiled rows: top operators by self CPU time, and forward seconds per network."""
    lines = []
    for r in rows:
        if "profile" not in r:
            continue
        lines.append(f"{r['preset']} at {r['size']}, L {r['seq_len']}, {r['threads']} thread(s), "
                     f"{r['s_per_step']:.3f} s/step:")
        for p in r["profile"]:
            lines.append(f"  {p['op']:<40} {p['self_s']:7.3f} s  {100 * p['share']:5.1f} %  {p['calls']:>5} calls")
        lines.append("  forward per network: " + ", ".join(f"{k} {v:.3f} s" for k, v in r["modules"].items()))
    return "\n".join(lines)


def main(argv: List[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="128x64,416x128", help="comma-separated WxH")
    p.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--seq-len", type=int, default=3, help="window of the sequential presets")
    p.add_argument("--sfm-seq-len", type=int, default=3, help="snippet length of sfmlearner")
    p.add_argument("--width-mult", type=float, default=1.0)
    p.add_argument("--reps", type=int, default=2)
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--rounds", type=int, default=1, help="measure every preset this many times, interleaved; "
                   "rows are medians")
    p.add_argument("--presets", default="sfmlearner,full", help="comma-separated, or all")
    p.add_argument("--compile", action="store_true", help="also measure torch.compile'd networks")
    p.add_argument("--profile", action="store_true", help="torch.profiler top costs of one step (first size, 1 thread)")
    p.add_argument("--optimizer", action="store_true", help="end every step with the generator's Adam update, "
                   "as a training step does")
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    p.add_argument("--before", help="also measure the savo package of this source tree (e.g. an older commit's "
                   "`git archive`), row by row beside this one")
    p.add_argument("--json", help="also write the rows to this JSON file")
    p.add_argument("--one", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    sizes = [tuple(int(v) for v in s.lower().split("x")) for s in args.sizes.split(",")]
    if args.one:
        try:
            from savo.util.runtime import set_threads
        except ImportError:  # a savo from before --threads (--before): set torch's threads directly
            def set_threads(n):
                import torch

                torch.set_num_threads(n)
                torch.set_num_interop_threads(n)

        set_threads(int(args.threads))  # before the first torch operation of this process
        print(json.dumps(measure(args.one, args.device, sizes[0], args.batch, args.seq_len, args.width_mult,
                                 args.reps, args.warmup, args.compile, args.profile, args.optimizer)))
        return
    from savo.train.presets import PRESETS

    presets = list(PRESETS) if args.presets == "all" else args.presets.split(",")
    threads = [int(t) for t in args.threads.split(",")]
    load_before = os.getloadavg()
    rows = []
    if args.device == "cuda":
        for name in presets:
            seq_len = args.sfm_seq_len if name == "sfmlearner" else args.seq_len
            for size in sizes:
                rows.append(measure(name, "cuda", size, args.batch, seq_len, args.width_mult, args.reps, args.warmup,
                                    optimizer=args.optimizer))
    else:
        for round_no in range(args.rounds):
            for size in args.sizes.split(","):
                for n in threads:
                    for name in presets:
                        if args.before:
                            rows.append(dict(_run_subprocess(name, args, size, n, False, False, args.before),
                                             round=round_no))
                            print(f"  {name} {size} {n} thread(s) before: {rows[-1]['s_per_step']:.3f} s/step",
                                  file=sys.stderr, flush=True)
                        for compiled in ([False, True] if args.compile else [False]):
                            profile = (args.profile and n == 1 and size == args.sizes.split(",")[0]
                                       and not compiled and round_no == 0)
                            rows.append(dict(_run_subprocess(name, args, size, n, compiled, profile), round=round_no))
                            print(f"  {name} {size} {n} thread(s){' compiled' if compiled else ''}: "
                                  f"{rows[-1]['s_per_step']:.3f} s/step", file=sys.stderr, flush=True)
    import torch

    print(f"batch {args.batch}, width {args.width_mult}, reps {args.reps} after {args.warmup} warm-up, "
          f"{'with' if args.optimizer else 'without'} the optimiser update, "
          f"torch {torch.__version__}, {os.cpu_count()} CPUs; load average before "
          f"{', '.join(f'{v:.2f}' for v in load_before)}, after {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    profiles = profile_text(rows) if args.profile else ""
    per_round = rows
    if args.rounds > 1:
        print(round_ratios(rows))
        rows = median_rows(rows)
    print(table(rows))
    if profiles:
        print(profiles)
    if args.json:
        import record

        record.write(args.json, "model", {"batch": args.batch, "width_mult": args.width_mult, "reps": args.reps,
                                          "rounds": args.rounds, "optimizer": args.optimizer, "rows": rows,
                                          "per_round": per_round if args.rounds > 1 else []}, argv, load_before)


if __name__ == "__main__":
    main()
