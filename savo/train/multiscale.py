"""The view-synthesis terms over the disparity pyramid, shared by both kinds of model.

Scale s uses the disparity (and explainability mask) of scale s. With
``LossWeights.scale_warp = "pyramid"`` (SfMLearner, the default) the images are
area-downsampled to that size and K scaled to it (fx by w_s/W, fy by h_s/H, the
principal point by ``LossWeights.pyramid_intrinsics``: the pixel-centre rule
``(c + 0.5)·s − 0.5`` by default, SfMLearner's plain ``c·s`` as an option;
docs/conventions.md). With ``"upsample"`` (monodepth2's full-resolution
multi-scale) the disparity and mask of scale s are bilinearly upsampled to the
input size (``align_corners=False``) and warped with the input images and K, so
every scale's photometric error is measured at full resolution. Pairs are
flattened: N = number of target/source pairs of the batch.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import torch
import torch.nn.functional as F

from savo.geometry import inverse_warp, scale_intrinsics
from savo.train import losses as L


def resize_area(x: torch.Tensor, size: Tuple[int, int]) -> torch.Tensor:
    """``x`` (N×C×H×W) area-resized to ``size`` = (h, w); unchanged when already that size."""
    return x if tuple(x.shape[-2:]) == tuple(size) else F.interpolate(x, size=size, mode="area")


def upsample_to(x: torch.Tensor, size: Tuple[int, int]) -> torch.Tensor:
    """``x`` (N×C×h×w) bilinearly resized to ``size`` = (H, W), pixel centres aligned (``align_corners=False``)."""
    return x if tuple(x.shape[-2:]) == tuple(size) else F.interpolate(x, size=size, mode="bilinear",
                                                                      align_corners=False)


def appearance_over_scales(targets: torch.Tensor, sources: torch.Tensor, disps: List[torch.Tensor],
                           T_src_tgt: torch.Tensor, K: torch.Tensor, masks: Optional[List[torch.Tensor]],
                           weights, n_scales: int) -> Tuple[torch.Tensor, torch.Tensor, Dict]:
    """Photometric and mask-regulariser terms averaged over scales.

    targets, sources N×3×H×W; disps: per-scale target disparities N×1×h×w; T_src_tgt N×4×4;
    K N×3×3 at H×W; masks: per-scale N×1×h×w or None; weights: LossWeights.
    Returns (photometric, mask_reg, scale-0 ``{"warped", "valid", "grid", "mask"}``; ``grid``: the
    detached sampling grid of the finest warp, N×H×W×2, savo.geometry.warp_grid).
    """
    h, w = targets.shape[-2:]
    photo, reg, scale0 = targets.new_zeros(()), targets.new_zeros(()), {}
    upsample = weights.scale_warp == "upsample"
    for s in range(n_scales):
        disp, mask = disps[s], (masks[s] if masks is not None else None)
        if upsample:
            tgt_s, src_s, K_s = targets, sources, K
            disp = upsample_to(disp, (h, w))
            mask = upsample_to(mask, (h, w)) if mask is not None else None
        else:
            size = tuple(disp.shape[-2:])
            tgt_s, src_s = resize_area(targets, size), resize_area(sources, size)
            K_s = scale_intrinsics(K, size[1] / w, size[0] / h, weights.pyramid_intrinsics)
        warped, valid, grid = inverse_warp(src_s, 1.0 / disp, T_src_tgt, K_s, with_grid=True)
        photo = photo + L.appearance_loss(tgt_s, warped, valid, mask, weights.ssim_alpha, weights.ssim_window,
                                          weights.ssim_valid, weights.photo_norm, weights.ssim_kernel)
        if mask is not None:
            reg = reg + L.mask_regulariser(masks[s])
        if s == 0:
            scale0 = {"warped": warped, "valid": valid, "grid": grid.detach(),
                      "mask": mask if mask is not None else torch.ones_like(valid)}
    return photo / n_scales, reg / n_scales, scale0


def smoothness_over_scales(disps: List[torch.Tensor], images: torch.Tensor, n_scales: int, weights
                           ) -> torch.Tensor:
    """Smoothness of each scale's disparity (N×1×h×w) guided by ``images`` (N×3×H×W), scale s weighted 1/decay^s."""
    total = images.new_zeros(())
    for s in range(n_scales):
        term = L.smoothness_loss(disps[s], resize_area(images, tuple(disps[s].shape[-2:])), weights.smooth_kind,
                                 weights.smooth_target)
        total = total + term / weights.smooth_decay ** s
    return total / n_scales
