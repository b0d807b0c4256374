"""bench/report.py: the README's and docs/results.md's tables are its output, parse, and name their command."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MARKER = re.compile(r"<!-- results:(\w+) -->\n(.*?)<!-- /results:\1 -->", re.S)


def tables_of(text: str):
    """Every Markdown table of ``text`` as a list of rows of cells (the separator row left out)."""
    tables, current = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            current.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif current:
            tables.append(current)
            current = []
    return tables


def assert_well_formed(table):
    header, rule, *rows = table
    assert all(re.fullmatch(r"-{3,}", c) for c in rule), rule
    assert len(rule) == len(header) and all(len(r) == len(header) for r in rows), table
    assert rows, "a table without rows"


def record(bench: str, command: str, **keys) -> dict:
    return {"bench": bench, "command": command,
            "machine": {"cores": 2, "cpu": "Test CPU", "python": "3.11", "load_before": [0.2, 0.1, 0.1],
                        "load_after": [0.4, 0.2, 0.1]}, **keys}


def model_record() -> dict:
    def row(preset, s, rnd=None):
        r = {"preset": preset, "size": "128x64", "seq_len": 3, "threads": 1, "compiled": False, "code": "this",
             "s_per_step": s, "peak_mib": 800.0, "params_m": 34.2}
        return r if rnd is None else dict(r, round=rnd)

    per_round = [row("sfmlearner", 0.20, 0), row("full", 0.40, 0), row("sfmlearner", 0.25, 1), row("full", 0.45, 1),
                 row("sfmlearner", 0.10, 2), row("full", 0.30, 2)]
    return record("model", "python bench/model.py --sizes 128x64 --threads 1 --rounds 3 --json m.json",
                  batch=4, width_mult=1.0, reps=3, rounds=3, optimizer=False,
                  rows=[dict(row("sfmlearner", 0.20), rounds=3), dict(row("full", 0.40), rounds=3)],
                  per_round=per_round)


def learn_record(seed: int, ate: float) -> dict:
    def row(method, ate5, depth):
        return {"method": method, "ate5": ate5, "ate5_drives": [ate5 - 0.001, ate5 + 0.001], "dir_err_deg": 0.9,
                "dir_lift_drives": [0.1, 0.2], "yaw_gain_drives": [0.9, 0.95], "length_noise_drives": [0.05, 0.04],
                "depth": depth}

    depth = {"abs_rel": 0.138, "sq_rel": 1.16, "rmse": 5.0, "a1": 0.809, "spearman": 0.96, "by_depth": []}
    return record("learn", f"python bench/learn.py --presets sfmlearner --minutes 60 --set seed={seed}",
                  rows=[row("zero motion / constant depth", 0.7654, {"abs_rel": 0.476, "sq_rel": 5.35, "rmse": 13.0,
                                                                     "a1": 0.258, "spearman": 0.0}),
                        row("mean training motion", 0.0243, None),
                        row("sfmlearner (23656 steps)", ate, depth)],
                  budgets={"sfmlearner": {"steps": 23656, "seconds": 3600.0, "curve": []}}, args={})


@pytest.fixture
def project(tmp_path):
    """A project root with a README holding two marked blocks and no record yet."""
    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text("# x\n\n<!-- results:model -->\n<!-- /results:model -->\n\ntext\n\n"
                                        "<!-- results:learn -->\nstale\n<!-- /results:learn -->\n")
    return tmp_path


def test_the_committed_readme_and_results_page_are_what_the_records_give(bench_script):
    assert bench_script("report").main(["--check"]) == 0


def test_every_committed_results_table_parses_and_names_the_command_of_its_record():
    records = {}
    for path in sorted((ROOT / "docs" / "results").glob("*.json")):
        r = json.loads(path.read_text())
        records.setdefault(r["bench"], []).append(r)
    readme = (ROOT / "README.md").read_text()
    blocks = dict(MARKER.findall(readme))
    assert {"learn", "ablate", "model", "prep", "infer", "synth"} <= set(blocks)
    page = (ROOT / "docs" / "results.md").read_text()
    for name, body in blocks.items():
        if name not in records:
            assert body.strip() == "", f"README shows {name} without a record"
            continue
        for r in records[name]:
            assert f"`{r['command']}`" in body and f"`{r['command']}`" in page, name
        for table in tables_of(body):
            assert_well_formed(table)
    for table in tables_of(page):
        assert_well_formed(table)


def test_without_records_the_marked_blocks_are_empty(bench_script, project):
    assert bench_script("report").main(["--root", str(project)]) == 0
    text = (project / "README.md").read_text()
    assert "stale" not in text and "<!-- results:model -->\n<!-- /results:model -->" in text
    assert "No record has been collected yet." in (project / "docs" / "results.md").read_text()


def test_collected_records_become_tables_with_their_commands(bench_script, project, tmp_path):
    report = bench_script("report")
    m = tmp_path / "m.json"
    m.write_text(json.dumps(model_record()))
    l0, l1 = tmp_path / "l0.json", tmp_path / "l1.json"
    l0.write_text(json.dumps(learn_record(0, 0.0177)))
    l1.write_text(json.dumps(learn_record(1, 0.0217)))
    assert report.main(["--root", str(project), "--collect", str(m), str(l0), str(l1)]) == 0
    assert sorted(p.name for p in (project / "docs" / "results").iterdir()) == ["learn-1.json", "learn-2.json",
                                                                               "model.json"]
    text = (project / "README.md").read_text()
    blocks = dict(MARKER.findall(text))
    model_table = tables_of(blocks["model"])[0]
    assert_well_formed(model_table)
    full = next(r for r in model_table if r[0] == "`full`")
    # the median of the rounds' ratios 0.40/0.20, 0.45/0.25, 0.30/0.10 = 2.0, 1.8, 3.0 is 2.0
    assert full[4] == "0.400" and full[5] == "2.00× (rounds 1.80–3.00)"
    assert "Command: `python bench/model.py --sizes 128x64 --threads 1 --rounds 3 --json m.json`" in blocks["model"]
    learn_table = tables_of(blocks["learn"])[0]
    assert_well_formed(learn_table)
    methods = [(r[0], r[1], r[3].split()[0]) for r in learn_table[2:]]
    # the baselines once, then each run's preset row with its run number
    assert methods == [("zero motion / constant depth", "", "0.7654"), ("mean training motion", "", "0.0243"),
                       ("sfmlearner", "1", "0.0177"), ("sfmlearner", "2", "0.0217")]
    assert "1. `python bench/learn.py --presets sfmlearner --minutes 60 --set seed=0`" in blocks["learn"]
    assert "2. `python bench/learn.py --presets sfmlearner --minutes 60 --set seed=1`" in blocks["learn"]
    assert report.main(["--root", str(project), "--check"]) == 0
    (project / "README.md").write_text(text.replace("0.400", "0.300"))
    assert report.main(["--root", str(project), "--check"]) == 1
    # collecting one learn record again replaces both earlier ones
    assert report.main(["--root", str(project), "--collect", str(l1)]) == 0
    assert sorted(p.name for p in (project / "docs" / "results").iterdir()) == ["learn.json", "model.json"]


def test_an_ablate_summary_needs_the_command_that_wrote_it(bench_script, project, tmp_path):
    report = bench_script("report")
    summary = tmp_path / "summary.json"
    pose = {"snippet_ate_mean": 0.0544, "ate": 15.56, "t_err": 12.3, "r_err": 36.8}
    summary.write_text(json.dumps({
        "sfmlearner": {"checkpoint": "c", "pose": {"01": dict(pose, snippet_ate_mean=0.0911)},
                       "depth": {"abs_rel": 0.302, "sq_rel": 3.10, "rmse": 10.35, "a1": 0.538}},
        "full": {"checkpoint": "c", "pose": {"01": pose}, "depth": None}}))
    with pytest.raises(SystemExit, match="--command"):
        report.main(["--root", str(project), "--collect", str(summary)])
    (project / "README.md").write_text("<!-- results:ablate -->\n<!-- /results:ablate -->\n")
    assert report.main(["--root", str(project), "--collect", str(summary), "--command",
                        "savo ablate --data d --out runs/ablate --steps 1000"]) == 0
    body = dict(MARKER.findall((project / "README.md").read_text()))["ablate"]
    table = tables_of(body)[0]
    assert_well_formed(table)
    assert table[0][:2] == ["preset", "Abs Rel"] and "5-frame ATE 01 (m)" in table[0]
    assert table[2][:2] == ["`sfmlearner`", "0.302"] and table[3][:2] == ["`full`", ""]
    assert "Command: `savo ablate --data d --out runs/ablate --steps 1000`" in body


def test_a_file_that_is_no_record_is_refused_in_one_sentence(bench_script, project, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([1, 2]))
    with pytest.raises(SystemExit, match="neither a benchmark's record"):
        bench_script("report").main(["--root", str(project), "--collect", str(bad)])


def test_a_record_names_the_command_as_typed_from_the_project_root(bench_script, tmp_path):
    record_module = bench_script("record")
    path = record_module.write(tmp_path / "r.json", "loader", {"rows": [1]}, ["--json", "out dir/x.json"],
                               (1.0, 2.0, 3.0))
    data = json.loads(path.read_text())
    assert data["bench"] == "loader" and data["rows"] == [1]
    assert data["command"] == "python bench/loader.py --json 'out dir/x.json'"
    assert data["machine"]["load_before"] == [1.0, 2.0, 3.0] and data["machine"]["cores"] >= 1
