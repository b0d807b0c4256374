"""How much does the sequential model's flow context move its depth? Probe trained checkpoints.

For each checkpoint of a sequential preset, runs the first ``--frames``
frames of a stream (an odometry sequence with flow computed as the
checkpoint's prep did), computes the flow codes and the LSTM contexts, and
feeds DispNet the same images with four contexts: the stream's own, the
stream's mean context, zeros, and another frame's context (shifted by
``--shift`` frames). Prints the codes' and contexts' magnitudes, the
bottleneck features' magnitude and the mean relative change of the finest
disparity under each replacement (docs/notes/flow-code-inert.md).

    python bench/context_effect.py RUN/checkpoints/last.pt [...] --seq SEQUENCE_DIR [--frames 80] [--shift 20]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch


def probe(checkpoint: Path, seq: Path, frames: int, shift: int) -> dict:
    """Magnitudes and disparity changes of one checkpoint on the first ``frames`` frames of ``seq``."""
    from savo.eval import infer
    from savo.kitti import find_odometry_sequences
    from savo.train.models.common import normalise_input

    system, source = infer.load(checkpoint, "cpu")
    if getattr(system, "flow_encoder", None) is None:
        raise SystemExit(f"{checkpoint} is not a sequential preset (it has no flow encoder).")
    streams = [s for s in find_odometry_sequences(seq.parent.parent) if s.sequence == seq.name]
    if not streams:
        raise SystemExit(f"{seq} holds no odometry image stream; pass --seq ROOT/sequences/NN.")
    stream = streams[0]
    items = list(source.sequence(stream.image_paths[:frames + 1], "probe", False))[1:]
    rgb = torch.cat([x for x, _ in items], 0)
    flows = torch.cat([f for _, f in items], 0)
    with torch.no_grad():
        codes = system.flow_encoder(flows)
        ctx = system.sequence(codes[None])[0][0] if system.sequence is not None else codes
        h = normalise_input(rgb, system.disp_net.input_norm)
        for block in system.disp_net.encoder:
            h = block(h)
        disp = system.disp_net(rgb, ctx)[0]

        def change(other: torch.Tensor) -> float:
            return float(((system.disp_net(rgb, other)[0] - disp).abs() / disp).mean())

        return {"code": float(codes.abs().mean()), "code_std": float(codes.std(0).mean()),
                "context_std": float(ctx.std(0).mean()), "bottleneck": float(h.abs().mean()),
                "mean_context": change(ctx.mean(0, keepdim=True).expand_as(ctx)),
                "zero_context": change(torch.zeros_like(ctx)), "other_context": change(ctx.roll(shift, 0))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoints", nargs="+", type=Path)
    ap.add_argument("--seq", type=Path, required=True, help="an odometry sequence folder (…/sequences/NN)")
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--shift", type=int, default=20)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"{'checkpoint':50s} {'|code|':>8s} {'code std':>8s} {'ctx std':>8s} {'|h|':>8s} "
          f"{'mean ctx':>9s} {'zeros':>9s} {'other':>9s}   (disparity change, fraction)")
    for ck in args.checkpoints:
        r = probe(ck, args.seq, args.frames, args.shift)
        print(f"{str(ck)[-50:]:50s} {r['code']:8.2g} {r['code_std']:8.2g} {r['context_std']:8.2g} "
              f"{r['bottleneck']:8.2g} {r['mean_context']:9.1e} {r['zero_context']:9.1e} {r['other_context']:9.1e}")


if __name__ == "__main__":
    main()
