"""The training loss end to end with the truth: a rendered synthetic pair, its true depth and true relative pose.

``T_src_tgt`` (src = t−1, tgt = t) is ``inv(T_w[t−1]) @ T_w[t]`` (docs/conventions.md).
Fed through ``system.losses`` in place of the networks' outputs, the true depth
of frame t and that pose warp frame t−1 onto frame t down to the sensor noise
wherever one depth per pixel can explain the view (the median pixel; occlusion
boundaries stay), and any error in the pose, a 1° yaw, the pose taken in the
world frame or inverted, makes the loss clearly larger. The noise floor is the
same photometric error between two exposures (noise draws) of one view.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Tuple

import numpy as np
import pytest
import torch
import torch.nn as nn

from savo.geometry import inverse_warp, mat_to_pose_vec
from savo.synth.drive import make_drive, render_frame
from savo.synth.render import render_view
from savo.train.losses import appearance_over_scales, photometric_map, window_valid
from savo.train.config import LossWeights, ModelConfig
from savo.train.kinds import make_system

SIZE = (320, 160)   # W, H; at 160x80 the textured frames hold detail near the pixel scale that bilinear warping cannot reproduce
FRAME = 6          # the pair (5, 6) of drive 0 of seed 0: 0.47 m forward in a bend turning 1.6°


class TrueDisparity(nn.Module):
    """Stands in for a DispNet: the true disparity of the frames it is asked for, at one scale."""

    def __init__(self, disp: torch.Tensor) -> None:
        super().__init__()
        self.disp = disp

    def forward(self, image: torch.Tensor, code=None):
        return [self.disp[-image.shape[0]:]]  # sfmlearner asks for the target (the last frame) only


class FixedPose(nn.Module):
    """Stands in for a PoseNet: one given pose vector, no explainability mask."""

    def __init__(self, vec: torch.Tensor, snippet: bool) -> None:
        super().__init__()
        self.vec = vec[:, None] if snippet else vec  # SfMPoseNet: B×S×6 for S sources

    def forward(self, *inputs, with_mask: bool = True, context=None):
        return self.vec, None


def _image(rgb: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(rgb).permute(2, 0, 1).float() / 255.0


def _disparity(depth: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(1.0 / np.where(depth > 0, depth, 1000.0)).float()[None]  # sky: 1 km


@pytest.fixture(scope="module")
def pair():
    drive = make_drive(0, 0, FRAME + 1, SIZE)
    T_w = drive.poses(2)
    (rgb0, depth0, _), (rgb1, depth1, _) = (render_frame(drive, t, T_w[t], 2) for t in (FRAME - 1, FRAME))
    again, _, _ = render_view(drive.world, drive.boxes(FRAME), T_w[FRAME], drive.K, drive.size,  # the view of
                              (drive.seed, drive.drive, FRAME + 1000, 2), float(drive.exposure[FRAME]),  # frame t,
                              moving_from=len(drive.world.boxes))                                # another noise draw
    return {"rgb": torch.stack([_image(rgb0), _image(rgb1)])[None], "disp": torch.stack([_disparity(depth0),
            _disparity(depth1)]), "K": torch.from_numpy(drive.K).float()[None], "T_w": T_w,
            "again": _image(again)[None]}


def _yaw(deg: float) -> np.ndarray:
    a = np.radians(deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    return T


def _loss(pair, preset: str, T_src_tgt: np.ndarray, weights: LossWeights):
    """(photometric term, median per-pixel error of the warped source) of system.losses with the given pose."""
    # the given pose is metric, as the true disparity: PoseNet's free translation (no rescaling by the mean depth)
    system = make_system(preset, ModelConfig(width_mult=0.25, size=SIZE, seq_len=2, scales=1, explainability=False,
                                            pose_scale="free"))
    system.disp_net = TrueDisparity(pair["disp"])
    system.pose_net = FixedPose(mat_to_pose_vec(torch.from_numpy(T_src_tgt).float()[None]), preset == "sfmlearner")
    batch = {"rgb": pair["rgb"], "flow": torch.zeros(1, 1, 2, SIZE[1], SIZE[0]), "K": pair["K"]}
    with torch.no_grad():
        out = system.losses(batch, weights)
    error = photometric_map(out.preds["target"][:, 0], out.preds["warped"][:, 0], weights.ssim_alpha,
                            weights.ssim_window, weights.ssim_kernel)
    return float(out.terms["photometric"]), float(error[out.preds["valid"][:, 0] > 0].median())


@pytest.mark.parametrize("preset", ["flow-lstm", "sfmlearner"])
def test_true_depth_and_pose_reach_the_noise_floor_and_pose_errors_do_not(pair, preset):
    weights = LossWeights()
    T_w = pair["T_w"]
    true = np.linalg.inv(T_w[FRAME - 1]) @ T_w[FRAME]
    assert true[2, 3] > 0.4  # the camera drives forward: frame t sits ahead of frame t−1
    floor = float(photometric_map(pair["rgb"][:, 1], pair["again"], weights.ssim_alpha, weights.ssim_window,
                                  weights.ssim_kernel).median())
    loss, median = _loss(pair, preset, true, weights)
    assert median < 1.5 * floor, (median, floor)
    for wrong in (true @ _yaw(1.0),                               # 1° of yaw
                  T_w[FRAME] @ np.linalg.inv(T_w[FRAME - 1]),      # the relative pose in the world frame
                  np.linalg.inv(true)):                            # T_tgt_src instead of T_src_tgt
        assert _loss(pair, preset, wrong, weights)[0] > 2.0 * loss


def test_warping_from_both_neighbours_inverts_the_pose_for_the_backward_warp(pair):
    # pair_warp=both also warps frame t−1 from frame t through inv(T_src_tgt), with frame t−1's true depth: the
    # truth explains that direction as well, and a pose error shows in both
    T_w = pair["T_w"]
    true = np.linalg.inv(T_w[FRAME - 1]) @ T_w[FRAME]
    forward, _ = _loss(pair, "flow-lstm", true, LossWeights())
    both, _ = _loss(pair, "flow-lstm", true, LossWeights(pair_warp="both"))
    assert both < 1.3 * forward, (both, forward)
    for wrong in (true @ _yaw(1.0), np.linalg.inv(true)):
        assert _loss(pair, "flow-lstm", wrong, LossWeights(pair_warp="both"))[0] > 2.0 * both


class PosePerPair(nn.Module):
    """Stands in for the sequential PoseNet: one given pose vector per (frame t−1, frame t) pair, no mask."""

    def __init__(self, vecs: torch.Tensor) -> None:
        super().__init__()
        self.vecs = vecs

    def forward(self, prev, *inputs, with_mask: bool = True, context=None):
        return self.vecs[-prev.shape[0]:], None  # the last pairs: those of the frames the loss sees


@pytest.fixture(scope="module")
def window():
    """Frames FRAME−2, FRAME−1, FRAME of the same drive with their true depths and camera poses."""
    drive = make_drive(0, 0, FRAME + 1, SIZE)
    T_w = drive.poses(2)
    frames = [render_frame(drive, t, T_w[t], 2) for t in (FRAME - 2, FRAME - 1, FRAME)]
    return {"rgb": torch.stack([_image(rgb) for rgb, _, _ in frames])[None],
            "disp": torch.stack([_disparity(depth) for _, depth, _ in frames]),
            "K": torch.from_numpy(drive.K).float()[None], "T_w": T_w[FRAME - 2:FRAME + 1]}


def _window_photometric(window, steps, weights: LossWeights) -> float:
    """The photometric term of flow-lstm over the 3-frame window, true depths, the given T_{t−1,t} (2 of them)."""
    system = make_system("flow-lstm", ModelConfig(width_mult=0.25, size=SIZE, seq_len=3, scales=1,
                                                 explainability=False, pose_scale="free"))
    system.disp_net = TrueDisparity(window["disp"])
    system.pose_net = PosePerPair(mat_to_pose_vec(torch.from_numpy(np.stack(steps)).float()))
    batch = {"rgb": window["rgb"], "flow": torch.zeros(1, 2, 2, SIZE[1], SIZE[0]), "K": window["K"]}
    with torch.no_grad():
        return float(system.losses(batch, weights).terms["photometric"])


def _two_step_error(window, steps, pair_warp: str) -> Tuple[float, float]:
    """(the photometric error of the two-step pairs alone, that of the adjacent pairs): pair_span=2 averages
    the two-step pairs with the adjacent ones, which are counted twice as often (two adjacent pairs to one
    two-step pair, in each direction warped)."""
    adjacent = _window_photometric(window, steps, LossWeights(pair_warp=pair_warp))
    spanned = _window_photometric(window, steps, LossWeights(pair_warp=pair_warp, pair_span=2))
    return 3 * spanned - 2 * adjacent, adjacent


@pytest.mark.parametrize("pair_warp", ["previous", "both"])
def test_a_span_of_two_warps_across_two_steps_through_the_composed_pose(window, pair_warp):
    # pair_span=2 adds frame 2 warped from frame 0 (with both, frame 0 from frame 2 too) through
    # T_{0,2} = T_{0,1}·T_{1,2}, with the target's true depth: the truth explains the two-step baseline as
    # well as the one-step one, and an error in the steps (a 1° yaw each, or steps inverted) shows in it
    T_w = window["T_w"]
    true = [np.linalg.inv(T_w[t - 1]) @ T_w[t] for t in (1, 2)]
    assert true[0][2, 3] > 0.4 and true[1][2, 3] > 0.4  # two steps of forward driving: a baseline near 1 m
    two_step, adjacent = _two_step_error(window, true, pair_warp)
    assert two_step < 1.5 * adjacent, (two_step, adjacent)
    for wrong in ([T @ _yaw(1.0) for T in true], [np.linalg.inv(T) for T in true]):
        assert _two_step_error(window, wrong, pair_warp)[0] > 2.0 * two_step


@pytest.mark.parametrize("pair_warp", ["previous", "both"])
def test_the_two_step_pairs_are_frame_2_from_frame_0_with_frame_2s_depth(window, pair_warp):
    # the same error assembled by hand: target frame 2, source frame 0, frame 2's depth and
    # T_{0,2} = inv(T_w0)·T_w2 taken from the camera poses directly (and with both the reverse pair)
    T_w = window["T_w"]
    true = [np.linalg.inv(T_w[t - 1]) @ T_w[t] for t in (1, 2)]
    T_02 = torch.from_numpy(np.linalg.inv(T_w[0]) @ T_w[2]).float()[None]
    rgb, disp, K = window["rgb"][0], window["disp"], window["K"]
    weights = LossWeights(pair_warp=pair_warp)
    expected = appearance_over_scales(rgb[2:3], rgb[0:1], [disp[2:3]], T_02, K, None, weights, 1)[0]
    if pair_warp == "both":
        back = appearance_over_scales(rgb[0:1], rgb[2:3], [disp[0:1]], torch.linalg.inv(T_02), K, None, weights, 1)[0]
        expected = 0.5 * (expected + back)
    assert _two_step_error(window, true, pair_warp)[0] == pytest.approx(float(expected), rel=2e-3)


def _hand_lowest_error(window, T_01: torch.Tensor, T_12: torch.Tensor, weights: LossWeights) -> float:
    """pair_warp=both, pair_reduce=min over the 3-frame window assembled from the warp and the per-pixel error:
    frame 0 from frame 1, frame 1 from frames 0 and 2 (the lower error per pixel), frame 2 from frame 1."""
    rgb, disp, K = window["rgb"][0], window["disp"], window["K"]

    def error(t: int, s: int, T_src_tgt: torch.Tensor):
        warped, valid = inverse_warp(rgb[s:s + 1], 1.0 / disp[t:t + 1], T_src_tgt[None], K)
        return (photometric_map(rgb[t:t + 1], warped, weights.ssim_alpha, weights.ssim_window),
                window_valid(valid, weights.ssim_window))

    inv = torch.linalg.inv
    (e10, v10), (e12, v12) = error(1, 0, T_01), error(1, 2, inv(T_12))
    lowest = torch.where(v10 > 0, torch.where(v12 > 0, torch.minimum(e10, e12), e10), e12)
    seen = ((v10 > 0) | (v12 > 0)).float()
    (e01, v01), (e21, v21) = error(0, 1, inv(T_01)), error(2, 1, T_12)
    total = (e01 * v01).sum() + (lowest * seen).sum() + (e21 * v21).sum()
    return float(total / (v01.sum() + seen.sum() + v21.sum()))


def test_the_lowest_error_of_both_neighbours_is_taken_per_pixel_of_the_middle_frame(window):
    # pair_reduce=min scores each pixel of frame 1 by the better of its two warps (frame 0's view or frame 2's),
    # frames 0 and 2 by their one neighbour: the same number assembled by hand from the camera poses
    T_w = window["T_w"]
    true = [np.linalg.inv(T_w[t - 1]) @ T_w[t] for t in (1, 2)]
    weights = LossWeights(pair_warp="both", pair_reduce="min")
    lowest = _window_photometric(window, true, weights)
    T_01, T_12 = (torch.from_numpy(T).float() for T in true)
    assert lowest == pytest.approx(_hand_lowest_error(window, T_01, T_12, weights), rel=2e-3)
    # the per-pixel minimum lies below the mean over the pairs, and a pose error still shows
    assert lowest < _window_photometric(window, true, LossWeights(pair_warp="both"))
    assert _window_photometric(window, [T @ _yaw(1.0) for T in true], weights) > 2.0 * lowest
    # with one source per target (pair_warp=previous) the minimum is the mean
    assert _window_photometric(window, true, LossWeights(pair_reduce="min")) == pytest.approx(
        _window_photometric(window, true, LossWeights()), rel=1e-6)


def _hand_error(window, pairs, weights: LossWeights) -> float:
    """The photometric term of one group of (target, source, T_src_tgt) pairs: the warp and the per-pixel error
    over the pairs' counted pixels, from the camera poses directly."""
    rgb, disp, K = window["rgb"][0], window["disp"], window["K"]
    targets = torch.stack([rgb[t] for t, _, _ in pairs])
    sources = torch.stack([rgb[s] for _, s, _ in pairs])
    disps = torch.stack([disp[t] for t, _, _ in pairs])
    T = torch.stack([T for _, _, T in pairs])
    return float(appearance_over_scales(targets, sources, [disps], T, K.expand(len(pairs), 3, 3), None, weights, 1)[0])


