"""An exponential moving average of a system's weights (``TrainConfig.ema``).

After generator step t the average moves toward the current weights:
``avg ← d_t · avg + (1 − d_t) · w`` with ``d_t = min(decay, (1 + t) / (10 + t))``,
so the first steps are not dominated by the initial weights (the ramp of
TensorFlow's ExponentialMovingAverage with ``num_updates``). Every floating-point
tensor of the system's ``state_dict`` is averaged (the discriminator's too,
which costs little and is never evaluated); integer buffers are copied.
Checkpoints hold the average beside the raw weights (``Keys.EMA``);
validation, ``best.pt``'s choice, the pictures and every loaded system
(``load_system``: ``savo eval``, ``savo predict``) use the average, while
training and resume continue from the raw weights.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Dict, Iterator

import torch
import torch.nn as nn


class WeightAverage:
    """The averaged ``state_dict`` of ``module``; :meth:`update` after each optimiser step."""

    def __init__(self, module: nn.Module, decay: float) -> None:
        if not 0 < decay < 1:
            raise ValueError(f"decay must be in (0, 1), got {decay}")
        self.decay = decay
        self.module = module
        self.average: Dict[str, torch.Tensor] = {k: v.detach().clone() for k, v in module.state_dict().items()}

    def rate(self, step: int) -> float:
        """The decay used after generator step ``step`` (1-based)."""
        return min(self.decay, (1.0 + step) / (10.0 + step))

    @torch.no_grad()
    def update(self, step: int) -> None:
        d = self.rate(step)
        for k, v in self.module.state_dict().items():
            avg = self.average[k]
            if avg.is_floating_point():
                avg.mul_(d).add_(v.detach(), alpha=1.0 - d)
            else:
                avg.copy_(v)

    def state_dict(self) -> Dict[str, torch.Tensor]:
        return self.average

    def load_state_dict(self, average: Dict[str, torch.Tensor]) -> None:
        for k, v in average.items():
            self.average[k].copy_(v)

    @contextmanager
    def applied(self) -> Iterator[None]:
        """Within the block the module holds the averaged weights; its own come back afterwards."""
        raw = {k: v.detach().clone() for k, v in self.module.state_dict().items()}
        self.module.load_state_dict(self.average)
        try:
            yield
        finally:
            self.module.load_state_dict(raw)
