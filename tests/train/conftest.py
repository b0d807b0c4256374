"""Tiny synthetic shard sets for the training tests.

The scene is a textured slanted plane seen by a camera that moves forward and
sideways and yaws a little, rendered analytically, so depth, poses and flow
are exact and warping one frame into another with them is meaningful. Shards
are written with h5py directly, following docs/conventions.md "Shard format" (the version this savo reads).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np
import pytest

from savo.prep.manifest import FORMAT_VERSION

SIZE = (64, 32)  # W, H


def _rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def plane_sequence(frames: int, size: Tuple[int, int] = SIZE, seed: int = 0) -> Dict[str, np.ndarray]:
    """Render ``frames`` views of a textured plane.

    Returns rgb uint8 N×H×W×3, depth float64 N×H×W (metres along z), T_w_c N×4×4,
    K 3×3 (cx off-centre on purpose), flow float32 (N-1)×H×W×2 (exact, px).
    """
    w, h = size
    rng = np.random.default_rng(seed)
    K = np.array([[0.8 * w, 0, 0.43 * w], [0, 0.8 * w, 0.55 * h], [0, 0, 1.0]])
    normal = np.array([0.25, -0.3, 1.0])
    normal /= np.linalg.norm(normal)
    offset = 9.0
    freqs = rng.uniform(0.6, 2.2, size=(3, 4, 2)) * rng.choice([-1, 1], size=(3, 4, 2))
    phases = rng.uniform(0, 2 * np.pi, size=(3, 4))
    step = np.array([0.08, 0.0, 0.35]) * rng.uniform(0.8, 1.2)
    yaw = rng.uniform(0.01, 0.025)
    poses = []
    for t in range(frames):
        T = np.eye(4)
        T[:3, :3] = _rot_y(yaw * t)
        T[:3, 3] = step * t
        poses.append(T)
    poses = np.stack(poses)
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays_c = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T  # z = 1
    e1 = np.cross(normal, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    rgb, depth, points = [], [], []
    for T in poses:
        rays_w = rays_c @ T[:3, :3].T
        t_hit = (offset - normal @ T[:3, 3]) / (rays_w @ normal)
        X = T[:3, 3] + rays_w * t_hit[..., None]
        a, b = X @ e1, X @ e2
        img = np.full((h, w, 3), 0.5)
        for c in range(3):
            for k in range(4):
                img[..., c] += 0.11 * np.sin(freqs[c, k, 0] * a + freqs[c, k, 1] * b + phases[c, k])
        rgb.append(np.clip(np.round(img * 255), 0, 255).astype(np.uint8))
        depth.append(t_hit)  # rays have z = 1 in the camera, so the ray parameter is the depth
        points.append(X)
    flow = []
    for t in range(frames - 1):
        T_c_w = np.linalg.inv(poses[t + 1])
        pc = points[t] @ T_c_w[:3, :3].T + T_c_w[:3, 3]
        pix = pc @ K.T
        pix = pix[..., :2] / pix[..., 2:3]
        flow.append((pix - np.stack([u, v], -1)).astype(np.float32))
    return {"rgb": np.stack(rgb), "depth": np.stack(depth), "T_w_c": poses, "K": K.astype(np.float32),
            "flow": np.stack(flow)}


def write_shard_set(root: Path, shards: List[Tuple[str, int, int]], size: Tuple[int, int] = SIZE,
                    fmt: int = FORMAT_VERSION, checksums: bool = True) -> Path:
    """Write a shard set: ``shards`` = [(split, frames, seed), ...]; returns ``root``.

    ``checksums``: frames with HDF5's fletcher32 checksums, as savo prep writes them (False: as it wrote them
    before it added them)."""
    import h5py

    entries = []
    for i, (split, frames, seed) in enumerate(shards):
        seq = plane_sequence(frames, size, seed)
        rel = f"shards/{split}/{i:02d}_image_02_000.h5"
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        w, h = size
        with h5py.File(path, "w") as f:
            f.create_dataset("rgb", data=seq["rgb"], chunks=(1, h, w, 3), fletcher32=checksums)
            f.create_dataset("flow", data=seq["flow"].astype(np.float16), chunks=(1, h, w, 2), fletcher32=checksums)
            f.create_dataset("K", data=seq["K"])
            f.create_dataset("frame_index", data=np.arange(frames, dtype=np.int32))
            f.create_dataset("timestamps", data=np.arange(frames) * 0.1)
            f.create_dataset("poses", data=seq["T_w_c"])
            f.attrs.update({"format": fmt, "source": f"synthetic/{i:02d}", "sequence": f"{i:02d}",
                            "camera": "image_02", "orig_size": list(size), "size": list(size),
                            "flow_backend": "ground-truth", "flow_params": "{}", "savo_version": "test",
                            "config_hash": "test"})
        entries.append({"path": rel, "split": split, "sequence": f"{i:02d}", "camera": "image_02",
                        "frames": frames, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()})
    manifest = {"format": fmt, "savo_version": "test", "config": {"size": list(size)},
                "config_hash": "test", "shards": entries}
    (root / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return root


@pytest.fixture(scope="session")
def shard_set(tmp_path_factory) -> Path:
    """Train: two shards (8 and 6 frames); val: one shard of 6 frames; 64×32."""
    root = tmp_path_factory.mktemp("shards")
    return write_shard_set(root, [("train", 8, 1), ("train", 6, 2), ("val", 6, 3)])


@pytest.fixture(scope="session")
def plane():
    """The analytic scene renderer (see :func:`plane_sequence`)."""
    return plane_sequence


@pytest.fixture
def make_shards():
    """The shard-set writer (see :func:`write_shard_set`)."""
    return write_shard_set


@pytest.fixture(autouse=True)
def one_thread(one_torch_thread):
    """Every test of tests/train runs with torch on one thread."""
    yield


@pytest.fixture(scope="session")
def one_window(tmp_path_factory) -> Path:
    """A train split of exactly one 3-frame window (a fixed batch), no val split."""
    return write_shard_set(tmp_path_factory.mktemp("one_window"), [("train", 3, 5)])
