"""Everything a run is built from: its description, the system, loss weights, optimisers and schedules.

A *run description* is the content of ``<run>/config.json`` (and of every
checkpoint's ``config`` entry)::

    {"savo_version", "config": every TrainConfig field (size filled in), "preset": Preset fields,
     "model_config": ModelConfig fields, "loss_weights": LossWeights fields,
     "prep": {"size", "flow", "flow_params"} (how the shards were made),
     "runtime": {"threads", "interop_threads", "cores", "compile", "torch"} (how this process ran it;
                 nothing is built from it)}

:func:`build_system` needs nothing but a description, so loading a checkpoint
(:func:`savo.train.checkpoint.load_system`) and inference import no training
loop. The trainer builds its optimisers and schedules here too, so every
option that shapes a run is turned into objects in one module.
"""

from __future__ import annotations

import dataclasses
import math
import random
from typing import Any, Callable, Dict, Optional, Sequence

import numpy as np
import torch

from savo import __version__
from savo.errors import ConfigError
from savo.train.presets import Preset, get_preset
from savo.train.config import LossWeights, ModelConfig, TrainConfig, dataclass_dict, resolve_model_config
from savo.train.system import SavoSystem
from savo.train.kinds import make_system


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
def make_model_config(config: TrainConfig, size: Sequence[int], preset: "Preset | None" = None) -> ModelConfig:
    """The ModelConfig of a run: width_mult, size (W, H), seq_len, plus ``config.model``; the options left to
    the preset's kind (``preset``, else ``config.ablation``'s) filled in
    (:func:`savo.train.config.resolve_model_config`), so config.json records them."""
    values: Dict[str, Any] = {"width_mult": config.width_mult, "size": tuple(size), "seq_len": config.seq_len}
    values.update(config.model)
    return resolve_model_config(preset or config.ablation,
                                _dataclass_from(ModelConfig, values, "model option", "model."))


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
    from savo.util.runtime import thread_record

    runtime = {**thread_record(config.threads), "compile": bool(config.compile), "torch": torch.__version__}
    preset = get_preset(config.ablation)
    return {"savo_version": __version__, "config": cfg, "preset": dataclass_dict(preset),
            "model_config": dataclass_dict(make_model_config(config, size, preset)),
            "loss_weights": dataclass_dict(make_loss_weights(config)), "prep": dict(prep), "runtime": runtime}


