"""Selection and splits on a raw tree: test drives out of training, validation by drive, patterns, scenes."""

import h5py
import pytest

from savo.errors import ConfigError, DataError
from savo.prep import PrepConfig, prep
from savo.prep.config import parse_seqs, read_scene_list

from prep_helpers import make_raw_tree, positions

# none of these is a scene of the Eigen depth test split (tests/prep/test_prep_heldout.py has those)
DRIVES = ["2011_09_26_drive_0001", "2011_09_26_drive_0003", "2011_09_26_drive_0005", "2011_09_26_drive_0011",
          "2011_09_30_drive_0020", "2011_09_30_drive_0033"]


@pytest.fixture
def raw_root(tmp_path, cam_to_cam):
    return make_raw_tree(tmp_path / "raw", cam_to_cam, {d: positions([4] * 9) for d in DRIVES})


def _splits(out):
    seen = {}
    for path in sorted((out / "shards").rglob("*.h5")):
        with h5py.File(path, "r") as fh:
            seen.setdefault(fh.attrs["sequence"].removesuffix("_sync"), set()).add(
                (path.parent.name, fh.attrs["camera"]))
    return seen


def test_validation_by_drive_and_test_drives_left_out(raw_root, tmp_path):
    cfg = dict(data_root=raw_root, layout="raw", size=(64, 20), val_fraction=0.4, workers=2, min_flow=0.5)
    s = prep(PrepConfig(out=tmp_path / "a", seed=1, **cfg), progress=False)
    seen = _splits(tmp_path / "a")
    assert "2011_09_30_drive_0033" not in seen                     # odometry 09: never trained on
    assert s.excluded["test drive (odometry 09/10)"] == ["2011_09_30_drive_0033"]
    assert len(seen) == 5
    for drive, where in seen.items():                              # both cameras, one side
        assert {cam for _, cam in where} == {"image_02", "image_03"}
        assert len({split for split, _ in where}) == 1
    val = {d for d, w in seen.items() if ("val", "image_02") in w}
    assert len(val) == 2                                           # round(0.4 * 5)
    s2 = prep(PrepConfig(out=tmp_path / "b", seed=1, **cfg), progress=False)
    assert _splits(tmp_path / "b") == seen                         # seeded: the same draw
    assert s2.drives == {"train": 3, "val": 2}


def test_drive_patterns_and_scene_file(raw_root, tmp_path):
    scenes = tmp_path / "eigen.txt"
    scenes.write_text("# Eigen-style lines\n2011_09_26/2011_09_26_drive_0003_sync 0000000069 l\n"
                      "2011_09_26/2011_09_26_drive_0003_sync 0000000070 r\n\n")
    assert read_scene_list(scenes) == ("2011_09_26_drive_0003",)
    s = prep(PrepConfig(data_root=raw_root, layout="raw", out=tmp_path / "o", size=(64, 20), val_fraction=0,
                        drive_patterns=("2011_09_26_*",), exclude_scenes=read_scene_list(scenes), workers=1,
                        min_flow=0.5), progress=False)
    assert set(_splits(tmp_path / "o")) == {"2011_09_26_drive_0001", "2011_09_26_drive_0005",
                                            "2011_09_26_drive_0011"}
    assert s.excluded["in --exclude-scenes"] == ["2011_09_26_drive_0003"]


def test_missing_calibration_names_the_file(raw_root, tmp_path):
    (raw_root / "2011_09_30" / "calib_cam_to_cam.txt").unlink()
    with pytest.raises(DataError, match="2011_09_30.*calib_cam_to_cam.txt"):
        prep(PrepConfig(data_root=raw_root, layout="raw", out=tmp_path / "o", size=(64, 20)), progress=False)


def test_parse_seqs():
    assert parse_seqs("00-03") == ("00", "01", "02", "03")
    assert parse_seqs("09,10") == ("09", "10")
    assert parse_seqs("s1, s2,00-01") == ("s1", "s2", "00", "01")
    assert parse_seqs(None) is None
    with pytest.raises(ConfigError):
        parse_seqs("08-00")


def test_seqs_select_and_unknown_names_fail(odometry_snippet, tmp_path):
    s = prep(PrepConfig(data_root=odometry_snippet, layout="odometry", out=tmp_path / "o", split="test",
                        seqs=("s2",), size=(64, 20), workers=1), progress=False)
    assert s.streams == 1 and s.counts["frames"] == 21
    with pytest.raises(ConfigError, match="s7"):
        prep(PrepConfig(data_root=odometry_snippet, layout="odometry", out=tmp_path / "p", seqs=("s7",)),
             progress=False)
