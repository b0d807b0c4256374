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
    assert {"learn", "ablate", "model", "prep"} <= set(blocks)
    page = (ROOT / "docs" / "results.md").read_text()
    holders = {}  # benchmark -> the docs page that holds its whole section (results.md links there)
    for doc in sorted((ROOT / "docs").glob("*.md")):
        if doc.name != "results.md":
            for name, _ in MARKER.findall(doc.read_text()):
                holders.setdefault(name, doc.read_text())
    for name, body in blocks.items():
        if name not in records:
            assert body.strip() == "", f"README shows {name} without a record"
            continue
        holder = holders.get(name, page)
        for r in records[name]:
            assert f"`{r['command']}`" in body and f"`{r['command']}`" in holder, name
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


def ablation_json() -> dict:
    """An ablation.json of savo ablate: two presets, two seeds, both budgets, one test sequence, ORB."""
    def run(preset, seed, budget, steps, ate, abs_rel):
        return {"preset": preset, "seed": seed, "budget": budget, "steps": steps, "seconds": 60.0,
                "seconds_complete": True, "checkpoint": "c",
                "pose": {"01": {"snippet_ate_mean": ate, "ate": 15.5, "t_err": 12.3, "r_err": 36.8}},
                "depth": {"abs_rel": abs_rel, "sq_rel": 3.1, "rmse": 10.35, "a1": 0.538}}

    runs = [run("sfmlearner", 0, "minutes", 900, 0.09, 0.30), run("sfmlearner", 1, "minutes", 910, 0.10, 0.32),
            run("full", 0, "minutes", 400, 0.05, 0.20), run("full", 1, "minutes", 410, 0.07, 0.26),
            run("sfmlearner", 0, "steps", 500, 0.12, 0.40), run("sfmlearner", 1, "steps", 500, 0.12, 0.40),
            run("full", 0, "steps", 500, 0.06, 0.25), run("full", 1, "steps", 500, 0.06, 0.25)]

    def summary(budget):
        out = {}
        for preset in ("sfmlearner", "full"):
            mine = [r for r in runs if r["preset"] == preset and r["budget"] == budget]
            def ms(values):
                return {"mean": sum(values) / 2, "spread": (max(values) - min(values)) / 2}
            out[preset] = {"snippet_ate_01": ms([r["pose"]["01"]["snippet_ate_mean"] for r in mine]),
                           "t_err_01": ms([12.3, 12.3]), "r_err_01": ms([36.8, 36.8]),
                           "abs_rel": ms([r["depth"]["abs_rel"] for r in mine]), "sq_rel": ms([3.1, 3.1]),
                           "rmse": ms([10.35, 10.35]), "a1": ms([0.538, 0.538])}
        return out

    claim = {"claim": "a", "text": "flow code + LSTM improves depth", "comparison": "full vs sfmlearner",
             "metric": "abs_rel", "lower": [0.23, 0.03], "higher": [0.31, 0.01], "difference": 0.08,
             "difference_spread": 0.04, "verdict": "holds"}
    return {"command": "savo ablate --data d --out runs/ab --minutes 1 --steps 500 --seeds 0,1",
            "presets": ["sfmlearner", "full"], "seeds": [0, 1], "steps": 500, "minutes": 1.0, "jobs": 2,
            "threads": 1, "device": "cpu", "test_sequences": ["01"], "runs": runs,
            "orb": {"01": {"snippet_ate_mean": 0.08, "ate": 9.0, "t_err": 7.0, "r_err": 20.0}},
            "summary": {"minutes": summary("minutes"), "steps": summary("steps")},
            "claims": {"minutes": [claim], "steps": [dict(claim, verdict="within noise")]}}


