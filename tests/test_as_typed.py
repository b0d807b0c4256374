"""The three lines users know savo by, typed exactly so, and `savo predict` on real KITTI frames.

A project folder holds two synthetic KITTI trees (savo synth; the odometry
sequence renamed 09, the name the line asks for), a ``savo.toml`` that says
where the odometry tree is and makes every stage tiny (64x32, 2 steps, width
x0.25), and ``SAVO_KITTI_RAW`` in the environment names the raw tree: both
ways of saying where KITTI lives. Then, in that folder::

    savo prep --flow farneback
    savo train --ablation full
    savo eval --seq 09

`savo predict` then runs the checkpoint this module trained on the real KITTI
odometry frames of the shared test data; its depth is checked against the
network run by hand (area resize to the training size, DispNet, 1/disparity,
bilinear resize back), and its trajectory is scored by `savo eval --poses`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

SAVO_TOML = """\
[kitti]
odometry = "kitti_odometry"

[prep]
size = "64x32"
workers = 1
window = 3
min-flow = 0.0
val-fraction = 0.0

[train]
steps = 2
batch-size = 1
seq-len = 3
width-mult = 0.25
device = "cpu"

[eval]
segment-lengths = "1,2"
device = "cpu"

[predict]
device = "cpu"
"""
FRAMES_ODO = 8


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    import torch

    from savo.synth import synthesize

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("project")
    synthesize(root / "kitti_raw", layout="raw", drives=1, frames=10, size=(128, 40), seed=1, progress=False)
    odo = root / "kitti_odometry"
    synthesize(odo, layout="odometry", drives=1, frames=FRAMES_ODO, size=(128, 40), seed=2, progress=False)
    (odo / "sequences" / "00").rename(odo / "sequences" / "09")
    (odo / "poses" / "00.txt").rename(odo / "poses" / "09.txt")
    (root / "savo.toml").write_text(SAVO_TOML)
    return root


@pytest.fixture(scope="module")
def in_project(project, savo):
    """``in_project(*argv) -> (exit status, stdout, stderr)``: ``savo ARGV`` run in ``project`` as a user there
    runs it (no SAVO_CONFIG, no user config, SAVO_KITTI_RAW naming the raw tree)."""
    def run(*argv):
        with pytest.MonkeyPatch.context() as mp:
            mp.chdir(project)
            mp.delenv("SAVO_CONFIG", raising=False)
            mp.setenv("XDG_CONFIG_HOME", str(project / "no_user_config"))
            mp.setenv("SAVO_KITTI_RAW", str(project / "kitti_raw"))
            return savo(*argv)

    return run


@pytest.fixture(scope="module")
def prepped(in_project):
    return in_project("prep", "--flow", "farneback")


@pytest.fixture(scope="module")
def trained(in_project, prepped):
    return in_project("train", "--ablation", "full")


@pytest.fixture(scope="module")
def evaluated(in_project, trained):
    return in_project("eval", "--seq", "09")


# --------------------------------------------------------------------------- the three lines
def test_savo_prep_flow_farneback(project, prepped):
    code, out, err = prepped
    assert code == 0, err
    manifest = json.loads((project / "cache" / "kitti" / "manifest.json").read_text())
    config = manifest["config"]
    assert Path(config["data_root"]) == (project / "kitti_raw").resolve()
    assert (config["layout"], config["flow"], config["size"]) == ("raw", "farneback", [64, 32])
    assert sum(s["frames"] for s in manifest["shards"]) == 10
    first = out.splitlines()[0]
    assert "SAVO_KITTI_RAW" in first and "layout raw (detected)" in first and "cache/kitti" in first


def test_savo_train_ablation_full(project, trained):
    code, out, err = trained
    assert code == 0, err
    run = project / "runs" / "full"
    description = json.loads((run / "config.json").read_text())
    assert description["preset"]["name"] == "full"
    assert description["config"]["data"] == str(Path("cache") / "kitti")
    assert (description["config"]["steps"], description["config"]["width_mult"]) == (2, 0.25)  # from savo.toml
    assert (run / "checkpoints" / "last.pt").is_file() and (run / "checkpoints" / "best.pt").is_file()
    assert "on cache/kitti (the default --data) into runs/full (the default --out)" in out


def test_savo_eval_seq_09(project, evaluated):
    code, out, err = evaluated
    assert code == 0, err
    result = json.loads((project / "results" / "full" / "09.json").read_text())
    assert (result["sequence"], result["frames"], result["method"]) == ("09", FRAMES_ODO, "checkpoint:best.pt")
    assert np.isfinite(result["ate"])
    assert "kitti_odometry (from ./savo.toml)" in out.replace("\\", "/")
    assert "checkpoint runs/full/checkpoints/best.pt (the most recent run in runs/)" in out


def test_savo_eval_depth_scores_dense_depth_folders(in_project, project, trained):
    code, out, err = in_project("eval", "--depth", "--seq", "09")
    assert code == 0, err
    result = json.loads((project / "results" / "full" / "depth_09.json").read_text())
    assert result["images"] == FRAMES_ODO and 0 < result["abs_rel"] < 10
    assert result["depth_dir"].endswith(str(Path("sequences") / "09" / "depth_2"))
    assert "abs_rel" in out


# --------------------------------------------------------------------------- savo predict
def _by_hand(checkpoint: Path, image_path: Path) -> np.ndarray:
    """Depth of one image as the first frame of a sequence, computed without savo's inference code."""
    import cv2
    import torch

    from savo.train.checkpoint import load_system

    system, description = load_system(checkpoint, "cpu")
    w, h = description["prep"]["size"]
    gray = cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE)
    rgb = cv2.resize(np.repeat(gray[:, :, None], 3, axis=2), (w, h), interpolation=cv2.INTER_AREA)
    x = torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255.0
    with torch.no_grad():
        disp = system.disp_net(x, torch.zeros(1, system.context_dim))[0][0, 0].numpy()
    return cv2.resize(1.0 / disp, (gray.shape[1], gray.shape[0]), interpolation=cv2.INTER_LINEAR)


