"""--threads: savo.util.runtime sets torch's thread pools; bad counts are one sentence naming --threads, exit 2."""

from __future__ import annotations

import os

import pytest

from savo.cli import main
from savo.errors import ConfigError
from savo.util.runtime import (THREAD_VARIABLES, available_cores, check_threads, default_threads, resolve_threads,
                          set_threads, thread_record)

pytest.importorskip("torch")


@pytest.fixture
def no_thread_settings(monkeypatch):
    """No thread count in the environment (the machine then gives all its cores)."""
    for name in THREAD_VARIABLES + ("LOCAL_WORLD_SIZE",):
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def test_available_cores_is_the_affinity_mask():
    assert available_cores() == len(os.sched_getaffinity(0))


def test_default_is_all_cores_shared_among_torchrun_processes(no_thread_settings):
    monkeypatch = no_thread_settings
    assert default_threads() == available_cores() == check_threads(None)
    monkeypatch.setenv("LOCAL_WORLD_SIZE", str(2 * available_cores()))
    assert default_threads() == 1  # never 0
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "1")
    assert default_threads() == available_cores()


def test_set_threads_sets_torch(one_torch_thread, no_thread_settings):
    import torch

    assert set_threads(1) == 1 and torch.get_num_threads() == 1
    assert set_threads(None) == available_cores() and torch.get_num_threads() == available_cores()
    set_threads(1)
    assert set_threads(1) == 1  # a second call (inter-op pool already fixed) is fine


def test_omp_num_threads_1_gives_one_thread(one_torch_thread, no_thread_settings):
    import torch

    torch.set_num_threads(available_cores())  # as a process that ignored the variable would run
    no_thread_settings.setenv("OMP_NUM_THREADS", "1")
    assert resolve_threads(None) == (1, "OMP_NUM_THREADS=1")
    assert set_threads(None) == 1 and torch.get_num_threads() == 1
    record = thread_record(None)
    assert (record["threads"], record["threads_from"]) == (1, "OMP_NUM_THREADS=1")
    assert set_threads(available_cores()) == available_cores()  # --threads wins
    assert thread_record(available_cores())["threads_from"] == "--threads"
    set_threads(1)


def test_the_sources_of_the_thread_count_in_order(no_thread_settings):
    env, cores = no_thread_settings, available_cores()
    assert resolve_threads(None) == (cores, f"all {cores} cores")
    env.setenv("LOCAL_WORLD_SIZE", "2")
    assert resolve_threads(None) == (max(1, cores // 2), f"all {cores} cores / LOCAL_WORLD_SIZE=2")
    env.setenv("SLURM_CPUS_PER_TASK", "2")  # one task for the processes torchrun starts: shared among them
    assert resolve_threads(None) == (1, "SLURM_CPUS_PER_TASK=2 / LOCAL_WORLD_SIZE=2")
    env.delenv("LOCAL_WORLD_SIZE")
    assert resolve_threads(None) == (min(2, cores), "SLURM_CPUS_PER_TASK=2" + (
        "" if cores >= 2 else ", capped at the 1 cores this process may use"))
    env.setenv("MKL_NUM_THREADS", "1")
    assert resolve_threads(None) == (1, "MKL_NUM_THREADS=1")
    env.setenv("OMP_NUM_THREADS", "1,1")  # OpenMP's nested form: the first level
    assert resolve_threads(None) == (1, "OMP_NUM_THREADS=1")
    env.setenv("OMP_NUM_THREADS", str(cores + 3))
    assert resolve_threads(None) == (cores, f"OMP_NUM_THREADS={cores + 3}, capped at the {cores} cores this "
                                            "process may use")
    env.setenv("OMP_NUM_THREADS", "")  # empty: unset
    assert resolve_threads(None) == (1, "MKL_NUM_THREADS=1")
    assert resolve_threads(1) == (1, "--threads")


@pytest.mark.parametrize("value", ["0", "two", "-1"])
def test_a_bad_thread_variable_is_one_sentence_naming_it(no_thread_settings, value):
    no_thread_settings.setenv("OMP_NUM_THREADS", value)
    with pytest.raises(ConfigError) as info:
        default_threads()
    assert str(info.value).startswith(f"OMP_NUM_THREADS={value!r} is not a positive whole number")
    assert "--threads" in str(info.value) and "\n" not in str(info.value)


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
