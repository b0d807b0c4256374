"""bench/learn.py's training drives from several worlds: each sequence is the drive of its world, renamed."""

from __future__ import annotations

import filecmp
import json

import pytest

from savo.synth import synthesize


def test_training_drives_of_two_worlds_are_those_worlds_drives_in_order(tmp_path, bench_script):
    synth = tmp_path / "synth"
    bench_script("learn").render_training_drives(synth, [3, 4], 2, 3, (64, 32), 1)
    assert sorted(p.name for p in (synth / "sequences").iterdir()) == ["00", "01", "02", "03"]
    assert json.loads((synth / "worlds.json").read_text()) == [3, 4]
    assert not (tmp_path / "synth.partial").exists()
    alone = tmp_path / "world4"
    synthesize(out=alone, layout="odometry", drives=2, frames=3, size=(64, 32), seed=4, progress=False)
    for drive, name in (("00", "02"), ("01", "03")):  # world 4's drives follow world 3's
        assert filecmp.cmp(alone / "poses" / f"{drive}.txt", synth / "poses" / f"{name}.txt", shallow=False)
        for frame in ("000000.png", "000002.png"):
            assert filecmp.cmp(alone / "sequences" / drive / "image_2" / frame,
                               synth / "sequences" / name / "image_2" / frame, shallow=False)
    single = tmp_path / "one"  # one world: savo synth's own drives, recorded the same way
    bench_script("learn").render_training_drives(single, [4], 2, 3, (64, 32), 1)
    assert json.loads((single / "worlds.json").read_text()) == [4]
    assert filecmp.cmp(alone / "poses" / "01.txt", single / "poses" / "01.txt", shallow=False)
    other = tmp_path / "world3"
    synthesize(out=other, layout="odometry", drives=1, frames=3, size=(64, 32), seed=3, progress=False)
    assert filecmp.cmp(other / "poses" / "00.txt", synth / "poses" / "00.txt", shallow=False)
    assert not filecmp.cmp(alone / "poses" / "00.txt", synth / "poses" / "00.txt", shallow=False)


def test_one_drive_a_world_renders_the_worlds_in_parallel_to_the_same_bytes(tmp_path, bench_script):
    bench_script("learn").render_training_drives(tmp_path / "par", [3, 4], 1, 3, (64, 32), 2)  # a process a world
    assert json.loads((tmp_path / "par" / "worlds.json").read_text()) == [3, 4]
    for seed, name in ((3, "00"), (4, "01")):  # each sequence is savo synth's first drive of its world
        alone = tmp_path / f"world{seed}"
        synthesize(out=alone, layout="odometry", drives=1, frames=3, size=(64, 32), seed=seed, progress=False)
        assert filecmp.cmp(alone / "poses" / "00.txt", tmp_path / "par" / "poses" / f"{name}.txt", shallow=False)
        assert filecmp.cmp(alone / "sequences" / "00" / "image_2" / "000002.png",
                           tmp_path / "par" / "sequences" / name / "image_2" / "000002.png", shallow=False)


def test_training_worlds_default_to_one_drive_a_world_and_must_divide_the_drives(bench_script):
    training_worlds = bench_script("learn").training_worlds
    assert training_worlds(0, 20) == (list(range(20)), 1)
    assert training_worlds(5, 20, 4) == ([5, 6, 7, 8], 5)
    assert training_worlds(0, 20, 1) == ([0], 20)
    assert training_worlds(0, 1998) == (list(range(999)), 2)  # beyond 999 drives the default is 999 worlds
    for drives, worlds in ((20, 3), (20, 0), (20, 40), (2000, 1000), (2000, None)):
        with pytest.raises(ValueError, match="--train-worlds must divide"):
            training_worlds(0, drives, worlds)


def test_final_schedule_with_a_budget_in_minutes_is_refused_before_any_work(bench_script, monkeypatch, tmp_path,
                                                                            capsys):
    learn = bench_script("learn")
    monkeypatch.setattr("sys.argv", ["learn.py", "--out", str(tmp_path / "out"), "--minutes", "1",
                                     "--set", "lr_schedule=final"])
    with pytest.raises(SystemExit) as exit_:
        learn.main()
    assert exit_.value.code == 2
    assert "lr_schedule=final needs --steps" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
