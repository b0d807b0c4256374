"""Two gloo processes on CPU train in lock-step: identical weights on both ranks, rank 0 alone writes."""

from __future__ import annotations

import csv
import os
import socket

import pytest
import torch
import torch.multiprocessing as mp


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank_main(rank: int, world: int, port: int, data: str, out: str, results: str) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    from savo.train.config import build_config
    from savo.train.trainer import train

    config = build_config(cli=dict(data=data, out=out, ablation="full", steps=3, batch_size=1, seq_len=3,
                                   width_mult=0.25, log_every=1, device="cpu"))
    result = train(config, progress=False)
    torch.save({k: v.detach().clone() for k, v in result.system.state_dict().items()},
               os.path.join(results, f"rank{rank}.pt"))


@pytest.mark.slow
def test_two_gloo_ranks_hold_identical_weights(shard_set, tmp_path):
    out, results = tmp_path / "run", tmp_path / "results"
    results.mkdir()
    mp.spawn(_rank_main, args=(2, _free_port(), str(shard_set), str(out), str(results)), nprocs=2, join=True)
    a = torch.load(results / "rank0.pt", weights_only=True)
    b = torch.load(results / "rank1.pt", weights_only=True)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    # they trained (on different windows: without the gradient all-reduce they would differ)
    last = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    assert last["step"] == 3 and all(torch.equal(last["models"][k], a[k]) for k in a)
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["step"] for r in rows] == ["1", "2", "3"] and "critic" in rows[0]


SGD_CRITIC = dict(ablation="flow-lstm-patchgan", steps=2, batch_size=1, seq_len=3, width_mult=0.25, log_every=1,
                  device="cpu")
SGD_OVERRIDES = ["critic_optimizer=sgd", "critic_lr=0.05",  # SGD: a gradient twice as large would show
                 "w_gan_real=raw"]


def _rank_records_windows(rank: int, world: int, port: int, data: str, out: str, results: str) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    from savo.train import data as data_module
    from savo.train.config import build_config
    from savo.train.trainer import train

    seen = []
    real_getitem = data_module.ShardWindows.__getitem__

    def recording(self, key):
        if self.split == "train":
            seen.append(int(key))
        return real_getitem(self, key)

    data_module.ShardWindows.__getitem__ = recording
    config = build_config(cli=dict(data=data, out=out, **SGD_CRITIC), overrides=SGD_OVERRIDES)
    result = train(config, progress=False)
    torch.save({"keys": seen, "params": {k: p.detach().clone() for k, p in result.system.named_parameters()}},
               os.path.join(results, f"rank{rank}.pt"))


@pytest.mark.slow
def test_two_ranks_read_disjoint_windows_and_step_as_one_process_on_both(shard_set, tmp_path):
    import json

    from savo.train import builders
    from savo.train.config import build_config
    from savo.train.data import Augment, ShardWindows, collate_windows


    out, results = tmp_path / "run", tmp_path / "results"
    results.mkdir()
    mp.spawn(_rank_records_windows, args=(2, _free_port(), str(shard_set), str(out), str(results)), nprocs=2,
             join=True)
    ranks = [torch.load(results / f"rank{r}.pt", weights_only=True) for r in (0, 1)]
    # epoch 0 is one permutation of the 10 training windows (seed 0); rank r takes its elements r, r + 2, ...
    order = torch.randperm(10, generator=torch.Generator().manual_seed(0)).tolist()
    assert [ranks[r]["keys"] for r in (0, 1)] == [order[0:4:2], order[1:4:2]]
    assert not set(ranks[0]["keys"]) & set(ranks[1]["keys"])

    # one process, the same start, each step on the mean loss of both ranks' windows (the doubled batch;
    # BatchNorm and the valid-pixel mean make a stacked batch of two differ from that mean, so each
    # window goes through the networks as it did on its rank)
    config = build_config(cli=dict(data=shard_set, out=tmp_path / "ref", **SGD_CRITIC), overrides=SGD_OVERRIDES)
    description = json.loads((out / "config.json").read_text())
    builders.seed_everything(config.seed)
    system = builders.build_system(description).train()
    weights = builders.loss_weights_from(description)
    gen_opt = builders.make_generator_optimizer(config, system.generator_parameters())
    critic_opt = builders.make_critic_optimizer(config, "patchgan", system.discriminator.parameters())
    windows = ShardWindows(shard_set, "train", 3, augment=Augment(config.flip, config.jitter, config.max_scale),
                           seed=config.seed)
    for step in range(2):
        batches = [collate_windows([windows[ranks[r]["keys"][step]]]) for r in (0, 1)]
        outs = [system.losses(b, weights) for b in batches]
        gen_opt.zero_grad()
        (sum(o.total for o in outs) / 2).backward()
        gen_opt.step()
        critic_opt.zero_grad()
        (sum(system.critic_loss(b, o, weights) for b, o in zip(batches, outs)) / 2).backward()
        critic_opt.step()
    expected = dict(system.named_parameters())
    for name, value in ranks[0]["params"].items():
        assert torch.equal(value, ranks[1]["params"][name]), name
        torch.testing.assert_close(value, expected[name].detach(), atol=1e-6, rtol=1e-4, msg=name)
    builders.seed_everything(config.seed)
    start = dict(builders.build_system(description).named_parameters())
    assert max(float((v - start[k].detach()).abs().max()) for k, v in ranks[0]["params"].items()) > 1e-4  # trained
