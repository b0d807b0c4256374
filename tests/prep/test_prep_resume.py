"""A third-party flow backend (a real entry point from a dist-info folder), a killed run and its resume,
and the dask backend on a LocalCluster: every way gives byte-identical shards."""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from savo.prep import PrepConfig, prep, verify

from prep_helpers import read_shard

PLUGIN = '''
import os, signal
import cv2

CALLS = [0]


class TestFlow:
    """Farneback with other parameters; kills its own process after TESTFLOW_KILL_AFTER calls."""

    name = "testflow"

    def __init__(self, winsize=9):
        self.params = {"winsize": int(winsize)}

    def __call__(self, prev, next):
        CALLS[0] += 1
        if CALLS[0] == int(os.environ.get("TESTFLOW_KILL_AFTER", "0")):
            os.kill(os.getpid(), signal.SIGKILL)
        return cv2.calcOpticalFlowFarneback(prev, next, None, 0.5, 2, self.params["winsize"], 2, 5, 1.1, 0)
'''


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory) -> Path:
    site = tmp_path_factory.mktemp("site")
    (site / "testflow_plugin.py").write_text(PLUGIN)
    info = site / "testflow_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: testflow-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[savo.flow]\ntestflow = testflow_plugin:TestFlow\n")
    return site


def _savo(site, *args, kill_after=None):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")])))
    env.pop("TESTFLOW_KILL_AFTER", None)
    if kill_after:
        env["TESTFLOW_KILL_AFTER"] = str(kill_after)
    return subprocess.run([sys.executable, "-m", "savo.cli", "prep", *args], env=env, capture_output=True,
                          text=True, timeout=120)


def _digests(out: Path) -> dict:
    return {p.relative_to(out).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted((out / "shards").rglob("*")) if p.is_file()}


def test_plugin_backend_killed_run_resumes_to_identical_shards(plugin_site, odometry_snippet, tmp_path):
    listed = _savo(plugin_site, "--list-flows")
    assert listed.returncode == 0 and "testflow" in listed.stdout and "testflow_plugin:TestFlow" in listed.stdout
    args = ["--data-root", str(odometry_snippet), "--layout", "odometry", "--split", "test", "--size", "64x20",
            "--workers", "1", "--shard-frames", "4", "--flow", "testflow", "--flow-param", "winsize=11"]
    whole = _savo(plugin_site, *args, "--out", str(tmp_path / "whole"))
    assert whole.returncode == 0, whole.stderr
    killed = _savo(plugin_site, *args, "--out", str(tmp_path / "resumed"), kill_after=13)
    assert killed.returncode == -9
    partial = json.loads((tmp_path / "resumed" / "manifest.json").read_text())
    assert not partial["complete"] and 0 < len(partial["shards"]) < 12
    finished = _savo(plugin_site, *args, "--out", str(tmp_path / "resumed"))
    assert finished.returncode == 0, finished.stderr
    assert f"{len(partial['shards'])} reused" in finished.stdout
    assert _digests(tmp_path / "resumed") == _digests(tmp_path / "whole")
    assert len(_digests(tmp_path / "whole")) == 12            # 2 x 21 frames in 6 parts of <= 4
    assert verify(tmp_path / "resumed").frames == 42
    sh = read_shard(tmp_path / "whole" / "shards" / "test" / "s1_image_0_000000.h5")
    assert sh["attrs"]["flow_backend"] == "testflow" and json.loads(sh["attrs"]["flow_params"]) == {"winsize": 11}
    fresh = cv2.calcOpticalFlowFarneback(sh["rgb"][2, ..., 0], sh["rgb"][3, ..., 0], None, 0.5, 2, 11, 2, 5, 1.1, 0)
    np.testing.assert_allclose(sh["flow"][2].astype(np.float32), fresh, atol=2e-3 + 1e-3 * np.abs(fresh).max())


def test_dask_backend_on_a_local_cluster_gives_the_same_shards(odometry_snippet, tmp_path):
    distributed = pytest.importorskip("distributed")
    cfg = dict(data_root=odometry_snippet, layout="odometry", split="test", size=(64, 20), shard_frames=11)
    prep(PrepConfig(out=tmp_path / "loky", workers=2, **cfg), progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp://", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        s = prep(PrepConfig(out=tmp_path / "dask", backend="dask", scheduler=cluster.scheduler_address, **cfg),
                 progress=False)
    assert s.shards == 4
    assert _contents(tmp_path / "dask") == _contents(tmp_path / "loky")


def _contents(out: Path) -> dict:
    """Every shard's datasets (their bytes) and attributes, by shard: what a reader gets. Two threads of one
    dask worker writing two HDF5 files at once can leave them laid out differently byte for byte (their file
    digests then differ in about half the runs) with every dataset and attribute equal."""
    import h5py

    found = {}
    for p in sorted((out / "shards").rglob("*.h5")):
        with h5py.File(p, "r") as f:
            found[p.relative_to(out).as_posix()] = (
                {k: (f[k].dtype.str, f[k].shape, f[k][()].tobytes()) for k in f},
                {k: str(v) for k, v in f.attrs.items()})
    return found
