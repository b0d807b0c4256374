"""Scanning and selection: which streams (one camera of a drive) go to which split.

Own footage (layouts ``frames`` and ``video``, savo.prep.sources): each sequence
is a drive of one stream; on a train split with a single sequence, its last
``val_fraction`` of frames is the validation part.

Conventions: a *drive* is a raw drive (``2011_09_26_drive_0001``) or an
odometry sequence (``09``); a *stream* is one camera of it. Raw drives give
``image_02`` and ``image_03`` as two monocular streams; an odometry sequence
gives the first of ``image_2``, ``image_0`` that exists. The validation share
is drawn over drives, so both cameras of a drive land on the same side. A
train split leaves out the test drives (:mod:`savo.prep.heldout`) unless
``include_test_drives``.
"""

from __future__ import annotations

import fnmatch
import random
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Tuple

from savo.errors import ConfigError, file_error
from savo.prep.config import TEST_DRIVES_RAW, TEST_SEQUENCES_ODOMETRY, PrepConfig
from savo.prep.heldout import EIGEN_REASON, eigen_test_scenes

RAW_CAMERAS = ("image_02", "image_03")
ODOMETRY_CAMERAS = ("image_2", "image_0")


def drive_name(stream) -> str:
    """Name of the drive a stream belongs to (raw: ``<date>_drive_NNNN``; odometry, own footage: the sequence)."""
    if stream.layout == "raw":
        return stream.drive or stream.sequence.removesuffix("_sync")
    return stream.sequence


@dataclass
class Selection:
    """The streams to prepare, each with its split, and what was left out and why."""

    streams: List[Tuple[object, str]]                       # (kitti.Stream or sources.OwnStream, split)
    excluded: Dict[str, List[str]] = field(default_factory=dict)   # reason -> drive names
    record: Dict[str, object] = field(default_factory=dict)  # own footage: camera and sources, for the manifest


def _default_cameras(streams: list, layout: str) -> list:
    if layout == "raw":
        return [s for s in streams if s.camera in RAW_CAMERAS]
    chosen = {}
    for s in streams:
        have = chosen.get(s.sequence)
        rank = ODOMETRY_CAMERAS.index(s.camera) if s.camera in ODOMETRY_CAMERAS else None
        if rank is not None and (have is None or rank < ODOMETRY_CAMERAS.index(have.camera)):
            chosen[s.sequence] = s
    return [s for s in streams if chosen.get(s.sequence) is s]


def select_streams(config: PrepConfig) -> Selection:
    """Discover the streams under ``config.data_root`` and apply every selection rule."""
    from savo import kitti
    from savo.prep.sources import OWN_LAYOUTS, check_length, find_own_streams, own_record, split_in_time

    root = Path(config.data_root)
    own = config.layout in OWN_LAYOUTS
    if not own and not root.is_dir():
        raise file_error(root, "is not a folder", fix="point --data-root at a KITTI raw or odometry tree")
    found = find_own_streams(config) if own else list(kitti.discover(root, config.layout))
    if own:
        streams = found
    elif config.camera:
        streams = [s for s in found if s.camera == config.camera]
        if not streams:
            cams = sorted({s.camera for s in found})
            raise ConfigError(f"--camera {config.camera} is not under {root}; the cameras found are {', '.join(cams)}.")
    else:
        streams = _default_cameras(found, config.layout)
        if not streams:
            wanted = RAW_CAMERAS if config.layout == "raw" else ODOMETRY_CAMERAS
            raise file_error(root, f"has none of the cameras {', '.join(wanted)}", fix="choose one with --camera")

    names = sorted({drive_name(s) for s in streams})
    excluded: Dict[str, List[str]] = {}
    keep = set(names)
    if config.seqs is not None:
        seq_names = {s.sequence: drive_name(s) for s in streams}
        unknown = [q for q in config.seqs if q not in seq_names and q not in keep]
        if unknown:
            raise ConfigError(f"--seqs names {', '.join(unknown)}, which are not under {root}; "
                              f"the ones found are {', '.join(sorted(seq_names))}.")
        wanted = {seq_names.get(q, q) for q in config.seqs}
        excluded["not in --seqs"] = sorted(keep - wanted)
        keep &= wanted
    if config.drive_patterns:
        match = {n for n in keep if any(fnmatch.fnmatch(n, p) or fnmatch.fnmatch(n + "_sync", p)
                                        for p in config.drive_patterns)}
        excluded["not matching --drives"] = sorted(keep - match)
        keep = match
    if config.exclude_scenes:
        hit = keep & set(config.exclude_scenes)
        excluded["in --exclude-scenes"] = sorted(hit)
        keep -= hit
    if config.split == "train" and not config.include_test_drives and not own:
        tests = set(TEST_DRIVES_RAW if config.layout == "raw" else TEST_SEQUENCES_ODOMETRY)
        excluded["test drive (odometry 09/10)"] = sorted(keep & tests)
        keep -= tests
        if config.layout == "raw":
            eigen = set(eigen_test_scenes())
            excluded[EIGEN_REASON] = sorted(keep & eigen)
            keep -= eigen
    if not keep:
        raise ConfigError(f"no drive under {root} is left after selection ({_why(excluded)}); "
                          "widen --seqs/--drives or --exclude-scenes, or keep the test drives with "
                          "--include-test-drives.")

    split_of = assign_splits(sorted(keep), config)
    chosen = [(s, split_of[drive_name(s)]) for s in streams if drive_name(s) in keep]
    record = own_record([s for s, _ in chosen]) if own else {}
    if own and config.split == "train":
        for stream, _ in chosen:
            check_length(stream, config.window)
        if len(chosen) == 1:  # one sequence: its end is the validation part
            chosen = split_in_time(chosen[0][0], config.val_fraction, config.window)
    return Selection(chosen, {k: v for k, v in excluded.items() if v}, record)


def assign_splits(drives: List[str], config: PrepConfig) -> Dict[str, str]:
    """Map each drive to ``train``/``val`` (seeded draw of ``val_fraction`` of drives) or ``test``.

    The number of validation drives is ``round(val_fraction * n)``, at least
    one when the fraction is positive and there are two drives or more, and
    never all of them.
    """
    if config.split == "test":
        return {d: "test" for d in drives}
    n_val = round(config.val_fraction * len(drives))
    if config.val_fraction > 0 and len(drives) >= 2:
        n_val = min(max(n_val, 1), len(drives) - 1)
    val = set(random.Random(config.seed).sample(sorted(drives), n_val))
    return {d: ("val" if d in val else "train") for d in drives}


def _why(excluded: Dict[str, List[str]]) -> str:
    parts = [f"{reason}: {len(names)}" for reason, names in excluded.items() if names]
    return "; ".join(parts) if parts else "nothing found"
