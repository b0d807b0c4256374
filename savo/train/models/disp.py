"""SfMLearner's DispNet (7 down / 7 up with skips, 4 disparity scales), optionally conditioned on a code.

Conventions: input B×3×H×W in [0, 1] (B×(3+E)×H×W with ``extra_channels`` E, e.g. a flow field);
outputs a list of 4 disparities
(1/depth, unit-less up to scale), finest first: scale s has the size of the
encoder map at stride 2^s (scale 0 = the input size). Every disparity is
``10 · sigmoid(x) + 0.01``, so it lies in [0.01, 10.01]. Any input size
works: up-sampled maps are cropped to their skip connection (SfMLearner's
``crop_like``), since a stride-2 conv rounds up and a transposed conv doubles.
"""

from __future__ import annotations

from typing import List, Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

from .common import conv, crop_like, init_weights, normalise_input, scaled, upconv

DISP_CHANNELS = (32, 64, 128, 256, 512, 512, 512)
DISP_KERNELS = (7, 5, 3, 3, 3, 3, 3)
UP_CHANNELS = (512, 512, 256, 128, 64, 32, 16)
DISP_ALPHA, DISP_BETA = 10.0, 0.01
#: Where a code-conditioned DispNet takes its code: ``bottleneck`` (the report's: projected and added to the
#: deepest features) or ``film`` (a per-channel scale and shift of every decoder level).
CONTEXT_INJECTIONS = ("bottleneck", "film")


def down_blocks(c_in: int, width_mult: float, act: Optional[type] = None, norm: str = "none") -> nn.ModuleList:
    """DispNet's encoder: 7 blocks of two convs (the first with stride 2), each conv followed by the
    normalisation ``norm`` (one of FEATURE_NORMS; SfMLearner's DispNet has none) and ``act`` (ReLU)."""
    blocks, c_prev = [], c_in
    for c, k in zip(DISP_CHANNELS, DISP_KERNELS):
        c = scaled(c, width_mult)
        a1 = act() if act else None
        a2 = act() if act else None
        blocks.append(nn.Sequential(conv(c_prev, c, k, 2, norm=norm, act=a1), conv(c, c, k, 1, norm=norm, act=a2)))
        c_prev = c
    return nn.ModuleList(blocks)


class DispNet(nn.Module):
    """Depth (disparity) network, optionally conditioned on a code B×D (``code_dim``).

    ``forward(image, code=None) -> [disp0, disp1, disp2, disp3]``, each B×1×h×w. ``norm`` (one of
    FEATURE_NORMS) follows every conv and transposed conv but the disparity heads: ``none`` as in
    SfMLearner's released code, ``batch`` as its paper describes. ``inject`` (CONTEXT_INJECTIONS):
    ``bottleneck`` adds ``Linear(code)`` to the deepest features; ``film`` multiplies every decoder
    level's features by ``1 + γ`` and adds ``β``, ``(γ, β) = Linear(code)`` per level, so the code
    reaches the levels the disparity heads read (docs/model.md, "The motion context"). ``extra_channels``
    are input channels after the image (the flow field of ``ModelConfig.disp_flow``); they pass through
    no input normalisation.
    """

    def __init__(self, width_mult: float = 1.0, code_dim: Optional[int] = None, input_norm: str = "none",
                 norm: str = "none", inject: str = "bottleneck", extra_channels: int = 0) -> None:
        super().__init__()
        if inject not in CONTEXT_INJECTIONS:
            raise ValueError(f"inject must be one of {', '.join(CONTEXT_INJECTIONS)}, got {inject!r}")
        self.input_norm = input_norm
        self.inject = inject
        self.extra_channels = extra_channels
        enc = [scaled(c, width_mult) for c in DISP_CHANNELS]
        up = [scaled(c, width_mult) for c in UP_CHANNELS]
        self.encoder = down_blocks(3 + extra_channels, width_mult, norm=norm)
        self.code_proj = nn.Linear(code_dim, enc[6]) if code_dim and inject == "bottleneck" else None
        self.film = (nn.ModuleList([nn.Linear(code_dim, 2 * c) for c in up]) if code_dim and inject == "film"
                     else None)
        self.code_dim = code_dim
        self.upconvs = nn.ModuleList()
        self.iconvs = nn.ModuleList()
        c_prev = enc[6]
        for i in range(7):  # i = 0 → upconv7 ... i = 6 → upconv1
            self.upconvs.append(upconv(c_prev, up[i], norm=norm))
            skip = enc[5 - i] if i < 6 else 0          # upconv7 meets conv6, ..., upconv1 meets the input
            extra_disp = 1 if i >= 4 else 0             # iconv3, iconv2, iconv1 also take the coarser disparity
            self.iconvs.append(conv(up[i] + skip + extra_disp, up[i], 3, norm=norm))
            c_prev = up[i]
        # disparity heads after iconv4, iconv3, iconv2, iconv1 (i = 3..6)
        self.heads = nn.ModuleList([nn.Conv2d(up[i], 1, 3, padding=1) for i in range(3, 7)])
        init_weights(self)

    def forward(self, image: torch.Tensor, code: Optional[torch.Tensor] = None) -> List[torch.Tensor]:
        if image.shape[1] != 3 + self.extra_channels:
            raise ValueError(f"this DispNet takes {3 + self.extra_channels} input channels, got {image.shape[1]}")
        if self.code_dim and code is None:
            raise ValueError("this DispNet is conditioned on a code; pass code=B×D")
        rgb = normalise_input(image[:, :3], self.input_norm)
        x = torch.cat([rgb, image[:, 3:]], 1) if self.extra_channels else rgb
        feats, inp = [], x
        for block in self.encoder:
            x = block(x)
            feats.append(x)
        if self.code_proj is not None:
            x = x + self.code_proj(code)[:, :, None, None]
        disps: List[torch.Tensor] = []
        for i in range(7):
            ref = feats[5 - i] if i < 6 else inp
            x = crop_like(self.upconvs[i](x), ref)
            parts = [x] + ([ref] if i < 6 else [])
            if i >= 4:
                parts.append(crop_like(F.interpolate(disps[-1], scale_factor=2.0, mode="bilinear",
                                                     align_corners=False), ref))
            x = self.iconvs[i](torch.cat(parts, 1))
            if self.film is not None:
                gamma, beta = self.film[i](code)[:, :, None, None].chunk(2, 1)
                x = x * (1.0 + gamma) + beta
            if i >= 3:
                disps.append(DISP_ALPHA * torch.sigmoid(self.heads[i - 3](x)) + DISP_BETA)
        return disps[::-1]


class SfMDispNet(DispNet):
    """SfMLearner's single-image DispNet (no code): ``forward(image) -> 4 disparities``."""

    def __init__(self, width_mult: float = 1.0, input_norm: str = "none", norm: str = "none") -> None:
        super().__init__(width_mult, code_dim=None, input_norm=input_norm, norm=norm)
