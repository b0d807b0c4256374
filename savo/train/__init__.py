"""Training: shard dataset, networks, losses, ablation presets and the training loop.

Importing this package is cheap: torch and the networks load inside the
functions. ``run_train_command`` (:mod:`savo.train.command`) is what ``savo train`` calls.
"""

from __future__ import annotations

from typing import Any


def run_train_command(**options: Any) -> str:
    """Run ``savo train`` with the command line's options; see :func:`savo.train.command.run_train_command`."""
    from savo.train.command import run_train_command as command

    return command(**options)


__all__ = ["run_train_command"]
