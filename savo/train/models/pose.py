"""Pose networks with an explainability-mask decoder (SfMLearner's PoseExpNet layout).

Conventions: poses are 6-vectors (translation, axis-angle in radians) of
``T_src_tgt`` (target camera → source camera), scaled at the output by
``out_scale`` (SfMLearner's 0.01 unless given; the systems pass their kind's
factor, savo.train.config.POSE_OUT_SCALE), so an untrained net predicts
near-identity motion. Masks
are sigmoid maps in (0, 1) at 4 scales, finest first, each the size of the
matching DispNet scale (encoder stride 2^s; scale 0 = input size).
"""

from __future__ import annotations

from typing import List, Optional, Tuple

import torch
import torch.nn as nn

from .common import conv, crop_like, init_weights, normalise_input, scaled, upconv

POSE_CHANNELS = (16, 32, 64, 128, 256, 256, 256)
POSE_KERNELS = (7, 5, 3, 3, 3, 3, 3)
MASK_UP_CHANNELS = (256, 128, 64, 32, 16)
POSE_SCALE = 0.01
POSE_SCALINGS = ("free", "depth")


def scale_translation(pose: torch.Tensor, disp: torch.Tensor) -> torch.Tensor:
    """Pose vectors ``pose`` (B×6 or B×S×6) with the translation put in units of the target's mean depth.

    The network's translation is multiplied by ``1 / mean(disp)`` of each image of ``disp``
    (B×1×H×W, the target's disparity): the warp then depends on ``t / Z`` only through the
    scale-free ``disp / mean(disp)``, so PoseNet predicts the motion relative to the scene it
    sees and the step length follows DispNet's scale of that frame, which the network cannot
    see (docs/learning.md, "Step length and the scale PoseNet cannot see").
    """
    inv_mean = 1.0 / disp.mean(dim=(1, 2, 3)).clamp_min(1e-6)  # B
    factor = inv_mean.view(-1, *([1] * (pose.dim() - 1)))
    return torch.cat([pose[..., :3] * factor, pose[..., 3:]], -1)


def in_depth_units(T: torch.Tensor, mean_disp: torch.Tensor) -> torch.Tensor:
    """Transforms ``T`` (…×4×4) with the translation multiplied by ``mean_disp`` (…): in units of the mean depth.

    For a translation that :func:`scale_translation` divided by the same ``m``, this undoes it: ``t_n / m``
    comes back as ``t_n``, and the gradients through ``m`` cancel. A translation composed of steps with
    other targets' ``m`` keeps their ratio to this one.
    """
    out = T.clone()
    out[..., :3, 3] = T[..., :3, 3] * mean_disp[..., None]
    return out


class _PoseExpBackbone(nn.Module):
    """7 stride-2 convs + pose head (``n_poses`` × 6, times ``out_scale``) + optional mask decoder (``n_poses`` channels).

    With ``context_dim`` a code B×D scales and shifts the deepest features before the pose head
    (``h · (1 + γ) + β``, ``(γ, β) = Linear(code)``)."""

    def __init__(self, c_in: int, n_poses: int, width_mult: float, explainability: bool,
                 out_scale: float = POSE_SCALE, context_dim: int = 0) -> None:
        super().__init__()
        if not out_scale > 0:
            raise ValueError(f"pose output scale must be positive, got {out_scale}")
        self.out_scale = out_scale
        enc = [scaled(c, width_mult) for c in POSE_CHANNELS]
        layers, c_prev = [], c_in
        for c, k in zip(enc, POSE_KERNELS):
            layers.append(conv(c_prev, c, k, 2))
            c_prev = c
        self.encoder = nn.ModuleList(layers)
        self.pose_head = nn.Conv2d(enc[6], 6 * n_poses, 1)
        self.film = nn.Linear(context_dim, 2 * enc[6]) if context_dim else None
        self.n_poses = n_poses
        self.explainability = explainability
        if explainability:
            up = [scaled(c, width_mult) for c in MASK_UP_CHANNELS]
            self.upconvs = nn.ModuleList()
            c_prev = enc[4]
            for c in up:
                self.upconvs.append(upconv(c_prev, c))
                c_prev = c
            self.mask_heads = nn.ModuleList([nn.Conv2d(c, n_poses, 3, padding=1) for c in up[1:]])
        init_weights(self)

    def forward(self, x: torch.Tensor, with_mask: bool = True, context: Optional[torch.Tensor] = None
                ) -> Tuple[torch.Tensor, Optional[List[torch.Tensor]]]:
        feats, h = [], x
        for layer in self.encoder:
            h = layer(h)
            feats.append(h)
        if self.film is not None:
            if context is None:
                raise ValueError("this PoseNet is conditioned on a context; pass context=B×D")
            gamma, beta = self.film(context)[:, :, None, None].chunk(2, 1)
            h = h * (1.0 + gamma) + beta
        pose = self.out_scale * self.pose_head(h).mean(dim=(2, 3)).reshape(-1, self.n_poses, 6)
        if not (with_mask and self.explainability):
            return pose, None
        refs = [feats[3], feats[2], feats[1], feats[0], x]  # sizes at strides 16, 8, 4, 2, 1
        m, masks = feats[4], []
        for i, up in enumerate(self.upconvs):
            m = crop_like(up(m), refs[i])
            if i >= 1:
                masks.append(torch.sigmoid(self.mask_heads[i - 1](m)))
        return pose, masks[::-1]


