"""Networks: shapes at several sizes, disparity range, initialisation, gradients per preset, streaming LSTM."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn as nn

from savo.errors import ConfigError
from savo.train.models import (DispNet, FlowEncoder, PatchGAN, PoseNet, SequenceModel, SfMDispNet, SfMPoseNet,
                               WGANCritic)
from savo.train.presets import PRESETS, get_preset
from savo.train.config import LossWeights, ModelConfig
from savo.train.system import SavoSystem
from savo.train.kinds import make_system

SIZES = [(64, 32), (96, 48), (61, 37)]  # W, H; the last is odd on purpose


def _batch(b=2, n=3, w=64, h=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[0.8 * w, 0, 0.5 * w], [0, 0.8 * w, 0.5 * h], [0, 0, 1.0]]).expand(b, 3, 3).clone()
    return {"rgb": torch.rand(b, n, 3, h, w, generator=g), "flow": torch.randn(b, n - 1, 2, h, w, generator=g),
            "K": K}


@pytest.mark.parametrize("w,h", SIZES)
def test_network_output_shapes(w, h):
    x = torch.rand(2, 3, h, w)
    disps = DispNet(0.25, code_dim=16)(x, torch.randn(2, 16))
    sizes = [(h, w)]
    for _ in range(3):
        sizes.append((math.ceil(sizes[-1][0] / 2), math.ceil(sizes[-1][1] / 2)))
    assert [tuple(d.shape) for d in disps] == [(2, 1) + s for s in sizes]
    pose, masks = PoseNet(0.25)(x, x, disps[0])
    assert pose.shape == (2, 6) and [tuple(m.shape) for m in masks] == [(2, 1) + s for s in sizes]
    poses, masks = SfMPoseNet(4, 0.25)(x, torch.stack([x] * 4, 1))
    assert poses.shape == (2, 4, 6) and [tuple(m.shape) for m in masks] == [(2, 4) + s for s in sizes]
    assert [tuple(d.shape) for d in SfMDispNet(0.25)(x)] == [(2, 1) + s for s in sizes]
    assert FlowEncoder(0.25)(torch.randn(2, 2, h, w)).shape == (2, 32)
    assert WGANCritic(0.25)(x).shape == (2,)
    p = PatchGAN(0.25)(x)
    assert p.shape[:2] == (2, 1) and p.shape[2] >= 1 and p.shape[3] >= 1


@pytest.mark.parametrize("name", list(PRESETS))
@pytest.mark.parametrize("w,h", [(64, 32), (80, 48)])
def test_every_preset_prediction_shapes(name, w, h):
    n = 3
    system = make_system(name, ModelConfig(width_mult=0.25, size=(w, h), seq_len=n))
    batch = _batch(2, n, w, h)
    with torch.no_grad():
        out = system.losses(batch, LossWeights())
        every = system.losses(batch, LossWeights(), all_disps=True)
    p = out.preds
    # the loss needs the targets' disparities only (sfmlearner: the centre frame; the sequential model:
    # frames 1..L−1, each warped from the one before); the others are computed on request
    frames = [n // 2] if name == "sfmlearner" else list(range(1, n))
    assert p["disp_frames"] == frames and p["disp"].shape == (2, len(frames), 1, h, w)
    assert every.preds["disp_frames"] == list(range(n)) and every.preds["disp"].shape == (2, n, 1, h, w)
    torch.testing.assert_close(every.preds["disp"][:, frames], p["disp"])
    assert float(every.total) == float(out.total)
    if name != "sfmlearner":  # the cycle term uses frame 0's disparity, so then the loss computes it
        cycle = system.losses(batch, LossWeights(cycle=0.1))
        assert cycle.preds["disp_frames"] == list(range(n)) and "cycle" in cycle.terms
    assert p["T_src_tgt"].shape == (2, n - 1, 4, 4)
    assert p["warped"].shape == (2, n - 1, 3, h, w)
    assert p["valid"].shape == p["mask"].shape == (2, n - 1, 1, h, w)
    assert torch.isfinite(out.total)


@pytest.mark.parametrize("name", ["flow-lstm", "full"])
def test_context_frames_feed_only_the_context(name):
    # loss.context_frames=2 on windows of 5: frames 2..4 are the targets (their disparities, poses T_{t−1,t} and
    # warps), frame 1 a source; frame 0's image never enters the loss, while its flow does, through the contexts
    n, c = 5, 2
    system = make_system(name, ModelConfig(width_mult=0.25, size=(64, 32), seq_len=n))
    weights = LossWeights(pair_warp="both", context_frames=c)
    batch = _batch(2, n)
    rgb, flow = batch["rgb"].clone().requires_grad_(True), batch["flow"].clone().requires_grad_(True)
    out = system.losses({**batch, "rgb": rgb, "flow": flow}, weights)
    out.total.backward()
    assert float(rgb.grad[:, 0].abs().max()) == 0.0
    assert float(rgb.grad[:, 1].abs().max()) > 0.0 and float(flow.grad[:, 0].abs().max()) > 0.0
    p = out.preds
    assert p["disp_frames"] == p["target_frames"] == [2, 3, 4] and p["T_src_tgt"].shape == (2, 3, 4, 4)
    assert p["warped"].shape == (2, 3, 3, 32, 64)
    with torch.no_grad():
        every = system.losses(batch, weights, all_disps=True)
        # the poses and disparities are those of the whole window's frames, with the whole window's contexts
        whole = system.losses(batch, LossWeights(pair_warp="both"), all_disps=True)
    assert every.preds["disp_frames"] == list(range(n))
    torch.testing.assert_close(every.preds["disp"], whole.preds["disp"])
    torch.testing.assert_close(p["T_src_tgt"].detach(), whole.preds["T_src_tgt"][:, 1:])
    torch.testing.assert_close(p["disp"].detach(), whole.preds["disp"][:, 2:])
    with pytest.raises(ConfigError, match="context_frames=5 leaves windows of 5 frames no target"):
        system.losses(batch, LossWeights(context_frames=5))
    with pytest.raises(ConfigError, match="context_frames"):
        LossWeights(context_frames=-1)


def test_disparity_range_even_when_saturated():
    net = DispNet(0.25, code_dim=8)
    x = torch.rand(1, 3, 32, 64)
    for bias, expected in ((60.0, 10.01), (-60.0, 0.01)):
        with torch.no_grad():
            for head in net.heads:
                head.bias.fill_(bias)
            disps = net(x, torch.randn(1, 8))
        for d in disps:
            assert float(d.min()) >= 0.01 - 1e-6 and float(d.max()) <= 10.01 + 1e-5
            np.testing.assert_allclose(d.numpy(), expected, rtol=1e-5)
    with torch.no_grad():
        for head in net.heads:
            head.bias.zero_()
        d = net(x * 50, torch.randn(1, 8) * 50)[0]
    # the bounds as float32 holds them (10.01 rounds up to 10.0100002 there: a saturated head reaches it)
    low, high = (float(torch.tensor(v)) for v in (0.01, 10.01))
    assert low <= float(d.min()) and float(d.max()) <= high


def test_xavier_uniform_weights_and_zero_biases():
    net = DispNet(1.0, code_dim=128)
    conv = net.encoder[3][0][0]  # 3×3 conv, 128 → 256
    fan_in, fan_out = 128 * 9, 256 * 9
    bound = math.sqrt(6 / (fan_in + fan_out))
    w = conv.weight.detach()
    assert float(w.abs().max()) <= bound
    assert abs(float(w.std()) - bound / math.sqrt(3)) < 0.02 * bound
    for m in [net, PoseNet(), FlowEncoder(), SequenceModel(128), WGANCritic(0.5)]:
        for mod in m.modules():
            if isinstance(mod, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)) and mod.bias is not None:
                assert float(mod.bias.detach().abs().max()) == 0.0


def test_default_widths_are_the_papers():
    d = DispNet()
    assert [blk[0][0].out_channels for blk in d.encoder] == [32, 64, 128, 256, 512, 512, 512]
    assert [blk[0][0].kernel_size[0] for blk in d.encoder] == [7, 5, 3, 3, 3, 3, 3]
    p = PoseNet().net
    assert [c[0].out_channels for c in p.encoder] == [16, 32, 64, 128, 256, 256, 256]
    assert p.encoder[0][0].in_channels == 7
    f = FlowEncoder(norm="batch")
    convs = [m for m in f.modules() if isinstance(m, nn.Conv2d)]
    assert [c.out_channels for c in convs[::2]] == [16, 32, 64, 128, 128, 128]
    assert [c.stride[0] for c in convs] == [2, 1] * 6 and f.code_dim == 128
    assert sum(isinstance(m, nn.BatchNorm2d) for m in f.modules()) == 12
    assert not any(isinstance(m, nn.BatchNorm2d) for m in FlowEncoder().modules())  # savo's default: none
    assert SequenceModel(128).lstm.hidden_size == 128
    assert [c[0].out_channels for c in DispNet(0.25).encoder[0]] == [8, 8]  # width multiplier


def _used_modules(system: SavoSystem):
    names = {"disp_net", "pose_net"}
    if system.preset.flow_code:
        names.add("flow_encoder")
    if system.preset.lstm:
        names.add("sequence")
    return names


@pytest.mark.parametrize("name", list(PRESETS))
def test_gradients_reach_every_used_parameter_and_no_other(name):
    torch.manual_seed(0)
    n = 5 if get_preset(name).trajectory else 3
    system = make_system(name, ModelConfig(width_mult=0.25, size=(64, 32), seq_len=n))
    # the modules a preset does not use are not built at all
    assert (system.flow_encoder is None) != system.preset.flow_code
    assert (system.sequence is None) != system.preset.lstm
    assert (system.discriminator is None) == (system.preset.gan is None)
    assert isinstance(system.pose_net, SfMPoseNet if name == "sfmlearner" else PoseNet)
    batch = _batch(2, n)
    out = system.losses(batch, LossWeights())
    out.total.backward()
    gen = {id(p) for p in system.generator_parameters()}
    for pname, p in system.named_parameters():
        if id(p) in gen:
            assert p.grad is not None and float(p.grad.abs().sum()) > 0, pname
        else:
            assert p.grad is None, pname  # the generator step leaves the discriminator alone
    top = {k for k, m in system.named_children() if m is not None and any(True for _ in m.parameters())}
    assert top == _used_modules(system) | ({"discriminator"} if system.discriminator is not None else set())
    if system.discriminator is not None:
        system.zero_grad(set_to_none=True)
        system.critic_loss(batch, out, LossWeights()).backward()
        for pname, p in system.named_parameters():
            if id(p) in gen:
                assert p.grad is None, pname
            elif pname == "discriminator.head.bias" and system.preset.gan == "wgan":
                assert p.grad is not None  # mean D(fake) − mean D(real): exactly 0 for a constant offset
            else:
                assert p.grad is not None and float(p.grad.abs().sum()) > 0, pname


def test_streaming_lstm_equals_one_long_call():
    torch.manual_seed(1)
    lstm = SequenceModel(12, hidden=16)
    codes = torch.randn(3, 9, 12)
    full, (h_full, c_full) = lstm(codes)
    outs, state = [], None
    for chunk in (codes[:, :1], codes[:, 1:4], codes[:, 4:5], codes[:, 5:]):
        o, state = lstm(chunk, state)
        outs.append(o)
    torch.testing.assert_close(torch.cat(outs, 1), full, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(state[0], h_full)
    # and the state matters: restarting from zeros gives other outputs
    fresh, _ = lstm(codes[:, 5:])
    assert float((fresh - full[:, 5:]).detach().abs().max()) > 1e-3


def test_model_config_and_preset_errors():
    with pytest.raises(ConfigError, match="sfmlearner.*full"):
        get_preset("ful")
    with pytest.raises(ConfigError):
        ModelConfig(size=(16, 16))
    with pytest.raises(ConfigError):
        ModelConfig(width_mult=0)
    with pytest.raises(ConfigError):
        LossWeights(ssim_window=4)
    with pytest.raises(ValueError):
        DispNet(0.25, code_dim=8)(torch.rand(1, 3, 32, 32))  # conditioned net needs its code


@pytest.mark.parametrize("disp_grad", [True, False])
def test_posenet_disparity_input_gradient_switch(disp_grad):
    torch.manual_seed(0)
    net = PoseNet(0.25, explainability=False, disp_grad=disp_grad)
    prev, cur = torch.rand(2, 3, 32, 64), torch.rand(2, 3, 32, 64)
    disp = (torch.rand(2, 1, 32, 64) + 0.5).requires_grad_(True)
    pose, _ = net(prev, cur, disp, with_mask=False)
    pose.sum().backward()
    if disp_grad:
        assert disp.grad is not None and float(disp.grad.abs().sum()) > 0
    else:
        assert disp.grad is None
    assert net.net.pose_head.weight.grad is not None  # the pose net itself still learns


def test_posenet_without_disparity_input_reads_the_two_frames_only():
    torch.manual_seed(0)
    net = PoseNet(0.25, explainability=False, disp_input=False)
    assert net.net.encoder[0][0].in_channels == 6  # 2 RGB frames, no disparity channel
    prev, cur = torch.rand(2, 3, 32, 64), torch.rand(2, 3, 32, 64)
    a, _ = net(prev, cur, torch.rand(2, 1, 32, 64) + 0.5, with_mask=False)
    b, _ = net(prev, cur, torch.rand(2, 1, 32, 64) * 10 + 0.1, with_mask=False)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    with_disp = PoseNet(0.25, explainability=False)
    c, _ = with_disp(prev, cur, torch.rand(2, 1, 32, 64) + 0.5, with_mask=False)
    d, _ = with_disp(prev, cur, torch.rand(2, 1, 32, 64) * 10 + 0.1, with_mask=False)
    assert float((c - d).detach().abs().max()) > 0  # the default network does read it


def test_centered_input_normalisation_maps_to_minus_one_one():
    from savo.train.models.common import normalise_input

    x = torch.tensor([0.0, 0.5, 1.0])
    torch.testing.assert_close(normalise_input(x, "centered"), torch.tensor([-1.0, 0.0, 1.0]))
    assert normalise_input(x, "none") is x
    a, b = SfMDispNet(0.25, "none"), SfMDispNet(0.25, "centered")
    b.load_state_dict(a.state_dict())
    img = torch.rand(1, 3, 32, 64)
    torch.testing.assert_close(b(img)[0], a(img * 2 - 1)[0])


@pytest.mark.parametrize("norm", ["none", "group"])
def test_a_flow_code_does_not_depend_on_the_batch_or_the_mode(norm):
    """With ``none`` or ``group`` a flow's code is what inference computes, whatever else is in the batch."""
    torch.manual_seed(0)
    enc = FlowEncoder(0.25, norm)
    flows = torch.randn(6, 2, 64, 128) * torch.tensor([0.2, 1.0, 3.0, 5.0, 8.0, 12.0])[:, None, None, None]
    enc.train()
    in_batch = enc(flows)[0]
    alone = enc(flows[:1])[0]
    enc.eval()
    torch.testing.assert_close(in_batch, alone)
    torch.testing.assert_close(enc(flows[:1])[0], in_batch)


