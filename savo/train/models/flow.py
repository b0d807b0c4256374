"""Flow encoder and the sequence model (LSTM) of the sequential adversarial model (Li et al. 2019)."""

from __future__ import annotations

from typing import Optional, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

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
    GroupNorm. ``init`` (WEIGHT_INITS): ``xavier`` as the report, under which the twelve ReLU convs
    shrink codes of 2 px flows to about 0.001; ``he`` keeps them near the flow's scale.
    """

    def __init__(self, width_mult: float = 1.0, norm: str = "none", init: str = "xavier") -> None:
        super().__init__()
        blocks, c_in = [], 2
        for c, k in zip(FLOW_CHANNELS, FLOW_KERNELS):
            c = scaled(c, width_mult)
            blocks += [conv(c_in, c, k, 2, norm=norm), conv(c, c, k, 1, norm=norm)]
            c_in = c
        self.blocks = nn.Sequential(*blocks)
        self.code_dim = c_in
        init_weights(self, init)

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


#: Flow inputs of DispNet (``ModelConfig.disp_flow``): ``none``, or ``pixels``, the flow into each frame
#: on that frame's own grid, divided by its median magnitude (:func:`flow_pixels`).
DISP_FLOWS = ("none", "pixels")
#: Least median magnitude (px) a flow is divided by: a standing camera's flow is not blown up into noise.
MIN_MEDIAN_FLOW = 0.1


def backward_flow(flow: torch.Tensor, iterations: int = 3) -> torch.Tensor:
    """The flow from frame i+1 back to frame i, on frame i+1's grid, of a forward flow on frame i's grid.

    ``flow`` B×2×H×W (px, DESIGN's convention: pixel p of frame i moves to p + flow(p) in frame i+1).
    For a pixel q of frame i+1 it solves q = p + flow(p) for p by the fixed point
    ``u ← −flow(q + u)`` from ``u = −flow(q)`` (bilinear samples, border values outside) and returns
    ``u = p − q``. Exact for a constant flow; for a smooth one the error shrinks with each iteration
    (occluded pixels have no exact answer).
    """
    b, _, h, w = flow.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=flow.dtype, device=flow.device),
                            torch.arange(w, dtype=flow.dtype, device=flow.device), indexing="ij")
    scale = torch.tensor([2.0 / max(w - 1, 1), 2.0 / max(h - 1, 1)], dtype=flow.dtype, device=flow.device)
    base = torch.stack([xs, ys], -1)[None]  # 1×H×W×2 pixel coordinates (x, y)
    u = -flow
    for _ in range(iterations):
        grid = (base + u.permute(0, 2, 3, 1)) * scale - 1.0
        u = -F.grid_sample(flow, grid, mode="bilinear", padding_mode="border", align_corners=True)
    return u


def flow_pixels(flow: torch.Tensor) -> torch.Tensor:
    """DispNet's flow input of frames i+1 from their forward flows ``flow`` B×2×H×W (frame i → i+1, px).

    The backward flow on frame i+1's grid (:func:`backward_flow`, so each pixel's motion sits on that pixel)
    divided by the image's median flow magnitude (at least MIN_MEDIAN_FLOW px): scale-free, so it carries
    the parallax (near pixels move more than the median) but neither the speed nor the image size.
    """
    back = backward_flow(flow)
    magnitude = back.norm(dim=1).flatten(1)
    # torch's lower median (element (n-1)//2 in order) by a sort, which ONNX exports (its median does not)
    median = magnitude.sort(dim=1).values[:, (magnitude.shape[1] - 1) // 2].clamp_min(MIN_MEDIAN_FLOW)
    return back / median[:, None, None, None]
