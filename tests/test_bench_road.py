"""bench/road.py: the road plane's depth by hand and against the renderer, its agreement with real KITTI
poses on the scale of the motion, its table, and its bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

# asymmetric on purpose: fx != fy, principal point off the centre
K = np.array([[60.0, 0.0, 70.3], [0.0, 95.0, 20.7], [0.0, 0.0, 1.0]])
SIZE = (128, 64)


def test_plane_depth_by_hand(bench_script):
    road = bench_script("road")
    depth = road.plane_depth(K, (0.0, 0.0, 1.65), SIZE).numpy()
    # pixel (u, v): the ray (x, y, 1) with y = (v − cy) / fy meets the level road y·Z = 1.65 at Z = 1.65 / y
    for u, v in ((70, 50), (3, 63), (120, 30)):
        y = (v - K[1, 2]) / K[1, 1]
        assert depth[v, u] == pytest.approx(1.65 / y, rel=1e-9)
    assert (depth[:20] == 0).all()                      # at and above the horizon (cy = 20.7): no road
    pitched = road.plane_depth(K, (math.radians(2.0), 0.0, 1.65), SIZE).numpy()
    # pitch p: the normal (0, cos p, −sin p); Z = h / (y cos p − sin p) — the road seen farther (camera pitched up)
    y = (50 - K[1, 2]) / K[1, 1]
    p = math.radians(2.0)
    assert pitched[50, 70] == pytest.approx(1.65 / (y * math.cos(p) - math.sin(p)), rel=1e-9)
    assert pitched[50, 70] > depth[50, 70]
    rolled = road.plane_depth(K, (0.0, math.radians(3.0), 1.65), SIZE).numpy()
    r = math.radians(3.0)   # roll r: the normal (−sin r, cos r, 0); Z = h / (−x sin r + y cos r)
    for u in (10, 120):
        x = (u - K[0, 2]) / K[0, 0]
        assert rolled[50, u] == pytest.approx(1.65 / (-x * math.sin(r) + y * math.cos(r)), rel=1e-9)
    assert rolled[50, 120] > depth[50, 120] and rolled[50, 10] < depth[50, 10]   # the road falls away to the right


def test_plane_depth_is_differentiable_in_float64(bench_script):
    road = bench_script("road")
    params = torch.tensor([[0.01, -0.02, 1.6]], dtype=torch.float64, requires_grad=True)
    f = lambda p: road.plane_depth(K, p, (16, 12))[:, 8:]   # noqa: E731 — rows below the horizon
    assert torch.autograd.gradcheck(f, (params,), eps=1e-6, atol=1e-6)


def test_lane_region_holds_the_lane_ahead_within_its_bounds(bench_script):
    road = bench_script("road")
    region = road.lane_region(K, SIZE, zmax=10.0, xmax=1.5).numpy().astype(bool)
    depth = road.plane_depth(K, (0.0, 0.0, 1.65), SIZE).numpy()
    x = depth * (np.arange(SIZE[0])[None] - K[0, 2]) / K[0, 0]
    assert region.any()
    assert (depth[region] <= 10.0).all() and (depth[region] > 0).all() and (np.abs(x[region]) <= 1.5).all()
    inner = (depth > 0) & (depth < 9.0) & (np.abs(x) < 1.0)
    assert inner.any() and region[inner].all()


def test_the_plane_is_the_renderers_road(bench_script):
    """On a rendered drive the plane 1.65 m below the camera, with its fitted attitude, is the renderer's road:
    the figures with the plane's depth agree with those with the renderer's true depth on the road pixels."""
    road = bench_script("road")
    gray, Kd, poses, moving, depth = road.synthetic_drive(1000, 0, 12, SIZE, 3)
    torch.set_num_threads(1)
    plane, true = road.road_figures(gray, Kd, poses, zmax=10.0, xmax=1.5, min_step=0.1, turn=1.0, iters=60,
                                    moving=moving, true_depth=depth)
    assert plane["pairs"] == true["pairs"] == 11
    # the fitted planes' depth is the rendered depth of the lane ahead (the photometric fit against the geometry),
    # to within the tolerance the script calls road (the roll of a 3 m wide lane is weakly seen: about 1° off)
    rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    region = road.lane_region(Kd, SIZE, 10.0, 1.5)
    planes = road.fit_planes(gray, Kd, rel, region[None, None].expand(len(rel), 1, SIZE[1], SIZE[0]), 60)
    fitted = road.plane_depth(Kd, planes, SIZE).numpy()
    lane = (region.numpy() > 0)[None] & (depth[1:] > 0) & ~moving[1:]
    assert np.median(np.abs(fitted[lane] / depth[1:][lane] - 1)) < road.ROAD_TOLERANCE
    assert true["pixels_per_pair"] > 0.8 * plane["pixels_per_pair"]       # the lane ahead is road
    assert plane["floor"] == pytest.approx(true["floor"], rel=0.05)
    assert plane["raise_pct"] == pytest.approx(true["raise_pct"], rel=0.2) and plane["raise_pct"] > 5
    assert plane["brightness_change_pct"] < 1.5                           # a noisy, mildly exposed render
    assert plane["floor"] < 0.5 * plane["zero_motion"]


def test_real_kitti_poses_and_the_road_plane_agree_on_the_scale(bench_script):
    """The two real snippets in tests/data: with the road 1.65 m below the camera (KITTI's camera height) and
    the K of the resized frames, the ground-truth translation is where the lane's warp error is least along
    its own scale: 0.9x or 1.1x of it (for a plane, the same as a camera height about 10 % off) explains
    the lane clearly worse."""
    road = bench_script("road")
    torch.set_num_threads(1)
    sequences = road.kitti_sequences(road.DEFAULT_KITTI, SIZE)
    assert [name for name, *_ in sequences] == ["KITTI s1 image_0", "KITTI s2 image_0"]
    for name, gray, Kk, poses in sequences:
        rel = np.linalg.inv(poses[:-1]) @ poses[1:]
        region = road.lane_region(Kk, SIZE, 10.0, 1.5)[None, None].expand(len(rel), 1, SIZE[1], SIZE[0])
        depth = road.plane_depth(Kk, road.fit_planes(gray, Kk, rel, region, 80), SIZE).float()[:, None]
        l1 = {}
        for scale in (0.9, 1.0, 1.1):
            T = rel.copy()
            T[:, :3, 3] *= scale
            err, valid, _ = road._warp(gray, depth, T, Kk)
            l1[scale] = float((err * valid * region).sum() / (valid * region).sum())
        assert l1[0.9] > 1.05 * l1[1.0] and l1[1.1] > 1.05 * l1[1.0], (name, l1)


def test_the_table_has_a_row_for_each_kitti_snippet(bench_script, capsys, tmp_path):
    road = bench_script("road")
    out_dir = tmp_path / "road"
    assert road.main(["--drives", "", "--iters", "40", "--threads", "1", "--min-step", "0.5", "--out", str(out_dir)]) == 0
    out = capsys.readouterr().out
    assert (out_dir / "road.md").read_text().strip() in out and (out_dir / "road.png").stat().st_size > 0
    saved = json.loads((out_dir / "road.json").read_text())["rows"]
    assert [r["frames"] for r in saved] == ["KITTI s1 image_0", "KITTI s2 image_0"]
    for r in saved:   # the curve: zero at the true pose, and the ±1° points average to the table's raise
        c = r["curve"]
        assert c["sideways"][c["degrees"].index(0.0)] == pytest.approx(0.0, abs=1e-6)
        one = [c[k][c["degrees"].index(d)] for k in ("sideways", "vertical") for d in (-1.0, 1.0)]
        assert np.mean(one) == pytest.approx(r["raise_pct"], abs=0.5)
        v = dict(zip(c["degrees"], c["vertical"]))   # the road ahead pins the direction vertically on real KITTI
        assert v[-3.0] > v[-1.0] > 0 and v[3.0] > v[1.0] > 0, v
    header = next(line for line in out.splitlines() if line.startswith("| frames"))
    rows = [line for line in out.splitlines() if line.startswith("| KITTI")]
    assert len(rows) == 2 and all(row.count("|") == header.count("|") for row in rows)
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1] == "plane" and int(cells[2]) == 20
        assert float(cells[9].split()[0]) > 0            # turning the translation raises the lane's error, per cent


def test_bad_input_is_one_sentence_and_exit_2(bench_script, tmp_path, capsys):
    road = bench_script("road")
    assert road.main(["--size", "128by64", "--drives", "", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bench/road.py: error: --size") and err.count("\n") == 1
    assert road.main(["--kitti-root", str(tmp_path), "--drives", "", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path) in err and err.count("\n") == 1 and not (tmp_path / "o").exists()


def test_the_turns_are_left_right_down_up_in_the_camera_frame(bench_script):
    """bench/ceiling.py's ``turned`` (which road.py's curve labels read): for a forward step, by hand."""
    road = bench_script("road")
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]   # a rotation, which the turns keep
    T[:3, 3] = (0.0, 0.0, 2.0)                                         # 2 m forward, camera z
    a = math.radians(30.0)
    expected = {"left": (-1, 0), "right": (1, 0), "down": (0, 1), "up": (0, -1)}   # (x right, y down)
    for out, (x, y) in zip(road._ceiling().turned(T, 30.0), expected.values()):
        np.testing.assert_allclose(out[:3, 3], 2.0 * np.array([math.sin(a) * x, math.sin(a) * y, math.cos(a)]),
                                   atol=1e-12)
        np.testing.assert_array_equal(out[:3, :3], T[:3, :3])