def test_a_batch_norm_flow_code_changes_with_the_batch_and_between_training_and_inference():
    """Why ``batch`` is not the default (docs/model.md): at 128×64 the last blocks' maps are 2×1 pixels, so in
    training a code is normalised by its batch's statistics and at inference by running ones."""
    torch.manual_seed(0)
    enc = FlowEncoder(0.25, "batch")
    slow, fast = torch.randn(4, 2, 64, 128) * 0.5, torch.randn(4, 2, 64, 128) * 8.0
    enc.train()
    with_slow = enc(torch.cat([slow, slow[:1] * 1.01]))[-1]
    with_fast = enc(torch.cat([fast, slow[:1] * 1.01]))[-1]
    enc.eval()
    at_inference = enc(slow[:1] * 1.01)[0]
    assert (with_slow - with_fast).abs().max() > 0.1 * with_slow.abs().max()
    assert (with_slow - at_inference).abs().max() > 0.1 * with_slow.abs().max()


def test_flow_norm_is_checked_and_old_runs_rebuild_with_batch_norm():
    from savo.train.builders import build_system

    with pytest.raises(ConfigError, match="flow_norm"):
        ModelConfig(flow_norm="layer")
    assert not any(isinstance(m, nn.BatchNorm2d) for m in make_system("full", ModelConfig()).flow_encoder.modules())
    model_config = {k: v for k, v in vars(ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3)).items()
                    if k != "flow_norm"}  # a run written before the option existed trained with BatchNorm
    old = build_system({"preset": {"name": "full"}, "model_config": model_config})
    assert sum(isinstance(m, nn.BatchNorm2d) for m in old.flow_encoder.modules()) == 12


