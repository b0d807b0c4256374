"""bench/matched_steps.py: a preset's wall-clock runs beside the reference trained to their step counts."""

import json

import pytest


def ablate_folder(root, name, runs, minutes=None, steps=None, seqs=("00",)):
    """A finished savo ablate folder holding ``runs``: (preset, seed, budget, steps, Abs Rel) each."""
    record = {"command": f"savo ablate --out {name}", "minutes": minutes, "steps": steps,
              "test_sequences": list(seqs),
              "runs": [{"preset": p, "seed": s, "budget": b, "steps": n, "seconds": 60.0 * n / 100,
                        "depth": {"abs_rel": a, "a1": 1 - a}, "pose": {q: {"snippet_ate_mean": a / 10} for q in seqs}}
                       for p, s, b, n, a in runs]}
    (root / name).mkdir()
    (root / name / "ablation.json").write_text(json.dumps(record))
    return str(root / name)


@pytest.fixture
def folders(tmp_path):
    hour = ablate_folder(tmp_path, "hour", [("sfmlearner", 0, "minutes", 1400, 0.14),
                                            ("sfmlearner", 1, "minutes", 1500, 0.13),
                                            ("flow-lstm", 0, "minutes", 700, 0.15),
                                            ("flow-lstm", 1, "minutes", 730, 0.16),
                                            ("flow-lstm", 0, "steps", 200, 0.20)], minutes=60.0, steps=200)
    s0 = ablate_folder(tmp_path, "s0", [("sfmlearner", 0, "steps", 700, 0.18)], steps=700)
    s1 = ablate_folder(tmp_path, "s1", [("sfmlearner", 1, "steps", 730, 0.17)], steps=730)
    return tmp_path, hour, s0, s1


def test_the_three_rows_take_each_seeds_figures_from_their_runs(bench_script, folders):
    matched, report = bench_script("matched_steps"), bench_script("report")
    _, hour, s0, s1 = folders
    record = matched.matched(hour, "flow-lstm", [s1, s0])
    assert [row["label"] for row in record["rows"]] == [
        "sfmlearner, 60 minutes", "sfmlearner, flow-lstm's steps", "flow-lstm, 60 minutes"]
    assert [[x["steps"] for x in row["runs"]] for row in record["rows"]] == [[1400, 1500], [700, 730], [700, 730]]
    text, = report.render_matched_steps([record])
    rows = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if line.startswith("| ")}
    assert "0.175 ± 0.005 (0.180, 0.170)" in rows["sfmlearner, flow-lstm's steps"]
    assert "0.155 ± 0.005 (0.150, 0.160)" in rows["flow-lstm, 60 minutes"]
    assert "7.0, 7.3" in rows["flow-lstm, 60 minutes"]  # minutes per seed
    assert "`savo ablate --out hour`" in text and "`savo ablate --out s0`" in text


def test_a_reference_run_of_other_steps_or_seeds_is_refused_by_name(bench_script, folders):
    matched = bench_script("matched_steps")
    root, hour, s0, _ = folders
    wrong = ablate_folder(root, "wrong", [("sfmlearner", 1, "steps", 700, 0.17)], steps=700)
    with pytest.raises(ValueError, match=r"wrong/ablation.json: seed 1 trained 700 steps, not the 730 flow-lstm "
                                         r"reached; run it with --steps 730"):
        matched.matched(hour, "flow-lstm", [s0, wrong])
    with pytest.raises(ValueError, match=r"hold seeds \[0\]; .* has flow-lstm on seeds \[0, 1\]"):
        matched.matched(hour, "flow-lstm", [s0])
    other_seqs = ablate_folder(root, "seqs", [("sfmlearner", 0, "steps", 700, 0.18)], steps=700, seqs=("09",))
    with pytest.raises(ValueError, match=r"seqs/ablation.json: its test sequences \['09'\]"):
        matched.matched(hour, "flow-lstm", [other_seqs])
    with pytest.raises(ValueError, match="no ablation.json"):
        matched.matched(str(root / "missing"), "flow-lstm", [s0])


def test_the_options_the_runs_set_name_the_preset_in_the_labels(bench_script, folders):
    matched, report = bench_script("matched_steps"), bench_script("report")
    _, hour, s0, s1 = folders
    record = matched.matched(hour, "flow-lstm", [s0, s1], options="pair_warp=both")
    assert [row["label"] for row in record["rows"]][1:] == [
        "sfmlearner, flow-lstm (pair_warp=both)'s steps", "flow-lstm (pair_warp=both), 60 minutes"]
    assert "**`flow-lstm` (pair_warp=both) at 60 minutes" in report.render_matched_steps([record])[0]
