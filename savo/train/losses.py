"""Loss terms of SfMLearner and the sequential adversarial model (pure functions on tensors).

Conventions
-----------
- Images B×3×H×W in [0, 1]; masks and valid maps B×1×H×W in [0, 1].
- Photometric error per pixel: ``(1 − α)·|I − Î|₁ + α·(1 − SSIM(I, Î))/2``,
  channel-averaged, α = 0.85. ``(1 − SSIM)/2`` lies in [0, 1] and is 0 for
  identical images, computed by :func:`ssim_map` (Gaussian window σ = 1.5 px
  with reflect padding: the values of ``kornia.metrics.ssim``, which the tests
  check, in one fused pass; or a box window). The default window is 3 px
  (monodepth2's; it works down to the coarsest scale of small images).
- The appearance loss averages ``valid · mask · error`` over the *valid* pixels
  (sum / sum(valid)), so a pose that throws some pixels out of view does not
  lower the error of the rest; one that throws every pixel out (a diverged
  translation) makes it 0, with nothing left to pull it back.
- Smoothness is edge-aware (|∂d*| · exp(−|∂I|), x and y) on the mean-normalised
  disparity d* = d / mean(d), the monodepth2 choice, so it cannot be lowered
  by shrinking the depth scale.
- Trajectory and cycle terms are L1 distances between 6-vectors
  (translation, axis-angle) of 4×4 transforms (``savo.geometry.mat_to_pose_vec``).
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from typing import Any, Dict, Iterator, List, Optional, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from savo.geometry import full_precision, inverse_warp, mat_to_pose_vec, sample_at, scale_intrinsics


def window_valid(valid: torch.Tensor, window: int) -> torch.Tensor:
    """Pixels whose whole ``window``×``window`` neighbourhood is valid (an erosion of ``valid`` B×1×H×W).

    Beyond the image border nothing counts as invalid (the SSIM reflects the image there).
    """
    if window <= 1:
        return valid
    return 1.0 - F.max_pool2d(1.0 - valid, window, stride=1, padding=window // 2)


def gaussian_filter(images: torch.Tensor, sigma: float, radius: int) -> torch.Tensor:
    """``images`` (N×C×H×W) through a separable Gaussian of ``sigma`` px with ``2·radius + 1`` taps
    (normalised to sum 1), borders reflected (the edge pixel not repeated: OpenCV's BORDER_REFLECT_101)."""
    x = torch.arange(-radius, radius + 1, dtype=images.dtype, device=images.device)
    g = torch.exp(-x * x / (2 * sigma ** 2))
    g = g / g.sum()
    c, n = images.shape[1], 2 * radius + 1
    out = F.pad(images, (radius, radius, radius, radius), mode="reflect")
    out = F.conv2d(out, g.view(1, 1, 1, n).expand(c, 1, 1, n), groups=c)
    return F.conv2d(out, g.view(1, 1, n, 1).expand(c, 1, n, 1), groups=c)


SSIM_C1, SSIM_C2 = 0.01 ** 2, 0.03 ** 2  # SSIM's stabilisers for images in [0, 1]
SSIM_SIGMA = 1.5                        # width of the Gaussian window (px), as kornia and Wang et al.


@full_precision
def ssim_map(x: torch.Tensor, y: torch.Tensor, window: int = 3, kernel: str = "gaussian") -> torch.Tensor:
    """Per-pixel SSIM B×C×H×W of two images B×C×H×W in [0, 1], in one pass over the five local moments.

    ``kernel="gaussian"``: the window of Wang et al. (σ = 1.5 px), the values of
    ``kornia.metrics.ssim(x, y, window)`` (reflect padding); ``"box"``: a uniform
    window (monodepth2's 3×3 average pooling). The moments of x, y, x², y², xy
    are filtered together (a separable depthwise convolution, or one average
    pooling), which is cheaper than filtering each separately. Always computed
    in float32 or better (autocast off): the variances E[x²] − E[x]² cancel
    catastrophically in half precision.
    """
    c = x.shape[1]
    p = window // 2
    moments = torch.cat([x, y, x * x, y * y, x * y], 1)
    if kernel == "box":
        moments = F.avg_pool2d(F.pad(moments, (p, p, p, p), mode="reflect"), window, stride=1)
    else:
        moments = gaussian_filter(moments, SSIM_SIGMA, p)
    mx, my, xx, yy, xy = moments.split(c, 1)
    mx2, my2, mxy = mx * mx, my * my, mx * my
    num = (2 * mxy + SSIM_C1) * (2 * (xy - mxy) + SSIM_C2)
    den = (mx2 + my2 + SSIM_C1) * ((xx - mx2) + (yy - my2) + SSIM_C2)
    return num / den


def photometric_map(target: torch.Tensor, warped: torch.Tensor, alpha: float = 0.85,
                    ssim_window: int = 3, ssim_kernel: str = "gaussian") -> torch.Tensor:
    """Per-pixel photometric error B×1×H×W: (1 − α)·L1 + α·(1 − SSIM)/2, averaged over channels."""
    l1 = (target - warped).abs().mean(1, keepdim=True)
    if alpha == 0:
        return l1
    dssim = ((1.0 - ssim_map(warped, target, ssim_window, ssim_kernel)) * 0.5).clamp(0.0, 1.0)
    return (1.0 - alpha) * l1 + alpha * dssim.mean(1, keepdim=True)


def appearance_loss(target: torch.Tensor, warped: torch.Tensor, valid: torch.Tensor,
                    mask: Optional[torch.Tensor] = None, alpha: float = 0.85, ssim_window: int = 3,
                    ssim_valid: str = "window", normalise: str = "valid", ssim_kernel: str = "gaussian"
                    ) -> torch.Tensor:
    """Explainability-masked photometric error of the pixels that can be compared.

    ``ssim_valid="window"`` (with α > 0) counts a pixel only when its whole SSIM
    window lies in view: an SSIM window that straddles the zero-filled
    out-of-view region compares the target with black, and that error pushes
    depths toward whatever keeps pixels in view (far, at the image bottom and
    sides under forward motion). ``"pixel"`` counts every valid pixel.
    ``normalise="valid"`` divides by the number of counted pixels, so throwing
    some pixels out of view does not lower the error of the rest (throwing all
    of them out gives 0); ``"all"`` divides by all pixels
    (SfMLearner's mean, in which an out-of-view pixel has zero error).
    """
    err, counted = pixel_errors(target, warped, valid, mask, alpha, ssim_window, ssim_valid, ssim_kernel)
    return mean_error(err, counted, normalise)


def pixel_errors(target: torch.Tensor, warped: torch.Tensor, valid: torch.Tensor,
                 mask: Optional[torch.Tensor] = None, alpha: float = 0.85, ssim_window: int = 3,
                 ssim_valid: str = "window", ssim_kernel: str = "gaussian") -> Tuple[torch.Tensor, torch.Tensor]:
    """(``counted · mask · error``, ``counted``), both B×1×H×W: the per-pixel terms :func:`appearance_loss`
    averages, ``counted`` the valid pixels it counts (see there)."""
    err = photometric_map(target, warped, alpha, ssim_window, ssim_kernel)
    if alpha > 0 and ssim_valid == "window":
        valid = window_valid(valid, ssim_window)
    weight = valid if mask is None else valid * mask
    return weight * err, valid


def mean_error(err: torch.Tensor, counted: torch.Tensor, normalise: str = "valid") -> torch.Tensor:
    """The mean of :func:`pixel_errors`' ``err`` over the counted pixels (``"valid"``) or over all (``"all"``)."""
    if normalise == "all":
        return err.mean()
    return err.sum() / counted.sum().clamp_min(1.0)


def min_over_pairs(errors: List[torch.Tensor], counted: List[torch.Tensor], present: List[torch.Tensor],
                   normalise: str = "valid") -> torch.Tensor:
    """Per pixel the lowest error of the pairs that count it, averaged (monodepth2's minimum reprojection).

    ``errors``, ``counted``: one B×L×1×H×W pair of tensors per group of pairs, as :func:`pixel_errors` gives them,
    placed at their target frames (zeros at frames the group does not warp into); ``present``: B×L, 1 where
    the group has a pair into that frame. A pixel counts when any pair counts it; ``normalise="valid"``
    divides by those pixels, ``"all"`` by every pixel of the frames some group warps into. With one pair per
    target this is :func:`mean_error` of the pairs.
    """
    c = torch.stack(counted) > 0
    lowest = torch.where(c, torch.stack(errors), torch.full_like(errors[0], math.inf)).min(0).values
    seen = c.any(0)
    total = torch.where(seen, lowest, torch.zeros_like(lowest)).sum()
    if normalise == "all":
        frames = (torch.stack(present) > 0).any(0).sum()
        return total / (frames * lowest[0, 0].numel()).clamp_min(1)
    return total / seen.sum().clamp_min(1)


def mask_regulariser(mask: torch.Tensor) -> torch.Tensor:
    """SfMLearner's explainability regulariser: binary cross-entropy of the mask toward 1 (= mean −log m).

    Computed by hand with m clamped to at least 1e-30 (−log ≤ 69, finite gradients at m = 0) rather than
    with ``F.binary_cross_entropy``, which raises on NaN: a NaN mask gives NaN here, so the trainer's
    non-finite check names the term.
    """
    return -torch.log(mask.clamp_min(1e-30)).mean()


def smoothness_loss(disp: torch.Tensor, image: torch.Tensor, kind: str = "edge_aware",
                    target: str = "disp") -> torch.Tensor:
    """Smoothness of a disparity map B×1×h×w (or of its depth, ``target="depth"``), guided by image B×3×h×w.

    ``edge_aware`` (monodepth2): first-order |∂m*|·exp(−|∂I|) in x and y on the
    mean-normalised map m* = m / mean(m), which cannot be lowered by shrinking
    the depth scale; weights of the order of 1e-3 against a photometric error
    of order 0.1. ``second_order`` (SfMLearner): mean |∂²m| over xx, xy, yx, yy
    of the map as it is (no image term, no normalisation).
    """
    m = 1.0 / disp if target == "depth" else disp
    if kind == "second_order":
        dx = m[..., :, 1:] - m[..., :, :-1]
        dy = m[..., 1:, :] - m[..., :-1, :]
        return ((dx[..., :, 1:] - dx[..., :, :-1]).abs().mean() + (dx[..., 1:, :] - dx[..., :-1, :]).abs().mean()
                + (dy[..., :, 1:] - dy[..., :, :-1]).abs().mean() + (dy[..., 1:, :] - dy[..., :-1, :]).abs().mean())
    d = m / m.mean(dim=(2, 3), keepdim=True).clamp_min(1e-7)
    dx = (d[..., :, 1:] - d[..., :, :-1]).abs()
    dy = (d[..., 1:, :] - d[..., :-1, :]).abs()
    ix = (image[..., :, 1:] - image[..., :, :-1]).abs().mean(1, keepdim=True)
    iy = (image[..., 1:, :] - image[..., :-1, :]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


@full_precision
def compose_chain(T_consecutive: torch.Tensor, start: torch.Tensor | int, length: int) -> torch.Tensor:
    """``T_{a, a+k}`` = T[a] @ T[a+1] @ … @ T[a+k−1] from consecutive T[i] = T_{i, i+1} of shape B×N×4×4.

    ``start`` is an int or a 1-D index tensor of window starts; returns B×4×4 or B×len(start)×4×4.
    """
    out = T_consecutive[:, start]
    for j in range(1, length):
        out = out @ T_consecutive[:, start + j]
    return out


@full_precision
def pose_l1(T_a: torch.Tensor, T_b: torch.Tensor) -> torch.Tensor:
    """Mean L1 distance between the 6-vectors of two sets of transforms …×4×4."""
    return (mat_to_pose_vec(T_a) - mat_to_pose_vec(T_b)).abs().mean()


def trajectory_loss(direct: torch.Tensor, composed: torch.Tensor, detach_composed: bool = False) -> torch.Tensor:
    """L1 between directly predicted long-range poses and the composition of consecutive ones (…×4×4 each).

    ``detach_composed`` stops the gradient into the consecutive poses, so the
    term teaches the long-range predictions without pulling the photometrically
    supervised short-range poses toward the untrained (near-zero) long-range
    ones — the collapse to zero motion that "Sequential Adversarial Learning for
    Self-Supervised Deep Visual Odometry" describes.
    """
    return pose_l1(direct, composed.detach() if detach_composed else composed)


@full_precision
def cycle_loss(T_fwd: torch.Tensor, T_bwd: torch.Tensor) -> torch.Tensor:
    """Forward-backward consistency: mean |pose vector of T_a_b @ T_b_a| (0 when they are exact inverses)."""
    return mat_to_pose_vec(T_fwd @ T_bwd).abs().mean()


def wgan_critic_loss(real_scores: torch.Tensor, fake_scores: torch.Tensor) -> torch.Tensor:
    """WGAN critic loss mean(D(fake)) − mean(D(real)) (the critic minimises it)."""
    return fake_scores.mean() - real_scores.mean()


def wgan_generator_loss(fake_scores: torch.Tensor) -> torch.Tensor:
    """WGAN generator loss −mean(D(fake))."""
    return -fake_scores.mean()


def gradient_penalty(critic: nn.Module, real: torch.Tensor, fake: torch.Tensor) -> torch.Tensor:
    """WGAN-GP penalty mean((‖∇D(x̂)‖₂ − 1)²) on random interpolates x̂ of real and fake images."""
    eps = torch.rand(real.shape[0], 1, 1, 1, dtype=real.dtype, device=real.device)
    mix = (eps * real + (1 - eps) * fake).requires_grad_(True)
    grad, = torch.autograd.grad(critic(mix).sum(), mix, create_graph=True)
    return ((grad.flatten(1).norm(dim=1) - 1.0) ** 2).mean()


def clip_weights(module: nn.Module, clip: float = 0.01) -> None:
    """Clamp the weights and biases of every conv and linear layer of ``module`` to [−clip, clip] in place
    (original WGAN's weight clipping).

    The scale and shift of normalisation layers are left free: clamped to 0.01 as well (the original
    code clamps every parameter of its 4-layer critic), each of the 14 normalised convs of savo's critic
    would shrink its activations about 20-fold and the scores would end near 1e-13, too small to learn.
    """
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)):
                for p in m.parameters(recurse=False):
                    p.clamp_(-clip, clip)


