"""Benchmark the near road as the training loss sees it: real KITTI frames beside savo synth's, one measure for both.

bench/ceiling.py needs the true depth, which real KITTI frames do not have; but the lane ahead of the
car is a plane, and a plane's depth follows from the camera's height and attitude above it. So, for
every pair of consecutive frames of a KITTI sequence with ground-truth poses (any odometry or raw tree
``savo.kitti`` reads; by default the two real snippets in tests/data) and of held-out synthetic drives
rendered as bench/learn.py renders them (``--supersample`` × ``--size``, INTER_AREA to ``--size``), in
gray (synthetic frames converted like ``cv2.COLOR_RGB2GRAY``), at ``--size``:

- the region: target pixels whose depth on the nominal road plane (1.65 m below the camera, level) is
  at most ``--zmax`` m and whose lateral offset is at most ``--xmax`` m: the lane ahead;
- the plane: 1.65 m below the camera (KITTI's cameras' height above the road, and savo synth's), its
  pitch and roll in the camera frame fitted by Adam to the mean L1 of warping frame t−1 into frame t
  with the true pose over the region, first one plane for the whole sequence, then each pair's from it
  within 1 degree (the car pitches and rolls on its springs);
- the figures, over the pairs whose true step is at least ``--min-step`` m (the raise grows with the
  step, so sources are compared at the same speed): the lane's contrast (mean absolute difference of
  neighbouring pixels of the target frames inside the region, grey levels); the mean L1 with zero motion and with the true
  pose (grey levels); how much turning the true translation by ``--turn`` degrees raises it (left,
  right, up and down, averaged; the sideways and vertical pairs alone), as bench/ceiling.py measures
  the whole frame; the direction error (degrees) of the translation that minimises the region's L1
  with the rotation kept true (``--iters`` Adam steps from the truth) and the L1 there; and the
  brightness change between the frames, the mean over pairs of |median over the region of target /
  warped source − 1| (auto-exposure and view-dependent reflectance: what brightness constancy misses),
  and the mean L1 and its raise once each pair's warped source is multiplied by that ratio.

On the synthetic drives the same figures are also computed with the renderer's true depth on the
road pixels of the region (where it is within 3 % of the plane's), which checks the plane procedure.
Moving cars (synthetic) are left out. Conventions as savo's: poses ``T_w_c``, K in pixels of the
resized image (pixel centres at integer coordinates), depth in metres along the optical axis.

    python bench/road.py [--kitti-root tests/data/kitti_odometry_snippet] [--size 128x64] [--zmax 10]
                         [--xmax 1.5] [--min-step 0.9] [--turn 1] [--seed 1000] [--drives 0,1]
                         [--frames 400] [--supersample 3] [--iters 150] [--threads 2] [--out bench_road]

Writes ``<out>/road.md`` (the table it prints), ``road.json`` (every figure) and ``road.png`` (the lane's
mean L1 as the translation turns sideways and vertically, KITTI beside savo synth).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

CAMERA_HEIGHT = 1.65        # m, KITTI's colour and gray cameras above the road (and savo synth's)
ROAD_TOLERANCE = 0.03       # a synthetic pixel is road where its true depth is within 3 % of the plane's
PAIR_BOUND = np.radians(1.0)   # rad: a pair's road pitch and roll stay within this of the sequence's
DEFAULT_KITTI = Path(__file__).resolve().parent.parent / "tests" / "data" / "kitti_odometry_snippet"


def _ceiling():
    """bench/ceiling.py, beside this file (bench/ is not a package): its renderer wrapper and turns."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_ceiling", Path(__file__).with_name("ceiling.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def plane_depth(K, params, size):
    """Depth (B×H×W, metres; 0 at and above the horizon) of the planes ``params`` (B×3 or 3: pitch, roll
    in radians, height in m) below a camera with intrinsics K (3×3) at ``size`` (W, H).

    Conventions: camera axes x right, y down, z forward; the plane is n·X = h with the unit normal
    n ∝ (−sin roll, cos pitch · cos roll, −sin pitch), so (0, 0, h) is a level road h below the camera
    and a positive pitch lowers the road ahead in the camera frame (a camera pitched up: the same pixel
    sees the road farther away). Differentiable in ``params``.
    """
    import torch

    W, H = size
    p = torch.as_tensor(params, dtype=torch.float64)
    batched = p.dim() == 2
    p = p.reshape(-1, 3)
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    pix = torch.stack([u, v, torch.ones_like(u)]).reshape(3, -1)
    rays = torch.linalg.solve(torch.as_tensor(K, dtype=torch.float64), pix).reshape(3, H, W)   # z = 1
    n = torch.stack([-torch.sin(p[:, 1]), torch.cos(p[:, 0]) * torch.cos(p[:, 1]), -torch.sin(p[:, 0])], 1)
    n = n / n.norm(dim=1, keepdim=True)
    d = torch.einsum("bc,chw->bhw", n, rays)
    depth = torch.where(d > 0.02, p[:, 2, None, None] / d.clamp_min(0.02), torch.zeros_like(d))
    return depth if batched else depth[0]


def lane_region(K, size, zmax: float, xmax: float):
    """H×W float mask of the lane ahead: depth on the level road 1.65 m below at most ``zmax`` m, |x| ≤ ``xmax`` m."""
    import torch

    W, H = size
    z = plane_depth(K, (0.0, 0.0, CAMERA_HEIGHT), size)
    u = torch.arange(W, dtype=torch.float64)[None]
    x = z * (u - float(K[0, 2])) / float(K[0, 0])   # lateral offset, m (KITTI's and savo's K have no skew)
    return ((z > 0) & (z <= zmax) & (x.abs() <= xmax)).float()


def _pair_warp(src, tgt, K):
    """warp(depth, T) → (|target − warped source| B×1×H×W, valid, warped) for the frames ``src`` (B×H×W)
    warped into ``tgt`` with the target depth B×1×H×W and the poses T (B×4×4, source in target)."""
    import torch

    from savo.geometry import inverse_warp

    src, tgt = torch.from_numpy(src)[:, None], torch.from_numpy(tgt)[:, None]
    Kt = torch.from_numpy(K).float().expand(len(src), 3, 3)

    def warp(depth, T):
        warped, valid = inverse_warp(src, depth, torch.as_tensor(T).float(), Kt)
        return (tgt - warped).abs(), valid, warped
    return warp


def _warp(gray, depth, rel, K):
    """:func:`_pair_warp` of every consecutive pair: frames gray[:-1] warped into gray[1:]."""
    return _pair_warp(gray[:-1], gray[1:], K)(depth, rel)


def _per_pair_mean(err, w):
    return (err * w).flatten(1).sum(1) / w.flatten(1).sum(1).clamp_min(1)


def fit_planes(gray, K, rel, mask, iters: int) -> np.ndarray:
    """B×3 road planes (pitch, roll, height) of the pairs: the height is the camera's, 1.65 m, and pitch and roll
    are fitted by ``iters`` Adam steps on the region's mean L1 with the true pose, first one plane for the
    sequence (from the level road), then each pair's from it, kept within PAIR_BOUND of the sequence's (the
    car pitches and rolls a little on its springs; unbounded, a pair's plane wanders off to absorb a change of
    brightness). Over a lane 6–10 m ahead the height and the pitch are nearly one unknown, so the height is
    KITTI's known mounting height rather than fitted."""
    import torch

    size = (gray.shape[2], gray.shape[1])
    attitude = torch.zeros(1, 2, dtype=torch.float64)
    height = torch.full((len(rel), 1), CAMERA_HEIGHT, dtype=torch.float64)
    for lr, per_pair in ((3e-3, False), (1e-3, True)):
        centre = attitude.clone()
        a = attitude.clone().requires_grad_(True)
        opt = torch.optim.Adam([a], lr=lr)
        for _ in range(iters):
            planes = torch.cat([a.expand(len(rel), 2), height], 1)
            depth = plane_depth(K, planes, size).float()[:, None]
            err, valid, _ = _warp(gray, depth, rel, K)
            loss = _per_pair_mean(err, valid * mask).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            if per_pair:
                with torch.no_grad():
                    a.copy_(torch.minimum(torch.maximum(a, centre - PAIR_BOUND), centre + PAIR_BOUND))
        attitude = a.detach().expand(len(rel), 2).clone()
    return torch.cat([attitude, height], 1).numpy()


def _translation_optimum(warp, depth, mask, rel, iters: int) -> np.ndarray:
    """B×4×4: ``rel`` with its translation moved by ``iters`` Adam steps (lr 3e-3) to lower the region's mean
    L1, the rotation kept true; ``warp(depth, T)`` gives (error, valid, warped)."""
    import torch

    R = torch.from_numpy(rel[:, :3, :3]).float()
    t = torch.from_numpy(rel[:, :3, 3]).float().clone().requires_grad_(True)
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(len(rel), 1, 4)

    def pose(t):
        return torch.cat([torch.cat([R, t[:, :, None]], 2), bottom], 1)

    opt = torch.optim.Adam([t], lr=3e-3)
    for _ in range(iters):
        err, valid, _ = warp(depth, pose(t))
        loss = _per_pair_mean(err, valid * mask).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return pose(t.detach()).double().numpy()


def _contrast(images, mask) -> float:
    """Mean absolute difference (grey levels) of horizontally and vertically neighbouring pixels both in ``mask``."""
    pairs_x = mask[..., :, 1:] * mask[..., :, :-1]
    pairs_y = mask[..., 1:, :] * mask[..., :-1, :]
    total = ((images[..., :, 1:] - images[..., :, :-1]).abs() * pairs_x).sum() \
        + ((images[..., 1:, :] - images[..., :-1, :]).abs() * pairs_y).sum()
    return float(total) / max(float(pairs_x.sum() + pairs_y.sum()), 1.0)


CURVE_DEGREES = (-3.0, -2.0, -1.5, -1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0)


def _turn_curve(warp, depth, mask, rel, turned) -> dict:
    """The region's mean L1 with the translation turned by each of CURVE_DEGREES sideways (positive: to the
    right) and vertically (positive: down, the camera's +y; rotation kept), in per cent above the true pose's,
    each over the pixels valid in that warp and the true pose's."""
    import torch

    err0, valid0, _ = warp(depth, rel)
    curve = {"degrees": list(CURVE_DEGREES), "sideways": [], "vertical": []}
    for a in CURVE_DEGREES:
        turns = [turned(r, abs(a)) for r in rel]         # each: left, right, down, up
        for key, (plus, minus) in (("sideways", (1, 0)), ("vertical", (2, 3))):
            T = np.stack([t[plus if a >= 0 else minus] for t in turns])
            err, valid, _ = warp(depth, T)
            w = mask * valid * valid0
            with torch.no_grad():
                curve[key].append(100 * float((err * w).sum() / (err0 * w).sum().clamp_min(1e-9) - 1))
    return curve


def road_figures(gray, K, poses, *, zmax: float, xmax: float, min_step: float, turn: float, iters: int,
                 moving=None, true_depth=None) -> list[dict]:
    """The figures of the module docstring for one sequence: a dict with the plane's depth, and a second
    with the true depth on road pixels when ``true_depth`` (N×H×W, 0 = sky) is given. ``gray`` is N×H×W
    float32 grey levels, K 3×3 at that size, ``poses`` N×4×4 ``T_w_c``, ``moving`` N×H×W bool."""
    import torch

    ceiling = _ceiling()
    turned, direction_error_deg = ceiling.turned, ceiling.direction_error_deg

    N, H, W = gray.shape
    rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    step = np.linalg.norm(rel[:, :3, 3], axis=1)
    mask = lane_region(K, (W, H), zmax, xmax).float()[None, None].expand(N - 1, 1, H, W).clone()
    if moving is not None:
        mask = mask * torch.from_numpy(~(moving[1:] | moving[:-1])).float()[:, None]
    planes = fit_planes(gray, K, rel, mask, iters)
    depth_plane = plane_depth(K, planes, (W, H)).float()[:, None]
    sources = [("plane", depth_plane, mask)]
    if true_depth is not None:
        dt = torch.from_numpy(np.where(true_depth > 0, true_depth, 1000.0)).float()[1:, None]
        road = ((dt - depth_plane).abs() <= ROAD_TOLERANCE * depth_plane).float()
        sources.append(("true depth, road pixels", dt, mask * road))
    idx = np.flatnonzero(step >= min_step)     # the pairs compared: frames idx warped into idx + 1
    if len(idx) == 0:
        return [{"depth": name, "pairs": 0} for name, _, _ in sources]
    tgt = torch.from_numpy(gray[idx + 1])[:, None]
    rel_k = rel[idx]
    warp = _pair_warp(gray[idx], gray[idx + 1], K)

    out = []
    for name, depth, m in sources:
        depth, m = depth[idx], m[idx]
        err, valid, warped = warp(depth, rel_k)
        region = (m * valid) > 0
        gain = torch.tensor([float(torch.median(tgt[i][region[i]] / warped[i][region[i]].clamp_min(1.0)))
                             if region[i].any() else 1.0 for i in range(len(idx))])[:, None, None, None]
        errs, matched, every = [err], [(tgt - gain * warped).abs()], m * valid
        for T in zip(*[turned(r, turn) for r in rel_k]):      # left, right, down, up
            e, v, w = warp(depth, np.stack(T))
            errs.append(e)
            matched.append((tgt - gain * w).abs())             # the brightness change divided out
            every = every * v
        sums = [float((e * every).sum()) for e in errs]
        rises = [100 * (s / sums[0] - 1) for s in sums[1:]]
        sums_m = [float((e * every).sum()) for e in matched]
        fitted = _translation_optimum(warp, depth, m, rel_k, iters)
        curve = _turn_curve(warp, depth, m, rel_k, turned)
        with torch.no_grad():
            e_opt, valid_opt, _ = warp(depth, fitted)
            both = every * valid_opt
            floor_gt = float((errs[0] * both).sum() / both.sum().clamp_min(1))
            floor_opt = float((e_opt * both).sum() / both.sum().clamp_min(1))
        pixels = float(every.sum())
        out.append({
            "depth": name, "pairs": len(idx), "mean_step_m": float(step[idx].mean()),
            "pixels_per_pair": pixels / len(idx), "contrast": _contrast(tgt, m),
            "pitch_deg": float(np.degrees(np.median(planes[idx, 0]))), "roll_deg": float(np.degrees(np.median(planes[idx, 1]))),
            "zero_motion": float((torch.from_numpy(gray[idx + 1] - gray[idx])[:, None].abs() * every).sum() / max(pixels, 1.0)),
            "floor": sums[0] / max(pixels, 1.0), "raise_pct": float(np.mean(rises)),
            "raise_side_pct": float(np.mean(rises[:2])), "raise_vertical_pct": float(np.mean(rises[2:])),
            "direction_error_deg": direction_error_deg(fitted, rel_k, min_step=0.0),
            "floor_true_pose": floor_gt, "floor_optimum": floor_opt,
            "brightness_change_pct": 100 * float((gain.flatten() - 1).abs().mean()),
            "floor_matched": sums_m[0] / max(pixels, 1.0),
            "raise_matched_pct": float(np.mean([100 * (s / sums_m[0] - 1) for s in sums_m[1:]])),
            "curve": curve,
        })
    return out


def kitti_sequences(root: Path, size):
    """[(name, gray N×H×W float32, K, poses)] of every drive or sequence of ``root`` with poses, one camera
    each (the left colour camera, else the left gray one), in gray, INTER_AREA to ``size``."""
    import cv2

    from savo.intrinsics import scale_intrinsics
    from savo.kitti import discover, read_image, stream_image_size, stream_intrinsics, stream_poses

    chosen: dict = {}
    for stream in discover(root):
        rank = {2: 0, 0: 1}.get(stream.cam_index)
        key = (stream.layout, stream.date, stream.sequence)
        if rank is not None and (key not in chosen or rank < chosen[key][0]):
            chosen[key] = (rank, stream)
    out = []
    for _, stream in sorted(chosen.values(), key=lambda rs: (rs[1].layout, str(rs[1].date), rs[1].sequence)):
        poses = stream_poses(stream)
        if poses is None:
            continue
        w0, h0 = stream_image_size(stream)
        gray = np.stack([cv2.resize(cv2.cvtColor(read_image(p), cv2.COLOR_RGB2GRAY), size, interpolation=cv2.INTER_AREA)
                         for p in stream.image_paths]).astype(np.float32)
        K = scale_intrinsics(stream_intrinsics(stream), size[0] / w0, size[1] / h0)
        out.append((f"KITTI {stream.sequence} {stream.camera}", gray, K, poses))
    return out


def synthetic_drive(seed: int, drive: int, frames: int, size, supersample: int):
    """(gray N×H×W float32, K, poses, moving, depth) of a held-out drive as bench/learn.py's networks see it."""
    import cv2

    from savo.synth.drive import make_drive

    d = make_drive(seed, drive, frames, size)
    rgb, depth, moving = _ceiling().render_supersampled(d, size, supersample)
    gray = np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in rgb]).astype(np.float32)
    return gray, d.K, d.poses(2), moving, depth


