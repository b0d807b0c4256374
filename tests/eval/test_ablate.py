"""`savo ablate`: two presets × two seeds × both budgets on a tiny synthetic world, checked against the
per-run evaluation files by hand; the bolding rule and the claims' verdicts on hand-made numbers."""

from __future__ import annotations

import csv
import json
import os
import shutil

import pytest

from savo.errors import ConfigError, DataError

pytest.importorskip("torch")

PRESETS = ("sfmlearner", "flow-lstm")
SEEDS = (0, 1)
STEPS = 3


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


def _ablate(world, out, *extra):
    """`savo ablate` through the CLI entry point on the tiny world, one thread per training."""
    from savo.cli import main

    main(["ablate", "--data", str(world / "cache"), "--out", str(out), "--test-root", str(world / "odo"),
          "--seqs", "01", "--batch-size", "1", "--seq-len", "3", "--width-mult", "0.25", "--device", "cpu",
          "--segment-lengths", "1,2", "--threads", "1", *extra])


@pytest.fixture(scope="module")
def ablated(world):
    """Both budgets: 3 steps, and 0.0001 minutes (6 ms: the clock always stops phase A after its first step)."""
    import torch

    before = torch.get_num_threads()
    out = world / "ab"
    try:
        _ablate(world, out, "--steps", str(STEPS), "--minutes", "0.0001", "--seeds", "0,1", "--presets",
                ",".join(PRESETS))
    finally:
        torch.set_num_threads(before)
    return out


def _csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    tables = {}
    for r in rows:
        tables.setdefault(r["table"], []).append(r)
    return tables


def _by_hand(values):
    return sum(values) / len(values), (max(values) - min(values)) / 2


def _markdown_row(md, section, table, label):
    """The row ``label`` of the ``table`` ("### Depth" or "### Pose") under the heading ``section``."""
    part = md.split(section)[1].split(table)[1]
    return next(line for line in part.splitlines() if line.startswith(f"| {label} |"))


def test_tables_are_mean_and_spread_of_the_runs(ablated):
    from savo.util.tables import format_number
    from savo.train.checkpoint import checkpoint_step

    md = (ablated / "tables.md").read_text()
    tables = _csv(ablated / "tables.csv")
    assert md.startswith("# savo ablate: 2 presets × 2 seeds (0, 1), 0.0001 minutes and 3 steps; "
                         "1 job at once, 1 thread each")
    assert "spread = half the range of the seeds' values" in md
    for budget, section in (("minutes", "## At 0.0001 minutes"), ("steps", "## At 3 steps")):
        for preset in PRESETS:
            pose = [json.loads((ablated / preset / f"seed{s}" / f"eval_{budget}" / "01.json").read_text())
                    for s in SEEDS]
            depth = [json.loads((ablated / preset / f"seed{s}" / f"eval_{budget}" / "depth.json").read_text())
                     for s in SEEDS]
            expected = {"snippet_ate_01": [p["snippet_ate_mean"] for p in pose], "ate_01": [p["ate"] for p in pose],
                        "abs_rel": [d["abs_rel"] for d in depth], "a1": [d["a1"] for d in depth]}
            for key, values in expected.items():
                mean, spread = _by_hand(values)
                table = f"depth_{budget}" if key in ("abs_rel", "a1") else f"pose_{budget}"
                row = next(r for r in tables[table] if r["method"] == preset)
                assert float(row[key]) == pytest.approx(mean, rel=1e-12)
                assert float(row[f"{key}_spread"]) == pytest.approx(spread, rel=1e-12, abs=1e-15)
                cells = _markdown_row(md, section, "### Depth" if key in ("abs_rel", "a1") else "### Pose", preset)
                assert f"{format_number(mean)} ± {format_number(spread)}" in cells
            # the snapshots: exactly N steps, and the step the clock stopped at, as the table says
            steps = [checkpoint_step(ablated / preset / f"seed{s}" / "checkpoints" / "at_steps.pt") for s in SEEDS]
            assert steps == [STEPS, STEPS]
            at_minutes = [checkpoint_step(ablated / preset / f"seed{s}" / "checkpoints" / "at_minutes.pt")
                          for s in SEEDS]
            assert at_minutes == [1, 1]
        assert f"Steps reached in 0.0001 minutes:\n\n- {PRESETS[0]}: seed 0: 1, seed 1: 1\n" in md
    data = json.loads((ablated / "ablation.json").read_text())
    assert len(data["runs"]) == len(PRESETS) * len(SEEDS) * 2
    for run in data["runs"]:
        record = json.loads((ablated / run["preset"] / f"seed{run['seed']}" / "ablate_run.json").read_text())
        assert record["snapshots"][run["budget"]]["seconds"] == run["seconds"]
        if run["budget"] == "minutes":
            assert run["seconds"] >= 0.0001 * 60 and run["steps"] == 1
    seconds = {(r["preset"], r["seed"]): r["seconds"] for r in data["runs"] if r["budget"] == "steps"}
    assert (f"- flow-lstm: seed 0: {seconds[('flow-lstm', 0)]:.1f} s, seed 1: {seconds[('flow-lstm', 1)]:.1f} s"
            in md.split("Seconds taken for 3 steps:")[1])
    assert data["command"].startswith(f"savo ablate --data {ablated.parent / 'cache'} --out {ablated} ")
    assert "--seeds 0,1" in data["command"] and "--minutes 0.0001 --steps 3" in data["command"]
    assert data["summary"]["steps"]["flow-lstm"]["abs_rel"]["mean"] == pytest.approx(
        float(next(r for r in tables["depth_steps"] if r["method"] == "flow-lstm")["abs_rel"]))


