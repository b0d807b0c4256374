"""Depth metrics on hand-computed arrays, crops, split files and velodyne ground truth."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from savo.errors import SavoError
from savo.eval import depth as D


def test_depth_errors_hand_case():
    gt = np.array([1.0, 2.0, 4.0, 10.0])
    pred = np.array([2.0, 2.0, 3.0, 10.5])
    e = D.depth_errors(gt, pred)
    # |diff| = 1, 0, 1, 0.5 ; ratios max(gt/pred, pred/gt) = 2, 1, 4/3, 1.05
    assert e["abs_diff"] == pytest.approx(2.5 / 4)
    assert e["abs_rel"] == pytest.approx((1 + 0 + 0.25 + 0.05) / 4)
    assert e["sq_rel"] == pytest.approx((1 + 0 + 0.25 + 0.025) / 4)
    assert e["rmse"] == pytest.approx(math.sqrt(2.25 / 4))
    logs = [math.log(0.5), 0.0, math.log(4 / 3), math.log(10 / 10.5)]
    assert e["rmse_log"] == pytest.approx(math.sqrt(sum(v * v for v in logs) / 4))
    assert (e["a1"], e["a2"], e["a3"]) == pytest.approx((0.5, 0.75, 0.75))


def test_depth_errors_bad_input():
    with pytest.raises(SavoError, match="1-D"):
        D.depth_errors(np.ones(3), np.ones(4))
    with pytest.raises(SavoError, match="zero or negative"):
        D.depth_errors(np.array([1.0, 0.0]), np.ones(2))


def test_garg_crop_bounds():
    mask = D.crop_mask((375, 1242), "garg")
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    # 0.40810811·375 = 153.04, 0.99189189·375 = 371.96, 0.03594771·1242 = 44.65, 0.96405229·1242 = 1197.35
    assert (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1) == (153, 371, 44, 1197)
    assert mask.sum() == (371 - 153) * (1197 - 44)
    eig = D.eigen_crop_mask((375, 1242))
    assert np.flatnonzero(eig.any(axis=1))[0] == 124  # 0.3324324·375 = 124.66


def test_gt_as_prediction_and_median_scaling():
    rng = np.random.default_rng(0)
    gts = []
    for _ in range(3):
        g = rng.uniform(2, 90, size=(60, 200))
        g[rng.random(g.shape) < 0.7] = 0.0  # sparse, like LiDAR
        gts.append(g)
    r = D.evaluate_depth_maps(gts, gts)
    for k in ("abs_diff", "abs_rel", "sq_rel", "rmse", "rmse_log"):
        assert r[k] == pytest.approx(0.0, abs=1e-6)
    assert (r["a1"], r["images"], r["scale_median"]) == (1.0, 3, pytest.approx(1.0))
    # a prediction off by a different factor per image: median scaling removes it
    preds = [np.where(g > 0, g, 30.0) * f for g, f in zip(gts, (0.5, 2.0, 4.0))]
    r = D.evaluate_depth_maps(gts, preds)
    assert r["abs_rel"] == pytest.approx(0.0, abs=1e-6)
    assert r["scale_median"] == pytest.approx(0.5)
    assert r["scale_std"] == pytest.approx(np.std([4.0, 1.0, 0.5]))
    # without median scaling the errors are those of the raw factors (image 1: pred = 0.5 gt → abs_rel 0.5)
    raw = D.evaluate_depth_maps(gts[:1], preds[:1], median_scaling=False)
    assert raw["abs_rel"] == pytest.approx(0.5, rel=1e-6)


def test_prediction_is_resized_to_gt():
    x = np.linspace(5, 50, 400)
    gt = np.tile(x, (100, 1))
    pred = np.tile(np.linspace(5, 50, 200), (50, 1))  # half size, same ramp
    r = D.evaluate_depth_maps([gt], [pred], crop="none", median_scaling=False)
    assert r["abs_rel"] < 0.01 and r["a1"] == 1.0


def test_split_file_formats(tmp_path):
    f = tmp_path / "paths.txt"
    f.write_text("2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png\n\n"
                 "2011_09_26/2011_09_26_drive_0002_sync/image_03/data/0000000070.jpg x/y\n")
    got = [(e.folder, e.frame, e.camera, e.line) for e in D.parse_split_file(f)]
    assert got == [("2011_09_26/2011_09_26_drive_0002_sync", 69, "image_02", 1),
                   ("2011_09_26/2011_09_26_drive_0002_sync", 70, "image_03", 3)]
    g = tmp_path / "md2.txt"
    g.write_text("2011_09_26/2011_09_26_drive_0002_sync 69 l\n2011_09_26/2011_09_26_drive_0002_sync 70 r\n")
    got = [(e.folder, e.frame, e.camera) for e in D.parse_split_file(g)]
    assert got == [("2011_09_26/2011_09_26_drive_0002_sync", 69, "image_02"),
                   ("2011_09_26/2011_09_26_drive_0002_sync", 70, "image_03")]
    bad = tmp_path / "bad.txt"
    bad.write_text("2011_09_26/2011_09_26_drive_0002_sync 69 l\n2011_09_26/2011_09_26_drive_0002_sync 70 x\n")
    with pytest.raises(SavoError, match=r"bad.txt, line 2: side 'x'"):
        D.parse_split_file(bad)
    bad.write_text("hello.png\n")
    with pytest.raises(SavoError, match=r"bad.txt, line 1: 'hello.png' is not a raw image path"):
        D.parse_split_file(bad)


def _raw_frame(root, raw_calib, frame: int, scan: np.ndarray) -> None:
    """A one-frame raw drive with real calibration, a blank image and the given scan."""
    from savo.kitti import write_png, write_velodyne

    date = root / "2011_09_26"
    date.mkdir(parents=True, exist_ok=True)
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
        shutil.copy(raw_calib / name, date / name)
    drive = date / "2011_09_26_drive_0001_sync"
    (drive / "image_02" / "data").mkdir(parents=True, exist_ok=True)
    (drive / "velodyne_points" / "data").mkdir(parents=True, exist_ok=True)
    write_png(drive / "image_02" / "data" / f"{frame:010d}.png", np.zeros((375, 1242, 3), np.uint8))
    write_velodyne(drive / "velodyne_points" / "data" / f"{frame:010d}.bin", scan)


def test_ground_truth_and_missing_frames(tmp_path, raw_calib):
    from savo.kitti import read_velo_to_cam

    root = tmp_path / "raw"
    point = np.array([[12.0, 0.5, -0.3, 1.0]], np.float32)  # 12 m ahead of the LiDAR
    _raw_frame(root, raw_calib, 5, point)
    split = tmp_path / "split.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0001_sync 5 l\n")
    entries = D.parse_split_file(split)
    D.check_split_frames(root, entries, split)
    gt = D.depth_ground_truth(root, entries[0])
    assert gt.shape == (375, 1242) and np.count_nonzero(gt) == 1
    z_cam0 = (read_velo_to_cam(raw_calib / "calib_velo_to_cam.txt") @ point[0].astype(float))[2]
    assert gt.max() == pytest.approx(z_cam0, abs=0.05)  # rectification barely changes z
    split.write_text("2011_09_26/2011_09_26_drive_0001_sync 5 l\n2011_09_26/2011_09_26_drive_0001_sync 6 l\n")
    with pytest.raises(SavoError, match=r"split.txt, line 2: frame 6 of .* does not exist"):
        D.check_split_frames(root, D.parse_split_file(split), split)


def test_depth_protocol_gt_as_prediction(tmp_path, raw_calib):
    import json

    from savo.eval.run import run_depth_eval

    rng = np.random.default_rng(0)
    scan = np.concatenate([rng.uniform([5, -8, -1.5], [60, 8, 1.0], (4000, 3)), np.ones((4000, 1))], 1)
    root = tmp_path / "raw"
    _raw_frame(root, raw_calib, 0, scan.astype(np.float32))
    split = tmp_path / "split.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0001_sync/image_02/data/0000000000.png\n")
    entry = D.parse_split_file(split)[0]
    gt = D.depth_ground_truth(root, entry)
    assert np.count_nonzero(gt[D.crop_mask(gt.shape)]) > 100
    seen = []

    def predict(path):
        seen.append(path)
        return np.where(gt > 0, gt, 20.0) * 3.0  # right up to scale

    result = run_depth_eval(root, split, predict, tmp_path / "out")
    assert seen == [entry.image_path(root)]
    assert result["abs_rel"] == pytest.approx(0.0, abs=1e-6) and result["a1"] == 1.0
    assert result["scale_median"] == pytest.approx(1 / 3)
    saved = json.loads((tmp_path / "out" / "depth.json").read_text())
    assert set(D.DEPTH_KEYS) <= set(saved) and saved["images"] == 1
    scored = gt[(gt > 1e-3) & (gt < 80) & D.crop_mask(gt.shape)]
    near = float(np.mean(scored < 5.0))
    assert near > 0
    assert [b["pixels"] for b in saved["by_depth"]][0] == pytest.approx(near)
    assert [b["abs_rel"] for b in saved["by_depth"]] == pytest.approx([0.0] * 5, abs=1e-6)
    from savo.eval.run import format_depth_bands

    table = format_depth_bands(result, "gt")
    assert "| Abs Rel by true depth | 0–5 m | 5–10 m | 10–20 m | 20–40 m | 40–80 m |" in table
    assert f"| gt | 0.0000 ({near:.0%} / " in table


def test_rank_correlation_matches_scipy_with_ties_and_is_scale_free():
    from scipy.stats import spearmanr

    from savo.eval.depth import mean_rank_correlation, rank_correlation

    rng = np.random.default_rng(0)
    gt = rng.uniform(2, 60, 500)
    pred = np.round(gt + rng.normal(0, 8, 500), 0)  # rounding makes ties
    assert rank_correlation(gt, pred) == pytest.approx(spearmanr(gt, pred).statistic, abs=1e-12)
    assert rank_correlation(gt, 3.0 / gt) == pytest.approx(-1.0)       # near predicted far
    assert rank_correlation(gt, np.sqrt(gt) * 7) == pytest.approx(1.0)  # any monotone map
    assert rank_correlation(gt, np.full(500, 4.0)) == 0.0                # a constant map
    maps = [gt.reshape(20, 25), (1.0 / gt).reshape(20, 25)]
    assert mean_rank_correlation(maps, [m * 2 for m in maps]) == pytest.approx(1.0)


def test_median_scaling_ignores_outliers_and_the_cap_applies_after_scaling():
    # 100 pixels of 5..50 m; the prediction is half the truth, except the 10 farthest pixels, predicted at 60 m
    # (below the 80 m cap before scaling, 120 m after it). Those 10 keep the order of the depths, so the median
    # ratio is exactly 2 while the mean ratio is not.
    gt = np.linspace(5.0, 50.0, 100).reshape(10, 10)
    pred = gt / 2.0
    far = gt >= np.sort(gt.ravel())[-10]
    pred[far] = 60.0
    assert np.median(gt) / np.median(pred) == pytest.approx(2.0)
    assert abs(np.mean(gt) / np.mean(pred) - 2.0) > 0.2  # a mean-scaling implementation would differ
    r = D.evaluate_depth_maps([gt], [pred], crop="none", max_depth=80.0)
    assert r["scale_median"] == pytest.approx(2.0)
    scaled = np.where(far, 80.0, gt)  # 60 m × 2 = 120 m, capped at 80 m; everything else exact
    assert r["abs_rel"] == pytest.approx(np.mean(np.abs(gt - scaled) / gt), rel=1e-12)
    assert r["rmse"] == pytest.approx(np.sqrt(np.mean((gt - scaled) ** 2)), rel=1e-12)
    assert r["a1"] == pytest.approx(0.9)  # the capped pixels are more than 1.25× off (80 / 50 = 1.6)


def test_abs_rel_by_depth_hand_case_weighs_each_image_equally():
    gts = [np.array([[2.0, 8.0], [20.0, 50.0]]), np.array([[3.0, 30.0]])]
    preds = [np.array([[3.0, 8.0], [10.0, 50.0]]), np.array([[6.0, 30.0]])]
    bands = D.abs_rel_by_depth(gts, preds, edges=(0, 5, 10, 40, 80), crop="none", median_scaling=False)
    # image 1: relative errors 0.5, 0, 0.5, 0 at a weight of 1/4 each; image 2: 1, 0 at 1/2 each
    assert [b["lo"] for b in bands] == [0, 5, 10, 40]
    assert [b["pixels"] for b in bands] == pytest.approx([0.375, 0.125, 0.375, 0.125])
    assert [b["abs_rel_part"] for b in bands] == pytest.approx([0.3125, 0.0, 0.0625, 0.0])
    assert [b["abs_rel"] for b in bands] == pytest.approx([0.3125 / 0.375, 0.0, 0.0625 / 0.375, 0.0])
    assert [b["share"] for b in bands] == pytest.approx([0.3125 / 0.375, 0.0, 0.0625 / 0.375, 0.0])
    total = D.evaluate_depth_maps(gts, preds, crop="none", median_scaling=False)["abs_rel"]
    assert total == pytest.approx(0.375)


def test_abs_rel_by_depth_parts_sum_to_the_protocols_abs_rel():
    rng = np.random.default_rng(3)
    gts = [rng.uniform(1.0, 90.0, size=(48, 96)) for _ in range(3)]
    gts[0][:5] = 0.0  # no return
    preds = [rng.uniform(0.5, 40.0, size=(24, 48)) for _ in range(3)]
    bands = D.abs_rel_by_depth(gts, preds)
    assert sum(b["abs_rel_part"] for b in bands) == pytest.approx(D.evaluate_depth_maps(gts, preds)["abs_rel"])
    assert sum(b["pixels"] for b in bands) == pytest.approx(1.0)
    assert sum(b["share"] for b in bands) == pytest.approx(1.0)
    empty = D.abs_rel_by_depth(gts, preds, edges=(0, 80, 100))[1]
    assert empty["pixels"] == 0.0 and np.isnan(empty["abs_rel"])
    with pytest.raises(SavoError, match="increasing"):
        D.abs_rel_by_depth(gts, preds, edges=(0, 10, 5))
