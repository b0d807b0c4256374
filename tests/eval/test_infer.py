"""Checkpoint inference (savo.eval.infer) and `savo eval --checkpoint` on a tiny synthetic world.

The session fixture renders two odometry sequences with savo synth, preps them
with the Farnebäck backend and trains flow-lstm for two steps. Expectations
come from elsewhere: flows recomputed with cv2 directly, one batched
``system.losses`` pass over the whole sequence, hand-composed poses, the
synthetic dense depth.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

SYNTH_SIZE = (128, 40)
PREP_SIZE = (64, 32)
FRAMES = 8
SEQ_LEN = 3


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="session")
def trained(tmp_path_factory):
    """A synthetic odometry tree, its shards and a flow-lstm checkpoint trained for 2 steps."""
    import torch

    from savo.prep.config import PrepConfig
    from savo.prep.pipeline import prep
    from savo.synth import synthesize
    from savo.train.config import build_config
    from savo.train.trainer import train

    torch.set_num_threads(1)
    base = tmp_path_factory.mktemp("infer")
    root = base / "odo"
    synthesize(root, layout="odometry", drives=2, frames=FRAMES, size=SYNTH_SIZE, seed=3, progress=False)
    prep(PrepConfig(data_root=root, layout="odometry", out=base / "cache", size=PREP_SIZE, min_flow=0.0,
                    window=SEQ_LEN, val_fraction=0.0, workers=1, seqs=("00",)), progress=False)
    config = build_config(cli=dict(data=base / "cache", out=base / "run", ablation="flow-lstm", steps=2,
                                   batch_size=1, seq_len=SEQ_LEN, width_mult=0.25, device="cpu", ckpt_every=1))
    result = train(config, progress=False)
    return {"root": root, "data": base / "cache", "ckpt": result.last_checkpoint, "base": base}


@pytest.fixture(scope="session")
def stream01(trained):
    from savo.eval.run import find_sequence

    return find_sequence(trained["root"], "01")


def _run_main(argv, capsys):
    from savo.cli import main

    try:
        main([str(a) for a in argv])
        code = 0
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr()


# --------------------------------------------------------------------------- composition
def _rot_y(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def test_compose_forward_motion_gives_increasing_z():
    from savo.eval.infer import compose

    step = np.eye(4)
    step[2, 3] = 0.5  # camera t sits 0.5 m ahead (+z) of camera t-1, in camera t-1's frame
    poses = compose([step] * 4)
    assert poses.shape == (5, 4, 4)
    np.testing.assert_allclose(poses[0], np.eye(4))
    np.testing.assert_allclose(poses[:, 2, 3], [0, 0.5, 1.0, 1.5, 2.0])


def test_compose_turning_camera_by_hand():
    from savo.eval.infer import compose

    step = np.eye(4)
    step[:3, :3] = _rot_y(90)
    step[:3, 3] = [0, 0, 1]
    poses = compose([step, step])
    # one metre forward, turn 90° about y, then one metre along the new forward axis (+x of the world)
    np.testing.assert_allclose(poses[1, :3, 3], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(poses[2, :3, 3], [1, 0, 1], atol=1e-12)
    np.testing.assert_allclose(poses[2, :3, :3], _rot_y(180), atol=1e-12)


class _ForwardStub:
    """A stand-in system whose predict_step always says: 0.3 m forward."""

    class preset:
        sequential = True
        name = "stub"

    def init_state(self):
        return {}

    def predict_stream(self, frames, want_depth=False, batch=1):
        from savo.train.system import stream_by_steps

        return stream_by_steps(self, frames, want_depth)

    def predict_step(self, prev, rgb, flow, state):
        import torch

        assert (prev is None) == (flow is None)
        T = torch.eye(4)[None].clone()
        if prev is not None:
            T[0, 2, 3] = 0.3
        return torch.ones(1, 1, *rgb.shape[-2:]), T, state


def test_run_system_composes_stream_steps(stream01):
    from savo.eval.infer import FramePrep, FrameSource, run_system

    source = FrameSource(FramePrep(PREP_SIZE, PREP_SIZE, "farneback", {}), "cpu")
    run = run_system(_ForwardStub(), source, stream01.image_paths, progress=False)
    np.testing.assert_allclose(run.poses[:, 2, 3], 0.3 * np.arange(FRAMES), atol=1e-6)


class _Recorder(_ForwardStub):
    """Records the inputs predict_step gets."""

    def __init__(self):
        self.seen = []

    def predict_step(self, prev, rgb, flow, state):
        self.seen.append((rgb.clone(), None if flow is None else flow.clone()))
        return super().predict_step(prev, rgb, flow, state)


def test_training_size_other_than_shard_size_resizes_frames_and_flow(trained, stream01):
    import torch
    import torch.nn.functional as F

    from savo.eval.infer import FramePrep, FrameSource, run_system

    rec = _Recorder()
    source = FrameSource(FramePrep(PREP_SIZE, (32, 32), "farneback", {}), "cpu")
    run_system(rec, source, stream01.image_paths[:3], progress=False)
    rgb, flow = _independent_inputs(trained, dataclasses.replace(stream01, image_paths=stream01.image_paths[:3]))
    assert rec.seen[0][1] is None
    for t, (x, f) in enumerate(rec.seen):
        assert x.shape == (1, 3, 32, 32) and 0 <= x.min() and x.max() <= 1
        if t:
            want = F.interpolate(flow[0, t - 1:t], size=(32, 32), mode="bilinear", align_corners=False)
            want = want * torch.tensor([0.5, 1.0]).view(1, 2, 1, 1)  # 64 -> 32 px wide, height unchanged
            torch.testing.assert_close(f, want, atol=1e-3, rtol=1e-3)


def _mean_pose(Ts):
    """Mean of 4×4 poses by hand: translations averaged, rotation from the mean of cv2.Rodrigues' vectors."""
    import cv2

    out = np.eye(4)
    out[:3, :3] = cv2.Rodrigues(np.mean([cv2.Rodrigues(T[:3, :3])[0] for T in Ts], 0))[0]
    out[:3, 3] = np.mean([T[:3, 3] for T in Ts], 0)
    return out


