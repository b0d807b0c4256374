"""The ablation presets of `savo train --ablation NAME` (the table: docs/train.md "Ablation presets")."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional

from savo.errors import ConfigError


@dataclass(frozen=True)
class Preset:
    """Which parts of the sequential adversarial model a run uses.

    ``flow_code``: a flow encoder conditions DispNet; ``lstm``: the codes pass
    through the LSTM first (otherwise DispNet sees each frame's own code);
    ``gan``: None, "wgan" or "patchgan"; ``trajectory``: the trajectory-consistency
    loss is on. ``sfmlearner`` (no flow) is SfMLearner itself: single-image
    DispNet and the snippet PoseExpNet.
    """

    name: str
    flow_code: bool
    lstm: bool
    gan: Optional[str]
    trajectory: bool

    @property
    def sequential(self) -> bool:
        """True for the sequential model (flow-conditioned DispNet, pairwise PoseNet)."""
        return self.flow_code


PRESETS: Dict[str, Preset] = {p.name: p for p in (
    Preset("sfmlearner", flow_code=False, lstm=False, gan=None, trajectory=False),
    Preset("flow-lstm", flow_code=True, lstm=True, gan=None, trajectory=False),
    Preset("flow-lstm-wgan", flow_code=True, lstm=True, gan="wgan", trajectory=False),
    Preset("flow-lstm-patchgan", flow_code=True, lstm=True, gan="patchgan", trajectory=False),
    Preset("flow-wgan", flow_code=True, lstm=False, gan="wgan", trajectory=False),
    Preset("flow-lstm-wgan-tc", flow_code=True, lstm=True, gan="wgan", trajectory=True),
    Preset("full", flow_code=True, lstm=True, gan="patchgan", trajectory=True),
)}


def get_preset(name: "str | Preset") -> Preset:
    """The preset called ``name`` (a Preset passes through); ConfigError listing the names otherwise."""
    if isinstance(name, Preset):
        return name
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown ablation preset {name!r}; choose one of: {', '.join(PRESETS)}.") from None
