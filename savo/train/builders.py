"""Everything a run is built from: its description, the system, loss weights, optimisers and schedules.

A *run description* is the content of ``<run>/config.json`` (and of every
checkpoint's ``config`` entry)::

    {"savo_version", "config": every TrainConfig field (size filled in), "preset": Preset fields,
     "model_config": ModelConfig fields, "loss_weights": LossWeights fields,
     "prep": {"size", "flow", "flow_params"} (how the shards were made)}

:func:`build_system` needs nothing but a description, so loading a checkpoint
(:func:`savo.train.checkpoint.load_system`) and inference import no training
loop. The trainer builds its optimisers and schedules here too, so every
option that shapes a run is turned into objects in one module.
"""

from __future__ import annotations

import dataclasses
import random
from typing import Any, Dict, Optional, Sequence

import numpy as np
import torch

from savo import __version__
from savo.errors import ConfigError
from savo.train.config import TrainConfig, dataclass_dict
from savo.train.presets import get_preset
from savo.train.system import LossWeights, ModelConfig, SavoSystem


def _tupled(value: Any) -> Any:
    return tuple(_tupled(v) for v in value) if isinstance(value, list) else value


def _dataclass_from(cls: type, values: Dict[str, Any], what: str, prefix: str) -> Any:
    """``cls(**values)`` with JSON lists as tuples; ConfigError naming an unknown or invalid key as typed."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"unknown {what} {prefix}{unknown[0]}; the known ones are "
                          f"{', '.join(prefix + n for n in sorted(names))}.")
    try:
        return cls(**{k: _tupled(v) for k, v in values.items()})
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid {what} values {values}: {exc}; fix them with --set.") from exc


# ---------------------------------------------------------------------- the description
def make_model_config(config: TrainConfig, size: Sequence[int]) -> ModelConfig:
    """The ModelConfig of a run: width_mult, size (W, H), seq_len, plus ``config.model``."""
    values: Dict[str, Any] = {"width_mult": config.width_mult, "size": tuple(size), "seq_len": config.seq_len}
    values.update(config.model)
    return _dataclass_from(ModelConfig, values, "model option", "model.")


def make_loss_weights(config: TrainConfig) -> LossWeights:
    """The LossWeights of a run: the defaults with ``config.loss`` applied."""
    return _dataclass_from(LossWeights, dict(config.loss), "loss weight", "w_")


def run_description(config: TrainConfig, size: Sequence[int], prep: Dict[str, Any]) -> Dict[str, Any]:
    """The content of config.json: the effective configuration, preset included (module docstring).

    ``size`` is the training size (W, H); ``prep`` the shard set's prep record
    (:func:`savo.prep.manifest.prep_record`).
    """
    cfg = config.to_dict()
    cfg["size"] = list(size)
    cfg["resume"] = False  # an action of one invocation, not part of the run's configuration
    return {"savo_version": __version__, "config": cfg, "preset": dataclass_dict(get_preset(config.ablation)),
            "model_config": dataclass_dict(make_model_config(config, size)),
            "loss_weights": dataclass_dict(make_loss_weights(config)), "prep": dict(prep)}


# ---------------------------------------------------------------------- from a description
def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch: the initial weights of :func:`build_system` follow from ``seed``."""
    random.seed(seed)
    np.random.seed(seed % 2 ** 32)
    torch.manual_seed(seed)


def build_system(description: Dict[str, Any]) -> SavoSystem:
    """A fresh system (random initial weights from torch's RNG) of a run description."""
    model_cfg = _dataclass_from(ModelConfig, description["model_config"], "model option", "model.")
    return SavoSystem(description["preset"]["name"], model_cfg)


def loss_weights_from(description: Dict[str, Any]) -> LossWeights:
    """The LossWeights a run description records."""
    return _dataclass_from(LossWeights, description["loss_weights"], "loss weight", "w_")


# ---------------------------------------------------------------------- optimisation
def make_generator_optimizer(config: TrainConfig, params) -> torch.optim.Optimizer:
    """Adam on the depth, pose, flow-encoder and LSTM weights (lr, beta1, beta2, weight_decay)."""
    return torch.optim.Adam(params, lr=config.lr, betas=(config.beta1, config.beta2),
                            weight_decay=config.weight_decay)


def make_critic_optimizer(config: TrainConfig, gan: Optional[str], params) -> Optional[torch.optim.Optimizer]:
    """RMSprop (WGAN) or Adam β1 = 0.5 (PatchGAN) unless ``critic_optimizer`` names one; None without a GAN."""
    if gan is None:
        return None
    kind = config.critic_optimizer
    if kind == "auto":
        kind = "rmsprop" if gan == "wgan" else "adam"
    lr = config.critic_lr if config.critic_lr is not None else (5e-5 if gan == "wgan" else config.lr)
    if kind == "rmsprop":
        return torch.optim.RMSprop(params, lr=lr)
    if kind == "sgd":
        return torch.optim.SGD(params, lr=lr)
    return torch.optim.Adam(params, lr=lr, betas=(0.5, config.beta2))


def make_scheduler(config: TrainConfig, optimizer: torch.optim.Optimizer, total_steps: int):
    """constant, step (×lr_gamma every lr_step steps) or cosine (to 0 at the last step)."""
    if config.lr_schedule == "cosine":
        return torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=max(1, total_steps))
    period = config.lr_step or max(1, total_steps // 3)
    gamma = config.lr_gamma if config.lr_schedule == "step" else 1.0
    return torch.optim.lr_scheduler.StepLR(optimizer, step_size=period, gamma=gamma)

