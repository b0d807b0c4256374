"""ShardWindows: windows, lazy files, geometry-keeping augmentation, bad shard sets."""

from __future__ import annotations

import json
import pickle

import h5py
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from savo.errors import ShardError
from savo.geometry import inverse_warp
from savo.train.data import (Augment, ShardWindows, WindowSampler, augment_window, collate_windows,
                             flip_window, scale_crop_window)


def _tensors(seq, start, length):
    """Window of the analytic sequence as the dataset should serve it (float16 flow)."""
    rgb = torch.from_numpy(seq["rgb"][start:start + length]).permute(0, 3, 1, 2).float() / 255
    flow = torch.from_numpy(seq["flow"][start:start + length - 1].astype(np.float16).astype(np.float32))
    return rgb, flow.permute(0, 3, 1, 2), torch.from_numpy(seq["K"])


def test_windows_are_consecutive_frames_of_one_shard(shard_set, plane):
    ds = ShardWindows(shard_set, "train", seq_len=3)
    # shards of 8 and 6 frames: 6 + 4 windows, none across the boundary
    assert len(ds) == 10
    seqs = [plane(8, seed=1), plane(6, seed=2)]
    for index in range(len(ds)):
        shard, start = (0, index) if index < 6 else (1, index - 6)
        rgb, flow, K = _tensors(seqs[shard], start, 3)
        item = ds[index]
        assert item["rgb"].shape == (3, 3, 32, 64) and item["flow"].shape == (2, 2, 32, 64)
        assert torch.equal(item["rgb"], rgb)
        assert torch.equal(item["flow"], flow)
        assert torch.equal(item["K"], K)
    assert ds.locate(6)[1] == 0 and ds.locate(5)[1] == 5


def test_files_open_lazily_and_never_travel_with_the_dataset(shard_set):
    ds = ShardWindows(shard_set, "train", seq_len=3)
    assert len(ds._handles) == 0
    ds[7]
    assert len(ds._handles) == 1
    clone = pickle.loads(pickle.dumps(ds))
    assert len(clone._handles) == 0
    assert torch.equal(clone[7]["rgb"], ds[7]["rgb"])
    ds.close()


def test_workers_serve_the_same_batches_as_the_main_process(shard_set):
    ds = ShardWindows(shard_set, "train", seq_len=3, augment=Augment(flip=0.5, jitter=0.2, max_scale=1.2))

    def batches(workers):
        sampler = WindowSampler(len(ds), seed=3)
        sampler.set_epoch(1)
        loader = torch.utils.data.DataLoader(ds, batch_size=2, sampler=sampler, num_workers=workers,
                                             collate_fn=collate_windows)
        return [b["rgb"] for b in loader]

    a, b = batches(0), batches(2)
    assert len(a) == 5 and all(torch.equal(x, y) for x, y in zip(a, b))


def test_sampler_splits_ranks_and_resumes_mid_epoch():
    s0, s1 = WindowSampler(10, seed=5, rank=0, world_size=2), WindowSampler(10, seed=5, rank=1, world_size=2)
    for s in (s0, s1):
        s.set_epoch(2)
    k0, k1 = list(s0), list(s1)
    assert len(k0) == len(k1) == 5
    assert sorted(k % 10 for k in k0 + k1) == list(range(10))
    assert all(k // 10 == 2 for k in k0 + k1)
    s0.set_epoch(2, skip=3)
    assert list(s0) == k0[3:] and len(s0) == 2
    s0.set_epoch(3)
    assert list(s0) != k0


def _flow_warp_error(rgb, flow):
    """Mean |frame i − frame i+1 sampled at p + flow_i(p)| over in-view pixels."""
    n, _, h, w = rgb.shape
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32),
                          indexing="ij")
    x, y = u + flow[:, 0], v + flow[:, 1]
    grid = torch.stack([2 * x / (w - 1) - 1, 2 * y / (h - 1) - 1], -1)
    warped = F.grid_sample(rgb[1:], grid, align_corners=True)
    valid = (grid.abs() <= 1).all(-1, keepdim=True).permute(0, 3, 1, 2).float()
    return float(((warped - rgb[:-1]).abs() * valid).sum() / (3 * valid.sum()))


