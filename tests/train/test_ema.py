"""The weights' moving average: its arithmetic, its place in checkpoints, evaluation and resume."""

from __future__ import annotations

import pytest
import torch

from savo.errors import ConfigError
from savo.train import run_train_command
from savo.train.checkpoint import load_system
from savo.train.config import build_config
from savo.train.ema import WeightAverage
from savo.train.trainer import train


def test_average_follows_the_ramped_decay_and_applied_restores_the_weights():
    net = torch.nn.Linear(2, 1)
    with torch.no_grad():
        net.weight.fill_(1.0)
        net.bias.fill_(0.0)
    ema = WeightAverage(net, decay=0.5)
    expected = torch.ones(1, 2)
    for step, value in ((1, 3.0), (2, 5.0), (3, -1.0)):
        with torch.no_grad():
            net.weight.fill_(value)
        ema.update(step)
        d = min(0.5, (1 + step) / (10 + step))  # 2/11, 3/12, then 0.5 from step 8 on; here the ramp
        expected = d * expected + (1 - d) * value
        torch.testing.assert_close(ema.state_dict()["weight"], expected)
    assert ema.rate(8) == 0.5 and ema.rate(1) == pytest.approx(2 / 11)
    with ema.applied():
        torch.testing.assert_close(net.weight.detach(), expected)
    assert torch.all(net.weight == -1.0)
    with pytest.raises(ValueError):
        WeightAverage(net, decay=1.0)


def test_runs_with_ema_evaluate_the_average_and_resume_exactly(shard_set, tmp_path):
    options = dict(data=shard_set, ablation="flow-lstm", batch_size=2, seq_len=3, width_mult=0.25, log_every=1,
                   val_every=2, ckpt_every=2, overrides=["ema=0.9", "flip=0", "jitter=0"], progress=False)
    run_train_command(out=tmp_path / "straight", steps=5, **options)
    ckpt = torch.load(tmp_path / "straight" / "checkpoints" / "last.pt", weights_only=True)
    assert set(ckpt["ema"]) == set(ckpt["models"])
    assert any(not torch.equal(ckpt["ema"][k], ckpt["models"][k]) for k in ckpt["models"])
    system, _ = load_system(tmp_path / "straight" / "checkpoints" / "last.pt")
    assert all(torch.equal(v, ckpt["ema"][k]) for k, v in system.state_dict().items())
    # a run stopped at step 2 and resumed continues both the weights and their average
    run_train_command(out=tmp_path / "split", steps=2, **options)
    run_train_command(out=tmp_path / "split", resume=True, steps=5, progress=False)
    other = torch.load(tmp_path / "split" / "checkpoints" / "last.pt", weights_only=True)
    for key in ("models", "ema"):
        assert all(torch.equal(ckpt[key][k], other[key][k]) for k in ckpt[key])


def test_the_trained_system_handed_back_holds_the_average(one_window, tmp_path):
    config = build_config(cli=dict(data=one_window, out=tmp_path / "run", ablation="sfmlearner", steps=3,
                                   batch_size=1, seq_len=3, width_mult=0.25), overrides=["ema=0.9"])
    result = train(config, progress=False)
    ckpt = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=True)
    assert all(torch.equal(v.cpu(), ckpt["ema"][k]) for k, v in result.system.state_dict().items())


def test_ema_outside_its_range_names_the_key(tmp_path):
    with pytest.raises(ConfigError, match="ema"):
        build_config(cli=dict(data=tmp_path, out=tmp_path / "run", ablation="full"), overrides=["ema=1"]).validate()
