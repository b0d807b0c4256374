"""`savo ablate`: two presets, two steps each, on a tiny synthetic world; table formatting by hand."""

from __future__ import annotations

import csv
import json

import pytest

from savo.errors import ConfigError, DataError

pytest.importorskip("torch")


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Two synthetic odometry sequences (00 trains, 01 tests) and their shards."""
    from savo.prep.config import PrepConfig
    from savo.prep.pipeline import prep
    from savo.synth import synthesize

    base = tmp_path_factory.mktemp("ablate")
    synthesize(base / "odo", layout="odometry", drives=2, frames=8, size=(128, 40), seed=5, progress=False)
    prep(PrepConfig(data_root=base / "odo", layout="odometry", out=base / "cache", size=(64, 32), min_flow=0.0,
                    window=3, val_fraction=0.0, workers=1, seqs=("00",)), progress=False)
    return base


@pytest.fixture(scope="module")
def ablated(world):
    """Run `savo ablate` through the CLI entry point once; (out folder, printed text)."""
    import torch

    from savo.cli import main

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    out = world / "ab"
    try:
        main(["ablate", "--data", str(world / "cache"), "--out", str(out), "--steps", "2", "--test-root",
              str(world / "odo"), "--seqs", "01", "--presets", "sfmlearner,flow-lstm", "--batch-size", "1",
              "--seq-len", "3", "--width-mult", "0.25", "--device", "cpu", "--segment-lengths", "1,2"])
    finally:
        torch.set_num_threads(before)
    return out


def test_ablate_writes_both_tables(ablated, capsys):
    md = (ablated / "tables.md").read_text()
    for heading in ("## Depth", "## Pose", "Abs Diff", "Abs Rel", "Sq Rel", "δ<1.25", "δ<1.25²", "δ<1.25³",
                    "5-frame ATE 01", "ATE (m) 01", "t_err (%) 01", "r_err (°/100 m) 01"):
        assert heading in md
    for row in ("| sfmlearner |", "| flow-lstm |", "| ORB monocular VO (baseline) |",
                "| published: SfMLearner paper [KITTI]", "| seed report Table I: SfmLearner [KITTI]",
                "| seed report Table II: B + flow + LSTM + PatchGAN + TC"):
        assert row in md
    with open(ablated / "tables.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    by_table = {}
    for r in rows:
        by_table.setdefault(r["table"], []).append(r)
    assert [r["method"] for r in by_table["depth"][:2]] == ["sfmlearner", "flow-lstm"]
    assert {r["kind"] for r in by_table["depth"][2:]} == {"published", "seed report"}
    assert len(by_table["depth"]) == 2 + 4 + 7
    assert [r["method"] for r in by_table["pose"]] == ["sfmlearner", "flow-lstm", "ORB monocular VO (baseline)"]
    assert len(by_table["pose_reference"]) == 4 + 7  # test sequence 01 is not KITTI 09/10

    # the numbers are those of the per-preset evaluation files
    for preset in ("sfmlearner", "flow-lstm"):
        pose = json.loads((ablated / preset / "eval" / "01.json").read_text())
        depth = json.loads((ablated / preset / "eval" / "depth.json").read_text())
        row = next(r for r in by_table["pose"] if r["method"] == preset)
        assert float(row["ate_01"]) == pytest.approx(pose["ate"])
        assert float(row["snippet_ate_01"]) == pytest.approx(pose["snippet_ate_mean"])
        assert float(row["snippet_ate_01_std"]) == pytest.approx(pose["snippet_ate_std"])
        drow = next(r for r in by_table["depth"] if r["method"] == preset)
        assert float(drow["abs_rel"]) == pytest.approx(depth["abs_rel"])
        assert depth["images"] == 8
        assert (ablated / preset / "checkpoints" / "last.pt").is_file()
    orb = json.loads((ablated / "orb" / "01.json").read_text())
    assert float(by_table["pose"][2]["ate_01"]) == pytest.approx(orb["ate"])

    # the best ATE (lowest of the three measured rows) is the bold one
    ates = {r["method"]: float(r["ate_01"]) for r in by_table["pose"]}
    best = min(ates, key=ates.get)
    pose_md = md.split("## Pose")[1]
    line = next(l for l in pose_md.splitlines() if l.startswith(f"| {best} |"))
    assert line.split("|")[3].strip().startswith("**")


def test_markdown_best_marks_by_hand():
    from savo.tables import Row, markdown_table

    rows = [Row("a", "savo", {"abs_rel": 0.3, "a1": 0.5}), Row("b", "savo", {"abs_rel": 0.2, "a1": 0.4}),
            Row("orb", "baseline", {"abs_rel": float("nan"), "a1": 0.45}),
            Row("published: x", "published", {"abs_rel": 0.1, "a1": 0.9})]
    lines = markdown_table([("abs_rel", "Abs Rel"), ("a1", "δ<1.25")], rows, mark_best=True).splitlines()
    cells = {l.split("|")[1].strip(): [c.strip() for c in l.split("|")[2:4]] for l in lines[2:]}
    assert cells["a"] == ["0.3000", "**0.5000**"]        # δ: higher is better
    assert cells["b"] == ["**0.2000**", "0.4000"]        # errors: lower is better
    assert cells["orb"] == ["", "0.4500"]                # NaN: blank
    assert cells["published: x"] == ["0.1000", "0.9000"]  # reference rows are never marked


def test_unknown_preset_and_missing_sequence_fail_before_training(world, tmp_path):
    from savo.ablate import run_ablate_command

    with pytest.raises(ConfigError, match="unknown ablation preset 'nope'"):
        run_ablate_command(data=world / "cache", out=tmp_path / "x", test_root=world / "odo", seqs="01",
                           presets="sfmlearner,nope")
    with pytest.raises(DataError, match="sequence '07' is missing"):
        run_ablate_command(data=world / "cache", out=tmp_path / "y", test_root=world / "odo", seqs="07",
                           presets="sfmlearner")
    assert not (tmp_path / "y").exists()
    with pytest.raises(ConfigError, match="--test-root"):
        run_ablate_command(data=world / "cache", out=tmp_path / "z")
