"""Test drives out of training by default: the Eigen depth test split's scenes (a synthetic drive named after
one) and odometry 09/10; the manifest records what was left out and why."""

import json
import re

from savo.prep import PrepConfig, prep
from savo.prep.config import TEST_DRIVES_RAW
from savo.prep.heldout import EIGEN_REASON, EIGEN_SCENES_FILE, drive_key, eigen_test_scenes
from savo.synth import synthesize


def test_the_eigen_scene_list_ships_with_the_package_and_names_28_drives():
    scenes = eigen_test_scenes()
    assert EIGEN_SCENES_FILE.is_file() and "monodepth2" in EIGEN_SCENES_FILE.read_text()  # its source named
    assert len(scenes) == len(set(scenes)) == 28
    assert all(re.fullmatch(r"2011_(09_26|09_28|09_29|09_30|10_03)_drive_\d{4}", s) for s in scenes)
    # the split's first frames are of 2011_09_26_drive_0002 (scored), never of 0060 (trained on)
    assert "2011_09_26_drive_0002" in scenes and "2011_09_26_drive_0060" not in scenes
    assert sum(s.startswith("2011_09_26") for s in scenes) == 21


def test_drive_keys_put_raw_drives_and_odometry_sequences_in_one_namespace():
    assert drive_key("2011_09_26/2011_09_26_drive_0002_sync") == "2011_09_26_drive_0002"
    assert drive_key("2011_09_26_drive_0002_sync/") == drive_key("2011_09_26_drive_0002") == "2011_09_26_drive_0002"
    assert (drive_key("09"), drive_key("10")) == TEST_DRIVES_RAW  # the drives prep leaves out as odometry 09/10
    assert drive_key("s1") == "s1"


def _drives(out):
    manifest = json.loads((out / "manifest.json").read_text())
    return manifest, {s["sequence"].removesuffix("_sync") for s in manifest["shards"]}


def test_a_drive_named_after_an_eigen_test_scene_is_left_out_unless_asked(tmp_path):
    root = tmp_path / "raw"  # drives 2011_09_26_drive_0001 and _0002; the second is an Eigen test scene's name
    synthesize(out=root, layout="raw", drives=2, frames=6, size=(64, 32), seed=2, progress=False)
    common = dict(data_root=root, layout="raw", size=(32, 16), min_flow=0.0, window=3, val_fraction=0.0, workers=1)
    summary = prep(PrepConfig(out=tmp_path / "default", **common), progress=False)
    manifest, drives = _drives(tmp_path / "default")
    assert drives == {"2011_09_26_drive_0001"}
    assert summary.excluded == {EIGEN_REASON: ["2011_09_26_drive_0002"]}
    assert manifest["excluded"] == {EIGEN_REASON: ["2011_09_26_drive_0002"]}  # what was left out, and why
    assert f"left out ({EIGEN_REASON}): 2011_09_26_drive_0002" in str(summary)

    summary = prep(PrepConfig(out=tmp_path / "all", include_test_drives=True, **common), progress=False)
    manifest, drives = _drives(tmp_path / "all")
    assert drives == {"2011_09_26_drive_0001", "2011_09_26_drive_0002"}
    assert summary.excluded == {} and manifest["excluded"] == {}

    test = prep(PrepConfig(out=tmp_path / "test", split="test", **common), progress=False)  # a test split keeps them
    assert _drives(tmp_path / "test")[1] == {"2011_09_26_drive_0001", "2011_09_26_drive_0002"} and not test.excluded
