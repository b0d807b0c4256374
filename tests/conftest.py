"""Fixtures of the whole suite: the real KITTI extracts in tests/data, torch threads, no user settings, hidden modules."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

KITTI_DATA = Path(__file__).resolve().parent / "data"  # see tests/data/README.md


@pytest.fixture
def one_torch_thread():
    """Run a test with torch on one thread (tiny networks run fastest and steadiest so)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def odometry_snippet() -> Path:
    """KITTI odometry layout: sequences/s1, sequences/s2 (21 frames of image_0, calib.txt), poses/s1.txt, s2.txt."""
    return KITTI_DATA / "kitti_odometry_snippet"


@pytest.fixture(scope="session")
def raw_calib() -> Path:
    """The real 2011_09_26 calibration folder, with one drive's OXTS packet and timestamps."""
    return KITTI_DATA / "kitti_raw_calib" / "2011_09_26"


@pytest.fixture
def hide_modules(monkeypatch):
    """``hide_modules("tensorboard", ...)``: make those packages unimportable for one test, as if not installed.

    Every cached module of theirs, and every cached module that imported them at
    its top (named in ``also``), is dropped so that the next import runs again.
    """
    def hide(*names: str, also: tuple = ()) -> None:
        for cached in list(sys.modules):
            if any(cached == n or cached.startswith(n + ".") for n in names + tuple(also)):
                monkeypatch.delitem(sys.modules, cached)
        for name in names:
            monkeypatch.setitem(sys.modules, name, None)
    return hide


@pytest.fixture(autouse=True)
def no_user_settings(monkeypatch):
    """Every test runs without the developer's KITTI settings: no SAVO_KITTI_* and no settings file
    (SAVO_CONFIG=/dev/null hides ./savo.toml and ~/.config/savo/config.toml). Tests of the settings
    themselves undo this with monkeypatch.delenv("SAVO_CONFIG")."""
    for var in ("SAVO_KITTI_RAW", "SAVO_KITTI_ODOMETRY"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("SAVO_CONFIG", os.devnull)


@pytest.fixture
def bench_script():
    """``bench_script("gpu")``: bench/gpu.py loaded as a module (bench/ is not a package; its scripts import
    each other by name, as ``python bench/<name>.py`` lets them, so bench/ goes on sys.path)."""
    bench = Path(__file__).resolve().parent.parent / "bench"
    if str(bench) not in sys.path:
        sys.path.append(str(bench))

    def load(name: str):
        path = bench / f"{name}.py"
        spec = importlib.util.spec_from_file_location(f"bench_{name}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return load


@pytest.fixture(scope="session")
def savo():
    """``savo(*argv) -> (exit status, stdout, stderr)``: the command line run in this process."""
    import io
    from contextlib import redirect_stderr, redirect_stdout

    from savo.cli import main

    def run(*argv):
        out, err = io.StringIO(), io.StringIO()
        with redirect_stdout(out), redirect_stderr(err):
            try:
                main([str(a) for a in argv])
                code = 0
            except SystemExit as exc:
                code = exc.code
        return code, out.getvalue(), err.getvalue()

    return run
