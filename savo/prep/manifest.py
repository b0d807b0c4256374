"""The manifest of a shard set, ``<folder>/manifest.json``: the one reader and writer.

``savo prep`` writes it (rewritten atomically after every finished task);
``savo train`` reads it to find the shards of a split; checkpoints copy its
prep record so that inference prepares frames as the shards were made. Its
fields (docs/conventions.md "Shard format")::

    {"format": FORMAT_VERSION, "savo_version", "config": {prep configuration}, "config_hash",
     "complete": bool, "tasks": {...}, "shards": [{"path", "split", "sequence", "camera", "frames",
     "sha256", "bytes", "task"}], "excluded": {reason: [drives left out]}, "summary": {...}}

:data:`FORMAT_VERSION` is the shard format version: the manifest's ``format``
and every shard's ``format`` attribute carry it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict

from savo.errors import ShardError, file_error

FORMAT_VERSION = 2
MANIFEST = "manifest.json"


def read_manifest(folder: "Path | str") -> Dict[str, Any]:
    """The manifest of the shard set in ``folder``; ShardError when it is missing, unreadable or of another version."""
    folder = Path(folder)
    path = folder / MANIFEST
    if not path.is_file():
        raise file_error(folder, f"is not a savo shard set (no {MANIFEST})",
                         fix="give the --out folder of `savo prep`, or run savo prep first", cls=ShardError)
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise file_error(path, f"is not readable JSON ({exc})", fix="re-run `savo prep` with --overwrite",
                         cls=ShardError) from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("shards"), list):
        raise file_error(path, "is not a savo shard manifest (no 'shards' list)",
                         fix="give the --out folder of `savo prep`", cls=ShardError)
    version = manifest.get("format")
    if version != FORMAT_VERSION:
        raise file_error(path, f"has shard format version {version!r}, this savo reads {FORMAT_VERSION}",
                         fix="re-run `savo prep` with this version of savo (--overwrite)", cls=ShardError)
    return manifest


def write_manifest(folder: "Path | str", manifest: Dict[str, Any]) -> None:
    """Write ``<folder>/manifest.json`` atomically and durably (prep's temporary name in the same folder, synced,
    then renamed: :func:`savo.util.atomic.durable_replace`)."""
    from savo.util.atomic import durable_replace
    from savo.prep.shards import disk_full_error, is_disk_full, temp_path

    path = Path(folder) / MANIFEST
    tmp = temp_path(path)
    try:
        tmp.write_text(json.dumps(manifest, indent=1, sort_keys=False) + "\n")
        durable_replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if is_disk_full(exc):
            raise disk_full_error(path) from None
        raise


def prep_record(manifest: Dict[str, Any]) -> Dict[str, Any]:
    """How the shards were made: ``{"size": [W, H], "flow": backend name, "flow_params": {...}}``.

    Missing fields are None (``flow_params``: {}). Checkpoints keep this record, so
    inference prepares frames the same way without the shard set.
    """
    prep = manifest.get("config") or {}
    return {"size": prep.get("size"), "flow": prep.get("flow"), "flow_params": prep.get("flow_params") or {}}
