"""`savo demo` end to end with a CI-sized budget: every artefact exists and the report's numbers are finite."""

import json
import math
import re

import numpy as np
import pytest

from savo.cli import main


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    main(["demo", "--out", str(out), "--minutes", "0.2", "--device", "cpu"])
    return out


def test_every_artefact_exists(demo_dir):
    for rel in ["report.md", "plan.json", "trajectories.png", "depth_strip.png", "cache/manifest.json",
                "runs/full/config.json", "runs/full/metrics.csv", "runs/full/loss_curves.png",
                "runs/sfmlearner/config.json", "runs/sfmlearner/loss_curves.png",
                "results/full/00.json", "results/full/pred_00.txt", "results/full/trajectory_00.png",
                "results/sfmlearner/00.json", "results/orb/00.json", "results/zero_motion/00.json"]:
        assert (demo_dir / rel).is_file(), rel
    assert list((demo_dir / "runs" / "full" / "checkpoints").glob("*.pt"))
    assert (demo_dir / "data" / "train_raw").is_dir() and (demo_dir / "data" / "test_odometry" / "poses").is_dir()


def test_report_numbers_are_finite(demo_dir):
    report = (demo_dir / "report.md").read_text()
    for section in ("## Pose", "## Depth"):
        block = report.split(section, 1)[1].split("##", 1)[0]
        rows = [l for l in block.splitlines() if l.startswith("| ") and "---" not in l][1:]
        assert rows, section
        for row in rows:
            cells = [c.strip() for c in row.strip("|").split("|")][1:]
            for cell in cells:
                # r_err of a method that never turns may legitimately be 0; every cell must be a finite number
                assert math.isfinite(float(cell)), (section, row)
    for name in ("full", "sfmlearner", "orb", "zero_motion"):
        result = json.loads((demo_dir / "results" / name / "00.json").read_text())
        for key in ("ate", "snippet_ate_mean", "rpe_trans"):
            assert result[key] is not None and math.isfinite(result[key]), (name, key)


def test_zero_motion_row_matches_an_independent_computation(demo_dir):
    # Zero motion under sim3 alignment: the best fit of a single point to the GT positions is their
    # centroid, so ATE = RMS distance of the GT positions from their centroid.
    from savo.kitti import read_poses

    gt = read_poses(demo_dir / "data" / "test_odometry" / "poses" / "00.txt")
    p = gt[:, :3, 3]
    expected = math.sqrt(np.mean(np.sum((p - p.mean(0)) ** 2, axis=1)))
    result = json.loads((demo_dir / "results" / "zero_motion" / "00.json").read_text())
    assert result["ate"] == pytest.approx(expected, rel=1e-6)


def test_second_run_reuses_everything(demo_dir, capsys):
    capsys.readouterr()
    main(["demo", "--out", str(demo_dir), "--minutes", "0.2", "--device", "cpu"])
    out = capsys.readouterr().out
    assert "synth: reusing" in out
    assert re.search(r"shards: (\d+) \(\1 reused from an earlier run\)", out), out


def test_a_plan_of_another_savo_version_asks_for_fresh(tmp_path, capsys):
    out = tmp_path / "demo"
    out.mkdir()
    (out / "plan.json").write_text(json.dumps({"version": 2, "minutes": 0.2, "device": "cpu"}))
    with pytest.raises(SystemExit) as exit_info:
        main(["demo", "--out", str(out), "--minutes", "0.2", "--device", "cpu"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "another savo version" in err and "--fresh" in err and str(out) in err


def test_the_plan_records_the_demo_learning_rate(demo_dir):
    plan = json.loads((demo_dir / "plan.json").read_text())
    config = json.loads((demo_dir / "runs" / "full" / "config.json").read_text())
    assert plan["lr"] == config["config"]["lr"] == 1e-3


@pytest.mark.parametrize("preset, critic_steps", [("full", 3), ("sfmlearner", 0)])
def test_the_plans_step_timing_includes_the_critics_step(monkeypatch, preset, critic_steps):
    """The plan divides the budget by a timed training step, so a GAN preset's timing must hold its critic's
    step as the trainer makes it (three timed steps: three critic losses, each followed by its backward)."""
    import savo.train.losses as losses_module
    from savo.commands.demo import _seconds_per_step, _tier

    calls = []
    real = losses_module.discriminator_loss

    def counting(*args, **kwargs):
        loss = real(*args, **kwargs)
        calls.append(loss)
        return loss

    monkeypatch.setattr(losses_module, "discriminator_loss", counting)
    assert _seconds_per_step(preset, _tier(0.2), "cpu") > 0
    assert len(calls) == critic_steps and all(c.grad_fn is not None for c in calls)
