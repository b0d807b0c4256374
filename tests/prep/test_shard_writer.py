"""ShardWriter: what goes in comes out (across block boundaries), and a frame of the wrong size is refused."""

import h5py
import numpy as np
import pytest

from savo.prep.shards import ShardWriter, write_shard


def _frames(n, h=6, w=10, seed=0):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (n, h, w, 3), dtype=np.uint8)
    flow = (rng.normal(0, 30, (n - 1, h, w, 2))).astype(np.float32)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = np.arange(n) * 0.9
    return rgb, flow, poses


def test_frames_and_flows_round_trip_across_blocks(tmp_path):
    n = 2 * ShardWriter.BLOCK + 5  # two full blocks and a partial one
    rgb, flow, poses = _frames(n)
    K = np.array([[7.0, 0, 4.5], [0, 6.0, 2.5], [0, 0, 1]])
    rec = write_shard(tmp_path / "s.h5", rgb, flow, K, np.arange(n) + 100, np.arange(n) * 0.1, {"split": "test"},
                      poses)
    assert rec["frames"] == n
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert f["rgb"].dtype == np.uint8 and f["flow"].dtype == np.float16
        np.testing.assert_array_equal(f["rgb"][:], rgb)
        np.testing.assert_array_equal(f["flow"][:].view(np.uint16), flow.astype(np.float16).view(np.uint16))
        np.testing.assert_array_equal(f["frame_index"][:], np.arange(n) + 100)
        np.testing.assert_allclose(f["timestamps"][:], np.arange(n) * 0.1)
        np.testing.assert_allclose(f["poses"][:], poses)
        np.testing.assert_allclose(f["K"][:], K.astype(np.float32))


def test_a_frame_of_another_size_is_refused_and_nothing_is_left(tmp_path):
    rgb, flow, _ = _frames(3)
    with pytest.raises(ValueError, match="do not match"):
        with ShardWriter(tmp_path / "s.h5", (10, 6), np.eye(3), {}, False) as w:
            w.append(rgb[0], None, 0, 0.0, None)
            w.append(rgb[1][:, :9], flow[0][:, :9], 1, 0.1, None)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="do not match"):
        with ShardWriter(tmp_path / "s.h5", (10, 6), np.eye(3), {}, False) as w:
            w.append(rgb[0][..., 0], None, 0, 0.0, None)  # a gray frame where RGB belongs
    assert list(tmp_path.iterdir()) == []