def test_reference_rows_and_claims_in_the_tables(ablated):
    md = (ablated / "tables.md").read_text()
    tables = _csv(ablated / "tables.csv")
    assert "seed report" not in md
    assert "| Sequential Adversarial Learning report, Table I: SfmLearner [KITTI] |" in md
    assert "| Sequential Adversarial Learning report, Table II: B + flow + LSTM + PatchGAN + TC" in md
    depth = tables["depth_steps"]
    assert [r["method"] for r in depth[:2]] == list(PRESETS)
    assert {r["kind"] for r in depth[2:]} == {"published", "report"} and len(depth) == 2 + 4 + 7
    assert [r["method"] for r in tables["pose_steps"]] == [*PRESETS, "ORB monocular VO (baseline)"]
    assert len(tables["pose_reference"]) == 4 + 7  # test sequence 01 is not KITTI 09/10
    orb = json.loads((ablated / "orb" / "01.json").read_text())
    assert float(tables["pose_steps"][2]["ate_01"]) == pytest.approx(orb["ate"])
    assert tables["pose_steps"][2]["ate_01_spread"] == ""

    # claim (a) from the table's own figures, by the rule: holds when the gap exceeds both spreads
    data = json.loads((ablated / "ablation.json").read_text())
    stats = {r["method"]: (float(r["abs_rel"]), float(r["abs_rel_spread"])) for r in depth[:2]}
    (m_sfm, s_sfm), (m_fl, s_fl) = stats["sfmlearner"], stats["flow-lstm"]
    gap = m_sfm - m_fl
    expected = "holds" if gap > s_sfm + s_fl else "does not hold" if gap < -(s_sfm + s_fl) else "within noise"
    claim_a = next(c for c in data["claims"]["steps"] if c["claim"] == "a")
    assert claim_a["verdict"] == expected
    assert claim_a["difference"] == pytest.approx(gap) and claim_a["difference_spread"] == pytest.approx(s_sfm + s_fl)
    assert {c["verdict"] for c in data["claims"]["steps"] if c["claim"] not in "ab"} == {"not run"}
    section = md.split("### The report's claims at 3 steps")[1]
    line = next(l for l in section.splitlines() if l.startswith("| (a)"))
    assert line.endswith(f"| {expected} |") and "flow-lstm vs sfmlearner" in line


