"""Learning regression: a tiny run on a rendered drive must learn depth and the direction of motion.

``sfmlearner`` and ``full`` each train tiny networks (width 0.25) for a few
hundred steps on one short synthetic drive (60 frames at 128×64, rendered at
3× and area-resized by prep, as bench/learn.py makes its data); the trained
model then runs over the same drive (memorising it is allowed: the question
is whether the training recipe drives depth and pose toward the truth at
all). Checked against the renderer's exact depth and poses:

- the per-image Spearman ρ of predicted and true depth ≥ ``MIN_RHO`` (0 for a
  flat map, negative for an inverted depth);
- the median angle between the predicted and the true translation of each
  step ≤ ``MAX_DIRECTION_DEG`` (90° for no motion, 180° for backwards).

The learning rate is 1e-3 rather than the paper's 2e-4: networks this small
go through an early phase of inverted depth at 2e-4 (``full``: ρ −0.33 after
200 steps) that 1e-3 shortens (after 100 steps ``full`` was still inverted,
ρ −0.23, so the steps stay). The two presets train at once, a process and a
thread each. An older recipe (edge-aware smoothness 0.1, SSIM at every valid
pixel: :data:`OLD_RECIPE`) fails it, as it should
(docs/notes/regression-test.md).
"""

from __future__ import annotations

import multiprocessing
import platform
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Dict, Sequence, Tuple

import pytest

from savo.eval import infer
from savo.eval.depth import mean_rank_correlation
from savo.eval.pose import direction_error_deg
from savo.kitti import find_odometry_sequences, stream_poses
from savo.prep import PrepConfig, prep
from savo.synth import synthesize
from savo.train.config import build_config
from savo.train.trainer import train

SIZE = (128, 64)          # training size, rendered at SUPERSAMPLE × and area-resized by prep
SUPERSAMPLE = 3
FRAMES = 60
SEED = 1                  # drive 00 of seed 1: 0.8 m a frame on average, turning 80° over the 60 frames
MIN_RHO = 0.4
MAX_DIRECTION_DEG = 20.0
STEPS = {"sfmlearner": 300, "full": 200}
OLD_RECIPE = ("w_smooth=0.1", "loss.ssim_valid=pixel")


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("learning")
    synthesize(out=root / "synth", layout="odometry", drives=1, frames=FRAMES,
               size=(SUPERSAMPLE * SIZE[0], SUPERSAMPLE * SIZE[1]), seed=SEED, progress=False)
    prep(PrepConfig(data_root=root / "synth", layout="odometry", out=root / "cache", split="train", size=SIZE,
                    min_flow=0.25, window=3, val_fraction=0.0, seed=0), progress=False)
    return root


def learn(drive: Path, preset: str, out: Path, overrides: Sequence[str] = ()) -> Tuple[float, float, int]:
    """Train ``preset`` on the drive's shards; (depth ρ, direction error in degrees, steps) on the drive itself."""
    config = build_config(cli={"data": drive / "cache", "out": out, "ablation": preset, "steps": STEPS[preset],
                               "seq_len": 3, "batch_size": 4, "width_mult": 0.25, "lr": 1e-3, "device": "cpu", "threads": 1,
                               "seed": 0, "log_every": 50, "val_every": 10 ** 6, "ckpt_every": 10 ** 6},
                          overrides=([] if preset == "sfmlearner" else ["loss.intervals=[2]"]) + list(overrides))
    result = train(config, progress=False)
    stream = find_odometry_sequences(drive / "synth")[0]
    poses, depths = infer.predict_stream(result.last_checkpoint, stream, device="cpu", progress=False)
    truth = [infer.read_depth_png(p) for p in infer.depth_gt_paths(stream, infer.dense_depth_dir(stream))]
    return mean_rank_correlation(truth, depths), direction_error_deg(stream_poses(stream), poses), result.steps


# The CPU kernels the training processes may use: AVX2 (oneDNN's and ATen's), so that the runs give the
# same floats on AVX2 and AVX-512 machines. A run this small is chaotic: with SfMLearner's PoseNet factor
# 0.01 the seed-0 sfmlearner run's disparities saturated at DispNet's ceiling on AVX-512 kernels (ρ −0.00)
# and reached +0.52 on AVX2; with today's factor 0.1 it reaches +0.80 on AVX-512 and +0.86 on AVX2
# (docs/learning.md, "The regression test").
# Elsewhere (aarch64) the variables would not name the machine's kernels, so they are not set.
KERNELS = ({"DNNL_MAX_CPU_ISA": "AVX2", "ATEN_CPU_CAPABILITY": "avx2"}
           if platform.machine().lower() in ("x86_64", "amd64") else {})


@pytest.fixture(scope="module")
def learnt(drive) -> Dict[str, Tuple[float, float, int]]:
    """Both presets trained at once, a process and a thread each (the suite's machine has 2 cores)."""
    context = multiprocessing.get_context("spawn")
    with pytest.MonkeyPatch.context() as env:
        for key, value in KERNELS.items():  # read by the spawned processes' torch at start
            env.setenv(key, value)
        with ProcessPoolExecutor(max_workers=len(STEPS), mp_context=context) as pool:
            runs = {preset: pool.submit(learn, drive, preset, drive / "runs" / preset) for preset in STEPS}
            return {preset: run.result() for preset, run in runs.items()}


@pytest.mark.parametrize("preset", list(STEPS))
def test_a_tiny_run_learns_depth_and_the_direction_of_motion(learnt, preset):
    rho, direction, steps = learnt[preset]
    assert rho >= MIN_RHO, f"{preset}: depth rank correlation {rho:+.2f} after {steps} steps (want ≥ {MIN_RHO})"
    assert direction <= MAX_DIRECTION_DEG, f"{preset}: motion direction off by {direction:.1f}° after {steps} steps"


#: Least mean relative change of ``full``'s disparity when each frame gets another frame's motion context
#: (:func:`savo.eval.context.context_effect`): float rounding moves it by about 1e-7, the report's bottleneck
#: context moved trained checkpoints by 1e-7 too (docs/model.md, "The motion context").
MIN_CONTEXT_EFFECT = 1e-3


def test_the_motion_context_moves_the_depth_of_a_tiny_trained_model(learnt, drive):
    from savo.eval.context import context_effect

    system, source = infer.load(drive / "runs" / "full" / "checkpoints" / "last.pt", "cpu")
    stream = find_odometry_sequences(drive / "synth")[0]
    items = list(source.sequence(stream.image_paths[:41], progress=False))[1:]
    import torch

    effect = context_effect(system, torch.cat([x for x, _ in items]), torch.cat([f for _, f in items]), shift=10)
    assert effect["both"] >= MIN_CONTEXT_EFFECT, f"another frame's context moves full's depth by {effect}"
