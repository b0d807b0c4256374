"""`savo demo` end to end with a CI-sized budget: every artefact exists, the report's numbers are finite, the
plan's steps are the tier's on any machine, and the --minutes cap stops a plan and says so."""

import json
import math
import re

import numpy as np
import pytest

from savo.cli import main

MINUTES = "1.5"  # the smallest tier (below 2 minutes), with a cap its fixed steps never reach


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    main(["demo", "--out", str(out), "--minutes", MINUTES, "--device", "cpu"])
    return out


def test_every_artefact_exists(demo_dir):
    for rel in ["report.md", "plan.json", "trajectories.png", "depth_strip.png", "cache/manifest.json",
                "runs/full/config.json", "runs/full/metrics.csv", "runs/full/loss_curves.png",
                "runs/sfmlearner/config.json", "runs/sfmlearner/loss_curves.png",
                "results/full/00.json", "results/full/pred_00.txt", "results/full/trajectory_00.png",
                "results/sfmlearner/00.json", "results/full/depth.json", "results/sfmlearner/depth.json",
                "results/orb/00.json", "results/zero_motion/00.json"]:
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
    main(["demo", "--out", str(demo_dir), "--minutes", MINUTES, "--device", "cpu"])
    out = capsys.readouterr().out
    assert "synth: reusing" in out
    assert re.search(r"shards: (\d+) \(\1 reused from an earlier run\)", out), out


def test_a_plan_of_another_savo_version_asks_for_fresh(tmp_path, capsys):
    out = tmp_path / "demo"
    out.mkdir()
    (out / "plan.json").write_text(json.dumps({"version": 2, "minutes": 1.5, "device": "cpu"}))
    with pytest.raises(SystemExit) as exit_info:
        main(["demo", "--out", str(out), "--minutes", MINUTES, "--device", "cpu"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "another savo version" in err and "--fresh" in err and str(out) in err


def test_the_plan_records_the_demo_learning_rate(demo_dir):
    plan = json.loads((demo_dir / "plan.json").read_text())
    config = json.loads((demo_dir / "runs" / "full" / "config.json").read_text())
    assert plan["lr"] == config["config"]["lr"] == 1e-3


def test_the_plan_is_the_tiers_fixed_steps_and_every_preset_reaches_them(demo_dir):
    """The steps do not come from a timing of this machine: the plan holds the tier's, and each run's last
    checkpoint is at them (the cap was not reached)."""
    from savo.commands.demo import make_plan
    from savo.train.checkpoint import checkpoint_step

    plan = json.loads((demo_dir / "plan.json").read_text())
    assert plan["steps"] == {"full": 12, "sfmlearner": 20} and plan["seed"] == 0
    assert make_plan(10, "cpu").steps == {"full": 700, "sfmlearner": 1500}
    assert make_plan(10, "cpu") == make_plan(10, "cpu")
    for preset, steps in plan["steps"].items():
        assert checkpoint_step(demo_dir / "runs" / preset / "checkpoints" / "last.pt") == steps, preset
    assert "cap cut the plan short" not in (demo_dir / "report.md").read_text()


def test_the_minutes_cap_stops_the_plan_and_the_report_says_where(tmp_path):
    """0.01 minutes (0.6 s) is spent before training starts: each preset stops after its first step(s)."""
    out = tmp_path / "demo"
    report = run_demo_quietly(out, "0.01")
    assert "The 0.01-minute cap cut the plan short: full stopped at step" in report
    for preset, planned in (("full", 12), ("sfmlearner", 20)):
        line = report.split(f"{preset} stopped at step ", 1)[1]
        assert int(line.split(" of ", 1)[0]) < planned and line.split(" of ", 1)[1].startswith(str(planned))


def test_another_seed_on_an_existing_demo_asks_for_fresh(demo_dir, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["demo", "--out", str(demo_dir), "--minutes", MINUTES, "--device", "cpu", "--seed", "1"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--seed" in err and "seed 0" in err and "--fresh" in err


def run_demo_quietly(out, minutes):
    from savo.commands.demo import run_demo

    return run_demo(out=out, minutes=float(minutes), device="cpu", progress=False)
