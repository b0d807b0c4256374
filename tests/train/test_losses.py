"""Loss terms: zero where they should be, hand-computed values, growth with the error, GAN directions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn as nn

from savo.geometry import invert_se3, pose_vec_to_mat
from savo.train import losses as L


def _img(b=2, h=24, w=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(b, 3, h // 4, w // 4, generator=g)
    return nn.functional.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=False)


def test_photometric_zero_for_identical_and_grows_with_noise():
    a = _img()
    ones = torch.ones(2, 1, 24, 32)
    assert float(L.appearance_loss(a, a, ones)) == pytest.approx(0.0, abs=1e-6)
    g = torch.Generator().manual_seed(1)
    noise = torch.randn(a.shape, generator=g)
    vals = [float(L.appearance_loss(a, (a + s * noise).clamp(0, 1), ones)) for s in (0.01, 0.05, 0.1, 0.3)]
    assert all(x < y for x, y in zip(vals, vals[1:])) and vals[0] > 0


def test_photometric_hand_value_on_constant_images():
    # constant images: σ = 0, so SSIM = (2ab + C1) / (a² + b² + C1), C1 = 0.01²
    a, b = 0.2, 0.6
    x, y = torch.full((1, 3, 9, 9), a), torch.full((1, 3, 9, 9), b)
    c1 = 0.01 ** 2
    ssim = (2 * a * b + c1) / (a * a + b * b + c1)
    expected = 0.15 * abs(a - b) + 0.85 * (1 - ssim) / 2
    np.testing.assert_allclose(L.photometric_map(x, y, 0.85).numpy(), expected, rtol=1e-4)
    np.testing.assert_allclose(L.photometric_map(x, y, 0.0).numpy(), abs(a - b), rtol=1e-6)


def test_appearance_ignores_invalid_and_explained_pixels():
    a = _img(b=1)
    bad = a.clone()
    bad[..., :, 16:] = 1 - bad[..., :, 16:]  # wrong on the right half only
    left = torch.zeros(1, 1, 24, 32)
    left[..., :, :12] = 1
    # invalid right half: no penalty (the 3×3 SSIM window reaches 1 px past the edge, hence 12 not 16)
    assert float(L.appearance_loss(a, bad, left)) == pytest.approx(0.0, abs=1e-6)
    full = torch.ones(1, 1, 24, 32)
    err = float(L.appearance_loss(a, bad, full))
    assert err > 0.05
    # a mask of 0.5 everywhere halves the loss; normalisation is by valid pixels, not mask
    assert float(L.appearance_loss(a, bad, full, 0.5 * full)) == pytest.approx(err / 2, rel=1e-5)


def test_mask_regulariser_values():
    assert float(L.mask_regulariser(torch.ones(2, 1, 4, 4))) == pytest.approx(0.0, abs=1e-6)
    assert float(L.mask_regulariser(torch.full((2, 1, 4, 4), 0.5))) == pytest.approx(math.log(2), rel=1e-6)
    assert float(L.mask_regulariser(torch.full((1, 1, 4, 4), 0.1))) == pytest.approx(-math.log(0.1), rel=1e-5)
    m = torch.rand(2, 1, 4, 4, generator=torch.Generator().manual_seed(3)).clamp_min(1e-3)
    expected = float(torch.nn.functional.binary_cross_entropy(m, torch.ones_like(m)))
    assert float(L.mask_regulariser(m)) == pytest.approx(expected, rel=1e-5)


def test_mask_regulariser_nan_and_zero():
    """A NaN mask gives NaN (for the trainer's non-finite check), a zero mask a finite value and gradient."""
    bad = torch.full((1, 1, 4, 4), 0.5)
    bad[0, 0, 1, 2] = float("nan")
    assert math.isnan(float(L.mask_regulariser(bad)))
    zero = torch.zeros(1, 1, 4, 4, requires_grad=True)
    value = L.mask_regulariser(zero)
    value.backward()
    assert math.isfinite(float(value.detach())) and float(value.detach()) > 60
    assert torch.isfinite(zero.grad).all()


def test_smoothness_zero_for_constant_scale_invariant_and_edge_aware():
    img = _img(b=1)
    assert float(L.smoothness_loss(torch.full((1, 1, 24, 32), 3.0), img)) == 0.0
    d = 1 + torch.rand(1, 1, 24, 32, generator=torch.Generator().manual_seed(2))
    s = float(L.smoothness_loss(d, img))
    assert s > 0 and float(L.smoothness_loss(5 * d, img)) == pytest.approx(s, rel=1e-5)
    assert float(L.smoothness_loss(1 + 2 * (d - 1), img)) > s  # rougher disparity costs more
    # a disparity step that sits on an image edge is cheaper than the same step on a flat image
    step = torch.ones(1, 1, 24, 32)
    step[..., 16:] = 2.0
    edge_img = torch.zeros(1, 3, 24, 32)
    edge_img[..., 16:] = 1.0
    assert float(L.smoothness_loss(step, edge_img)) < 0.5 * float(L.smoothness_loss(step, torch.zeros_like(edge_img)))


def _consecutive(b=2, n=8, seed=0, scale=0.1):
    g = torch.Generator().manual_seed(seed)
    return pose_vec_to_mat(torch.randn(b, n, 6, generator=g, dtype=torch.float64) * scale)


def test_compose_chain_against_numpy():
    T = _consecutive()
    got = L.compose_chain(T, torch.tensor([0, 3]), 4)
    Tn = T.numpy()
    for j, a in enumerate([0, 3]):
        ref = Tn[:, a] @ Tn[:, a + 1] @ Tn[:, a + 2] @ Tn[:, a + 3]
        np.testing.assert_allclose(got[:, j].numpy(), ref, atol=1e-12)
    np.testing.assert_allclose(L.compose_chain(T, 2, 1).numpy(), Tn[:, 2])


def test_trajectory_zero_when_perfectly_composed_and_grows_with_error():
    T = _consecutive()
    direct = L.compose_chain(T, torch.arange(0, 5), 4)
    assert float(L.trajectory_loss(direct, L.compose_chain(T, torch.arange(0, 5), 4))) < 1e-12
    vals = []
    for s in (0.01, 0.03, 0.1):
        noisy = direct @ pose_vec_to_mat(torch.full((2, 5, 6), s, dtype=torch.float64))
        vals.append(float(L.trajectory_loss(noisy, direct)))
    assert vals[0] > 0 and vals[0] < vals[1] < vals[2]
    # detaching the composition stops the gradient there, not into the direct poses
    Tg = T.clone().requires_grad_(True)
    dg = direct.clone().requires_grad_(True)
    noisy = dg @ pose_vec_to_mat(torch.full((2, 5, 6), 0.05, dtype=torch.float64))
    L.trajectory_loss(noisy, L.compose_chain(Tg, torch.arange(0, 5), 4), detach_composed=True).backward()
    assert Tg.grad is None and float(dg.grad.abs().sum()) > 0


def test_cycle_zero_for_exact_inverse():
    T = _consecutive(n=3)
    assert float(L.cycle_loss(T, invert_se3(T))) < 1e-12
    off = invert_se3(T) @ pose_vec_to_mat(torch.full((2, 3, 6), 0.02, dtype=torch.float64))
    assert float(L.cycle_loss(T, off)) == pytest.approx(0.02, rel=1e-6)


class _TinyCritic(nn.Module):
    def __init__(self, patch: bool = False):
        super().__init__()
        self.conv = nn.Conv2d(3, 4, 3, padding=1)
        self.out = nn.Conv2d(4, 1, 1)
        self.patch = patch

    def forward(self, x):
        s = self.out(torch.relu(self.conv(x)))
        return s if self.patch else s.mean(dim=(1, 2, 3))


@pytest.mark.parametrize("kind", ["wgan", "lsgan"])
def test_gan_terms_move_critic_and_generator_in_opposite_directions(kind):
    torch.manual_seed(0)
    d_loss = L.wgan_critic_loss if kind == "wgan" else L.lsgan_discriminator_loss
    g_loss = L.wgan_generator_loss if kind == "wgan" else L.lsgan_generator_loss
    critic = _TinyCritic(patch=kind == "lsgan")
    if kind == "lsgan":  # start between the targets 0 (fake) and 1 (real), where the two pull apart
        with torch.no_grad():
            critic.out.bias.fill_(0.5)
    real = _img(b=4, h=16, w=16, seed=3)
    fake = _img(b=4, h=16, w=16, seed=4).requires_grad_(True)
    opt = torch.optim.SGD(critic.parameters(), lr=0.05)

    def both():
        with torch.no_grad():
            return float(d_loss(critic(real), critic(fake))), float(g_loss(critic(fake)))

    d0, g0 = both()
    for _ in range(3):  # critic steps: its loss falls, the generator's rises
        opt.zero_grad()
        d_loss(critic(real), critic(fake.detach())).backward()
        opt.step()
    d1, g1 = both()
    assert d1 < d0 and g1 > g0
    for _ in range(3):  # generator steps on the fake images: its loss falls, the critic's rises
        fake.grad = None
        g_loss(critic(fake)).backward()
        with torch.no_grad():
            fake -= 0.5 * fake.grad
    d2, g2 = both()
    assert g2 < g1 and d2 > d1


def test_lsgan_targets():
    ones, zeros = torch.ones(2, 1, 3, 3), torch.zeros(2, 1, 3, 3)
    assert float(L.lsgan_discriminator_loss(ones, zeros)) == 0.0
    assert float(L.lsgan_discriminator_loss(zeros, ones)) == 1.0
    assert float(L.lsgan_generator_loss(ones)) == 0.0 and float(L.lsgan_generator_loss(zeros)) == 1.0


def test_gradient_penalty_of_linear_critics_and_weight_clipping():
    real, fake = torch.rand(3, 3, 4, 4), torch.rand(3, 3, 4, 4)
    lin = nn.Sequential(nn.Flatten(), nn.Linear(48, 1, bias=False))
    with torch.no_grad():
        lin[1].weight.copy_(torch.randn(1, 48))
        lin[1].weight /= lin[1].weight.norm()  # ‖∇D‖ = 1 everywhere
    assert float(L.gradient_penalty(lin, real, fake).detach()) == pytest.approx(0.0, abs=1e-10)
    with torch.no_grad():
        lin[1].weight *= 3.0
    assert float(L.gradient_penalty(lin, real, fake).detach()) == pytest.approx(4.0, rel=1e-5)
    L.clip_weights(lin, 0.01)
    assert float(lin[1].weight.detach().abs().max()) <= 0.01


def test_weight_clipping_clamps_convs_and_linears_and_leaves_normalisation_free():
    net = nn.Sequential(nn.Conv2d(3, 4, 3), nn.BatchNorm2d(4), nn.Flatten(), nn.Linear(4, 1))
    with torch.no_grad():
        for p in net.parameters():
            p.fill_(0.5)
    L.clip_weights(net, 0.01)
    for layer in (net[0], net[3]):
        assert float(layer.weight.detach().abs().max()) == pytest.approx(0.01)
        assert float(layer.bias.detach().abs().max()) == pytest.approx(0.01)
    assert torch.all(net[1].weight == 0.5) and torch.all(net[1].bias == 0.5)


def test_a_weight_clipped_wgan_critic_learns_to_tell_sharp_from_blurred_views():
    # with every conv followed by batch norm (the default) and only the linear maps clipped, the critic's
    # Wasserstein estimate grows; without normalisation its scores stay near 1e-18 and it learns nothing
    from savo.train.models import WGANCritic

    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    critic = WGANCritic(0.125)
    L.clip_weights(critic, 0.01)
    opt = torch.optim.RMSprop(critic.parameters(), lr=5e-5)

    def views():
        real = torch.rand(4, 3, 32, 64, generator=gen)
        return real, torch.nn.functional.avg_pool2d(real, 3, 1, 1)

    for _ in range(40):
        real, fake = views()
        loss = L.wgan_critic_loss(critic(real), critic(fake))
        opt.zero_grad()
        loss.backward()
        opt.step()
        L.clip_weights(critic, 0.01)
    critic.eval()
    real, fake = views()
    with torch.no_grad():
        estimate = float(critic(real).mean() - critic(fake).mean())
    assert estimate > 1e-3, estimate


@pytest.mark.parametrize("window", [3, 5, 7])
def test_fused_gaussian_ssim_is_kornias(window):
    import kornia

    a, b = _img(seed=2), _img(seed=3)
    np.testing.assert_allclose(L.ssim_map(a, b, window).numpy(), kornia.metrics.ssim(a, b, window).numpy(),
                               atol=1e-6)
    dssim = kornia.losses.ssim_loss(a, b, window, reduction="none").mean(1, keepdim=True)
    np.testing.assert_allclose(L.photometric_map(b, a, 1.0, window).numpy(), dssim.numpy(), atol=1e-6)


def test_box_ssim_against_a_loop():
    a, b = _img(b=1, h=8, w=10, seed=4).double(), _img(b=1, h=8, w=10, seed=5).double()
    x = np.pad(a[0].double().numpy(), ((0, 0), (1, 1), (1, 1)), mode="reflect")
    y = np.pad(b[0].double().numpy(), ((0, 0), (1, 1), (1, 1)), mode="reflect")
    want = np.zeros((3, 8, 10))
    for c in range(3):
        for i in range(8):
            for j in range(10):
                p, q = x[c, i:i + 3, j:j + 3], y[c, i:i + 3, j:j + 3]
                mp, mq = p.mean(), q.mean()
                vp, vq, cov = (p * p).mean() - mp ** 2, (q * q).mean() - mq ** 2, (p * q).mean() - mp * mq
                want[c, i, j] = ((2 * mp * mq + 1e-4) * (2 * cov + 9e-4)) / ((mp ** 2 + mq ** 2 + 1e-4) * (vp + vq + 9e-4))
    np.testing.assert_allclose(L.ssim_map(a, b, 3, "box")[0].numpy(), want, atol=1e-9)


def test_window_valid_is_an_erosion_that_ignores_the_image_border():
    valid = torch.ones(1, 1, 5, 6)
    valid[..., 2, 3] = 0
    eroded = L.window_valid(valid, 3)
    want = torch.ones(1, 1, 5, 6)
    want[..., 1:4, 2:5] = 0
    torch.testing.assert_close(eroded, want)
    torch.testing.assert_close(L.window_valid(torch.ones(1, 1, 4, 4), 3), torch.ones(1, 1, 4, 4))


def test_out_of_view_fill_cannot_change_the_loss_with_window_validity():
    """What the warp writes outside the view (zeros, or anything) must not reach in-view pixels' SSIM.

    With ``ssim_valid="pixel"`` an in-view pixel next to the out-of-view region compares its SSIM
    window with the fill, and that error depends on the fill; with ``"window"`` it does not.
    """
    a = _img(b=1, seed=6)
    valid = torch.ones(1, 1, 24, 32)
    valid[..., 18:, :] = 0  # the bottom rows left the view (forward motion)
    black, white = a.clone(), a.clone()
    black[..., 18:, :] = 0.0
    white[..., 18:, :] = 1.0
    for mode, same in (("window", True), ("pixel", False)):
        lb = float(L.appearance_loss(a, black, valid, ssim_valid=mode))
        lw = float(L.appearance_loss(a, white, valid, ssim_valid=mode))
        assert (abs(lb - lw) < 1e-7) == same, mode
    assert float(L.appearance_loss(a, black, valid, ssim_valid="window")) == pytest.approx(0.0, abs=1e-6)
    assert float(L.appearance_loss(a, black, valid, ssim_valid="pixel")) > 1e-3


def test_photometric_normalisation_modes():
    a = _img(b=1)
    bad = (a + 0.1).clamp(0, 1)
    half = torch.zeros(1, 1, 24, 32)
    half[..., :, :16] = 1
    by_valid = float(L.appearance_loss(a, bad, half, alpha=0.0, normalise="valid"))
    by_all = float(L.appearance_loss(a, bad, half, alpha=0.0, normalise="all"))
    assert by_all == pytest.approx(by_valid / 2, rel=1e-5)  # SfMLearner's mean counts the invalid half as 0


def test_second_order_smoothness_by_hand():
    disp = torch.zeros(1, 1, 4, 5)
    disp[..., 2, 2] = 1.0  # one spike
    img = torch.zeros(1, 3, 4, 5)
    # d²/dx²: [1, -2, 1] around the spike in row 2 -> |.| sums to 4 over 3 columns x 4 rows = 12 entries
    dxx = (torch.tensor([1.0, 2.0, 1.0]).sum() / 12).item()
    dyy = 3 / 10  # the spike is next to the last row: only [1, -2] fits, over 2 rows x 5 columns
    # mixed terms: the spike's first differences differenced across the other axis
    dxy = 4 / 12  # dx (4×4) differenced along y (3×4): four entries of magnitude 1
    dyx = 4 / 12  # dy (3×5) differenced along x (3×4)
    assert float(L.smoothness_loss(disp, img, "second_order")) == pytest.approx(dxx + dyy + dxy + dyx, rel=1e-6)
    # on depth = 1/disp the same function sees the reciprocal map
    d = torch.full((1, 1, 4, 5), 0.5)
    assert float(L.smoothness_loss(d, img, "second_order", target="depth")) == pytest.approx(0.0, abs=1e-7)


def test_loss_configurations_that_cannot_learn_are_named():
    from savo.train.config import LossWeights, loss_warnings

    assert loss_warnings(LossWeights()) == []
    assert loss_warnings(LossWeights(smooth_kind="second_order", smooth=0.02)) == []
    (flat,) = loss_warnings(LossWeights(smooth=0.1))
    assert "0.133× the appearance weight" in flat and "w_smooth" in flat
    (none,) = loss_warnings(LossWeights(appearance=0))
    assert "appearance weight is 0" in none


def test_wgan_gp_with_a_batch_normalised_critic_is_named():
    from savo.train.config import LossWeights, ModelConfig, loss_warnings

    gp = LossWeights(gradient_penalty=10.0)
    (mixed,) = loss_warnings(gp, ModelConfig(), "wgan")
    assert "model.critic_norm=group" in mixed
    assert loss_warnings(gp, ModelConfig(critic_norm="group"), "wgan") == []
    assert loss_warnings(LossWeights(), ModelConfig(), "wgan") == []   # weight clipping: batch norm is the default
    assert loss_warnings(gp, ModelConfig(), "patchgan") == []


def test_min_over_pairs_takes_each_pixels_lowest_counted_error():
    # two groups of pairs into frames of a 1×2 window, 1×1×2×2 maps each; values by hand
    ones = torch.ones(1, 2, 1, 2, 2)
    a = torch.tensor([[1.0, 3.0], [1.0, 3.0]]).expand(1, 2, 1, 2, 2).clone()  # low on the left
    b = torch.full((1, 2, 1, 2, 2), 2.0)
    both = torch.ones(1, 2)
    # every pixel counted by both: the left column takes a's 1, the right b's 2
    assert float(L.min_over_pairs([a, b], [ones, ones], [both, both])) == pytest.approx(1.5)
    # with one group the min is that group's mean over its counted pixels, as appearance_loss
    assert float(L.min_over_pairs([a], [ones], [both])) == pytest.approx(float(L.mean_error(a, ones)))
    # a pixel a does not count takes b's error, even where a's (zeroed) error is lower
    a_left_out = ones.clone()
    a_left_out[..., 0] = 0.0
    assert float(L.min_over_pairs([a * a_left_out, b], [a_left_out, ones], [both, both])) == pytest.approx(2.0)
    # a pixel no pair counts leaves the mean ("valid") and counts as 0 in the mean over all pixels ("all")
    first_only = torch.tensor([[1.0, 0.0]])
    a_frame0 = (a * first_only[..., None, None, None], ones * first_only[..., None, None, None])
    assert float(L.min_over_pairs([a_frame0[0]], [a_frame0[1]], [first_only])) == pytest.approx(2.0)
    assert float(L.min_over_pairs([a_frame0[0]], [a_frame0[1]], [first_only], "all")) == pytest.approx(2.0)
    half = a_frame0[1].clone()
    half[..., 1, :] = 0.0
    assert float(L.min_over_pairs([a_frame0[0] * half], [half], [first_only], "all")) == pytest.approx(1.0)
    # gradients reach only the error each pixel took
    a_req = a.clone().requires_grad_(True)
    L.min_over_pairs([a_req, b], [ones, ones], [both, both]).backward()
    assert torch.equal(a_req.grad > 0, a < b)
