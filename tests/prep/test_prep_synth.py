"""Prep on savo synth output (odometry and raw): K, frames, poses, and flow against exact flow."""

import cv2
import h5py
import numpy as np

from savo.prep import PrepConfig, prep
from savo.synth import gt_flow, synthesize

from prep_helpers import read_shard


def _calib(path):
    rows = {}
    for line in path.read_text().splitlines():
        key, sep, values = line.partition(":")
        if sep:
            rows[key.strip()] = values.split()
    return rows


def _halved(K: np.ndarray) -> np.ndarray:
    """K of the image halved on both axes, by hand: f / 2, principal point (c + 0.5) / 2 - 0.5."""
    out = K * [[0.5], [0.5], [1]]
    out[:2, 2] -= 0.25
    return out


def test_odometry_flow_agrees_with_exact_flow(tmp_path):
    root = tmp_path / "odo"
    synthesize(out=root, layout="odometry", drives=1, frames=10, size=(256, 80), seed=3, progress=False)
    prep(PrepConfig(data_root=root, layout="odometry", out=tmp_path / "o", split="test", size=(128, 40),
                    workers=1), progress=False)
    sh = read_shard(tmp_path / "o" / "shards" / "test" / "00_image_2_000000.h5")
    K = np.array(_calib(root / "sequences" / "00" / "calib.txt")["P2"], float).reshape(3, 4)[:, :3]
    np.testing.assert_allclose(sh["K"], _halved(K), rtol=1e-6)
    T = np.tile(np.eye(4), (10, 1, 1))
    T[:, :3] = np.loadtxt(root / "poses" / "00.txt").reshape(-1, 3, 4)
    np.testing.assert_allclose(sh["poses"], T, atol=1e-9)
    errs, zero = [], []
    for i in range(9):
        depth = cv2.imread(str(root / "sequences" / "00" / "depth_2" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED) / 256.0
        exact = cv2.resize(gt_flow(depth, T[i], T[i + 1], K), (128, 40), interpolation=cv2.INTER_AREA) / 2.0
        stored = sh["flow"][i].astype(np.float32)
        inner = (slice(3, -3), slice(3, -3))
        errs.append(np.hypot(*(stored - exact)[inner].reshape(-1, 2).T))
        zero.append(np.hypot(*exact[inner].reshape(-1, 2).T))
    epe, med, ref = np.mean(np.concatenate(errs)), np.median(np.concatenate(errs)), np.mean(np.concatenate(zero))
    print(f"Farneback on synth odometry at 128x40: EPE {epe:.2f} px (median {med:.2f}), mean |exact flow| {ref:.2f} px")
    assert med < 0.6 and epe < 0.6 * ref


def test_raw_stereo_drives_split_by_drive(tmp_path):
    root = tmp_path / "raw"
    synthesize(out=root, layout="raw", drives=3, frames=10, size=(128, 40), seed=1, stereo=True, progress=False)
    # synthetic drive 2011_09_26_drive_0002 is named like an Eigen test scene: kept here on purpose
    s = prep(PrepConfig(data_root=root, layout="raw", out=tmp_path / "o", size=(64, 20), val_fraction=0.34,
                        min_flow=0.0, workers=2, include_test_drives=True), progress=False)
    assert s.drives == {"train": 2, "val": 1} and s.streams == 6
    side = {}
    for path in (tmp_path / "o" / "shards").rglob("*.h5"):
        with h5py.File(path, "r") as fh:
            side.setdefault(fh.attrs["sequence"], set()).add(path.parent.name)
            date = root / fh.attrs["sequence"][:10]
            P = np.array(_calib(date / "calib_cam_to_cam.txt")[f"P_rect_0{fh.attrs['camera'][-1]}"], float)
            np.testing.assert_allclose(fh["K"][()], _halved(P.reshape(3, 4)[:, :3]), rtol=1e-6)
            assert fh["poses"].shape == (10, 4, 4) and np.isfinite(fh["timestamps"][()]).all()
    assert len(side) == 3 and all(len(v) == 1 for v in side.values())
    assert sorted(next(iter(v)) for v in side.values()) == ["train", "train", "val"]
