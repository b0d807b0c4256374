"""Building blocks shared by savo's networks: channel scaling, conv blocks, weight init, skip cropping."""

from __future__ import annotations

import math

import torch
import torch.nn as nn

MIN_CHANNELS = 4
INPUT_NORMS = ("none", "centered")
FEATURE_NORMS = ("batch", "group", "none")


def normalise_input(image: torch.Tensor, mode: str) -> torch.Tensor:
    """Network input of an image in [0, 1]: unchanged (``none``) or (x − 0.5) / 0.5 in [−1, 1] (``centered``,
    SfMLearner's normalisation)."""
    return image if mode == "none" else (image - 0.5) * 2.0


def scaled(channels: int, width_mult: float) -> int:
    """Channel count ``round(channels · width_mult)``, at least ``MIN_CHANNELS`` (4)."""
    return max(MIN_CHANNELS, int(round(channels * width_mult)))


def feature_norm(kind: str, channels: int) -> nn.Module | None:
    """The normalisation layer ``kind`` of FEATURE_NORMS for ``channels`` maps: BatchNorm2d, GroupNorm with
    gcd(channels, 8) groups (the same computation in training and inference), or None."""
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "group":
        return nn.GroupNorm(math.gcd(channels, 8), channels)
    if kind == "none":
        return None
    raise ValueError(f"feature norm must be one of {', '.join(FEATURE_NORMS)}, got {kind!r}")


def conv(c_in: int, c_out: int, kernel: int, stride: int = 1, *, norm: str = "none",
         act: nn.Module | None = None) -> nn.Sequential:
    """Conv2d with 'same'-style padding (kernel // 2), the normalisation ``norm`` (one of FEATURE_NORMS),
    then ``act`` (ReLU by default)."""
    layers: list[nn.Module] = [nn.Conv2d(c_in, c_out, kernel, stride, padding=kernel // 2)]
    layer = feature_norm(norm, c_out)
    if layer is not None:
        layers.append(layer)
    layers.append(act if act is not None else nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def upconv(c_in: int, c_out: int, *, norm: str = "none") -> nn.Sequential:
    """Transposed conv that doubles H and W (kernel 3, stride 2), the normalisation ``norm``, then ReLU."""
    layers: list[nn.Module] = [nn.ConvTranspose2d(c_in, c_out, 3, stride=2, padding=1, output_padding=1)]
    layer = feature_norm(norm, c_out)
    if layer is not None:
        layers.append(layer)
    layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def crop_like(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Crop the bottom/right of ``x`` to the spatial size of ``ref`` (an up-sampled map is never smaller)."""
    return x[..., : ref.shape[-2], : ref.shape[-1]]


#: Initialisations of :func:`init_weights`: ``xavier`` (Xavier-uniform, the report's) or ``he`` (He-uniform
#: for ReLU, which keeps the activations' variance through a stack of convs).
WEIGHT_INITS = ("xavier", "he")


def init_weights(module: nn.Module, kind: str = "xavier") -> None:
    """``kind`` (WEIGHT_INITS) weights and zero biases for every conv, transposed conv, linear and LSTM layer."""
    if kind not in WEIGHT_INITS:
        raise ValueError(f"weight init must be one of {', '.join(WEIGHT_INITS)}, got {kind!r}")
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)):
            if kind == "he":
                nn.init.kaiming_uniform_(m.weight, nonlinearity="relu")
            else:
                nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.LSTM):
            for name, p in m.named_parameters():
                if name.startswith("weight"):
                    nn.init.xavier_uniform_(p)
                else:
                    nn.init.zeros_(p)
