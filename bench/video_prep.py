"""Benchmark `savo prep --layout video` against the same frames from PNGs (`--layout frames`).

The frames: the real KITTI odometry snippet of tests/data (sequence s1, 21
frames of 1226x370) repeated ``--repeat`` times, written once as a video
(OpenCV's VideoWriter: ``mp4v`` in .mp4, a phone-like lossy codec; ``--fourcc``
picks another) and once as the PNGs of that video's decoded frames (what
``ffmpeg -i video.mp4 frames/%06d.png`` gives: RGB, the video's exact pixels),
so both runs store the same frames and compute the same flow; the only
difference is the decoding. Each run is ``prep()`` in this process with one
worker and OpenCV on one thread (``cv2.setNumThreads(1)``), ``--split test``
(every frame stored), ``--size``, Farnebäck flow. The two runs of a trial are
made back to back, video first then PNGs, alternating the order from trial to
trial, so a change of machine speed hits both alike; the ratio printed is the
median over trials of (video time / PNG time).

    python bench/video_prep.py [--repeat 10] [--size 416x128] [--trials 5] [--fourcc mp4v]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
FRAMES = REPO / "tests" / "data" / "kitti_odometry_snippet" / "sequences" / "s1" / "image_0"
K = "707.0912 0 601.8873\n0 707.0912 183.1104\n0 0 1\n"


def make_inputs(tmp: Path, repeat: int, fourcc: str) -> tuple[Path, Path, int]:
    """(video, folder of the PNGs of its decoded frames, frame count)."""
    import cv2

    frames = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in sorted(FRAMES.glob("*.png"))] * repeat
    suffix = ".avi" if fourcc in ("MJPG", "FFV1") else ".mp4"
    video = tmp / f"drive{suffix}"
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*fourcc), 30.0, (w, h))
    for frame in frames:
        writer.write(frame)
    writer.release()
    folder = tmp / "frames"
    folder.mkdir()
    cap = cv2.VideoCapture(str(video))
    n = 0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        cv2.imwrite(str(folder / f"{n:06d}.png"), bgr)
        n += 1
    cap.release()
    assert n == len(frames), f"the video holds {n} of {len(frames)} frames"
    return video, folder, n


def prep_seconds(root: Path, layout: str, out: Path, size, k_txt: Path) -> float:
    from savo.prep import PrepConfig, prep

    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    prep(PrepConfig(data_root=root, layout=layout, out=out, split="test", size=size, workers=1,
                    intrinsics=k_txt), progress=False)
    return time.perf_counter() - start


def main() -> None:
    import cv2

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=10, help="copies of the 21 frames")
    ap.add_argument("--size", default="416x128")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--fourcc", default="mp4v", help="codec of the video: mp4v (.mp4), MJPG or FFV1 (.avi)")
    args = ap.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        video, folder, n = make_inputs(tmp, args.repeat, args.fourcc)
        k_txt = tmp / "K.txt"
        k_txt.write_text(K)
        prep_seconds(video, "video", tmp / "warm", size, k_txt)  # imports and OpenCV's first calls
        print(f"{n} frames of 1226x370 -> {size[0]}x{size[1]}, farneback, 1 worker, OpenCV on 1 thread; "
              f"{args.fourcc} video vs the PNGs of its frames; {args.trials} trials")
        times = []
        for t in range(args.trials):
            order = ("video", "frames") if t % 2 == 0 else ("frames", "video")
            got = {layout: prep_seconds(video if layout == "video" else folder, layout, tmp / f"out_{layout}", size,
                                        k_txt)
                   for layout in order}
            times.append((got["video"], got["frames"]))
            print(f"  trial {t + 1}: video {n / got['video']:.1f} frames/s, PNGs {n / got['frames']:.1f} frames/s, "
                  f"video/PNG time {got['video'] / got['frames']:.3f}")
        v, p = (statistics.median(col) for col in zip(*times))
        ratio = statistics.median(a / b for a, b in times)
        print(f"median: video {n / v:.1f} frames/s, PNGs {n / p:.1f} frames/s; video time / PNG time {ratio:.3f} "
              f"(target: at most 1.1)")


if __name__ == "__main__":
    main()