def lsgan_discriminator_loss(real_scores: torch.Tensor, fake_scores: torch.Tensor) -> torch.Tensor:
    """Least-squares GAN discriminator loss ½·mean((D(real) − 1)²) + ½·mean(D(fake)²), over every patch."""
    return 0.5 * ((real_scores - 1.0) ** 2).mean() + 0.5 * (fake_scores ** 2).mean()


def lsgan_generator_loss(fake_scores: torch.Tensor) -> torch.Tensor:
    """Least-squares GAN generator loss mean((D(fake) − 1)²), over every patch."""
    return ((fake_scores - 1.0) ** 2).mean()


# --------------------------------------------------------------------------- over the scales
# The view-synthesis terms over the disparity pyramid, shared by both kinds of model.
# 
# Scale s uses the disparity (and explainability mask) of scale s. With
# ``LossWeights.scale_warp = "pyramid"`` (SfMLearner, the default) the images are
# area-downsampled to that size and K scaled to it (fx by w_s/W, fy by h_s/H, the
# principal point by ``LossWeights.pyramid_intrinsics``: the pixel-centre rule
# ``(c + 0.5)·s − 0.5`` by default, SfMLearner's plain ``c·s`` as an option;
# docs/conventions.md). With ``"upsample"`` (monodepth2's full-resolution
# multi-scale) the disparity and mask of scale s are bilinearly upsampled to the
# input size (``align_corners=False``) and warped with the input images and K, so
# every scale's photometric error is measured at full resolution. Pairs are
# flattened: N = number of target/source pairs of the batch.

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
    errors, reg, scale0 = errors_over_scales(targets, sources, disps, T_src_tgt, K, masks, weights, n_scales)
    return sum(mean_error(e, c, weights.photo_norm) for e, c in errors) / n_scales, reg, scale0


