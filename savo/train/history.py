"""``<run>/config_history.json``: every configuration a run folder was trained with, in order.

A JSON list; each entry is ``{"started": UTC time (ISO 8601, seconds), "step": the step training
started (or resumed) at, "changes": ["key: old -> new", ...] against the entry before, "config":
the run description (what config.json holds)}``. A run started or resumed with the
configuration of the last entry adds nothing. A run folder from before this file existed
starts it with its config.json as it stood (``started`` and ``step`` null).
"""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Dict, List, Optional

from savo.errors import ConfigError, file_error

HISTORY = "config_history.json"


def read_history(run_dir: Path) -> List[Dict[str, Any]]:
    """The entries of ``<run_dir>/config_history.json`` ([] when there is none)."""
    path = Path(run_dir) / HISTORY
    if not path.is_file():
        return []
    try:
        entries = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise file_error(path, f"is not readable JSON ({exc})",
                         fix="restore it, or delete it to start the history again from config.json",
                         cls=ConfigError) from None
    if not isinstance(entries, list):
        raise file_error(path, "does not hold a JSON list", fix="delete it to start the history again from config.json",
                         cls=ConfigError)
    return entries


def changes(old: Any, new: Any, prefix: str = "") -> List[str]:
    """The leaves in which two JSON values differ, as ``"config.lr: 0.0002 -> 0.0001"`` (nested keys dotted)."""
    if isinstance(old, dict) and isinstance(new, dict):
        found: List[str] = []
        for key in sorted(set(old) | set(new), key=str):
            found += changes(old.get(key), new.get(key), f"{prefix}{key}.")
        return found
    if old == new:
        return []
    return [f"{prefix.rstrip('.')}: {json.dumps(old)} -> {json.dumps(new)}"]


def record_configuration(run_dir: Path, description: Dict[str, Any], step: int) -> List[Dict[str, Any]]:
    """Append ``description`` to the run's history when it differs from the last entry, then write the history and
    config.json (both durable); return the entries."""
    from savo.util.atomic import atomic_write_text

    run_dir = Path(run_dir)
    entries = read_history(run_dir)
    saved = run_dir / "config.json"
    write = not entries
    if not entries and saved.is_file():  # a run folder written before the history was kept
        entries = [_entry(None, None, [], _read_json(saved))]
    last: Optional[Dict[str, Any]] = entries[-1]["config"] if entries else None
    # the description as JSON gives it back (tuples as lists), so that an unchanged one compares equal
    description = json.loads(json.dumps(description))
    if last != description:
        started = datetime.now(timezone.utc).isoformat(timespec="seconds")
        entries.append(_entry(started, int(step), changes(last, description) if last is not None else [], description))
        write = True
    if write:
        atomic_write_text(run_dir / HISTORY, json.dumps(entries, indent=1) + "\n", durable=True)
    atomic_write_text(saved, json.dumps(description, indent=2) + "\n", durable=True)
    return entries


def _entry(started: Optional[str], step: Optional[int], changed: List[str], config: Dict[str, Any]) -> Dict[str, Any]:
    return {"started": started, "step": step, "changes": changed, "config": config}


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise file_error(path, f"is not readable JSON ({exc})", fix="restore it or start the run over with --overwrite",
                         cls=ConfigError) from None
