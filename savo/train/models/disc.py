"""Discriminators that judge a synthesized (warped) view against the real target frame."""

from __future__ import annotations

import torch
import torch.nn as nn

from .common import init_weights, scaled
from .disp import down_blocks


class _LeakyReLU(nn.LeakyReLU):
    def __init__(self) -> None:
        super().__init__(0.2, inplace=True)


class WGANCritic(nn.Module):
    """WGAN critic: DispNet's 7-block encoder (LeakyReLU 0.2), global average pooling and a linear layer to
    one unbounded score per image: B×3×H×W → B.

    ``norm`` follows every conv (one of FEATURE_NORMS). ``batch`` (the default) is what the DispNet encoder
    blocks of "Sequential Adversarial Learning for Self-Supervised Deep Visual Odometry" carry and what the original WGAN's DCGAN critic uses: with weight clipping at
    0.01 its batch norm rescales each layer, where the 14 convs without it shrink the scores to about
    1e-18 (a critic that cannot learn). ``group`` normalises per image (for WGAN-GP, whose penalty is per
    sample); ``none`` is the critic of runs before this option.
    """

    def __init__(self, width_mult: float = 1.0, norm: str = "batch") -> None:
        super().__init__()
        self.encoder = nn.Sequential(*down_blocks(3, width_mult, act=_LeakyReLU, norm=norm))
        self.head = nn.Linear(scaled(512, width_mult), 1)
        init_weights(self)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(image).mean(dim=(2, 3)))[:, 0]


class PatchGAN(nn.Module):
    """pix2pix's N×N PatchGAN (70×70 receptive field, 3 stride-2 layers): B×3×H×W → B×1×h×w patch scores.

    C64 (no norm) – C128 – C256 (stride 2) – C512 (stride 1) – 1 channel, kernels 4,
    batch norm and LeakyReLU 0.2. The losses average the per-patch scores
    (least-squares targets, see savo.train.losses). Needs H, W ≥ 32.
    """

    def __init__(self, width_mult: float = 1.0) -> None:
        super().__init__()
        c = [scaled(x, width_mult) for x in (64, 128, 256, 512)]
        layers: list[nn.Module] = [nn.Conv2d(3, c[0], 4, 2, 1), nn.LeakyReLU(0.2, True)]
        for i, (ci, co) in enumerate(zip(c[:-1], c[1:])):
            stride = 2 if i < 2 else 1
            layers += [nn.Conv2d(ci, co, 4, stride, 1), nn.BatchNorm2d(co), nn.LeakyReLU(0.2, True)]
        layers.append(nn.Conv2d(c[-1], 1, 4, 1, 1))
        self.net = nn.Sequential(*layers)
        init_weights(self)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image)
