"""docs/own-data.md's calibration snippet, run as printed on chessboard views rendered with a known camera."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from savo.calibration import read_calibration

DOC = Path(__file__).resolve().parent.parent / "docs" / "own-data.md"
W, H = 480, 360
K_TRUE = np.array([[390.0, 0.0, 241.5], [0.0, 388.5, 177.0], [0.0, 0.0, 1.0]])
D_TRUE = np.array([-0.12, 0.05, 0.0, 0.0, 0.0])  # radial only (k1, k2)


def _rodrigues(v) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(v, np.float64))[0]


def _board_view(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A 10x7-square board (1 unit squares, inner corners at integer x 0..8, y 0..5) seen by the camera:
    each pixel's ray (its radial distortion inverted) meets the board plane z = 0."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    xd, yd = (u.ravel() - K_TRUE[0, 2]) / K_TRUE[0, 0], (v.ravel() - K_TRUE[1, 2]) / K_TRUE[1, 1]
    x, y = xd.copy(), yd.copy()
    for _ in range(30):  # invert the radial model x_d = x (1 + k1 r² + k2 r⁴) by fixed-point iteration
        r2 = x * x + y * y
        f = 1 + D_TRUE[0] * r2 + D_TRUE[1] * r2 * r2
        x, y = xd / f, yd / f
    rays = np.stack([x, y], 1)
    d = np.concatenate([rays, np.ones((len(rays), 1))], 1) @ R      # ray directions in board coordinates
    origin = -R.T @ t
    s = -origin[2] / d[:, 2]
    x, y = origin[0] + s * d[:, 0], origin[1] + s * d[:, 1]
    inside = (s > 0) & (x > -1) & (x < 9) & (y > -1) & (y < 6)
    margin = (s > 0) & (x > -2) & (x < 10) & (y > -2) & (y < 7)    # a white border around the squares
    dark = inside & ((np.floor(x) + np.floor(y)) % 2 == 0)
    image = np.where(dark, 20, np.where(margin, 235, 120)).astype(np.uint8).reshape(H, W)
    return cv2.GaussianBlur(image, (0, 0), 0.7)


def test_the_calibration_snippet_finds_the_camera(tmp_path, monkeypatch):
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    (tmp_path / "board").mkdir()
    rng = np.random.default_rng(0)
    for i in range(15):
        R = _rodrigues(rng.uniform(-0.5, 0.5, 3))
        # the board's centre (4, 2.5, 0) 11-14 units ahead, a little off the optical axis
        t = -R @ np.array([4.0, 2.5, 0.0]) + [*rng.uniform(-1.5, 1.5, 2), rng.uniform(11, 14)]
        cv2.imwrite(str(tmp_path / "board" / f"{i:02d}.png"), _board_view(R, t))
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(DOC), "exec"), {})
    cam = read_calibration(tmp_path / "calib.yaml")
    print("calibrated K", cam.K.round(2).tolist(), "D", np.round(cam.dist, 4).tolist())
    assert cam.size == (W, H)
    np.testing.assert_allclose(cam.K, K_TRUE, rtol=0.01, atol=1.5)
    # k2 and k3 trade off against each other; what matters is where each pixel's ray goes (where the views saw
    # the board: the corners of the frame are extrapolated)
    grid = np.stack(np.meshgrid(np.linspace(75, W - 75, 9), np.linspace(60, H - 60, 7)), -1).reshape(-1, 1, 2)
    rays = [cv2.undistortPoints(grid, K, np.asarray(D)).reshape(-1, 2) for K, D in ((cam.K, cam.dist),
                                                                                     (K_TRUE, D_TRUE))]
    assert np.abs(rays[0] - rays[1]).max() * K_TRUE[0, 0] < 2.0  # pixels