@pytest.mark.parametrize("seq_len", [3, 5])
def test_sfmlearner_mean_steps_average_every_snippets_prediction_of_a_step(trained, stream01, seq_len):
    import torch

    from savo.eval.infer import FramePrep, FrameSource, run_system
    from savo.train.config import ModelConfig
    from savo.train.kinds import make_system

    torch.manual_seed(0)
    system = make_system("sfmlearner", ModelConfig(width_mult=0.25, size=PREP_SIZE, seq_len=seq_len)).eval()
    n = 7
    paths = stream01.image_paths[:n]
    source = FrameSource(FramePrep(PREP_SIZE, PREP_SIZE, "farneback", {}), "cpu")
    run = run_system(system, source, paths, progress=False, batch=2)
    rgb, _ = _independent_inputs(trained, dataclasses.replace(stream01, image_paths=paths))
    held = {t: [] for t in range(1, n)}  # step t-1 -> t: its prediction by every snippet that holds it
    with torch.no_grad():
        for start in range(n - seq_len + 1):
            T = system.losses({"rgb": rgb[:, start:start + seq_len], "K": torch.eye(3)[None] * 30})
            for j in range(seq_len - 1):
                held[start + j + 1].append(T.preds["T_src_tgt"][0, j].double().numpy())
    expected = [np.eye(4)]
    for t in range(1, n):
        expected.append(expected[-1] @ _mean_pose(held[t]))
    np.testing.assert_allclose(run.poses, np.stack(expected), atol=1e-5)
    # the snippets disagree, so the mean is not any one snippet's reading
    assert max(np.abs(held[t][0][:3, 3] - held[t][-1][:3, 3]).max() for t in range(2, n - 1)) > 1e-4


