"""Benchmark the photometric ceiling: how well can the training loss pin a pose when the depth is exact?

For one held-out synthetic drive (``--seed``, ``--drive``, ``--frames``), every
frame is made as bench/learn.py makes its frames: rendered by ``savo synth`` at
``--supersample`` × ``--size`` (with the drive's exposure and sensor noise) and
INTER_AREA-resized to ``--size`` by prep, so each pixel integrates N×N samples
(N odd, so that the centre sample is the pixel centre and gives the exact
depth there). Pixels that
see an independently moving car (in either frame of a pair) are left out:
no ego-motion explains them. Then every consecutive pose T_{t-1,t} is fitted
by Adam (``--iters`` steps, lr 3e-3, started at the true pose) to the
training loss (0.85 SSIM + 0.15 L1 over the pixels whose whole 3×3 SSIM window is in view, the
defaults of ``savo.train.config.LossWeights``, as ``appearance_loss`` counts them) of warping frame
t-1 into frame t with the *true* depth of frame t (sky at 1000 m) and the
exact intrinsics of the averaged image. The composed optima are scored like
a method: 5-frame snippet ATE (SfMLearner protocol), beside the mean
training motion (the mean consecutive motion of ``--train-drives`` drives of
``--train-seed``, as bench/learn.py uses) and zero motion, and the mean
angle between fitted and true translation directions.

The same thing measured directly, without a fit: the mean L1 warp error of
consecutive frames with the true depth and pose, and with the true
translation turned by ``--turn`` degrees (rotation kept; four turns, left,
right, up and down of the direction of motion, averaged; also the sideways
and the vertical pair alone), over the pixels valid in all five warps; the
table gives how much the turn raises the error (pairs that move at least
0.1 m), by bands of the target pixel's true depth, the share of the floor
and of the raise that each band holds, and by bands of the pair's step
length, the raise and the optimum's direction error (a turn moves the flow
in proportion to the step, so slow stretches see it least).

This is not a method (it is given the true depth and starts at the truth) but a
bound on what photometric self-supervision can resolve at a resolution: a pose
network trained on this loss cannot be expected to be more exact than the
loss's own optimum, apart from what it learns as a prior.

With ``--intrinsics plain`` the fit and the L1 rows use the K that ``savo prep``
stored before shard format 2 (principal point scaled plainly, c·s, so off by
(ss − 1) / (2 ss) px from the averaged image's), to measure what that rule
costs; the table then also gives the signed mean yaw of the fitted directions
against the true ones.

    python bench/ceiling.py [--size 128x64] [--supersample 3] [--frames 100] [--seed 1000] [--drive 0]
                            [--train-seed 0] [--train-drives 20] [--iters 150] [--turn 1] [--threads 2]
                            [--intrinsics centre|plain] [--json FILE]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from tqdm import tqdm


def render_supersampled(drive, size, ss: int):
    """(rgb uint8 N×H×W×3, depth float32 N×H×W, moving bool N×H×W) of camera 2 as bench/learn.py's
    networks see them: rendered at ss × size with sensor noise (what ``savo synth`` writes), then
    INTER_AREA-resized to ``size`` (what ``savo prep`` does); depth is the centre sample's and a pixel
    is moving when any of its samples sees a moving car.

    Pixel centres at integer coordinates: fine pixel i sees coarse coordinate (i − (ss − 1)/2) / ss,
    so the fine intrinsics are fx·ss, cx·ss + (ss − 1)/2 (and likewise for y).
    """
    import cv2

    from savo.intrinsics import scale_intrinsics
    from savo.synth.drive import render_frame

    W, H = size
    K = scale_intrinsics(drive.K, ss, ss)  # the pixel-centre rule: c·ss + (ss − 1) / 2
    imgs, depths, moving = [], [], []
    for i, T in enumerate(tqdm(drive.poses(2), desc="render", unit="frame", leave=False)):
        fine, fine_depth, fine_moving = render_frame(drive, i, T, 2, noise=True, K=K, size=(W * ss, H * ss))
        imgs.append(cv2.resize(fine, (W, H), interpolation=cv2.INTER_AREA))
        depths.append(fine_depth[ss // 2::ss, ss // 2::ss])
        moving.append(fine_moving.reshape(H, ss, W, ss).any((1, 3)))
    return np.stack(imgs), np.stack(depths), np.stack(moving)


def _pair_masks(moving, depth, K, rel):
    """Static target pixels whose source sample does not touch a moving car either (B×1×H×W float)."""
    import torch

    from savo.geometry import inverse_warp

    mov = torch.from_numpy(moving.astype(np.float32))[:, None]
    warped, _ = inverse_warp(mov[:-1], depth, rel, K)
    return ((mov[1:] == 0) & (warped == 0)).float()


def fit_poses(imgs, depths, K, poses, static, iters: int, chunk: int = 32) -> np.ndarray:
    """Per-pair photometric optima T_{t-1,t} (N−1)×4×4 started at the truth (see the module docstring)."""
    import torch

    from savo.geometry import inverse_warp, mat_to_pose_vec, pose_vec_to_mat
    from savo.train.losses import photometric_map, window_valid
    from savo.train.config import LossWeights

    lw = LossWeights()  # the training loss's defaults: α, SSIM window and kernel, which pixels count
    images = torch.from_numpy(imgs).permute(0, 3, 1, 2).float() / 255
    depth = torch.from_numpy(np.where(depths > 0, depths, 1000.0)).float()[:, None]
    true_rel = torch.from_numpy(np.linalg.inv(poses[:-1]) @ poses[1:]).float()
    fitted = []
    for a in tqdm(range(0, len(true_rel), chunk), desc="fit", unit="chunk", leave=False):
        b = min(a + chunk, len(true_rel))      # a chunk of pairs at a time keeps memory small
        v = mat_to_pose_vec(true_rel[a:b]).clone().requires_grad_(True)
        Kt = torch.from_numpy(K).float().expand(b - a, 3, 3)
        keep = static[a:b]
        opt = torch.optim.Adam([v], lr=3e-3)
        for _ in range(iters):
            warped, valid = inverse_warp(images[a:b], depth[a + 1:b + 1], pose_vec_to_mat(v), Kt)
            err = photometric_map(images[a + 1:b + 1], warped, lw.ssim_alpha, lw.ssim_window, lw.ssim_kernel)
            if lw.ssim_alpha > 0 and lw.ssim_valid == "window":
                valid = window_valid(valid, lw.ssim_window)   # as appearance_loss: whole SSIM window in view
            w = valid * keep
            loss = ((err * w).flatten(1).sum(1) / w.flatten(1).sum(1).clamp_min(1)).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
        fitted.append(pose_vec_to_mat(v.detach()).double().numpy())
    return np.concatenate(fitted)


def turned(T: np.ndarray, degrees: float) -> list[np.ndarray]:
    """T with its translation turned by ``degrees`` towards each of four perpendiculars (rotation kept), in
    this order: left, right, down and up of it in the camera frame (x right, y down) for a translation
    that points forward (the sideways axis is t × y, the vertical one that axis × t)."""
    t = T[:3, 3]
    n = np.linalg.norm(t)
    if n == 0:
        return [T.copy() for _ in range(4)]
    f = t / n
    side = np.cross(f, [0.0, 1.0, 0.0])
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-9 else np.array([1.0, 0.0, 0.0])
    up = np.cross(side, f)
    a = np.radians(degrees)
    out = []
    for axis in (side, -side, up, -up):   # the perpendicular the direction tilts towards
        T2 = T.copy()
        T2[:3, 3] = n * (np.cos(a) * f + np.sin(a) * axis)
        out.append(T2)
    return out


DEPTH_BANDS = (0.0, 5.0, 10.0, 20.0, 40.0, 80.0, np.inf)   # m; sky (depth 0) counts as 1000 m
STEP_BANDS = (0.1, 0.4, 0.7, 1.0, np.inf)                   # m a frame (10 Hz: 1 m a frame is 10 m/s)


def turn_sensitivity(imgs, depths, K, poses, static, degrees: float, min_step: float = 0.1,
                     by_depth: dict | None = None, by_step: dict | None = None) -> tuple[float, list]:
    """(mean L1 with the true pose, [mean L1 with the translation turned left, right, down, up by
    ``degrees``]), grey levels (of 255), over the pixels that are valid, static and inside in all five
    warps, pooled over the pairs that move at least ``min_step`` m. With ``by_depth`` (a dict), it is
    filled per band of DEPTH_BANDS (the target pixel's true depth) with ``{"pixels", "floor", "turned"}``
    sums, to show where the floor and the raise come from; ``by_step`` likewise per band of STEP_BANDS
    (the pair's true step length), since a turn of the direction moves the flow in proportion to it."""
    import torch

    from savo.geometry import inverse_warp

    images = torch.from_numpy(imgs).permute(0, 3, 1, 2).float()
    depth = torch.from_numpy(np.where(depths > 0, depths, 1000.0)).float()[:, None]
    rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    sums, count = np.zeros(5), 0.0
    Kt = torch.from_numpy(K).float()[None]
    for i in range(len(rel)):
        if np.linalg.norm(rel[i, :3, 3]) < min_step:
            continue
        errs, mask = [], static[i:i + 1].clone()
        for T in [rel[i]] + turned(rel[i], degrees):
            warped, valid = inverse_warp(images[i:i + 1], depth[i + 1:i + 2], torch.from_numpy(T).float()[None], Kt)
            errs.append((images[i + 1:i + 2] - warped).abs().mean(1, keepdim=True))
            mask = mask * valid
        pair = [float((e * mask).sum()) for e in errs]
        sums += pair
        count += float(mask.sum())
        if by_step is not None:
            step = float(np.linalg.norm(rel[i, :3, 3]))
            lo, hi = next((lo, hi) for lo, hi in zip(STEP_BANDS[:-1], STEP_BANDS[1:]) if lo <= step < hi)
            band = by_step.setdefault((lo, hi), {"pairs": 0, "pixels": 0.0, "floor": 0.0, "turned": 0.0})
            band["pairs"] += 1
            band["pixels"] += float(mask.sum())
            band["floor"] += pair[0]
            band["turned"] += sum(pair[1:]) / 4
        if by_depth is not None:
            z = depth[i + 1:i + 2]
            for lo, hi in zip(DEPTH_BANDS[:-1], DEPTH_BANDS[1:]):
                m = mask * ((z >= lo) & (z < hi)).float()
                band = by_depth.setdefault((lo, hi), {"pixels": 0.0, "floor": 0.0, "turned": 0.0})
                band["pixels"] += float(m.sum())
                band["floor"] += float((errs[0] * m).sum())
                band["turned"] += float(sum((e * m).sum() for e in errs[1:])) / 4
    means = sums / max(count, 1.0)
    return float(means[0]), [float(m) for m in means[1:]]


def yaw_bias_deg(fitted_rel: np.ndarray, true_rel: np.ndarray, min_step: float = 0.1) -> float:
    """Mean signed yaw (degrees, about the camera's y axis) of fitted minus true translation directions."""
    t_f, t_g = fitted_rel[:, :3, 3], true_rel[:, :3, 3]
    moving = np.linalg.norm(t_g, axis=1) > min_step
    yaw = lambda t: np.degrees(np.arctan2(t[moving, 0], t[moving, 2]))  # noqa: E731
    return float(np.mean(yaw(t_f) - yaw(t_g)))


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
    ap.add_argument("--train-drives", type=int, default=20)
    ap.add_argument("--train-frames", type=int, default=150)
    ap.add_argument("--iters", type=int, default=150)
    ap.add_argument("--turn", type=float, default=1.0, help="degrees the translation is turned for the L1 row")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--intrinsics", choices=["centre", "plain"], default="centre",
                    help="K of the fit: the averaged image's (centre) or prep's old plain scaling")
    ap.add_argument("--json", default=None, help="also write the figures here (bench/record.py)")
    args = ap.parse_args()
    if args.supersample < 1 or args.supersample % 2 == 0:
        ap.error("--supersample must be odd (1, 3, 5, ...)")

    import torch
    from learn import mean_motion, repeat_motion

    from savo.eval.pose import snippet_ate
    from savo.intrinsics import scale_intrinsics
    from savo.synth.drive import make_drive, plan_drive

    torch.set_num_threads(args.threads)
    size = tuple(int(v) for v in args.size.split("x"))
    drive = make_drive(args.seed, args.drive, args.frames, size)
    poses = drive.poses(2)
    T_mean = mean_motion([plan_drive(args.train_seed, k, args.train_frames).T_w_c2 for k in range(args.train_drives)])
    t0 = time.perf_counter()
    imgs, depths, moving = render_supersampled(drive, size, args.supersample)
    t1 = time.perf_counter()
    true_rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    depth_t = torch.from_numpy(np.where(depths > 0, depths, 1000.0)).float()[1:, None]
    static = _pair_masks(moving, depth_t, torch.from_numpy(drive.K).float().expand(len(true_rel), 3, 3),
                         torch.from_numpy(true_rel).float())
    K_fit = drive.K
    if args.intrinsics == "plain":  # what prep stored before shard format 2: the fine K scaled by 1/ss plainly
        ss = args.supersample
        K_fit = scale_intrinsics(scale_intrinsics(drive.K, ss, ss), 1 / ss, 1 / ss, "plain")
    bands: dict = {}
    steps: dict = {}
    base, turns = turn_sensitivity(imgs, depths, K_fit, poses, static, args.turn, by_depth=bands, by_step=steps)
    raise_all, raise_side, raise_up = (100 * (np.mean(t) / base - 1) for t in (turns, turns[:2], turns[2:]))
    fitted = fit_poses(imgs, depths, K_fit, poses, static, args.iters)
    t2 = time.perf_counter()
    traj = [np.eye(4)]
    for T in fitted:
        traj.append(traj[-1] @ T)
    ceiling = snippet_ate(poses, np.stack(traj), 5)[0]
    mean = snippet_ate(poses, repeat_motion(T_mean, len(poses)), 5)[0]
    zero = snippet_ate(poses, repeat_motion(np.eye(4), len(poses)), 5)[0]
    print(f"drive {args.drive} of seed {args.seed}, {args.frames} frames at {size[0]}x{size[1]}, "
          f"{args.supersample}x{args.supersample} samples a pixel, {args.intrinsics} K "
          f"(render {t1 - t0:.0f} s, fit {t2 - t1:.0f} s); signed yaw of the fitted directions "
          f"{yaw_bias_deg(fitted, true_rel):+.2f}°")
    print("| size | translation direction error of the optimum (°) | 5-frame ATE: optimum | mean training motion "
          f"| zero motion | mean L1, true pose | mean L1, translation turned {args.turn:g}° | raise (left/right, "
          "up/down) |")
    print(f"| {size[0]}x{size[1]} | {direction_error_deg(fitted, true_rel):.2f} | {ceiling:.4f} | {mean:.4f} "
          f"| {zero:.4f} | {base:.3f} | {np.mean(turns):.3f} | {raise_all:+.1f} % ({raise_side:+.1f} %, "
          f"{raise_up:+.1f} %) |")
    print_depth_bands(bands)
    print_step_bands(steps, fitted, true_rel)
    if args.json:
        import record

        length = np.linalg.norm(true_rel[:, :3, 3], axis=1)

        def band(lo, hi):
            return [float(lo), float(hi) if np.isfinite(hi) else None]

        record.write(args.json, "ceiling", {
            "drive": args.drive, "seed": args.seed, "frames": args.frames, "size": list(size),
            "supersample": args.supersample, "intrinsics": args.intrinsics, "iters": args.iters, "turn_deg": args.turn,
            "direction_error_deg": float(direction_error_deg(fitted, true_rel)),
            "yaw_bias_deg": float(yaw_bias_deg(fitted, true_rel)), "ate5_optimum": float(ceiling),
            "ate5_mean_motion": float(mean), "ate5_zero_motion": float(zero), "l1_true_pose": float(base),
            "l1_turned": float(np.mean(turns)), "raise_pct": float(raise_all), "raise_sideways_pct": float(raise_side),
            "raise_vertical_pct": float(raise_up),
            "depth_bands": [{"depth_m": band(lo, hi), **{k: float(v) for k, v in b.items()}}
                            for (lo, hi), b in bands.items()],
            "step_bands": [{"step_m": band(lo, hi), **{k: float(v) for k, v in b.items()},
                            "direction_error_deg": float(direction_error_deg(fitted[(length >= lo) & (length < hi)],
                                                                             true_rel[(length >= lo) & (length < hi)]))}
                           for (lo, hi), b in sorted(steps.items())]})


def print_step_bands(steps: dict, fitted: np.ndarray, true_rel: np.ndarray) -> None:
    """The raise and the optimum's direction error by the pair's true step length."""
    length = np.linalg.norm(true_rel[:, :3, 3], axis=1)
    print("| step length (m a frame) | pairs | mean L1, true pose | raise, turned | direction error of the optimum (°) |")
    print("|---|---|---|---|---|")
    for (lo, hi), b in sorted(steps.items()):
        sel = (length >= lo) & (length < hi)
        name = f"{lo:g}–{hi:g}" if np.isfinite(hi) else f"over {lo:g}"
        print(f"| {name} | {b['pairs']} | {b['floor'] / b['pixels']:.3f} | {100 * (b['turned'] / b['floor'] - 1):+.1f} % "
              f"| {direction_error_deg(fitted[sel], true_rel[sel]):.2f} |")


def print_depth_bands(bands: dict) -> None:
    """Where the L1 floor and the raise of the turned warps come from, by the target pixel's true depth."""
    pix = sum(b["pixels"] for b in bands.values())
    floor = sum(b["floor"] for b in bands.values())
    rise = sum(b["turned"] - b["floor"] for b in bands.values())
    print("| true depth (m) | pixels | share of the floor | share of the raise | raise within the band |")
    print("|---|---|---|---|---|")
    for (lo, hi), b in bands.items():
        if b["pixels"] == 0:
            continue
        name = f"{lo:g}–{hi:g}" if np.isfinite(hi) else f"over {lo:g} (sky included)"
        print(f"| {name} | {100 * b['pixels'] / pix:.1f} % | {100 * b['floor'] / floor:.1f} % "
              f"| {100 * (b['turned'] - b['floor']) / rise:.1f} % | {100 * (b['turned'] / b['floor'] - 1):+.1f} % |")


if __name__ == "__main__":
    main()
