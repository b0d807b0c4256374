"""Checkpoints of a training run, and rebuilding a system from one.

A checkpoint is a dict saved with ``torch.save`` and read back with
``torch.load(..., weights_only=True)``, so it holds only tensors, numbers,
strings, lists and dicts::

    {"format": "savo-checkpoint", "version": 2,
     "config": JSON string of the run's config.json,
     "preset": name, "size": [W, H], "step": int,
     "models": system.state_dict(),
     "optimizers": {"generator": ..., "critic": ...}, "schedulers": {...}, "scaler": ...,
     "rng": {"python": list, "numpy": list, "torch": uint8 tensor, "cuda": [uint8 tensors]},
     "loop": {...}}          # trainer bookkeeping (best validation loss, log accumulators, ...)

Files are written to a temporary name in the same folder and renamed, so a
checkpoint under its final name is always whole.
"""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any, Dict, Tuple

import numpy as np
import torch

from savo.atomic import atomic_path
from savo.errors import CheckpointError, file_error

FORMAT = "savo-checkpoint"
VERSION = 2  # 2: the networks take centred inputs (x − 0.5) / 0.5 unless model_config says otherwise


def save_checkpoint(path: Path, payload: Dict[str, Any]) -> Path:
    """Write ``payload`` (plus format and version) to ``path`` atomically; return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"format": FORMAT, "version": VERSION, **payload}
    with atomic_path(path) as tmp:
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
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise file_error(path, "is not a savo checkpoint", fix="give a checkpoint written by `savo train`",
                         cls=CheckpointError)
    if data.get("version") != VERSION:
        raise file_error(path, f"is a savo checkpoint of version {data.get('version')!r}, "
                         f"this savo reads version {VERSION}",
                         fix="use the savo version that wrote it or retrain", cls=CheckpointError)
    return data


def checkpoint_config(data: Dict[str, Any]) -> Dict[str, Any]:
    """The run's config.json content stored in a loaded checkpoint."""
    return json.loads(data["config"])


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
def load_system(checkpoint_path: Path, device: Any = "cpu") -> Tuple[torch.nn.Module, Dict[str, Any]]:
    """Rebuild the trained system of a checkpoint, in eval mode on ``device``.

    Returns (system, config) where config is the run's config.json content:
    {"config": TrainConfig fields, "preset": ..., "model_config": ..., "loss_weights": ...}.
    """
    from savo.train.trainer import build_system

    data = load_checkpoint(checkpoint_path, map_location="cpu")
    config = checkpoint_config(data)
    system = build_system(config)
    try:
        system.load_state_dict(data["models"])
    except (RuntimeError, KeyError) as exc:
        raise file_error(checkpoint_path, f"does not fit the networks of its own configuration ({exc})",
                         fix="use the savo version that wrote it", cls=CheckpointError) from exc
    system.to(torch.device(device)).eval()
    return system, config