@pytest.mark.parametrize("n, length, want", [
    (7, 3, [0, 0.5, 1.5, 2.5, 3.5, 4]),         # the ends are held by one snippet, the rest by two
    (6, 4, [0, 0.5, 1, 1.5, 2]),                # held by 1, 2, 3, 2, 1 snippets
    (2, 3, [0]),                                # one padded snippet; its steps past frame 1 dropped
])
def test_each_step_is_averaged_over_exactly_the_snippets_that_hold_it(n, length, want):
    import torch

    from savo.train.snippet import mean_of_overlapping_steps

    starts = max(n - length + 1, 1)
    T = torch.eye(4).repeat(starts, 1, length - 1, 1, 1)  # S×1×(L−1)×4×4
    for s in range(starts):
        T[s, :, :, 0, 3] = float(s)  # snippet s moves every step by s along x
    T[:, :, :, 1, 3] = 1.0
    got = mean_of_overlapping_steps(T, n)[0]
    assert got.shape == (n - 1, 4, 4)
    np.testing.assert_allclose(got[:, 0, 3].numpy(), want, atol=1e-6)  # mean of the starts holding each step
    np.testing.assert_allclose(got[:, 1, 3].numpy(), 1.0, atol=1e-6)
    np.testing.assert_allclose(got[:, :3, :3].numpy(), np.broadcast_to(np.eye(3), (n - 1, 3, 3)), atol=1e-6)


def test_two_frame_snippets_give_one_prediction_a_step(trained, stream01):
    import torch

    from savo.eval.infer import FramePrep, FrameSource, run_system
    from savo.train.config import ModelConfig
    from savo.train.kinds import make_system

    torch.manual_seed(0)
    system = make_system("sfmlearner", ModelConfig(width_mult=0.25, size=PREP_SIZE, seq_len=2)).eval()
    source = FrameSource(FramePrep(PREP_SIZE, PREP_SIZE, "farneback", {}), "cpu")
    paths = stream01.image_paths[:5]
    mean = run_system(system, source, paths, progress=False).poses
    rgb, _ = _independent_inputs(trained, dataclasses.replace(stream01, image_paths=paths))
    expected = [np.eye(4)]
    with torch.no_grad():
        for t in range(1, 5):  # the pair t-1, t alone
            out = system.losses({"rgb": rgb[:, t - 1:t + 1], "K": torch.eye(3)[None] * 30})
            expected.append(expected[-1] @ out.preds["T_src_tgt"][0, 0].double().numpy())
    assert np.abs(mean[:, :3, 3]).max() > 1e-6
    np.testing.assert_allclose(mean, np.stack(expected), atol=1e-6)


@pytest.fixture(scope="session")
def trained_sfmlearner(trained):
    """A sfmlearner checkpoint (3-frame snippets) trained for one step on the shards of ``trained``."""
    import torch

    from savo.train.config import build_config
    from savo.train.trainer import train

    torch.manual_seed(0)
    config = build_config(cli=dict(data=trained["data"], out=trained["base"] / "run_sfm", ablation="sfmlearner",
                                   steps=1, batch_size=1, seq_len=SEQ_LEN, width_mult=0.25, device="cpu",
                                   ckpt_every=1))
    return train(config, progress=False).last_checkpoint


def test_savo_predict_dir_gives_the_trajectory_savo_eval_scores(trained_sfmlearner, stream01, tmp_path):
    from savo.eval.infer import predict_trajectory
    from savo.kitti import read_poses
    from savo.commands.predict import predict

    folder = Path(stream01.image_paths[0]).parent
    summary = predict(trained_sfmlearner, folder=folder, out=tmp_path / "p", device="cpu", progress=False)
    poses = read_poses(summary.poses)
    assert np.abs(poses[:, :3, 3]).max() > 1e-6
    np.testing.assert_allclose(poses, predict_trajectory(trained_sfmlearner, stream01, device="cpu", progress=False),
                               atol=1e-6)


