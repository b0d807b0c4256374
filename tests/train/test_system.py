"""SavoSystem: loss bookkeeping, frame pairing, bad batches, streaming inference, and a few training steps."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from savo.errors import ConfigError
from savo.geometry import invert_se3, pose_vec_to_mat
from savo.train import builders
from savo.train import losses as L
from savo.train.presets import PRESETS
from savo.train.config import LossWeights, ModelConfig
from savo.train.system import SavoSystem
from savo.train.kinds import make_system
from savo.train.losses import gan_fake, gan_lowpass, gan_real

W, H = 64, 32


def _plane_batch(plane, n: int, seeds=(1, 2)) -> dict:
    seqs = [plane(n, (W, H), s) for s in seeds]
    rgb = torch.stack([torch.from_numpy(s["rgb"]).permute(0, 3, 1, 2).float() / 255 for s in seqs])
    flow = torch.stack([torch.from_numpy(s["flow"]).permute(0, 3, 1, 2).float() for s in seqs])
    K = torch.stack([torch.from_numpy(s["K"]) for s in seqs])
    return {"rgb": rgb, "flow": flow, "K": K}


def _system(name, n=3, **kw) -> SavoSystem:
    torch.manual_seed(0)
    return make_system(name, ModelConfig(width_mult=0.25, size=(W, H), seq_len=n, **kw))


@pytest.mark.parametrize("name", list(PRESETS))
def test_a_few_steps_reduce_the_photometric_loss(plane, name):
    batch = _plane_batch(plane, 3)
    system = _system(name, explainability=False)  # no mask: the photometric term is the plain error
    weights = LossWeights()
    opt = torch.optim.Adam(system.generator_parameters(), lr=1e-3)
    d_opt = torch.optim.Adam(system.discriminator.parameters(), lr=1e-4) if system.discriminator else None
    history = []
    for _ in range(12):
        out = system.losses(batch, weights)
        history.append(float(out.terms["photometric"]))
        opt.zero_grad()
        out.total.backward()
        opt.step()
        if d_opt is not None:
            d_opt.zero_grad()
            system.critic_loss(batch, out, weights).backward()
            d_opt.step()
            system.after_critic_step(weights)
    assert min(history[-3:]) < 0.95 * history[0], history


def test_terms_per_preset_and_weighted_total(plane):
    batch = _plane_batch(plane, 5)
    for name, preset in PRESETS.items():
        system = _system(name, n=5)
        with torch.no_grad():
            out = system.losses(batch, LossWeights(cycle=0.3))
        expected = {"photometric", "mask_reg", "smooth", "total"}
        if preset.trajectory:
            expected.add("trajectory")
        if preset.gan:
            expected.add("gan")
        if preset.sequential:
            expected.add("cycle")
        assert set(out.terms) == expected, name
    w = LossWeights(appearance=0.5, smooth=0.2, trajectory=0.3, gan=0.05, mask_reg=0.4, cycle=0.7)
    system = _system("full", n=5)
    with torch.no_grad():
        out = system.losses(batch, w)
    t = {k: float(v) for k, v in out.terms.items()}
    hand = (0.5 * (t["photometric"] + 0.4 * t["mask_reg"]) + 0.2 * t["smooth"] + 0.3 * t["trajectory"]
            + 0.05 * t["gan"] + 0.7 * t["cycle"])
    assert float(out.total) == pytest.approx(hand, rel=1e-5)
    assert t["mask_reg"] == pytest.approx(np.log(2), rel=0.05)  # untrained masks sit near 0.5


def test_sequential_pairing_is_previous_into_current(plane):
    batch = _plane_batch(plane, 4)
    system = _system("flow-lstm", n=4).eval()
    with torch.no_grad():
        out = system.losses(batch)
        disp2 = out.preds["disp"][:, out.preds["disp_frames"].index(2)]
        ctx2 = system.contexts(batch["flow"])[:, 2]  # frame 2's context: the LSTM after flows 0→1 and 1→2
        pose, _ = system.pose_net(batch["rgb"][:, 1], batch["rgb"][:, 2], disp2, with_mask=False, context=ctx2)
    torch.testing.assert_close(out.preds["T_src_tgt"][:, 1], pose_vec_to_mat(pose), atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(out.preds["target"], batch["rgb"][:, 1:])


def test_sfmlearner_snippet_and_consecutive_poses(plane):
    batch = _plane_batch(plane, 5)
    system = _system("sfmlearner", n=5)
    with torch.no_grad():
        out = system.losses(batch)
    p = out.preds
    assert p["sources"] == [0, 1, 3, 4]
    T_sc, T = p["T_src_tgt_snippet"], p["T_src_tgt"]  # T_{s,2} for s = 0, 1, 3, 4
    torch.testing.assert_close(T[:, 1], T_sc[:, 1], atol=1e-6, rtol=1e-5)                  # T_{1,2}
    torch.testing.assert_close(T[:, 2], invert_se3(T_sc[:, 2]), atol=1e-6, rtol=1e-5)      # T_{2,3}
    torch.testing.assert_close(T[:, 0] @ T[:, 1], T_sc[:, 0], atol=1e-6, rtol=1e-5)        # T_{0,2}
    torch.testing.assert_close(p["target"][:, 0], batch["rgb"][:, 2])


def test_bad_batches_raise_config_errors(plane):
    batch = _plane_batch(plane, 3)
    system = _system("flow-lstm")
    with pytest.raises(ConfigError, match="flow"):
        system.losses({"rgb": batch["rgb"], "K": batch["K"]})
    with pytest.raises(ConfigError, match="flow"):
        system.losses(dict(batch, flow=batch["flow"][:, :1]))
    with pytest.raises(ConfigError, match="K"):
        system.losses(dict(batch, K=batch["K"][0]))
    with pytest.raises(ConfigError, match="snippets of 5"):
        _system("sfmlearner", n=5).losses(batch)
    with pytest.raises(ConfigError, match="no discriminator"):
        system.critic_loss(batch, system.losses(batch))


def test_wgan_clipping_and_gradient_penalty(plane):
    batch = _plane_batch(plane, 3)
    system = _system("flow-wgan")
    system.after_critic_step(LossWeights(wgan_clip=0.005))
    linear = [m for m in system.discriminator.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear))]
    assert max(float(p.detach().abs().max()) for m in linear for p in m.parameters()) <= 0.005
    norms = [m for m in system.discriminator.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert len(norms) == 14 and all(torch.all(m.weight.detach() == 1) for m in norms)  # left free: clip_weights
    out = system.losses(batch)
    torch.manual_seed(3)
    plain = float(system.critic_loss(batch, out, LossWeights()).detach())
    torch.manual_seed(3)
    gp = float(system.critic_loss(batch, out, LossWeights(gradient_penalty=10.0)).detach())
    assert gp > plain  # the critic's gradients are far from unit norm after clipping
    patch = _system("full")
    before = [p.detach().clone() for p in patch.discriminator.parameters()]
    patch.after_critic_step(LossWeights())  # no clipping for PatchGAN
    assert all(torch.equal(a, b.detach()) for a, b in zip(before, patch.discriminator.parameters()))


def test_real_views_of_the_discriminator_carry_the_samplers_blur(plane):
    batch = _plane_batch(plane, 3)
    system = _system("full")
    with torch.no_grad():
        out = system.losses(batch)
        target = out.preds["target"].flatten(0, 1)
        assert torch.equal(gan_real(out.preds, "raw"), target)
        warped = gan_real(out.preds, "warped")
        assert not torch.allclose(warped, target)
        disc = system.discriminator
        for kind, real in (("raw", target), ("warped", warped)):
            torch.manual_seed(5)
            loss = system.critic_loss(batch, out, LossWeights(gan_real=kind, gan_blur=0.0))
            assert float(loss) == pytest.approx(float(L.lsgan_discriminator_loss(disc(real), disc(gan_fake(out.preds)))),
                                                rel=1e-6), kind
    with pytest.raises(ConfigError, match="gan_real"):
        LossWeights(gan_real="blurred")
    # a run trained with an option value this savo no longer has: one sentence, naming it and the savo
    with pytest.raises(ConfigError, match=r"trained by savo 0\.0\.9 with w_gan_real=resampled, which this savo no "
                                          r"longer offers \(replaced by warped"):
        builders.loss_weights_from({"savo_version": "0.0.9", "loss_weights": {"gan_real": "resampled"}})
    # runs written before the options keep the raw, sharp targets they were trained with
    legacy = builders.loss_weights_from({"loss_weights": {}})
    assert (legacy.gan_real, legacy.gan_blur) == ("raw", 0.0)
    assert (LossWeights().gan_real, LossWeights().gan_blur) == ("warped", 2.0)


def test_warped_real_views_share_the_fakes_sampling_weights():
    # a fronto-parallel wall 10 m away, the camera moved 0.05 m sideways: with fx = 50 px every target pixel
    # samples its source a quarter of a pixel to the right, so fake(x) = 0.75 src(x) + 0.25 src(x + 1)
    from savo.geometry import inverse_warp

    h, w = 8, 12
    torch.manual_seed(2)
    src, tgt = torch.rand(1, 3, h, w, dtype=torch.float64), torch.rand(1, 3, h, w, dtype=torch.float64)
    K = torch.tensor([[[50.0, 0, 5.5], [0, 50.0, 3.5], [0, 0, 1]]], dtype=torch.float64)
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, 0, 3] = 0.05
    warped, valid, grid = inverse_warp(src, torch.full((1, 1, h, w), 10.0, dtype=torch.float64), T, K, with_grid=True)
    assert torch.equal(valid[0, 0, :, :-1], torch.ones(h, w - 1, dtype=torch.float64))
    assert float(valid[0, 0, :, -1].max()) == 0  # the last column samples beyond the source
    torch.testing.assert_close(warped[..., :-1], 0.75 * src[..., :-1] + 0.25 * src[..., 1:])
    preds = {"target": tgt[:, None], "valid": valid[:, None], "grid": grid[:, None], "warped": warped[:, None]}
    real = gan_real(preds, "warped")
    torch.testing.assert_close(real[..., :-1], 0.75 * tgt[..., :-1] + 0.25 * tgt[..., 1:])
    torch.testing.assert_close(real[..., -1], tgt[..., -1])  # out of view: the target itself, as gan_fake fills it
    torch.testing.assert_close(gan_fake(preds)[..., -1], tgt[..., -1])


def test_the_losses_record_the_finest_warps_grid_for_the_warped_real_views(plane):
    batch = _plane_batch(plane, 3)
    system = _system("full")
    with torch.no_grad():
        sharp = LossWeights(gan_real="warped", gan_blur=0.0)
        out = system.losses(batch, sharp)
        grid, target = out.preds["grid"].flatten(0, 1), out.preds["target"].flatten(0, 1)
        assert grid.shape == (target.shape[0], H, W, 2) and not grid.requires_grad
        # it is the grid the finest warp sampled its sources (frames t−1) at: sampling them there again gives the fakes
        sources = batch["rgb"][:, :-1].flatten(0, 1)
        torch.testing.assert_close(
            torch.nn.functional.grid_sample(sources, grid, mode="bilinear", align_corners=True),
            out.preds["warped"].flatten(0, 1))
        valid = out.preds["valid"].flatten(0, 1)
        resampled = torch.nn.functional.grid_sample(target, grid, mode="bilinear", align_corners=True)
        torch.testing.assert_close(gan_real(out.preds, "warped"), valid * resampled + (1 - valid) * target)
        disc = system.discriminator
        loss = system.critic_loss(batch, out, sharp)
        assert float(loss) == pytest.approx(float(L.lsgan_discriminator_loss(
            disc(gan_real(out.preds, "warped")), disc(gan_fake(out.preds)))), rel=1e-6)


def test_discriminator_low_pass_is_a_gaussian_blur_with_reflected_borders():
    import cv2

    torch.manual_seed(0)
    images = torch.rand(2, 3, 24, 40, dtype=torch.float64)
    assert torch.equal(gan_lowpass(images, 0.0), images)
    for sigma in (0.7, 1.0, 2.0):
        radius = math.ceil(3 * sigma)
        ours = gan_lowpass(images, sigma).numpy()
        for n in range(2):
            for c in range(3):  # OpenCV's BORDER_REFLECT_101 is torch's "reflect" (the edge pixel not repeated)
                ref = cv2.GaussianBlur(images[n, c].numpy(), (2 * radius + 1, 2 * radius + 1), sigma,
                                       borderType=cv2.BORDER_REFLECT_101)
                np.testing.assert_allclose(ours[n, c], ref, atol=1e-9)
    # an image smaller than the kernel: the kernel is cut to the widest reflected border the image allows
    small = torch.rand(1, 1, 12, 16, dtype=torch.float64)
    ref = cv2.GaussianBlur(small[0, 0].numpy(), (23, 23), 8.0, borderType=cv2.BORDER_REFLECT_101)
    np.testing.assert_allclose(gan_lowpass(small, 8.0)[0, 0].numpy(), ref, atol=1e-9)
    for bad in (-1.0, 9.0):
        with pytest.raises(ConfigError, match="gan_blur"):
            LossWeights(gan_blur=bad)


def test_both_views_of_the_discriminator_pass_through_its_low_pass(plane):
    batch = _plane_batch(plane, 3)
    system = _system("full")
    weights = LossWeights(gan_blur=1.5, gan_real="raw")
    disc = system.discriminator
    with torch.no_grad():
        out = system.losses(batch, weights)
        fake = gan_lowpass(gan_fake(out.preds), 1.5)
        real = gan_lowpass(out.preds["target"].flatten(0, 1), 1.5)
        assert float(out.terms["gan"]) == pytest.approx(float(L.lsgan_generator_loss(disc(fake))), rel=1e-6)
        assert float(system.critic_loss(batch, out, weights)) == pytest.approx(
            float(L.lsgan_discriminator_loss(disc(real), disc(fake))), rel=1e-6)
        sharp = system.losses(batch, LossWeights(gan_blur=0.0, gan_real="raw"))
        assert float(sharp.terms["gan"]) == pytest.approx(
            float(L.lsgan_generator_loss(disc(gan_fake(sharp.preds)))), rel=1e-6)
        assert float(sharp.terms["gan"]) != pytest.approx(float(out.terms["gan"]), rel=1e-6)


@pytest.mark.parametrize("name", ["flow-lstm", "flow-wgan", "sfmlearner"])
def test_streaming_inference_matches_the_batched_predictions(plane, name):
    n = 5
    batch = _plane_batch(plane, n, seeds=(4,))
    system = _system(name, n=n).eval()
    with torch.no_grad():
        out = system.losses(batch, all_disps=True)
    state = system.init_state()
    disps, poses = [], []
    for t in range(n):
        prev = batch["rgb"][:, t - 1] if t else None
        flow = batch["flow"][:, t - 1] if t else None
        d, T, state = system.predict_step(prev, batch["rgb"][:, t], flow, state)
        disps.append(d)
        poses.append(T)
    torch.testing.assert_close(poses[0], torch.eye(4).expand(1, 4, 4))
    if name == "sfmlearner":  # the last step sees the full snippet, exactly as in training
        torch.testing.assert_close(poses[-1], out.preds["T_src_tgt"][:, -1], atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(disps[2], out.preds["disp"][:, 2], atol=1e-5, rtol=1e-4)
    else:
        torch.testing.assert_close(torch.stack(disps, 1), out.preds["disp"], atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(torch.stack(poses[1:], 1), out.preds["T_src_tgt"], atol=1e-5, rtol=1e-4)


def test_mixed_precision_keeps_geometry_in_float32(plane):
    batch = _plane_batch(plane, 3)
    system = _system("flow-lstm")
    with torch.no_grad():
        ref = system.losses(batch)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = system.losses(batch)
    assert out.preds["T_src_tgt"].dtype == torch.float32 and out.preds["warped"].dtype == torch.float32
    assert float(out.terms["photometric"]) == pytest.approx(float(ref.terms["photometric"]), rel=0.05)


def test_coarse_scales_warp_best_with_pixel_centre_intrinsics(plane):
    # the true depth and pose of an analytic scene, the disparity area-downsampled to each scale of the
    # loss's pyramid: the photometric term (L1) is lower when the pyramid takes K by the pixel-centre
    # rule than by SfMLearner's plain c*s, which misplaces the principal point by up to half a pixel
    import torch.nn.functional as F

    from savo.train.losses import appearance_over_scales

    seq = plane(2, size=(256, 128), seed=3)
    rgb = torch.from_numpy(seq["rgb"]).permute(0, 3, 1, 2).float() / 255
    depth = torch.from_numpy(seq["depth"]).float()[:, None]
    T_w_c = torch.from_numpy(seq["T_w_c"]).float()
    T_src_tgt = (torch.linalg.inv(T_w_c[0]) @ T_w_c[1])[None]  # target frame 1, source frame 0
    K = torch.from_numpy(seq["K"])[None]
    disps = [F.interpolate(1 / depth[1:], size=(128 >> s, 256 >> s), mode="area") for s in range(4)]
    photo = {}
    for rule in ("centre", "plain"):
        weights = LossWeights(ssim_alpha=0.0, pyramid_intrinsics=rule)
        photo[rule] = float(appearance_over_scales(rgb[1:], rgb[:1], disps, T_src_tgt, K, None, weights, 4)[0])
        scale0 = float(appearance_over_scales(rgb[1:], rgb[:1], disps[:1], T_src_tgt, K, None, weights, 1)[0])
        photo[rule, 0] = scale0
    assert photo["centre", 0] == photo["plain", 0]  # the full-size scale takes K as it is
    assert photo["centre"] < 0.97 * photo["plain"], photo
    with pytest.raises(ConfigError, match="pyramid_intrinsics"):
        LossWeights(pyramid_intrinsics="corner")
    # runs written before the option keep the plain rule they were trained with
    assert builders.loss_weights_from({"loss_weights": {}}).pyramid_intrinsics == "plain"
    assert LossWeights().pyramid_intrinsics == "centre"


def test_scale_warp_upsample_measures_every_scale_at_the_input_size():
    # monodepth2's full-resolution multi-scale: a constant disparity (and mask) upsampled to the input size
    # is the same map at every scale, so four scales must give exactly the one full-size scale's terms;
    # SfMLearner's pyramid measures the coarse scales on downsampled images and must differ
    from savo.train.losses import appearance_over_scales

    g = torch.Generator().manual_seed(5)
    rgb = torch.rand(2, 3, 64, 128, generator=g)
    K = torch.tensor([[[70.0, 0.0, 60.0], [0.0, 66.0, 30.0], [0.0, 0.0, 1.0]]])
    T = pose_vec_to_mat(torch.tensor([[0.02, -0.01, 0.3, 0.004, -0.01, 0.002]]))
    disps = [torch.full((1, 1, 64 >> s, 128 >> s), 0.15) for s in range(4)]
    masks = [torch.full((1, 1, 64 >> s, 128 >> s), 0.6) for s in range(4)]
    up = LossWeights(scale_warp="upsample")
    four = appearance_over_scales(rgb[1:], rgb[:1], disps, T, K, masks, up, 4)
    one = appearance_over_scales(rgb[1:], rgb[:1], disps[:1], T, K, masks[:1], up, 1)
    assert torch.allclose(four[0], one[0], atol=1e-6) and torch.allclose(four[1], one[1], atol=1e-6)
    pyramid = appearance_over_scales(rgb[1:], rgb[:1], disps, T, K, masks, LossWeights(), 4)
    assert abs(float(pyramid[0]) - float(one[0])) > 1e-3
    with pytest.raises(ConfigError, match="scale_warp"):
        LossWeights(scale_warp="nearest")
    assert LossWeights().scale_warp == "pyramid"  # SfMLearner's scheme stays the default


def test_scale_warp_upsample_is_bilinear_with_pixel_centres_aligned():
    # the coarse disparity is upsampled as OpenCV's INTER_LINEAR resizes (half-pixel centres, edges clamped)
    import cv2

    from savo.train.losses import upsample_to

    coarse = np.random.default_rng(2).uniform(0.05, 0.5, (8, 16)).astype(np.float32)
    expected = cv2.resize(coarse, (128, 64), interpolation=cv2.INTER_LINEAR)
    got = upsample_to(torch.from_numpy(coarse)[None, None], (64, 128))[0, 0].numpy()
    np.testing.assert_allclose(got, expected, atol=1e-5)
