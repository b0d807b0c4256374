"""All networks of one ablation preset, the loss computation shared by training/validation/tests, and
streaming inference.

Pairing of frames (decided here; see docs/contracts.md "savo.train")
-------------------------------------------------------------------
Sequential presets (every preset but ``sfmlearner``): a window of L frames
and L−1 flows. Frame t's context is the LSTM state after the codes of flows
0..t−1 (flow t−1 goes from frame t−1 to frame t); frame 0 gets the initial
(zero) state. Without the LSTM (``flow-wgan``) frame t sees the code of flow
t−1 itself, frame 0 a zero code. Every frame t ≥ 1 is a target, warped from
its previous frame only: ``PoseNet(frame t−1, frame t, disp t) → T_{t−1,t}``
(= ``T_src_tgt``), with the explainability mask on frame t. Backward warping
under forward motion keeps nearly every target pixel inside the source.

``sfmlearner``: the window is one SfMLearner snippet (L = 3 or 5 as in
SfMLearner; any L ≥ 2 works): the target is the centre frame L // 2 and every
other frame is a source; SfMPoseNet sees them stacked and predicts
``T_{s,c}`` for each source s (in frame order, centre skipped). DispNet runs
on the target only with gradients (the other frames' disparities are filled
in without gradients only when ``compute_losses(..., all_disps=True)`` asks). The consecutive
poses of ``preds["T_src_tgt"]`` are derived: ``T_{t−1,t} = T_{t−1,c} @ inv(T_{t,c})``.

Deviations from docs/contracts.md / notes for users of this module
-----------------------------------------------------------------
- For ``sfmlearner``, ``preds["warped"/"valid"/"mask"]`` index the sources of
  the snippet (frame order, centre skipped), not consecutive pairs, and the
  system is built for one L (``ModelConfig.seq_len``): a batch of another
  length raises ConfigError.
- The trajectory term detaches the composed short-range poses by default
  (``LossWeights.trajectory_detach``), against the seed report's collapse to
  zero motion; set it False for the plain symmetric L1.
- ``predict_step`` returns the identity for the first frame of a stream. A trajectory
  composes as ``T_w_c[t] = T_w_c[t−1] @ T_src_tgt`` (T_w_{t−1} @ T_{t−1,t}); DESIGN.md's
  ``@ inv(T_src_tgt)`` contradicts its own definition of ``T_a_b``.
- ``SavoSystem._snippet_poses(snippet)`` (sfmlearner) is used by savo.eval.infer too.
- WGAN weight clipping is applied by ``SavoSystem.after_critic_step(weights)``,
  which the trainer calls after each critic optimiser step (no-op unless the
  preset uses WGAN with ``gradient_penalty == 0``).
- ``compute_losses`` never puts gradients into the discriminator (its
  parameters are frozen while the generator term is built); ``critic_loss``
  uses the detached predictions of the same ``StepOutput``.

Losses: all scales s < ``ModelConfig.scales`` use the disparity and mask of
scale s with images area-downsampled to that size and K scaled accordingly;
appearance terms are averaged over scales, smoothness terms are averaged
with weight 1/2^s. See savo.train.losses for each term's conventions.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Dict, Iterator, List, Optional, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from savo.errors import ConfigError
from savo.geometry import compose, invert_se3, inverse_warp, pose_vec_to_mat, scale_intrinsics
from savo.train import losses as L
from savo.train.models.common import INPUT_NORMS
from savo.train.models import (DispNet, FlowEncoder, PatchGAN, PoseNet, SequenceModel, SfMDispNet, SfMPoseNet,
                               WGANCritic)
from savo.train.presets import Preset, get_preset

MIN_SIZE = 32  # PatchGAN and the 4-scale pyramid need at least 32 pixels each way


@dataclass
class ModelConfig:
    """Network options. ``size`` is (W, H) of the training images; defaults are the paper's."""

    width_mult: float = 1.0
    size: Tuple[int, int] = (416, 128)
    seq_len: int = 9
    lstm_hidden: int = 128
    explainability: bool = True
    scales: int = 4
    input_norm: str = "centered"        # centered: (x − 0.5) / 0.5 as SfMLearner | none: images in [0, 1]
    pose_disp_grad: bool = True         # sequential PoseNet: gradients flow into DispNet through its disp input

    def __post_init__(self) -> None:
        self.size = tuple(int(v) for v in self.size)  # type: ignore[assignment]
        if not (0 < self.width_mult <= 4):
            raise ConfigError(f"width_mult must be in (0, 4], got {self.width_mult}; use e.g. 1.0 or 0.25.")
        if len(self.size) != 2 or min(self.size) < MIN_SIZE:
            raise ConfigError(f"image size must be WxH with both at least {MIN_SIZE}, got {self.size}.")
        if self.seq_len < 2:
            raise ConfigError(f"seq_len must be at least 2, got {self.seq_len}.")
        if not 1 <= self.scales <= 4:
            raise ConfigError(f"scales must be 1..4, got {self.scales}.")
        if self.lstm_hidden < 1:
            raise ConfigError(f"lstm_hidden must be positive, got {self.lstm_hidden}.")
        if self.input_norm not in INPUT_NORMS:
            raise ConfigError(f"input_norm must be one of {', '.join(INPUT_NORMS)}, got {self.input_norm!r}.")