def test_posenet_reads_the_disparity_detached_unless_a_run_recorded_otherwise():
    from savo.train.builders import build_system

    assert make_system("full", ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3)).pose_net.disp_grad is False
    recorded = vars(ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3, pose_disp_grad=True))
    assert build_system({"preset": {"name": "full"}, "model_config": recorded}).pose_net.disp_grad is True
    unrecorded = {k: v for k, v in recorded.items() if k != "pose_disp_grad"}  # the coupling was the only behaviour
    assert build_system({"preset": {"name": "full"}, "model_config": unrecorded}).pose_net.disp_grad is True


def test_scale_translation_divides_the_translation_by_the_mean_disparity():
    from savo.train.models import scale_translation

    pose = torch.tensor([[1.0, -2.0, 4.0, 0.1, -0.2, 0.3], [0.5, 0.5, 0.5, 0.0, 0.0, 0.0]])
    disp = torch.stack([torch.full((1, 2, 3), 0.25), torch.tensor([[[1.0, 3.0, 2.0], [2.0, 2.0, 2.0]]])])
    out = scale_translation(pose, disp)  # mean disparities 0.25 and 2.0 → factors 4 and 0.5
    expected = torch.tensor([[4.0, -8.0, 16.0, 0.1, -0.2, 0.3], [0.25, 0.25, 0.25, 0.0, 0.0, 0.0]])
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-7)
    snippet = scale_translation(pose[:, None].expand(2, 3, 6), disp)  # B×S×6: one factor per batch item
    torch.testing.assert_close(snippet, expected[:, None].expand(2, 3, 6), rtol=0, atol=1e-7)
    with pytest.raises(ConfigError, match="pose_scale"):
        ModelConfig(pose_scale="metric")