def test_savo_ablates_record_gives_a_table_per_budget_and_the_claims(bench_script, project, tmp_path):
    report = bench_script("report")
    path = tmp_path / "ablation.json"
    path.write_text(json.dumps(ablation_json()))
    (tmp_path / "ablation.png").write_bytes(b"\x89PNG the plot")
    (project / "README.md").write_text("<!-- results:ablate -->\n<!-- /results:ablate -->\n")
    (project / "docs" / "ablation.md").write_text("# a\n\n<!-- results:ablate -->\n<!-- /results:ablate -->\n")
    assert report.main(["--root", str(project), "--collect", str(path)]) == 0
    assert (project / "docs" / "results" / "ablation.png").read_bytes() == b"\x89PNG the plot"  # its plot, collected
    readme = dict(MARKER.findall((project / "README.md").read_text()))["ablate"]
    tables = tables_of(readme)
    assert len(tables) == 1  # the README: the first budget's table
    header, _, sfm, full, orb = tables[0]
    assert header[:3] == ["preset", "steps (per seed)", "Abs Rel"] and "5-frame ATE 01 (m)" in header
    # (0.30 + 0.32) / 2 ± (0.32 − 0.30) / 2, each seed's steps
    assert sfm[:3] == ["`sfmlearner`", "900, 910", "0.310 ± 0.010"] and full[2] == "0.230 ± 0.030"
    assert full[header.index("5-frame ATE 01 (m)")] == "0.0600 ± 0.0100"
    assert orb[0] == "ORB (classical)" and orb[header.index("5-frame ATE 01 (m)")] == "0.0800"
    assert "Command: `savo ablate --data d --out runs/ab --minutes 1 --steps 500 --seeds 0,1`" in readme
    page = dict(MARKER.findall((project / "docs" / "ablation.md").read_text()))["ablate"]
    tables = tables_of(page)
    assert len(tables) == 4  # both budgets, then the claims at each
    assert tables[1][2][2] == "0.400 ± 0.000"
    assert tables[2][2][-1] == "holds" and tables[3][2][-1] == "within noise"
    for t in tables:
        assert_well_formed(t)
    assert report.main(["--root", str(project), "--check"]) == 0


def test_two_ablations_collected_together_keep_their_own_tables_and_plots(bench_script, project, tmp_path):
    """A 20-minute and a 60-minute savo ablate: both records' tables on the page, each plot under its own name;
    collecting one again replaces both and their plots."""
    report = bench_script("report")
    paths = []
    for minutes in (20.0, 60.0):
        folder = tmp_path / f"ab{minutes:g}"
        folder.mkdir()
        record = dict(ablation_json(), minutes=minutes, command=f"savo ablate --minutes {minutes:g}")
        not_run = dict(record["claims"]["minutes"][0], claim="c", text="a GAN improves depth", verdict="not run")
        record["claims"] = {**record["claims"], "minutes": [*record["claims"]["minutes"], not_run]}
        (folder / "ablation.json").write_text(json.dumps(record))
        (folder / "ablation.png").write_bytes(b"\x89PNG " + f"{minutes:g}".encode())
        paths.append(folder / "ablation.json")
    (project / "docs" / "ablation.md").write_text("# a\n\n<!-- results:ablate -->\n<!-- /results:ablate -->\n")
    assert report.main(["--root", str(project), "--collect", *map(str, paths)]) == 0
    results = project / "docs" / "results"
    assert sorted(p.name for p in results.iterdir()) == ["ablate-1.json", "ablate-2.json", "ablation-1.png",
                                                          "ablation-2.png"]
    assert (results / "ablation-2.png").read_bytes() == b"\x89PNG 60"
    page = dict(MARKER.findall((project / "docs" / "ablation.md").read_text()))["ablate"]
    assert len(tables_of(page)) == 8
    assert page.index("**20 minutes a run**") < page.index("**60 minutes a run**")
    assert "`savo ablate --minutes 20`" in page and "`savo ablate --minutes 60`" in page
    assert page.count("(1 comparison of presets not run left out)") == 2 and "a GAN improves depth" not in page
    assert report.main(["--root", str(project), "--collect", str(paths[1])]) == 0
    assert sorted(p.name for p in results.iterdir()) == ["ablate.json", "ablation.png"]