@dataclass
class LossWeights:
    """Loss weights and loss options (defaults of DESIGN.md; every one is an option).

    ``total = appearance·(photometric + mask_reg·mask_reg_term) + smooth·smooth
    + trajectory·trajectory + gan·gan + cycle·cycle``. ``gradient_penalty`` > 0
    switches WGAN from weight clipping (``wgan_clip``) to WGAN-GP.
    """

    appearance: float = 0.75
    smooth: float = 1e-3                # monodepth2's scale for the edge-aware, mean-normalised term (0.1 flattens)
    trajectory: float = 0.14
    gan: float = 0.01
    ssim_alpha: float = 0.85
    mask_reg: float = 0.2
    cycle: float = 0.0
    intervals: Tuple[int, ...] = (2, 4, 8)
    ssim_window: int = 3
    wgan_clip: float = 0.01
    gradient_penalty: float = 0.0
    trajectory_detach: bool = True
    ssim_valid: str = "window"          # window: SSIM only where its whole window is in view | pixel
    ssim_kernel: str = "gaussian"       # gaussian (σ 1.5 px, kornia's values) | box (monodepth2)
    photo_norm: str = "valid"           # valid: mean over counted pixels | all: mean over all (SfMLearner)
    smooth_kind: str = "edge_aware"     # edge_aware (monodepth2) | second_order (SfMLearner)
    smooth_target: str = "disp"         # disp | depth: the map the smoothness acts on
    smooth_decay: float = 2.0           # per-scale divisor of the smoothness (SfmLearner-Pytorch: 2.3)

    def __post_init__(self) -> None:
        self.intervals = tuple(int(k) for k in self.intervals)
        for name, allowed in (("ssim_valid", ("window", "pixel")), ("photo_norm", ("valid", "all")),
                              ("ssim_kernel", ("gaussian", "box")),
                              ("smooth_kind", ("edge_aware", "second_order")), ("smooth_target", ("disp", "depth"))):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"loss option {name} must be one of {', '.join(allowed)}, "
                                  f"got {getattr(self, name)!r}.")
        if not self.smooth_decay >= 1:
            raise ConfigError(f"smooth_decay must be at least 1, got {self.smooth_decay}.")
        for name in ("appearance", "smooth", "trajectory", "gan", "mask_reg", "cycle", "wgan_clip",
                     "gradient_penalty"):
            if getattr(self, name) < 0:
                raise ConfigError(f"loss weight {name} must be non-negative, got {getattr(self, name)}.")
        if not 0 <= self.ssim_alpha <= 1:
            raise ConfigError(f"ssim_alpha must be in [0, 1], got {self.ssim_alpha}.")
        if any(k < 2 for k in self.intervals):
            raise ConfigError(f"trajectory intervals must be at least 2, got {self.intervals}.")
        if self.ssim_window < 1 or self.ssim_window % 2 == 0:
            raise ConfigError(f"ssim_window must be a positive odd number, got {self.ssim_window}.")


