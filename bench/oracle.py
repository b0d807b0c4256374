"""What can a global motion code give depth? The sequential model trained with three contexts, scored alike.

The context of each frame comes from one of:

- ``flow``: savo's flow encoder on the frame's incoming flow (the model as configured);
- ``oracle``: the true motion of the step into the frame (the 6-vector of ``T_{t−1,t}`` from the
  ground-truth poses: translation in metres, axis-angle in units of 0.02 rad), embedded by a learned
  linear layer in place of the flow encoder: the most any global motion code could know;
- ``zeros``: no motion at all (the flow encoder's output replaced by zeros; the LSTM still runs).

Everything else is the same run (preset, options, seed, steps, data), so the difference in depth between
``oracle`` and ``zeros`` bounds what a global code can add, and ``flow`` shows how much of it the flow code
reaches. The ground truth enters here only: savo's trainer and inference read frames, flow and intrinsics.

    python bench/oracle.py --data bench_learn [--arm NAME=CONTEXT[,KEY=VALUE...] ...] [--preset flow-lstm] [--steps 1500]
                           [--seeds 0,1] [--score-on val|heldout] [--set KEY=VALUE ...] [--out bench_oracle]

``--data`` is a folder that bench/learn.py prepared (synth/, cache/, and synth_val/ or synth_test/:
``python bench/learn.py --out DIR --presets '' --score-on val``). Writes ``<out>/oracle.md`` and ``<out>/oracle.json`` (a bench/record.py record for bench/report.py); a
rerun reuses finished runs and their scores (``<run>/oracle_score.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

sys.path.insert(0, str(Path(__file__).parent))

CONTEXTS = ("flow", "oracle", "zeros")
#: Units of the oracle's rotation (rad): a frame's yaw in a turn at 10 Hz is of this order.
ROTATION_UNIT = 0.02


def motion_vectors(poses: np.ndarray) -> np.ndarray:
    """(N−1)×6 true steps ``T_{t−1,t} = inv(T_w_c[t−1]) @ T_w_c[t]`` as (translation m, axis-angle / ROTATION_UNIT)."""
    from savo.geometry import mat_to_pose_vec

    rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    vec = mat_to_pose_vec(torch.from_numpy(rel).double()).float()
    vec[:, 3:] /= ROTATION_UNIT
    return vec.numpy()


def mirrored(vec: np.ndarray) -> np.ndarray:
    """Steps of the horizontally flipped images (x → −x): translation (−x, y, z), rotation (x, −y, −z)."""
    return vec * np.array([-1, 1, 1, 1, -1, -1], dtype=vec.dtype)


class OracleEncoder(nn.Module):
    """A learned linear code of the true step: B×6 → B×D (in place of the flow encoder)."""

    def __init__(self, code_dim: int) -> None:
        super().__init__()
        self.proj = nn.Linear(6, code_dim)
        self.code_dim = code_dim

    def forward(self, motion: torch.Tensor) -> torch.Tensor:
        return self.proj(motion)


class ZeroEncoder(nn.Module):
    """No motion: the flow encoder's output replaced by zeros B×D."""

    def __init__(self, code_dim: int) -> None:
        super().__init__()
        self.code_dim = code_dim

    def forward(self, flow: torch.Tensor) -> torch.Tensor:
        return flow.new_zeros(flow.shape[0], self.code_dim)


def oracle_system_class(context: str):
    """The SequentialSystem subclass whose flow encoder is replaced by the ``context`` source."""
    from savo.train.sequential import SequentialSystem

    if context == "flow":
        return None

    class ContextSystem(SequentialSystem):
        def build_networks(self) -> None:
            super().build_networks()
            dim = self.flow_encoder.code_dim
            self.flow_encoder = OracleEncoder(dim) if context == "oracle" else ZeroEncoder(dim)

        def check_inputs(self, batch, b, n, h, w) -> None:  # the oracle's "flow" is B×(L−1)×6
            if context == "zeros":
                super().check_inputs(batch, b, n, h, w)

    return ContextSystem


def oracle_windows(dataset):
    """``dataset`` (savo.train.data.ShardWindows) serving each window's true steps as its "flow"."""
    from savo.train.data import ShardWindows

    class OracleWindows(type(dataset)):
        def __getitem__(self, key):
            item = ShardWindows.__getitem__(self, key)
            index = int(key) % len(self)
            path, start = self.locate(index)
            shard = next(i for i, s in enumerate(self.shards) if s.path == path)
            poses = np.asarray(self._file(shard)["poses"][start:start + self.seq_len], dtype=np.float64)
            vec = motion_vectors(poses)
            if self.augment is not None:  # the flip of this window, drawn as savo.train.data draws it
                rng = np.random.default_rng([self.seed, int(key)])
                if rng.random() < self.augment.flip:
                    vec = mirrored(vec)
            item["flow"] = torch.from_numpy(vec)
            return item

    dataset.__class__ = OracleWindows
    return dataset


