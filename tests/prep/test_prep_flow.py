"""Flow backends: found through entry points, accurate on a known translation, clear errors."""

import numpy as np
import pytest

from savo.errors import ConfigError
from savo.prep.flow import Coarse2FineFlow, FarnebackFlow, available_backends, load_backend

from prep_helpers import texture


def _pair(dx: int, dy: int):
    tex = texture(3, 200, 80)
    a = tex[10:50, 20:148].copy()
    b = tex[10 + dy:50 + dy, 20 + dx:148 + dx].copy()   # b(x) = a(x + d): true flow is -d
    return a, b


def test_own_backends_come_through_entry_points():
    eps = available_backends()
    assert eps["farneback"].value == "savo.prep.flow:FarnebackFlow"
    assert eps["coarse2fine"].value == "savo.prep.flow:Coarse2FineFlow"
    assert isinstance(load_backend("farneback", winsize=9), FarnebackFlow)
    assert load_backend("farneback", winsize=9).params["winsize"] == 9


@pytest.mark.parametrize("name, tol", [("farneback", 0.05), ("coarse2fine", 0.1)])
def test_flow_of_a_known_translation(name, tol):
    a, b = _pair(2, 1)
    flow = load_backend(name)(a, b)
    assert flow.shape == (40, 128, 2) and flow.dtype == np.float32
    inner = flow[8:-8, 8:-8]
    epe = np.hypot(inner[..., 0] + 2, inner[..., 1] + 1).mean()
    assert epe < tol, f"{name}: mean end-point error {epe:.3f} px on a (-2, -1) px translation"


def test_coarse2fine_pyramid_ratio():
    levels = Coarse2FineFlow()._pyramid(np.zeros((40, 128), np.uint8))
    widths = [lv.shape[1] for lv in levels]
    assert widths[:3] == [128, 96, 72]          # ratio 0.75
    assert widths[-1] >= 20 and round(widths[-1] * 0.75) < 20


def test_unknown_backend_lists_the_known_ones():
    with pytest.raises(ConfigError) as info:
        load_backend("raft")
    assert "farneback" in str(info.value) and "coarse2fine" in str(info.value)


def test_bad_parameter_is_a_config_error():
    with pytest.raises(ConfigError, match="parameters"):
        load_backend("farneback", window=3)