# Smoothness-to-photometric weight ratios above which depth is flattened (docs/learning.md): the
# edge-aware term at 0.1 / 0.75 = 0.13 gave a constant depth map; its default is 1e-3 / 0.75.
SMOOTH_RATIO_LIMIT = {"edge_aware": 0.02, "second_order": 1.0}


def loss_warnings(weights: LossWeights) -> List[str]:
    """Sentences describing loss settings under which depth and pose cannot learn (empty when sane)."""
    found = []
    if weights.appearance == 0:
        found.append("the appearance weight is 0, so nothing photometric trains depth or pose; "
                     "set w_appearance to e.g. 0.75.")
        return found
    ratio = weights.smooth / weights.appearance
    limit = SMOOTH_RATIO_LIMIT[weights.smooth_kind]
    if ratio > limit:
        found.append(f"the {weights.smooth_kind} smoothness weight {weights.smooth:g} is {ratio:.3g}× the appearance "
                     f"weight (sane up to {limit:g}×); depth will come out flat. Lower w_smooth (default "
                     f"{LossWeights.smooth:g}).")
    return found


@dataclass
class StepOutput:
    """What ``compute_losses`` returns: the weighted total, every term (detached) and the predictions."""

    total: torch.Tensor
    terms: Dict[str, torch.Tensor]
    preds: Dict[str, Any] = field(default_factory=dict)