# --------------------------------------------------------------------------- against the batched model
def _independent_inputs(trained, stream):
    """rgb 1×N×3×H×W and flow 1×(N−1)×2×H×W recomputed with cv2 and the manifest's parameters."""
    import cv2
    import torch

    from savo.kitti import read_image

    prep = json.loads((trained["data"] / "manifest.json").read_text())["config"]
    assert prep["flow"] == "farneback"
    p = prep["flow_params"]
    rgbs = [cv2.resize(read_image(path), PREP_SIZE, interpolation=cv2.INTER_AREA) for path in stream.image_paths]
    grays = [cv2.cvtColor(x, cv2.COLOR_RGB2GRAY) for x in rgbs]
    flows = [cv2.calcOpticalFlowFarneback(a, b, None, p["pyr_scale"], p["levels"], p["winsize"], p["iterations"],
                                          p["poly_n"], p["poly_sigma"], 0) for a, b in zip(grays, grays[1:])]
    rgb = torch.from_numpy(np.stack(rgbs)).permute(0, 3, 1, 2).float()[None] / 255.0
    flow = torch.from_numpy(np.stack(flows)).permute(0, 3, 1, 2).float()[None]
    return rgb, flow


def test_streaming_equals_one_batched_forward(trained, stream01):
    import cv2
    import torch

    from savo.eval.infer import predict_depth_sequence, predict_trajectory
    from savo.train.checkpoint import load_system


    system, _ = load_system(trained["ckpt"], "cpu")
    rgb, flow = _independent_inputs(trained, stream01)
    with torch.no_grad():
        # every frame's disparity (the loss itself needs only the targets', frames 1..L−1)
        out = system.losses({"rgb": rgb, "flow": flow, "K": torch.eye(3)[None] * 30}, all_disps=True)
    assert out.preds["disp_frames"] == list(range(FRAMES))
    T = out.preds["T_src_tgt"][0].double().numpy()
    expected = [np.eye(4)]
    for step in T:
        expected.append(expected[-1] @ step)
    poses = predict_trajectory(trained["ckpt"], stream01, device="cpu", progress=False)
    assert poses.shape == (FRAMES, 4, 4)
    np.testing.assert_allclose(poses, np.stack(expected), atol=2e-5)

    depths = predict_depth_sequence(trained["ckpt"], stream01, device="cpu", progress=False)
    disp = out.preds["disp"][0, :, 0].numpy()
    assert len(depths) == FRAMES
    for d, ref in zip(depths, disp):
        assert d.shape == (SYNTH_SIZE[1], SYNTH_SIZE[0])
        want = cv2.resize(1.0 / ref, SYNTH_SIZE, interpolation=cv2.INTER_LINEAR)
        np.testing.assert_allclose(d, want, rtol=1e-4)


def test_depth_predictor_uses_previous_frames_at_original_size(trained, stream01):
    from savo.eval.infer import depth_predictor, predict_depth_sequence, previous_frames

    paths = stream01.image_paths
    assert previous_frames(paths[0], SEQ_LEN - 1) == []
    assert previous_frames(paths[1], SEQ_LEN - 1) == [paths[0]]
    assert previous_frames(paths[5], SEQ_LEN - 1) == [paths[3], paths[4]]
    predict = depth_predictor(trained["ckpt"], device="cpu")
    depth = predict(paths[5])
    assert depth.shape == (SYNTH_SIZE[1], SYNTH_SIZE[0])
    assert np.all(np.isfinite(depth)) and depth.min() > 0
    window = dataclasses.replace(stream01, image_paths=paths[3:6], frame_numbers=stream01.frame_numbers[3:6])
    np.testing.assert_allclose(depth, predict_depth_sequence(trained["ckpt"], window, device="cpu",
                                                             progress=False)[-1], rtol=1e-5)