def errors_over_scales(targets: torch.Tensor, sources: torch.Tensor, disps: List[torch.Tensor],
                       T_src_tgt: torch.Tensor, K: torch.Tensor, masks: Optional[List[torch.Tensor]],
                       weights, n_scales: int) -> Tuple[List[Tuple[torch.Tensor, torch.Tensor]], torch.Tensor, Dict]:
    """:func:`appearance_over_scales` before its means: per scale the (error, counted) maps of
    :func:`pixel_errors`, N×1×h×w (the input size with ``scale_warp="upsample"``); the mask regulariser
    and the scale-0 dict as there."""
    h, w = targets.shape[-2:]
    errors, reg, scale0 = [], targets.new_zeros(()), {}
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
        errors.append(pixel_errors(tgt_s, warped, valid, mask, weights.ssim_alpha, weights.ssim_window,
                                   weights.ssim_valid, weights.ssim_kernel))
        if mask is not None:
            reg = reg + mask_regulariser(masks[s])
        if s == 0:
            scale0 = {"warped": warped, "valid": valid, "grid": grid.detach(),
                      "mask": mask if mask is not None else torch.ones_like(valid)}
    return errors, reg / n_scales, scale0


def smoothness_over_scales(disps: List[torch.Tensor], images: torch.Tensor, n_scales: int, weights
                           ) -> torch.Tensor:
    """Smoothness of each scale's disparity (N×1×h×w) guided by ``images`` (N×3×H×W), scale s weighted 1/decay^s."""
    total = images.new_zeros(())
    for s in range(n_scales):
        term = smoothness_loss(disps[s], resize_area(images, tuple(disps[s].shape[-2:])), weights.smooth_kind,
                                 weights.smooth_target)
        total = total + term / weights.smooth_decay ** s
    return total / n_scales