# ---------------------------------------------------------------------- from a description
def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch: the initial weights of :func:`build_system` follow from ``seed``."""
    random.seed(seed)
    np.random.seed(seed % 2 ** 32)
    torch.manual_seed(seed)


#: ModelConfig fields added after runs were written without them, with the value those runs used.
LEGACY_MODEL_FIELDS = {"flow_norm": "batch", "critic_width": 1.0, "pose_disp_grad": True, "critic_norm": "none",
                       "pose_scale": "free", "pose_out_scale": 0.01}


#: The motion-context fields of a sequential preset's runs written before they existed: the report's context.
LEGACY_CONTEXT_FIELDS = {"context_inject": "bottleneck", "flow_init": "xavier", "disp_flow": "none",
                         "pose_context": False}


def build_system(description: Dict[str, Any]) -> SavoSystem:
    """A fresh system (random initial weights from torch's RNG) of a run description.

    A description written before a field of :data:`LEGACY_MODEL_FIELDS` (or, for a sequential preset,
    :data:`LEGACY_CONTEXT_FIELDS`) existed gets the value it was trained with (e.g. the flow encoder's
    BatchNorm), so its checkpoints still load."""
    preset = get_preset(description["preset"]["name"])
    legacy = {**LEGACY_MODEL_FIELDS, **(LEGACY_CONTEXT_FIELDS if preset.sequential else {})}
    values = {**legacy, **description["model_config"]}
    model_cfg = _dataclass_from(ModelConfig, values, "model option", "model.")
    return make_system(preset, model_cfg)


#: LossWeights fields added after runs were written without them, with the value those runs used.
LEGACY_LOSS_FIELDS = {"gan_real": "raw", "pyramid_intrinsics": "plain", "gan_blur": 0.0}


#: Loss options an earlier savo offered and this one does not: (field, value) -> what replaced it.
REMOVED_LOSS_VALUES = {("gan_real", "resampled"): "warped, the default since"}


def loss_weights_from(description: Dict[str, Any]) -> LossWeights:
    """The LossWeights a run description records (fields of :data:`LEGACY_LOSS_FIELDS` it lacks: their old value);
    ConfigError naming the option and the savo that wrote it for a value :data:`REMOVED_LOSS_VALUES` lists."""
    values = {**LEGACY_LOSS_FIELDS, **description["loss_weights"]}
    for (name, value), instead in REMOVED_LOSS_VALUES.items():
        if values.get(name) == value:
            raise ConfigError(f"this run was trained by savo {description.get('savo_version', 'of unknown version')} "
                              f"with w_{name}={value}, which this savo no longer offers (replaced by {instead}); "
                              "its checkpoints still evaluate and predict, but training it further needs that "
                              "savo, or start a new run.")
    return _dataclass_from(LossWeights, values, "loss weight", "w_")


# ---------------------------------------------------------------------- optimisation
def adam(params, **options) -> torch.optim.Adam:
    """``torch.optim.Adam(params, **options)`` through torch's fused kernel where this torch has one for the
    parameters' device, else torch's default implementation. The fused kernel makes the same update up to
    float rounding and is several times faster on a CPU than the per-tensor loop torch uses there by default
    (docs/model.md, "The optimiser step"). A resumed run keeps the implementation its checkpoint was saved
    with (torch restores it with the optimiser's state)."""
    params = list(params)
    try:
        return torch.optim.Adam(params, fused=True, **options)
    except (RuntimeError, TypeError, ValueError):  # no fused Adam for these parameters in this torch
        return torch.optim.Adam(params, **options)


def make_generator_optimizer(config: TrainConfig, params) -> torch.optim.Optimizer:
    """Adam on the depth, pose, flow-encoder and LSTM weights (lr, beta1, beta2, weight_decay; :func:`adam`)."""
    return adam(params, lr=config.lr, betas=(config.beta1, config.beta2), weight_decay=config.weight_decay)


def make_critic_optimizer(config: TrainConfig, gan: Optional[str], params) -> Optional[torch.optim.Optimizer]:
    """RMSprop (WGAN) or Adam β1 = 0.5 (PatchGAN; :func:`adam`) unless ``critic_optimizer`` names one; None
    without a GAN."""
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
    return adam(params, lr=lr, betas=(0.5, config.beta2))


def final_lr_step(config: TrainConfig, total_steps: int) -> int:
    """The step after which ``lr_schedule=final`` lowers the rate: ``lr_step``, else 3/4 of ``total_steps``."""
    return config.lr_step or max(1, (3 * total_steps) // 4)


def lr_factor(config: TrainConfig, total_steps: int) -> Callable[[int], float]:
    """The rate's factor after ``done`` generator steps, a closed form in the step (so a resumed run, even
    one given a larger ``--steps``, finds its rate from the step alone): constant 1; step ×lr_gamma every
    lr_step steps (0: a third of ``total_steps``); cosine from 1 to 0 at ``total_steps``, 0 after; final
    ×lr_gamma once, after lr_step steps (by default for the last quarter of ``total_steps``, as monodepth2
    lowers its rate after 15 of 20 epochs; a run trained in slices of growing budgets gives lr_step, since
    each slice knows only its own budget)."""
    gamma = config.lr_gamma
    if config.lr_schedule == "cosine":
        period = max(1, total_steps)
        return lambda done: 0.5 * (1.0 + math.cos(math.pi * min(done, period) / period))
    if config.lr_schedule == "final":
        at = final_lr_step(config, total_steps)
        return lambda done: gamma if done >= at else 1.0
    if config.lr_schedule == "step":
        period = config.lr_step or max(1, total_steps // 3)
        return lambda done: gamma ** (done // period)
    return lambda done: 1.0


def make_scheduler(config: TrainConfig, optimizer: torch.optim.Optimizer,
                   total_steps: int) -> torch.optim.lr_scheduler.LambdaLR:
    """The rate schedule of :func:`lr_factor` on ``optimizer`` (stepped once per generator step)."""
    return torch.optim.lr_scheduler.LambdaLR(optimizer, lr_factor(config, total_steps))


def resume_scheduler(scheduler: torch.optim.lr_scheduler.LambdaLR, done: int) -> None:
    """Put ``scheduler`` (and its optimizer's rates) where it stands after ``done`` steps. A checkpoint's
    schedule is restored from its step alone, never from the saved schedule object, so a run resumed with a
    larger ``--steps`` or another ``lr_step`` follows the schedule it is given now."""
    scheduler.last_epoch = done
    factor = scheduler.lr_lambdas[0]
    for group, base in zip(scheduler.optimizer.param_groups, scheduler.base_lrs):
        group["lr"] = base * factor(done)
    scheduler._last_lr = [group["lr"] for group in scheduler.optimizer.param_groups]


# ---------------------------------------------------------------------- --compile
def _first_line(exc: BaseException, limit: int = 160) -> str:
    text = " ".join(str(exc).strip().splitlines()[:1]) or type(exc).__name__
    return text if len(text) <= limit else text[:limit - 3] + "..."


def is_compile_error(exc: BaseException) -> bool:
    """Whether ``exc`` comes from torch.compile's machinery (dynamo, inductor) rather than from savo's code."""
    return type(exc).__module__.startswith(("torch._dynamo", "torch._inductor"))


def compile_failure(exc: BaseException) -> ConfigError:
    """The one-sentence error for a torch.compile that failed with ``exc``."""
    return ConfigError(f"--compile failed: torch.compile could not compile the networks here "
                       f"({type(exc).__name__}: {_first_line(exc)}); drop --compile, or install what it needs "
                       "(a C compiler such as gcc for the CPU, Triton for CUDA).")


def check_compile(device: "torch.device | str" = "cpu") -> None:
    """Compile and run a two-operation function on ``device``: ConfigError naming --compile when torch.compile
    is missing, unsupported on this Python, or cannot build code here (e.g. no C compiler)."""
    import sys

    if not hasattr(torch, "compile"):
        raise ConfigError(f"--compile needs torch.compile, which torch {torch.__version__} lacks; drop --compile "
                          "or install torch 2 or newer.")
    try:
        import torch._dynamo as dynamo

        supported = dynamo.is_dynamo_supported()
    except Exception:  # an import failure means the same
        supported = False
    if not supported:
        raise ConfigError(f"--compile needs torch.compile, which torch {torch.__version__} does not support on "
                          f"Python {sys.version_info.major}.{sys.version_info.minor}; drop --compile.")
    try:
        probe = torch.compile(lambda x: torch.relu(x * 2.0 + 1.0))
        probe(torch.randn(8, device=device))
    except Exception as exc:
        raise compile_failure(exc) from exc


def compile_system(system: SavoSystem, device: "torch.device | str" = "cpu") -> SavoSystem:
    """torch.compile every network of ``system`` in place (``nn.Module.compile``), after :func:`check_compile`.

    In-place compilation keeps the modules and their ``state_dict`` keys as they are (no
    ``_orig_mod.`` prefixes), so checkpoints of compiled runs load into uncompiled systems.
    """
    check_compile(device)
    for name, child in system.named_children():
        if isinstance(child, torch.nn.Module) and any(True for _ in child.parameters()):
            child.compile()
    return system
