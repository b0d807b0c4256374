"""Fixtures of the prep tests (helpers live in prep_helpers.py)."""

from pathlib import Path

import pytest


@pytest.fixture
def cam_to_cam(raw_calib) -> Path:
    return raw_calib / "calib_cam_to_cam.txt"
