"""Benchmark the photometric ceiling: how well can the training loss pin a pose when the depth is exact?

For one held-out synthetic drive (``--seed``, ``--drive``, ``--frames``), every
frame is rendered at ``--supersample`` × ``--size`` and box-averaged to
``--size`` (each pixel integrates N×N samples; N odd so that the centre sample
is the pixel centre and gives the exact depth there), with the synthetic
sensor noise added after averaging. Then every consecutive pose T_{t-1,t} is
fitted by Adam (``--iters`` steps, lr 3e-3, started at the true pose) to the
training loss (0.85 SSIM + 0.15 L1 over the valid pixels) of warping frame
t-1 into frame t with the *true* depth of frame t (sky at 1000 m) and the
exact intrinsics of the averaged image. The composed optima are scored like
a method: 5-frame snippet ATE (SfMLearner protocol), beside the mean
training motion (the mean consecutive motion of ``--train-drives`` drives of
``--train-seed``, as bench/learn.py uses) and zero motion, and the mean
angle between fitted and true translation directions.

This is not a method (it is given the true depth and starts at the truth) but a
bound on what photometric self-supervision can resolve at a resolution: a pose
network trained on this loss cannot be expected to be more exact than the
loss's own optimum, apart from what it learns as a prior.

    python bench/ceiling.py [--size 128x64] [--supersample 3] [--frames 100] [--seed 1000] [--drive 0]
                            [--train-seed 0] [--train-drives 4] [--iters 150] [--threads 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def render_supersampled(drive, size, ss: int):
    """(rgb uint8 N×H×W×3, depth float32 N×H×W) of camera 2, each pixel the mean of ss×ss samples.

    Pixel centres at integer coordinates: fine pixel i sees coarse coordinate (i − (ss − 1)/2) / ss,
    so the fine intrinsics are fx·ss, cx·ss + (ss − 1)/2 (and likewise for y).
    """
    from savo.synth.render import NOISE_SIGMA, render_view

    W, H = size
    K = drive.K.copy()
    K[0, 0] *= ss
    K[1, 1] *= ss
    K[0, 2] = K[0, 2] * ss + (ss - 1) / 2
    K[1, 2] = K[1, 2] * ss + (ss - 1) / 2
    imgs, depths = [], []
    for i, T in enumerate(drive.poses(2)):
        fine, fine_depth = render_view(drive.world, T, K, (W * ss, H * ss), None)
        img = fine.astype(np.float32).reshape(H, ss, W, ss, 3).mean((1, 3))
        img += np.random.default_rng([drive.seed, drive.drive, i, 2]).normal(0.0, NOISE_SIGMA, img.shape)
        imgs.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        depths.append(fine_depth[ss // 2::ss, ss // 2::ss])
    return np.stack(imgs), np.stack(depths)


def fit_poses(imgs, depths, K, poses, iters: int, chunk: int = 32) -> np.ndarray:
    """Per-pair photometric optima T_{t-1,t} (N−1)×4×4 started at the truth (see the module docstring)."""
    import torch

    from savo.geometry import inverse_warp, mat_to_pose_vec, pose_vec_to_mat
    from savo.train.losses import photometric_map

    images = torch.from_numpy(imgs).permute(0, 3, 1, 2).float() / 255
    depth = torch.from_numpy(np.where(depths > 0, depths, 1000.0)).float()[:, None]
    true_rel = torch.from_numpy(np.linalg.inv(poses[:-1]) @ poses[1:]).float()
    fitted = []
    for a in range(0, len(true_rel), chunk):  # a chunk of pairs at a time keeps memory small
        b = min(a + chunk, len(true_rel))
        v = mat_to_pose_vec(true_rel[a:b]).clone().requires_grad_(True)
        Kt = torch.from_numpy(K).float().expand(b - a, 3, 3)
        opt = torch.optim.Adam([v], lr=3e-3)
        for _ in range(iters):
            warped, valid = inverse_warp(images[a:b], depth[a + 1:b + 1], pose_vec_to_mat(v), Kt)
            err = photometric_map(images[a + 1:b + 1], warped)
            loss = ((err * valid).flatten(1).sum(1) / valid.flatten(1).sum(1).clamp_min(1)).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
        fitted.append(pose_vec_to_mat(v.detach()).double().numpy())
    return np.concatenate(fitted)


def direction_error_deg(fitted_rel: np.ndarray, true_rel: np.ndarray, min_step: float = 0.1) -> float:
    """Mean angle (degrees) between fitted and true translation directions over steps longer than min_step m."""
    t_f, t_g = fitted_rel[:, :3, 3], true_rel[:, :3, 3]
    moving = np.linalg.norm(t_g, axis=1) > min_step
    u = t_f[moving] / np.linalg.norm(t_f[moving], axis=1, keepdims=True)
    g = t_g[moving] / np.linalg.norm(t_g[moving], axis=1, keepdims=True)
    return float(np.degrees(np.arccos(np.clip((u * g).sum(1), -1, 1))).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="128x64")
    ap.add_argument("--supersample", type=int, default=3, help="odd: the centre sample gives the pixel's depth")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--drive", type=int, default=0)
    ap.add_argument("--train-seed", type=int, default=0)
    ap.add_argument("--train-drives", type=int, default=4)
    ap.add_argument("--train-frames", type=int, default=150)
    ap.add_argument("--iters", type=int, default=150)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    if args.supersample < 1 or args.supersample % 2 == 0:
        ap.error("--supersample must be odd (1, 3, 5, ...)")

    import torch
    from learn import mean_motion, repeat_motion

    from savo.eval.pose import snippet_ate
    from savo.synth.drive import make_drive

    torch.set_num_threads(args.threads)
    size = tuple(int(v) for v in args.size.split("x"))
    drive = make_drive(args.seed, args.drive, args.frames, size)
    poses = drive.poses(2)
    T_mean = mean_motion([make_drive(args.train_seed, k, args.train_frames, size).poses(2)
                          for k in range(args.train_drives)])
    t0 = time.perf_counter()
    imgs, depths = render_supersampled(drive, size, args.supersample)
    t1 = time.perf_counter()
    fitted = fit_poses(imgs, depths, drive.K, poses, args.iters)
    t2 = time.perf_counter()
    traj = [np.eye(4)]
    for T in fitted:
        traj.append(traj[-1] @ T)
    true_rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    ceiling = snippet_ate(poses, np.stack(traj), 5)[0]
    mean = snippet_ate(poses, repeat_motion(T_mean, len(poses)), 5)[0]
    zero = snippet_ate(poses, repeat_motion(np.eye(4), len(poses)), 5)[0]
    print(f"drive {args.drive} of seed {args.seed}, {args.frames} frames at {size[0]}x{size[1]}, "
          f"{args.supersample}x{args.supersample} samples a pixel (render {t1 - t0:.0f} s, fit {t2 - t1:.0f} s)")
    print("| size | translation direction error of the optimum (°) | 5-frame ATE: optimum | mean training motion "
          "| zero motion |")
    print(f"| {size[0]}x{size[1]} | {direction_error_deg(fitted, true_rel):.2f} | {ceiling:.4f} | {mean:.4f} "
          f"| {zero:.4f} |")


if __name__ == "__main__":
    main()