class PoseNet(nn.Module):
    """Sequential model's PoseNet: (previous frame, current frame, current disparity) → T_prev_cur.

    ``forward(prev B×3×H×W, cur B×3×H×W, disp B×1×H×W, with_mask=True)`` returns
    ``(pose B×6, masks)`` where the pose vector is ``T_src_tgt`` with src = prev,
    tgt = cur and masks are 4 maps B×1×h×w on the current (target) frame, or
    None. The disparity is divided by its per-image mean before it enters the
    network, so the pose does not depend on the (arbitrary) depth scale; with
    ``disp_grad=False`` it is detached there, so DispNet learns only from the
    warp and the smoothness, never from what helps PoseNet. With
    ``disp_input=False`` the network sees the two frames only (6 channels).
    With ``scaling="depth"`` the translation is in units of the current frame's mean
    depth (:func:`scale_translation`; the disparity passes undetached there, since the
    warp is then invariant to its scale); ``"free"`` (SfMLearner's) leaves it as predicted.
    With ``context_dim`` it also takes the current frame's motion context B×D (``context=``), which
    scales and shifts its deepest features.
    """

    def __init__(self, width_mult: float = 1.0, explainability: bool = True, input_norm: str = "none",
                 disp_grad: bool = False, disp_input: bool = True, scaling: str = "free",
                 out_scale: float = POSE_SCALE, context_dim: int = 0) -> None:
        super().__init__()
        if scaling not in POSE_SCALINGS:
            raise ValueError(f"pose scaling must be one of {', '.join(POSE_SCALINGS)}, got {scaling!r}")
        self.input_norm = input_norm
        self.disp_grad = disp_grad
        self.disp_input = disp_input
        self.scaling = scaling
        self.net = _PoseExpBackbone(7 if disp_input else 6, 1, width_mult, explainability, out_scale, context_dim)

    def forward(self, prev: torch.Tensor, cur: torch.Tensor, disp: torch.Tensor, with_mask: bool = True,
                context: Optional[torch.Tensor] = None) -> Tuple[torch.Tensor, Optional[List[torch.Tensor]]]:
        prev_n, cur_n = normalise_input(prev, self.input_norm), normalise_input(cur, self.input_norm)
        if self.disp_input:
            # depth enters as an input only; without disp_grad no pose gradient reaches DispNet through it
            d_in = disp if self.disp_grad else disp.detach()
            disp_n = d_in / d_in.mean(dim=(1, 2, 3), keepdim=True).clamp_min(1e-6)
            pose, masks = self.net(torch.cat([prev_n, cur_n, disp_n], 1), with_mask, context)
        else:
            pose, masks = self.net(torch.cat([prev_n, cur_n], 1), with_mask, context)
        pose = pose[:, 0]
        if self.scaling == "depth":
            pose = scale_translation(pose, disp)
        return pose, masks


class SfMPoseNet(nn.Module):
    """SfMLearner's snippet PoseExpNet: target + ``n_sources`` sources stacked on the channel axis.

    ``forward(target B×3×H×W, sources B×S×3×H×W)`` returns ``(poses B×S×6, masks)``:
    pose s is ``T_src_tgt`` of source s, masks are 4 maps B×S×h×w (one channel per source) or None.
    """

    def __init__(self, n_sources: int = 2, width_mult: float = 1.0, explainability: bool = True,
                 input_norm: str = "none", out_scale: float = POSE_SCALE) -> None:
        super().__init__()
        self.n_sources = n_sources
        self.input_norm = input_norm
        self.net = _PoseExpBackbone(3 * (1 + n_sources), n_sources, width_mult, explainability, out_scale)

    def forward(self, target: torch.Tensor, sources: torch.Tensor, with_mask: bool = True
                ) -> Tuple[torch.Tensor, Optional[List[torch.Tensor]]]:
        if sources.shape[1] != self.n_sources:
            raise ValueError(f"SfMPoseNet was built for {self.n_sources} sources, got {sources.shape[1]}")
        x = normalise_input(torch.cat([target, sources.flatten(1, 2)], 1), self.input_norm)
        return self.net(x, with_mask)