class SavoSystem(nn.Module):
    """Every network of one preset: flow encoder, LSTM, DispNet, PoseNet, discriminator (where used).

    ``generator_parameters()`` are the depth/pose/flow/LSTM weights (one
    optimiser); ``discriminator`` is the critic (its own optimiser) or None.
    """

    def __init__(self, preset: "str | Preset", model_cfg: Optional[ModelConfig] = None) -> None:
        super().__init__()
        self.preset = get_preset(preset)
        self.cfg = model_cfg or ModelConfig()
        w = self.cfg.width_mult
        self.flow_encoder: Optional[FlowEncoder] = None
        self.sequence: Optional[SequenceModel] = None
        if self.preset.sequential:
            self.flow_encoder = FlowEncoder(w)
            ctx_dim = self.flow_encoder.code_dim
            if self.preset.lstm:
                self.sequence = SequenceModel(ctx_dim, self.cfg.lstm_hidden)
                ctx_dim = self.cfg.lstm_hidden
            self.context_dim = ctx_dim
            self.disp_net: nn.Module = DispNet(w, code_dim=ctx_dim, input_norm=self.cfg.input_norm)
            self.pose_net: nn.Module = PoseNet(w, self.cfg.explainability, self.cfg.input_norm,
                                               self.cfg.pose_disp_grad)
        else:
            self.context_dim = 0
            self.disp_net = SfMDispNet(w, self.cfg.input_norm)
            self.pose_net = SfMPoseNet(self.cfg.seq_len - 1, w, self.cfg.explainability, self.cfg.input_norm)
        self.discriminator: Optional[nn.Module] = None
        if self.preset.gan == "wgan":
            self.discriminator = WGANCritic(w)
        elif self.preset.gan == "patchgan":
            self.discriminator = PatchGAN(w)

    def generator_parameters(self) -> List[nn.Parameter]:
        """Parameters of every network except the discriminator."""
        disc = {id(p) for p in self.discriminator.parameters()} if self.discriminator is not None else set()
        return [p for p in self.parameters() if id(p) not in disc]

    def after_critic_step(self, weights: LossWeights) -> None:
        """Clip the WGAN critic's weights (call after each critic optimiser step; no-op otherwise)."""
        if self.preset.gan == "wgan" and weights.gradient_penalty == 0 and self.discriminator is not None:
            L.clip_weights(self.discriminator, weights.wgan_clip)

    # ----------------------------------------------------------------- context
    def contexts(self, flow: torch.Tensor) -> torch.Tensor:
        """Per-frame context B×L×D from flows B×(L−1)×2×H×W (frame 0 gets zeros)."""
        assert self.flow_encoder is not None
        b, n = flow.shape[:2]
        codes = self.flow_encoder(flow.flatten(0, 1)).reshape(b, n, -1)
        if self.sequence is not None:
            codes, _ = self.sequence(codes)
        return torch.cat([codes.new_zeros(b, 1, codes.shape[-1]), codes], 1)

    # --------------------------------------------------------------- streaming
    def init_state(self, batch: Any = None) -> Dict[str, Any]:
        """A fresh streaming state (empty; filled by ``predict_step``)."""
        return {}

    @torch.no_grad()
    def predict_step(self, prev_rgb: Optional[torch.Tensor], rgb: torch.Tensor, flow: Optional[torch.Tensor],
                     state: Dict[str, Any]) -> Tuple[torch.Tensor, torch.Tensor, Dict[str, Any]]:
        """One frame of streaming inference: ``(disp B×1×H×W, T_src_tgt B×4×4, state)``.

        ``prev_rgb`` (B×3×H×W) and ``flow`` (B×2×H×W, from prev to this frame) are
        None for the first frame, which returns the identity. T_src_tgt maps this
        frame's camera into the previous one, so ``T_w_c[t] = T_w_c[t−1] @ T`` (T = T_{t−1,t}).
        Call ``system.eval()`` first. For ``sfmlearner`` the state keeps the last L
        frames and each step runs the snippet ending at this frame (the first
        frames of a stream are padded by repeating the first frame).
        """
        state = dict(state)
        b = rgb.shape[0]
        eye = torch.eye(4, dtype=rgb.dtype, device=rgb.device).expand(b, 4, 4).clone()
        if not self.preset.sequential:
            frames = (state.get("frames") or []) + [rgb]
            frames = frames[-self.cfg.seq_len:]
            state["frames"] = frames
            disp = self.disp_net(rgb)[0]
            if len(frames) == 1:
                return disp, eye, state
            padded = [frames[0]] * (self.cfg.seq_len - len(frames)) + frames
            T_all = self._snippet_poses(torch.stack(padded, 1))[0]
            return disp, T_all[:, -1], state
        if prev_rgb is None or flow is None:
            ctx = rgb.new_zeros(b, self.context_dim)
        else:
            assert self.flow_encoder is not None
            ctx = self.flow_encoder(flow)
            if self.sequence is not None:
                out, state["lstm"] = self.sequence(ctx[:, None], state.get("lstm"))
                ctx = out[:, 0]
        disp = self.disp_net(rgb, ctx)[0]
        if prev_rgb is None:
            return disp, eye, state
        pose, _ = self.pose_net(prev_rgb, rgb, disp, with_mask=False)
        return disp, pose_vec_to_mat(pose), state

    def _snippet_poses(self, rgb: torch.Tensor, with_mask: bool = False
                       ) -> Tuple[torch.Tensor, torch.Tensor, Optional[List[torch.Tensor]]]:
        """sfmlearner: (consecutive T B×(L−1)×4×4, T_{s,c} B×S×4×4, masks) for a snippet B×L×3×H×W."""
        n = rgb.shape[1]
        c = n // 2
        src_idx = [i for i in range(n) if i != c]
        pose, masks = self.pose_net(rgb[:, c], rgb[:, src_idx], with_mask=with_mask)
        T_sc = pose_vec_to_mat(pose)  # B×S×4×4, T_{s,c}
        eye = torch.eye(4, dtype=T_sc.dtype, device=T_sc.device).expand(rgb.shape[0], 1, 4, 4)
        T_ic = torch.cat([T_sc[:, :c], eye, T_sc[:, c:]], 1)  # T_{i,c} for every frame i
        T_cons = compose(T_ic[:, :-1], invert_se3(T_ic[:, 1:]))
        return T_cons, T_sc, masks


@contextmanager
def _frozen(module: nn.Module) -> Iterator[None]:
    """Temporarily stop gradients into ``module``'s parameters (they stay in the graph as constants)."""
    flags = [p.requires_grad for p in module.parameters()]
    for p in module.parameters():
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, f in zip(module.parameters(), flags):
            p.requires_grad_(f)


