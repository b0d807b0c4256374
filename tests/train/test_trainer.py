"""The training loop: every preset learns, resume is exact, run-folder outputs, bad input."""

from __future__ import annotations

import csv
import json
import math

import h5py
import numpy as np
import pytest
import torch

from savo.cli import main
from savo.errors import CheckpointError, ConfigError, ShardError
from savo.train import run_train_command
from savo.train.checkpoint import load_system
from savo.train.config import LossWeights, build_config
from savo.train.presets import PRESETS

from savo.train.trainer import NonFiniteLossError, train

TINY = dict(batch_size=1, seq_len=3, width_mult=0.25, log_every=1)


def _config(data, out, ablation, steps, overrides=(), **options):
    return build_config(cli=dict(data=data, out=out, ablation=ablation, steps=steps, **{**TINY, **options}),
                        overrides=overrides)


def _rows(run):
    with open(run / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("preset", list(PRESETS))
def test_every_preset_learns_on_a_fixed_batch(preset, one_window, tmp_path):
    # 12 steps: the first few Adam steps at lr 1e-3 are a transient; the photometric terms need ~10 to bite
    # (a 5-step drop came from the old smoothness weight flattening depth)
    result = train(_config(one_window, tmp_path / "run", preset, 12, ["flip=0", "jitter=0"], lr=1e-3),
                   progress=False)
    rows = _rows(tmp_path / "run")
    assert [int(r["step"]) for r in rows] == list(range(1, 13))
    total = [float(r["total"]) for r in rows]
    assert total[-1] < 0.98 * total[0], total
    expected_terms = {"photometric", "mask_reg", "smooth"}
    expected_terms |= {"trajectory"} if PRESETS[preset].trajectory else set()
    expected_terms |= {"gan", "critic"} if PRESETS[preset].gan else set()
    assert expected_terms <= set(rows[0])
    assert result.steps == 12 and (tmp_path / "run" / "checkpoints" / "last.pt").is_file()


def test_resume_continues_the_uninterrupted_curve(shard_set, tmp_path):
    options = dict(data=shard_set, ablation="full", batch_size=2, seq_len=3, width_mult=0.25, log_every=1,
                   val_every=2, ckpt_every=2, overrides=["max_scale=1.2", "jitter=0.2"], progress=False)
    run_train_command(out=tmp_path / "straight", steps=7, **options)
    run_train_command(out=tmp_path / "split", steps=4, **options)
    # a crash after the checkpoint of step 4 leaves rows the resumed run must replace
    with open(tmp_path / "split" / "metrics.csv", "a") as f:
        f.write("5,9,9,9,9,9,9,9,,,,,,,\n")
    run_train_command(out=tmp_path / "split", resume=True, steps=7, progress=False)  # crosses an epoch (5 steps)
    straight, split = _rows(tmp_path / "straight"), _rows(tmp_path / "split")
    assert [r["step"] for r in split] == [str(s) for s in range(1, 8)]
    assert split == straight
    a = torch.load(tmp_path / "straight" / "checkpoints" / "last.pt", weights_only=True)["models"]
    b = torch.load(tmp_path / "split" / "checkpoints" / "last.pt", weights_only=True)["models"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_run_folder_outputs_and_load_system(shard_set, tmp_path):
    run = tmp_path / "run"
    result = train(_config(shard_set, run, "flow-lstm-wgan", 4, val_every=2, ckpt_every=10), progress=False)
    saved = json.loads((run / "config.json").read_text())
    assert saved["preset"] == {"name": "flow-lstm-wgan", "flow_code": True, "lstm": True, "gan": "wgan",
                               "trajectory": False}
    assert saved["config"]["size"] == [64, 32] and saved["loss_weights"]["smooth"] == LossWeights().smooth
    rows = _rows(run)
    assert "val_total" in rows[1] and rows[1]["val_total"] != "" and rows[0]["val_total"] == ""
    for name in ("loss_curves.png", "samples.png"):
        assert (run / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    pytest.importorskip("tensorboard")
    assert list((run / "tb").glob("events.out.tfevents.*")) and "TensorBoard" not in str(result)
    ckpt = torch.load(run / "checkpoints" / "last.pt", weights_only=True)
    assert ckpt["format"] == "savo-checkpoint" and ckpt["version"] == 2 and ckpt["step"] == 4
    assert {"generator", "critic"} <= set(ckpt["optimizers"]) and {"python", "numpy", "torch"} <= set(ckpt["rng"])
    assert (run / "checkpoints" / "best.pt").is_file() and result.best_val is not None
    system, config = load_system(run / "checkpoints" / "last.pt", "cpu")
    assert config["preset"]["name"] == "flow-lstm-wgan"
    from savo.train.data import ShardWindows, collate_windows
    batch = collate_windows([ShardWindows(shard_set, "val", seq_len=3)[0]])
    result.system.eval()
    with torch.no_grad():
        assert torch.allclose(system.losses(batch).total, result.system.losses(batch).total)
    assert not list(run.rglob("*.tmp"))


def test_best_checkpoint_is_chosen_without_the_adversarial_term(shard_set, tmp_path):
    # the GAN term is scored against a critic that learns too, so best.pt must not follow it; a large
    # weight makes it a big part of the total, so a choice that counted it would pick another minimum
    run = tmp_path / "run"
    result = train(_config(shard_set, run, "full", 6, ["w_gan=1.0"], val_every=1, ckpt_every=100), progress=False)
    rows = [r for r in _rows(run) if r["val_total"]]
    chosen = [float(r["val_total"]) - 1.0 * float(r["val_gan"]) for r in rows]
    assert all(float(r["val_gan"]) > 0 for r in rows)
    best = min(range(len(rows)), key=chosen.__getitem__)
    assert result.best_val == pytest.approx(chosen[best], rel=1e-9)
    assert torch.load(run / "checkpoints" / "best.pt", weights_only=True)["step"] == int(rows[best]["step"])


def _nan_flows(path):
    with h5py.File(path, "r+") as f:
        f["flow"][...] = np.nan


def test_nonfinite_loss_stops_naming_the_term_or_is_skipped(tmp_path, make_shards):
    data = make_shards(tmp_path / "data", [("train", 5, 0), ("train", 5, 1)])
    _nan_flows(data / "shards" / "train" / "01_image_02_000.h5")
    with pytest.raises(NonFiniteLossError, match="loss term 'photometric' is nan.*--skip-nonfinite"):
        train(_config(data, tmp_path / "stop", "flow-lstm", 6), progress=False)
    result = train(_config(data, tmp_path / "skip", "flow-lstm", 6, ["skip_nonfinite=true"]), progress=False)
    assert result.skipped == 3  # one epoch: 3 good windows, 3 poisoned ones
    assert all(torch.isfinite(p).all() for p in result.system.parameters())
    assert len(_rows(tmp_path / "skip")) == 6


def test_gradient_clipping_shrinks_the_first_update(one_window, tmp_path):
    """Adam's first step moves each weight by about lr; gradients clipped far below Adam's eps barely move."""
    from savo.train.builders import build_system, seed_everything

    moved = {}
    for clip in (0.0, 1e-9):
        run = tmp_path / f"clip{clip}"
        result = train(_config(one_window, run, "flow-lstm", 1, ["flip=0", "jitter=0", f"grad_clip={clip}"],
                               lr=1e-3), progress=False)
        seed_everything(0)
        init = build_system(json.loads((run / "config.json").read_text()))
        moved[clip] = max(float((p - q).detach().abs().max()) for p, q in zip(result.system.generator_parameters(),
                                                                      init.generator_parameters()))
    assert moved[0.0] == pytest.approx(1e-3, rel=0.05)
    assert moved[1e-9] < 0.2e-3  # |g| <= 1e-9 per weight: step <= lr·1e-9/(1e-9 + eps)


# ---------------------------------------------------------------------- bad input
def test_unwritable_run_folder(one_window, tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="cannot be written"):
        train(_config(one_window, tmp_path / "file" / "run", "flow-lstm", 1), progress=False)


def test_resume_refuses_another_preset_or_size(one_window, tmp_path):
    run = tmp_path / "run"
    train(_config(one_window, run, "flow-lstm", 1), progress=False)
    with pytest.raises(ConfigError, match="already holds a training run.*--resume"):
        train(_config(one_window, run, "flow-lstm", 2), progress=False)
    with pytest.raises(CheckpointError, match="preset 'flow-lstm', not 'full'.*--ablation flow-lstm"):
        run_train_command(out=run, resume=True, ablation="full", steps=2, progress=False)
    with pytest.raises(CheckpointError, match="64x32, not 48x32.*--size 64x32"):
        run_train_command(out=run, resume=True, size=(48, 32), steps=2, progress=False)
    with pytest.raises(ConfigError, match="no config.json"):
        run_train_command(out=tmp_path / "empty", resume=True, progress=False)


def test_bad_options_name_the_key(one_window, tmp_path):
    with pytest.raises(ConfigError, match="unknown option 'lrr'"):
        _config(one_window, tmp_path, "full", 1, ["lrr=1"])
    with pytest.raises(ConfigError, match="batch_size = 'two'"):
        _config(one_window, tmp_path, "full", 1, ["batch_size=two"])
    with pytest.raises(ConfigError, match="--lr -1.0 is invalid: it must be a positive number; pass another --lr"):
        _config(one_window, tmp_path, "full", 1, ["lr=-1"])
    with pytest.raises(ConfigError, match="unknown loss weight w_smoothness"):
        train(_config(one_window, tmp_path / "r", "full", 1, ["w_smoothness=1"]), progress=False)
    with pytest.raises(ConfigError, match="unknown ablation preset 'nope'"):
        train(_config(one_window, tmp_path / "r", "nope", 1), progress=False)
    bad = tmp_path / "bad.json"
    bad.write_text('{"lr": 1e-3,\n "steps": }')
    with pytest.raises(ConfigError, match=r"bad\.json, line 2: is not valid JSON"):
        build_config(cli={}, config_file=bad)
    with pytest.raises(ConfigError, match="larger than the 1 training windows"):
        train(_config(one_window, tmp_path / "r2", "full", 1, batch_size=2), progress=False)


def test_config_file_and_set_layering(one_window, tmp_path):
    cfg_file = tmp_path / "c.json"
    cfg_file.write_text(json.dumps({"lr": 1e-3, "steps": 50, "loss": {"smooth": 0.2}, "size": [64, 32]}))
    cfg = build_config(cli=dict(data=one_window, out=tmp_path / "r", ablation="full", steps=7),
                       config_file=cfg_file, overrides=["w_smooth=0.05", "loss.intervals=[2]", "critic_lr=null"])
    assert (cfg.lr, cfg.steps, cfg.size, cfg.critic_lr) == (1e-3, 7, (64, 32), None)
    assert cfg.loss == {"smooth": 0.05, "intervals": [2]}


def test_not_a_shard_set_fails_before_training(tmp_path):
    with pytest.raises(ShardError, match="not a savo shard set"):
        train(_config(tmp_path / "nothing", tmp_path / "run", "full", 1), progress=False)
    assert not (tmp_path / "run" / "checkpoints" / "last.pt").exists()


def test_cli_trains_and_reports_errors_in_one_line(one_window, tmp_path, capsys):
    main(["train", "--data", str(one_window), "--ablation", "flow-wgan", "--out", str(tmp_path / "run"),
          "--steps", "2", "--batch-size", "1", "--seq-len", "3", "--width-mult", "0.25", "--log-every", "1",
          "--critic-steps", "2", "--lr", "1e-4", "--set", "flip=0"])
    out = capsys.readouterr().out
    assert "Trained flow-wgan for 2 steps" in out
    assert json.loads((tmp_path / "run" / "config.json").read_text())["config"]["critic_steps"] == 2
    with pytest.raises(SystemExit) as exc:
        main(["train", "--data", str(tmp_path / "none"), "--ablation", "full", "--out", str(tmp_path / "r2")])
    assert exc.value.code == 2
    assert "not a savo shard set" in capsys.readouterr().err


def test_time_budget_stops_with_a_checkpoint(one_window, tmp_path):
    result = train(_config(one_window, tmp_path / "run", "flow-lstm", 1000, ["max_seconds=0.001"]), progress=False)
    assert result.steps == 1
    assert torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=True)["step"] == 1
    assert [r["step"] for r in _rows(tmp_path / "run")] == ["1"]


def test_the_run_is_described_from_one_reading_of_the_manifest(one_window, tmp_path, monkeypatch):
    """The shard set's manifest is read once per run: the windows, the splits and config.json's prep record
    all come from that reading; the preset is the one config.json names."""
    import savo.prep.manifest as manifest_module

    calls = []
    real = manifest_module.read_manifest

    def counting(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    for module in ("savo.prep.manifest", "savo.train.data", "savo.train.trainer"):
        monkeypatch.setattr(f"{module}.read_manifest", counting)
    train(_config(one_window, tmp_path / "run", "flow-lstm", 1), progress=False)
    assert len(calls) == 1
    description = json.loads((tmp_path / "run" / "config.json").read_text())
    assert description["prep"] == manifest_module.prep_record(real(one_window))
    assert description["preset"]["name"] == "flow-lstm" and description["model_config"]["context_inject"] == "film"


TB_NOTE = ("No TensorBoard logs were written: writing them needs the tensorboard package, which is not installed; "
           "install it with pip install -e '.[tb]' in the savo folder.")


def test_without_tensorboard_auto_trains_and_says_why_there_are_no_logs(shard_set, tmp_path, hide_modules):
    hide_modules("tensorboard", also=("torch.utils.tensorboard",))
    result = train(_config(shard_set, tmp_path / "auto", "sfmlearner", 2), progress=False)
    assert result.steps == 2 and not (tmp_path / "auto" / "tb").exists()
    assert str(result).splitlines()[-1] == TB_NOTE


def test_without_tensorboard_on_stops_before_writing_anything(shard_set, tmp_path, hide_modules, capsys):
    hide_modules("tensorboard", also=("torch.utils.tensorboard",))
    run = tmp_path / "on"
    with pytest.raises(SystemExit) as info:
        main(["train", "--data", str(shard_set), "--ablation", "sfmlearner", "--out", str(run), "--steps", "2",
              "--seq-len", "3", "--width-mult", "0.25", "--tensorboard", "on"])
    assert info.value.code == 2
    assert capsys.readouterr().err == ("savo: error: --tensorboard on needs the tensorboard package, which is not "
                                       "installed; install it with pip install -e '.[tb]' in the savo folder.\n")
    assert not run.exists()


def test_tensorboard_off_writes_no_logs_and_no_note(shard_set, tmp_path):
    result = train(_config(shard_set, tmp_path / "off", "sfmlearner", 2, tensorboard="off"), progress=False)
    assert not (tmp_path / "off" / "tb").exists() and TB_NOTE not in str(result)
    with pytest.raises(ConfigError, match="--tensorboard sometimes is invalid: it must be one of auto, on, off"):
        _config(shard_set, tmp_path / "bad", "sfmlearner", 2, tensorboard="sometimes")


def test_resume_runs_and_reports_only_the_remaining_steps(one_window, tmp_path, monkeypatch):
    from savo.train.trainer import Trainer

    ran = []
    real_step = Trainer.train_step

    def counted(self, batch):
        ran.append(self.state.step + 1)
        return real_step(self, batch)

    monkeypatch.setattr(Trainer, "train_step", counted)
    options = dict(data=one_window, ablation="flow-lstm", batch_size=1, seq_len=3, width_mult=0.25, log_every=1,
                   ckpt_every=2, progress=False)
    run_train_command(out=tmp_path / "run", steps=4, **options)
    assert ran == [1, 2, 3, 4]
    ran.clear()
    summary = run_train_command(out=tmp_path / "run", resume=True, steps=7, progress=False)
    assert ran == [5, 6, 7]  # a restart from step 0 would run 7 steps
    assert "Trained flow-lstm for 3 more steps (resumed at step 4, now at 7)" in summary
    config = build_config(cli=dict(data=one_window, out=tmp_path / "run", ablation="flow-lstm", steps=7, resume=True,
                                   **{**TINY, "log_every": 1}))
    result = train(config, progress=False)  # finished: nothing left to run
    assert (result.first_step, result.steps, result.steps_run) == (7, 7, 0) and ran == [5, 6, 7]


def test_a_loss_that_cannot_learn_is_warned_about_at_the_start(one_window, tmp_path, capsys):
    # Edge-aware smoothness at 0.1 flattens depth (docs/learning.md): the run still trains, but the CLI says so
    # first, in one line on stderr, and the summary repeats it.
    main(["train", "--data", str(one_window), "--ablation", "sfmlearner", "--out", str(tmp_path / "flat"),
          "--steps", "1", "--batch-size", "1", "--seq-len", "3", "--width-mult", "0.25", "--set", "w_smooth=0.1"])
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.startswith("savo: warning: ")]
    assert len(lines) == 1 and "smoothness weight 0.1" in lines[0] and "Lower w_smooth" in lines[0]
    assert "Trained sfmlearner for 1 steps" in captured.out and "Warning: the edge_aware smoothness" in captured.out
    # the library warns with SavoWarning; the defaults give no warning at all
    from savo.errors import SavoWarning

    with pytest.warns(SavoWarning, match="appearance weight is 0"):
        train(_config(one_window, tmp_path / "dark", "sfmlearner", 1, overrides=["w_appearance=0"]), progress=False)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", SavoWarning)
        train(_config(one_window, tmp_path / "sane", "sfmlearner", 1), progress=False)


def test_gan_weight_zero_runs_no_critic(one_window, tmp_path):
    # w_gan = 0: the discriminator is never stepped (its weights after 3 steps are those after 1) and no
    # adversarial column is logged, while the generator's weights are updated
    for steps in (1, 3):
        train(_config(one_window, tmp_path / f"run{steps}", "full", steps, ["w_gan=0", "flip=0", "jitter=0"],
                      lr=1e-3), progress=False)
    a, b = (torch.load(tmp_path / f"run{s}" / "checkpoints" / "last.pt", weights_only=True)["models"]
            for s in (1, 3))
    disc = [k for k in a if k.startswith("discriminator.")]
    gen = [k for k in a if k.startswith("disp_net.")]
    assert disc and gen
    assert all(torch.equal(a[k], b[k]) for k in disc)
    assert not all(torch.equal(a[k], b[k]) for k in gen)
    assert not {"gan", "critic"} & set(_rows(tmp_path / "run3")[0])


def test_final_schedule_lowers_the_rate_for_the_last_quarter_and_resumes_onto_it(one_window, tmp_path):
    options = dict(data=one_window, ablation="sfmlearner", batch_size=1, seq_len=3, width_mult=0.25, log_every=1,
                   ckpt_every=2, progress=False)
    final = ["lr_schedule=final", "lr_gamma=0.1"]
    run_train_command(out=tmp_path / "straight", steps=8, overrides=final, **options)
    lr = [float(r["lr"]) for r in _rows(tmp_path / "straight")]  # the rate after each step: for the next one
    assert lr == pytest.approx([2e-4] * 5 + [2e-5] * 3)  # 6 = 3/4 of 8 steps done, then ×0.1
    # a run in slices knows only each slice's budget, so it names the step; it then matches the straight run
    run_train_command(out=tmp_path / "split", steps=4, overrides=final + ["lr_step=6"], **options)
    run_train_command(out=tmp_path / "split", resume=True, steps=8, progress=False)
    assert _rows(tmp_path / "split") == _rows(tmp_path / "straight")


def test_a_resumed_run_follows_the_schedule_of_its_new_budget(one_window, tmp_path):
    # "continue (and extend) a run": a run of 4 cosine steps resumed with --steps 8 anneals towards step 8
    # from where it stands, as a run of 8 steps does; the saved schedule (period 4) is not what it follows
    options = dict(data=one_window, ablation="sfmlearner", batch_size=1, seq_len=3, width_mult=0.25, log_every=1,
                   ckpt_every=2, progress=False, overrides=["lr_schedule=cosine"])
    run_train_command(out=tmp_path / "straight", steps=8, **options)
    cosine = lambda k, n: 2e-4 * 0.5 * (1 + math.cos(math.pi * k / n))  # noqa: E731  the rate after k of n steps
    assert [float(r["lr"]) for r in _rows(tmp_path / "straight")] == pytest.approx(
        [cosine(k, 8) for k in range(1, 9)], abs=1e-12)
    run_train_command(out=tmp_path / "extended", steps=4, **options)
    run_train_command(out=tmp_path / "extended", resume=True, steps=8, progress=False)
    lr = [float(r["lr"]) for r in _rows(tmp_path / "extended")]
    assert lr == pytest.approx([cosine(k, 4) for k in range(1, 5)] + [cosine(k, 8) for k in range(5, 9)], abs=1e-12)
