"""One prep task: a contiguous range of frames of one stream → zero or more shards.

The worker decodes, resizes and computes flow frame by frame, writing each
run of kept frames straight into its shard (memory: one block of frames), and returns
only the shard records and the counts. Static-frame rule (train/val splits):
frame i is kept when the median flow magnitude from the last kept frame
reaches ``min_flow`` pixels; a dropped frame ends the current run, and the
next kept frame starts a new one, so a shard's frames are consecutive in the
source and its flow is always between consecutive stored frames. Runs
shorter than ``window`` frames are not written (train/val only).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from savo.errors import DataError
from savo.prep.manifest import FORMAT_VERSION


@dataclass(frozen=True)
class Task:
    """A range of frames of one stream, with everything the worker needs (small arrays only)."""

    task_id: str
    split: str
    sequence: str
    camera: str
    source: str                          # stream folder (or video) relative to the dataset root
    frames: Any                          # savo.prep.frames.ImageFiles or VideoFrames: what the worker reads
    frame_numbers: Tuple[int, ...]
    timestamps: np.ndarray               # (N,) seconds, NaN where none
    poses: Optional[np.ndarray]          # (N,4,4) T_w_c or None
    K: np.ndarray                        # 3x3 at the stored size
    orig_size: Tuple[int, int]
    shard_dir: Path


@dataclass(frozen=True)
class WorkerOptions:
    """The parts of the prep configuration a worker uses."""

    size: Tuple[int, int]
    flow: str
    flow_params: Dict[str, Any]
    drop_static: bool
    min_flow: float
    window: int
    skip_bad_frames: bool
    config_hash: str
    savo_version: str
    single_thread: bool


def _shard_attrs(task: Task, opts: WorkerOptions, backend) -> Dict[str, Any]:
    return {"format": FORMAT_VERSION, "source": task.source, "sequence": task.sequence, "camera": task.camera,
            "orig_size": list(task.orig_size), "size": list(opts.size), "flow_backend": backend.name,
            "flow_params": json.dumps(backend.params, sort_keys=True), "savo_version": opts.savo_version,
            "config_hash": opts.config_hash, "split": task.split}


def warm_up() -> int:
    """Import what :func:`run_task` needs (OpenCV, h5py, the flow backends); run in a fresh worker so that its
    first task does not pay for them. Returns the worker's process id."""
    import os

    import cv2  # noqa: F401
    import h5py  # noqa: F401

    import savo.prep.flow  # noqa: F401
    import savo.prep.frames  # noqa: F401
    import savo.prep.shards  # noqa: F401
    return os.getpid()


def run_task(task: Task, opts: WorkerOptions) -> Dict[str, Any]:
    """Process one task; return ``{"task_id", "shards": [records], "counts": {...}}``.

    Counts: ``frames`` (source frames seen), ``kept``, ``static``,
    ``short_run``, ``bad_frame`` (frames dropped by each rule).
    """
    from savo.prep.flow import load_backend
    from savo.prep.shards import ShardWriter, disk_full_error, is_disk_full

    if opts.single_thread:
        import cv2

        cv2.setNumThreads(1)
    backend = load_backend(opts.flow, **opts.flow_params)
    attrs = _shard_attrs(task, opts, backend)
    counts = {"frames": 0, "kept": 0, "static": 0, "short_run": 0, "bad_frame": 0}
    shards: List[Dict[str, Any]] = []
    writer: Optional[ShardWriter] = None
    last_gray: Optional[np.ndarray] = None
    gap = False

    def close_run() -> None:
        nonlocal writer
        if writer is None:
            return
        if opts.drop_static and writer.n < opts.window:
            counts["short_run"] += writer.n
            writer.discard()
        else:
            counts["kept"] += writer.n
            shards.append(writer.commit())
        writer = None

    def open_run(i: int) -> ShardWriter:
        name = f"{task.sequence}_{task.camera}_{task.frame_numbers[i]:06d}.h5"
        return ShardWriter(task.shard_dir / name, opts.size, task.K, attrs, task.poses is not None)

    reader = task.frames.reader()
    try:
        for i in range(len(task.frames)):
            counts["frames"] += 1
            try:
                rgb, gray = reader.load(i, opts.size)
            except DataError:
                if not opts.skip_bad_frames:
                    raise
                counts["bad_frame"] += 1
                close_run()
                last_gray, gap = None, False
                continue
            flow = None
            if last_gray is not None:
                flow = backend(last_gray, gray)
                if opts.drop_static and float(np.median(np.hypot(flow[..., 0], flow[..., 1]))) < opts.min_flow:
                    counts["static"] += 1
                    gap = True
                    continue
            if gap or writer is None:
                close_run()
                writer = open_run(i)
                flow, gap = None, False
            pose = None if task.poses is None else task.poses[i]
            writer.append(rgb, flow, task.frame_numbers[i], float(task.timestamps[i]), pose)
            last_gray = gray
        close_run()
    except OSError as exc:
        if is_disk_full(exc):
            raise disk_full_error(writer.final if writer else task.shard_dir) from None
        raise
    finally:
        reader.close()
        if writer is not None and writer.tmp.exists():
            writer.discard()
    return {"task_id": task.task_id, "shards": shards, "counts": counts}