def test_an_oracle_record_gives_each_arm_with_its_seeds(bench_script, project, tmp_path):
    report = bench_script("report")
    depth = {"abs_rel": 0.2, "a1": 0.7, "spearman": 0.9}

    def row(arm, seed, ate, abs_rel, effect=None):
        r = {"arm": arm, "seed": seed, "ate5": ate, "depth": dict(depth, abs_rel=abs_rel)}
        if effect == 0:  # an inert context: too small for a percentage
            return dict(r, context_effect={"both": 1.6e-6, "both_shape": 2.2e-6})
        return r if effect is None else dict(r, context_effect={"both": effect, "both_shape": effect / 2})

    rec = record("oracle", "python bench/oracle.py --data d --preset flow-lstm", preset="flow-lstm", steps=2000,
                 seeds=[0, 1], score_on="val", scored_drives=["00", "01"], width_mult=0.5, batch=4, seq_len=5,
                 threads=1, set=[], arms=[{"name": "code", "context": "flow", "options": ["model.pose_context=true"]},
                                          {"name": "zeros", "context": "zeros", "options": []},
                                          {"name": "inert", "context": "flow", "options": []}],
                 rows=[row("code", 0, 0.02, 0.19, 1.0), row("code", 1, 0.03, 0.21, 2.0),
                       row("zeros", 0, 0.05, 0.25), row("zeros", 1, 0.07, 0.23),
                       row("inert", 0, 0.05, 0.25, 0), row("inert", 1, 0.05, 0.25, 0)])
    path = tmp_path / "oracle.json"
    path.write_text(json.dumps(rec))
    (project / "docs" / "model.md").write_text("# m\n\n<!-- results:oracle -->\n<!-- /results:oracle -->\n")
    assert report.main(["--root", str(project), "--collect", str(path)]) == 0
    body = dict(MARKER.findall((project / "docs" / "model.md").read_text()))["oracle"]
    (header, _, code, zeros, inert), = tables_of(body)
    assert code == ["code", "flow", "pose_context=true", "0.0250 ± 0.0050 (0.0200, 0.0300)",
                    "0.200 ± 0.010 (0.190, 0.210)", "0.700 ± 0.000 (0.700, 0.700)", "+0.90 ± 0.00 (+0.90, +0.90)",
                    "100.0%, 200.0% / 50.0%, 100.0%"]
    assert zeros[2] == "–" and zeros[-1] == ""
    assert inert[-1] == "1.6e-06, 1.6e-06 / 2.2e-06, 2.2e-06"  # under 0.1 %: no rounding to 0.0%
    assert "`python bench/oracle.py --data d --preset flow-lstm`" in body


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


def test_a_context_effect_record_gives_each_checkpoint_in_percent(bench_script, project, tmp_path):
    report = bench_script("report")
    row = {"checkpoint": "/x/ab/full/seed1/checkpoints/at_minutes.pt", "preset": "full", "code_size": 0.1234,
           "code": 0.5, "code_shape": 0.25, "flow": 0.0, "flow_shape": 0.0, "both": 0.5, "both_shape": 0.25}
    rec = record("context_effect", "python bench/context_effect.py c.pt --seq s/sequences/00", rows=[row],
                 seq="s/sequences/00", frames=80, shift=20)
    path = tmp_path / "ce.json"
    path.write_text(json.dumps(rec))
    (project / "docs" / "model.md").write_text("<!-- results:context_effect -->\n<!-- /results:context_effect -->\n")
    assert report.main(["--root", str(project), "--collect", str(path)]) == 0
    body = dict(MARKER.findall((project / "docs" / "model.md").read_text()))["context_effect"]
    (header, _, got), = tables_of(body)
    assert got == ["`full`", "`full/seed1/at_minutes.pt`", "0.123", "50.0%", "25.0%", "50.0%", "25.0%"]
    assert "Frames 1–80 of `00`" in body


