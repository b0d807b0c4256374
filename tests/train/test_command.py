"""`savo train` as a command: default --data and --out, a run folder that already holds a run, and
error messages in the option names a user types."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest
import torch

from savo.cli import main
from savo.errors import ConfigError
from savo.train import run_train_command

TINY = dict(batch_size=1, seq_len=3, width_mult=0.25, log_every=1, progress=False)


def _steps(run: Path):
    with open(run / "metrics.csv", newline="") as f:
        logged = [int(r["step"]) for r in csv.DictReader(f)]
    return logged, torch.load(run / "checkpoints" / "last.pt", weights_only=True)["step"]


def test_same_options_continue_other_options_are_refused(one_window, tmp_path):
    run = tmp_path / "run"
    options = dict(data=one_window, ablation="flow-lstm", out=run, steps=2, **TINY)
    run_train_command(**options)
    assert _steps(run) == ([1, 2], 2)
    text = run_train_command(**options)  # typed again: the same run, already complete
    assert "continuing the run there (same options)" in text
    assert _steps(run) == ([1, 2], 2)
    with pytest.raises(ConfigError) as info:
        run_train_command(**{**options, "steps": 3, "overrides": ["w_smooth=0.2"]})
    message = str(info.value)
    assert "holds a run with other options" in message
    assert "--steps 2 there, --steps 3 now" in message
    assert "--set w_smooth=default there, --set w_smooth=0.2 now" in message
    assert "--resume" in message and "--overwrite" in message
    assert _steps(run) == ([1, 2], 2)  # refused before anything was written
    text = run_train_command(**{**options, "steps": 3, "resume": True})
    assert "resuming it (--resume)" in text and _steps(run) == ([1, 2, 3], 3)


def test_overwrite_starts_over_and_keeps_what_is_not_the_run(one_window, tmp_path):
    run = tmp_path / "run"
    options = dict(data=one_window, ablation="flow-lstm", out=run, **TINY)
    run_train_command(steps=2, **options)
    (run / "notes.txt").write_text("mine")
    text = run_train_command(steps=1, overwrite=True, **options)
    assert "starting it over (--overwrite)" in text
    assert _steps(run) == ([1], 1) and (run / "notes.txt").read_text() == "mine"
    with pytest.raises(ConfigError, match="--resume .* --overwrite .*pass one of them"):
        run_train_command(steps=1, overwrite=True, resume=True, **options)


def test_default_data_and_run_folder(one_window, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match="reads cache/kitti by default .* run `savo prep` first or pass --data"):
        run_train_command(ablation="flow-lstm", steps=1, **TINY)
    shutil.copytree(one_window, tmp_path / "cache" / "kitti_odometry")
    text = run_train_command(ablation="flow-lstm", steps=1, **TINY)
    assert "on cache/kitti_odometry (the default --data, as cache/kitti holds no shard set)" in text
    assert "into runs/flow-lstm (the default --out)" in text
    assert (tmp_path / "runs" / "flow-lstm" / "checkpoints" / "last.pt").is_file()


@pytest.mark.parametrize("args, typed", [
    (["--seq-len", "1"], "--seq-len 1 is invalid"),
    (["--width-mult", "9"], "--width-mult 9.0 is invalid"),
    (["--set", "lr_gamma=-1"], "--set lr_gamma=-1.0 is invalid"),
    (["--lr", "-1"], "--lr -1.0 is invalid"),
    (["--batch-size", "5"], "--batch-size 5 is larger than"),
])
def test_errors_speak_in_the_options_typed(one_window, tmp_path, capsys, args, typed):
    with pytest.raises(SystemExit) as info:
        main(["train", "--data", str(one_window), "--ablation", "flow-lstm", "--out", str(tmp_path / "r"),
              "--seq-len", "3", *args])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert typed in err and "\n" not in err, err
    assert "Option " not in err and "seq_len" not in err and "batch_size" not in err
