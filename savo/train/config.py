"""The configuration of a training run: the networks' (ModelConfig), the loss's (LossWeights) and the run's
(TrainConfig), JSON in and out.

Sources, later ones win: the defaults below, the saved ``<out>/config.json``
(when resuming), ``--config FILE`` (a JSON object of these keys, or a saved
``config.json``), the command-line options, then ``--set KEY=VALUE``.
``--set`` accepts every field below, ``w_<term>`` or ``loss.<term>`` for a
loss weight (a field of ``savo.train.config.LossWeights``, e.g.
``w_smooth=0.05``, ``loss.intervals=[2,4]``), and ``model.<field>`` for any
other field of ``ModelConfig``. Values are parsed by the field's type; dict
entries as JSON (falling back to a string).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Tuple

from savo.errors import ConfigError, file_error
from savo.intrinsics import INTRINSICS_RULES
from savo.train.models import POSE_SCALINGS
from savo.train.models.common import FEATURE_NORMS, INPUT_NORMS, WEIGHT_INITS
from savo.train.models.disp import CONTEXT_INJECTIONS
from savo.train.models.flow import DISP_FLOWS
from savo.train.presets import Preset, get_preset

CRITIC_OPTIMIZERS = ("auto", "adam", "rmsprop", "sgd")
LR_SCHEDULES = ("constant", "step", "cosine", "final")
DEVICES = ("auto", "cpu", "cuda")
TENSORBOARD = ("auto", "on", "off")


# --------------------------------------------------------------------------- the networks and the loss
MIN_SIZE = 32  # PatchGAN and the 4-scale pyramid need at least 32 pixels each way


@dataclass
class ModelConfig:
    """Network options. ``size`` is (W, H) of the training images; defaults are the paper's."""

    width_mult: float = 1.0
    size: Tuple[int, int] = (416, 128)
    seq_len: int = 9
    lstm_hidden: int = 128
    explainability: bool = True
    scales: int = 4
    input_norm: str = "centered"        # centered: (x − 0.5) / 0.5 as SfMLearner | none: images in [0, 1]
    flow_norm: str = "none"             # flow encoder's normalisation: none | batch (the paper's) | group
    disp_norm: str = "none"             # DispNet's: none (SfMLearner's release) | batch (its paper) | group
    pose_disp_grad: bool = False        # sequential PoseNet: whether its gradients reach DispNet through its disp input
    pose_disp_input: bool = True        # sequential PoseNet: whether it reads the target's disparity (the paper's) at all
    pose_scale: str = "free"            # PoseNet's translation: free (SfMLearner) | depth: in units of the target's mean depth
    pose_out_scale: Optional[float] = None  # PoseNet's output factor; None: the kind's (POSE_OUT_SCALE; docs/learning.md)
    critic_width: float = 0.25          # the discriminator's channels: width_mult × critic_width (docs/model.md)
    critic_norm: str = "batch"          # the WGAN critic's normalisation: batch | group | none (docs/model.md)
    # the motion context of the sequential presets (None: the kind's, SEQUENTIAL_CONTEXT; docs/model.md)
    context_inject: Optional[str] = None  # where DispNet takes the context: bottleneck (the report's) | film
    flow_init: Optional[str] = None     # the flow encoder's weights: xavier (the report's) | he
    disp_flow: Optional[str] = None     # DispNet's flow input: none | pixels (the flow field, median-normalised)
    pose_context: Optional[bool] = None  # PoseNet also takes the current frame's context

    def __post_init__(self) -> None:
        self.size = tuple(int(v) for v in self.size)  # type: ignore[assignment]
        if not (0 < self.width_mult <= 4):
            raise ConfigError(f"width_mult must be in (0, 4], got {self.width_mult}; use e.g. 1.0 or 0.25.")
        if len(self.size) != 2 or min(self.size) < MIN_SIZE:
            raise ConfigError(f"image size must be WxH with both at least {MIN_SIZE}, got {self.size}.")
        if self.seq_len < 2:
            raise ConfigError(f"seq_len must be at least 2, got {self.seq_len}.")
        if not 1 <= self.scales <= 4:
            raise ConfigError(f"scales must be 1..4, got {self.scales}.")
        if self.lstm_hidden < 1:
            raise ConfigError(f"lstm_hidden must be positive, got {self.lstm_hidden}.")
        if not (0 < self.critic_width <= 4):
            raise ConfigError(f"critic_width must be in (0, 4], got {self.critic_width}; use e.g. 1.0 or 0.25.")
        if self.critic_norm not in FEATURE_NORMS:
            raise ConfigError(f"critic_norm must be one of {', '.join(FEATURE_NORMS)}, got {self.critic_norm!r}.")
        if self.flow_norm not in FEATURE_NORMS:
            raise ConfigError(f"flow_norm must be one of {', '.join(FEATURE_NORMS)}, got {self.flow_norm!r}.")
        if self.disp_norm not in FEATURE_NORMS:
            raise ConfigError(f"disp_norm must be one of {', '.join(FEATURE_NORMS)}, got {self.disp_norm!r}.")
        if self.pose_scale not in POSE_SCALINGS:
            raise ConfigError(f"pose_scale must be one of {', '.join(POSE_SCALINGS)}, got {self.pose_scale!r}.")
        if self.pose_out_scale is not None and not 0 < self.pose_out_scale <= 10:
            raise ConfigError(f"pose_out_scale must be in (0, 10], got {self.pose_out_scale}; SfMLearner's is 0.01.")
        if self.input_norm not in INPUT_NORMS:
            raise ConfigError(f"input_norm must be one of {', '.join(INPUT_NORMS)}, got {self.input_norm!r}.")
        for name, allowed in (("context_inject", CONTEXT_INJECTIONS), ("flow_init", WEIGHT_INITS),
                              ("disp_flow", DISP_FLOWS), ("pose_context", (True, False))):
            value = getattr(self, name)
            if value is not None and value not in allowed:
                raise ConfigError(f"model.{name} must be one of {', '.join(map(str, allowed))}, got {value!r}.")


