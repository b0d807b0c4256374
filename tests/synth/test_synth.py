"""savo.synth: render short drives, write them, read them back through savo.kitti only, check the ground truth.

Frames are 416x128, KITTI's training size: there the world's finest textures
(window frames, paving joints, bricks) span a few pixels, so a bilinear warp
with the exact depth and pose reproduces a frame to within the sensor noise.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from savo import kitti
from savo.errors import SavoError
from savo.synth import gt_flow, render_drive, synthesize

SIZE = (416, 128)
FRAMES = 6
SEED = 3
NOISE_MEDIAN = 1.08     # median over pixels of |n1 - n2| averaged over 3 channels, n ~ N(0, 1) grey level


@pytest.fixture(scope="module")
def raw_root(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth_raw")
    synthesize(out, "raw", drives=1, frames=FRAMES, size=SIZE, seed=SEED, stereo=True, progress=False, masks=True)
    return out


@pytest.fixture(scope="module")
def odo_root(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth_odo")
    synthesize(out, "odometry", drives=1, frames=FRAMES, size=SIZE, seed=SEED, progress=False)
    return out


@pytest.fixture(scope="module")
def rendered():
    return render_drive(SEED, FRAMES, SIZE, drive=0, with_moving=True)


def _stream(root: Path, layout: str, camera: str) -> kitti.Stream:
    return next(s for s in kitti.discover(root, layout) if s.camera == camera)


def _depth_png(path: Path) -> np.ndarray:
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw is not None and raw.dtype == np.uint16
    return raw.astype(np.float64) / 256.0


def _edges(depth: np.ndarray) -> np.ndarray:
    """Pixels within one pixel of a depth discontinuity (silhouettes, where bilinear sampling mixes surfaces)."""
    d = depth.astype(np.float32)
    k = np.ones((3, 3), np.uint8)
    return (cv2.dilate(d, k) - cv2.erode(d, k)) > 0.05 * np.maximum(d, 1e-3)


def _warp_residual(img_t, img_t1, depth_t, depth_t1, T_w_t, T_w_t1, K, static_t=None, static_t1=None):
    """Independent inverse warp (numpy + cv2.remap): |warped - frame t| and |frame t+1 - frame t| (grey
    levels, mean of the channels) on the valid, visible pixels, and their share of the frame.

    Valid: depth > 0 (not sky), lands inside frame t+1, away from silhouettes in both frames, not
    occluded (the depth frame t+1 sees there matches the warped point's depth), and static in both
    frames where masks of the moving cars are given.
    """
    H, W = depth_t.shape
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    pts = np.stack([(u - K[0, 2]) / K[0, 0] * depth_t, (v - K[1, 2]) / K[1, 1] * depth_t, depth_t], -1)
    T = np.linalg.inv(T_w_t1) @ T_w_t
    q = pts @ T[:3, :3].T + T[:3, 3]
    z = q[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = K[0, 0] * q[..., 0] / z + K[0, 2]
        mv = K[1, 1] * q[..., 1] / z + K[1, 2]
    inside = (depth_t > 0) & (z > 0.1) & (mu >= 1) & (mu <= W - 2) & (mv >= 1) & (mv <= H - 2)
    mu_s, mv_s = np.where(inside, mu, 0).astype(np.float32), np.where(inside, mv, 0).astype(np.float32)
    seen = depth_t1[np.rint(mv_s).astype(int), np.rint(mu_s).astype(int)]
    edge_t1 = _edges(depth_t1)[np.rint(mv_s).astype(int), np.rint(mu_s).astype(int)]
    visible = inside & (np.abs(seen - z) < 0.03 * z) & ~_edges(depth_t) & ~edge_t1
    if static_t is not None:
        visible &= static_t & static_t1[np.rint(mv_s).astype(int), np.rint(mu_s).astype(int)]
    warped = cv2.remap(img_t1.astype(np.float32), mu_s, mv_s, cv2.INTER_LINEAR)
    diff_w = np.abs(warped - img_t.astype(np.float32)).mean(-1)[visible]
    diff_i = np.abs(img_t1.astype(np.float32) - img_t.astype(np.float32)).mean(-1)[visible]
    return diff_w, diff_i, visible.mean()


def _warp_errors(*args, **kwargs):
    """(mean warp error, mean identity error, visible share) of :func:`_warp_residual`."""
    diff_w, diff_i, frac = _warp_residual(*args, **kwargs)
    return diff_w.mean(), diff_i.mean(), frac


@pytest.mark.parametrize("layout", ["raw", "odometry"])
def test_warp_with_ground_truth_reproduces_frame(layout, raw_root, odo_root, rendered):
    """Written files only: images, depth PNGs and poses as savo.kitti reads them (moving cars masked)."""
    moving_px = rendered[4]
    root = raw_root if layout == "raw" else odo_root
    cam = "image_02" if layout == "raw" else "image_2"
    s = _stream(root, layout, cam)
    poses = kitti.stream_poses(s)
    K = kitti.stream_intrinsics(s)
    assert kitti.stream_image_size(s) == SIZE and len(s) == FRAMES
    depth_dir = (s.calib_path / s.sequence / "depth_02" / "data") if layout == "raw" else (
        s.root / "sequences" / s.sequence / "depth_2")
    moving = [t for t in range(FRAMES - 1) if np.linalg.norm(poses[t + 1][:3, 3] - poses[t][:3, 3]) > 0.2]
    assert moving, "the test drive should move"
    for t in moving[:3]:
        img_t, img_t1 = kitti.read_image(s.image_paths[t]), kitti.read_image(s.image_paths[t + 1])
        d_t = _depth_png(depth_dir / s.image_paths[t].name)
        d_t1 = _depth_png(depth_dir / s.image_paths[t + 1].name)
        mae_w, mae_i, frac = _warp_errors(img_t, img_t1, d_t, d_t1, poses[t], poses[t + 1], K,
                                          ~moving_px[t], ~moving_px[t + 1])
        print(f"{layout} frame {t}: warp MAE {mae_w:.2f}, identity MAE {mae_i:.2f}, visible {frac:.2f}")
        assert frac > 0.25
        assert mae_w < 2.0 and mae_w < 0.25 * mae_i


def test_moving_masks_are_written_beside_the_depth(raw_root, rendered):
    moving = rendered[4]
    drive = raw_root / "2011_09_26" / "2011_09_26_drive_0001_sync"
    for t in range(FRAMES):
        mask = cv2.imread(str(drive / "moving_02" / "data" / f"{t:010d}.png"), cv2.IMREAD_UNCHANGED)
        assert mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 255}
        np.testing.assert_array_equal(mask == 255, moving[t])
    stamps = kitti.read_timestamps(drive / "moving_02" / "timestamps.txt")
    np.testing.assert_array_equal(stamps, kitti.read_timestamps(drive / "image_02" / "timestamps.txt"))


def test_warp_explains_frame_within_sensor_noise_outside_moving_cars():
    """A pair with an oncoming car in view: outside it, the warp leaves only the sensor noise."""
    from savo.synth.drive import make_drive, render_frame
    from test_world import _car_in_view

    d = make_drive(1000, 0, 160, SIZE)
    k = _car_in_view(d, 160)
    assert k is not None
    T = d.poses(2)
    for noise, bound in ((False, 1.0), (True, 1.3 * NOISE_MEDIAN)):
        (a, da, ma), (b, db, mb) = (render_frame(d, i, T[i], 2, noise) for i in (k, k + 1))
        assert ma.sum() > 50
        static, diff_i, frac = _warp_residual(a, b, da.astype(float), db.astype(float), T[k], T[k + 1], d.K,
                                              ~ma, ~mb)
        cars, _, _ = _warp_residual(a, b, da.astype(float), db.astype(float), T[k], T[k + 1], d.K, ma,
                                    np.ones_like(mb))
        print(f"noise {noise}: median warp error {np.median(static):.2f} outside the cars "
              f"({np.median(cars):.2f} on them), identity {np.median(diff_i):.2f}, visible {frac:.2f}")
        assert frac > 0.4
        assert np.median(static) < bound                      # the typical pixel: within the sensor noise
        assert np.median(cars) > 3 * np.median(static)         # what the ego-motion cannot explain


def test_velodyne_depth_equals_rendered_depth(raw_root, rendered):
    _, depth, _, _, _ = rendered
    s = _stream(raw_root, "raw", "image_02")
    drive_dir = s.calib_path / s.sequence
    for t in (0, FRAMES - 1):
        pts = kitti.read_velodyne(drive_dir / "velodyne_points" / "data" / f"{t:010d}.bin")
        proj = kitti.velodyne_depth(pts, s.calib_path, cam=2, shape=(SIZE[1], SIZE[0]))
        hit = proj > 0
        assert hit.sum() == len(pts) > 500                       # one return per scanned pixel
        assert len(np.unique(np.nonzero(hit)[0])) > 20           # many beam rows
        np.testing.assert_allclose(proj[hit], depth[t][hit], rtol=2e-5, atol=1e-4)
        assert (depth[t][hit] > 0).all()                          # sky gives no return


def test_oxts_poses_match_rendered_poses(raw_root, rendered):
    _, _, T_w_c, _, _ = rendered
    expected = np.linalg.inv(T_w_c[0]) @ T_w_c
    got = kitti.stream_poses(_stream(raw_root, "raw", "image_02"))
    assert np.abs(got[:, :3, 3] - expected[:, :3, 3]).max() < 1e-4
    assert np.abs(got[:, :3, :3] - expected[:, :3, :3]).max() < 1e-7
    assert np.linalg.norm(expected[-1, :3, 3]) > 1.0


def test_right_camera_poses_and_baseline(raw_root):
    s2, s3 = _stream(raw_root, "raw", "image_02"), _stream(raw_root, "raw", "image_03")
    p2, p3 = kitti.stream_poses(s2), kitti.stream_poses(s3)
    _, _, T3, _ = render_drive(SEED, 3, SIZE, cam=3)
    np.testing.assert_allclose(p3[:3], np.linalg.inv(T3[0]) @ T3, atol=1e-4)
    c2c = kitti.read_cam_to_cam(s2.calib_path / "calib_cam_to_cam.txt")
    base = (c2c["P_rect_02"][0, 3] - c2c["P_rect_03"][0, 3]) / c2c["P_rect_02"][0, 0]
    assert base == pytest.approx(0.5327, abs=1e-3)             # KITTI's colour stereo baseline
    assert np.abs(p2[:, :3, :3] - p3[:, :3, :3]).max() < 1e-9   # rigid rig, same rotations


def test_odometry_poses_and_calib(odo_root, rendered):
    _, _, T_w_c, K, _ = rendered
    s = _stream(odo_root, "odometry", "image_2")
    np.testing.assert_allclose(kitti.stream_poses(s), np.linalg.inv(T_w_c[0]) @ T_w_c, atol=1e-8)
    np.testing.assert_allclose(kitti.stream_intrinsics(s), K, rtol=1e-9)
    np.testing.assert_allclose(kitti.stream_timestamps(s), np.arange(FRAMES) * 0.1, atol=1e-9)
    assert K[0, 0] == pytest.approx(721.5377 * SIZE[0] / 1242, rel=1e-6)


def test_images_match_render_and_look_like_a_street(raw_root, rendered):
    rgb, depth, _, _, _ = rendered
    s = _stream(raw_root, "raw", "image_02")
    assert np.array_equal(kitti.read_image(s.image_paths[0]), rgb[0])
    H = SIZE[1]
    sky = depth == 0
    assert sky.any() and not sky[:, H // 2:].any()           # sky (where the street opens) only above
    below = depth[:, -1]
    assert np.all((below > 1.0) & (below < 8.0))              # road a few metres ahead of the camera
    assert rgb.std() > 20                                       # textured, not flat colour


def test_gt_flow_hand_computed():
    K = np.array([[100.0, 0, 50], [0, 100.0, 20], [0, 0, 1]])
    depth = np.full((40, 100), 10.0, np.float32)
    depth[:, :10] = 0                                           # sky
    T0 = np.eye(4)
    T1 = np.eye(4)
    T1[0, 3] = 0.5                                              # camera moves 0.5 m to the right
    f = gt_flow(depth, T0, T1, K)
    assert f.shape == (40, 100, 2) and f.dtype == np.float32
    np.testing.assert_allclose(f[:, 10:, 0], -100 * 0.5 / 10, atol=1e-5)   # u' = u - fx * b / Z
    np.testing.assert_allclose(f[..., 1], 0, atol=1e-5)
    np.testing.assert_allclose(f[:, :10], 0, atol=1e-5)        # points at infinity do not move
    T2 = np.eye(4)
    T2[2, 3] = 1.0                                              # forward: expansion from the principal point
    g = gt_flow(depth, T0, T2, K)
    # pixel (90, 20): X = 4 m at Z = 10, after 1 m forward Z = 9 -> u' = 50 + 100 * 4 / 9
    assert g[20, 90, 0] == pytest.approx(50 + 400 / 9 - 90, abs=1e-4)


def _tree_hash(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_same_bytes(tmp_path):
    """Byte for byte, serially and with two worker processes (at a small size: nothing depends on it)."""
    args = dict(layout="raw", drives=1, frames=3, size=(208, 64), seed=SEED, stereo=True, progress=False, masks=True)
    synthesize(tmp_path / "first", **args)
    synthesize(tmp_path / "again", **args)
    a, b = _tree_hash(tmp_path / "first"), _tree_hash(tmp_path / "again")
    assert a == b and len(a) == 6 * 3 + 10                     # with moving-car masks (and their timestamps)
    assert not any(".partial" in k or k.endswith(".tmp") for k in a)
    synthesize(tmp_path / "parallel", **args, workers=2)
    assert _tree_hash(tmp_path / "parallel") == a
    synthesize(tmp_path / "other", **{**args, "frames": 1, "seed": SEED + 1, "stereo": False, "masks": False})
    name = "2011_09_26/2011_09_26_drive_0001_sync/image_02/data/0000000000.png"
    assert _tree_hash(tmp_path / "other")[name] != a[name]


@pytest.mark.parametrize("kwargs, word", [
    ({"size": (16, 8)}, "too small"),
    ({"frames": 0}, "no frame"),
    ({"drives": 0}, "no drive"),
    ({"layout": "tum"}, "layout"),
    ({"workers": 0}, "workers"),
])
def test_bad_options_write_nothing(tmp_path, kwargs, word):
    out = tmp_path / "out"
    args = dict(layout="raw", drives=1, frames=2, size=(64, 32), seed=0, progress=False)
    args.update(kwargs)
    with pytest.raises(SavoError, match=word):
        synthesize(out, **args)
    assert not out.exists()


def test_non_empty_folder_needs_overwrite(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(SavoError, match="not empty.*--overwrite"):
        synthesize(out, "odometry", drives=1, frames=2, size=(64, 32), progress=False)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    summary = synthesize(out, "odometry", drives=1, frames=2, size=(64, 32), overwrite=True, progress=False)
    assert not (out / "keep.txt").exists() and (out / "poses" / "00.txt").is_file()
    assert "00" in str(summary)


def test_cli_reports_bad_size(tmp_path, capsys):
    from savo.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["synth", "--out", str(tmp_path / "x"), "--size", "20x10", "--frames", "2"])
    assert exc.value.code == 2 and "too small" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    main(["synth", "--out", str(tmp_path / "y"), "--size", "64x32", "--frames", "2", "--layout", "odometry"])
    assert "wrote 1 synthetic odometry sequence" in capsys.readouterr().out
    assert (tmp_path / "y" / "sequences" / "00" / "image_2" / "000001.png").is_file()


def _projected(depth_t, T_w_t, T_w_t1, K):
    """Where each pixel of frame t lands in frame t+1 (second, independent implementation)."""
    H, W = depth_t.shape
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    pts = np.stack([(u - K[0, 2]) / K[0, 0] * depth_t, (v - K[1, 2]) / K[1, 1] * depth_t, depth_t, np.ones_like(u)], -1)
    q = pts @ (np.linalg.inv(T_w_t1) @ T_w_t).T
    return K[0, 0] * q[..., 0] / q[..., 2] + K[0, 2] - u, K[1, 1] * q[..., 1] / q[..., 2] + K[1, 2] - v


def test_gt_flow_matches_reprojection(rendered):
    _, depth, T, K, _ = rendered
    for t in (0, 4):
        d = depth[t].astype(np.float64)
        f = gt_flow(depth[t], T[t], T[t + 1], K)
        du, dv = _projected(d, T[t], T[t + 1], K)
        ok = d > 0
        np.testing.assert_allclose(f[..., 0][ok], du[ok], atol=1e-3)
        np.testing.assert_allclose(f[..., 1][ok], dv[ok], atol=1e-3)
        assert np.abs(f[..., 0][ok]).max() > 1.0                 # the camera moves


def test_stereo_pair_is_consistent(raw_root):
    """Warping image_03 into image_02 with image_02's depth and the written P_rect baselines."""
    s2, s3 = _stream(raw_root, "raw", "image_02"), _stream(raw_root, "raw", "image_03")
    c2c = kitti.read_cam_to_cam(s2.calib_path / "calib_cam_to_cam.txt")
    P2, P3 = c2c["P_rect_02"], c2c["P_rect_03"]
    K = P2[:, :3]
    T_c3_c2 = np.eye(4)
    T_c3_c2[:3, 3] = np.linalg.solve(K, P3[:, 3]) - np.linalg.solve(K, P2[:, 3])
    d2 = _depth_png(s2.calib_path / s2.sequence / "depth_02" / "data" / "0000000000.png")
    _, d3, _, _ = render_drive(SEED, 1, SIZE, cam=3)
    mae_w, mae_i, frac = _warp_errors(kitti.read_image(s2.image_paths[0]), kitti.read_image(s3.image_paths[0]),
                                      d2, d3[0].astype(np.float64), np.eye(4), np.linalg.inv(T_c3_c2), K)
    print(f"stereo: warp MAE {mae_w:.2f}, identity MAE {mae_i:.2f}, visible {frac:.2f}")
    assert frac > 0.1 and mae_w < 2.0 and mae_w < 0.25 * mae_i


def test_failed_drive_leaves_no_partial_folder(tmp_path, monkeypatch):
    import savo.synth.write as w

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(w.kitti, "write_velodyne", boom)
    with pytest.raises(RuntimeError):
        synthesize(tmp_path / "out", "raw", drives=1, frames=2, size=(64, 32), progress=False)
    assert not list((tmp_path / "out").rglob("*_sync*"))


def test_oxts_velocities_agree_with_positions(raw_root):
    s = _stream(raw_root, "raw", "image_02")
    data = s.calib_path / s.sequence / "oxts" / "data"
    packets = [kitti.read_oxts(data / f"{t:010d}.txt") for t in range(FRAMES)]
    T = kitti.oxts_to_poses(packets)
    speed = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) / 0.1     # m/s between packets
    vf = np.array([p["vf"] for p in packets])
    np.testing.assert_allclose(vf[1:-1], 0.5 * (speed[:-1] + speed[1:]), rtol=0.02, atol=0.05)
    assert all(abs(p["roll"]) < 0.06 and abs(p["pitch"]) < 0.06 for p in packets)   # slopes up to 3 %
    assert all(p["az"] == pytest.approx(9.81, abs=0.5) for p in packets)            # gravity on the up axis
    stamps = kitti.read_timestamps(data.parent / "timestamps.txt")
    np.testing.assert_allclose(np.diff(stamps), 0.1, atol=1e-3)