def test_a_demo_seeds_record_gives_each_methods_spread_and_whether_the_order_holds(bench_script, project):
    """bench/demo_seeds.py's summary of hand-made figures of two seeds, rendered: mean ± half the range with
    each seed's value, and the order of the methods per metric (stable for 5-frame ATE, not for Abs Rel)."""
    seeds_bench, report = bench_script("demo_seeds"), bench_script("report")

    def figures(full_ate, sfm_ate, full_rel, sfm_rel):
        pose = {"ate": 1.0, "t_err": 10.0, "r_err": 5.0}
        depth = {"sq_rel": 1.0, "rmse": 5.0, "a1": 0.6}
        return {"full": {**pose, "snippet_ate_mean": full_ate, **depth, "abs_rel": full_rel},
                "sfmlearner": {**pose, "snippet_ate_mean": sfm_ate, **depth, "abs_rel": sfm_rel, "a1": 0.7},
                "orb": {**pose, "snippet_ate_mean": 0.08}, "zero_motion": {**pose, "snippet_ate_mean": 0.77}}

    per_seed = {0: figures(0.015, 0.046, 0.26, 0.23), 1: figures(0.019, 0.040, 0.22, 0.24)}
    result = seeds_bench.summarise(per_seed)
    assert result["rankings"]["snippet_ate_mean"] == {"stable": True, "orders": {
        "0": ["full", "sfmlearner", "orb", "zero_motion"], "1": ["full", "sfmlearner", "orb", "zero_motion"]}}
    assert result["rankings"]["abs_rel"]["stable"] is False
    assert result["rankings"]["a1"] == {"stable": True, "orders": {"0": ["sfmlearner", "full"],
                                                                   "1": ["sfmlearner", "full"]}}
    plan = {"steps": {"full": 700, "sfmlearner": 1500}, "size": [208, 64], "width_mult": 0.25}
    rec = record("demo_seeds", "python bench/demo_seeds.py --seeds 0,1 --out d", seeds=[0, 1], plan=plan,
                 per_seed={"0": per_seed[0], "1": per_seed[1]}, **result)
    (project / "docs" / "results").mkdir()
    (project / "docs" / "results" / "demo_seeds.json").write_text(json.dumps(rec))
    page = report.render_all(project)[project / "docs" / "results.md"]
    text = page.split("## savo demo across seeds")[1]
    header, _, full, sfm, orb, zero = tables_of(text)[0]
    assert header == ["method", "5-frame ATE (m)", "ATE (m)", "t_err (%)", "Abs Rel", "δ<1.25"]
    # (0.015 + 0.019) / 2 ± (0.019 − 0.015) / 2, then each seed's
    assert full[:2] == ["`full`", "0.0170 ± 0.0020 (0.0150, 0.0190)"]
    assert sfm[4] == "0.235 ± 0.005 (0.230, 0.240)" and orb[4] == "–" and zero[0] == "zero motion"
    assert ("5-frame ATE: the same order on every seed (full < sfmlearner < ORB (classical) < zero motion)"
            in text)
    assert "Abs Rel: the order changes (seed 0: sfmlearner < full; seed 1: full < sfmlearner)" in text
    assert "`full` 700, `sfmlearner` 1500; 208×64, width ×0.25" in text


def test_a_section_a_docs_page_holds_is_a_link_on_the_results_page(bench_script, project, tmp_path):
    report = bench_script("report")
    (project / "docs" / "speed.md").write_text("# Speed\n\n<!-- results:model -->\n<!-- /results:model -->\n")
    m = tmp_path / "m.json"
    m.write_text(json.dumps(model_record()))
    l0 = tmp_path / "l0.json"
    l0.write_text(json.dumps(learn_record(0, 0.0177)))
    assert report.main(["--root", str(project), "--collect", str(m), str(l0)]) == 0
    page = (project / "docs" / "results.md").read_text()
    speed = (project / "docs" / "speed.md").read_text()
    command = f"`{model_record()['command']}`"
    assert command in speed and tables_of(speed)  # the page holds the section
    assert command not in page and "On [speed.md](speed.md)" in page  # results.md links to it
    assert f"`{learn_record(0, 0.0177)['command']}`" in page  # a benchmark no page holds stays on results.md
    assert report.main(["--root", str(project), "--check"]) == 0