def test_the_plot_is_a_png(ablated):
    import cv2

    data = (ablated / "ablation.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    image = cv2.imread(str(ablated / "ablation.png"))
    assert image is not None and image.shape[0] > 300 and image.shape[1] > 600  # two rows of three panels


def test_a_rerun_reuses_complete_runs_and_resumes_a_partial_one(world, ablated, tmp_path):
    """Rerun: nothing trains again; then a run cut after phase A resumes to the same 3-step model."""
    import torch

    from savo.train.checkpoint import checkpoint_step

    copy = tmp_path / "ab"
    shutil.copytree(ablated, copy, copy_function=os.link)  # hard links: savo replaces files, never rewrites them
    snapshots = sorted(copy.glob("*/seed*/checkpoints/at_*.pt"))
    times = {p: p.stat().st_mtime_ns for p in snapshots}
    before = torch.get_num_threads()
    run = copy / "flow-lstm" / "seed1"
    try:
        _ablate(world, copy, "--steps", str(STEPS), "--minutes", "0.0001", "--seeds", "0,1", "--presets",
                ",".join(PRESETS))
        assert {p: p.stat().st_mtime_ns for p in snapshots} == times
        assert (copy / "tables.md").read_text() == (ablated / "tables.md").read_text().replace(str(ablated),
                                                                                               str(copy))
        # cut flow-lstm seed 1 after phase A: its record knows only the clock's snapshot, last.pt is that one
        record = json.loads((run / "ablate_run.json").read_text())
        del record["snapshots"]["steps"]
        for name in ("ablate_run.json", "checkpoints/last.pt", "checkpoints/at_steps.pt"):
            (run / name).unlink()  # not written through: the fixture's files share these inodes
        (run / "ablate_run.json").write_text(json.dumps(record))
        shutil.copyfile(run / "checkpoints" / "at_minutes.pt", run / "checkpoints" / "last.pt")
        _ablate(world, copy, "--steps", str(STEPS), "--minutes", "0.0001", "--seeds", "0,1", "--presets",
                ",".join(PRESETS))
    finally:
        torch.set_num_threads(before)
    assert checkpoint_step(run / "checkpoints" / "at_steps.pt") == STEPS
    again = json.loads((run / "eval_steps" / "01.json").read_text())
    first = json.loads((ablated / "flow-lstm" / "seed1" / "eval_steps" / "01.json").read_text())
    assert again["snippet_ate_mean"] == pytest.approx(first["snippet_ate_mean"], rel=1e-6)
    assert again["ate"] == pytest.approx(first["ate"], rel=1e-6)


def test_steps_first_then_the_clock(world, tmp_path):
    """1 step, then 3 s: phase A ends at the step budget, phase B resumes for the seconds left."""
    import torch

    from savo.train.checkpoint import checkpoint_step

    before = torch.get_num_threads()
    out = tmp_path / "ab"
    try:
        _ablate(world, out, "--steps", "1", "--minutes", "0.05", "--presets", "sfmlearner", "--no-orb")
    finally:
        torch.set_num_threads(before)
    run = out / "sfmlearner" / "seed0"
    snapshots = json.loads((run / "ablate_run.json").read_text())["snapshots"]
    assert checkpoint_step(run / "checkpoints" / "at_steps.pt") == snapshots["steps"]["step"] == 1
    assert checkpoint_step(run / "checkpoints" / "at_minutes.pt") == snapshots["minutes"]["step"]
    assert snapshots["minutes"]["seconds"] >= 3.0
    if snapshots["steps"]["seconds"] < 3.0:  # the step came first (not on a machine so busy it took 3 s)
        assert snapshots["minutes"]["step"] > 1
    md = (out / "tables.md").read_text()
    assert f"Steps reached in 0.05 minutes:\n\n- sfmlearner: seed 0: {snapshots['minutes']['step']}\n" in md
    assert "±" not in _markdown_row(md, "## At 1 steps", "### Pose", "sfmlearner")  # one seed: no spread
    claims = json.loads((out / "ablation.json").read_text())["claims"]
    assert {c["verdict"] for b in ("minutes", "steps") for c in claims[b]} == {"not run"}  # one preset


def test_a_larger_minutes_budget_trains_on_from_the_earlier_snapshot(world, tmp_path, capsys):
    """--minutes 0.02 (1.2 s), then 0.05 (3 s) on the same folder: the step snapshot is kept, the clock's
    snapshot trains on from the earlier one for the seconds left; a smaller budget is refused."""
    import torch

    from savo.train.checkpoint import checkpoint_step

    before = torch.get_num_threads()
    out, args = tmp_path / "ab", ("--steps", "1", "--presets", "sfmlearner", "--no-orb")
    run = out / "sfmlearner" / "seed0"
    try:
        _ablate(world, out, "--minutes", "0.02", *args)
        first = json.loads((run / "ablate_run.json").read_text())["snapshots"]
        steps_mtime = (run / "checkpoints" / "at_steps.pt").stat().st_mtime_ns
        _ablate(world, out, "--minutes", "0.05", *args)
        with pytest.raises(SystemExit) as refused:
            _ablate(world, out, "--minutes", "0.03", *args)
    finally:
        torch.set_num_threads(before)
    record = json.loads((run / "ablate_run.json").read_text())
    later = record["snapshots"]
    assert record["key"]["minutes"] == 0.05 and set(later) == {"steps", "minutes"}
    assert later["steps"] == first["steps"] and (run / "checkpoints" / "at_steps.pt").stat().st_mtime_ns == steps_mtime
    assert later["minutes"]["seconds"] >= 3.0 and later["minutes"]["seconds"] >= first["minutes"]["seconds"]
    assert checkpoint_step(run / "checkpoints" / "at_minutes.pt") == later["minutes"]["step"]
    assert later["minutes"]["step"] > first["minutes"]["step"]
    assert "Steps reached in 0.05 minutes" in (out / "tables.md").read_text()
    assert refused.value.code == 2 and "was trained with minutes = 0.05, not 0.03" in capsys.readouterr().err


def test_two_jobs_give_the_step_tables_of_one(world, ablated):
    """`--jobs 2 --threads 1` (spawned processes) against the fixture's `--jobs 1 --threads 1`: same seeds, same
    thread count, so the same arithmetic; exact equality is asked for."""
    out = world / "ab_jobs"
    _ablate(world, out, "--steps", str(STEPS), "--seeds", "0,1", "--presets", ",".join(PRESETS), "--jobs", "2",
            "--no-orb")
    assert "1 thread each" in (out / "tables.md").read_text() and "2 jobs at once" in (out / "tables.md").read_text()
    one, two = _csv(ablated / "tables.csv"), _csv(out / "tables.csv")
    for table in ("depth_steps", "pose_steps"):
        rows_one = [r for r in one[table] if r["kind"] == "savo"]
        rows_two = [r for r in two[table] if r["kind"] == "savo"]
        assert rows_two == rows_one


def test_bold_only_where_the_intervals_are_disjoint():
    from savo.util.tables import Row, markdown_table

    rows = [Row("a", "savo", {"abs_rel": 0.20, "a1": 0.50}, spread={"abs_rel": 0.01, "a1": 0.05}),
            Row("b", "savo", {"abs_rel": 0.25, "a1": 0.52}, spread={"abs_rel": 0.02, "a1": 0.01}),
            Row("orb", "baseline", {"abs_rel": 0.30, "a1": 0.40}),
            Row("published: x", "published", {"abs_rel": 0.10, "a1": 0.90})]
    lines = markdown_table([("abs_rel", "Abs Rel"), ("a1", "δ<1.25")], rows, mark_best=True).splitlines()
    cells = {l.split("|")[1].strip(): [c.strip() for c in l.split("|")[2:4]] for l in lines[2:]}
    # Abs Rel: a's [0.19, 0.21] is clear of b's [0.23, 0.27] and of orb's point 0.30: bold
    assert cells["a"][0] == "**0.2000 ± 0.0100**"
    # δ<1.25: b has the best mean, but its [0.51, 0.53] overlaps a's [0.45, 0.55]: nothing bold
    assert cells["b"][1] == "0.5200 ± 0.0100" and cells["a"][1] == "0.5000 ± 0.0500"
    assert cells["orb"] == ["0.3000", "0.4000"] and cells["published: x"] == ["0.1000", "0.9000"]
    # a baseline point inside the best row's interval also keeps it plain
    near = [Row("a", "savo", {"abs_rel": 0.20}, spread={"abs_rel": 0.05}), Row("orb", "baseline", {"abs_rel": 0.24})]
    assert "**" not in markdown_table([("abs_rel", "Abs Rel")], near, mark_best=True)
    touching = [Row("a", "savo", {"abs_rel": 0.20}, spread={"abs_rel": 0.02}),
                Row("orb", "baseline", {"abs_rel": 0.22})]
    assert "**" not in markdown_table([("abs_rel", "Abs Rel")], touching, mark_best=True)


def test_markdown_best_marks_by_hand():
    from savo.util.tables import Row, markdown_table

    rows = [Row("a", "savo", {"abs_rel": 0.3, "a1": 0.5}), Row("b", "savo", {"abs_rel": 0.2, "a1": 0.4}),
            Row("orb", "baseline", {"abs_rel": float("nan"), "a1": 0.45}),
            Row("published: x", "published", {"abs_rel": 0.1, "a1": 0.9})]
    lines = markdown_table([("abs_rel", "Abs Rel"), ("a1", "δ<1.25")], rows, mark_best=True).splitlines()
    cells = {l.split("|")[1].strip(): [c.strip() for c in l.split("|")[2:4]] for l in lines[2:]}
    assert cells["a"] == ["0.3000", "**0.5000**"]        # δ: higher is better
    assert cells["b"] == ["**0.2000**", "0.4000"]        # errors: lower is better
    assert cells["orb"] == ["", "0.4500"]                # NaN: blank
    assert cells["published: x"] == ["0.1000", "0.9000"]  # reference rows are never marked


def _stats(means, spread=0.01):
    return {p: {"abs_rel": (m, spread), "snippet_ate_01": (m / 10, spread / 10)} for p, m in means.items()}


def test_claims_verdicts_by_hand():
    from savo.commands.claims import judge_all

    means = {"sfmlearner": 0.30, "flow-lstm": 0.25,          # (a): 0.05 apart, spreads 0.02 together: holds
             "flow-lstm-wgan": 0.26, "flow-lstm-patchgan": 0.20,  # (c): wgan 0.01 worse (within), patchgan holds
             "flow-wgan": 0.40, "flow-lstm-wgan-tc": 0.245, "full": 0.27}
    rows = judge_all(_stats(means), ["01"], seeds=2)
    verdict = {(r["claim"], r["comparison"].split(" (")[0], r["metric"]): r["verdict"] for r in rows}
    assert verdict[("a", "flow-lstm vs sfmlearner", "abs_rel")] == "holds"
    assert verdict[("b", "flow-lstm vs sfmlearner", "snippet_ate_01")] == "holds"
    assert verdict[("c", "flow-lstm-wgan vs flow-lstm", "abs_rel")] == "within noise"
    assert verdict[("c", "flow-lstm-patchgan vs flow-lstm", "abs_rel")] == "holds"
    assert verdict[("d", "full vs flow-lstm-wgan-tc", "abs_rel")] == "does not hold"  # 0.27 against 0.245
    # (e), on the ATE (a tenth of the means above): without the LSTM 0.040 − 0.026 = 0.014; without the GAN
    # 0.025 − 0.026 = −0.001; the difference 0.015 comes from flow-wgan and flow-lstm alone (flow-lstm-wgan
    # cancels), spread 0.002: holds
    gan, tc = [r for r in rows if r["claim"] == "e"]
    assert gan["higher"] == pytest.approx([0.014, 0.002]) and gan["lower"] == pytest.approx([-0.001, 0.002])
    assert gan["difference"] == pytest.approx(0.015) and gan["difference_spread"] == pytest.approx(0.002)
    assert gan["verdict"] == "holds"
    # against the trajectory term (0.026 − 0.0245 = 0.0015): 0.014 − 0.0015 = 0.0125; flow-lstm-wgan counts twice
    assert tc["difference"] == pytest.approx(0.0125) and tc["difference_spread"] == pytest.approx(0.004)
    assert tc["verdict"] == "holds"
    assert verdict[("f", "flow-lstm-wgan-tc vs flow-lstm-wgan", "snippet_ate_01")] == "within noise"  # 0.0015 < 0.002

    without = {k: v for k, v in means.items() if k != "full"}
    rows = judge_all(_stats(without), ["01"], seeds=2)
    assert {r["verdict"] for r in rows if "full" in r["comparison"]} == {"not run"}
    assert {r["verdict"] for r in judge_all(_stats(means), ["01"], seeds=1)} == {"one seed"}
    missing = _stats(means)
    missing["flow-lstm"]["abs_rel"] = (None, None)
    assert next(r for r in judge_all(missing, ["01"], 2) if r["claim"] == "a")["verdict"] == "not measured"


@pytest.mark.parametrize("argv, option", [
    (["--steps", "2", "--seeds", ""], "--seeds"),
    (["--steps", "2", "--seeds", "0,b"], "--seeds"),
    (["--steps", "2", "--seeds", "0,0"], "--seeds"),
    (["--steps", "2", "--jobs", "0"], "--jobs"),
    ([], "budget: --minutes"),
    (["--minutes", "5", "--set", "lr_schedule=cosine"], "--minutes"),
    (["--steps", "2", "--set", "seed=3"], "--seeds"),
])
def test_bad_input_is_one_sentence_naming_the_option(world, tmp_path, capsys, argv, option):
    from savo.cli import main

    with pytest.raises(SystemExit) as info:
        main(["ablate", "--data", str(world / "cache"), "--out", str(tmp_path / "x"), "--test-root",
              str(world / "odo"), "--seqs", "01", "--presets", "sfmlearner", *argv])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.startswith("savo: error: ") and err.count("\n") == 1
    assert option in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_unknown_preset_and_missing_sequence_fail_before_training(world, tmp_path):
    from savo.commands.ablate import run_ablate_command

    with pytest.raises(ConfigError, match="unknown ablation preset 'nope'"):
        run_ablate_command(data=world / "cache", out=tmp_path / "x", test_root=world / "odo", seqs="01", steps=1,
                           presets="sfmlearner,nope")
    with pytest.raises(DataError, match="sequence '07' is missing"):
        run_ablate_command(data=world / "cache", out=tmp_path / "y", test_root=world / "odo", seqs="07", steps=1,
                           presets="sfmlearner")
    assert not (tmp_path / "y").exists()
    with pytest.raises(ConfigError, match="--test-root"):
        run_ablate_command(data=world / "cache", out=tmp_path / "z", steps=1)


def test_a_folder_trained_under_other_defaults_is_refused(tmp_path):
    """The key holds the networks and the loss as resolved, defaults included: a run folder whose record says
    another default (as a savo of another default writes it) is not reused, although no option was typed."""
    from savo.commands.ablate import _open_record, _run_spec, _write_record
    from savo.train.config import TrainConfig

    config = TrainConfig(data=str(tmp_path / "cache"), out=str(tmp_path / "unused"), seq_len=5)
    spec = _run_spec(config, "flow-lstm", 0, tmp_path / "ab", 10, None, ("steps",), {}, 1, 1, False)
    assert spec.key["model"]["context_inject"] == "film"  # the sequential kind's own default, filled in
    spec.run_dir.mkdir(parents=True)
    _write_record(spec, {})
    assert _open_record(spec) == {}  # the same savo reuses it
    older = dict(spec.key, loss=dict(spec.key["loss"], smooth=spec.key["loss"]["smooth"] * 10))
    (spec.run_dir / "ablate_run.json").write_text(json.dumps({"key": older, "snapshots": {}}))
    with pytest.raises(ConfigError, match=r"was trained with loss.smooth = 0.01, not 0.001"):
        _open_record(spec)
    unresolved = dict(spec.key, model={}, loss={})  # the record of a savo that kept only the typed options
    (spec.run_dir / "ablate_run.json").write_text(json.dumps({"key": unresolved, "snapshots": {}}))
    with pytest.raises(ConfigError, match="trained by an earlier savo"):
        _open_record(spec)


def test_a_folder_from_before_an_option_existed_was_trained_with_its_default(tmp_path):
    """An option added since a record was written is taken at its default (the behaviour savo had before it):
    the folder is reused for a run of that default and refused, naming the option, for another value."""
    from savo.commands.ablate import _open_record, _run_spec
    from savo.train.config import TrainConfig

    def spec_of(**loss):
        config = TrainConfig(data=str(tmp_path / "cache"), out=str(tmp_path / "unused"), seq_len=5, loss=loss)
        return _run_spec(config, "flow-lstm", 0, tmp_path / "ab", 10, None, ("steps",), {}, 1, 1, False)

    spec = spec_of()
    assert spec.key["loss"]["pair_span"] == 1
    spec.run_dir.mkdir(parents=True)
    before = dict(spec.key, loss={k: v for k, v in spec.key["loss"].items() if k != "pair_span"})
    (spec.run_dir / "ablate_run.json").write_text(json.dumps({"key": before, "snapshots": {}}))
    assert _open_record(spec) == {}
    with pytest.raises(ConfigError, match=r"was trained with loss.pair_span = 1, not 2"):
        _open_record(spec_of(pair_span=2))
