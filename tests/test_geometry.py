"""savo.geometry against hand-computed values, numpy, OpenCV and an analytic plane scene."""

from __future__ import annotations

from typing import Tuple

import cv2
import numpy as np
import pytest
import torch

from savo.geometry import (backproject, compose, inverse_warp, invert_se3, mat_to_pose_vec, pose_vec_to_mat,
                           project, scale_intrinsics, subpixel_shift)


def _K(fx=50.0, fy=30.0, cx=30.5, cy=14.0, batch=1, dtype=torch.float64):
    K = torch.tensor([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]], dtype=dtype)
    return K.expand(batch, 3, 3).clone()


def _smooth_image(h, w, batch=1, channels=3, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(batch, channels, h // 4 + 2, w // 4 + 2, generator=g, dtype=dtype)
    return torch.nn.functional.interpolate(coarse, size=(h, w), mode="bicubic", align_corners=True).clamp(0, 1)


def _T(t=(0, 0, 0), w=(0, 0, 0), dtype=torch.float64):
    return pose_vec_to_mat(torch.tensor([list(t) + list(w)], dtype=dtype))


# ----------------------------------------------------------------- SE(3)

def test_pose_vec_to_mat_matches_opencv_rodrigues():
    rng = np.random.default_rng(0)
    vecs = np.concatenate([rng.normal(size=(20, 3)), rng.uniform(-1, 1, size=(20, 3)) * 1.5], 1)
    vecs[0, 3:] = 0.0
    vecs[1, 3:] = [1e-9, -2e-9, 0.5e-9]
    T = pose_vec_to_mat(torch.from_numpy(vecs)).numpy()
    for v, M in zip(vecs, T):
        R, _ = cv2.Rodrigues(v[3:].reshape(3, 1))
        np.testing.assert_allclose(M[:3, :3], R, atol=1e-12)
        np.testing.assert_allclose(M[:3, 3], v[:3], atol=0)
        np.testing.assert_allclose(M[3], [0, 0, 0, 1], atol=0)


@pytest.mark.parametrize("angle", [0.0, 1e-10, 1e-5, 0.3, 2.0, 3.1, np.pi - 1e-4])
def test_vec_mat_vec_round_trip(angle):
    rng = np.random.default_rng(int(angle * 1000))
    axis = rng.normal(size=(8, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    vec = np.concatenate([rng.normal(size=(8, 3)), axis * angle], 1)
    back = mat_to_pose_vec(pose_vec_to_mat(torch.from_numpy(vec))).numpy()
    np.testing.assert_allclose(back, vec, atol=1e-7)


def test_mat_to_pose_vec_of_opencv_rotation():
    rng = np.random.default_rng(3)
    for _ in range(10):
        w = rng.uniform(-1.5, 1.5, size=3)
        R, _ = cv2.Rodrigues(w)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, rng.normal(size=3)
        v = mat_to_pose_vec(torch.from_numpy(T)[None])[0].numpy()
        np.testing.assert_allclose(v, np.concatenate([T[:3, 3], w]), atol=1e-10)


def test_compose_and_invert_against_numpy():
    rng = np.random.default_rng(1)
    vecs = torch.from_numpy(rng.normal(size=(2, 5, 6)) * 0.7)
    T = pose_vec_to_mat(vecs)  # batched over two leading axes
    a, b = T[0], T[1]
    np.testing.assert_allclose(compose(a, b).numpy(), np.einsum("nij,njk->nik", a.numpy(), b.numpy()), atol=1e-12)
    np.testing.assert_allclose(invert_se3(T).numpy(), np.linalg.inv(T.numpy()), atol=1e-12)
    # T_a_b @ T_b_c = T_a_c: mapping a point through both equals mapping it through the product
    p = np.append(rng.normal(size=3), 1.0)
    np.testing.assert_allclose(a[0].numpy() @ (b[0].numpy() @ p), compose(a, b)[0].numpy() @ p, atol=1e-12)


def test_gradcheck_pose_vec_to_mat_and_back():
    for vec in (torch.zeros(2, 6, dtype=torch.float64),
                torch.tensor([[0.1, -0.2, 0.3, 1e-5, -2e-5, 3e-6], [1, 2, 3, 0.4, -0.9, 1.3]], dtype=torch.float64)):
        vec.requires_grad_(True)
        assert torch.autograd.gradcheck(pose_vec_to_mat, (vec,))
        assert torch.autograd.gradcheck(lambda v: mat_to_pose_vec(pose_vec_to_mat(v)), (vec,))


def test_float32_and_grad_finite_at_identity():
    vec = torch.zeros(3, 6, requires_grad=True)
    T = pose_vec_to_mat(vec)
    assert T.dtype == torch.float32
    (T.sum() + mat_to_pose_vec(T).sum()).backward()
    assert torch.isfinite(vec.grad).all()


# ------------------------------------------------------- projection, warp

def test_backproject_project_round_trip_and_hand_values():
    K = _K(batch=2)
    depth = torch.rand(2, 1, 6, 7, dtype=torch.float64) * 10 + 1
    pts = backproject(depth, K)
    # pixel (u=4, v=2): X = (4 - cx) Z / fx, Y = (2 - cy) Z / fy
    Z = depth[1, 0, 2, 4]
    np.testing.assert_allclose(pts[1, :, 2, 4].numpy(), [(4 - 30.5) * Z / 50, (2 - 14) * Z / 30, Z], rtol=1e-12)
    uv, z = project(pts, K)
    v, u = torch.meshgrid(torch.arange(6.0, dtype=torch.float64), torch.arange(7.0, dtype=torch.float64),
                          indexing="ij")
    np.testing.assert_allclose(uv[..., 0].numpy(), u.expand(2, 6, 7).numpy(), atol=1e-10)
    np.testing.assert_allclose(uv[..., 1].numpy(), v.expand(2, 6, 7).numpy(), atol=1e-10)
    np.testing.assert_allclose(z.numpy(), depth.numpy(), atol=0)


def test_identity_pose_reproduces_image():
    src = _smooth_image(20, 30, batch=2)
    depth = torch.rand(2, 1, 20, 30, dtype=torch.float64) * 20 + 1
    warped, valid = inverse_warp(src, depth, torch.eye(4, dtype=torch.float64).expand(2, 4, 4), _K(batch=2))
    np.testing.assert_allclose(warped.numpy(), src.numpy(), atol=1e-10)
    assert valid.shape == (2, 1, 20, 30) and bool((valid == 1).all())


def test_known_translation_shifts_by_exact_pixels_with_asymmetric_intrinsics():
    # fx = 50, fy = 30 at depth 10: tx = 0.4 m -> 2 px in u; ty = 1.0 m -> 3 px in v (cx, cy play no part)
    h, w = 24, 32
    src = _smooth_image(h, w)
    depth = torch.full((1, 1, h, w), 10.0, dtype=torch.float64)
    warped, valid = inverse_warp(src, depth, _T(t=(0.4, 1.0, 0.0)), _K())
    np.testing.assert_allclose(warped[0, :, : h - 3, : w - 2].numpy(), src[0, :, 3:, 2:].numpy(), atol=1e-10)
    assert bool((valid[0, 0, : h - 3, : w - 2] == 1).all())
    assert bool((valid[0, 0, h - 3:, :] == 0).all()) and bool((valid[0, 0, :, w - 2:] == 0).all())
    assert bool((warped[0, :, h - 2:, :] == 0).all())  # beyond the image: zeros


def test_warp_matches_opencv_remap_under_general_motion():
    h, w = 30, 40
    src = _smooth_image(h, w, seed=4)
    depth = 5 + torch.linspace(0, 3, w, dtype=torch.float64).expand(1, 1, h, w)
    K = _K(fx=45, fy=38, cx=21.3, cy=13.7)
    T = _T(t=(0.2, -0.1, 0.4), w=(0.02, -0.03, 0.01))
    warped, valid = inverse_warp(src, depth, T, K)
    # independent expectation: explicit per-pixel projection in numpy, then cv2.remap (bilinear)
    Kn, Tn = K[0].numpy(), T[0].numpy()
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    Z = depth[0, 0].numpy()
    P = np.stack([(u - Kn[0, 2]) * Z / Kn[0, 0], (v - Kn[1, 2]) * Z / Kn[1, 1], Z], -1)
    Q = P @ Tn[:3, :3].T + Tn[:3, 3]
    mu = (Kn[0, 0] * Q[..., 0] / Q[..., 2] + Kn[0, 2]).astype(np.float32)
    mv = (Kn[1, 1] * Q[..., 1] / Q[..., 2] + Kn[1, 2]).astype(np.float32)
    img = src[0].permute(1, 2, 0).numpy().astype(np.float32)
    ref = cv2.remap(img, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    inside = (mu >= 0) & (mu <= w - 1) & (mv >= 0) & (mv <= h - 1)
    np.testing.assert_array_equal(valid[0, 0].numpy().astype(bool), inside)
    assert inside.mean() > 0.6
    err = np.abs(warped[0].permute(1, 2, 0).numpy() - ref)[inside]
    assert err.max() < 0.01  # cv2.remap interpolates in 1/32-pixel steps


def test_points_behind_camera_are_invalid():
    depth = torch.full((1, 1, 8, 8), 1.0, dtype=torch.float64)
    _, valid = inverse_warp(_smooth_image(8, 8), depth, _T(t=(0, 0, -2.0)), _K(fx=8, fy=8, cx=3.5, cy=3.5))
    assert bool((valid == 0).all())


def test_gradcheck_inverse_warp():
    h, w = 5, 6
    src = _smooth_image(h, w, seed=2).requires_grad_(True)
    depth = (3 + torch.rand(1, 1, h, w, dtype=torch.float64)).requires_grad_(True)
    vec = torch.tensor([[0.031, -0.017, 0.052, 0.013, -0.021, 0.007]], dtype=torch.float64, requires_grad=True)
    K = _K(fx=6.3, fy=5.1, cx=2.4, cy=2.1)

    def fn(s, d, v):
        return inverse_warp(s, d, pose_vec_to_mat(v), K)[0]

    assert torch.autograd.gradcheck(fn, (src, depth, vec), atol=1e-6)


def _render_plane(T_w_c: np.ndarray, K: np.ndarray, h: int, w: int):
    """Image and depth of the textured plane z_w = 8 + 0.2 x_w seen from camera T_w_c (analytic)."""
    n, d = np.array([-0.2, 0.0, 1.0]), 8.0
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T
    rays_w = rays @ T_w_c[:3, :3].T
    s = (d - n @ T_w_c[:3, 3]) / (rays_w @ n)
    X = T_w_c[:3, 3] + rays_w * s[..., None]
    img = np.stack([0.5 + 0.2 * np.sin(1.3 * X[..., 0] + 0.7 * X[..., 1] + c)
                    + 0.2 * np.cos(0.9 * X[..., 1] - 1.1 * X[..., 0] + 2 * c) for c in range(3)], 0)
    return img, s  # rays have z = 1, so s is the depth along z


def test_synthetic_plane_scene_warps_with_small_error():
    h, w = 48, 64
    K = np.array([[52.0, 0, 30.0], [0, 48.0, 25.5], [0, 0, 1]])
    T_w_tgt = np.eye(4)
    T_w_src = np.eye(4)
    T_w_src[:3, :3] = cv2.Rodrigues(np.array([0.0, 0.04, 0.01]))[0]
    T_w_src[:3, 3] = [0.3, 0.05, -0.5]  # the source is behind the target: forward motion
    tgt, depth = _render_plane(T_w_tgt, K, h, w)
    src, _ = _render_plane(T_w_src, K, h, w)
    T_src_tgt = torch.from_numpy(np.linalg.inv(T_w_src) @ T_w_tgt)[None]
    warped, valid = inverse_warp(torch.from_numpy(src)[None], torch.from_numpy(depth)[None, None], T_src_tgt,
                                 torch.from_numpy(K)[None])
    m = valid[0, 0].numpy().astype(bool)
    assert m.mean() > 0.9
    err = np.abs(warped[0].numpy() - tgt)[:, m]
    assert err.mean() < 5e-3 and err.max() < 0.05
    # a wrong pose gives a much larger error: the test can tell good from bad warps
    bad, _ = inverse_warp(torch.from_numpy(src)[None], torch.from_numpy(depth)[None, None],
                          _T(t=(0.0, 0.0, 0.0)), torch.from_numpy(K)[None])
    assert np.abs(bad[0].numpy() - tgt)[:, m].mean() > 10 * err.mean()


def test_warp_is_batched_and_keeps_dtype():
    src = _smooth_image(16, 20, batch=2, dtype=torch.float32)
    depth = torch.full((2, 1, 16, 20), 10.0)
    T = torch.stack([torch.eye(4), _T(t=(0.4, 0, 0), dtype=torch.float32)[0]])
    warped, valid = inverse_warp(src, depth, T, _K(batch=2, dtype=torch.float32))
    assert warped.dtype == torch.float32 and valid.dtype == torch.float32
    np.testing.assert_allclose(warped[0].numpy(), src[0].numpy(), atol=1e-5)
    np.testing.assert_allclose(warped[1, :, :, :18].numpy(), src[1, :, :, 2:].numpy(), atol=1e-5)


def test_scale_intrinsics_numpy_and_torch():
    K = np.array([[700.0, 0, 600], [0, 710, 180], [0, 0, 1]])
    sx, sy = 416 / 1242, 128 / 375
    out = scale_intrinsics(K, sx, sy)  # pixel-centre rule: c' = (c + 0.5) s - 0.5
    np.testing.assert_allclose(out, [[700 * sx, 0, 600.5 * sx - 0.5], [0, 710 * sy, 180.5 * sy - 0.5], [0, 0, 1]])
    np.testing.assert_allclose(scale_intrinsics(K, sx, sy, "plain"),
                               [[700 * sx, 0, 600 * sx], [0, 710 * sy, 180 * sy], [0, 0, 1]])
    assert K[0, 0] == 700.0  # input untouched
    Kt = torch.from_numpy(K).expand(3, 3, 3)
    out_t = scale_intrinsics(Kt, 0.5, 0.25)
    assert isinstance(out_t, torch.Tensor) and out_t.shape == (3, 3, 3)
    np.testing.assert_allclose(out_t[2].numpy(), [[350, 0, 300.25 - 0.5], [0, 177.5, 45.125 - 0.5], [0, 0, 1]])
    with pytest.raises(ValueError, match="centre, plain"):
        scale_intrinsics(K, 0.5, 0.5, "corner")


def _blob(w: int, h: int, u0: float, v0: float, sigma: float) -> np.ndarray:
    """A Gaussian spot centred at pixel coordinate (u0, v0) (pixel centres at integers)."""
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    return np.exp(-((u - u0) ** 2 + (v - v0) ** 2) / (2 * sigma ** 2))


def _centroid(img: np.ndarray) -> Tuple[float, float]:
    u, v = np.meshgrid(np.arange(img.shape[1]), np.arange(img.shape[0]))
    return float((img * u).sum() / img.sum()), float((img * v).sum() / img.sum())


@pytest.mark.parametrize("resize", ["cv2_area_third", "cv2_area_uneven", "torch_area_half"])
def test_resized_point_lands_where_scaled_intrinsics_project_it(resize):
    # a 3-D point seen at (u0, v0) by K; after the image is resized, its spot's centroid (an independent
    # measurement of where the resampling put it) is where the rescaled K projects the point
    import cv2

    W, H, X = 384, 192, np.array([1.7, -0.6, 9.0])
    K = np.array([[0.58 * W, 0, 0.47 * W], [0, 1.9 * H, 0.53 * H], [0, 0, 1.0]])  # asymmetric on purpose
    u0, v0 = (K @ X)[:2] / X[2]
    img = _blob(W, H, u0, v0, 6.0).astype(np.float32)
    if resize == "cv2_area_third":
        small = cv2.resize(img, (W // 3, H // 3), interpolation=cv2.INTER_AREA)
    elif resize == "cv2_area_uneven":
        small = cv2.resize(img, (W // 2, H // 4), interpolation=cv2.INTER_AREA)
    else:
        small = torch.nn.functional.interpolate(torch.from_numpy(img)[None, None], scale_factor=0.5,
                                                mode="area")[0, 0].numpy()
    sx, sy = small.shape[1] / W, small.shape[0] / H
    measured = np.array(_centroid(small))
    for rule, expect_ok in (("centre", True), ("plain", False)):
        Ks = scale_intrinsics(K, sx, sy, rule)
        err = np.abs((Ks @ X)[:2] / X[2] - measured)
        if expect_ok:
            assert err.max() < 0.01, (rule, err)
        else:  # the plain rule is off by 0.5 (1 - s) px on each axis
            np.testing.assert_allclose(err, [0.5 * (1 - sx), 0.5 * (1 - sy)], atol=0.01)


def test_warp_stays_exact_under_bfloat16_autocast():
    # at 416 px, bfloat16 (8 mantissa bits) would round pixel coordinates by up to 2 px
    h, w = 16, 416
    src = _smooth_image(h, w, dtype=torch.float32)
    depth = torch.full((1, 1, h, w), 10.0)
    K = _K(fx=300.0, fy=300.0, cx=207.3, cy=7.6, dtype=torch.float32)
    T = _T(t=(1 / 30, 0, 0), dtype=torch.float32)  # exactly 1 px at fx = 300, z = 10
    with torch.autocast("cpu", dtype=torch.bfloat16):
        warped, valid = inverse_warp(src.bfloat16(), depth, T, K)
    assert warped.dtype == torch.float32
    ref = src.bfloat16().float()
    np.testing.assert_allclose(warped[0, :, :, :-1].numpy(), ref[0, :, :, 1:].numpy(), atol=1e-4)
    assert bool((valid[0, 0, :, :-1] == 1).all())


def test_subpixel_shift_hand_values_and_grid_sample():
    img = torch.tensor([[0.0, 1.0, 4.0], [2.0, 3.0, 8.0]]).view(1, 1, 2, 3)
    half_x = subpixel_shift(img, torch.tensor([[0.5, 0.0]]))
    assert torch.allclose(half_x[0, 0], torch.tensor([[0.5, 2.5, 4.0], [2.5, 5.5, 8.0]]))  # last column repeated
    quarter_y = subpixel_shift(img, torch.tensor([[0.0, 0.25]]))
    assert torch.allclose(quarter_y[0, 0], torch.tensor([[0.5, 1.5, 5.0], [2.0, 3.0, 8.0]]))
    assert torch.equal(subpixel_shift(img, torch.zeros(1, 2)), img)
    # a second implementation: grid_sample at (x + dx, y + dy) with the border repeated, asymmetric size
    g = torch.Generator().manual_seed(0)
    imgs = torch.rand(3, 2, 7, 11, generator=g, dtype=torch.float64)
    shift = torch.rand(3, 2, generator=g, dtype=torch.float64)
    ys, xs = torch.meshgrid(torch.arange(7, dtype=torch.float64), torch.arange(11, dtype=torch.float64), indexing="ij")
    grid = torch.stack([(xs[None] + shift[:, 0, None, None]) / 10 * 2 - 1,
                        (ys[None] + shift[:, 1, None, None]) / 6 * 2 - 1], -1)
    ref = torch.nn.functional.grid_sample(imgs, grid, mode="bilinear", padding_mode="border", align_corners=True)
    assert torch.allclose(subpixel_shift(imgs, shift), ref, atol=1e-12)
    with pytest.raises(ValueError, match="N×2"):
        subpixel_shift(imgs, shift[:2])


def test_subpixel_shift_is_the_warp_of_a_sideways_step_past_a_plane():
    # a plane 5 m ahead, the source camera 0.03 m to the right: inverse_warp samples 50·0.03/5 = 0.3 px right
    src = _smooth_image(16, 24)
    depth = torch.full((1, 1, 16, 24), 5.0, dtype=torch.float64)
    warped, valid = inverse_warp(src, depth, _T(t=(0.03, 0, 0)), _K())
    shifted = subpixel_shift(src, torch.tensor([[0.3, 0.0]], dtype=torch.float64))
    inside = valid[0, 0].bool()
    assert inside[:, :-1].all() and not inside[:, -1].any()
    assert torch.allclose(warped[..., :-1], shifted[..., :-1], atol=1e-9)