# --------------------------------------------------------------------------- the discriminator's views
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


def gan_fake(preds: Dict[str, Any]) -> torch.Tensor:
    """The synthesized views shown to the discriminator: warped where valid, the target elsewhere (N×3×H×W).

    Filling the invalid border with the target keeps the discriminator from
    spotting fakes by their black out-of-view margins alone.
    """
    valid, warped, target = preds["valid"], preds["warped"], preds["target"]
    return (valid * warped + (1 - valid) * target).flatten(0, 1)


def gan_real(preds: Dict[str, Any], kind: str = "warped") -> torch.Tensor:
    """The real views shown to the discriminator (N×3×H×W, detached): the targets ``warped`` or ``raw``.

    ``raw``, the report's, shows the plain targets, which a discriminator tells from the bilinearly
    sampled fakes by the sampler's blur alone (docs/notes/discriminator-blur-cues.md). ``warped``
    samples each target at the fake's own grid (``preds["grid"]``, where the warp sampled its
    source; the target where that grid leaves the view, as in :func:`gan_fake`), so every pixel of
    a real view has the interpolation weights and the magnification of the same pixel of its fake.
    """
    real = preds["target"].flatten(0, 1).detach()
    if kind == "raw":
        return real
    valid = preds["valid"].flatten(0, 1).detach()
    return valid * sample_at(real, preds["grid"].flatten(0, 1)) + (1 - valid) * real