def _pose_warp_error(rgb, depth, T_w_c, K):
    """Mean photometric error of frame t+1 warped into frame t with ground-truth depth and pose."""
    T_src_tgt = torch.linalg.inv(T_w_c[1:]) @ T_w_c[:-1]
    n = rgb.shape[0] - 1
    warped, valid = inverse_warp(rgb[1:], depth[:-1, None], T_src_tgt, K.expand(n, 3, 3))
    return float(((warped - rgb[:-1]).abs() * valid).sum() / (3 * valid.sum()))


def test_flip_keeps_flow_and_pose_warps_consistent(shard_set, plane):
    seq = plane(8, seed=1)
    ds = ShardWindows(shard_set, "train", seq_len=4, augment=Augment(flip=1.0, jitter=0.0))
    plain = ShardWindows(shard_set, "train", seq_len=4)
    item, ref = ds[2], plain[2]
    assert torch.equal(item["rgb"], ref["rgb"].flip(-1))
    depth = torch.from_numpy(seq["depth"][2:6]).float()
    T_w_c = torch.from_numpy(seq["T_w_c"][2:6]).float()
    S = torch.diag(torch.tensor([-1.0, 1, 1, 1]))
    # ground truth for the mirrored world: depth mirrored, x axis negated in every pose
    e_flow, e_flow_flip = _flow_warp_error(ref["rgb"], ref["flow"]), _flow_warp_error(item["rgb"], item["flow"])
    e_pose = _pose_warp_error(ref["rgb"], depth, T_w_c, ref["K"])
    e_pose_flip = _pose_warp_error(item["rgb"], depth.flip(-1), S @ T_w_c @ S, item["K"])
    assert e_flow < 0.01 and e_pose < 0.01
    assert e_flow_flip == pytest.approx(e_flow, abs=1e-5)
    assert e_pose_flip == pytest.approx(e_pose, abs=1e-5)
    # controls: forgetting to negate u or to mirror cx would be caught
    wrong_flow = item["flow"] * torch.tensor([-1.0, 1.0]).view(1, 2, 1, 1)
    assert _flow_warp_error(item["rgb"], wrong_flow) > 3 * e_flow
    assert _pose_warp_error(item["rgb"], depth.flip(-1), S @ T_w_c @ S, ref["K"]) > 2 * e_pose


def test_scale_crop_updates_intrinsics_and_flow(plane):
    seq = plane(4, seed=4)
    rgb, flow, K = _tensors(seq, 0, 4)
    depth = torch.from_numpy(seq["depth"]).float()[:, None]
    T_w_c = torch.from_numpy(seq["T_w_c"]).float()
    scale, (ox, oy) = 1.25, (7, 3)
    rgb2, flow2, K2 = scale_crop_window(rgb, flow, K, scale, (ox, oy))
    assert rgb2.shape == rgb.shape and flow2.shape == flow.shape
    # pixel-centre rule: c' = (c + 0.5) s - 0.5, then the crop offset
    assert torch.allclose(K2, torch.tensor([[K[0, 0] * 1.25, 0, (K[0, 2] + 0.5) * 1.25 - 0.5 - 7],
                                            [0, K[1, 1] * 1.25, (K[1, 2] + 0.5) * 1.25 - 0.5 - 3], [0, 0, 1]]))
    depth2 = F.interpolate(depth, scale_factor=scale, mode="bilinear", align_corners=False)[..., 3:35, 7:71]
    e_ref = _pose_warp_error(rgb, depth[:, 0], T_w_c, K)
    e_new = _pose_warp_error(rgb2, depth2[:, 0], T_w_c, K2)
    assert e_new < 1.5 * e_ref + 0.005
    assert _pose_warp_error(rgb2, depth2[:, 0], T_w_c, K) > 2 * e_new
    assert _flow_warp_error(rgb2, flow2) < 1.5 * _flow_warp_error(rgb, flow) + 0.005
    assert _flow_warp_error(rgb2, flow) > 2 * _flow_warp_error(rgb2, flow2)


