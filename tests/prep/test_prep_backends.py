"""The worker backends of prep: the same shards from each, forked workers that start before the scan and
die with prep, errors that stop the run, and ``auto``'s choice."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from savo.errors import ConfigError, DataError
from savo.prep import PrepConfig, prep, verify
from savo.prep import parallel
from savo.prep.shards import TEMP_MARK

from prep_helpers import make_odometry_tree, positions

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the fork backend is the Linux default")


def _digests(out: Path) -> dict:
    return {p.relative_to(out).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted((out / "shards").rglob("*")) if p.is_file()}


def _cfg(root, out, **kw):
    return PrepConfig(**{**dict(data_root=root, layout="odometry", out=out, size=(64, 20), split="test",
                                shard_frames=6), **kw})


@linux_only
def test_fork_loky_and_one_worker_write_the_same_shards(odometry_snippet, tmp_path):
    runs = {"one": dict(workers=1), "fork": dict(workers=2, backend="fork"), "loky": dict(workers=2, backend="loky")}
    digests = {}
    for name, kw in runs.items():
        s = prep(_cfg(odometry_snippet, tmp_path / name, **kw), progress=False)
        assert s.counts["frames"] == 42 and s.shards == 8           # 2 runs x 21 frames in parts of <= 6
        digests[name] = _digests(tmp_path / name)
    assert len(digests["one"]) == 8
    assert digests["fork"] == digests["one"] == digests["loky"]
    assert verify(tmp_path / "fork").frames == 42


@linux_only
def test_forked_workers_start_with_the_runner_and_import_opencv(monkeypatch):
    def where(task, opts):          # inherited by the forked workers: the pool is forked after this patch
        return {"task": task, "pid": os.getpid(), "cv2": "cv2" in sys.modules, "h5py": "h5py" in sys.modules}

    monkeypatch.setattr(parallel, "run_task", where)
    runner = parallel.TaskRunner(SimpleNamespace(backend="fork", workers=2, scheduler=None))
    try:
        assert runner.pool is not None and runner.separate_processes
        results = list(runner.run(list(range(6)), opts=None))
    finally:
        runner.close()
    assert sorted(r["task"] for r in results) == list(range(6))
    pids = {r["pid"] for r in results}
    assert os.getpid() not in pids and 1 <= len(pids) <= 2
    assert all(r["cv2"] and r["h5py"] for r in results)              # the workers' start-up imported them


def test_one_worker_runs_in_this_process(monkeypatch):
    monkeypatch.setattr(parallel, "run_task", lambda task, opts: {"task": task, "pid": os.getpid()})
    for backend in ("fork", "loky"):
        runner = parallel.TaskRunner(SimpleNamespace(backend=backend, workers=1, scheduler=None))
        try:
            assert runner.pool is None and not runner.separate_processes
            assert runner.warmer is None or runner.warmer.thread is None
            assert [r["pid"] for r in runner.run([0, 1], opts=None)] == [os.getpid()] * 2
        finally:
            runner.close()


@linux_only
def test_an_error_in_a_forked_task_stops_the_run_and_names_the_file(tmp_path):
    root = make_odometry_tree(tmp_path / "odo", {"00": positions([4] * 23), "01": positions([4] * 23)})
    bad = root / "sequences" / "01" / "image_0" / "000012.png"
    bad.write_bytes(bad.read_bytes()[:200])
    out = tmp_path / "o"
    with pytest.raises(DataError, match="000012.png"):
        prep(_cfg(root, out, size=(128, 40), workers=2, backend="fork", shard_frames=1000), progress=False)
    assert not [p for p in out.rglob("*") if TEMP_MARK in p.name]     # no half-written shard stays


@linux_only
def test_auto_forks_only_a_process_without_other_threads():
    assert threading.active_count() > 1 or parallel.resolve_backend("auto") == "fork"
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert parallel.resolve_backend("auto") == "loky"
    finally:
        stop.set()
        t.join()
    assert parallel.resolve_backend("loky") == "loky" and parallel.resolve_backend("fork") == "fork"


def test_an_unknown_backend_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="auto, fork, loky or dask"):
        _cfg(tmp_path, tmp_path / "o", backend="threads")


_BUSY_WORKERS = """
import os, time
from types import SimpleNamespace
from savo.prep import parallel
def task(t, opts):      # a long task: an idle worker would end on the closed queue anyway
    os.write(1, f"{os.getpid()}\\n".encode())  # one write: two workers' lines cannot interleave in the pipe
    time.sleep(60)