def _kitti_depth(path: Path) -> np.ndarray:
    """A KITTI depth PNG read as the KITTI devkit reads it: uint16, depth = value / 256, 0 = none."""
    import cv2

    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw is not None and raw.dtype == np.uint16 and raw.ndim == 2, path
    return raw.astype(np.float64) / 256.0


def test_savo_predict_dir_on_real_kitti_writes_kitti_depth_and_poses(in_project, project, trained, odometry_snippet):
    from savo.kitti import read_poses

    checkpoint = project / "runs" / "full" / "checkpoints" / "best.pt"
    frames = odometry_snippet / "sequences" / "s1" / "image_0"
    code, out, err = in_project("predict", "--checkpoint", checkpoint, "--dir", frames, "--out", "pred_s1")
    assert code == 0, err
    assert out.count("resized") == 1  # images of another size than the model's: said once
    pred = project / "pred_s1"
    images = sorted(frames.glob("*.png"))
    assert len(images) == 21
    for image in images:
        depth = _kitti_depth(pred / "depth" / image.name)
        exact = np.load(pred / "depth" / f"{image.stem}.npy")
        assert depth.shape == exact.shape == (370, 1226)
        assert np.all(depth > 0) and np.abs(depth - exact).max() <= 1 / 512 + 1e-9
        assert (pred / "preview" / image.name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    np.testing.assert_allclose(np.load(pred / "depth" / "000000.npy"), _by_hand(checkpoint, images[0]),
                               rtol=1e-4)
    poses = read_poses(pred / "poses.txt")
    assert poses.shape == (21, 4, 4)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    assert (pred / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, out, err = in_project("eval", "--data-root", odometry_snippet, "--seq", "s1", "--poses",
                          pred / "poses.txt", "--segment-lengths", "10,20,40", "--out", "res_s1")
    assert code == 0, err
    result = json.loads((project / "res_s1" / "s1.json").read_text())
    assert result["frames"] == 21 and np.isfinite(result["ate"])


def test_savo_predict_images_in_batches(in_project, project, trained, odometry_snippet):
    checkpoint = project / "runs" / "full" / "checkpoints" / "best.pt"
    images = [odometry_snippet / "sequences" / s / "image_0" / f"{n:06d}.png" for s, n in (("s1", 3), ("s2", 20),
                                                                                             ("s1", 17))]
    code, out, err = in_project("predict", "--checkpoint", checkpoint, *images[:2], "--out", "pred_a",
                          "--batch-size", "2")
    assert code == 0, err
    code, out, err = in_project("predict", "--checkpoint", checkpoint, images[2], "--out", "pred_b")
    assert code == 0, err
    assert out.count("resized") == 1 and "sequence model" in out
    for image, folder in zip(images, ("pred_a", "pred_a", "pred_b")):
        np.testing.assert_allclose(np.load(project / folder / "depth" / f"{image.stem}.npy"),
                                   _by_hand(checkpoint, image), rtol=1e-4)
    assert not (project / "pred_a" / "poses.txt").exists()  # single images: no trajectory


def test_savo_predict_names_a_non_image(in_project, project, trained, odometry_snippet):
    (project / "notes.txt").write_text("not an image")
    image = odometry_snippet / "sequences" / "s1" / "image_0" / "000000.png"
    code, out, err = in_project("predict", "--checkpoint", project / "runs" / "full" / "checkpoints" / "best.pt",
                          image, "notes.txt", "--out", "pred_bad")
    assert code == 2
    assert err.strip().startswith("savo: error: notes.txt") and "\n" not in err.strip()
    assert not (project / "pred_bad").exists()  # checked before anything is written
