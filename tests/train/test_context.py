"""The sequential model's motion context: backward flow, DispNet's flow input, FiLM, PoseNet's context, options."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from savo.errors import ConfigError
from savo.train.models import DispNet, PoseNet
from savo.train.models.flow import MIN_MEDIAN_FLOW, backward_flow, flow_pixels
from savo.train.config import LossWeights, ModelConfig
from savo.train.system import stream_by_steps
from savo.train.kinds import make_system

H, W = 32, 64


def test_backward_flow_of_a_constant_flow_is_its_negative_everywhere():
    flow = torch.empty(2, 2, H, W)
    flow[0, 0], flow[0, 1] = 1.5, -0.75
    flow[1, 0], flow[1, 1] = -3.25, 2.0
    back = backward_flow(flow)
    assert torch.allclose(back, -flow, atol=1e-5)


def test_backward_flow_inverts_an_affine_flow_as_the_inverse_map_says():
    # forward map p -> q = (I + A) p + c; its inverse q -> p = (I + A)^-1 (q - c), by hand in numpy
    A = np.array([[0.02, -0.01], [0.015, 0.03]])
    c = np.array([1.2, -0.6])
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    p = np.stack([xs, ys], -1)
    fwd = p @ A.T + c
    q = p  # evaluate the backward flow on the same pixel grid (now frame i+1's)
    inv = np.linalg.inv(np.eye(2) + A)
    expected = (q - c) @ inv.T - q
    flow = torch.from_numpy(fwd.transpose(2, 0, 1)[None]).float()
    back = backward_flow(flow, iterations=5)[0].numpy().transpose(1, 2, 0)
    inner = (slice(4, H - 4), slice(4, W - 4))  # pixels whose source lies inside frame i
    assert np.abs(back[inner] - expected[inner]).max() < 2e-3
    # one iteration is visibly worse: the fixed point is what does the work
    rough = backward_flow(flow, iterations=1)[0].numpy().transpose(1, 2, 0)
    assert np.abs(rough[inner] - expected[inner]).max() > 10 * np.abs(back[inner] - expected[inner]).max()


def test_flow_pixels_divides_by_the_median_magnitude_and_keeps_a_standing_camera_quiet():
    flow = torch.zeros(2, 2, H, W)
    flow[0, 0] = 4.0                          # 4 px to the right everywhere: median magnitude 4
    flow[0, 0, :, :8] = 12.0                  # a near strip moving three times as far
    out = flow_pixels(flow)
    assert torch.allclose(out[0, 0, :, 20:40], torch.full((H, 20), -1.0), atol=1e-4)
    assert out[0, 0, :, 1:6].mean().item() == pytest.approx(-3.0, abs=1e-3)
    flow[1, 1] = 0.01                         # a camera at rest: divided by MIN_MEDIAN_FLOW, not by 0.01
    assert torch.allclose(flow_pixels(flow)[1, 1], torch.full((H, W), -0.01 / MIN_MEDIAN_FLOW), atol=1e-5)
    assert torch.isfinite(flow_pixels(torch.zeros(1, 2, H, W))).all()


def test_film_of_a_zero_layer_is_the_plain_decoder_and_a_code_moves_every_scale():
    torch.manual_seed(0)
    film = DispNet(0.25, code_dim=8, inject="film")
    plain = DispNet(0.25)
    plain.load_state_dict({k: v for k, v in film.state_dict().items() if not k.startswith("film.")})
    for layer in film.film:
        torch.nn.init.zeros_(layer.weight)
        torch.nn.init.zeros_(layer.bias)
    x, code = torch.rand(2, 3, H, W), torch.randn(2, 8)
    for a, b in zip(film(x, code), plain(x)):
        assert torch.equal(a, b)
    torch.manual_seed(1)
    for layer in film.film:
        torch.nn.init.normal_(layer.weight, std=0.3)
    moved = [((a - b).abs() / b).mean().item() for a, b in zip(film(x, code), plain(x))]
    assert min(moved) > 1e-2  # the code reaches the levels next to every disparity head


def test_bottleneck_injection_barely_moves_an_untrained_dispnet():
    """The report's injection: the measured reason the old context was inert (docs/model.md)."""
    torch.manual_seed(0)
    net = DispNet(0.5, code_dim=64, inject="bottleneck")
    x = torch.rand(2, 3, 64, 128)
    a, b = net(x, torch.randn(2, 64))[0], net(x, torch.randn(2, 64))[0]
    film = DispNet(0.5, code_dim=64, inject="film")
    c, d = film(x, torch.randn(2, 64))[0], film(x, torch.randn(2, 64))[0]
    assert ((a - b).abs() / a).mean() < 1e-3 < ((c - d).abs() / c).mean()


