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