GAN_REAL_VIEWS = ("warped", "raw")
SCALE_WARPS = ("pyramid", "upsample")


@dataclass
class LossWeights:
    """Loss weights and loss options (every one is an option: ``--set w_<name>=...``, docs/train.md).

    ``total = appearance·(photometric + mask_reg·mask_reg_term) + smooth·smooth
    + trajectory·trajectory + gan·gan + cycle·cycle``. ``gradient_penalty`` > 0
    switches WGAN from weight clipping (``wgan_clip``) to WGAN-GP.
    """

    appearance: float = 0.75
    smooth: float = 1e-3                # monodepth2's scale for the edge-aware, mean-normalised term (0.1 flattens)
    trajectory: float = 0.14
    gan: float = 0.01
    ssim_alpha: float = 0.85
    mask_reg: float = 0.2
    cycle: float = 0.0
    intervals: Tuple[int, ...] = (2, 4, 8)
    ssim_window: int = 3
    wgan_clip: float = 0.01
    gradient_penalty: float = 0.0
    trajectory_detach: bool = True
    trajectory_units: str = "depth"     # depth: translations in units of the target's mean depth | raw: as warped (the report's)
    ssim_valid: str = "window"          # window: SSIM only where its whole window is in view | pixel
    ssim_kernel: str = "gaussian"       # gaussian (σ 1.5 px, kornia's values) | box (monodepth2)
    photo_norm: str = "valid"           # valid: mean over counted pixels | all: mean over all (SfMLearner)
    smooth_kind: str = "edge_aware"     # edge_aware (monodepth2) | second_order (SfMLearner)
    smooth_target: str = "disp"         # disp | depth: the map the smoothness acts on
    smooth_decay: float = 2.0           # per-scale divisor of the smoothness (SfmLearner-Pytorch: 2.3)
    gan_real: str = "warped"            # real views: warped (the fake's grid) | raw (the report's plain targets)
    gan_blur: float = 2.0               # σ (px) of a Gaussian low-pass on both views the discriminator sees; 0 = off
    pyramid_intrinsics: str = "centre"  # K of the loss's coarser scales: centre (c+0.5)s-0.5 | plain c*s (SfMLearner)
    pair_warp: str = "previous"         # sequential presets: a target is warped from previous | both neighbours
    pair_span: int = 1                  # sequential presets: also from the frames up to this many steps away
                                        # (through the composed poses; 1 = the adjacent frames only)
    pair_reduce: str = "mean"           # sequential presets: a target's pairs: mean of their errors (SfMLearner's
                                        # over its sources) | min: per pixel the lowest (monodepth2)
    context_frames: int = 0             # sequential presets: a window's first frames feed only the context (the
                                        # LSTM); the warps start at this frame, from the one before (0 = all)
    scale_warp: str = "pyramid"         # coarse scales warp: pyramid (at their own size, SfMLearner) | upsample
                                        # (their disparity and mask upsampled to the input size, monodepth2)

    def __post_init__(self) -> None:
        self.intervals = tuple(int(k) for k in self.intervals)
        for name, allowed in (("ssim_valid", ("window", "pixel")), ("photo_norm", ("valid", "all")),
                              ("ssim_kernel", ("gaussian", "box")),
                              ("smooth_kind", ("edge_aware", "second_order")), ("smooth_target", ("disp", "depth")),
                              ("gan_real", GAN_REAL_VIEWS), ("pyramid_intrinsics", INTRINSICS_RULES),
                              ("pair_warp", ("previous", "both")), ("pair_reduce", ("mean", "min")),
                              ("trajectory_units", ("depth", "raw")),
                              ("scale_warp", SCALE_WARPS)):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"loss option {name} must be one of {', '.join(allowed)}, "
                                  f"got {getattr(self, name)!r}.")
        if not 0 <= self.gan_blur <= 8:
            raise ConfigError(f"gan_blur is a Gaussian's σ in pixels, in [0, 8], got {self.gan_blur}.")
        if not self.smooth_decay >= 1:
            raise ConfigError(f"smooth_decay must be at least 1, got {self.smooth_decay}.")
        for name in ("appearance", "smooth", "trajectory", "gan", "mask_reg", "cycle", "wgan_clip",
                     "gradient_penalty"):
            if getattr(self, name) < 0:
                raise ConfigError(f"loss weight {name} must be non-negative, got {getattr(self, name)}.")
        if not 0 <= self.ssim_alpha <= 1:
            raise ConfigError(f"ssim_alpha must be in [0, 1], got {self.ssim_alpha}.")
        if any(k < 2 for k in self.intervals):
            raise ConfigError(f"trajectory intervals must be at least 2, got {self.intervals}.")
        if self.pair_span < 1:
            raise ConfigError(f"pair_span counts frames between a target and its farthest source, at least 1, "
                              f"got {self.pair_span}.")
        if self.context_frames < 0:
            raise ConfigError(f"context_frames counts a window's leading frames that are no target, at least 0, "
                              f"got {self.context_frames}.")
        if self.ssim_window < 1 or self.ssim_window % 2 == 0:
            raise ConfigError(f"ssim_window must be a positive odd number, got {self.ssim_window}.")


