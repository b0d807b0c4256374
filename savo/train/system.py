"""One interface for the two kinds of model (their configuration: savo.train.config).

Every preset builds a :class:`SavoSystem` of its kind (``savo.train.kinds.make_system``):
:class:`~savo.train.sequential.SequentialSystem` (flow code → LSTM → DispNet, pairwise PoseNet; every
preset but ``sfmlearner``) or :class:`~savo.train.snippet.SnippetSystem` (single-image DispNet,
SfMLearner's snippet PoseExpNet). Callers use only the interface: ``losses`` (the loss of a batch,
:mod:`savo.train.losses`), ``critic_loss``, ``generator_parameters``, ``after_critic_step`` (WGAN's
clipping), and for inference ``init_state`` / ``predict_step`` (one frame), ``predict_stream``,
``first_frame_disparity`` and ``history_frames``. ``losses`` never puts gradients into the critic;
``critic_loss`` uses the detached predictions of the same :class:`StepOutput`.

Conventions (docs/conventions.md): images B×3×H×W in [0, 1]; ``T_src_tgt`` maps target-camera points
into the source camera (``T_w_c[t] = T_w_c[t−1] @ T_{t−1,t}``); disparity = 1/depth (network scale).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Iterable, Iterator, List, Optional, Tuple

import torch
import torch.nn as nn

from savo.errors import ConfigError
from savo.train import losses as L
from savo.train.config import LossWeights, ModelConfig, resolve_model_config
from savo.train.models import PatchGAN, WGANCritic
from savo.train.presets import Preset, get_preset


@dataclass
class StepOutput:
    """What ``system.losses`` returns: the weighted total, every term (detached) and the predictions."""

    total: torch.Tensor
    terms: Dict[str, torch.Tensor]
    preds: Dict[str, Any] = field(default_factory=dict)


@dataclass
class StreamPrediction:
    """One pass over a stream of N frames (CPU, float32).

    ``T_src_tgt``: B×(N−1)×4×4, step t−1 → t is ``T_{t−1,t}``; ``disp``: B×N×H×W
    disparity of every frame at the network's size, or None when not asked for.
    """

    T_src_tgt: torch.Tensor
    disp: Optional[torch.Tensor]


Frames = Iterable[Tuple[torch.Tensor, Optional[torch.Tensor]]]

class SavoSystem(nn.Module):
    """Every network of one preset: DispNet, PoseNet, the motion-context networks and the discriminator.

    :func:`savo.train.kinds.make_system` builds the subclass of a preset's kind.
    ``generator_parameters()`` are the depth, pose,
    flow-encoder and LSTM weights (one optimiser); ``discriminator`` is the
    critic (its own optimiser) or None. ``flow_encoder`` and ``sequence`` (the
    LSTM) are None where the preset has none; ``context_dim`` is the size of the
    motion code DispNet takes (0: none).
    """

    #: Keys a training batch must hold (savo.train.data serves rgb, flow and K).
    required_inputs: Tuple[str, ...] = ("rgb", "K")

    def __init__(self, preset: "str | Preset", model_cfg: Optional[ModelConfig] = None) -> None:
        super().__init__()
        self.preset = get_preset(preset)
        self.cfg = resolve_model_config(self.preset, model_cfg or ModelConfig())
        self.flow_encoder: Optional[nn.Module] = None
        self.sequence: Optional[nn.Module] = None
        self.context_dim = 0
        self.build_networks()
        self.discriminator: Optional[nn.Module] = None
        critic_width = self.cfg.width_mult * self.cfg.critic_width
        if self.preset.gan == "wgan":
            self.discriminator = WGANCritic(critic_width, self.cfg.critic_norm)
        elif self.preset.gan == "patchgan":
            self.discriminator = PatchGAN(critic_width)

    # ----------------------------------------------------------------- what each kind provides
    def build_networks(self) -> None:
        """Create ``disp_net``, ``pose_net`` (and the motion-context networks) in registration order."""
        raise NotImplementedError

    def check_inputs(self, batch: Dict[str, torch.Tensor], b: int, n: int, h: int, w: int) -> None:
        """Kind-specific checks of a batch of ``b`` windows of ``n`` frames of H×W (ConfigError)."""

    def terms_and_preds(self, batch: Dict[str, torch.Tensor], weights: LossWeights, all_disps: bool
                        ) -> Tuple[Dict[str, torch.Tensor], Dict[str, Any]]:
        """The unweighted view-synthesis terms and the predictions of a checked batch (see :meth:`losses`)."""
        raise NotImplementedError

    @property
    def history_frames(self) -> int:
        """How many earlier frames the depth of a frame depends on (0: each frame alone)."""
        return 0

    def predict_step(self, prev_rgb: Optional[torch.Tensor], rgb: torch.Tensor, flow: Optional[torch.Tensor],
                     state: Dict[str, Any]) -> Tuple[torch.Tensor, torch.Tensor, Dict[str, Any]]:
        """One frame of streaming inference: ``(disp B×1×H×W, T_src_tgt B×4×4, state)``.

        ``prev_rgb`` (B×3×H×W) and ``flow`` (B×2×H×W, from prev to this frame) are
        None for the first frame, which returns the identity. ``T_src_tgt`` maps
        this frame's camera into the previous one: ``T_w_c[t] = T_w_c[t−1] @ T``.
        Call ``system.eval()`` first.
        """
        raise NotImplementedError

    def first_frame_disparity(self, rgb: torch.Tensor) -> torch.Tensor:
        """Disparity B×1×H×W of images seen as the first frame of a stream (no motion context)."""
        raise NotImplementedError

    # ----------------------------------------------------------------- shared
    def generator_parameters(self) -> List[nn.Parameter]:
        """Parameters of every network except the discriminator."""
        disc = {id(p) for p in self.discriminator.parameters()} if self.discriminator is not None else set()
        return [p for p in self.parameters() if id(p) not in disc]

    def after_critic_step(self, weights: LossWeights) -> None:
        """Clip the WGAN critic's weights (call after each critic optimiser step; no-op otherwise)."""
        if self.preset.gan == "wgan" and weights.gradient_penalty == 0 and self.discriminator is not None:
            L.clip_weights(self.discriminator, weights.wgan_clip)

    def init_state(self) -> Dict[str, Any]:
        """A fresh streaming state (empty; filled by ``predict_step``)."""
        return {}

    @torch.no_grad()
    def predict_stream(self, frames: Frames, want_depth: bool = False, batch: int = 1) -> StreamPrediction:
        """Run a whole stream of ``(rgb B×3×H×W, flow into it B×2×H×W or None)`` frames in order.

        ``batch``: frames per network pass where the networks allow it (the result does not
        depend on it beyond float rounding; both kinds override this). The default carries
        ``predict_step``'s state from frame to frame.
        """
        return stream_by_steps(self, frames, want_depth)

    def check_batch(self, batch: Dict[str, torch.Tensor]) -> None:
        """ConfigError naming the first key or shape of ``batch`` that this system cannot take."""
        for key in self.required_inputs:
            if key not in batch:
                raise ConfigError(f"the training batch has no {key!r}; it needs {', '.join(self.required_inputs)} "
                                  "(savo.train.data).")
        b, n, c, h, w = batch["rgb"].shape
        if c != 3 or n < 2:
            raise ConfigError(f"batch['rgb'] must be B×L×3×H×W with L ≥ 2, got {tuple(batch['rgb'].shape)}.")
        self.check_inputs(batch, b, n, h, w)
        if tuple(batch["K"].shape) != (b, 3, 3):
            raise ConfigError(f"batch['K'] must be B×3×3 = {(b, 3, 3)}, got {tuple(batch['K'].shape)}.")

    def losses(self, batch: Dict[str, torch.Tensor], weights: Optional[LossWeights] = None,
               all_disps: bool = False) -> StepOutput:
        """Run the networks on a batch: the weighted total (:func:`savo.train.losses.total_loss`), every term
        and the predictions.

        batch: ``{"rgb": B×L×3×H×W [0,1], "flow": B×(L−1)×2×H×W px, "K": B×3×3}`` (flow unused by
        ``sfmlearner``). Terms: photometric, mask_reg, smooth, and trajectory / gan / cycle where the
        preset or weights turn them on; all detached, ``total`` carries the graph.
        ``preds["disp"]`` is B×F×1×H×W for the frames ``preds["disp_frames"]``: the targets only, since
        the loss uses no other (the sequential presets: frames 1..L−1, and frame 0 too when the cycle term
        is on; ``sfmlearner``: the centre frame), unless ``all_disps`` asks for every frame (the others
        computed without gradients, for pictures and tests).
        ``preds["target_frames"]`` names the window frame of each target (``preds["target"]`` B×T×3×H×W).
        The discriminator gets no gradient here (it is frozen while its term is built).
        """
        weights = weights or LossWeights()
        self.check_batch(batch)
        terms, preds = self.terms_and_preds(batch, weights, all_disps)
        if self.discriminator is not None and weights.gan > 0:  # w_gan = 0: no adversarial term at all
            terms["gan"] = L.generator_gan_term(self.discriminator, self.preset.gan, preds, weights)
        total = L.total_loss(terms, weights)
        out_terms = {k: v.detach() for k, v in terms.items()}
        out_terms["total"] = total.detach()
        return StepOutput(total=total, terms=out_terms, preds=preds)

    def critic_loss(self, batch: Dict[str, torch.Tensor], out: StepOutput,
                    weights: Optional[LossWeights] = None) -> torch.Tensor:
        """The discriminator's loss for its own step on the detached predictions of ``out``
        (:func:`savo.train.losses.discriminator_loss`)."""
        weights = weights or LossWeights()
        if self.discriminator is None:
            raise ConfigError(f"preset {self.preset.name!r} has no discriminator; critic_loss needs a GAN preset.")
        return L.discriminator_loss(self.discriminator, self.preset.gan, out.preds, weights)


def chunks(frames: Frames, size: int) -> Iterator[List[Tuple[torch.Tensor, Optional[torch.Tensor]]]]:
    """Consecutive lists of ``size`` frames of a stream (the last one shorter); ValueError for size < 1."""
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise ValueError(f"batch must be a positive integer, got {size!r}")
    chunk: List[Tuple[torch.Tensor, Optional[torch.Tensor]]] = []
    for frame in frames:
        chunk.append(frame)
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def stream_by_steps(system: Any, frames: Frames, want_depth: bool = False) -> StreamPrediction:
    """A stream run frame by frame through ``system.predict_step``, its state carried along."""
    state, prev, steps, disps = system.init_state(), None, [], []
    for rgb, flow in frames:
        disp, T, state = system.predict_step(prev, rgb, flow, state)
        if prev is not None:
            steps.append(T.float().cpu())
        if want_depth:
            disps.append(disp[:, 0].float().cpu())
        prev = rgb
    if prev is None:
        raise ValueError("predict_stream needs at least one frame")
    T_all = torch.stack(steps, 1) if steps else torch.zeros(prev.shape[0], 0, 4, 4)
    return StreamPrediction(T_all, torch.stack(disps, 1) if want_depth else None)