@pytest.mark.parametrize("name", ["sfmlearner", "full"])
def test_depth_scaled_poses_make_the_view_synthesis_blind_to_the_disparity_scale(name):
    """With pose_scale=depth, DispNet's output times 3 gives the same warp (translation / 3), and the same
    photometric and smoothness terms; with SfMLearner's free translation it does not."""
    batch = _batch(2, 3, 64, 32, seed=3)
    terms = {}
    for scaling in ("free", "depth"):
        torch.manual_seed(0)
        system = make_system(name, ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3, pose_scale=scaling))
        with torch.no_grad():
            plain = system.losses(batch, LossWeights())
            forward = system.disp_net.forward
            system.disp_net.forward = lambda *a, **k: [3.0 * d for d in forward(*a, **k)]
            tripled = system.losses(batch, LossWeights())
        terms[scaling] = (plain, tripled)
    plain, tripled = terms["depth"]
    for key in ("photometric", "smooth", "mask_reg"):
        torch.testing.assert_close(tripled.terms[key], plain.terms[key], rtol=1e-4, atol=1e-6)
    t_plain, t_tripled = plain.preds["T_src_tgt"][..., :3, 3], tripled.preds["T_src_tgt"][..., :3, 3]
    torch.testing.assert_close(t_tripled, t_plain / 3.0, rtol=1e-4, atol=1e-7)
    torch.testing.assert_close(tripled.preds["T_src_tgt"][..., :3, :3], plain.preds["T_src_tgt"][..., :3, :3])
    free_plain, free_tripled = terms["free"]
    assert abs(float(free_tripled.terms["photometric"]) - float(free_plain.terms["photometric"])) > 1e-4


