"""How much the sequential model's motion context moves its depth (docs/model.md, "The motion context").

:func:`context_effect` runs DispNet over frames with their own context and again with another frame's,
and returns the mean relative change of the finest disparity, ``mean(|d' − d| / d)``, for the global
code and (with ``model.disp_flow=pixels``) for the flow channels; the same of the disparities divided by
their per-image median (``*_shape``) tells a change of depth's shape from one of its scale, which median
scaling, as the depth protocols score, does not see. Shapes: ``rgb`` N×3×H×W, ``flows``
N×2×H×W, flow n being the flow into frame n from the frame before it.
"""

from __future__ import annotations

from typing import Dict

import torch

from savo.errors import ConfigError


@torch.no_grad()
def context_effect(system, rgb: torch.Tensor, flows: torch.Tensor, shift: int = 20) -> Dict[str, float]:
    """Disparity changes of ``system`` (a sequential preset, eval mode) when each frame gets the context of
    the frame ``shift`` places on (cyclically): ``code`` (the global context alone), ``flow`` (DispNet's
    flow channels alone; 0 without them) and ``both``, each also as ``<name>_shape`` (disparities divided by
    their per-image median first); plus ``code_size``, the mean |context|.

    Each frame's context is the LSTM state after the codes of the frames before it and its own, as a
    stream from the first of ``rgb`` gives it."""
    if getattr(system, "flow_encoder", None) is None:
        raise ConfigError(f"preset {system.preset.name!r} has no motion context (no flow encoder); the context "
                          "effect needs a sequential preset such as flow-lstm.")
    if not 0 < shift < len(rgb):
        raise ConfigError(f"shift {shift} must be between 1 and the number of frames less one ({len(rgb) - 1}).")
    codes = system.flow_encoder(flows)
    ctx = system.sequence(codes[None])[0][0] if system.sequence is not None else codes
    own = system.depth_input(rgb, flows)
    other = system.depth_input(rgb, flows.roll(shift, 0))
    base = system.disp_net(own, ctx)[0]

    def shape(disp: torch.Tensor) -> torch.Tensor:
        return disp / disp.flatten(1).median(dim=1).values[:, None, None, None]

    def change(inputs: torch.Tensor, context: torch.Tensor) -> Dict[str, float]:
        disp = system.disp_net(inputs, context)[0]
        return {"": float(((disp - base).abs() / base).mean()),
                "_shape": float(((shape(disp) - shape(base)).abs() / shape(base)).mean())}

    moved = ctx.roll(shift, 0)
    zero = {"": 0.0, "_shape": 0.0}
    found = {"code": change(own, moved), "flow": change(other, ctx) if system.flow_channels else zero,
             "both": change(other, moved)}
    out = {name + kind: value for name, parts in found.items() for kind, value in parts.items()}
    out["code_size"] = float(ctx.abs().mean())
    return out