#: PoseNet's output factor by kind when ``ModelConfig.pose_out_scale`` is None (docs/learning.md, "PoseNet's
#: output factor, by kind"): in an hour-long run SfMLearner's PoseExpNet (``sfmlearner``) learnt better with
#: 0.1 than with SfMLearner's own 0.01, the sequential PoseNet (``full``) better with 0.01.
POSE_OUT_SCALE = {"snippet": 0.1, "sequential": 0.01}


#: The motion context of the sequential presets where ``ModelConfig`` leaves it None (docs/model.md, "The motion
#: context"). The snippet model (``sfmlearner``) has no context: there these options stay None.
SEQUENTIAL_CONTEXT = {"context_inject": "film", "flow_init": "he", "disp_flow": "none", "pose_context": True}


def resolve_model_config(preset: "str | Preset", cfg: ModelConfig) -> ModelConfig:
    """``cfg`` with the options left to the preset's kind (None) filled in; ConfigError for a context option
    set on a preset without a flow code."""
    preset = get_preset(preset)
    kind = "sequential" if preset.sequential else "snippet"
    filled: Dict[str, Any] = {}
    if cfg.pose_out_scale is None:
        filled["pose_out_scale"] = POSE_OUT_SCALE[kind]
    for name, value in SEQUENTIAL_CONTEXT.items():
        given = getattr(cfg, name)
        if preset.sequential and given is None:
            filled[name] = value
        elif not preset.sequential and given not in (None, False, "none"):
            raise ConfigError(f"model.{name}={given} needs a preset with a flow code, and {preset.name!r} has none "
                              "(it sees no flow); drop the option or pick a sequential preset such as flow-lstm.")
    return replace(cfg, **filled) if filled else cfg


