"""bench/screen.py: ablate folders that differ by one option, in one table; folders that differ otherwise refused."""

import json

import pytest


def ablate_folder(root, name, abs_rels, seeds=(0, 1), minutes=20.0):
    """A finished savo ablate folder of flow-lstm with one run per seed (Abs Rel, 5-frame ATE = Abs Rel / 10)."""
    runs = [{"preset": "flow-lstm", "seed": s, "budget": "minutes", "steps": 2000 + s, "seconds": 1200.0,
             "depth": {"abs_rel": a, "a1": 1 - a}, "pose": {"00": {"snippet_ate_mean": a / 10}}}
            for s, a in zip(seeds, abs_rels)]
    record = {"command": f"savo ablate --out {name}", "presets": ["flow-lstm"], "seeds": list(seeds),
              "minutes": minutes, "steps": None, "test_sequences": ["00"], "device": "cpu", "threads": 1,
              "runs": runs}
    (root / name).mkdir()
    (root / name / "ablation.json").write_text(json.dumps(record))
    return str(root / name)


def test_the_variants_table_gives_each_variant_mean_and_half_range(bench_script, tmp_path):
    screen, report = bench_script("screen"), bench_script("report")
    a = ablate_folder(tmp_path, "a", [0.20, 0.18])
    b = ablate_folder(tmp_path, "b", [0.15, 0.16])
    record = screen.screen([f"default={a}", f"pair_warp=both={b}"])
    assert [v["name"] for v in record["variants"]] == ["default", "pair_warp=both"]
    assert [r["steps"] for r in record["variants"][1]["runs"]] == [2000, 2001]
    text, = report.render_screen([record])
    rows = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if line.startswith("| ")}
    assert "0.190 ± 0.010 (0.200, 0.180)" in rows["default"]
    assert "0.155 ± 0.005 (0.150, 0.160)" in rows["pair_warp=both"]
    assert "0.0155 ± 0.0005 (0.0150, 0.0160)" in rows["pair_warp=both"]
    assert "savo ablate --out a" in text


def test_folders_of_other_seeds_or_budgets_are_refused_by_name(bench_script, tmp_path):
    screen = bench_script("screen")
    a = ablate_folder(tmp_path, "a", [0.20, 0.18])
    c = ablate_folder(tmp_path, "c", [0.15], seeds=(0,))
    with pytest.raises(ValueError, match=r"variant 'other' holds seeds \[0\], the first variant \[0, 1\]"):
        screen.screen([f"default={a}", f"other={c}"])
    d = ablate_folder(tmp_path, "d", [0.15], minutes=60.0)
    with pytest.raises(ValueError, match=r"d/ablation.json: its minutes differ"):
        screen.screen([f"default={c}", f"other={d}"])
    with pytest.raises(ValueError, match="no ablation.json"):
        screen.screen([f"default={tmp_path / 'missing'}"])


def test_a_variant_trained_one_seed_per_folder_reads_as_one_of_two_seeds(bench_script, tmp_path):
    screen, report = bench_script("screen"), bench_script("report")
    a = ablate_folder(tmp_path, "a", [0.20, 0.18])
    b0 = ablate_folder(tmp_path, "b0", [0.15], seeds=(0,))
    b1 = ablate_folder(tmp_path, "b1", [0.16], seeds=(1,))
    record = screen.screen([f"default={a}", f"pair_warp=both={b1},{b0}"])
    assert record["seeds"] == [0, 1]
    both = record["variants"][1]
    assert [r["seed"] for r in both["runs"]] == [0, 1] and both["command"] == "savo ablate --out b1"
    text, = report.render_screen([record])
    assert "0.155 ± 0.005 (0.150, 0.160)" in text and "run once per seed" in text
    with pytest.raises(ValueError, match="seed 0 is in two of the folders of variant 'twice'"):
        screen.screen([f"default={a}", f"twice={b0},{b0}"])
