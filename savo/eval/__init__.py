"""Evaluation: pose and depth metrics, a classical VO baseline, and the `savo eval` command.

Submodules: :mod:`savo.eval.pose` (numpy trajectory metrics), :mod:`savo.eval.depth`
(Eigen depth protocol), :mod:`savo.eval.orb` (ORB monocular VO), :mod:`savo.eval.run`
(scoring and reports), :mod:`savo.eval.overlap` (no scoring of drives a run trained on),
:mod:`savo.eval.command` (the command and its defaults). Heavy modules are imported only
when a command runs.
"""

from __future__ import annotations


def run_eval_command(**options) -> str:
    """Run ``savo eval`` with the command line's options; returns the printed summary."""
    from savo.eval.command import run_eval_command as command

    return command(**options)


__all__ = ["run_eval_command"]