def test_depth_scaled_poses_stream_as_they_train():
    """predict_stream with pose_scale=depth gives each step the translation of the training pass."""


    for name in ("sfmlearner", "full"):
        torch.manual_seed(1)
        system = make_system(name, ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3, pose_scale="depth")).eval()
        batch = _batch(1, 3, 64, 32, seed=5)
        with torch.no_grad():
            trained = system.losses(batch, LossWeights()).preds["T_src_tgt"][0]
            frames = [(batch["rgb"][:, i], batch["flow"][:, i - 1] if i else None) for i in range(3)]
            streamed = system.predict_stream(frames, batch=2).T_src_tgt[0]
        # three frames hold one snippet: sfmlearner's steps are that pass's
        torch.testing.assert_close(streamed, trained, rtol=1e-4, atol=1e-6)


def test_depth_scaled_streaming_steps_run_dispnet_once_a_frame():
    """sfmlearner's predict_step with pose_scale=depth reuses the disparities it keeps beside the frames:
    one DispNet pass a frame, and the poses of snippet passes that run DispNet on their centre themselves."""
    torch.manual_seed(2)
    system = make_system("sfmlearner", ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3, pose_scale="depth")).eval()
    rgb = _batch(1, 5, 64, 32, seed=7)["rgb"]
    calls = []
    hook = system.disp_net.register_forward_hook(lambda *_: calls.append(1))
    state, steps = system.init_state(), []
    with torch.no_grad():
        for i in range(5):
            _, T, state = system.predict_step(rgb[:, i - 1] if i else None, rgb[:, i], None, state)
            steps.append(T)
    hook.remove()
    assert len(calls) == 5
    with torch.no_grad():
        for i in range(1, 5):  # the causal snippet ending at frame i, its first frame repeated while short
            idx = [max(j, 0) for j in range(i - 2, i + 1)]
            expected = system.snippet_poses(rgb[:, idx])[0][:, -1]
            torch.testing.assert_close(steps[i], expected, rtol=1e-5, atol=1e-6)


