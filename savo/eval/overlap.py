"""Scoring only drives a checkpoint has not learned from: the drives of its run's shard set against the scored ones.

The run description of a checkpoint (``config.json`` of its run folder, else the one
stored in the checkpoint) names its shard set (``config.data``, as typed when training:
looked up from the working directory, then beside the run's ``runs/`` folder); that
shard set's ``manifest.json`` lists the drives of its train and validation splits.
Drives are compared by name (:func:`savo.prep.heldout.drive_key`: odometry sequences
00-10 as the raw drives they were cut from). A scored drive among them is refused
(:class:`TrainOverlapError`) unless allowed; the results JSON records the check as
``train_overlap`` = ``{"manifest", "drives", "allowed"}`` (``manifest`` null and
``drives`` null when the shard set cannot be found, so nothing was checked).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Set, Tuple

from savo.errors import ConfigError, ShardError


class TrainOverlapError(ConfigError):
    """The frames to score belong to drives the checkpoint was trained (or validated) on."""


@dataclass(frozen=True)
class OverlapCheck:
    """The outcome of :func:`check_overlap`: the manifest read (None: not found), the scored drives the run
    learned from (None: unknown), and whether scoring them was allowed."""

    manifest: Optional[Path]
    drives: Optional[List[str]]
    allowed: bool

    def record(self) -> Dict[str, Any]:
        """The ``train_overlap`` entry of a results JSON."""
        return {"manifest": str(self.manifest) if self.manifest else None, "drives": self.drives,
                "allowed": self.allowed}

    def note(self) -> Optional[str]:
        """A sentence for the printed summary when there is something to say, else None."""
        if self.manifest is None:
            return ("note: the checkpoint's shard set was not found, so whether it was trained on these frames' "
                    "drives was not checked.")
        if self.drives:
            return (f"note: scored drives the checkpoint was trained or validated on ({', '.join(self.drives)}), "
                    "as --allow-train-overlap asked; the results JSON records them.")
        return None


def _description(checkpoint: Path) -> Tuple[Dict[str, Any], Optional[Path]]:
    """(run description, run folder or None) of a checkpoint."""
    from savo.util.defaults import run_of
    from savo.train.checkpoint import checkpoint_description, load_checkpoint

    folder = run_of(checkpoint)
    if folder is not None:
        try:
            return json.loads((folder / "config.json").read_text()), folder
        except (OSError, ValueError):
            pass
    return checkpoint_description(load_checkpoint(checkpoint)), folder


def _shown(name: str) -> str:
    return str(name).rstrip("/").split("/")[-1].removesuffix("_sync")


def trained_drives(checkpoint: "Path | str") -> Tuple[Optional[Path], Dict[str, Set[str]]]:
    """(the manifest of the checkpoint's shard set, {drive key: the names its train and validation shards give
    that drive}); (None, {}) when the shard set cannot be found."""
    from savo.prep.heldout import drive_key
    from savo.prep.manifest import MANIFEST, read_manifest

    description, folder = _description(Path(checkpoint))
    config = description.get("config") or {}
    data = config.get("data")
    if not data:
        return None, {}
    candidates = [Path(data)]
    if folder is not None and not Path(data).is_absolute():
        candidates.append(folder.parent.parent / data)  # trained in the folder that holds runs/
    for where in candidates:
        if (where / MANIFEST).is_file():
            try:
                manifest = read_manifest(where)
            except ShardError:
                continue
            splits = {config.get("train_split", "train"), config.get("val_split", "val")}
            drives: Dict[str, Set[str]] = {}
            for shard in manifest["shards"]:
                if shard.get("split") in splits:
                    drives.setdefault(drive_key(shard["sequence"]), set()).add(_shown(shard["sequence"]))
            return where / MANIFEST, drives
    return None, {}


def check_overlap(checkpoint: "Path | str", scored: Iterable[str], allow: bool, what: str) -> OverlapCheck:
    """Refuse (TrainOverlapError) to score drives ``scored`` (raw drive folders or odometry sequences) when the
    checkpoint's run learned from any of them, unless ``allow``; ``what`` names what is scored in the sentence."""
    from savo.prep.heldout import drive_key

    manifest, trained = trained_drives(checkpoint)
    if manifest is None:
        return OverlapCheck(None, None, allow)
    hit = []
    for key, shown in {drive_key(name): _shown(name) for name in scored}.items():
        if key in trained:  # named as scored, with the other names of that drive (raw, odometry) in brackets
            others = sorted(({key} | trained[key]) - {shown})
            hit.append(shown + (f" ({', '.join(others)})" if others else ""))
    hit.sort()
    if hit and not allow:
        raise TrainOverlapError(
            f"{checkpoint} was trained or validated on {', '.join(hit)}, which {what} scores ({manifest} lists "
            f"{'it' if len(hit) == 1 else 'them'}); score other drives, re-prep without them (savo prep leaves the "
            "test drives out unless --include-test-drives) and retrain, or pass --allow-train-overlap to score them "
            "anyway.")
    return OverlapCheck(manifest, hit, allow)