# --------------------------------------------------------------------------- dense depth ground truth
def test_dense_depth_ground_truth_as_prediction_scores_zero(stream01, monkeypatch):
    import cv2

    from savo.eval import infer

    depth_dir = infer.dense_depth_dir(stream01)
    assert depth_dir == stream01.root / "sequences" / "01" / "depth_2"
    raw = [cv2.imread(str(depth_dir / f"{p.stem}.png"), cv2.IMREAD_UNCHANGED) for p in stream01.image_paths]
    gts = [r.astype(np.float64) / 256.0 for r in raw]
    assert all(r.dtype == np.uint16 for r in raw)
    calls = []

    def fake(checkpoint, stream, **kw):
        calls.append(stream.sequence)
        return [2.0 * g for g in gts]  # off by a global factor: median scaling removes it

    monkeypatch.setattr(infer, "predict_depth_sequence", fake)
    result = infer.evaluate_depth_on_stream("unused.pt", stream01)
    assert calls == ["01"] and result["images"] == FRAMES
    for key in ("abs_diff", "abs_rel", "sq_rel", "rmse", "rmse_log"):
        assert result[key] == pytest.approx(0.0, abs=1e-9)
    assert result["a1"] == result["a2"] == result["a3"] == 1.0
    assert result["scale_median"] == pytest.approx(0.5)


def test_missing_dense_depth_names_the_file(stream01, tmp_path):
    from savo.errors import DataError
    from savo.eval.infer import evaluate_depth_on_stream

    with pytest.raises(DataError, match="000000.png"):
        evaluate_depth_on_stream("unused.pt", stream01, depth_dir=tmp_path)


