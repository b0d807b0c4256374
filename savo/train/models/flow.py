"""Flow encoder and the sequence model (LSTM) of the sequential adversarial model (Li et al. 2019)."""

from __future__ import annotations

from typing import Optional, Tuple

import torch
import torch.nn as nn

from .common import conv, init_weights, scaled

FLOW_CHANNELS = (16, 32, 64, 128, 128, 128)
FLOW_KERNELS = (7, 5, 3, 3, 3, 3)

LSTMState = Tuple[torch.Tensor, torch.Tensor]


class FlowEncoder(nn.Module):
    """Encode one optical-flow field B×2×H×W (pixels) into a code B×D.

    Six down-sampling blocks (two convs each, the first with stride 2, a
    normalisation and ReLU after each conv), channels 16, 32, 64, 128, 128, 128
    (× width), kernels 7, 5, 3, 3, 3, 3, then global average pooling:
    D = 128 · width. ``norm`` (docs/model.md "The flow encoder's normalisation"):
    ``none`` (savo's default) no layer, ``batch`` the paper's BatchNorm, ``group``
    GroupNorm.
    """

    def __init__(self, width_mult: float = 1.0, norm: str = "none") -> None:
        super().__init__()
        blocks, c_in = [], 2
        for c, k in zip(FLOW_CHANNELS, FLOW_KERNELS):
            c = scaled(c, width_mult)
            blocks += [conv(c_in, c, k, 2, norm=norm), conv(c, c, k, 1, norm=norm)]
            c_in = c
        self.blocks = nn.Sequential(*blocks)
        self.code_dim = c_in
        init_weights(self)

    def forward(self, flow: torch.Tensor) -> torch.Tensor:
        return self.blocks(flow).mean(dim=(2, 3))


class SequenceModel(nn.Module):
    """One-layer LSTM over the flow codes of a sequence; its hidden state is the depth network's context.

    ``forward(codes B×T×D, state)`` returns ``(context B×T×hidden, state)``; feeding
    a sequence in several calls while passing the returned state gives the
    same outputs as one call over the whole sequence (streaming inference).
    """

    def __init__(self, code_dim: int, hidden: int = 128) -> None:
        super().__init__()
        self.lstm = nn.LSTM(code_dim, hidden, num_layers=1, batch_first=True)
        self.hidden = hidden
        init_weights(self)

    def forward(self, codes: torch.Tensor, state: Optional[LSTMState] = None) -> Tuple[torch.Tensor, LSTMState]:
        out, state = self.lstm(codes, state)
        return out, state
