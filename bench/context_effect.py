"""How much does the sequential model's motion context move its depth? Probe trained checkpoints.

For each checkpoint of a sequential preset, runs the first ``--frames`` frames of a stream (an odometry
sequence, flow computed as the checkpoint's prep did) and feeds DispNet the same images with each frame's
own context and with the context of the frame ``--shift`` places on
(:func:`savo.eval.context.context_effect`): the mean relative change of the finest disparity for the
global code, for DispNet's flow channels (``model.disp_flow=pixels``) and for both (docs/model.md,
"The motion context"; the inert design before it: docs/notes/flow-code-inert.md).

    python bench/context_effect.py RUN/checkpoints/last.pt [...] --seq SEQUENCE_DIR [--frames 80] [--shift 20]
                                   [--json OUT.json]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import torch


def probe(checkpoint: Path, seq: Path, frames: int, shift: int) -> dict:
    """:func:`savo.eval.context.context_effect` of one checkpoint on frames 1..``frames`` of ``seq``."""
    from savo.eval import infer
    from savo.eval.context import context_effect
    from savo.kitti import find_odometry_sequences

    system, source = infer.load(checkpoint, "cpu")
    streams = [s for s in find_odometry_sequences(seq.parent.parent) if s.sequence == seq.name]
    if not streams:
        raise SystemExit(f"{seq} holds no odometry image stream; pass --seq ROOT/sequences/NN.")
    items = list(source.sequence(streams[0].image_paths[:frames + 1], "probe", False))[1:]
    rgb = torch.cat([x for x, _ in items], 0)
    flows = torch.cat([f for _, f in items], 0)
    return {"checkpoint": str(checkpoint), "preset": system.preset.name, **context_effect(system, rgb, flows, shift)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoints", nargs="+", type=Path)
    ap.add_argument("--seq", type=Path, required=True, help="an odometry sequence folder (…/sequences/NN)")
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--shift", type=int, default=20)
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here (bench/record.py)")
    args = ap.parse_args()
    load_before = os.getloadavg()
    torch.set_num_threads(1)
    rows = []
    print(f"{'checkpoint':60s} {'|ctx|':>6s} {'code':>9s} {'flow':>9s} {'both':>9s} | {'code':>9s} {'flow':>9s} "
          f"{'both':>9s}   (disparity change, fraction | of the median-scaled disparity)")
    for ck in args.checkpoints:
        r = probe(ck, args.seq, args.frames, args.shift)
        rows.append(r)
        print(f"{str(ck)[-60:]:60s} {r['code_size']:6.2g} {r['code']:9.2e} {r['flow']:9.2e} {r['both']:9.2e} | "
              f"{r['code_shape']:9.2e} {r['flow_shape']:9.2e} {r['both_shape']:9.2e}")
    if args.json:
        sys.path.insert(0, str(Path(__file__).parent))
        import record

        record.write(args.json, "context_effect", {"rows": rows, "seq": str(args.seq), "frames": args.frames,
                                                   "shift": args.shift}, load_before=load_before)


if __name__ == "__main__":
    main()