# Smoothness-to-photometric weight ratios above which depth is flattened (docs/learning.md): the
# edge-aware term at 0.1 / 0.75 = 0.13 gave a constant depth map; its default is 1e-3 / 0.75.
SMOOTH_RATIO_LIMIT = {"edge_aware": 0.02, "second_order": 1.0}


def loss_warnings(weights: LossWeights, model_cfg: Optional[ModelConfig] = None,
                  gan: Optional[str] = None) -> List[str]:
    """Sentences describing loss settings under which depth and pose cannot learn, or a critic cannot be
    what its loss assumes (with the preset's ``gan`` and its ``model_cfg``); empty when sane."""
    found = []
    if gan == "wgan" and weights.gradient_penalty > 0 and model_cfg is not None and model_cfg.critic_norm == "batch":
        found.append("the gradient penalty is computed per view, but the WGAN critic's batch norm mixes the views "
                     "of a batch; set model.critic_norm=group for WGAN-GP.")
    if weights.appearance == 0:
        found.append("the appearance weight is 0, so nothing photometric trains depth or pose; "
                     "set w_appearance to e.g. 0.75.")
        return found
    ratio = weights.smooth / weights.appearance
    limit = SMOOTH_RATIO_LIMIT[weights.smooth_kind]
    if ratio > limit:
        found.append(f"the {weights.smooth_kind} smoothness weight {weights.smooth:g} is {ratio:.3g}× the appearance "
                     f"weight (sane up to {limit:g}×); depth will come out flat. Lower w_smooth (default "
                     f"{LossWeights.smooth:g}).")
    return found


