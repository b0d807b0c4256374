"""The same batch gives the same losses whatever the speed options: thread count, batched inference,
the fused optimiser, torch.compile, and the code before and after the speed work of issue 13.

The reference values were computed with savo at d964c58 (before issue 13's remaining speed changes),
torch 2.13 on x86-64, one thread: a change to the networks or losses that moves them is a change to what
savo learns, and must be made on purpose (update them with the reason in the commit).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from savo.util.runtime import available_cores
from savo.train.config import LossWeights, ModelConfig
from savo.train.kinds import make_system

BEFORE = {  # system.losses(...).terms of _system(preset, n) on _batch(n)
    "sfmlearner": {"photometric": 0.030856922268867493, "mask_reg": 0.6930994987487793,
                   "smooth": 0.14075332880020142, "total": 0.1272483766078949},
    # the sequential presets re-pinned on purpose when the flow encoder lost its BatchNorm
    # (model.flow_norm), frame 0, which is no target, left the smoothness term, and the discriminator
    # is a quarter of the networks' width (model.critic_width)
    "full": {"photometric": 0.029605483636260033, "mask_reg": 0.6930241584777832, "smooth": 0.15047918260097504,
             "trajectory": 3.0992548545327736e-06, "gan": 0.8614919781684875, "total": 0.1349235475063324},
    "flow-lstm-wgan-tc": {"photometric": 0.026923857629299164, "mask_reg": 0.6930224299430847,
                          "smooth": 0.15062566101551056, "trajectory": 5.382698873290792e-06,
                          "gan": -1.3513954399968497e-06, "total": 0.12429763376712799},
}
WINDOW = {"sfmlearner": 3, "full": 3, "flow-lstm-wgan-tc": 5}


def _batch(n, plane):
    seqs = [plane(n, (64, 32), seed) for seed in (11, 12)]
    rgb = torch.from_numpy(np.stack([s["rgb"] for s in seqs])).permute(0, 1, 4, 2, 3).float() / 255
    flow = torch.from_numpy(np.stack([s["flow"] for s in seqs])).permute(0, 1, 4, 2, 3).float()
    return {"rgb": rgb, "flow": flow, "K": torch.from_numpy(np.stack([s["K"] for s in seqs])).float()}


def _system(preset, n):
    # BEFORE's WGAN critic had no normalisation; the default since (model.critic_norm=batch, with the
    # normalisation's scale and shift free of the weight clipping) moves the WGAN presets' gan term on
    # purpose (tests/train/test_losses.py: a clipped critic without it cannot learn), so the speed
    # check keeps the network BEFORE was computed with; likewise PoseNet's output factor, 0.01 for every
    # kind then, 0.1 for sfmlearner now (docs/learning.md, "PoseNet's output factor, by kind");
    # and the report's motion context of the sequential presets (bottleneck code, Xavier flow encoder, no
    # context for PoseNet), which savo's default replaced on purpose (docs/model.md, "The motion context")
    torch.manual_seed(0)
    context = ({} if preset == "sfmlearner" else
               {"context_inject": "bottleneck", "flow_init": "xavier", "pose_context": False})
    return make_system(preset, ModelConfig(width_mult=0.25, size=(64, 32), seq_len=n, critic_norm="none",
                                          pose_out_scale=0.01, **context)).train()


def _terms(system, batch):
    # BEFORE was computed when the loss's coarser scales took K by the plain rule; the pixel-centre
    # default (docs/design-decisions.md, "The principal point") moves the photometric term on purpose, and the
    # trajectory term's units of the target's mean depth (docs/learning.md) move the trajectory term, and the
    # low-pass of the discriminator's views (w_gan_blur, docs/learning.md "The discriminator's second blur
    # cue") moves the gan term
    weights = LossWeights(pyramid_intrinsics="plain", trajectory_units="raw", gan_blur=0.0)
    return {k: float(v) for k, v in system.losses(batch, weights).terms.items()}


def _same(got, want):
    assert set(got) == set(want)
    for k in want:
        assert got[k] == pytest.approx(want[k], rel=1e-4, abs=1e-7), (k, got[k], want[k])


@pytest.mark.parametrize("preset", list(BEFORE))
def test_losses_are_those_before_the_speed_work(preset, plane):
    n = WINDOW[preset]
    _same(_terms(_system(preset, n), _batch(n, plane)), BEFORE[preset])


@pytest.mark.skipif(available_cores() < 2, reason="one core")
def test_thread_count_does_not_change_losses_or_gradients(plane):
    preset, n = "full", WINDOW["full"]  # every kind of network: flow encoder, LSTM, DispNet, PoseNet, PatchGAN
    batch = {k: v[:1] for k, v in _batch(n, plane).items()}
    results = []
    for threads in (1, 2):
        torch.set_num_threads(threads)
        system = _system(preset, n)
        out = system.losses(batch, LossWeights())
        out.total.backward()
        grad = torch.cat([p.grad.flatten() for p in system.generator_parameters() if p.grad is not None])
        results.append(({k: float(v) for k, v in out.terms.items()}, grad))
    torch.set_num_threads(1)
    _same(results[1][0], results[0][0])
    torch.testing.assert_close(results[1][1], results[0][1], rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("preset", ["sfmlearner", "full"])
def test_batched_inference_gives_the_unbatched_stream(preset, plane):
    # a stream of 7 frames in chunks of 1, 2, 3 and 16: the chunk boundaries fall everywhere
    n = WINDOW[preset]
    system = _system(preset, n).eval()
    seq = _batch(7, plane)
    frames = [(seq["rgb"][:1, t], None if t == 0 else seq["flow"][:1, t - 1]) for t in range(7)]
    ref = system.predict_stream(iter(frames), want_depth=True, batch=1)
    for batch in (2, 3, 16):
        got = system.predict_stream(iter(frames), want_depth=True, batch=batch)
        torch.testing.assert_close(got.T_src_tgt, ref.T_src_tgt, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(got.disp, ref.disp, rtol=1e-5, atol=1e-5)


@pytest.mark.skipif(os.environ.get("SAVO_TEST_COMPILE") != "1",
                    reason="compiling the networks takes minutes on a CPU: set SAVO_TEST_COMPILE=1")
@pytest.mark.parametrize("preset", ["sfmlearner"])
def test_compiled_networks_give_the_eager_losses(preset, plane):
    from savo.errors import ConfigError
    from savo.train.builders import check_compile, compile_system

    try:
        check_compile("cpu")
    except ConfigError as exc:
        pytest.skip(str(exc))
    n = WINDOW[preset]
    system = compile_system(_system(preset, n))
    _same(_terms(system, _batch(n, plane)), BEFORE[preset])


@pytest.mark.parametrize("preset", ["sfmlearner", "full"])
def test_the_fused_optimiser_makes_the_steps_of_torchs_per_tensor_adam(preset, plane):
    from savo.train.builders import make_generator_optimizer
    from savo.train.config import TrainConfig

    n = WINDOW[preset]
    batch = _batch(n, plane)
    runs = []
    for fused in (True, False):
        system = _system(preset, n)
        params = [p for p in system.generator_parameters() if p.requires_grad]
        config = TrainConfig(lr=1e-3, weight_decay=1e-4)
        opt = (make_generator_optimizer(config, params) if fused else
               torch.optim.Adam(params, lr=1e-3, betas=(0.9, 0.999), weight_decay=1e-4, foreach=False))
        if fused:  # torch (2.4 and later) has a fused Adam for CPU tensors
            assert opt.param_groups[0]["fused"] is True
        losses = []
        for _ in range(3):
            out = system.losses(batch)
            opt.zero_grad(set_to_none=True)
            out.total.backward()
            opt.step()
            losses.append(float(out.total.detach()))
        runs.append((losses, [p.detach().clone() for p in params]))
    (fused_losses, fused_params), (plain_losses, plain_params) = runs
    assert fused_losses == pytest.approx(plain_losses, rel=1e-4, abs=1e-7)
    start = [p.detach() for p in _system(preset, n).generator_parameters() if p.requires_grad]
    assert len(start) == len(fused_params)
    assert max(float((a - b).abs().max()) for a, b in zip(fused_params, start)) > 1e-4  # the steps moved them
    for a, b in zip(fused_params, plain_params):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_the_patchgan_critic_gets_the_fused_adam_and_wgan_keeps_rmsprop():
    from savo.train.builders import make_critic_optimizer
    from savo.train.config import TrainConfig

    params = [torch.nn.Parameter(torch.randn(3, 3))]
    adam = make_critic_optimizer(TrainConfig(), "patchgan", params)
    assert isinstance(adam, torch.optim.Adam) and adam.param_groups[0]["fused"] is True
    assert adam.param_groups[0]["betas"] == (0.5, 0.999)
    assert isinstance(make_critic_optimizer(TrainConfig(), "wgan", params), torch.optim.RMSprop)
