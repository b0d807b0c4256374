"""The prep pipeline: plan tasks, skip finished ones, run the rest in parallel, keep the manifest.

Tasks are ranges of at most ``shard_frames`` frames of one stream; worker
processes run them (:mod:`savo.prep.parallel`: forked from this process,
loky processes through joblib, or a dask.distributed cluster) and each
returns only shard records and counts. The manifest
is rewritten atomically after every finished task, so a killed run keeps
what it finished and a re-run with the same configuration does the rest.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from savo import __version__
from savo.errors import ShardError, file_error
from savo.prep.config import PrepConfig, config_hash
from savo.prep.manifest import FORMAT_VERSION, MANIFEST, read_manifest, write_manifest
from savo.prep.shards import TEMP_MARK, sha256_file
from savo.prep.parallel import TaskRunner, resolve_backend
from savo.prep.worker import Task, WorkerOptions

COUNT_KEYS = ("frames", "kept", "static", "short_run", "bad_frame")


@dataclass
class PrepSummary:
    """What a prep run did; ``str()`` is the summary the CLI prints."""

    out: Path
    drives: Dict[str, int]
    streams: int
    counts: Dict[str, int]
    shards: int
    shards_reused: int
    bytes_on_disk: int
    seconds: float
    frames_processed: int
    excluded: Dict[str, List[str]] = field(default_factory=dict)
    rebuilt: List[str] = field(default_factory=list)   # "<shard>: why" for each finished task written again

    @property
    def frames_per_second(self) -> float:
        """Source frames processed by this run per wall-clock second."""
        return self.frames_processed / self.seconds if self.seconds > 0 else 0.0

    def __str__(self) -> str:
        c = self.counts
        drives = ", ".join(f"{n} {split}" for split, n in sorted(self.drives.items()))
        lines = [f"prep: {sum(self.drives.values())} drives ({drives}), {self.streams} streams -> {self.out}",
                 f"  frames: {c['frames']} seen, {c['kept']} kept; dropped {c['static']} static "
                 f"(below --min-flow), {c['short_run']} in runs shorter than --window, {c['bad_frame']} unreadable",
                 f"  shards: {self.shards} ({self.shards_reused} reused from an earlier run), "
                 f"{self.bytes_on_disk / 1e6:.1f} MB on disk",
                 f"  time: {self.seconds:.1f} s, {self.frames_per_second:.1f} frames/s"]
        for reason, names in self.excluded.items():
            lines.append(f"  left out ({reason}): {', '.join(names)}")
        lines += [f"  rebuilt {why}" for why in self.rebuilt]
        return "\n".join(lines)


def _stream_info(stream):
    """K, size, timestamps and poses of a stream; calibration problems name the file."""
    from savo import kitti

    try:
        K = np.asarray(kitti.stream_intrinsics(stream), np.float64)
    except (OSError, KeyError, ValueError) as exc:
        raise file_error(stream.calib_path, f"calibration for {stream.sequence} {stream.camera} cannot be read ({exc})",
                         fix="restore the calibration files of this drive or leave it out with --drives/--seqs") from None
    size = tuple(int(v) for v in kitti.stream_image_size(stream))
    times = np.asarray(kitti.stream_timestamps(stream), np.float64)
    poses = kitti.stream_poses(stream)
    return K, size, times, (None if poses is None else np.asarray(poses, np.float64))


def plan_tasks(config: PrepConfig, selection) -> List[Task]:
    """Split every selected stream into tasks of at most ``shard_frames`` frames (near-equal parts)."""
    from savo.prep.frames import ImageFiles, scale_intrinsics
    from savo.prep.sources import OwnStream

    tasks = []
    out = Path(config.out)
    for stream, split in selection.streams:
        own = isinstance(stream, OwnStream)
        K, orig, times, poses = stream.info() if own else _stream_info(stream)
        n = len(stream.frame_numbers)
        parts = -(-n // config.shard_frames)
        bounds = np.linspace(0, n, parts + 1).round().astype(int)
        source = stream.record()["path"] if own else os.path.relpath(Path(stream.image_paths[0]).parent, stream.root)
        for a, b in zip(bounds[:-1], bounds[1:]):
            tasks.append(Task(
                task_id=f"{split}/{stream.sequence}_{stream.camera}_{stream.frame_numbers[a]:06d}",
                split=split, sequence=stream.sequence, camera=stream.camera, source=source,
                frames=stream.frames(a, b) if own else ImageFiles(tuple(stream.image_paths[a:b])),
                frame_numbers=tuple(stream.frame_numbers[a:b]),
                timestamps=times[a:b], poses=None if poses is None else poses[a:b],
                K=scale_intrinsics(K, orig, config.size), orig_size=orig, shard_dir=out / "shards" / split))
    return tasks


def _remove_temps(out: Path) -> None:
    for path in out.rglob(f"*{TEMP_MARK}*"):
        path.unlink(missing_ok=True)


def _start_manifest(config: PrepConfig, record: Dict[str, Any], chash: str) -> Dict[str, Any]:
    """The manifest to continue: the existing one when its configuration matches, else a fresh one."""
    out = Path(config.out)
    fresh = {"format": FORMAT_VERSION, "savo_version": __version__, "config": record, "config_hash": chash,
             "complete": False, "tasks": {}, "shards": []}
    if not (out / MANIFEST).exists():
        if (out / "shards").exists() and not config.overwrite:
            raise file_error(out, "holds shards but no manifest.json", fix="add --overwrite to start over",
                             cls=ShardError)
        shutil.rmtree(out / "shards", ignore_errors=True)
        return fresh
    old = read_manifest(out)
    if old.get("config_hash") == chash:
        old["config"] = record  # unhashed fields (e.g. skip_bad_frames) follow this run
        return old
    if not config.overwrite:
        changed = sorted(k for k in set(record) | set(old.get("config", {}))
                         if record.get(k) != old.get("config", {}).get(k) and k != "skip_bad_frames")
        raise file_error(out / MANIFEST, f"was written with another configuration (changed: {', '.join(changed)})",
                         fix="use another --out, repeat the old options, or add --overwrite", cls=ShardError)
    shutil.rmtree(out / "shards", ignore_errors=True)
    return fresh


def _why_redo(task: Task, manifest: Dict[str, Any], by_path: Dict[str, Dict[str, Any]], out: Path) -> Optional[str]:
    """None when the manifest records ``task`` as finished and each of its shards is there with the size and
    sha256 the manifest records; else "<shard>: why it is rebuilt" ("" for a task not finished before)."""
    done = manifest["tasks"].get(task.task_id)
    if done is None:
        return ""
    for rel in done["shards"]:
        entry, path = by_path.get(rel), out / rel
        if entry is None:
            return f"{rel}: not listed among the shards of {MANIFEST}"
        if not path.is_file():
            return f"{rel}: missing"
        if path.stat().st_size != entry["bytes"]:
            return f"{rel}: {path.stat().st_size} bytes, {MANIFEST} records {entry['bytes']}"
        if sha256_file(path) != entry["sha256"]:
            return f"{rel}: its sha256 differs from the one {MANIFEST} records"
    return None


def _record(manifest: Dict[str, Any], task: Task, result: Dict[str, Any], out: Path) -> None:
    rels = []
    manifest["shards"] = [s for s in manifest["shards"] if s.get("task") != task.task_id]
    for shard in result["shards"]:
        rel = (task.shard_dir / shard["file"]).relative_to(out).as_posix()
        rels.append(rel)
        manifest["shards"].append({"path": rel, "split": task.split, "sequence": task.sequence,
                                   "camera": task.camera, "frames": shard["frames"], "sha256": shard["sha256"],
                                   "bytes": shard["bytes"], "task": task.task_id})
    manifest["tasks"][task.task_id] = {"shards": rels, "counts": result["counts"]}


def _start_output(config: PrepConfig, record: Dict[str, Any], chash: str, tasks: List[Task]):
    """Create ``config.out``, drop leftovers of killed runs and tasks of frames no longer in the tree, and write
    the manifest as incomplete; return (out, manifest, the tasks still to run, why finished ones are rebuilt)."""
    out = Path(config.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise file_error(out, f"cannot be created ({exc.strerror})", fix="choose a writable --out") from None
    manifest = _start_manifest(config, record, chash)
    _remove_temps(out)
    for split in {t.split for t in tasks}:
        (out / "shards" / split).mkdir(parents=True, exist_ok=True)
    task_ids = {t.task_id for t in tasks}
    manifest["tasks"] = {k: v for k, v in manifest["tasks"].items() if k in task_ids}
    manifest["shards"] = [s for s in manifest["shards"] if s.get("task") in task_ids]
    by_path = {s["path"]: s for s in manifest["shards"]}
    why = {t.task_id: _why_redo(t, manifest, by_path, out) for t in tasks}
    pending = [t for t in tasks if why[t.task_id] is not None]
    rebuilt = [why[t.task_id] for t in pending if why[t.task_id]]
    manifest["complete"] = False
    write_manifest(out, manifest)
    return out, manifest, pending, rebuilt


def prep(config: PrepConfig, progress: bool = True) -> PrepSummary:
    """Turn the KITTI tree of ``config`` into shards under ``config.out``; see the module docstring."""
    from savo.util.extras import import_extra
    from savo.prep.flow import load_backend

    start = time.perf_counter()
    # before anything is written: the dask backend's optional dependency
    distributed = import_extra("distributed", "dask", "--backend dask") if config.backend == "dask" else None
    config = replace(config, backend=resolve_backend(config.backend))
    # the flow backend is looked up (entry points) before the workers fork, so that they inherit it found
    backend = load_backend(config.flow, **config.flow_params)
    runner = TaskRunner(config)  # workers start now: their start-up overlaps the scan and the manifest below
    try:
        return _prep(config, runner, backend, distributed, progress, start)
    finally:
        runner.close()


def _prep(config: PrepConfig, runner: TaskRunner, backend, distributed, progress: bool, start: float) -> PrepSummary:
    from tqdm import tqdm

    from savo.prep.select import drive_name, select_streams

    try:
        selection = select_streams(config)
        record = {**config.record(backend.params), **selection.record}  # own footage: its camera and sources
        chash = config_hash(record)
        tasks = plan_tasks(config, selection)
        out, manifest, pending, rebuilt = _start_output(config, record, chash, tasks)
    finally:
        runner.ready()
    manifest["excluded"] = selection.excluded  # reason -> drives left out (written with the next manifest)
    task_ids = {t.task_id for t in tasks}
    reused = task_ids - {t.task_id for t in pending}
    opts = WorkerOptions(size=tuple(config.size), flow=config.flow, flow_params=dict(backend.params),
                         drop_static=config.split == "train", min_flow=config.min_flow, window=config.window,
                         skip_bad_frames=config.skip_bad_frames, config_hash=chash, savo_version=__version__,
                         single_thread=runner.separate_processes)
    by_id = {t.task_id: t for t in pending}
    processed = 0
    with tqdm(total=sum(len(t.frames) for t in pending), unit="frame", desc="prep",
              disable=not progress) as bar:
        try:
            for result in runner.run(pending, opts, distributed):
                _record(manifest, by_id[result["task_id"]], result, out)
                write_manifest(out, manifest)
                processed += result["counts"]["frames"]
                bar.update(result["counts"]["frames"])
        except BaseException:  # failed or interrupted: finished shards stay, half-written ones go
            _remove_temps(out)
            raise

    counts = {k: sum(manifest["tasks"][i]["counts"][k] for i in task_ids) for k in COUNT_KEYS}
    manifest["shards"].sort(key=lambda s: s["path"])
    manifest["complete"] = True
    manifest["summary"] = counts
    write_manifest(out, manifest)
    drives: Dict[str, int] = {}
    for split in {sp for _, sp in selection.streams}:
        drives[split] = len({drive_name(s) for s, sp in selection.streams if sp == split})
    return PrepSummary(out=out, drives=drives, streams=len(selection.streams), counts=counts,
                       shards=len(manifest["shards"]),
                       shards_reused=sum(len(manifest["tasks"][i]["shards"]) for i in reused),
                       bytes_on_disk=sum(s["bytes"] for s in manifest["shards"]),
                       seconds=time.perf_counter() - start, frames_processed=processed,
                       excluded=selection.excluded, rebuilt=rebuilt)