def test_dispnet_flow_channels_and_wrong_inputs():
    net = DispNet(0.25, code_dim=4, inject="film", extra_channels=2)
    assert [tuple(d.shape) for d in net(torch.rand(1, 5, H, W), torch.zeros(1, 4))][0] == (1, 1, H, W)
    with pytest.raises(ValueError, match="5 input channels"):
        net(torch.rand(1, 3, H, W), torch.zeros(1, 4))
    with pytest.raises(ValueError, match="code"):
        net(torch.rand(1, 5, H, W))
    with pytest.raises(ValueError, match="inject"):
        DispNet(0.25, code_dim=4, inject="concat")


def test_posenet_context_scales_the_pose_features():
    torch.manual_seed(0)
    net = PoseNet(0.25, explainability=False, context_dim=6)
    prev, cur, disp = torch.rand(2, 3, H, W), torch.rand(2, 3, H, W), torch.rand(2, 1, H, W) + 0.5
    a, _ = net(prev, cur, disp, with_mask=False, context=torch.zeros(2, 6))
    b, _ = net(prev, cur, disp, with_mask=False, context=torch.randn(2, 6))
    assert not torch.allclose(a, b)
    with pytest.raises(ValueError, match="context"):
        net(prev, cur, disp, with_mask=False)


def test_context_options_need_a_preset_with_flow_and_valid_values():
    with pytest.raises(ConfigError, match="model.disp_flow=pixels.*sfmlearner"):
        make_system("sfmlearner", ModelConfig(width_mult=0.25, size=(W, H), seq_len=3, disp_flow="pixels"))
    with pytest.raises(ConfigError, match="model.pose_context"):
        make_system("sfmlearner", ModelConfig(width_mult=0.25, size=(W, H), seq_len=3, pose_context=True))
    with pytest.raises(ConfigError, match="model.disp_flow must be one of none, pixels"):
        ModelConfig(disp_flow="dense")
    with pytest.raises(ConfigError, match="model.context_inject"):
        ModelConfig(context_inject="everywhere")
    plain = make_system("sfmlearner", ModelConfig(width_mult=0.25, size=(W, H), seq_len=3))
    assert plain.cfg.disp_flow is None and plain.cfg.context_inject is None


def _batch(n: int = 5, b: int = 2):
    torch.manual_seed(3)
    K = torch.tensor([[40.0, 0, 33.0], [0, 44.0, 15.0], [0, 0, 1]]).expand(b, 3, 3).clone()
    return {"rgb": torch.rand(b, n, 3, H, W), "flow": 2 * torch.randn(b, n - 1, 2, H, W), "K": K}


@pytest.mark.parametrize("preset", ["flow-lstm", "flow-wgan", "full"])
def test_every_context_option_trains_and_streams_as_one_batched_pass(preset):
    cfg = ModelConfig(width_mult=0.25, size=(W, H), seq_len=5, context_inject="film", flow_init="he",
                      disp_flow="pixels", pose_context=True)
    system = make_system(preset, cfg)
    batch = _batch()
    out = system.losses(batch, LossWeights(intervals=(2, 4)))
    out.total.backward()
    assert system.flow_encoder.blocks[0][0].weight.grad.abs().sum() > 0  # the code is trained
    assert system.disp_net.encoder[0][0][0].weight.grad[:, 3:].abs().sum() > 0  # and so are the flow channels
    system.eval()
    frames = [(batch["rgb"][:, i], None if i == 0 else batch["flow"][:, i - 1]) for i in range(5)]
    chunked = system.predict_stream(frames, want_depth=True, batch=2)
    stepped = stream_by_steps(system, frames, True)
    assert torch.allclose(chunked.disp, stepped.disp, rtol=1e-4, atol=1e-5)
    assert torch.allclose(chunked.T_src_tgt, stepped.T_src_tgt, atol=1e-5)