def test_flip_maps_principal_point_and_flow_by_hand():
    rgb = torch.rand(2, 3, 4, 5)
    flow = torch.zeros(1, 2, 4, 5)
    flow[0, 0, 1, 0], flow[0, 1, 1, 0] = 2.0, 0.5  # pixel (x=0, y=1) moves right by 2
    K = torch.tensor([[10.0, 0, 1.0], [0, 10.0, 2.0], [0, 0, 1]])
    rgb_f, flow_f, K_f = flip_window(rgb, flow, K)
    assert K_f[0, 2] == 3.0 and K_f[1, 2] == 2.0
    assert flow_f[0, 0, 1, 4] == -2.0 and flow_f[0, 1, 1, 4] == 0.5  # at x=4 it moves left by 2
    assert torch.equal(rgb_f[..., 0], rgb[..., 4])


def test_colour_jitter_is_shared_by_the_window():
    frame = torch.rand(1, 3, 8, 8)
    rgb = frame.repeat(3, 1, 1, 1)
    out, _, _ = augment_window(rgb, torch.zeros(2, 2, 8, 8), torch.eye(3), Augment(flip=0.0, jitter=0.4),
                               np.random.default_rng(0))
    assert not torch.allclose(out[0], frame)
    assert torch.equal(out[0], out[1]) and torch.equal(out[1], out[2])
    assert out.min() >= 0 and out.max() <= 1


def test_served_size_resizes_frames_flow_and_intrinsics(shard_set):
    ds = ShardWindows(shard_set, "train", seq_len=3, size=(32, 16))
    item, ref = ds[0], ShardWindows(shard_set, "train", seq_len=3)[0]
    assert item["rgb"].shape == (3, 3, 16, 32)
    half = ref["K"].clone()
    half[:2] *= 0.5
    half[:2, 2] -= 0.25  # the pixel-centre rule: (c + 0.5) / 2 - 0.5
    assert torch.allclose(item["K"], half)
    assert float(item["flow"][:, 0].mean()) == pytest.approx(0.5 * float(ref["flow"][:, 0].mean()), rel=0.05)


# ---------------------------------------------------------------------- bad input
def test_folder_without_manifest_is_not_a_shard_set(tmp_path):
    with pytest.raises(ShardError, match="not a savo shard set"):
        ShardWindows(tmp_path, "train", seq_len=3)


def test_other_format_version_is_refused(tmp_path, make_shards):
    # version 1 is what savo wrote before K followed the pixel-centre rule: its K would be off
    make_shards(tmp_path, [("train", 5, 0)], fmt=1)
    with pytest.raises(ShardError, match="version 1.*re-run `savo prep`"):
        ShardWindows(tmp_path, "train", seq_len=3)


def test_sequence_longer_than_every_shard(shard_set):
    with pytest.raises(ShardError, match="longest has 8.*--seq-len 8"):
        ShardWindows(shard_set, "train", seq_len=9)


def test_missing_split_and_missing_shard_file(tmp_path, make_shards):
    make_shards(tmp_path, [("train", 5, 0)])
    with pytest.raises(ShardError, match="no shards of split 'val'"):
        ShardWindows(tmp_path, "val", seq_len=3)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    (tmp_path / manifest["shards"][0]["path"]).unlink()
    with pytest.raises(ShardError, match="missing"):
        ShardWindows(tmp_path, "train", seq_len=3)


def test_reads_real_prep_output(odometry_snippet, tmp_path):
    """`savo prep` of the real KITTI snippet: each window is the resized source PNGs, in order."""
    import cv2

    from savo.kitti import read_image
    from savo.prep import PrepConfig, prep

    cache = tmp_path / "cache"
    prep(PrepConfig(data_root=odometry_snippet, layout="odometry", out=cache, split="test", size=(64, 32),
                    workers=1), progress=False)
    ds = ShardWindows(cache, "test", seq_len=5)
    assert ds.size == (64, 32) and len(ds) > 0
    for index in (0, len(ds) - 1):
        path, start = ds.locate(index)
        with h5py.File(path, "r") as f:
            frames = f["frame_index"][start:start + 5]
            sequence = f.attrs["sequence"]
        pngs = sorted((odometry_snippet / "sequences" / sequence / "image_0").glob("*.png"))
        expected = np.stack([cv2.resize(read_image(pngs[i]), (64, 32), interpolation=cv2.INTER_AREA)
                             for i in frames])
        got = (ds[index]["rgb"] * 255).round().byte().permute(0, 2, 3, 1).numpy()
        assert np.array_equal(got, expected)
        assert list(np.diff(frames)) == [1, 1, 1, 1]
