"""bench/learn.py's training drives from several worlds: each sequence is the drive of its world, renamed."""

from __future__ import annotations

import filecmp
import json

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
    learn = bench_script("learn")
    learn.render_training_drives(tmp_path / "par", [3, 4], 1, 3, (64, 32), 2)  # two processes, one world each
    learn.render_training_drives(tmp_path / "seq", [3, 4], 1, 3, (64, 32), 1)
    assert json.loads((tmp_path / "par" / "worlds.json").read_text()) == [3, 4]
    for name in ("00", "01"):
        assert filecmp.cmp(tmp_path / "seq" / "poses" / f"{name}.txt", tmp_path / "par" / "poses" / f"{name}.txt",
                           shallow=False)
        assert filecmp.cmp(tmp_path / "seq" / "sequences" / name / "image_2" / "000002.png",
                           tmp_path / "par" / "sequences" / name / "image_2" / "000002.png", shallow=False)
    assert not filecmp.cmp(tmp_path / "par" / "poses" / "00.txt", tmp_path / "par" / "poses" / "01.txt", shallow=False)
