"""savo synth at 30 fps: the 10 fps drive sampled three times as often, its ground truth exact at every frame."""

from __future__ import annotations

import numpy as np
import pytest

from savo import kitti
from savo.errors import ConfigError
from savo.synth import synthesize
from savo.synth.drive import make_drive, render_frame

from test_synth import _warp_residual

SEED, DRIVE = 3, 0


def test_every_third_frame_at_30_fps_is_the_10_fps_frame():
    d10 = make_drive(SEED, DRIVE, 5, (96, 32))
    d30 = make_drive(SEED, DRIVE, 13, (96, 32), fps=30)
    assert len(d30.T_w_c2) == 13 and d30.subframes == 3
    np.testing.assert_array_equal(d30.T_w_c2[::3], d10.T_w_c2)
    np.testing.assert_array_equal(d30.exposure[::3], d10.exposure)
    for k, (rgb, depth, moving) in enumerate(d10.frames()):
        rgb30, depth30, moving30 = render_frame(d30, 3 * k, d30.T_w_c2[3 * k], 2)
        np.testing.assert_array_equal(rgb30, rgb)
        np.testing.assert_array_equal(depth30, depth)
        np.testing.assert_array_equal(moving30, moving)
    # the frames between are new views (their own sensor noise), not copies of a neighbour
    between = render_frame(d30, 1, d30.T_w_c2[1], 2)[0]
    assert not np.array_equal(between, render_frame(d30, 0, d30.T_w_c2[0], 2)[0])


def test_the_frames_between_lie_on_the_drive():
    """Camera positions at 30 fps split each 10 fps step into three near-equal steps along it."""
    d10 = make_drive(SEED, DRIVE, 12, (96, 32))
    d30 = make_drive(SEED, DRIVE, 34, (96, 32), fps=30)
    p10, p30 = d10.T_w_c2[:, :3, 3], d30.T_w_c2[:, :3, 3]
    step10 = np.linalg.norm(np.diff(p10, axis=0), axis=1)
    step30 = np.linalg.norm(np.diff(p30, axis=0), axis=1).reshape(-1, 3)
    assert step10.min() > 0.3, "the test drive should move"
    np.testing.assert_allclose(step30.sum(1), step10, rtol=2e-3)   # a gently curving path: chords add up
    np.testing.assert_allclose(step30, np.repeat(step10[:, None] / 3, 3, 1), rtol=0.02)


def test_ground_truth_warps_consecutive_30_fps_frames():
    """An in-between frame and its neighbour: depth and poses explain one from the other (no sensor noise)."""
    d = make_drive(SEED, DRIVE, 4, (416, 128), fps=30)
    (a, da, ma), (b, db, mb) = (render_frame(d, i, d.T_w_c2[i], 2, noise=False) for i in (1, 2))
    diff_w, diff_i, frac = _warp_residual(a, b, da.astype(float), db.astype(float), d.T_w_c2[1], d.T_w_c2[2],
                                          d.K, ~ma, ~mb)
    print(f"30 fps frames 1 -> 2: median warp error {np.median(diff_w):.2f}, identity {np.median(diff_i):.2f}")
    assert frac > 0.4 and np.median(diff_w) < 1.0 and np.median(diff_w) < 0.25 * np.median(diff_i)


def test_written_times_and_oxts_follow_the_frame_rate(tmp_path):
    odo, raw = tmp_path / "odo", tmp_path / "raw"
    synthesize(odo, "odometry", frames=7, size=(96, 32), seed=SEED, fps=30, progress=False)
    synthesize(raw, "raw", frames=7, size=(96, 32), seed=SEED, fps=30, progress=False)
    np.testing.assert_allclose(kitti.read_times(odo / "sequences" / "00" / "times.txt"), np.arange(7) / 30,
                               rtol=0, atol=1e-6)  # KITTI's times.txt holds 7 significant digits
    drive = raw / "2011_09_26" / "2011_09_26_drive_0001_sync"
    np.testing.assert_allclose(np.diff(kitti.read_timestamps(drive / "image_02" / "timestamps.txt")), 1 / 30,
                               atol=1e-3)
    packets = [kitti.read_oxts(drive / "oxts" / "data" / f"{t:010d}.txt") for t in range(7)]
    T = kitti.oxts_to_poses(packets)
    speed = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) * 30     # m/s between packets
    vf = np.array([p["vf"] for p in packets])
    np.testing.assert_allclose(vf[1:-1], 0.5 * (speed[:-1] + speed[1:]), rtol=0.02, atol=0.05)


@pytest.mark.parametrize("fps", [25, 0, -10])
def test_a_rate_that_is_no_multiple_of_10_is_refused(tmp_path, fps):
    with pytest.raises(ConfigError, match="multiple of 10"):
        synthesize(tmp_path / "s", "odometry", frames=3, size=(96, 32), fps=fps, progress=False)
    assert not (tmp_path / "s").exists()
