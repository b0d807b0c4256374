"""Shared fixtures: paths to the real KITTI extracts in ../shared/data."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = Path(os.environ.get("SAVO_SHARED_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture
def one_torch_thread():
    """Run a test with torch on one thread (tiny networks run fastest and steadiest so)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Root of the real KITTI extracts (see ../shared/data/README.md)."""
    if not SHARED_DATA.is_dir():
        pytest.fail(f"{SHARED_DATA} is missing; the tests need ../shared/data beside the repository "
                    "(or SAVO_SHARED_DATA pointing at it).")
    return SHARED_DATA


@pytest.fixture(scope="session")
def odometry_snippet(shared_data) -> Path:
    """KITTI odometry layout: sequences/s1, sequences/s2 (image_0, calib.txt), poses/s1.txt, s2.txt."""
    return shared_data / "kitti_odometry_snippet"


@pytest.fixture(scope="session")
def raw_calib(shared_data) -> Path:
    """The real 2011_09_26 calibration folder, with one drive's OXTS packet and timestamps."""
    return shared_data / "kitti_raw_calib" / "2011_09_26"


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