def train_context(context: str, config):
    """Train one run of ``config`` with the ``context`` source; (trainer, result)."""
    from savo.util.runtime import set_threads
    from savo.train import builders
    from savo.train.distributed import cleanup, setup
    from savo.train.trainer import Trainer

    cls = oracle_system_class(context)

    class ContextTrainer(Trainer):
        def _open_data(self) -> None:
            super()._open_data()
            if self.config.max_scale > 1:
                raise SystemExit("bench/oracle.py replays only the flip of the augmentation; keep max_scale at 1")
            if context == "oracle":
                self.train_set = oracle_windows(self.train_set)
                if self.val_set is not None:
                    self.val_set = oracle_windows(self.val_set)

        def _build_model(self):
            if cls is None:
                return super()._build_model()
            values = {**builders.LEGACY_MODEL_FIELDS, **self.description["model_config"]}
            model_cfg = builders._dataclass_from(builders.ModelConfig, values, "model option", "model.")
            return cls(self.description["preset"]["name"], model_cfg).to(self.device)

    config.validate()
    set_threads(config.threads)
    ctx = setup("cpu")
    try:
        trainer = ContextTrainer(config, ctx, progress=True)
        trainer.resume()
        return trainer, trainer.run()
    finally:
        cleanup(ctx)


def predictor(trainer, system, context: str, scorer):
    """``predict(stream) -> (T_w_c, depths)`` of a trained system fed its ``context`` source."""
    from savo.eval.infer import FrameSource, compose, disp_to_depth, frame_prep
    from savo.kitti import stream_image_size

    source = FrameSource(frame_prep(trainer.description, trainer.out), "cpu")
    system.eval()

    def predict(stream):
        frames = source.sequence(stream.image_paths, "scoring", progress=False)
        if context == "oracle":
            steps = torch.from_numpy(motion_vectors(scorer.gt_poses[stream.sequence]))
            frames = ((rgb, None if t == 0 else steps[t - 1][None]) for t, (rgb, _) in enumerate(frames))
        with torch.no_grad():
            run = system.predict_stream(frames, want_depth=True, batch=16)
        size = stream_image_size(stream)
        return compose(run.T_src_tgt[0].double().numpy()), [disp_to_depth(d, size) for d in run.disp[0].numpy()]

    return predict


def parse_arm(text: str):
    """``NAME=CONTEXT[,KEY=VALUE...]`` → (name, context, [KEY=VALUE, ...])."""
    name, _, rest = text.partition("=")
    context, *sets = rest.split(",")
    if not name or context not in CONTEXTS:
        raise ValueError(f"--arm {text!r}: write NAME=CONTEXT[,KEY=VALUE...] with CONTEXT one of {', '.join(CONTEXTS)}")
    return name, context, sets