def test_the_flow_input_is_the_incoming_flow_of_each_target():
    """Window frame t's flow channels come from flow t−1 (frame 0: zeros), as a stream feeds them."""
    system = make_system("flow-lstm", ModelConfig(width_mult=0.25, size=(W, H), seq_len=4, disp_flow="pixels"))
    batch = _batch(4, 1)
    window = system.window_depth_input(batch["rgb"], batch["flow"], first=0)
    assert torch.equal(window[0, 3:], torch.zeros(2, H, W))
    for t in (1, 2, 3):
        expected = system.depth_input(batch["rgb"][:, t], batch["flow"][:, t - 1])
        assert torch.allclose(window[t], expected[0])
        assert torch.allclose(system.window_depth_input(batch["rgb"], batch["flow"], first=1)[t - 1], expected[0])


def test_legacy_sequential_runs_keep_the_reports_context():
    from savo.train.builders import LEGACY_CONTEXT_FIELDS, build_system

    system = make_system("full", ModelConfig(width_mult=0.25, size=(W, H), seq_len=3))
    description = {"preset": {"name": "full"},
                   "model_config": {k: v for k, v in vars(system.cfg).items() if k not in LEGACY_CONTEXT_FIELDS}}
    old = build_system(description)
    assert old.cfg.context_inject == "bottleneck" and old.cfg.flow_init == "xavier"
    assert old.disp_net.code_proj is not None and old.disp_net.film is None and old.flow_channels == 0
    snippet = make_system("sfmlearner", ModelConfig(width_mult=0.25, size=(W, H), seq_len=3))
    assert build_system({"preset": {"name": "sfmlearner"}, "model_config": vars(snippet.cfg)}).cfg.disp_flow is None


def test_a_checkpoint_this_savo_cannot_build_names_its_savo_version(tmp_path):
    import json

    from savo.errors import CheckpointError
    from savo.train.checkpoint import Keys, load_system, save_checkpoint

    system = make_system("flow-lstm", ModelConfig(width_mult=0.25, size=(W, H), seq_len=3))
    description = {"savo_version": "9.9.9", "preset": {"name": "flow-lstm"},
                   "model_config": {**vars(system.cfg), "size": [W, H], "context_inject": "attention"}}
    path = save_checkpoint(tmp_path / "new.pt", {Keys.CONFIG: json.dumps(description),
                                                 Keys.MODELS: system.state_dict()})
    with pytest.raises(CheckpointError, match=r"savo 9\.9\.9.*context_inject"):
        load_system(path)


def test_the_trainers_inputs_are_frames_flow_and_intrinsics(shard_set):
    """No ground truth reaches training: a window holds rgb, flow and K only (the oracle is a bench's)."""
    from savo.train.data import ShardWindows

    item = ShardWindows(shard_set, "train", 3)[0]
    assert set(item) == {"rgb", "flow", "K"}
    for preset in ("sfmlearner", "flow-lstm", "full"):
        assert set(make_system(preset, ModelConfig(width_mult=0.25, size=(W, H), seq_len=3)).required_inputs) <= set(item)


def test_context_effect_is_zero_without_a_path_for_the_context_and_positive_with_one():
    from savo.eval.context import context_effect

    torch.manual_seed(0)
    batch = _batch(9, 1)
    rgb, flows = batch["rgb"][0, 1:], batch["flow"][0]
    system = make_system("flow-lstm", ModelConfig(width_mult=0.25, size=(W, H), seq_len=5, context_inject="film",
                                                 flow_init="he", disp_flow="pixels")).eval()
    effect = context_effect(system, rgb, flows, shift=3)
    assert effect["code"] > 1e-3 and effect["flow"] > 1e-3 and effect["both"] > 1e-3
    for layer in system.disp_net.film:  # no path from the code to depth: exactly no change
        torch.nn.init.zeros_(layer.weight)
        torch.nn.init.zeros_(layer.bias)
    still = context_effect(system, rgb, flows, shift=3)
    assert still["code"] == 0.0 and still["code_shape"] == 0.0 and still["flow_shape"] > 1e-3
    plain = make_system("flow-lstm", ModelConfig(width_mult=0.25, size=(W, H), seq_len=5)).eval()
    assert context_effect(plain, rgb, flows, shift=3)["flow"] == 0.0
    with pytest.raises(ConfigError, match="no motion context"):
        context_effect(make_system("sfmlearner", ModelConfig(width_mult=0.25, size=(W, H), seq_len=3)), rgb, flows)
    with pytest.raises(ConfigError, match="shift"):
        context_effect(system, rgb, flows, shift=8)
