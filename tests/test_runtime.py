"""--threads: savo.runtime sets torch's thread pools; bad counts are one sentence naming --threads, exit 2."""

from __future__ import annotations

import os

import pytest

from savo.cli import main
from savo.errors import ConfigError
from savo.runtime import available_cores, check_threads, default_threads, set_threads

pytest.importorskip("torch")


def test_available_cores_is_the_affinity_mask():
    assert available_cores() == len(os.sched_getaffinity(0))


def test_default_is_all_cores_shared_among_torchrun_processes(monkeypatch):
    monkeypatch.delenv("LOCAL_WORLD_SIZE", raising=False)
    assert default_threads() == available_cores() == check_threads(None)
    monkeypatch.setenv("LOCAL_WORLD_SIZE", str(2 * available_cores()))
    assert default_threads() == 1  # never 0
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "1")
    assert default_threads() == available_cores()


def test_set_threads_sets_torch(one_torch_thread):
    import torch

    assert set_threads(1) == 1 and torch.get_num_threads() == 1
    assert set_threads(None) == available_cores() and torch.get_num_threads() == available_cores()
    set_threads(1)
    assert set_threads(1) == 1  # a second call (inter-op pool already fixed) is fine


@pytest.mark.parametrize("bad", [0, -1, "too many", 1.5, True])
def test_bad_thread_counts_are_one_sentence_naming_the_option(bad):
    value = available_cores() + 1 if bad == "too many" else bad
    with pytest.raises(ConfigError) as info:
        check_threads(value)
    message = str(info.value)
    assert message.startswith(f"--threads {value} is invalid")
    assert f"from 1 to {available_cores()}" in message and "\n" not in message and message.endswith(".")


def _exit_and_err(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in argv])
    return info.value.code, capsys.readouterr().err


@pytest.mark.parametrize("command", ["train", "eval", "ablate", "demo"])
@pytest.mark.parametrize("bad", ["0", "-3", "many"])
def test_every_command_with_threads_refuses_a_bad_count_with_exit_2(command, bad, tmp_path, capsys):
    value = str(available_cores() + 1) if bad == "many" else bad
    args = {"train": ["train", "--data", tmp_path / "none", "--out", tmp_path / "run"],
            "eval": ["eval", "--seq", "00", "--method", "zero", "--data-root", tmp_path],
            "ablate": ["ablate", "--data", tmp_path / "none", "--out", tmp_path / "ab", "--test-root", tmp_path],
            "demo": ["demo", "--out", tmp_path / "demo"]}[command]
    code, err = _exit_and_err(args + ["--threads", value], capsys)
    assert code == 2
    assert err.startswith(f"savo: error: --threads {value} is invalid") and err.count("\n") == 1
    assert "Traceback" not in err
    assert not (tmp_path / "run").exists() and not (tmp_path / "demo").exists()  # refused before any work