def gan_lowpass(images: torch.Tensor, sigma: float) -> torch.Tensor:
    """``images`` (N×C×H×W) through a separable Gaussian low-pass of ``sigma`` px (reflected borders); as given for 0.

    Both the real and the synthesized views pass through it before the discriminator, so the
    high frequencies, where the bilinear sampler's blur differs between them, are taken from
    what it can judge (for σ = 2 px the response is 0.29 at an eighth of the sampling rate and
    0.007 at a quarter; docs/learning.md, "The discriminator's second blur cue"). The kernel
    has ``2·ceil(3σ) + 1`` taps, normalised to sum 1, and at most ``2·(min(H, W) − 1) + 1`` on
    images too small for it (a reflected border cannot be wider than the image less one pixel).
    """
    if sigma <= 0:
        return images
    radius = min(max(1, math.ceil(3 * sigma)), min(images.shape[-2:]) - 1)
    return gaussian_filter(images, sigma, radius) if radius >= 1 else images


# --------------------------------------------------------------------------- the loss as a whole
def total_loss(terms: Dict[str, torch.Tensor], weights) -> torch.Tensor:
    """The generator's loss from its unweighted ``terms`` and ``weights`` (LossWeights):
    ``appearance·(photometric + mask_reg·mask_reg) + smooth·smooth + trajectory·trajectory + gan·gan
    + cycle·cycle``, a missing term counting 0."""
    total = weights.appearance * (terms["photometric"] + weights.mask_reg * terms["mask_reg"])
    total = total + weights.smooth * terms["smooth"]
    total = total + weights.trajectory * terms.get("trajectory", 0.0) + weights.gan * terms.get("gan", 0.0)
    return total + weights.cycle * terms.get("cycle", 0.0)


def generator_gan_term(discriminator: nn.Module, kind: str, preds: Dict[str, Any], weights) -> torch.Tensor:
    """The adversarial term of the generator: the ``kind`` ("wgan" | "patchgan") discriminator's scores of the
    synthesized views (:func:`gan_fake` through :func:`gan_lowpass`), its parameters frozen meanwhile."""
    with _frozen(discriminator):
        scores = discriminator(gan_lowpass(gan_fake(preds), weights.gan_blur))
    return wgan_generator_loss(scores) if kind == "wgan" else lsgan_generator_loss(scores)


def discriminator_loss(discriminator: nn.Module, kind: str, preds: Dict[str, Any], weights) -> torch.Tensor:
    """The discriminator's loss for its own step on detached predictions: WGAN, mean D(fake) − mean D(real)
    (+ gradient_penalty · GP); PatchGAN, least-squares targets 1 for the real views (:func:`gan_real`) and 0
    for the synthesized ones, per patch."""
    real = gan_lowpass(gan_real(preds, weights.gan_real), weights.gan_blur)
    fake = gan_lowpass(gan_fake(preds).detach(), weights.gan_blur)
    if kind == "wgan":
        loss = wgan_critic_loss(discriminator(real), discriminator(fake))
        if weights.gradient_penalty > 0:
            loss = loss + weights.gradient_penalty * gradient_penalty(discriminator, real, fake)
        return loss
    return lsgan_discriminator_loss(discriminator(real), discriminator(fake))
