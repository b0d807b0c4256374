"""savo prep: KITTI raw/odometry (or savo synth output) → HDF5 shards of frames, flow and intrinsics.

Modules: ``config`` (PrepConfig, option parsing), ``select`` (scan, selection,
splits), ``frames`` (resize, K scaling), ``flow`` (backends through the
``savo.flow`` entry points), ``shards`` (shard writer, manifest),
``worker`` (one task → shards), ``pipeline`` (planning, joblib, resume),
``verifier`` (--verify). Heavy modules (cv2, h5py, joblib) are imported on use only.
"""

from __future__ import annotations

from typing import Any

__all__ = ["run_prep_command", "PrepConfig", "prep", "verify", "PrepSummary", "VerifyReport"]

_LAZY = {"PrepConfig": "savo.prep.config", "prep": "savo.prep.pipeline", "PrepSummary": "savo.prep.pipeline",
         "verify": "savo.prep.verifier", "VerifyReport": "savo.prep.verifier"}


def run_prep_command(**cli_options: Any) -> str:
    """Run `savo prep` with the CLI's options and return the text to print."""
    from savo.prep.command import run_prep_command as run

    return run(**cli_options)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'savo.prep' has no attribute {name!r}")