# --------------------------------------------------------------------------- the run
@dataclass
class TrainConfig:
    """Every option of ``savo train``. Sizes are (W, H) pixels; learning rates per step."""

    # data
    data: Optional[str] = None          # prep output folder
    out: Optional[str] = None           # run folder
    train_split: str = "train"
    val_split: str = "val"              # validation is skipped when the shard set has none
    seq_len: int = 9                    # frames per window (intervals 2, 4, 8 need 9)
    size: Optional[Tuple[int, int]] = None  # training size (W, H); None = the shards' size
    batch_size: int = 4
    workers: int = 0                    # DataLoader worker processes per rank
    flip: float = 0.5                   # horizontal flip probability
    jitter: float = 0.1                 # colour jitter amplitude
    max_scale: float = 1.0              # scale-and-crop upper bound (1 = off)
    # model
    ablation: str = "full"              # preset name (savo.train.presets)
    width_mult: float = 1.0
    model: Dict[str, Any] = field(default_factory=dict)   # other ModelConfig fields
    # loss weights (fields of LossWeights; unset ones keep the preset's defaults)
    loss: Dict[str, Any] = field(default_factory=dict)
    # optimisation
    lr: float = 2e-4                    # Adam, generator (depth, pose, flow encoder, LSTM)
    beta1: float = 0.9
    beta2: float = 0.999
    weight_decay: float = 0.0
    critic_optimizer: str = "auto"      # auto: RMSprop for WGAN, Adam for PatchGAN
    critic_lr: Optional[float] = None   # None: 5e-5 for WGAN, lr for PatchGAN
    critic_steps: int = 1               # critic updates per generator step (WGAN clip: w_wgan_clip)
    grad_clip: float = 0.0              # max gradient norm (0 = off)
    lr_schedule: str = "constant"       # constant | step | cosine | final
    lr_step: int = 0                    # step: period in steps (0 = steps // 3); final: the step (0 = 3/4 of steps)
    lr_gamma: float = 0.5               # step: factor per period; final: the one factor
    ema: float = 0.0                    # decay of the weights' moving average (savo.train.ema); 0 = off
    # schedule
    steps: int = 1000                   # generator steps
    epochs: Optional[int] = None        # if set: steps = epochs × batches per epoch
    max_seconds: Optional[float] = None  # wall-clock budget: stop (and checkpoint) after the step that passes it
    log_every: int = 10
    ckpt_every: int = 500
    val_every: int = 500
    val_batches: int = 20
    # runtime
    device: str = "auto"                # auto | cpu | cuda
    seed: int = 0
    amp: bool = True                    # mixed precision (CUDA only)
    skip_nonfinite: bool = False        # skip (and count) batches with a non-finite loss
    tensorboard: str = "auto"           # <out>/tb: auto (when tensorboard is installed) | on (required) | off
    threads: Optional[int] = None       # torch CPU threads; None = as the machine says (savo.util.runtime.resolve_threads)
    compile: bool = False               # torch.compile the networks (docs/model.md "Cost")
    resume: bool = False

    # ------------------------------------------------------------------ checks
    def validate(self) -> "TrainConfig":
        """Raise ConfigError naming the first invalid key; return self."""
        def need(key: str, ok: bool, what: str) -> None:
            if not ok:
                raise ConfigError(f"{as_typed(key, getattr(self, key))} is invalid: it must be {what}; "
                                  f"pass another {option_name(key)}.")

        for key, what in (("data", "the prep output folder"), ("out", "the run folder")):
            if getattr(self, key) is None:
                raise ConfigError(f"savo train needs {option_name(key)} ({what}); pass it.")

        positive_int = ("seq_len", "batch_size", "steps", "log_every", "ckpt_every", "val_every",
                        "val_batches", "critic_steps")
        for key in positive_int:
            v = getattr(self, key)
            need(key, isinstance(v, int) and not isinstance(v, bool) and v >= 1, "a positive integer")
        need("seq_len", self.seq_len >= 2, "at least 2")
        for key in ("workers", "lr_step", "seed"):
            v = getattr(self, key)
            need(key, isinstance(v, int) and not isinstance(v, bool) and v >= 0, "a non-negative integer")
        need("epochs", self.epochs is None or (isinstance(self.epochs, int) and self.epochs >= 1),
             "a positive integer or null")
        for key in ("lr", "width_mult", "lr_gamma"):
            v = getattr(self, key)
            need(key, _is_number(v) and v > 0, "a positive number")
        need("width_mult", self.width_mult <= 4, "at most 4 (e.g. 1.0 or 0.25)")
        need("max_seconds", self.max_seconds is None or (_is_number(self.max_seconds) and self.max_seconds > 0),
             "a positive number of seconds or null")
        need("critic_lr", self.critic_lr is None or (_is_number(self.critic_lr) and self.critic_lr > 0),
             "a positive number or null")
        for key in ("weight_decay", "grad_clip", "jitter"):
            v = getattr(self, key)
            need(key, _is_number(v) and v >= 0, "a non-negative number")
        for key in ("beta1", "beta2", "flip"):
            v = getattr(self, key)
            need(key, _is_number(v) and 0 <= v < 1 or (key == "flip" and v == 1), "in [0, 1)")
        need("jitter", self.jitter < 1, "below 1")
        need("ema", _is_number(self.ema) and 0 <= self.ema < 1, "in [0, 1) (0 = off, e.g. 0.999)")
        need("max_scale", _is_number(self.max_scale) and self.max_scale >= 1, "a number >= 1")
        need("critic_optimizer", self.critic_optimizer in CRITIC_OPTIMIZERS, f"one of {', '.join(CRITIC_OPTIMIZERS)}")
        need("lr_schedule", self.lr_schedule in LR_SCHEDULES, f"one of {', '.join(LR_SCHEDULES)}")
        need("device", self.device in DEVICES, f"one of {', '.join(DEVICES)}")
        need("tensorboard", self.tensorboard in TENSORBOARD, f"one of {', '.join(TENSORBOARD)}")
        need("size", self.size is None or (len(self.size) == 2 and all(isinstance(v, int) and v >= 16
                                                                        for v in self.size)),
             "null or [W, H] with sides of at least 16 px")
        if self.threads is not None:
            from savo.util.runtime import check_threads

            check_threads(self.threads)  # its sentence names --threads and the cores there are
        for key in ("amp", "skip_nonfinite", "resume", "compile"):
            need(key, isinstance(getattr(self, key), bool), "true or false")
        need("ablation", isinstance(self.ablation, str) and bool(self.ablation), "a preset name")
        return self

    def to_dict(self) -> Dict[str, Any]:
        """Plain-JSON dict of every field (size as a list)."""
        d = dataclasses.asdict(self)
        d["size"] = list(self.size) if self.size is not None else None
        return d

    def replace(self, **changes: Any) -> "TrainConfig":
        return dataclasses.replace(self, **changes)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