def spread_cell(values, fmt: str) -> str:
    """``mean ± half range`` of the seeds' values."""
    values = np.asarray(values, dtype=float)
    return f"{values.mean():{fmt}} ± {(values.max() - values.min()) / 2:{fmt}}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a folder bench/learn.py prepared (synth/, cache/)")
    ap.add_argument("--out", default="bench_oracle")
    ap.add_argument("--arm", action="append", default=[], metavar="NAME=CONTEXT[,KEY=VALUE...]",
                    help="a run per seed with this context source and these training options (repeatable; "
                         "default: flow, oracle and zeros with no options)")
    ap.add_argument("--preset", default="flow-lstm")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--score-on", choices=["heldout", "val"], default="val")
    ap.add_argument("--width-mult", type=float, default=0.5)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--seq-len", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="an option of every arm")
    args = ap.parse_args()
    try:
        arms = [parse_arm(a) for a in (args.arm or ["flow=flow", "oracle=oracle", "zeros=zeros"])]
    except ValueError as exc:
        ap.error(str(exc))
    seeds = [int(s) for s in args.seeds.split(",")]

    from learn import Scorer

    from savo.util.atomic import atomic_write_text
    from savo.eval.context import context_effect
    from savo.eval.infer import DENSE_CROP, FrameSource, frame_prep
    from savo.kitti import find_odometry_sequences
    from savo.train.config import build_config

    torch.set_num_threads(args.threads)
    data, out = Path(args.data), Path(args.out)
    cache = data / "cache"
    if not (cache / "manifest.json").is_file():
        ap.error(f"{data} holds no cache/ of bench/learn.py; run `python bench/learn.py --out {data} --presets ''` first")
    scored = data / ("synth_test" if args.score_on == "heldout" else "synth_val")
    if not (scored / "sequences").is_dir():
        ap.error(f"{data} holds no {scored.name}/; render it with `python bench/learn.py --out {data} --presets '' "
                 f"--score-on {args.score_on}`")
    scorer = Scorer({s.sequence: s for s in find_odometry_sequences(scored)}, DENSE_CROP)
    probe_stream = scorer.streams[scorer.names[0]]
    intervals = [k for k in (2, 4, 8) if k < args.seq_len]
    rows = []
    out.mkdir(parents=True, exist_ok=True)
    for seed in seeds:
        for name, context, sets in arms:
            run = out / "runs" / f"{name}_seed{seed}"
            cli = {"data": cache, "out": run, "ablation": args.preset, "batch_size": args.batch,
                   "seq_len": args.seq_len, "width_mult": args.width_mult, "device": "cpu", "seed": seed,
                   "log_every": 25, "val_every": 500, "ckpt_every": 500, "val_batches": 10, "steps": args.steps,
                   "threads": args.threads, "tensorboard": "off", "resume": (run / "config.json").is_file()}
            config = build_config(cli=cli, overrides=[f"loss.intervals={intervals}"] + list(args.set) + sets)
            t0 = time.perf_counter()
            trainer, result = train_context(context, config)
            seconds = time.perf_counter() - t0
            saved = run / "oracle_score.json"  # a rerun scores a finished run once
            key = {"score_on": args.score_on, "drives": scorer.names, "steps": result.steps,
                   "options": list(args.set) + sets, "context": context}
            cached = json.loads(saved.read_text()) if saved.is_file() else {}
            if cached.get("key") == key:
                row = cached["row"]
            else:
                row = scorer.score(f"{name} seed {seed}", predictor(trainer, result.system, context, scorer))
                row.update(arm=name, context=context, options=list(args.set) + sets, seed=seed, steps=result.steps)
                if context == "flow":  # the first 80 frames of the first scored drive, another frame's context 20 on
                    source = FrameSource(frame_prep(trainer.description, trainer.out), "cpu")
                    items = list(source.sequence(probe_stream.image_paths[:81], progress=False))[1:]
                    row["context_effect"] = context_effect(result.system.eval(), torch.cat([x for x, _ in items]),
                                                           torch.cat([f for _, f in items]), shift=20)
                atomic_write_text(saved, json.dumps({"key": key, "row": row}, indent=1))
            rows.append(row)
            d = row["depth"]
            print(f"{name} seed {seed}: {result.steps} steps in {seconds:.0f} s, 5-frame ATE {row['ate5']:.4f}, "
                  f"Abs Rel {d['abs_rel']:.4f}, δ<1.25 {d['a1']:.3f}, ρ {d['spearman']:+.3f}", flush=True)
    lines = [f"{args.preset}, {args.steps} steps a run, width {args.width_mult}, batch {args.batch}, windows of "
             f"{args.seq_len}, {args.threads} thread(s)" + (f", {' '.join(args.set)}" if args.set else "")
             + f"; scored on the {args.score_on} drives {', '.join(scorer.names)}; seeds {args.seeds}, "
             "mean ± half the range of the seeds. Context effect: mean relative change of the disparity when each "
             "frame gets the context of the frame 20 on (all of it / of the median-scaled disparity).", "",
             "| arm | context | options | 5-frame ATE (m) | Abs Rel | δ<1.25 | depth ρ | context effect |",
             "|---|---|---|---|---|---|---|---|"]
    for name, context, sets in arms:
        mine = [r for r in rows if r["arm"] == name]
        effect = ""
        if all("context_effect" in r for r in mine):
            effect = (spread_cell([r["context_effect"]["both"] for r in mine], ".2f") + " / "
                      + spread_cell([r["context_effect"]["both_shape"] for r in mine], ".2f"))
        lines.append(f"| {name} | {context} | {' '.join(sets) or '–'} | {spread_cell([r['ate5'] for r in mine], '.4f')} "
                     f"| {spread_cell([r['depth']['abs_rel'] for r in mine], '.3f')} "
                     f"| {spread_cell([r['depth']['a1'] for r in mine], '.3f')} "
                     f"| {spread_cell([r['depth']['spearman'] for r in mine], '+.3f')} | {effect} |")
    lines += ["", "| run | 5-frame ATE (m) | Abs Rel | δ<1.25 | depth ρ |", "|---|---|---|---|---|"]
    lines += [f"| {r['method']} | {r['ate5']:.4f} | {r['depth']['abs_rel']:.4f} | {r['depth']['a1']:.3f} | "
              f"{r['depth']['spearman']:+.3f} |" for r in rows]
    table = "\n".join(lines)
    print(table)
    atomic_write_text(out / "oracle.md", table + "\n")
    import record

    record.write(out / "oracle.json", "oracle", {"rows": rows, "preset": args.preset, "steps": args.steps,
                                                 "seeds": seeds, "score_on": args.score_on,
                                                 "scored_drives": scorer.names, "width_mult": args.width_mult,
                                                 "batch": args.batch, "seq_len": args.seq_len,
                                                 "threads": args.threads, "set": list(args.set),
                                                 "arms": [{"name": n, "context": c, "options": o} for n, c, o in arms]})


if __name__ == "__main__":
    main()
