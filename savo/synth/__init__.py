"""Procedural street world, ray-cast renderer and writers in the KITTI layouts (``savo synth``).

Public: :func:`synthesize` (the command), :func:`render_drive` (arrays for tests and
benchmarks), :func:`gt_flow` (exact optical flow from depth and poses).
"""

from savo.synth.drive import render_drive
from savo.synth.flow import gt_flow
from savo.synth.write import SynthSummary, synthesize

__all__ = ["SynthSummary", "gt_flow", "render_drive", "synthesize"]