def test_runs_written_before_pose_scale_rebuild_with_the_free_translation():
    from savo.train.builders import build_system

    for name in ("sfmlearner", "full"):
        recorded = {k: v for k, v in vars(ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3,
                                                      pose_scale="depth")).items()
                    if k != "pose_scale"}  # a run written before the option existed trained with the free scale
        old = build_system({"preset": {"name": name}, "model_config": recorded})
        assert old.cfg.pose_scale == "free"
        assert build_system({"preset": {"name": name}, "model_config": {**recorded, "pose_scale": "depth"}}
                            ).cfg.pose_scale == "depth"
        if name == "full":
            assert old.pose_net.scaling == "free"


def test_pose_out_scale_multiplies_the_pose_and_leaves_the_masks():
    torch.manual_seed(0)
    frames = torch.rand(2, 3, 3, 64, 32).transpose(-1, -2)  # B×N×3×H×W, H=32, W=64 (asymmetric)
    disp = torch.rand(2, 1, 32, 64) + 0.1
    outputs = {}
    for scale in (0.01, 0.25):
        torch.manual_seed(1)
        sfm = SfMPoseNet(2, 0.25, True, "none", out_scale=scale).eval()
        torch.manual_seed(1)
        seq = PoseNet(0.25, True, "none", out_scale=scale).eval()
        with torch.no_grad():
            outputs[scale] = (sfm(frames[:, 1], frames[:, [0, 2]]), seq(frames[:, 0], frames[:, 1], disp))
    for (pose_a, masks_a), (pose_b, masks_b) in zip(outputs[0.01], outputs[0.25]):
        assert pose_a.abs().min() > 0
        torch.testing.assert_close(pose_b, 25.0 * pose_a, rtol=1e-5, atol=1e-8)
        for m_a, m_b in zip(masks_a, masks_b):
            torch.testing.assert_close(m_a, m_b)
    for bad in (0.0, -0.01, 11.0):
        with pytest.raises(ConfigError, match="pose_out_scale"):
            ModelConfig(pose_out_scale=bad)
    from savo.train.builders import build_system

    recorded = {k: v for k, v in vars(ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3)).items()
                if k != "pose_out_scale"}  # a run written before the option existed: SfMLearner's 0.01
    for preset in ("full", "sfmlearner"):
        assert build_system({"preset": {"name": preset}, "model_config": recorded}).pose_net.net.out_scale == 0.01


