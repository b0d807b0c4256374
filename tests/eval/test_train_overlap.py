"""savo eval refuses to score frames of drives the checkpoint was trained on (the run's prep manifest says which),
in one sentence naming them; --allow-train-overlap scores them and the results JSON records it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from savo.eval.overlap import TrainOverlapError, check_overlap
from savo.prep.manifest import FORMAT_VERSION

pytest.importorskip("torch")
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _fake_run(tmp_path, shards, data=None):
    """A run folder whose config.json names a shard set listing ``shards`` = [(sequence, split), ...]."""
    cache = tmp_path / "cache" / "kitti"
    cache.mkdir(parents=True)
    entries = [{"path": f"shards/{split}/{seq}.h5", "split": split, "sequence": seq} for seq, split in shards]
    (cache / "manifest.json").write_text(json.dumps({"format": FORMAT_VERSION, "shards": entries}))
    run = tmp_path / "runs" / "r"
    (run / "checkpoints").mkdir(parents=True)
    config = {"data": str(cache) if data is None else data, "train_split": "train", "val_split": "val"}
    (run / "config.json").write_text(json.dumps({"config": config}))
    return run / "checkpoints" / "best.pt", cache / "manifest.json"


def test_odometry_sequences_are_matched_to_the_raw_drives_they_were_cut_from(tmp_path):
    ckpt, manifest = _fake_run(tmp_path, [("2011_09_30_drive_0033_sync", "train"), ("2011_09_26_drive_0001_sync", "val"),
                                          ("2011_09_30_drive_0034_sync", "test")])
    with pytest.raises(TrainOverlapError) as info:
        check_overlap(ckpt, ["09"], False, "sequence 09")
    message = str(info.value)
    assert message.startswith(f"{ckpt} was trained or validated on 09 (2011_09_30_drive_0033), which sequence 09 "
                              f"scores ({manifest} lists it)")
    assert "--allow-train-overlap" in message and "\n" not in message
    allowed = check_overlap(ckpt, ["09"], True, "sequence 09")
    assert allowed.record() == {"manifest": str(manifest), "drives": ["09 (2011_09_30_drive_0033)"], "allowed": True}
    assert "--allow-train-overlap" in allowed.note()
    # a validation drive counts (it chose best.pt); the shard set's test split does not
    with pytest.raises(TrainOverlapError, match="2011_09_26_drive_0001"):
        check_overlap(ckpt, ["2011_09_26/2011_09_26_drive_0001_sync"], False, "the split file")
    assert check_overlap(ckpt, ["10", "2011_09_26/2011_09_26_drive_0002_sync"], False, "x").record()["drives"] == []


def test_a_relative_data_path_is_found_beside_runs_and_a_missing_one_is_said(tmp_path, monkeypatch):
    ckpt, manifest = _fake_run(tmp_path, [("00", "train")], data=str(Path("cache") / "kitti"))
    monkeypatch.chdir(tmp_path / "runs")  # not where it was trained: cache/kitti is found beside runs/
    with pytest.raises(TrainOverlapError, match=r"trained or validated on 2011_10_03_drive_0027 \(00\), which"):
        check_overlap(ckpt, ["2011_10_03/2011_10_03_drive_0027_sync"], False, "the split file")
    manifest.unlink()
    check = check_overlap(ckpt, ["00"], False, "sequence 00")
    assert check.record() == {"manifest": None, "drives": None, "allowed": False}
    assert "not checked" in check.note()




@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """A synthetic raw tree with drives 2011_09_26_drive_0001 and _0002 (an Eigen test scene's name), prepped by
    default (0002 left out) and with --include-test-drives, and a tiny run trained on each."""
    from savo.prep import PrepConfig, prep
    from savo.synth import synthesize
    from savo.train.config import build_config
    from savo.train.trainer import train

    base = tmp_path_factory.mktemp("overlap")
    root = base / "raw"
    synthesize(root, layout="raw", drives=2, frames=6, size=(128, 40), seed=4, progress=False)
    runs = {}
    for name, include in (("default", False), ("all", True)):
        prep(PrepConfig(data_root=root, layout="raw", out=base / name, size=(64, 32), min_flow=0.0, window=3,
                        val_fraction=0.0, workers=1, include_test_drives=include), progress=False)
        config = build_config(cli=dict(data=base / name, out=base / "runs" / name, ablation="sfmlearner", steps=1,
                                       batch_size=1, seq_len=3, width_mult=0.25, device="cpu", threads=1,
                                       tensorboard="off"))
        runs[name] = train(config, progress=False).last_checkpoint
    split = base / "split.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0002_sync 1 l\n2011_09_26/2011_09_26_drive_0002_sync 4 l\n")
    return {"root": root, "split": split, **runs}


def test_an_eigen_scene_trained_on_is_refused_and_one_left_out_is_scored(two_runs, tmp_path, savo):
    common = ["eval", "--depth", "--data-root", two_runs["root"], "--split-file", two_runs["split"], "--device", "cpu",
              "--threads", "1"]
    code, out, err = savo(*common + ["--checkpoint", two_runs["all"], "--out", tmp_path / "refused"])
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"savo: error: {two_runs['all']} was trained or validated on 2011_09_26_drive_0002")
    assert "--allow-train-overlap" in err and not (tmp_path / "refused").exists()

    code, out, err = savo(*common + ["--checkpoint", two_runs["all"], "--out", tmp_path / "allowed",
                                "--allow-train-overlap"])
    assert code == 0, err
    overlap = json.loads((tmp_path / "allowed" / "depth.json").read_text())["train_overlap"]
    assert overlap["drives"] == ["2011_09_26_drive_0002"] and overlap["allowed"] is True
    assert "--allow-train-overlap" in out

    code, out, err = savo(*common + ["--checkpoint", two_runs["default"], "--out", tmp_path / "clean"])
    assert code == 0, err  # the default prep left the scene out: nothing to refuse
    overlap = json.loads((tmp_path / "clean" / "depth.json").read_text())["train_overlap"]
    assert overlap["drives"] == [] and overlap["allowed"] is False and overlap["manifest"].endswith("manifest.json")


def test_pose_and_dense_depth_evaluation_refuse_a_trained_drive_too(two_runs, tmp_path, savo):
    for extra in ([], ["--depth"]):
        code, out, err = savo("eval", *extra, "--data-root", two_runs["root"], "--seq", "2011_09_26_drive_0002",
                              "--checkpoint", two_runs["all"], "--device", "cpu", "--threads", "1", "--out", tmp_path)
        assert code == 2 and "trained or validated on 2011_09_26_drive_0002, which sequence" in err
    code, out, err = savo("eval", "--data-root", two_runs["root"], "--seq", "2011_09_26_drive_0002", "--checkpoint",
                          two_runs["default"], "--device", "cpu", "--threads", "1", "--out", tmp_path,
                          "--segment-lengths", "1,2")
    assert code == 0, err
    result = json.loads((tmp_path / "2011_09_26_drive_0002_sync.json").read_text())
    assert result["train_overlap"]["drives"] == []