def _check_batch(system: SavoSystem, batch: Dict[str, torch.Tensor]) -> Tuple[int, int, int, int]:
    for key in ("rgb", "K") + (("flow",) if system.preset.sequential else ()):
        if key not in batch:
            raise ConfigError(f"the training batch has no {key!r}; it needs rgb, flow and K (savo.train.data).")
    b, n, c, h, w = batch["rgb"].shape
    if c != 3 or n < 2:
        raise ConfigError(f"batch['rgb'] must be B×L×3×H×W with L ≥ 2, got {tuple(batch['rgb'].shape)}.")
    if system.preset.sequential and tuple(batch["flow"].shape) != (b, n - 1, 2, h, w):
        raise ConfigError(f"batch['flow'] must be B×(L−1)×2×H×W = {(b, n - 1, 2, h, w)}, "
                          f"got {tuple(batch['flow'].shape)}.")
    if tuple(batch["K"].shape) != (b, 3, 3):
        raise ConfigError(f"batch['K'] must be B×3×3 = {(b, 3, 3)}, got {tuple(batch['K'].shape)}.")
    if not system.preset.sequential and n != system.cfg.seq_len:
        raise ConfigError(f"the sfmlearner PoseNet was built for snippets of {system.cfg.seq_len} frames, "
                          f"got {n}; set seq_len to {n} or feed {system.cfg.seq_len}-frame windows.")
    return b, n, h, w


def _resize(x: torch.Tensor, size: Tuple[int, int]) -> torch.Tensor:
    return x if tuple(x.shape[-2:]) == tuple(size) else F.interpolate(x, size=size, mode="area")


def _multiscale_appearance(targets: torch.Tensor, sources: torch.Tensor, disps: List[torch.Tensor],
                           T_src_tgt: torch.Tensor, K: torch.Tensor, masks: Optional[List[torch.Tensor]],
                           weights: LossWeights, n_scales: int) -> Tuple[torch.Tensor, torch.Tensor, Dict]:
    """Photometric and mask-regulariser terms averaged over scales; pairs flattened to N×… tensors.

    targets, sources N×3×H×W; disps: per-scale target disparities N×1×h×w; T_src_tgt N×4×4; K N×3×3.
    Returns (photometric, mask_reg, scale-0 predictions).
    """
    h, w = targets.shape[-2:]
    photo, reg, scale0 = targets.new_zeros(()), targets.new_zeros(()), {}
    for s in range(n_scales):
        size = tuple(disps[s].shape[-2:])
        tgt_s, src_s = _resize(targets, size), _resize(sources, size)
        K_s = scale_intrinsics(K, size[1] / w, size[0] / h)
        warped, valid = inverse_warp(src_s, 1.0 / disps[s], T_src_tgt, K_s)
        mask = masks[s] if masks is not None else None
        photo = photo + L.appearance_loss(tgt_s, warped, valid, mask, weights.ssim_alpha, weights.ssim_window,
                                          weights.ssim_valid, weights.photo_norm, weights.ssim_kernel)
        if mask is not None:
            reg = reg + L.mask_regulariser(mask)
        if s == 0:
            scale0 = {"warped": warped, "valid": valid, "mask": mask if mask is not None else torch.ones_like(valid)}
    return photo / n_scales, reg / n_scales, scale0


def _smoothness(disps: List[torch.Tensor], images: torch.Tensor, n_scales: int, weights: LossWeights
                ) -> torch.Tensor:
    total = images.new_zeros(())
    for s in range(n_scales):
        term = L.smoothness_loss(disps[s], _resize(images, tuple(disps[s].shape[-2:])), weights.smooth_kind,
                                 weights.smooth_target)
        total = total + term / weights.smooth_decay ** s
    return total / n_scales


def _gan_fake(preds: Dict[str, Any]) -> torch.Tensor:
    """The synthesized views shown to the discriminator: warped where valid, the target elsewhere (N×3×H×W).

    Filling the invalid border with the target keeps the discriminator from
    spotting fakes by their black out-of-view margins alone.
    """
    valid, warped, target = preds["valid"], preds["warped"], preds["target"]
    return (valid * warped + (1 - valid) * target).flatten(0, 1)


