"""Checkpoint files: atomic writes, format checks, RNG round trips."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from savo.errors import CheckpointError
from savo.train.checkpoint import load_checkpoint, load_system, rng_state, save_checkpoint, set_rng_state


def test_save_is_atomic_and_loads_weights_only(tmp_path):
    path = tmp_path / "ck" / "last.pt"
    save_checkpoint(path, {"step": 3, "models": {"w": torch.arange(4.0)}, "config": "{}"})
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt"]
    data = torch.load(path, weights_only=True)
    assert data["format"] == "savo-checkpoint" and data["version"] == 2 and data["step"] == 3
    assert torch.equal(load_checkpoint(path)["models"]["w"], torch.arange(4.0))


def test_a_failed_write_leaves_the_previous_checkpoint_whole(tmp_path):
    path = tmp_path / "last.pt"
    save_checkpoint(path, {"step": 1})
    with pytest.raises(Exception):
        save_checkpoint(path, {"step": 2, "bad": lambda: None})  # not picklable
    assert load_checkpoint(path)["step"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]


def test_foreign_files_and_other_versions_are_refused(tmp_path):
    torch.save({"state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="other.pt: is not a savo checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    torch.save({"format": "savo-checkpoint", "version": 7}, tmp_path / "v7.pt")
    with pytest.raises(CheckpointError, match="version 7, this savo reads version 2"):
        load_system(tmp_path / "v7.pt")
    (tmp_path / "text.pt").write_text("hello")
    with pytest.raises(CheckpointError, match="not a readable savo checkpoint"):
        load_checkpoint(tmp_path / "text.pt")
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_rng_states_survive_a_weights_only_round_trip(tmp_path):
    random.seed(1)
    np.random.seed(2)
    torch.manual_seed(3)
    np.random.randn()  # leaves a cached gaussian in numpy's legacy state
    save_checkpoint(tmp_path / "r.pt", {"rng": rng_state()})
    expected = (random.random(), np.random.randn(3).tolist(), torch.rand(3).tolist())
    random.seed(9)
    np.random.seed(9)
    torch.manual_seed(9)
    set_rng_state(load_checkpoint(tmp_path / "r.pt")["rng"])
    assert (random.random(), np.random.randn(3).tolist(), torch.rand(3).tolist()) == expected