# --------------------------------------------------------------------------- the command line
def test_eval_checkpoint_end_to_end(trained, tmp_path, capsys):
    from savo.kitti import read_poses

    out = tmp_path / "res"
    code, cap = _run_main(["eval", "--data-root", trained["root"], "--seq", "01", "--checkpoint", trained["ckpt"],
                           "--device", "cpu", "--out", out, "--segment-lengths", "1,2"], capsys)
    assert code == 0, cap.err
    result = json.loads((out / "01.json").read_text())
    for key in ("sequence", "method", "frames", "align", "ate", "snippet_ate_mean", "snippet_ate_std", "t_err",
                "r_err", "rpe_trans", "rpe_rot", "scale", "gt_length_m"):
        assert key in result
    assert result["frames"] == FRAMES and result["method"].startswith("checkpoint:")
    assert np.isfinite(result["ate"]) and result["ate"] >= 0
    pred = read_poses(out / "pred_01.txt")
    assert pred.shape == (FRAMES, 4, 4)
    np.testing.assert_allclose(pred[0], np.eye(4), atol=1e-9)
    assert (out / "trajectory_01.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "5-frame ATE" in cap.out


@pytest.mark.parametrize("kind", ["garbage", "foreign", "version"])
def test_bad_checkpoint_exits_2_with_one_line(trained, tmp_path, capsys, kind):
    import torch

    bad = tmp_path / "bad.pt"
    if kind == "garbage":
        bad.write_bytes(b"not a checkpoint at all")
    elif kind == "foreign":
        torch.save({"state_dict": {}}, bad)
    else:
        torch.save({"format": "savo-checkpoint", "version": 99}, bad)
    code, cap = _run_main(["eval", "--data-root", trained["root"], "--seq", "01", "--checkpoint", bad,
                           "--device", "cpu", "--out", tmp_path / "o"], capsys)
    assert code == 2
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and "bad.pt" in lines[0]
    if kind == "version":
        assert "version 99" in lines[0]


def test_checkpoint_carries_its_prep_settings(trained, tmp_path):
    # The checkpoint records how frames and flow were prepared, so it runs without its shard set
    # and gives the same trajectory; a checkpoint without that record (older runs) needs the shard set.
    import numpy as np
    import torch

    from savo.errors import CheckpointError
    from savo.eval.infer import predict_trajectory
    from savo.eval.run import find_sequence

    stream = find_sequence(trained["root"], "01")
    data = torch.load(trained["ckpt"], map_location="cpu", weights_only=True)
    config = json.loads(data["config"])
    manifest = json.loads((trained["data"] / "manifest.json").read_text())["config"]
    assert config["prep"] == {"size": manifest["size"], "flow": manifest["flow"],
                              "flow_params": manifest["flow_params"]}
    config["config"]["data"] = str(tmp_path / "gone")
    data["config"] = json.dumps(config)
    moved = tmp_path / "moved.pt"
    torch.save(data, moved)
    expected = predict_trajectory(trained["ckpt"], stream, device="cpu", progress=False)
    np.testing.assert_allclose(predict_trajectory(moved, stream, device="cpu", progress=False), expected,
                               atol=1e-6)
    del config["prep"]
    data["config"] = json.dumps(config)
    torch.save(data, moved)
    with pytest.raises(CheckpointError, match="manifest.json"):
        predict_trajectory(moved, stream, device="cpu", progress=False)


def test_eval_depth_split_end_to_end_on_raw_layout(trained, tmp_path, capsys):
    from savo.eval.infer import dense_depth_dir, evaluate_depth_on_stream
    from savo.kitti import find_raw_drives
    from savo.synth import synthesize

    raw = tmp_path / "raw"
    synthesize(raw, layout="raw", drives=1, frames=4, size=SYNTH_SIZE, seed=1, progress=False)
    drive = "2011_09_26/2011_09_26_drive_0001_sync"
    split = tmp_path / "split.txt"
    split.write_text(f"{drive} 1 l\n{drive}/image_02/data/0000000003.png\n")
    out = tmp_path / "d"
    code, cap = _run_main(["eval", "--depth", "--data-root", raw, "--split-file", split, "--checkpoint",
                           trained["ckpt"], "--device", "cpu", "--out", out], capsys)
    assert code == 0, cap.err
    result = json.loads((out / "depth.json").read_text())
    assert result["images"] == 2 and 0 < result["abs_rel"] < 10 and 0 <= result["a1"] <= 1
    assert "abs_rel" in cap.out

    stream = next(s for s in find_raw_drives(raw) if s.camera == "image_02")
    assert dense_depth_dir(stream) == raw / drive / "depth_02" / "data"
    dense = evaluate_depth_on_stream(trained["ckpt"], stream, device="cpu", progress=False)
    assert dense["images"] == 4 and 0 < dense["abs_rel"] < 10


# --------------------------------------------------------------------------- batched inference
def _frames(trained, stream, size=PREP_SIZE):
    from savo.eval.infer import FramePrep, FrameSource

    source = FrameSource(FramePrep(PREP_SIZE, size, "farneback", {}), "cpu")
    return source, list(source.sequence(stream.image_paths, progress=False))


@pytest.mark.parametrize("batch", [1, 3, 16])
def test_batched_sequential_stream_equals_frame_by_frame(trained, stream01, batch):
    # the frame-by-frame reference is predict_step with its state carried (stream_by_steps)
    from savo.train.checkpoint import load_system
    from savo.train.system import stream_by_steps

    system, _ = load_system(trained["ckpt"], "cpu")
    _, frames = _frames(trained, stream01)
    ref = stream_by_steps(system, iter(frames), want_depth=True)
    got = system.predict_stream(iter(frames), want_depth=True, batch=batch)
    assert got.T_src_tgt.shape == (1, FRAMES - 1, 4, 4) and got.disp.shape == ref.disp.shape
    np.testing.assert_allclose(got.T_src_tgt.numpy(), ref.T_src_tgt.numpy(), atol=1e-5)
    np.testing.assert_allclose(got.disp.numpy(), ref.disp.numpy(), rtol=1e-5, atol=1e-5)


def test_batched_sfmlearner_stream_equals_unbatched(trained, stream01):
    import torch

    from savo.train.config import ModelConfig
    from savo.train.kinds import make_system

    torch.manual_seed(1)
    system = make_system("sfmlearner", ModelConfig(width_mult=0.25, size=PREP_SIZE, seq_len=3)).eval()
    _, frames = _frames(trained, stream01)
    one = system.predict_stream(iter(frames), want_depth=True, batch=1)
    with torch.no_grad():  # DispNet on each frame alone
        alone = torch.stack([system.disp_net(x)[0][:, 0] for x, _ in frames], 1)
    for batch in (3, 16):
        got = system.predict_stream(iter(frames), want_depth=True, batch=batch)
        np.testing.assert_allclose(got.T_src_tgt.numpy(), one.T_src_tgt.numpy(), atol=1e-5)
        np.testing.assert_allclose(got.disp.numpy(), alone.numpy(), rtol=1e-5, atol=1e-5)
    assert np.abs(one.T_src_tgt[0, :, :3, 3].numpy()).max() > 1e-6


def test_depth_predictor_many_equals_one_window_at_a_time(trained, stream01):
    from savo.eval.infer import depth_predictor, predict_depth_sequence

    paths = stream01.image_paths
    chosen = [paths[6], paths[0], paths[5], paths[1], paths[7]]  # windows of 3, 1, 3, 2 and 3 frames
    predict = depth_predictor(trained["ckpt"], device="cpu", batch=2)
    got = predict.many(chosen)
    for path, depth in zip(chosen, got):
        i = paths.index(path)
        window = dataclasses.replace(stream01, image_paths=paths[max(0, i - 2):i + 1],
                                     frame_numbers=stream01.frame_numbers[max(0, i - 2):i + 1])
        want = predict_depth_sequence(trained["ckpt"], window, device="cpu", progress=False, batch=1)[-1]
        assert depth.shape == want.shape
        np.testing.assert_allclose(depth, want, rtol=1e-5)


def test_eval_reports_frames_per_second_and_rejects_a_bad_batch(trained, tmp_path, capsys):
    out = tmp_path / "res"
    code, cap = _run_main(["eval", "--data-root", trained["root"], "--seq", "01", "--checkpoint", trained["ckpt"],
                           "--device", "cpu", "--out", out, "--segment-lengths", "1,2", "--batch", "4",
                           "--threads", "1"], capsys)
    assert code == 0, cap.err
    result = json.loads((out / "01.json").read_text())
    assert result["inference_frames"] == FRAMES and result["inference_batch"] == 4 and result["threads"] == 1
    assert result["inference_s"] > 0
    assert result["frames_per_s"] == pytest.approx(FRAMES / result["inference_s"])
    assert "frames/s" in cap.out
    for bad in ("0", "-2"):
        code, cap = _run_main(["eval", "--data-root", trained["root"], "--seq", "01", "--checkpoint",
                               trained["ckpt"], "--device", "cpu", "--out", out, "--batch", bad], capsys)
        assert code == 2
        lines = cap.err.strip().splitlines()
        assert len(lines) == 1 and f"--batch {bad}" in lines[0] and "Traceback" not in cap.err


def test_dense_depth_is_scored_in_kittis_crop_by_default(stream01, monkeypatch):
    """Outside the Garg crop the prediction is garbage: the default score ignores it, crop="none" does not."""
    from savo.eval import infer
    from savo.eval.depth import crop_mask

    depth_dir = infer.dense_depth_dir(stream01)
    gts = [infer.read_depth_png(p) for p in infer.depth_gt_paths(stream01, depth_dir)]
    inside = crop_mask(gts[0].shape, "garg")
    assert 0.2 < inside.mean() < 0.7                         # the same fractions of rows and columns as on KITTI
    preds = [np.where(inside, 2.0 * g, 55.0) for g in gts]    # exact up to scale inside, wrong outside
    scored = infer.score_depths_on_stream(stream01, preds)
    assert scored["crop"] == "garg" and scored["abs_rel"] == pytest.approx(0.0, abs=1e-9)
    everything = infer.score_depths_on_stream(stream01, preds, crop="none")
    assert everything["crop"] == "none" and everything["abs_rel"] > 0.05
    bands = everything["by_depth"]  # the Abs Rel split by true depth, bands up to the cap
    assert bands[0]["lo"] == 0 and bands[-1]["hi"] == 80
    assert sum(b["abs_rel_part"] for b in bands) == pytest.approx(everything["abs_rel"])
    capped = infer.score_depths_on_stream(stream01, preds, crop="none", max_depth=30.0)["by_depth"]
    assert [(b["lo"], b["hi"]) for b in capped] == [(0, 5), (5, 10), (10, 20), (20, 30)]
