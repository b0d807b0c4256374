"""The training loop of ``savo train``: :class:`Trainer`, and :func:`train`, its entry point.

:func:`train` takes a validated :class:`~savo.train.config.TrainConfig` and
writes the run folder::

    <out>/config.json          the run description (savo.train.builders)
    <out>/config_history.json  every description the run was trained with, in order (savo.train.history)
    <out>/metrics.csv          step, one column per loss term, val_* columns, lr
    <out>/checkpoints/last.pt  every ckpt_every steps and at the end (durable: the previous one stays until the
                               new one is on disk)
    <out>/checkpoints/best.pt  lowest validation total without the adversarial term (:func:`selection_loss`;
                               the training total's when there is no val split)
    <out>/loss_curves.png, <out>/samples.png, <out>/tb/ (TensorBoard: see TrainConfig.tensorboard)

One step (:meth:`Trainer.train_step`): the generator (flow encoder, LSTM,
DispNet, PoseNet) takes an Adam step on ``system.losses(...).total``; then,
for GAN presets, the critic takes ``critic_steps`` steps on ``critic_loss``
with the generator's predictions detached (:meth:`Trainer.critic_step`;
RMSprop with weight clipping for WGAN, Adam for PatchGAN, unless
``critic_optimizer`` says otherwise). With ``w_gan=0`` a GAN preset runs no
adversarial part at all: no generator GAN term, no critic step (the
discriminator keeps its initial weights). The batch order depends only on (seed,
step): epoch ``e`` is a permutation seeded by ``seed + e``, and a resumed run
(:meth:`Trainer.resume`) skips the batches of the current epoch it already
used, then restores every RNG state, so its losses continue the uninterrupted
curve. Everything a checkpoint holds is :meth:`Trainer.state_dict` (the schema:
:mod:`savo.train.checkpoint`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import numpy as np
import torch

from savo.errors import CheckpointError, ConfigError, SavoError, file_error
from savo.prep.manifest import prep_record, read_manifest
from savo.train import builders
from savo.train.checkpoint import Keys, load_checkpoint, rng_state, save_checkpoint, set_rng_state
from savo.train.config import LossWeights, TrainConfig
from savo.train.data import Augment, ShardWindows, WindowSampler, available_splits, collate_windows, served
from savo.train.distributed import (DistContext, all_true, average_gradients, broadcast_buffers,
                                    broadcast_module, broadcast_object, cleanup, mean_values, setup)
from savo.train.ema import WeightAverage
from savo.train.history import HISTORY, record_configuration
from savo.train.logs import MetricsLog, TensorBoardLog, plot_loss_curves, plot_samples, summary_writer_class
from savo.train.progress import TrainingBar
from savo.train.system import StepOutput


class NonFiniteLossError(SavoError):
    """A loss term became NaN or infinite during training."""


@dataclass
class TrainResult:
    """What a run produced. ``steps`` is the step reached, ``first_step`` the one this call started from
    (0, or the resumed checkpoint's); ``system`` is the trained module (in memory, on its device; with
    ``ema`` it holds the averaged weights)."""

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
    first_step: int = 0
    system: Any = field(default=None, repr=False)
    rank: int = 0
    notes: Tuple[str, ...] = ()          # sentences for the summary (e.g. no TensorBoard logs, and why)

    @property
    def steps_run(self) -> int:
        """Generator steps this call ran (``steps − first_step``)."""
        return self.steps - self.first_step

    def __str__(self) -> str:
        if self.rank != 0:  # under torchrun only rank 0 reports
            return ""
        losses = ", ".join(f"{k} {v:.4g}" for k, v in self.last.items() if k != "lr")
        ran = (f"for {self.steps} steps" if self.first_step == 0 else
               f"for {self.steps_run} more steps (resumed at step {self.first_step}, now at {self.steps})")
        lines = [f"Trained {self.preset} {ran} in {self.seconds:.1f} s "
                 f"({self.steps_per_s:.2f} steps/s) into {self.out}.",
                 f"Last logged losses: {losses or 'none'}."]
        if self.best_val is not None:
            lines.append(f"Best validation loss (without the adversarial term) {self.best_val:.4g}: "
                         f"{self.best_checkpoint}.")
        if self.skipped:
            lines.append(f"Skipped {self.skipped} batches with non-finite losses.")
        lines.append(f"Checkpoint: {self.last_checkpoint}; metrics: {self.out / 'metrics.csv'}.")
        lines.extend(self.notes)
        return "\n".join(lines)


@dataclass
class LoopState:
    """Where a run is: the step, log accumulators since the last metrics row, the best watched loss, skipped batches.

    Everything but ``step`` is the checkpoint's ``loop`` entry (``step`` has its own key).
    """

    step: int = 0
    sums: Dict[str, float] = field(default_factory=dict)
    count: int = 0
    best: float = math.inf
    skipped: int = 0

    def state_dict(self) -> Dict[str, Any]:
        return {"sums": dict(self.sums), "count": self.count, "best": self.best, "skipped": self.skipped}

    def load_state_dict(self, step: int, loop: Dict[str, Any]) -> None:
        self.step = int(step)
        self.sums, self.count = dict(loop["sums"]), int(loop["count"])
        self.best, self.skipped = float(loop["best"]), int(loop["skipped"])

    def take_means(self) -> Dict[str, float]:
        """The mean of each logged value since the last row; the accumulators start again."""
        means = {k: v / self.count for k, v in self.sums.items()} if self.count else {}
        self.sums, self.count = {}, 0
        return means


def selection_loss(values: Dict[str, float], weights: LossWeights, prefix: str = "") -> Optional[float]:
    """The loss that picks ``best.pt``: ``total`` minus the weighted adversarial term, or None without ``total``.

    The generator's GAN term is measured against the critic of the moment, which learns as well, so its
    value is not comparable from one step to the next (it rises as the critic gets better while the views
    improve); every other term has a fixed meaning. ``prefix`` is ``"val_"`` for validation values.
    """
    total = values.get(prefix + "total")
    if total is None:
        return None
    return float(total) - weights.gan * float(values.get(prefix + "gan", 0.0))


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


def detached_output(out: StepOutput) -> StepOutput:
    """``out`` with its loss, terms and predictions detached from the generator's graph (what the critic sees)."""
    preds = {k: (v.detach() if torch.is_tensor(v) else v) for k, v in out.preds.items()}
    terms = {k: v.detach() for k, v in out.terms.items()}
    return dataclasses.replace(out, total=out.total.detach(), terms=terms, preds=preds)


