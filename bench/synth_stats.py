"""Motion statistics of bench/learn.py's synthetic data beside KITTI's: speed, yaw rate, turning, and the
mean-motion baseline's 5-frame ATE.

Renders exactly the data bench/learn.py trains and scores on (``savo synth``, odometry layout):
``--train-drives`` drives of ``--frames`` frames spread over the worlds ``--seed`` … ``--seed`` +
``--train-worlds`` − 1 (by default one drive of each world, as bench/learn.py) and ``--test-drives``
held-out drives of ``--test-frames`` frames of ``--seed`` + 1000, at ``--supersample`` × ``--size``
(default 20 × 150 and 2 × 400 frames at 384×192, for training at 128×64), into ``<out>/synth``
and ``<out>/synth_test`` (kept and reused), and reads the poses back through savo.kitti. Or
``--train DIR --test DIR`` reads existing odometry folders instead; ``--poses-only`` computes the
same poses without rendering (``savo.synth.drive.plan_drive``, what ``savo synth`` writes).

For each set: speed (m/s) and yaw rate (heading change between frames, degrees) with their
histograms, the share of frames at a standstill, the largest acceleration (second differences
of position), the total turning per 100 frames (sum of the absolute per-frame rotation angles),
the largest per-frame pitch change, and the 5-frame snippet ATE (SfMLearner protocol) of the
mean-motion baseline: the mean consecutive ground-truth motion of the training drives, repeated.
Beside them: the two real KITTI odometry snippets of ``--kitti`` (by default the 21-frame extracts
in tests/data: s1 straight, s2 a curve) and SfMLearner's published mean-odometry ATE on KITTI 09 and 10.

Writes ``<out>/synth_stats.md``, ``synth_stats.json`` and ``synth_stats.png`` (histograms).

    python bench/synth_stats.py [--out bench_synth_stats] [--poses-only] [--train DIR --test DIR]
                                [--train-drives 20] [--train-worlds N = train drives] [--frames 150] [--test-drives 2] [--test-frames 400]
                                [--size 128x64] [--supersample 3] [--seed 0] [--workers 2]
                                [--kitti DIR]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

KITTI_MEAN_ODOM_ATE = {"09": 0.032, "10": 0.028}   # SfMLearner (Zhou et al. 2017), Table 3, "Mean Odom."
SPEED_BINS = np.arange(0.0, 17.0, 1.0)
YAW_BINS = np.arange(0.0, 4.25, 0.25)


def motion(poses: np.ndarray, rate: float = 10.0) -> dict:
    """Per-frame speed (m/s), |yaw| (deg/frame), rotation angle (deg), |pitch change| (deg) and acceleration."""
    rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    speed = np.linalg.norm(rel[:, :3, 3], axis=1) * rate
    yaw = np.degrees(np.arctan2(rel[:, 0, 2], rel[:, 2, 2]))
    pitch = np.degrees(np.arctan2(-rel[:, 1, 2], np.hypot(rel[:, 0, 2], rel[:, 2, 2])))
    cos = np.clip((np.trace(rel[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1)
    pos = poses[:, :3, 3]
    acc = np.linalg.norm(pos[2:] - 2 * pos[1:-1] + pos[:-2], axis=1) * rate ** 2 if len(pos) > 2 else np.zeros(0)
    return {"speed": speed, "yaw": np.abs(yaw), "angle": np.degrees(np.arccos(cos)), "pitch": np.abs(pitch),
            "acc": acc}


def summary(sets: list[np.ndarray], mean_T: np.ndarray | None) -> dict:
    """Pooled statistics of a list of trajectories (see the module docstring)."""
    from learn import repeat_motion

    from savo.eval.pose import snippet_ate

    m = [motion(p) for p in sets]
    cat = {k: np.concatenate([x[k] for x in m]) for k in m[0]}
    frames = sum(len(p) for p in sets)
    out = {"drives": len(sets), "frames": frames,
           "speed_mean": float(cat["speed"].mean()), "speed_max": float(cat["speed"].max()),
           "static_share": float((cat["speed"] < 1e-3).mean()),
           "acc_max": float(cat["acc"].max()) if cat["acc"].size else 0.0,
           "yaw_mean": float(cat["yaw"].mean()), "yaw_max": float(cat["yaw"].max()),
           "turning_per_100": float(cat["angle"].sum() / frames * 100),
           "pitch_change_max": float(cat["pitch"].max()),
           "speed_hist": np.histogram(np.clip(cat["speed"], 0, SPEED_BINS[-1] - 1e-9), SPEED_BINS)[0].tolist(),
           "yaw_hist": np.histogram(np.clip(cat["yaw"], 0, YAW_BINS[-1] - 1e-9), YAW_BINS)[0].tolist()}
    if mean_T is not None:
        ates = [snippet_ate(p, repeat_motion(mean_T, len(p)), 5)[0] for p in sets]
        out["mean_motion_ate5"] = float(np.mean(ates))
        out["mean_motion_ate5_drives"] = [float(a) for a in ates]
    return out


def _read(folder: Path) -> list[np.ndarray]:
    from savo.kitti import find_odometry_sequences, stream_poses

    streams = sorted((s for s in find_odometry_sequences(folder) if s.camera == "image_2"), key=lambda s: s.sequence)
    return [stream_poses(s) for s in streams]


def plot(stats: dict, path: Path) -> None:
    """Speed and yaw-rate histograms of the pooled sets (shares of frames), written atomically."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from savo.util.atomic import atomic_write_bytes

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    for label, s in stats.items():
        if not s.get("plot", True):
            continue
        n = max(sum(s["speed_hist"]), 1)
        a.step(SPEED_BINS[:-1], np.array(s["speed_hist"]) / n, where="post", label=label)
        b.step(YAW_BINS[:-1], np.array(s["yaw_hist"]) / n, where="post", label=label)
    a.set(xlabel="speed (m/s)", ylabel="share of frames", title="speed")
    b.set(xlabel="|yaw rate| (degrees per frame, 10 Hz)", ylabel="share of frames", title="yaw rate", yscale="log")
    a.legend(fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("bench_synth_stats"))
    ap.add_argument("--train", type=Path, default=None, help="existing odometry folder of the training drives")
    ap.add_argument("--test", type=Path, default=None, help="existing odometry folder of the held-out drives")
    ap.add_argument("--poses-only", action="store_true", help="compute the poses without rendering")
    ap.add_argument("--train-drives", type=int, default=20)
    ap.add_argument("--train-worlds", type=int, default=None,
                    help="spread the training drives over this many worlds (must divide --train-drives; "
                         "default: one drive of each world)")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--test-drives", type=int, default=2)
    ap.add_argument("--test-frames", type=int, default=400)
    ap.add_argument("--size", default="128x64", help="training size WxH (rendered at --supersample times it)")
    ap.add_argument("--supersample", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--kitti", type=Path,
                    default=Path(__file__).resolve().parents[1] / "tests" / "data" / "kitti_odometry_snippet",
                    help="odometry tree of real KITTI snippets (poses/s1.txt, s2.txt; default: the 21-frame "
                         "extracts in tests/data)")
    args = ap.parse_args()
    if (args.train is None) != (args.test is None):
        ap.error("give both --train and --test, or neither")
    from learn import mean_motion, render_training_drives, training_worlds, worlds_text

    try:
        worlds, per_world = training_worlds(args.seed, args.train_drives, args.train_worlds)
    except ValueError as e:
        ap.error(str(e))

    from savo.util.atomic import atomic_write_text
    from savo.kitti import read_poses

    size = tuple(int(v) for v in args.size.split("x"))
    render = (size[0] * args.supersample, size[1] * args.supersample)
    test_seed = args.seed + 1000
    if args.train is not None:
        train, test = _read(args.train), _read(args.test)
        source = f"read from {args.train} and {args.test}"
    elif args.poses_only:
        from savo.synth.drive import plan_drive

        train = [plan_drive(w, k, args.frames).T_w_c2 for w in worlds for k in range(per_world)]
        test = [plan_drive(test_seed, k, args.test_frames).T_w_c2 for k in range(args.test_drives)]
        source = "poses computed without rendering (savo.synth.drive.plan_drive)"
    else:
        from savo.synth import synthesize

        if not (args.out / "synth" / "poses").is_dir():
            args.out.mkdir(parents=True, exist_ok=True)
            render_training_drives(args.out / "synth", worlds, per_world, args.frames, render, args.workers)
        folder = args.out / "synth_test"
        if not (folder / "poses").is_dir():
            synthesize(out=folder, layout="odometry", drives=args.test_drives, frames=args.test_frames,
                       size=render, seed=test_seed, workers=args.workers, overwrite=folder.exists())
        train, test = _read(args.out / "synth"), _read(args.out / "synth_test")
        source = f"rendered by savo synth at {render[0]}x{render[1]} into {args.out}"
    mean_T = mean_motion(train)
    world_text = f"from {args.train}" if args.train is not None else worlds_text(worlds, per_world)
    stats = {f"held-out ({len(test)} x {len(test[0])} frames, seed {test_seed})": summary(test, mean_T),
             f"training ({len(train)} x {len(train[0])} frames, {world_text})": summary(train, mean_T)}
    kitti = {}
    for name in ("s1", "s2"):
        path = args.kitti / "poses" / f"{name}.txt"
        if path.is_file():
            kitti[name] = read_poses(path)
    if kitti:
        frames = " / ".join(sorted({str(len(p)) for p in kitti.values()}))
        stats[f"KITTI snippets {' + '.join(kitti)} ({frames} frames each)"] = summary(list(kitti.values()), None)
        for name, p in kitti.items():
            stats[f"KITTI {name}"] = {**summary([p], None), "plot": False}
    args.out.mkdir(parents=True, exist_ok=True)
    head = ("| set | frames | speed mean / max (m/s) | standstill | largest acceleration (m/s²) | |yaw| mean / max "
            "(°/frame) | turning per 100 frames (°) | largest pitch change (°/frame) | mean-motion 5-frame ATE (m) |")
    lines = [f"Synthetic data {source}; mean motion of the {len(train)} training drives.", "", head,
             "|---|---|---|---|---|---|---|---|---|"]
    for label, s in stats.items():
        ate = s.get("mean_motion_ate5")
        ate_txt = (f"{ate:.4f} (" + ", ".join(f"{a:.4f}" for a in s["mean_motion_ate5_drives"]) + ")") \
            if ate is not None and len(s["mean_motion_ate5_drives"]) <= 4 else (f"{ate:.4f}" if ate is not None else "")
        lines.append(f"| {label} | {s['frames']} | {s['speed_mean']:.1f} / {s['speed_max']:.1f} | "
                     f"{100 * s['static_share']:.0f} % | {s['acc_max']:.1f} | {s['yaw_mean']:.2f} / {s['yaw_max']:.2f} | "
                     f"{s['turning_per_100']:.0f} | {s['pitch_change_max']:.2f} | {ate_txt} |")
    for seq, ate in KITTI_MEAN_ODOM_ATE.items():
        lines.append(f"| KITTI {seq}, published (SfMLearner, Mean Odom.) | | | | | | | | {ate:.3f} |")
    lines += ["", "Histograms (share of frames): synth_stats.png."]
    table = "\n".join(lines)
    print(table)
    atomic_write_text(args.out / "synth_stats.md", table + "\n")
    import record

    record.write(args.out / "synth_stats.json", "synth_stats", {
        "source": source, "stats": stats,
        "published_mean_motion_ate5": {f"KITTI {k} (SfMLearner, Mean Odom.)": v for k, v in KITTI_MEAN_ODOM_ATE.items()}})
    plot(stats, args.out / "synth_stats.png")
    print(f"wrote {args.out / 'synth_stats.md'}, synth_stats.json and synth_stats.png ({os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