def _row(source: str, f: dict) -> str:
    return (f"| {source} | {f['depth']} | {f['pairs']} | {f['mean_step_m']:.2f} | {f['pixels_per_pair']:.0f} "
            f"| {f['pitch_deg']:+.2f} / {f['roll_deg']:+.2f} | {f['contrast']:.2f} | {f['zero_motion']:.2f} | {f['floor']:.2f} | {f['raise_pct']:+.1f} % ({f['raise_side_pct']:+.1f} %, "
            f"{f['raise_vertical_pct']:+.1f} %) | {f['direction_error_deg']:.2f} | {f['floor_true_pose']:.2f} → "
            f"{f['floor_optimum']:.2f} | {f['brightness_change_pct']:.2f} % | {f['floor_matched']:.2f} "
            f"| {f['raise_matched_pct']:+.1f} % |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bench/road.py", description=__doc__.splitlines()[0])
    ap.add_argument("--kitti-root", type=Path, default=DEFAULT_KITTI, help="a KITTI odometry or raw tree")
    ap.add_argument("--size", default="128x64")
    ap.add_argument("--zmax", type=float, default=10.0, help="m: the region's farthest road depth")
    ap.add_argument("--xmax", type=float, default=1.5, help="m: the region's half-width")
    ap.add_argument("--min-step", type=float, default=0.9, help="m a frame: the pairs compared")
    ap.add_argument("--turn", type=float, default=1.0, help="degrees the translation is turned")
    ap.add_argument("--seed", type=int, default=1000, help="synthetic world of the held-out drives")
    ap.add_argument("--drives", default="0,1", help="held-out synthetic drives ('' for none)")
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--supersample", type=int, default=3)
    ap.add_argument("--iters", type=int, default=150)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("bench_road"), help="folder for road.md, road.json, road.png")
    args = ap.parse_args(argv)
    import torch

    from savo.errors import SavoError

    try:
        size = tuple(int(v) for v in args.size.lower().split("x"))
        if len(size) != 2 or min(size) < 16:
            raise ValueError
    except ValueError:
        print(f"bench/road.py: error: --size {args.size!r} is not WxH with both at least 16, e.g. 128x64", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    try:
        kitti = kitti_sequences(args.kitti_root, size)
    except SavoError as e:
        print(f"bench/road.py: error: {e}", file=sys.stderr)
        return 2
    if not kitti:
        print(f"bench/road.py: error: {args.kitti_root} holds no KITTI sequence with ground-truth poses; "
              "give --kitti-root an odometry tree with poses/ or a raw tree with oxts/", file=sys.stderr)
        return 2
    opts = dict(zmax=args.zmax, xmax=args.xmax, min_step=args.min_step, turn=args.turn, iters=args.iters)
    t0 = time.perf_counter()
    rows = []
    for name, gray, K, poses in kitti:
        rows += [(name, f) for f in road_figures(gray, K, poses, **opts)]
    for drive in [int(d) for d in args.drives.split(",") if d.strip()]:
        gray, K, poses, moving, depth = synthetic_drive(args.seed, drive, args.frames, size, args.supersample)
        rows += [(f"synth seed {args.seed} drive {drive:02d}", f)
                 for f in road_figures(gray, K, poses, moving=moving, true_depth=depth, **opts)]
    title = (f"the lane ahead at {size[0]}x{size[1]}: road depth <= {args.zmax:g} m, |x| <= {args.xmax:g} m; pairs "
             f"with steps of at least {args.min_step:g} m; turned {args.turn:g}° ({time.perf_counter() - t0:.0f} s)")
    table = "\n".join([
        title,
        f"| frames | depth | pairs | mean step (m) | pixels a pair | road pitch / roll (°) | contrast | mean L1: zero "
        f"motion | true pose | raise, turned {args.turn:g}° (sideways, vertical) | direction error of the L1 optimum "
        f"after {args.iters} steps (°) | L1: true pose → optimum | brightness change a frame | true pose, brightness "
        "matched | raise, brightness matched |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *[_row(name, f) if f["pairs"] else f"| {name} | {f['depth']} | 0 (no step of {args.min_step:g} m) |"
          for name, f in rows]])
    print(table)
    write_outputs(args.out, table, rows, vars(args), size, argv)
    return 0