class Trainer:
    """One training run of ``config`` in this process (``ctx``: its rank among torchrun's processes).

    Built in this order, each step a method: the run folder is checked
    (:meth:`_check_run_folder`), the data opened (:meth:`_open_data`), the
    system, loss weights, optimisers and schedules built (:meth:`_build`).
    Then :meth:`resume` (when asked) restores a checkpoint and :meth:`run`
    trains to the last step. Options are grouped in TrainConfig by purpose
    (data, model, loss, optimisation, schedule, runtime; docs/train.md).
    """

    def __init__(self, config: TrainConfig, ctx: DistContext, progress: bool = True) -> None:
        self.config = config
        self.ctx = ctx
        self.device = ctx.device
        self.progress = progress
        self.out = Path(config.out)
        self.ckpt_dir = self.out / "checkpoints"
        self.state = LoopState()
        self.first_step = 0
        self._resumed_rng: Optional[Dict[str, Any]] = None
        self.writer_class: Optional[type] = None  # TensorBoard's SummaryWriter (rank 0, when logs are written)
        self.notes: Tuple[str, ...] = ()
        self._check_run_folder()
        self._open_data()
        self.description = builders.run_description(config, self.size, prep_record(self.manifest))
        self._build()

    # ------------------------------------------------------------------ set-up
    def _check_run_folder(self) -> None:
        """Rank 0 checks TensorBoard (``config.tensorboard``) and that ``out`` is writable and holds no other run;
        every rank stops if not."""
        problem: Optional[SavoError] = None
        if self.ctx.is_main:
            try:
                self.writer_class, tb_note = summary_writer_class(self.config.tensorboard)
                self.notes = (tb_note,) if tb_note else ()
                check_writable(self.out)
                if not self.config.resume and (self.ckpt_dir / "last.pt").exists():
                    raise file_error(self.out, "already holds a training run",
                                     fix="pass --resume to continue it, --overwrite to start over, or choose "
                                         "another --out", cls=ConfigError)
                self._remove_leftovers()
            except SavoError as exc:
                problem = exc
        problem = broadcast_object(problem, self.ctx)  # every rank stops, not only the one that writes
        if problem is not None:
            raise problem

    def _remove_leftovers(self) -> None:
        """Delete the temporary files of checkpoints and configurations whose writer was killed before its rename."""
        from savo.util.atomic import leftovers

        finals = [self.ckpt_dir / "last.pt", self.ckpt_dir / "best.pt", self.out / "config.json",
                  self.out / HISTORY]
        for path in (p for final in finals for p in leftovers(final)):
            path.unlink(missing_ok=True)

    def _open_data(self) -> None:
        """The shard set's manifest (read once: the windows and the run description come from it), the training
        windows (this rank's share) and validation windows; errors here come before training."""
        config = self.config
        data = Path(config.data)
        self.manifest = read_manifest(data)
        augment = Augment(flip=config.flip, jitter=config.jitter, max_scale=config.max_scale)
        self.train_set = ShardWindows(data, config.train_split, config.seq_len, augment=augment,
                                      size=config.size, seed=config.seed, manifest=self.manifest)
        self.size = self.train_set.size
        self.val_set: Optional[ShardWindows] = None
        if config.val_split and config.val_split in available_splits(data, self.manifest):
            try:
                self.val_set = ShardWindows(data, config.val_split, config.seq_len, size=self.size,
                                            manifest=self.manifest)
            except SavoError:  # validation drives shorter than seq_len: no validation
                self.val_set = None
        self.sampler = WindowSampler(len(self.train_set), seed=config.seed, rank=self.ctx.rank,
                                     world_size=self.ctx.world_size)
        self.steps_per_epoch = self.sampler.per_rank() // config.batch_size
        if self.steps_per_epoch < 1:
            raise ConfigError(f"--batch-size {config.batch_size} is larger than the {self.sampler.per_rank()} "
                              f"training windows per process of {config.data}; lower --batch-size or --seq-len.")
        self.total_steps = config.epochs * self.steps_per_epoch if config.epochs else config.steps

    def _build(self) -> None:
        """System (seeded), loss weights, optimisers, schedules and mixed precision, from the description."""
        config = self.config
        builders.seed_everything(config.seed)
        self.system = self._build_model()
        self.weights = builders.loss_weights_from(self.description)
        self.gen_params = [p for p in self.system.generator_parameters() if p.requires_grad]
        self.gen_opt = builders.make_generator_optimizer(config, self.gen_params)
        critic = self.system.discriminator
        self.critic_params = list(critic.parameters()) if critic is not None else []
        self.critic_opt = (builders.make_critic_optimizer(config, self.system.preset.gan, self.critic_params)
                           if critic is not None else None)
        self.gen_sched = builders.make_scheduler(config, self.gen_opt, self.total_steps)
        self.critic_sched = (builders.make_scheduler(config, self.critic_opt, self.total_steps)
                             if self.critic_opt is not None else None)
        self.ema = WeightAverage(self.system, config.ema) if config.ema > 0 else None
        self.use_amp = config.amp and self.device.type == "cuda"
        self.amp_dtype = torch.bfloat16 if self.use_amp and torch.cuda.is_bf16_supported() else torch.float16
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.use_amp and self.amp_dtype == torch.float16)

    def _build_model(self) -> torch.nn.Module:
        """The system of the run description, on this process's device; compiled in place with ``compile``."""
        system = builders.build_system(self.description).to(self.device)
        if self.config.compile:
            builders.compile_system(system, self.device)
        return system

    def _autocast(self):
        return torch.autocast(device_type=self.device.type, dtype=self.amp_dtype, enabled=self.use_amp)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> Dict[str, Any]:
        """Everything a checkpoint holds (savo.train.checkpoint): models, optimisers, schedules, RNG, loop."""
        data: Dict[str, Any] = {
            Keys.CONFIG: json.dumps(self.description), Keys.PRESET: self.system.preset.name,
            Keys.SIZE: list(self.size), Keys.STEP: self.state.step, Keys.MODELS: self.system.state_dict(),
            Keys.OPTIMIZERS: {Keys.GENERATOR: self.gen_opt.state_dict()},
            Keys.SCHEDULERS: {Keys.GENERATOR: self.gen_sched.state_dict()},
            Keys.SCALER: self.scaler.state_dict(), Keys.RNG: rng_state(), Keys.LOOP: self.state.state_dict()}
        if self.critic_opt is not None:
            data[Keys.OPTIMIZERS][Keys.CRITIC] = self.critic_opt.state_dict()
            data[Keys.SCHEDULERS][Keys.CRITIC] = self.critic_sched.state_dict()
        if self.ema is not None:
            data[Keys.EMA] = self.ema.state_dict()
        return data

    def load_state_dict(self, data: Dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` saved, except the RNG states (restored when the loop starts)."""
        self.system.load_state_dict(data[Keys.MODELS])
        if self.ema is not None:  # a run that starts averaging on resume starts from the saved weights
            self.ema.load_state_dict(data.get(Keys.EMA, data[Keys.MODELS]))
        self.gen_opt.load_state_dict(data[Keys.OPTIMIZERS][Keys.GENERATOR])
        builders.resume_scheduler(self.gen_sched, data[Keys.SCHEDULERS][Keys.GENERATOR]["last_epoch"])
        if self.critic_opt is not None:
            self.critic_opt.load_state_dict(data[Keys.OPTIMIZERS][Keys.CRITIC])
            builders.resume_scheduler(self.critic_sched, data[Keys.SCHEDULERS][Keys.CRITIC]["last_epoch"])
        if Keys.SCALER in data:
            self.scaler.load_state_dict(data[Keys.SCALER])
        self.state.load_state_dict(data[Keys.STEP], data[Keys.LOOP])
        self._resumed_rng = data[Keys.RNG]

    def resume(self) -> bool:
        """Continue from ``checkpoints/last.pt`` when ``config.resume`` and it exists; True if it did.

        The checkpoint must be of this preset, image size and network options
        (CheckpointError naming the option to pass otherwise). The best watched
        loss so far is the one ``best.pt`` was saved with (it may be later than
        last.pt). A run stopped before its first checkpoint restarts from step 0.
        """
        path = self.ckpt_dir / "last.pt"
        if not (self.config.resume and path.exists()):
            return False
        data = load_checkpoint(path)
        self._check_compatible(path, data)
        self.load_state_dict(data)
        best = self.ckpt_dir / "best.pt"
        if best.exists():
            try:
                self.state.best = float(load_checkpoint(best)[Keys.LOOP]["best"])
            except CheckpointError:
                raise file_error(best, "is not a readable savo checkpoint, so the best validation loss so far is "
                                 "unknown", fix="delete it to resume without it (the next better validation writes "
                                 "it again)", cls=CheckpointError) from None
        self.first_step = self.state.step
        return True

    def _check_compatible(self, path: Path, data: Dict[str, Any]) -> None:
        preset, size = self.system.preset.name, self.size
        saved_preset, saved_size = data[Keys.PRESET], data[Keys.SIZE]
        if saved_preset != preset:
            raise file_error(path, f"is a checkpoint of preset {saved_preset!r}, not {preset!r}",
                             fix=f"resume with --ablation {saved_preset} or start a new --out", cls=CheckpointError)
        if list(saved_size) != list(size):
            raise file_error(path, f"was trained at {saved_size[0]}x{saved_size[1]}, not {size[0]}x{size[1]}",
                             fix=f"resume with --size {saved_size[0]}x{saved_size[1]} or start a new --out",
                             cls=CheckpointError)
        saved = json.loads(data[Keys.CONFIG])
        if saved["model_config"] != self.description["model_config"]:
            raise file_error(path, f"was trained with other network options ({saved['model_config']})",
                             fix="resume with the same --width-mult and model.* options or start a new --out",
                             cls=CheckpointError)

    def save(self, name: str) -> Path:
        """Write ``checkpoints/<name>`` (atomic) from :meth:`state_dict`; return its path."""
        return save_checkpoint(self.ckpt_dir / name, self.state_dict())

    # ------------------------------------------------------------------ one step
    def train_step(self, batch: Dict[str, torch.Tensor]) -> Optional[Dict[str, float]]:
        """One generator step (and the critic's) on ``batch``; the logged values, or None for a skipped batch.

        A NaN or infinite loss term (on any rank) raises NonFiniteLossError, or with
        ``skip_nonfinite`` skips the batch (no update, counted in ``state.skipped``).
        """
        self.state.step += 1
        batch = _to_device(batch, self.device)
        try:
            with self._autocast():
                res = self.system.losses(batch, self.weights)
        except Exception as exc:  # with --compile the networks are compiled on their first call
            if self.config.compile and builders.is_compile_error(exc):
                raise builders.compile_failure(exc) from exc
            raise
        values = {**{k: v for k, v in res.terms.items() if k != "total"}, "total": res.total}
        bad = [k for k, v in values.items() if not torch.isfinite(v.detach()).all()]
        logged: Optional[Dict[str, float]] = None
        if not all_true(not bad, self.ctx):
            if not self.config.skip_nonfinite:
                what = (f"loss term {bad[0]!r} is {float(values[bad[0]]):.3g}" if bad
                        else "a loss term is non-finite on another process")
                raise NonFiniteLossError(f"Step {self.state.step}: {what} (run {self.out}); lower --lr, set "
                                         "--grad-clip, or pass --skip-nonfinite to skip such batches.")
            self.state.skipped += 1
            self.gen_opt.zero_grad(set_to_none=True)
        else:
            self.gen_opt.zero_grad(set_to_none=True)
            self.scaler.scale(res.total).backward()
            average_gradients(self.gen_params, self.ctx)
            if self.config.grad_clip > 0:
                self.scaler.unscale_(self.gen_opt)
                torch.nn.utils.clip_grad_norm_(self.gen_params, self.config.grad_clip)
            self.scaler.step(self.gen_opt)
            self.scaler.update()
            order = ["total"] + [k for k in values if k != "total"]
            logged = {k: float(values[k].detach()) for k in order}
            if self.critic_opt is not None and self.weights.gan > 0:  # w_gan = 0: the critic rests
                logged["critic"] = self.critic_step(batch, res)
            if self.ema is not None:
                self.ema.update(self.state.step)
            for k, v in logged.items():
                self.state.sums[k] = self.state.sums.get(k, 0.0) + v
            self.state.count += 1
        del res, values
        broadcast_buffers(self.system, self.ctx)
        self.gen_sched.step()
        return logged

    def critic_step(self, batch: Dict[str, torch.Tensor], out: StepOutput) -> float:
        """``critic_steps`` updates of the discriminator on the detached predictions ``out``; the last loss."""
        value = 0.0
        detached = detached_output(out)
        for _ in range(self.config.critic_steps):
            self.critic_opt.zero_grad(set_to_none=True)
            with self._autocast():
                c_loss = self.system.critic_loss(batch, detached, self.weights)
            c_loss.backward()
            average_gradients(self.critic_params, self.ctx)
            self.critic_opt.step()
            self.system.after_critic_step(self.weights)  # WGAN weight clipping (LossWeights.wgan_clip)
            value = float(c_loss.detach())
        self.critic_sched.step()
        return value

    def validate(self) -> Dict[str, float]:
        """Mean of every loss term over up to ``val_batches`` validation batches, as ``val_*`` (empty: no val split)."""
        if self.val_set is None:
            return {}
        with self._averaged():
            return self._validate()

    def _averaged(self):
        """The weights that are evaluated: the moving average with ``ema``, else the trained ones."""
        return self.ema.applied() if self.ema is not None else nullcontext()

    def _validate(self) -> Dict[str, float]:
        self.system.eval()
        sums: Dict[str, float] = {}
        n = 0
        val_loader = torch.utils.data.DataLoader(self.val_set, batch_size=self.config.batch_size, shuffle=False,
                                                 num_workers=0, collate_fn=collate_windows)
        with torch.no_grad():
            for i, batch in enumerate(val_loader):
                if i >= self.config.val_batches:
                    break
                with self._autocast():
                    res = self.system.losses(_to_device(batch, self.device), self.weights)
                for k, v in {"total": res.total, **res.terms}.items():
                    sums[k] = sums.get(k, 0.0) + float(v)
                n += 1
        self.system.train()
        return {f"val_{k}": v / n for k, v in sums.items()} if n else {}

    # ------------------------------------------------------------------ the loop
    def run(self) -> TrainResult:
        """Train from the current step to the last one; write logs, checkpoints and pictures (rank 0)."""
        config, ctx = self.config, self.ctx
        if ctx.is_main:
            self._warn_about_losses()
        broadcast_module(self.system, ctx)
        resumed = self._resumed_rng is not None
        if ctx.is_main:
            record_configuration(self.out, self.description, self.state.step)  # config.json and its history
            self.metrics = MetricsLog(self.out / "metrics.csv", resume_step=self.state.step if resumed else None)
            self.metrics.flush()
            self.tb = TensorBoardLog(self.out / "tb", purge_step=self.state.step + 1 if resumed else None,
                                     writer_class=self.writer_class)
        loader = torch.utils.data.DataLoader(self.train_set, batch_size=config.batch_size, sampler=self.sampler,
                                             drop_last=True, num_workers=config.workers,
                                             collate_fn=collate_windows, pin_memory=self.device.type == "cuda",
                                             generator=torch.Generator().manual_seed(config.seed))
        if resumed:
            set_rng_state(self._resumed_rng)
        self.system.train()
        self.last_row: Dict[str, float] = {}
        self.best_path: Optional[Path] = self.ckpt_dir / "best.pt" if (self.ckpt_dir / "best.pt").exists() else None
        self.last_path: Optional[Path] = None
        self._t0 = time.perf_counter()
        self._bar = TrainingBar(f"train {self.system.preset.name}", self.total_steps, self.state.step,
                                config.max_seconds, enabled=self.progress and ctx.is_main)
        try:
            while self.state.step < self.total_steps:
                epoch, done = divmod(self.state.step, self.steps_per_epoch)
                self.sampler.set_epoch(epoch, skip=done * config.batch_size)
                for batch in served(loader):
                    self.train_step(batch)
                    self._end_of_step()
                    step = self.state.step
                    if step >= self.total_steps or step % self.steps_per_epoch == 0:
                        break
        finally:
            self._bar.close()
        return self._finish(time.perf_counter() - self._t0)

    def _warn_about_losses(self) -> None:
        """Warn (:class:`savo.errors.SavoWarning`) at the start of training about loss weights that cannot
        learn (:func:`savo.train.config.loss_warnings`), and keep each sentence in the summary's notes."""
        import warnings

        from savo.errors import SavoWarning
        from savo.train.config import loss_warnings

        found = loss_warnings(self.weights, self.system.cfg, self.system.preset.gan)
        for sentence in found:
            warnings.warn(f"{self.out}: {sentence}", SavoWarning, stacklevel=2)
        self.notes = tuple(self.notes) + tuple(f"Warning: {s}" for s in found)

    def _end_of_step(self) -> None:
        """After a step: the time budget, the metrics row, validation and best.pt, last.pt."""
        config, ctx, step = self.config, self.ctx, self.state.step
        if config.max_seconds is not None and step < self.total_steps:  # the budget: this step is the last
            spent = time.perf_counter() - self._t0 >= config.max_seconds
            if not all_true(not spent, ctx):  # every rank stops at the same step
                self.total_steps = step
        last = step == self.total_steps
        row: Dict[str, float] = {}
        if step % config.log_every == 0 or last:
            row = mean_values(self.state.take_means(), ctx)
            row["lr"] = self.gen_opt.param_groups[0]["lr"]
        if step % config.val_every == 0 or last:
            val = self.validate() if ctx.is_main else {}
            row.update(val)
            watched = selection_loss(val, self.weights, "val_")
            if watched is None and self.val_set is None:
                watched = selection_loss(row, self.weights)
            if ctx.is_main and watched is not None and watched < self.state.best:
                self.state.best = watched
                self.best_path = self.save("best.pt")
        if ctx.is_main and row:
            self.log(row)
        if ctx.is_main and (step % config.ckpt_every == 0 or last):
            self.last_path = self.save("last.pt")
        self._bar.update(step)

    def log(self, row: Dict[str, float]) -> None:
        """Write a metrics row of the current step to metrics.csv, TensorBoard and the progress bar (rank 0)."""
        step = self.state.step
        self.metrics.log(step, row)
        self.metrics.flush()
        self.tb.log(step, row)
        self.last_row.update({k: v for k, v in row.items() if not k.startswith("val_")})
        self._bar.losses({k: v for k, v in row.items() if k in ("total", "critic", "val_total")})

    def _finish(self, seconds: float) -> TrainResult:
        """Close the logs, draw loss_curves.png and samples.png (rank 0), and say what the run produced."""
        if self.ctx.is_main:
            self.tb.close()
            plot_loss_curves(self.metrics.rows, self.out / "loss_curves.png")
            self._sample_picture(self.out / "samples.png")
        if self.ema is not None:  # what the run hands back is what its checkpoints evaluate
            self.system.load_state_dict(self.ema.state_dict())
        ran = self.state.step - self.first_step
        best = self.state.best
        return TrainResult(out=self.out, preset=self.system.preset.name, steps=self.state.step, last=self.last_row,
                           best_val=best if math.isfinite(best) and self.val_set is not None else None,
                           last_checkpoint=self.last_path or (self.ckpt_dir / "last.pt"),
                           best_checkpoint=self.best_path, skipped=self.state.skipped, seconds=seconds,
                           steps_per_s=ran / seconds if seconds > 0 else 0.0, first_step=self.first_step,
                           system=self.system, rank=self.ctx.rank, notes=self.notes)

    def _sample_picture(self, path: Path, count: int = 4) -> None:
        """samples.png: the first target frame of a few windows, its disparity, the source warped into it, the error."""
        dataset = self.val_set or self.train_set
        items = [dataset[i] for i in np.linspace(0, len(dataset) - 1, min(count, len(dataset))).astype(int)]
        batch = _to_device(collate_windows(items), self.device)
        was_training = self.system.training
        self.system.eval()
        with torch.no_grad(), self._averaged():
            preds = self.system.losses(batch, self.weights).preds
        self.system.train(was_training)
        frame = preds["target_frames"][0]
        disp = preds["disp"][:, preds["disp_frames"].index(frame), 0].float().cpu().numpy()
        target = preds["target"][:, 0].permute(0, 2, 3, 1).float().cpu().numpy()
        warped = preds.get("warped")
        if warped is not None:
            warped = warped[:, 0].permute(0, 2, 3, 1).float().cpu().numpy()
        plot_samples(target, disp, warped, path)


def train(config: TrainConfig, progress: bool = True) -> TrainResult:
    """Train the preset of ``config`` on its shard set; see the module docstring for the outputs.

    ``config.threads`` (when set) is applied first (:func:`savo.util.runtime.set_threads`); ``savo train``
    sets all cores when it is not.
    """
    config.validate()
    if config.threads is not None:
        from savo.util.runtime import set_threads

        set_threads(config.threads)
    ctx = setup(config.device)
    try:
        trainer = Trainer(config, ctx, progress)
        trainer.resume()
        return trainer.run()
    finally:
        cleanup(ctx)