def _run_sequential(system: SavoSystem, batch: Dict[str, torch.Tensor], weights: LossWeights
                    ) -> Tuple[Dict[str, torch.Tensor], Dict[str, Any]]:
    rgb, flow, K = batch["rgb"], batch["flow"], batch["K"]
    b, n, _, h, w = rgb.shape
    ns = system.cfg.scales
    ctx = system.contexts(flow)
    disps = system.disp_net(rgb.flatten(0, 1), ctx.flatten(0, 1))  # per scale (B·L)×1×h×w
    disps_bl = [d.reshape(b, n, *d.shape[1:]) for d in disps]
    prev, cur = rgb[:, :-1].flatten(0, 1), rgb[:, 1:].flatten(0, 1)
    disp_cur = [d[:, 1:].flatten(0, 1) for d in disps_bl]
    pose, masks = system.pose_net(prev, cur, disp_cur[0])
    T = pose_vec_to_mat(pose)  # (B·(L−1))×4×4
    K_rep = K[:, None].expand(b, n - 1, 3, 3).flatten(0, 1)
    photo, reg, scale0 = _multiscale_appearance(cur, prev, disp_cur, T, K_rep, masks, weights, ns)
    terms = {"photometric": photo, "mask_reg": reg,
             "smooth": _smoothness(disps, rgb.flatten(0, 1), ns, weights)}
    T_bl = T.reshape(b, n - 1, 4, 4)
    if system.preset.trajectory:
        terms["trajectory"] = _trajectory(system, rgb, disps_bl[0], T_bl, weights)
    if weights.cycle > 0:
        back, _ = system.pose_net(cur, prev, disps_bl[0][:, :-1].flatten(0, 1), with_mask=False)
        terms["cycle"] = L.cycle_loss(T, pose_vec_to_mat(back))
    preds = {"disp": disps_bl[0], "disp_frames": list(range(n)), "T_src_tgt": T_bl,
             "pose_vec": pose.reshape(b, n - 1, 6), "target": rgb[:, 1:]}
    preds.update({k: v.reshape(b, n - 1, *v.shape[1:]) for k, v in scale0.items()})
    return terms, preds


def _trajectory(system: SavoSystem, rgb: torch.Tensor, disp0: torch.Tensor, T_cons: torch.Tensor,
                weights: LossWeights) -> torch.Tensor:
    """Trajectory consistency over every interval k < L: PoseNet(t−k, t, disp t) vs composed T_{t−k,t}."""
    n = rgb.shape[1]
    ks = [k for k in weights.intervals if k < n]
    if not ks:
        return rgb.new_zeros(())
    src_i, tgt_i, composed = [], [], []
    for k in ks:
        starts = torch.arange(0, n - k, device=rgb.device)
        src_i += list(range(0, n - k))
        tgt_i += list(range(k, n))
        composed.append(L.compose_chain(T_cons, starts, k))  # B×(L−k)×4×4
    direct, _ = system.pose_net(rgb[:, src_i].flatten(0, 1), rgb[:, tgt_i].flatten(0, 1),
                                disp0[:, tgt_i].flatten(0, 1), with_mask=False)
    T_direct = pose_vec_to_mat(direct).reshape(rgb.shape[0], len(src_i), 4, 4)
    return L.trajectory_loss(T_direct, torch.cat(composed, 1), weights.trajectory_detach)