parallel.run_task = task
runner = parallel.TaskRunner(SimpleNamespace(backend="fork", workers=2, scheduler=None))
list(runner.run([0, 1], None))
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@linux_only
def test_busy_forked_workers_die_with_a_killed_prep(tmp_path):
    errors = (tmp_path / "stderr").open("w+")
    proc = subprocess.Popen([sys.executable, "-c", _BUSY_WORKERS], stdout=subprocess.PIPE, stderr=errors, text=True)
    try:
        lines = [proc.stdout.readline() for _ in range(2)]    # both workers are inside a task
        assert all(line.strip().isdigit() for line in lines), (lines, errors.seek(0) or errors.read())
        pids = [int(line) for line in lines]
        assert len(set(pids)) == 2 and all(_alive(p) for p in pids)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    deadline = time.time() + 10
    while any(_alive(p) for p in pids) and time.time() < deadline:
        time.sleep(0.05)
    assert not any(_alive(p) for p in pids)


def _sigint_as_in_a_terminal() -> None:
    """In the child before exec: SIGINT at its default, as a terminal's foreground command has it. A test
    run started in the background of a non-interactive shell inherits SIGINT ignored, and Python then
    installs no KeyboardInterrupt handler, so the command would run on to the end."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@linux_only
def test_ctrl_c_stops_a_forked_run_at_once_without_half_written_shards(odometry_snippet, tmp_path):
    out = tmp_path / "o"
    # 64 runs of the snippet's frames: long enough to be inside the tasks when Ctrl-C comes
    root = tmp_path / "odo"
    for seq in sorted((odometry_snippet / "sequences").iterdir()):
        for r in range(32):
            dst = root / "sequences" / f"{seq.name}r{r}"
            (dst / "image_0").mkdir(parents=True)
            (dst / "calib.txt").symlink_to(seq / "calib.txt")
            for png in sorted((seq / "image_0").glob("*.png")):
                (dst / "image_0" / png.name).symlink_to(png)
    proc = subprocess.Popen([sys.executable, "-m", "savo.cli", "prep", "--data-root", str(root), "--layout", "odometry",
                             "--out", str(out), "--split", "test", "--size", "416x128", "--workers", "2",
                             "--backend", "fork"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=dict(os.environ, SAVO_CONFIG=os.devnull),
                            preexec_fn=_sigint_as_in_a_terminal)
    deadline = time.time() + 60
    while not list(out.glob("shards/test/*.h5")) and time.time() < deadline:   # the first shard is done
        time.sleep(0.05)
    workers = [int(p) for p in subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True,
                                              text=True).stdout.split()]
    os.killpg(proc.pid, signal.SIGINT)          # what a terminal's Ctrl-C sends: the whole process group
    start = time.time()
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and time.time() - start < 5
    assert err.strip().splitlines()[-1] == "savo: interrupted."
    assert not [p for p in out.rglob("*") if TEMP_MARK in p.name]
    assert 0 < len(list(out.glob("shards/test/*.h5"))) < 64
    assert len(workers) == 2
    time.sleep(0.5)
    assert not any(_alive(p) for p in workers)


_AFTER_OPENCV_THREADS = """
import numpy as np, cv2
image = (np.random.default_rng(0).random((376, 1241)) * 255).astype(np.uint8)
cv2.ORB_create(2000).detectAndCompute(image, None)     # OpenCV's thread pool now runs (its default size)
threads = cv2.getNumThreads()
from types import SimpleNamespace
from savo.prep import parallel
def task(t, opts):                                     # as run_task in a separate process
    cv2.setNumThreads(1)
    return cv2.resize(image, (416, 128), interpolation=cv2.INTER_AREA).shape
parallel.run_task = task
runner = parallel.TaskRunner(SimpleNamespace(backend="fork", workers=2, scheduler=None))
print(sorted(runner.run(list(range(4)), None)), cv2.getNumThreads() == threads)
runner.close()
"""


@linux_only
def test_workers_forked_after_opencv_ran_its_threads_do_not_hang():
    # a child forked beside OpenCV's worker threads would hang in its first OpenCV call (here: the timeout)
    done = subprocess.run([sys.executable, "-c", _AFTER_OPENCV_THREADS], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["[(128,", "416),", "(128,", "416),", "(128,", "416),", "(128,", "416)]",
                                   "True"]   # and OpenCV's thread count is restored
