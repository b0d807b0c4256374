"""Speed options of savo train: --threads recorded in config.json, --compile (state_dict without prefixes,
one-sentence errors when torch.compile is missing or cannot compile)."""

from __future__ import annotations

import json

import pytest
import torch

from savo.cli import main
from savo.errors import ConfigError
from savo.util.runtime import available_cores
from savo.train import builders, run_train_command
from savo.train.checkpoint import load_checkpoint, load_system
from savo.train.config import build_config
from savo.train.data import collate_windows
from savo.train.distributed import setup
from savo.train.trainer import Trainer

TINY = dict(batch_size=1, seq_len=3, width_mult=0.25, log_every=1)


def test_threads_are_set_and_recorded_in_config_json(one_window, tmp_path, monkeypatch):
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "SLURM_CPUS_PER_TASK", "LOCAL_WORLD_SIZE"):
        monkeypatch.delenv(name, raising=False)  # the machine says nothing: every core
    run_train_command(data=one_window, out=tmp_path / "run", ablation="sfmlearner", steps=1, threads=1,
                      progress=False, **TINY)
    assert torch.get_num_threads() == 1
    description = json.loads((tmp_path / "run" / "config.json").read_text())
    assert description["config"]["threads"] == 1 and description["config"]["compile"] is False
    assert description["runtime"]["threads"] == 1 and description["runtime"]["cores"] == available_cores()
    assert description["runtime"]["threads_from"] == "--threads"
    assert description["runtime"]["compile"] is False and description["runtime"]["torch"] == torch.__version__
    # the default is every core
    run_train_command(data=one_window, out=tmp_path / "all", ablation="sfmlearner", steps=1, progress=False, **TINY)
    assert torch.get_num_threads() == available_cores()
    description = json.loads((tmp_path / "all" / "config.json").read_text())
    assert description["config"]["threads"] is None and description["runtime"]["threads"] == available_cores()
    assert description["runtime"]["threads_from"] == f"all {available_cores()} cores"
    # OMP_NUM_THREADS decides when --threads is not given, and config.json says so
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    run_train_command(data=one_window, out=tmp_path / "omp", ablation="sfmlearner", steps=1, progress=False, **TINY)
    assert torch.get_num_threads() == 1
    runtime = json.loads((tmp_path / "omp" / "config.json").read_text())["runtime"]
    assert (runtime["threads"], runtime["threads_from"]) == (1, "OMP_NUM_THREADS=1")
    monkeypatch.delenv("OMP_NUM_THREADS")
    # a thread count says how a run executes, not what it is: another one continues the same run
    note = run_train_command(data=one_window, out=tmp_path / "all", ablation="sfmlearner", steps=1, threads=1,
                             progress=False, **TINY)
    assert "continuing the run there" in note


def _trainer(data, out, **options):
    config = build_config(cli=dict(data=data, out=out, ablation="full", steps=1, **{**TINY, **options}))
    return Trainer(config, setup("cpu"), progress=False)


def test_compiled_run_saves_the_uncompiled_state_dict(one_window, tmp_path, monkeypatch):
    # compilation is lazy (on the first call); the keys are what must not change
    monkeypatch.setattr(builders, "check_compile", lambda device="cpu": None)
    plain = _trainer(one_window, tmp_path / "plain")
    compiled = _trainer(one_window, tmp_path / "compiled", compile=True)
    assert all(getattr(m, "_compiled_call_impl", None) is not None
               for m in (compiled.system.disp_net, compiled.system.pose_net, compiled.system.discriminator))
    assert getattr(plain.system.disp_net, "_compiled_call_impl", None) is None
    path = compiled.save("last.pt")
    keys = list(load_checkpoint(path)["models"])
    assert keys == list(plain.system.state_dict()) and not any("_orig_mod" in k for k in keys)
    system, _ = load_system(path, "cpu")  # an uncompiled system loads it, weights equal
    for name, value in compiled.system.state_dict().items():
        assert torch.equal(system.state_dict()[name], value), name


class _Failed(Exception):
    """Stands in for torch's BackendCompilerFailed (its module is set to dynamo's below)."""


_Failed.__module__ = "torch._dynamo.exc"


def test_compile_errors_are_one_sentence_naming_the_option(monkeypatch):
    def broken(fn, *a, **k):
        def run(*args):
            raise _Failed("backend='inductor' raised:\nInvalidCxxCompiler: No working C++ compiler found")
        return run

    monkeypatch.setattr(torch, "compile", broken)
    with pytest.raises(ConfigError) as info:
        builders.check_compile("cpu")
    message = str(info.value)
    assert message.startswith("--compile failed") and "\n" not in message and "drop --compile" in message
    assert "_Failed" in message and "C compiler" in message

    import torch._dynamo as dynamo

    monkeypatch.setattr(dynamo, "is_dynamo_supported", lambda: False)
    with pytest.raises(ConfigError, match=r"^--compile needs torch.compile, which torch .* does not support"):
        builders.check_compile("cpu")
    monkeypatch.delattr(torch, "compile")
    with pytest.raises(ConfigError, match=r"^--compile needs torch.compile, which torch .* lacks"):
        builders.check_compile("cpu")


def test_compile_failing_on_the_first_step_is_the_same_sentence(one_window, tmp_path, monkeypatch):
    monkeypatch.setattr(builders, "check_compile", lambda device="cpu": None)
    trainer = _trainer(one_window, tmp_path / "run", compile=True)

    def fail(*a, **k):
        raise _Failed("inductor could not build a kernel")

    monkeypatch.setattr(trainer.system, "losses", fail)
    batch = next(iter(torch.utils.data.DataLoader(trainer.train_set, batch_size=1,
                                                  collate_fn=collate_windows)))
    with pytest.raises(ConfigError, match=r"^--compile failed: .*could not build a kernel.*drop --compile"):
        trainer.train_step(batch)


def test_cli_compile_without_a_working_torch_compile_exits_2(one_window, tmp_path, monkeypatch, capsys):
    monkeypatch.delattr(torch, "compile")
    with pytest.raises(SystemExit) as info:
        main(["train", "--data", str(one_window), "--out", str(tmp_path / "run"), "--ablation", "sfmlearner",
              "--steps", "1", "--seq-len", "3", "--batch-size", "1", "--width-mult", "0.25", "--compile"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1 and "--compile" in err and "Traceback" not in err
    assert not (tmp_path / "run" / "config.json").exists()
