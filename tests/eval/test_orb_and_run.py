"""The ORB baseline on the real KITTI odometry snippets, and `savo eval` end to end."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from savo.eval import pose as P
from savo.eval.run import compare, evaluate_sequence, find_sequence, orb_baseline, zero_motion


def _gt(snippet, seq):
    """Ground truth read independently of savo.kitti (12 numbers a row)."""
    return np.loadtxt(snippet / "poses" / f"{seq}.txt").reshape(-1, 3, 4)


@pytest.fixture(scope="module")
def orb_runs(odometry_snippet, tmp_path_factory):
    """ORB and zero-motion results of s1 and s2 (each ORB run takes a few seconds)."""
    runs = {}
    for seq in ("s1", "s2"):
        stream = find_sequence(odometry_snippet, seq)
        out = tmp_path_factory.mktemp(f"eval_{seq}")
        orb = evaluate_sequence(stream, orb_baseline, "orb", out / "orb", "sim3", (5, 10, 15))
        zero = evaluate_sequence(stream, zero_motion, "zero", out / "zero", "sim3", (5, 10, 15))
        runs[seq] = (orb, zero, out)
    return runs


@pytest.mark.parametrize("seq", ["s1", "s2"])
def test_orb_far_better_than_zero_motion(orb_runs, odometry_snippet, seq):
    orb, zero, out = orb_runs[seq]
    assert orb["frames"] == 21 and orb["camera"] == "image_0"
    assert orb["snippet_ate_mean"] < zero["snippet_ate_mean"] / 10
    assert orb["ate"] < zero["ate"] / 10
    assert orb["t_err"] < zero["t_err"] / 5
    assert orb["rpe_trans"] < zero["rpe_trans"] / 5
    # zero motion: every snippet's prediction is 0, so its error is |gt| / 5 per snippet (hand formula)
    gt = _gt(odometry_snippet, seq)
    rel = [np.linalg.norm((np.linalg.inv(P.check_trajectory(gt[i:i + 5])[0]) @ P.check_trajectory(gt[i:i + 5]))
                          [:, :3, 3]) / 5 for i in range(17)]
    assert zero["snippet_ate_mean"] == pytest.approx(np.mean(rel), rel=1e-6)
    # outputs: JSON with the documented keys, a KITTI pose file, a plot
    data = json.loads((out / "orb" / f"{seq}.json").read_text())
    for key in ("sequence", "method", "frames", "align", "ate", "snippet_ate_mean", "snippet_ate_std", "t_err",
                "r_err", "rpe_trans", "rpe_rot"):
        assert key in data
    assert data["sequence"] == seq and data["method"] == "orb"
    assert data["fallback_frames"] == [] and data["median_inliers"] > 50
    written = np.loadtxt(out / "orb" / f"pred_{seq}.txt").reshape(-1, 3, 4)
    assert written.shape == (21, 3, 4)
    # unit step length, no scale from the ground truth
    steps = np.linalg.norm(np.diff(written[:, :, 3], axis=0), axis=1)
    assert steps == pytest.approx(np.ones(20), abs=1e-6)
    assert (out / "orb" / f"trajectory_{seq}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list((out / "orb").glob(".*tmp"))


def test_orb_counts_frames_without_motion(odometry_snippet, tmp_path):
    from savo.eval.orb import orb_vo_run
    from savo.kitti import stream_intrinsics, write_png

    stream = find_sequence(odometry_snippet, "s1")
    paths = []
    for i, src in enumerate(stream.image_paths[:5]):
        paths.append(tmp_path / f"{i:06d}.png")
        shutil.copy(src, paths[-1])
    write_png(paths[3], np.zeros((370, 1226), np.uint8))  # a black frame: no features
    r = orb_vo_run(paths, stream_intrinsics(stream), progress=False)
    assert r.fallback_frames == (3, 4)  # into and out of the black frame
    assert np.allclose(np.linalg.inv(r.poses[2]) @ r.poses[3], np.linalg.inv(r.poses[1]) @ r.poses[2])


def test_orb_stands_still_at_repeated_frames(odometry_snippet, tmp_path):
    # A stop: the same frame three times. The camera did not move, so those steps must be the
    # identity (and must not crash the 5-point solver, whose matrix is undefined without parallax).
    from savo.eval.orb import orb_vo_run
    from savo.kitti import stream_intrinsics

    stream = find_sequence(odometry_snippet, "s1")
    order = [0, 1, 2, 2, 2, 3, 4]
    paths = []
    for i, k in enumerate(order):
        paths.append(tmp_path / f"{i:06d}.png")
        shutil.copy(stream.image_paths[k], paths[-1])
    r = orb_vo_run(paths, stream_intrinsics(stream), progress=False)
    assert r.still_frames == (3, 4) and r.fallback_frames == ()
    assert np.allclose(r.poses[3], r.poses[2]) and np.allclose(r.poses[4], r.poses[2])
    moved = np.linalg.inv(r.poses[4]) @ r.poses[5]
    assert np.linalg.norm(moved[:3, 3]) == pytest.approx(1.0) and moved[2, 3] > 0.9  # forward again


def test_compare_table(odometry_snippet):
    gt = _gt(odometry_snippet, "s2")
    table = compare(gt, {"gt": gt, "zero": np.tile(np.eye(4), (21, 1, 1))}, segment_lengths=(5, 10))
    lines = table.splitlines()
    assert lines[0].startswith("| method | ATE (m)") and len(lines) == 4
    assert lines[2].startswith("| gt | 0.0000 | 0.0000 |")
    assert lines[3].startswith("| zero |")


def _savo(argv, capsys):
    from savo.cli import main

    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = exc.code
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_cli_poses_file_gt_gives_zero(odometry_snippet, tmp_path, capsys):
    out = tmp_path / "res"
    code, text, _ = _savo(["eval", "--data-root", str(odometry_snippet), "--seq", "s2", "--poses",
                           str(odometry_snippet / "poses" / "s2.txt"), "--out", str(out), "--align", "se3"], capsys)
    assert code == 0, text
    data = json.loads((out / "s2.json").read_text())
    assert data["ate"] == pytest.approx(0.0, abs=1e-6) and data["snippet_ate_mean"] == pytest.approx(0.0, abs=1e-6)
    assert data["t_err"] is None and "shorter than the shortest segment" in data["kitti_note"]  # 20 m < 100 m
    assert "| poses:s2.txt | 0.0000 |" in text and "note:" in text


def test_cli_bad_input(odometry_snippet, tmp_path, capsys):
    root = str(odometry_snippet)
    code, _, err = _savo(["eval", "--data-root", root, "--seq", "09", "--method", "zero",
                          "--out", str(tmp_path)], capsys)
    assert code == 2 and "sequence '09' is missing (it has s1, s2)" in err
    short = tmp_path / "short.txt"
    short.write_text("\n".join((odometry_snippet / "poses" / "s1.txt").read_text().splitlines()[:20]) + "\n")
    code, _, err = _savo(["eval", "--data-root", root, "--seq", "s1", "--poses", str(short),
                          "--out", str(tmp_path)], capsys)
    assert code == 2 and "short.txt: holds 20 poses but sequence s1 has 21 frames" in err
    rows = np.loadtxt(odometry_snippet / "poses" / "s1.txt")
    rows[7, :3] *= 1.1  # first row of R scaled: not orthonormal
    skew = tmp_path / "skew.txt"
    np.savetxt(skew, rows, fmt="%.6e")
    code, _, err = _savo(["eval", "--data-root", root, "--seq", "s1", "--poses", str(skew),
                          "--out", str(tmp_path)], capsys)
    assert code == 2 and "Pose 7 of the pose file" in err and "skew.txt" in err
    code, _, err = _savo(["eval", "--data-root", root, "--seq", "s1", "--method", "orb", "--poses", str(skew)], capsys)
    assert code == 2 and "exactly one of" in err
    code, _, err = _savo(["eval", "--data-root", root, "--seq", "s1", "--method", "zero",
                          "--segment-lengths", "10,abc", "--out", str(tmp_path)], capsys)
    assert code == 2 and "--segment-lengths" in err
    assert not (tmp_path / "s1.json").exists()
    code, _, err = _savo(["eval", "--depth", "--data-root", root, "--split-file", str(short)], capsys)
    assert code == 2 and "--checkpoint" in err