def write_outputs(out: Path, table: str, rows: list, args: dict, size, argv=None) -> None:
    """``out``/road.md (the table), road.json (every figure, with the arguments) and road.png (the lane's L1
    as the translation turns), each written whole under its final name."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from savo.util.atomic import atomic_write_bytes, atomic_write_text

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "road.md", table + "\n")
    import record

    record.write(out / "road.json", "road", {"args": {k: str(v) if isinstance(v, Path) else v for k, v in args.items()},
                                             "rows": [{"frames": name, **f} for name, f in rows]}, argv)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for name, f in rows:
        if not f["pairs"] or f["depth"] != "plane":
            continue
        style = "-" if name.startswith("KITTI") else "--"
        for ax, key in zip(axes, ("sideways", "vertical")):
            ax.plot(f["curve"]["degrees"], f["curve"][key], style, marker="o", ms=3,
                    label=f"{name} ({f['mean_step_m']:.2f} m a frame)")
    for ax, key, plus in zip(axes, ("sideways", "vertical"), ("right", "down")):
        ax.set(xlabel=f"translation turned {key} (degrees, + {plus})", title=f"turned {key}")
        ax.axhline(0, color="0.6", lw=0.8)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("lane's mean L1 above the true pose's (%)")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"the lane ahead at {size[0]}x{size[1]}: real KITTI (solid) and savo synth (dashed)", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(out / "road.png", buf.getvalue())


if __name__ == "__main__":
    raise SystemExit(main())
