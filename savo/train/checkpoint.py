"""Checkpoint files: the schema, atomic writing, version checks, RNG states, and rebuilding a system.

A checkpoint is a dict saved with ``torch.save`` and read back with
``torch.load(..., weights_only=True)``, so it holds only tensors, numbers,
strings, lists and dicts. Its keys are the constants of :class:`Keys`
(docs/conventions.md "Checkpoints")::

    {"format": "savo-checkpoint", "version": 2,
     "config": JSON string of the run description (config.json, savo.train.builders),
     "preset": name, "size": [W, H], "step": int (generator steps done),
     "models": system.state_dict(),
     "optimizers": {"generator": ..., "critic": ...}, "schedulers": {"generator": ..., "critic": ...},
     "scaler": GradScaler state,
     "rng": {"python": list, "numpy": list, "torch": uint8 tensor, "cuda": [uint8 tensors]},
     "loop": {"sums", "count", "best", "skipped"},   # the trainer's bookkeeping (savo.train.trainer.LoopState)
     "ema": the weights' moving average, a state_dict like "models"}   # runs with TrainConfig.ema > 0 only

``critic`` entries exist for GAN presets only, ``cuda`` where CUDA was used.
The trainer fills and reads these (``Trainer.state_dict`` / ``load_state_dict``);
:func:`load_system` needs only ``config`` and ``models`` (and takes ``ema`` instead of ``models``
where it exists: savo.train.ema). A file of another
``format`` or ``version`` is refused with a CheckpointError. Files are written
to a temporary name in the same folder, synced to disk and renamed
(:func:`savo.util.atomic.durable_replace`), so a checkpoint under its final name is
always whole and the previous one stays until the new one is on disk.
"""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any, Dict, Tuple

import numpy as np
import torch

from savo.util.atomic import atomic_path
from savo.errors import CheckpointError, ConfigError, file_error
from savo.train.builders import build_system

FORMAT = "savo-checkpoint"
VERSION = 2  # 2: the networks take centred inputs (x − 0.5) / 0.5 unless model_config says otherwise


class Keys:
    """The keys of a checkpoint dict (module docstring)."""

    FORMAT = "format"
    VERSION = "version"
    CONFIG = "config"
    PRESET = "preset"
    SIZE = "size"
    STEP = "step"
    MODELS = "models"
    OPTIMIZERS = "optimizers"
    SCHEDULERS = "schedulers"
    SCALER = "scaler"
    RNG = "rng"
    LOOP = "loop"
    EMA = "ema"
    # inside OPTIMIZERS and SCHEDULERS
    GENERATOR = "generator"
    CRITIC = "critic"


def save_checkpoint(path: Path, payload: Dict[str, Any]) -> Path:
    """Write ``payload`` (plus format and version) to ``path`` atomically; return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {Keys.FORMAT: FORMAT, Keys.VERSION: VERSION, **payload}
    with atomic_path(path, durable=True) as tmp:
        torch.save(data, tmp)
    return path


def load_checkpoint(path: Path, map_location: Any = "cpu") -> Dict[str, Any]:
    """Read a savo checkpoint (weights_only); CheckpointError if it is not one of this version."""
    path = Path(path)
    if not path.is_file():
        raise file_error(path, "does not exist", fix="give the path of a .pt file under <run>/checkpoints/",
                         cls=CheckpointError)
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types for a foreign or truncated file
        raise file_error(path, f"is not a readable savo checkpoint ({type(exc).__name__})",
                         fix="give a checkpoint written by `savo train`", cls=CheckpointError) from exc
    if not isinstance(data, dict) or data.get(Keys.FORMAT) != FORMAT:
        raise file_error(path, "is not a savo checkpoint", fix="give a checkpoint written by `savo train`",
                         cls=CheckpointError)
    if data.get(Keys.VERSION) != VERSION:
        raise file_error(path, f"is a savo checkpoint of version {data.get(Keys.VERSION)!r}, "
                         f"this savo reads version {VERSION}",
                         fix="use the savo version that wrote it or retrain", cls=CheckpointError)
    return data


def checkpoint_description(data: Dict[str, Any]) -> Dict[str, Any]:
    """The run description (config.json content) stored in a loaded checkpoint."""
    return json.loads(data[Keys.CONFIG])


def checkpoint_step(path: Path) -> int:
    """The number of generator steps a checkpoint file holds."""
    return int(load_checkpoint(path)[Keys.STEP])


# ---------------------------------------------------------------------- RNG states
def rng_state() -> Dict[str, Any]:
    """The python, numpy, torch (and CUDA) RNG states as weights_only-loadable values."""
    version, internal, gauss = random.getstate()
    np_state = np.random.get_state()
    state: Dict[str, Any] = {
        "python": [version, list(internal), gauss],
        "numpy": [np_state[0], np_state[1].tolist(), int(np_state[2]), int(np_state[3]), float(np_state[4])],
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: Dict[str, Any]) -> None:
    """Restore the states saved by :func:`rng_state`."""
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
    torch.set_rng_state(state["torch"].cpu())
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in state["cuda"]])


# ---------------------------------------------------------------------- rebuilding a system
def _first_line(text: str, limit: int = 200) -> str:
    line = text.strip().splitlines()[0] if text.strip() else ""
    return line if len(line) <= limit else line[:limit - 3] + "..."


def load_system(checkpoint_path: Path, device: Any = "cpu") -> Tuple[torch.nn.Module, Dict[str, Any]]:
    """Rebuild the trained system of a checkpoint, in eval mode on ``device``.

    Returns (system, description) where description is the run's config.json content:
    {"config": TrainConfig fields, "preset": ..., "model_config": ..., "loss_weights": ..., "prep": ...}.
    """
    data = load_checkpoint(checkpoint_path, map_location="cpu")
    description = checkpoint_description(data)
    made_by = f"savo {description.get('savo_version', 'of unknown version')}"
    try:
        system = build_system(description)
    except ConfigError as exc:
        raise file_error(checkpoint_path, f"was written by {made_by} with networks this savo cannot build ({exc})",
                         fix=f"load it with {made_by}, or retrain", cls=CheckpointError) from exc
    try:
        system.load_state_dict(data.get(Keys.EMA, data[Keys.MODELS]))
    except (RuntimeError, KeyError) as exc:
        raise file_error(checkpoint_path, f"was written by {made_by} and does not fit the networks of its own "
                         f"configuration ({_first_line(str(exc))})", fix=f"load it with {made_by}, or retrain",
                         cls=CheckpointError) from exc
    system.to(torch.device(device)).eval()
    return system, description
