"""Static-frame rule, run cutting and short runs, on a tree with known window moves (true flow known)."""

import numpy as np

from savo.prep import PrepConfig, prep

from prep_helpers import make_odometry_tree, positions, read_shard

# per-step moves of the crop window, source px (2 stored px at 128x40)
MOVES = [4] * 11 + [0] * 5 + [4] * 10 + [0] * 3 + [4] * 4     # 34 frames


def test_static_frames_dropped_and_runs_cut(tmp_path):
    root = make_odometry_tree(tmp_path / "odo", {"00": positions(MOVES)})
    s = prep(PrepConfig(data_root=root, layout="odometry", out=tmp_path / "out", size=(128, 40), min_flow=1.0,
                        window=9, workers=1), progress=False)
    # by hand: run 0..11 (12), static 12..16 (5), run 17..26 (10), static 27..29 (3), run 30..33 (4 < 9)
    assert s.counts == {"frames": 34, "kept": 22, "static": 8, "short_run": 4, "bad_frame": 0}
    shards = sorted((tmp_path / "out" / "shards" / "train").glob("*.h5"))
    assert [p.name for p in shards] == ["00_image_0_000000.h5", "00_image_0_000017.h5"]
    a, b = (read_shard(p) for p in shards)
    assert list(a["frame_index"]) == list(range(12)) and list(b["frame_index"]) == list(range(17, 27))
    # true flow: the content moves 2 stored px left per frame
    flows = np.concatenate([a["flow"], b["flow"]]).astype(np.float32)[:, 6:-6, 6:-6]
    epe = np.hypot(flows[..., 0] + 2.0, flows[..., 1]).mean()
    print(f"Farneback EPE {epe:.3f} px against the known (-2, 0) px flow")
    assert epe < 0.05, f"Farneback end-point error {epe:.3f} px against the known (-2, 0) px flow"
    # no poses file: no poses dataset
    assert "poses" not in a


def test_test_split_keeps_every_frame(tmp_path):
    root = make_odometry_tree(tmp_path / "odo", {"00": positions(MOVES)})
    s = prep(PrepConfig(data_root=root, layout="odometry", out=tmp_path / "out", split="test", size=(128, 40),
                        workers=1), progress=False)
    assert s.counts["kept"] == 34 and s.shards == 1
    sh = read_shard(tmp_path / "out" / "shards" / "test" / "00_image_0_000000.h5")
    assert sh["rgb"].shape[0] == 34 and sh["flow"].shape[0] == 33