def test_pose_out_scale_defaults_by_kind_and_config_json_records_it():
    from savo.train.builders import make_model_config
    from savo.train.config import build_config

    small = ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3)
    assert small.pose_out_scale is None
    assert make_system("sfmlearner", small).pose_net.net.out_scale == 0.1
    for preset in ("full", "flow-lstm"):
        assert make_system(preset, small).pose_net.net.out_scale == 0.01
    assert make_system("sfmlearner", ModelConfig(width_mult=0.25, pose_out_scale=0.01)).pose_net.net.out_scale == 0.01
    for preset, expected in (("sfmlearner", 0.1), ("full", 0.01)):
        config = build_config(cli={"data": "d", "out": "o", "ablation": preset})
        assert make_model_config(config, (64, 32)).pose_out_scale == expected
    config = build_config(cli={"data": "d", "out": "o", "ablation": "sfmlearner"}, overrides=["model.pose_out_scale=0.5"])
    assert make_model_config(config, (64, 32)).pose_out_scale == 0.5


def _gauge_terms(scaling: str, units: str, k: float, batch) -> tuple:
    """``full``'s photometric and trajectory terms with DispNet's disparities times ``k`` and the translations
    divided by ``k``: by PoseNet's ``pose_scale=depth`` itself, or (free scale) by hand."""
    torch.manual_seed(0)
    system = make_system("full", ModelConfig(width_mult=0.25, size=(64, 32), seq_len=5, pose_scale=scaling))
    disp_forward, pose_forward = system.disp_net.forward, system.pose_net.forward
    system.disp_net.forward = lambda *a, **kw: [k * d for d in disp_forward(*a, **kw)]
    if scaling == "free":
        def pose_divided(*a, **kw):
            pose, masks = pose_forward(*a, **kw)
            return torch.cat([pose[..., :3] / k, pose[..., 3:]], -1), masks
        system.pose_net.forward = pose_divided
    with torch.no_grad():
        terms = system.losses(batch, LossWeights(trajectory_units=units)).terms
    return float(terms["photometric"]), float(terms["trajectory"])


@pytest.mark.parametrize("scaling", ["free", "depth"])
def test_trajectory_term_is_blind_to_the_depth_scale_the_warp_cannot_see(scaling):
    """Disparities times 3 with translations divided by 3 leave the warp, so the photometric term, unchanged:
    a scale no term anchors. In units of the target's mean depth (the default) the trajectory term cannot see
    it either; in the translations' own units (trajectory_units=raw) it shrinks with them, and that pull
    drove a free-scale ``full`` run's disparities to DispNet's floor (docs/learning.md)."""
    batch = _batch(2, 5, 64, 32, seed=4)
    photo_1, depth_1 = _gauge_terms(scaling, "depth", 1.0, batch)
    photo_3, depth_3 = _gauge_terms(scaling, "depth", 3.0, batch)
    assert photo_3 == pytest.approx(photo_1, rel=1e-4)
    assert depth_1 > 0 and depth_3 == pytest.approx(depth_1, rel=1e-4)
    # raw: the L1 of the translations falls as 1/k, that of the rotations stays: raw(k) = a/k + b
    raw_1, raw_3, raw_9 = (_gauge_terms(scaling, "raw", k, batch)[1] for k in (1.0, 3.0, 9.0))
    assert raw_1 > raw_3 > raw_9
    assert raw_1 - raw_3 == pytest.approx(3 * (raw_3 - raw_9), rel=1e-3)