def _run_sfmlearner(system: SavoSystem, batch: Dict[str, torch.Tensor], weights: LossWeights,
                    all_disps: bool = False) -> Tuple[Dict[str, torch.Tensor], Dict[str, Any]]:
    rgb, K = batch["rgb"], batch["K"]
    b, n, _, h, w = rgb.shape
    ns = system.cfg.scales
    c = n // 2
    src_idx = [i for i in range(n) if i != c]
    s = len(src_idx)
    disps = system.disp_net(rgb[:, c])
    if all_disps:  # the other frames' disparities, for pictures and tests only (no gradients)
        with torch.no_grad():
            others = system.disp_net(rgb[:, src_idx].flatten(0, 1))[0].reshape(b, s, 1, h, w)
        disp_all = torch.cat([others[:, :c], disps[0][:, None], others[:, c:]], 1)
    else:
        disp_all = disps[0][:, None]
    T_cons, T_sc, masks = system._snippet_poses(rgb, with_mask=True)
    targets = rgb[:, c:c + 1].expand(b, s, 3, h, w)
    rep = [d[:, None].expand(b, s, *d.shape[1:]).flatten(0, 1) for d in disps]
    masks_flat = [m.flatten(0, 1)[:, None] for m in masks] if masks is not None else None
    K_rep = K[:, None].expand(b, s, 3, 3).flatten(0, 1)
    photo, reg, scale0 = _multiscale_appearance(targets.flatten(0, 1), rgb[:, src_idx].flatten(0, 1), rep,
                                                T_sc.flatten(0, 1), K_rep, masks_flat, weights, ns)
    terms = {"photometric": photo, "mask_reg": reg, "smooth": _smoothness(disps, rgb[:, c], ns, weights)}
    preds = {"disp": disp_all, "disp_frames": list(range(n)) if all_disps else [c], "T_src_tgt": T_cons,
             "T_src_tgt_snippet": T_sc, "sources": src_idx, "target": targets}
    preds.update({k: v.reshape(b, s, *v.shape[1:]) for k, v in scale0.items()})
    return terms, preds


def compute_losses(system: SavoSystem, batch: Dict[str, torch.Tensor],
                   weights: Optional[LossWeights] = None, all_disps: bool = False) -> StepOutput:
    """Run the preset's networks on a batch and return the weighted total, every term and the predictions.

    batch: ``{"rgb": B×L×3×H×W [0,1], "flow": B×(L−1)×2×H×W px, "K": B×3×3}`` (flow unused by
    ``sfmlearner``). Terms: photometric, mask_reg, smooth, and trajectory / gan / cycle where the
    preset or weights turn them on; all detached, ``total`` carries the graph.
    ``preds["disp"]`` is B×F×1×H×W for the frames ``preds["disp_frames"]``: every frame for the
    sequential presets; for ``sfmlearner`` the target only (the loss uses no other), unless
    ``all_disps`` asks for every frame (computed without gradients, for pictures and tests).
    """
    weights = weights or LossWeights()
    _check_batch(system, batch)
    if system.preset.sequential:
        terms, preds = _run_sequential(system, batch, weights)
    else:
        terms, preds = _run_sfmlearner(system, batch, weights, all_disps)
    if system.discriminator is not None:
        with _frozen(system.discriminator):
            scores = system.discriminator(_gan_fake(preds))
        terms["gan"] = (L.wgan_generator_loss(scores) if system.preset.gan == "wgan"
                        else L.lsgan_generator_loss(scores))
    total = weights.appearance * (terms["photometric"] + weights.mask_reg * terms["mask_reg"])
    total = total + weights.smooth * terms["smooth"]
    total = total + weights.trajectory * terms.get("trajectory", 0.0) + weights.gan * terms.get("gan", 0.0)
    total = total + weights.cycle * terms.get("cycle", 0.0)
    out_terms = {k: v.detach() for k, v in terms.items()}
    out_terms["total"] = total.detach()
    return StepOutput(total=total, terms=out_terms, preds=preds)


def critic_loss(system: SavoSystem, batch: Dict[str, torch.Tensor], out: StepOutput,
                weights: Optional[LossWeights] = None) -> torch.Tensor:
    """The discriminator's loss for its own step, on the detached predictions of ``out``.

    WGAN: mean D(fake) − mean D(real) (+ gradient_penalty · GP); PatchGAN: least-squares targets
    1 for the real target frames and 0 for the synthesized views, per patch.
    """
    weights = weights or LossWeights()
    disc = system.discriminator
    if disc is None:
        raise ConfigError(f"preset {system.preset.name!r} has no discriminator; critic_loss needs a GAN preset.")
    real = out.preds["target"].flatten(0, 1).detach()
    fake = _gan_fake(out.preds).detach()
    if system.preset.gan == "wgan":
        loss = L.wgan_critic_loss(disc(real), disc(fake))
        if weights.gradient_penalty > 0:
            loss = loss + weights.gradient_penalty * L.gradient_penalty(disc, real, fake)
        return loss
    return L.lsgan_discriminator_loss(disc(real), disc(fake))