@pytest.mark.parametrize("pair_warp", ["previous", "both"])
def test_context_frames_are_no_targets_and_the_last_of_them_a_source(window, pair_warp):
    # loss.context_frames=2 on the 3-frame window: frames 0 and 1 feed only the contexts, frame 2 is the one
    # target, warped from frame 1 (a source only: with both no backward warp into it). context_frames=1: frame 0
    # is no target, so with both frame 1 is warped from frames 0 and 2 and frame 2 from frame 1, a mean over the
    # three pairs; with previous that is the default's pairing
    T_w = window["T_w"]
    true = [np.linalg.inv(T_w[t - 1]) @ T_w[t] for t in (1, 2)]
    T_01, T_12 = (torch.from_numpy(T).float() for T in true)
    inv = torch.linalg.inv
    weights = LossWeights(pair_warp=pair_warp)
    last = _window_photometric(window, true, replace(weights, context_frames=2))
    assert last == pytest.approx(_hand_error(window, [(2, 1, T_12)], weights), rel=2e-3)
    one = _window_photometric(window, true, replace(weights, context_frames=1))
    if pair_warp == "both":
        adjacent = _hand_error(window, [(1, 0, T_01), (2, 1, T_12)], weights)
        backward = _hand_error(window, [(1, 2, inv(T_12))], weights)
        assert one == pytest.approx((2 * adjacent + backward) / 3, rel=2e-3)
        assert one != pytest.approx(_window_photometric(window, true, weights), rel=1e-3)  # frame 0 left out
    else:
        assert one == _window_photometric(window, true, weights)
    assert _window_photometric(window, [T @ _yaw(1.0) for T in true], replace(weights, context_frames=2)) > 2.0 * last
