"""bench/gpu.py runs (tiny, on the CPU) and writes the JSON the GPU run will write; no GPU is a sentence."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")


def test_tiny_cpu_run_writes_every_figure(tmp_path, capsys, one_torch_thread, bench_script):
    out = tmp_path / "gpu.json"
    assert bench_script("gpu").main(["--device", "cpu", "--tiny", "--threads", "1", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    for key in ("device", "device_name", "torch", "size", "width_mult", "threads", "seconds", "load_before", "rows"):
        assert key in result, key
    assert result["device"] == "cpu" and result["size"] == "64x32" and result["threads"] == 1
    rows = result["rows"]
    assert sorted((r["preset"], r["batch"], r["amp"]) for r in rows) == [
        ("full", 2, False), ("full", 2, True), ("sfmlearner", 2, False), ("sfmlearner", 2, True)]
    for r in rows:
        assert r["oom"] is False and r["amp_effective"] is False  # savo's autocast is CUDA-only
        assert r["s_per_step"] > 0 and r["peak_mib"] > 0 and r["steps"] == 2
        assert r["images_per_s"] == pytest.approx(r["batch"] * r["seq_len"] / r["s_per_step"])
    assert {r["seq_len"] for r in rows} == {3}
    printed = capsys.readouterr().out
    header, rule, row = [line for line in printed.splitlines() if line.startswith("|")]
    assert header.count("|") == rule.count("|") == row.count("|") and "sfmlearner b2 img/s" in header


@pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is here")
def test_cuda_without_a_gpu_is_one_sentence_and_exit_2(tmp_path, capsys, bench_script):
    assert bench_script("gpu").main(["--device", "cuda", "--tiny", "--out", str(tmp_path / "g.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bench/gpu.py: error: --device cuda") and err.count("\n") == 1
    assert not (tmp_path / "g.json").exists()
