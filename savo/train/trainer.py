"""The training loop of ``savo train``.

:func:`train` takes a validated :class:`~savo.train.config.TrainConfig` and
writes the run folder::

    <out>/config.json          effective configuration (TrainConfig, preset, ModelConfig, LossWeights)
    <out>/metrics.csv          step, one column per loss term, val_* columns, lr
    <out>/checkpoints/last.pt  every ckpt_every steps and at the end
    <out>/checkpoints/best.pt  lowest validation total (training total when there is no val split)
    <out>/loss_curves.png, <out>/samples.png, <out>/tb/ (TensorBoard: see TrainConfig.tensorboard)

One step: the generator (flow encoder, LSTM, DispNet, PoseNet) takes an Adam
step on ``compute_losses(...).total``; then, for GAN presets, the critic takes
``critic_steps`` steps on ``critic_loss`` with the generator's predictions
detached (RMSprop with weight clipping for WGAN, Adam for PatchGAN, unless
``critic_optimizer`` says otherwise). The batch order depends only on (seed,
step): epoch ``e`` is a permutation seeded by ``seed + e``, and a resumed run
skips the batches of the current epoch it already used, then restores every
RNG state, so its losses continue the uninterrupted curve.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import numpy as np
import torch

from savo import __version__
from savo.errors import CheckpointError, ConfigError, SavoError, file_error
from savo.train.checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from savo.train.config import TrainConfig, dataclass_dict
from savo.train.data import Augment, ShardWindows, WindowSampler, available_splits, collate_windows
from savo.train.distributed import (DistContext, all_true, average_gradients, broadcast_buffers,
                                    broadcast_module, broadcast_object, cleanup, mean_values, setup)
from savo.atomic import atomic_write_bytes
from savo.train.logs import MetricsLog, TensorBoardLog, plot_loss_curves, plot_samples, summary_writer_class


class NonFiniteLossError(SavoError):
    """A loss term became NaN or infinite during training."""


@dataclass
class TrainResult:
    """What a run produced. ``system`` is the trained module (in memory, on its device)."""

    out: Path
    preset: str
    steps: int
    last: Dict[str, float]
    best_val: Optional[float]
    last_checkpoint: Optional[Path]
    best_checkpoint: Optional[Path]
    skipped: int
    seconds: float
    steps_per_s: float
    system: Any = field(default=None, repr=False)
    rank: int = 0
    notes: Tuple[str, ...] = ()          # sentences for the summary (e.g. no TensorBoard logs, and why)

    def __str__(self) -> str:
        if self.rank != 0:  # under torchrun only rank 0 reports
            return ""
        losses = ", ".join(f"{k} {v:.4g}" for k, v in self.last.items() if k != "lr")
        lines = [f"Trained {self.preset} for {self.steps} steps in {self.seconds:.1f} s "
                 f"({self.steps_per_s:.2f} steps/s) into {self.out}.",
                 f"Last logged losses: {losses or 'none'}."]
        if self.best_val is not None:
            lines.append(f"Best validation loss {self.best_val:.4g}: {self.best_checkpoint}.")
        if self.skipped:
            lines.append(f"Skipped {self.skipped} batches with non-finite losses.")
        lines.append(f"Checkpoint: {self.last_checkpoint}; metrics: {self.out / 'metrics.csv'}.")
        lines.extend(self.notes)
        return "\n".join(lines)


# ---------------------------------------------------------------------- building the system
def _tupled(value: Any) -> Any:
    return tuple(_tupled(v) for v in value) if isinstance(value, list) else value


def _dataclass_from(cls: type, values: Dict[str, Any], what: str, prefix: str) -> Any:
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"unknown {what} {prefix}{unknown[0]}; the known ones are "
                          f"{', '.join(prefix + n for n in sorted(names))}.")
    try:
        return cls(**{k: _tupled(v) for k, v in values.items()})
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid {what} values {values}: {exc}; fix them with --set.") from exc


def make_model_config(config: TrainConfig, size) -> Any:
    """The ModelConfig of a run: width_mult, size (W, H), seq_len, plus ``config.model``."""
    from savo.train.system import ModelConfig

    names = {f.name for f in dataclasses.fields(ModelConfig)}
    values = {k: v for k, v in (("width_mult", config.width_mult), ("size", tuple(size)),
                                ("seq_len", config.seq_len)) if k in names}
    values.update(config.model)
    return _dataclass_from(ModelConfig, values, "model option", "model.")


def make_loss_weights(config: TrainConfig) -> Any:
    """The LossWeights of a run: the defaults with ``config.loss`` applied."""
    from savo.train.system import LossWeights

    return _dataclass_from(LossWeights, dict(config.loss), "loss weight", "w_")


def run_description(config: TrainConfig, size) -> Dict[str, Any]:
    """The content of config.json: the effective configuration, preset included."""
    from savo.train.presets import get_preset

    preset = get_preset(config.ablation)
    cfg = config.to_dict()
    cfg["size"] = list(size)
    cfg["resume"] = False  # an action of one invocation, not part of the run's configuration
    return {"savo_version": __version__, "config": cfg, "preset": dataclass_dict(preset),
            "model_config": dataclass_dict(make_model_config(config, size)),
            "loss_weights": dataclass_dict(make_loss_weights(config)),
            "prep": prep_record(Path(config.data))}


def prep_record(data: Path) -> Dict[str, Any]:
    """How the shards were made (stored size, flow backend and its parameters), from their manifest.

    Kept in config.json and every checkpoint, so inference prepares frames the same way
    without the shard set.
    """
    prep = json.loads((data / "manifest.json").read_text()).get("config", {})
    return {"size": prep.get("size"), "flow": prep.get("flow"), "flow_params": prep.get("flow_params") or {}}


def build_system(description: Dict[str, Any]) -> torch.nn.Module:
    """A fresh SavoSystem from a run description (config.json content)."""
    from savo.train.presets import get_preset
    from savo.train.system import ModelConfig, SavoSystem

    preset = get_preset(description["preset"]["name"])
    model_cfg = _dataclass_from(ModelConfig, description["model_config"], "model option", "model.")
    return SavoSystem(preset, model_cfg)


def loss_weights_from(description: Dict[str, Any]) -> Any:
    from savo.train.system import LossWeights

    return _dataclass_from(LossWeights, description["loss_weights"], "loss weight", "w_")


# ---------------------------------------------------------------------- optimisers
def make_critic_optimizer(config: TrainConfig, gan: Optional[str], params) -> Optional[torch.optim.Optimizer]:
    """RMSprop (WGAN) or Adam (PatchGAN) unless ``critic_optimizer`` names one."""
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


# ---------------------------------------------------------------------- helpers
def check_writable(out: Path) -> None:
    """Create the run folder and prove it writable; ConfigError naming it otherwise."""
    try:
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise file_error(out, f"cannot be written ({exc.strerror or exc})",
                         fix="choose another --out or fix its permissions", cls=ConfigError) from exc


def _to_device(batch: Dict[str, torch.Tensor], device: torch.device) -> Dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def _detached(out: Any) -> Any:
    preds = {k: (v.detach() if torch.is_tensor(v) else v) for k, v in out.preds.items()}
    terms = {k: v.detach() for k, v in out.terms.items()}
    return dataclasses.replace(out, total=out.total.detach(), terms=terms, preds=preds)


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2 ** 32)
    torch.manual_seed(seed)


@dataclass
class _Loop:
    """Bookkeeping saved in checkpoints: log accumulators, best losses, skipped batches."""

    sums: Dict[str, float] = field(default_factory=dict)
    count: int = 0
    best: float = math.inf
    skipped: int = 0

    def to_dict(self) -> Dict[str, Any]:
        return {"sums": dict(self.sums), "count": self.count, "best": self.best, "skipped": self.skipped}


# ---------------------------------------------------------------------- the loop
def train(config: TrainConfig, progress: bool = True) -> TrainResult:
    """Train the preset of ``config`` on its shard set; see the module docstring for the outputs."""
    config.validate()
    ctx = setup(config.device)
    try:
        return _train(config, ctx, progress)
    finally:
        cleanup(ctx)


def _train(config: TrainConfig, ctx: DistContext, progress: bool) -> TrainResult:
    from tqdm import tqdm

    from savo.train.presets import get_preset
    from savo.train.system import compute_losses, critic_loss

    preset = get_preset(config.ablation)
    out = Path(config.out)
    ckpt_dir = out / "checkpoints"
    problem: Optional[SavoError] = None
    writer_class, tb_note = None, None
    if ctx.is_main:
        try:
            writer_class, tb_note = summary_writer_class(config.tensorboard)
            check_writable(out)
            if not config.resume and (ckpt_dir / "last.pt").exists():
                raise file_error(out, "already holds a training run",
                                 fix="pass --resume to continue it, --overwrite to start over, or choose "
                                     "another --out", cls=ConfigError)
        except SavoError as exc:
            problem = exc
    problem = broadcast_object(problem, ctx)  # every rank stops, not only the one that writes
    if problem is not None:
        raise problem
    device = ctx.device

    # data (errors here come before any training)
    augment = Augment(flip=config.flip, jitter=config.jitter, max_scale=config.max_scale)
    train_set = ShardWindows(Path(config.data), config.train_split, config.seq_len, augment=augment,
                             size=config.size, seed=config.seed)
    size = train_set.size
    val_set = None
    if config.val_split and config.val_split in available_splits(Path(config.data)):
        try:
            val_set = ShardWindows(Path(config.data), config.val_split, config.seq_len, size=size)
        except SavoError:  # validation drives shorter than seq_len: no validation
            val_set = None
    sampler = WindowSampler(len(train_set), seed=config.seed, rank=ctx.rank, world_size=ctx.world_size)
    steps_per_epoch = sampler.per_rank() // config.batch_size
    if steps_per_epoch < 1:
        raise ConfigError(f"--batch-size {config.batch_size} is larger than the {sampler.per_rank()} training "
                          f"windows per process of {config.data}; lower --batch-size or --seq-len.")
    total_steps = config.epochs * steps_per_epoch if config.epochs else config.steps
    description = run_description(config, size)

    # the networks, optimisers and schedules
    _seed_everything(config.seed)
    system = build_system(description).to(device)
    weights = loss_weights_from(description)
    gen_params = [p for p in system.generator_parameters() if p.requires_grad]
    gen_opt = torch.optim.Adam(gen_params, lr=config.lr, betas=(config.beta1, config.beta2),
                               weight_decay=config.weight_decay)
    critic = getattr(system, "discriminator", None)
    critic_params = [p for p in critic.parameters()] if critic is not None else []
    critic_opt = make_critic_optimizer(config, preset.gan, critic_params) if critic is not None else None
    gen_sched = make_scheduler(config, gen_opt, total_steps)
    critic_sched = make_scheduler(config, critic_opt, total_steps) if critic_opt is not None else None
    use_amp = config.amp and device.type == "cuda"
    amp_dtype = torch.bfloat16 if use_amp and torch.cuda.is_bf16_supported() else torch.float16
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp and amp_dtype == torch.float16)

    loop = _Loop()
    start_step = 0
    resume_rng = None
    if config.resume and (ckpt_dir / "last.pt").exists():  # a run stopped before its first checkpoint restarts
        ckpt = load_checkpoint(ckpt_dir / "last.pt")
        saved = json.loads(ckpt["config"])
        if ckpt["preset"] != preset.name:
            raise file_error(ckpt_dir / "last.pt", f"is a checkpoint of preset {ckpt['preset']!r}, not {preset.name!r}",
                             fix=f"resume with --ablation {ckpt['preset']} or start a new --out", cls=CheckpointError)
        if list(ckpt["size"]) != list(size):
            raise file_error(ckpt_dir / "last.pt", f"was trained at {ckpt['size'][0]}x{ckpt['size'][1]}, "
                             f"not {size[0]}x{size[1]}",
                             fix=f"resume with --size {ckpt['size'][0]}x{ckpt['size'][1]} or start a new --out",
                             cls=CheckpointError)
        if saved["model_config"] != description["model_config"]:
            raise file_error(ckpt_dir / "last.pt", "was trained with other network options "
                             f"({saved['model_config']})", fix="resume with the same --width-mult and model.* "
                             "options or start a new --out", cls=CheckpointError)
        system.load_state_dict(ckpt["models"])
        gen_opt.load_state_dict(ckpt["optimizers"]["generator"])
        gen_sched.load_state_dict(ckpt["schedulers"]["generator"])
        if critic_opt is not None:
            critic_opt.load_state_dict(ckpt["optimizers"]["critic"])
            critic_sched.load_state_dict(ckpt["schedulers"]["critic"])
        if "scaler" in ckpt:
            scaler.load_state_dict(ckpt["scaler"])
        start_step = int(ckpt["step"])
        loop = _Loop(**ckpt["loop"])
        resume_rng = ckpt["rng"]
    broadcast_module(system, ctx)

    if ctx.is_main:
        atomic_write_bytes(out / "config.json", (json.dumps(description, indent=2) + "\n").encode())
        metrics = MetricsLog(out / "metrics.csv", resume_step=start_step if resume_rng is not None else None)
        metrics.flush()
        tb = TensorBoardLog(out / "tb", purge_step=start_step + 1 if resume_rng is not None else None,
                            writer_class=writer_class)
    loader_gen = torch.Generator().manual_seed(config.seed)
    loader = torch.utils.data.DataLoader(train_set, batch_size=config.batch_size, sampler=sampler,
                                         drop_last=True, num_workers=config.workers,
                                         collate_fn=collate_windows, pin_memory=device.type == "cuda",
                                         generator=loader_gen)
    if resume_rng is not None:
        set_rng_state(resume_rng)

    def payload(step: int) -> Dict[str, Any]:
        data: Dict[str, Any] = {
            "config": json.dumps(description), "preset": preset.name, "size": list(size), "step": step,
            "models": system.state_dict(), "optimizers": {"generator": gen_opt.state_dict()},
            "schedulers": {"generator": gen_sched.state_dict()}, "scaler": scaler.state_dict(),
            "rng": rng_state(), "loop": loop.to_dict()}
        if critic_opt is not None:
            data["optimizers"]["critic"] = critic_opt.state_dict()
            data["schedulers"]["critic"] = critic_sched.state_dict()
        return data

    def autocast():
        return torch.autocast(device_type=device.type, dtype=amp_dtype, enabled=use_amp)

    def validate() -> Dict[str, float]:
        if val_set is None:
            return {}
        system.eval()
        sums: Dict[str, float] = {}
        n = 0
        val_loader = torch.utils.data.DataLoader(val_set, batch_size=config.batch_size, shuffle=False,
                                                 num_workers=0, collate_fn=collate_windows)
        with torch.no_grad():
            for i, batch in enumerate(val_loader):
                if i >= config.val_batches:
                    break
                with autocast():
                    res = compute_losses(system, _to_device(batch, device), weights)
                for k, v in {"total": res.total, **res.terms}.items():
                    sums[k] = sums.get(k, 0.0) + float(v)
                n += 1
        system.train()
        return {f"val_{k}": v / n for k, v in sums.items()} if n else {}

    def critic_update(batch, res) -> float:
        value = 0.0
        detached = _detached(res)
        for _ in range(config.critic_steps):
            critic_opt.zero_grad(set_to_none=True)
            with autocast():
                c_loss = critic_loss(system, batch, detached, weights)
            c_loss.backward()
            average_gradients(critic_params, ctx)
            critic_opt.step()
            system.after_critic_step(weights)  # WGAN weight clipping (LossWeights.wgan_clip)
            value = float(c_loss.detach())
        critic_sched.step()
        return value

    system.train()
    step = start_step
    last_row: Dict[str, float] = {}
    best_path: Optional[Path] = ckpt_dir / "best.pt" if (ckpt_dir / "best.pt").exists() else None
    last_path: Optional[Path] = None
    t0 = time.perf_counter()
    bar = tqdm(total=total_steps, initial=start_step, disable=not (progress and ctx.is_main),
               desc=f"train {preset.name}", unit="step", dynamic_ncols=True)
    try:
        while step < total_steps:
            epoch, done = divmod(step, steps_per_epoch)
            sampler.set_epoch(epoch, skip=done * config.batch_size)
            for batch in loader:
                step += 1
                batch = _to_device(batch, device)
                with autocast():
                    res = compute_losses(system, batch, weights)
                values = {**{k: v for k, v in res.terms.items() if k != "total"}, "total": res.total}
                bad = [k for k, v in values.items() if not torch.isfinite(v.detach()).all()]
                if not all_true(not bad, ctx):
                    if not config.skip_nonfinite:
                        what = (f"loss term {bad[0]!r} is {float(values[bad[0]]):.3g}" if bad
                                else "a loss term is non-finite on another process")
                        raise NonFiniteLossError(
                            f"Step {step}: {what} (run {out}); lower --lr, set --grad-clip, "
                            "or pass --skip-nonfinite to skip such batches.")
                    loop.skipped += 1
                    gen_opt.zero_grad(set_to_none=True)
                else:
                    gen_opt.zero_grad(set_to_none=True)
                    scaler.scale(res.total).backward()
                    average_gradients(gen_params, ctx)
                    if config.grad_clip > 0:
                        scaler.unscale_(gen_opt)
                        torch.nn.utils.clip_grad_norm_(gen_params, config.grad_clip)
                    scaler.step(gen_opt)
                    scaler.update()
                    order = ["total"] + [k for k in values if k != "total"]
                    logged = {k: float(values[k].detach()) for k in order}
                    if critic_opt is not None:
                        logged["critic"] = critic_update(batch, res)
                    for k, v in logged.items():
                        loop.sums[k] = loop.sums.get(k, 0.0) + v
                    loop.count += 1
                del res, values
                broadcast_buffers(system, ctx)
                gen_sched.step()
                if config.max_seconds is not None and step < total_steps:  # the budget: this step is the last
                    spent = time.perf_counter() - t0 >= config.max_seconds
                    if not all_true(not spent, ctx):  # every rank stops at the same step
                        total_steps = step
                row: Dict[str, float] = {}
                if step % config.log_every == 0 or step == total_steps:
                    if loop.count:
                        row = mean_values({k: v / loop.count for k, v in loop.sums.items()}, ctx)
                    loop.sums, loop.count = {}, 0
                    row["lr"] = gen_opt.param_groups[0]["lr"]
                if step % config.val_every == 0 or step == total_steps:
                    val = validate() if ctx.is_main else {}
                    row.update(val)
                    target = val.get("val_total")
                    if target is None and val_set is None and "total" in row:
                        target = row["total"]
                    if ctx.is_main and target is not None and target < loop.best:
                        loop.best = target
                        best_path = save_checkpoint(ckpt_dir / "best.pt", payload(step))
                if ctx.is_main and row:
                    metrics.log(step, row)
                    metrics.flush()
                    tb.log(step, row)
                    last_row.update({k: v for k, v in row.items() if not k.startswith("val_")})
                    bar.set_postfix({k: f"{v:.3g}" for k, v in row.items() if k in ("total", "critic", "val_total")})
                if ctx.is_main and (step % config.ckpt_every == 0 or step == total_steps):
                    last_path = save_checkpoint(ckpt_dir / "last.pt", payload(step))
                bar.update(1)
                if step >= total_steps or step % steps_per_epoch == 0:
                    break
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    ran = step - start_step
    if ctx.is_main:
        tb.close()
        plot_loss_curves(metrics.rows, out / "loss_curves.png")
        _sample_picture(system, val_set or train_set, compute_losses, weights, device, out / "samples.png")
    return TrainResult(out=out, preset=preset.name, steps=step, last=last_row,
                       best_val=loop.best if math.isfinite(loop.best) and val_set is not None else None,
                       last_checkpoint=last_path or (ckpt_dir / "last.pt"), best_checkpoint=best_path,
                       skipped=loop.skipped, seconds=seconds, steps_per_s=ran / seconds if seconds > 0 else 0.0,
                       system=system, rank=ctx.rank, notes=(tb_note,) if tb_note else ())


def _sample_picture(system, dataset, compute_losses, weights, device, path: Path, count: int = 4) -> None:
    """samples.png: target frames, predicted disparity, source warped into the target, error."""
    items = [dataset[i] for i in np.linspace(0, len(dataset) - 1, min(count, len(dataset))).astype(int)]
    batch = _to_device(collate_windows(items), device)
    was_training = system.training
    system.eval()
    with torch.no_grad():
        preds = compute_losses(system, batch, weights).preds
    system.train(was_training)
    # the first target of each window: frame 1 (sequential presets) or the centre frame (sfmlearner)
    centre = 1 if system.preset.sequential else batch["rgb"].shape[1] // 2
    disp = preds["disp"][:, preds["disp_frames"].index(centre), 0].float().cpu().numpy()
    target = preds["target"][:, 0].permute(0, 2, 3, 1).float().cpu().numpy()
    warped = preds.get("warped")
    if warped is not None:
        warped = warped[:, 0].permute(0, 2, 3, 1).float().cpu().numpy()
    plot_samples(target, disp, warped, path)
