"""A run folder that tells the truth: every configuration it was trained with, the best-so-far of best.pt, and a
checkpoint that survives a process killed at any moment of its save."""

from __future__ import annotations

import json
import os
import random
import signal
import time

import pytest

from savo.errors import CheckpointError
from savo.train import run_train_command
from savo.train.checkpoint import Keys, load_checkpoint, save_checkpoint
from savo.train.config import build_config
from savo.train.distributed import setup
from savo.train.history import HISTORY
from savo.train.trainer import Trainer, train

TINY = dict(batch_size=1, seq_len=3, width_mult=0.25, log_every=1, threads=1)


def _config(data, out, steps, **options):
    return build_config(cli=dict(data=data, out=out, ablation="sfmlearner", steps=steps, **{**TINY, **options}))


def _history(run):
    return json.loads((run / HISTORY).read_text())


def test_resume_with_changed_options_keeps_every_earlier_configuration(one_window, tmp_path):
    run = tmp_path / "run"
    run_train_command(data=one_window, out=run, ablation="sfmlearner", steps=2, progress=False, **TINY)
    first = json.loads((run / "config.json").read_text())
    assert [(e["step"], e["changes"]) for e in _history(run)] == [(0, [])] and _history(run)[0]["config"] == first
    run_train_command(out=run, resume=True, steps=3, lr=1e-4, progress=False)
    run_train_command(out=run, resume=True, steps=3, progress=False)  # nothing changed: no new entry
    entries = _history(run)
    assert [e["step"] for e in entries] == [0, 2]
    assert entries[1]["changes"] == ["config.lr: 0.0002 -> 0.0001", "config.steps: 2 -> 3"]
    assert entries[0]["config"] == first and entries[1]["config"] == json.loads((run / "config.json").read_text())
    assert all(e["started"].endswith("+00:00") for e in entries)  # UTC times
    # a change that makes the checkpoint meaningless is still refused, and leaves the history as it was
    with pytest.raises(CheckpointError, match="sfmlearner"):
        run_train_command(out=run, resume=True, ablation="flow-lstm", progress=False)
    assert _history(run) == entries


def test_a_run_folder_without_a_history_starts_it_from_its_config_json(one_window, tmp_path):
    run = tmp_path / "run"
    run_train_command(data=one_window, out=run, ablation="sfmlearner", steps=1, progress=False, **TINY)
    old = json.loads((run / "config.json").read_text())
    (run / HISTORY).unlink()  # as savo left run folders before it kept one
    run_train_command(out=run, resume=True, steps=2, progress=False)
    entries = _history(run)
    assert (entries[0]["started"], entries[0]["step"], entries[0]["config"]) == (None, None, old)
    assert entries[1]["step"] == 1 and entries[1]["changes"] == ["config.steps: 1 -> 2"]


def test_best_so_far_comes_from_best_pt(shard_set, tmp_path):
    run = tmp_path / "run"
    train(_config(shard_set, run, 2, val_every=1, ckpt_every=1), progress=False)
    last = load_checkpoint(run / "checkpoints" / "last.pt")
    # a better best.pt than last.pt knows of (as when the process died between the two saves)
    better = dict(last, loop={**last[Keys.LOOP], "best": last[Keys.LOOP]["best"] - 1.0})
    save_checkpoint(run / "checkpoints" / "best.pt", {k: v for k, v in better.items() if k not in ("format", "version")})
    trainer = Trainer(_config(shard_set, run, 3, val_every=1, ckpt_every=1, resume=True), setup("cpu"), progress=False)
    assert trainer.resume()
    assert trainer.state.best == last[Keys.LOOP]["best"] - 1.0
    trainer.run()  # its validation is not better than best.pt's: best.pt stays
    assert load_checkpoint(run / "checkpoints" / "best.pt")[Keys.STEP] == 2
    assert load_checkpoint(run / "checkpoints" / "best.pt")[Keys.LOOP]["best"] == last[Keys.LOOP]["best"] - 1.0
    (run / "checkpoints" / "best.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="best.pt: is not a readable savo checkpoint.*delete it"):
        Trainer(_config(shard_set, run, 4, resume=True), setup("cpu"), progress=False).resume()


def test_a_save_killed_at_random_moments_always_leaves_a_checkpoint_that_resumes(one_window, tmp_path):
    run, folder = tmp_path / "run", tmp_path / "run" / "checkpoints"
    train(_config(one_window, run, 2, ckpt_every=1), progress=False)
    trainer = Trainer(_config(one_window, run, 2, resume=True), setup("cpu"), progress=False)
    assert trainer.resume() and trainer.state.step == 2
    start = time.perf_counter()
    trainer.save("last.pt")
    seconds = time.perf_counter() - start
    draw, interrupted = random.Random(42), 0
    for _ in range(10):
        pid = os.fork()
        if pid == 0:  # the child saves over and over (steps 1 and 2 in turn) until it is killed
            try:
                for i in range(10 ** 6):
                    trainer.state.step = 1 + i % 2
                    trainer.save("last.pt")
            finally:
                os._exit(0)
        time.sleep(draw.uniform(0.0, 3.0 * seconds))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        assert load_checkpoint(folder / "last.pt")[Keys.STEP] in (1, 2)  # loadable, whole, one of the saves
        names = sorted(p.name for p in folder.iterdir())
        assert all(n in ("best.pt", "last.pt") or (n.startswith(".last.pt.") and n.endswith(".tmp")) for n in names)
        interrupted = len(names) - len({"best.pt", "last.pt"} & set(names))
    assert interrupted >= 1  # some kills did land inside a save (each leaves its temporary file)
    step = load_checkpoint(folder / "last.pt")[Keys.STEP]
    result = train(_config(one_window, run, 3, resume=True), progress=False)
    assert (result.first_step, result.steps) == (step, 3)
    assert sorted(p.name for p in folder.iterdir()) == ["best.pt", "last.pt"]  # the leftovers are gone