FIELD_TYPES: Dict[str, str] = {f.name: str(f.type) for f in dataclasses.fields(TrainConfig)}
#: Fields that `savo train` has an option of their own for (``seq_len`` -> ``--seq-len``); the others are
#: set with ``--set KEY=VALUE``. Error messages name a field by the option a user types.
CLI_FIELDS = ("data", "out", "ablation", "steps", "epochs", "batch_size", "seq_len", "size", "width_mult", "device",
              "seed", "lr", "critic_steps", "grad_clip", "log_every", "val_every", "ckpt_every", "workers",
              "skip_nonfinite", "tensorboard", "threads", "compile", "resume")


def option_name(key: str) -> str:
    """How a user sets field ``key``: ``--seq-len`` for a field with an option, else ``--set KEY=VALUE``."""
    return "--" + key.replace("_", "-") if key in CLI_FIELDS else f"--set {key}=VALUE"


def as_typed(key: str, value: Any) -> str:
    """Field ``key`` with ``value`` written as on the command line: ``--seq-len 1``, ``--set lr_gamma=-1.0``."""
    if isinstance(value, (tuple, list)) and len(value) == 2 and key == "size":
        text = f"{value[0]}x{value[1]}"
    elif value is None or isinstance(value, (bool, dict, list)):
        text = json.dumps(value)
    else:
        text = str(value)
    if key not in CLI_FIELDS:
        return f"--set {key}={text}"
    return "--" + key.replace("_", "-") + ("" if value is True else f" {text}")


def _coerce(key: str, value: Any, source: str) -> Any:
    """Coerce ``value`` (JSON value or command-line string) to the type of field ``key``."""
    kind = FIELD_TYPES[key]
    text = value.strip() if isinstance(value, str) else None

    def bad(what: str) -> ConfigError:
        if source == "command line":
            return ConfigError(f"{option_name(key)} {value!r} is not {what}; give {option_name(key)} a value of "
                               f"that kind.")
        return ConfigError(f"{source}: {key} = {value!r} is not {what}; give {key} a value of that kind.")

    if text is not None and text.lower() in ("none", "null") and kind.startswith("Optional"):
        return None
    if value is None:
        if kind.startswith("Optional"):
            return None
        raise bad("allowed to be null")
    if "Tuple[int, int]" in kind:
        if text is not None:
            try:
                if "x" in text.lower():
                    return tuple(int(v) for v in text.lower().split("x"))
                value = json.loads(text)
            except ValueError:
                raise bad("a size WxH") from None
        if isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, int) for v in value):
            return (int(value[0]), int(value[1]))
        raise bad("a size WxH")
    if kind.startswith("Dict"):
        if text is not None:
            try:
                value = json.loads(text)
            except ValueError:
                raise bad("a JSON object") from None
        if not isinstance(value, dict):
            raise bad("a JSON object")
        return dict(value)
    if "bool" in kind:
        if isinstance(value, bool):
            return value
        if text is not None and text.lower() in ("1", "true", "yes", "on"):
            return True
        if text is not None and text.lower() in ("0", "false", "no", "off"):
            return False
        raise bad("true or false")
    if "int" in kind:
        if isinstance(value, bool):
            raise bad("an integer")
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        try:
            return int(text) if text is not None else int(value)
        except (TypeError, ValueError):
            raise bad("an integer") from None
    if "float" in kind:
        if isinstance(value, bool):
            raise bad("a number")
        try:
            return float(text) if text is not None else float(value)
        except (TypeError, ValueError):
            raise bad("a number") from None
    if not isinstance(value, str):
        raise bad("a string")
    return value