def test_free_scale_trajectory_term_sends_no_gradient_into_dispnet():
    """With the free scale the mean disparity that puts the trajectory term in depth units is a constant:
    were it not, the term would shrink by pulling every disparity down."""
    torch.manual_seed(0)
    system = make_system("full", ModelConfig(width_mult=0.25, size=(64, 32), seq_len=5))
    only_trajectory = LossWeights(appearance=0.0, smooth=0.0, gan=0.0, mask_reg=0.0, trajectory=1.0)
    res = system.losses(_batch(2, 5, 64, 32, seed=4), only_trajectory)
    res.total.backward()
    assert float(res.terms["trajectory"]) > 0
    assert all(p.grad is None or float(p.grad.abs().max()) == 0 for p in system.disp_net.parameters())
    assert any(p.grad is not None and float(p.grad.abs().max()) > 0 for p in system.pose_net.parameters())


def test_disp_norm_follows_every_conv_but_the_disparity_heads_and_old_runs_rebuild_without_it():
    from savo.train.builders import build_system

    with pytest.raises(ConfigError, match="disp_norm"):
        ModelConfig(disp_norm="layer")
    plain = make_system("sfmlearner", ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3)).disp_net
    assert not any(isinstance(m, (nn.BatchNorm2d, nn.GroupNorm)) for m in plain.modules())
    net = SfMDispNet(0.25, "centered", norm="batch")
    # 7 encoder blocks of two convs, 7 transposed convs, 7 iconvs; the 4 heads stay bare
    assert sum(isinstance(m, nn.BatchNorm2d) for m in net.modules()) == 28
    for block in list(net.encoder) + list(net.upconvs) + list(net.iconvs):
        layers = [m for m in block.modules() if not isinstance(m, nn.Sequential)]
        convs = [i for i, m in enumerate(layers) if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
        assert all(isinstance(layers[i + 1], nn.BatchNorm2d) for i in convs)
    assert all(isinstance(h, nn.Conv2d) for h in net.heads)
    assert set(plain.state_dict()) < set(SfMDispNet(0.25, "centered", norm="batch").state_dict())
    seq = make_system("full", ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3, disp_norm="group")).disp_net
    assert sum(isinstance(m, nn.GroupNorm) for m in seq.modules()) == 28
    model_config = {k: v for k, v in vars(ModelConfig(width_mult=0.25, size=(64, 32), seq_len=3)).items()
                    if k != "disp_norm"}  # a run written before the option existed: DispNet without normalisation
    old = build_system({"preset": {"name": "sfmlearner"}, "model_config": model_config})
    assert not any(isinstance(m, nn.BatchNorm2d) for m in old.disp_net.modules())


def test_a_batch_norm_dispnet_predicts_each_image_alone_at_inference():
    """In eval mode BatchNorm uses its running statistics, so a frame's depth does not depend on its batch."""
    torch.manual_seed(0)
    net = SfMDispNet(0.25, "centered", norm="batch")
    images = torch.rand(4, 3, 64, 128)
    net.train()
    for _ in range(3):
        net(images)  # move the running statistics away from their initial values
    trained = net(images)[0]
    net.eval()
    with torch.no_grad():
        batch = net(images)[0]
        alone = net(images[1:2])[0]
    torch.testing.assert_close(batch[1:2], alone)
    assert (batch - trained).abs().max() > 1e-4  # training used the batch's own statistics
    assert float(batch.min()) >= 0.01 and float(batch.max()) <= 10.01