def _json_value(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return text


def apply_values(config: TrainConfig, values: Mapping[str, Any], source: str) -> TrainConfig:
    """Return ``config`` with ``values`` applied; loss/model keys merge into their dicts."""
    changes: Dict[str, Any] = {}
    loss = dict(config.loss)
    model = dict(config.model)
    for key, value in values.items():
        if key.startswith("w_") or key.startswith("loss."):
            name = key[2:] if key.startswith("w_") else key[5:]
            loss[name] = _json_value(value) if isinstance(value, str) else value
        elif key.startswith("model."):
            model[key[6:]] = _json_value(value) if isinstance(value, str) else value
        elif key in FIELD_TYPES:
            coerced = _coerce(key, value, source)
            if key == "loss":
                loss.update(coerced)
            elif key == "model":
                model.update(coerced)
            else:
                changes[key] = coerced
        else:
            raise ConfigError(f"{source}: unknown option {key!r}; the options are the keys listed in docs/train.md "
                              f"(Options), w_<loss term> and model.<field>.")
    return dataclasses.replace(config, loss=loss, model=model, **changes)


def parse_overrides(items: Iterable[str]) -> Dict[str, str]:
    """``["lr=1e-4", "w_smooth=0.05"]`` -> dict; ConfigError for an item without '='."""
    out: Dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r} is not KEY=VALUE; write it as e.g. --set lr=1e-4.")
        out[key.strip()] = value
    return out


def load_config_file(path: Path) -> Dict[str, Any]:
    """The option dict of a ``--config`` JSON file (flat keys, or a saved run's config.json)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise file_error(path, f"cannot be read ({exc.strerror})", fix="check the --config path",
                         cls=ConfigError) from exc
    except ValueError as exc:
        raise file_error(path, f"is not valid JSON ({exc})", line=getattr(exc, "lineno", None),
                         fix="fix the JSON syntax", cls=ConfigError) from exc
    if not isinstance(data, dict):
        raise file_error(path, "does not hold a JSON object", fix="write the options as {\"key\": value}",
                         cls=ConfigError)
    if "config" in data and isinstance(data["config"], dict):  # a saved config.json
        return dict(data["config"])
    return data


def build_config(*, cli: Mapping[str, Any], config_file: Optional[Path] = None,
                 overrides: Iterable[str] = (), base: Optional[Mapping[str, Any]] = None) -> TrainConfig:
    """Merge defaults, ``base`` (a saved run), ``config_file``, ``cli`` (None = not given), ``overrides``."""
    config = TrainConfig()
    if base:
        config = apply_values(config, base, "the run's config.json")
    if config_file is not None:
        config = apply_values(config, load_config_file(config_file), str(config_file))
    given = {k: v for k, v in cli.items() if v is not None}
    for key in ("data", "out"):
        if key in given:
            given[key] = str(given[key])
    config = apply_values(config, given, "command line")
    config = apply_values(config, parse_overrides(overrides), "--set")
    return config.validate()


def dataclass_dict(obj: Any) -> Dict[str, Any]:
    """A dataclass as a JSON-ready dict (tuples as lists)."""
    return json.loads(json.dumps(dataclasses.asdict(obj), default=list))
