"""The sequential model (every preset but ``sfmlearner``): flow code → LSTM → DispNet, pairwise PoseNet.

Pairing (a window of L frames, L−1 flows; flow t−1 goes from frame t−1 to frame t): frame t's context is
the LSTM state after the codes of flows 0..t−1, frame 0's the zero state (without the LSTM, ``flow-wgan``,
the code of flow t−1 itself). Every frame t ≥ 1 is a target warped from frame t−1 through
``PoseNet(frame t−1, frame t, disp t) → T_{t−1,t}`` (= ``T_src_tgt``), with the explainability mask on
frame t (frame 0 is no target: DispNet runs on it only for the cycle term or pictures);
``LossWeights.pair_warp = "both"`` also warps frame t from frame t+1, ``LossWeights.pair_span = k`` also
from frames up to k steps away through the composed poses, ``LossWeights.pair_reduce = "min"`` scores each
pixel by its lowest error over those pairs. ``LossWeights.context_frames = c`` ≥ 1 leaves frames 0..c−1
to the contexts: the loss sees frames c−1..L−1 as that pairing sees a window (frame c−1 a source only, never
a target). The trajectory term compares, for each interval k of ``LossWeights.intervals``,
``PoseNet(t−k, t, disp t)`` with the composition of the k steps (docs/model.md, docs/design-decisions.md).

Streaming (:meth:`SequentialSystem.predict_step`, :meth:`SequentialSystem.predict_stream` in chunks)
runs the same networks with the LSTM state carried along, so a stream gives what one batched pass gives.
"""

from __future__ import annotations

from typing import Any, Dict, Iterator, List, Optional, Tuple

import torch

from savo.errors import ConfigError
from savo.geometry import invert_se3, pose_vec_to_mat
from savo.train import losses as L
from savo.train.models import DispNet, FlowEncoder, PoseNet, SequenceModel, in_depth_units
from savo.train.models.flow import flow_pixels
from savo.train.losses import appearance_over_scales, smoothness_over_scales
from savo.train.config import LossWeights
from savo.train.system import Frames, SavoSystem, StreamPrediction, chunks


class SequentialSystem(SavoSystem):
    """Flow encoder, LSTM (presets with ``lstm``), code-conditioned DispNet, pairwise PoseNet, discriminator."""

    required_inputs = ("rgb", "flow", "K")

    def build_networks(self) -> None:
        w = self.cfg.width_mult
        cfg = self.cfg
        self.flow_encoder = FlowEncoder(w, cfg.flow_norm, cfg.flow_init)
        ctx_dim = self.flow_encoder.code_dim
        if self.preset.lstm:
            self.sequence = SequenceModel(ctx_dim, cfg.lstm_hidden)
            ctx_dim = cfg.lstm_hidden
        self.context_dim = ctx_dim
        self.flow_channels = 2 if cfg.disp_flow == "pixels" else 0
        self.disp_net = DispNet(w, code_dim=ctx_dim, input_norm=cfg.input_norm, norm=cfg.disp_norm,
                                inject=cfg.context_inject, extra_channels=self.flow_channels)
        self.pose_net = PoseNet(w, cfg.explainability, cfg.input_norm, cfg.pose_disp_grad, cfg.pose_disp_input,
                                cfg.pose_scale, cfg.pose_out_scale, ctx_dim if cfg.pose_context else 0)
        self.pose_takes_context = bool(cfg.pose_context)

    @property
    def history_frames(self) -> int:
        """A frame's depth depends on the motion of the window's earlier frames: ``seq_len − 1``."""
        return self.cfg.seq_len - 1

    def check_inputs(self, batch: Dict[str, torch.Tensor], b: int, n: int, h: int, w: int) -> None:
        if tuple(batch["flow"].shape) != (b, n - 1, 2, h, w):
            raise ConfigError(f"batch['flow'] must be B×(L−1)×2×H×W = {(b, n - 1, 2, h, w)}, "
                              f"got {tuple(batch['flow'].shape)}.")

    def depth_input(self, rgb: torch.Tensor, flow_into: Optional[torch.Tensor]) -> torch.Tensor:
        """DispNet's input of frames ``rgb`` N×3×H×W whose incoming flows (from the frame before) are
        ``flow_into`` N×2×H×W (None: frames without one, such as a stream's first): the image, and with
        ``model.disp_flow=pixels`` the flow channels of :func:`~savo.train.models.flow.flow_pixels` (zeros
        without a flow)."""
        if not self.flow_channels:
            return rgb
        if flow_into is None:
            extra = rgb.new_zeros(rgb.shape[0], self.flow_channels, *rgb.shape[-2:])
        else:
            extra = flow_pixels(flow_into)
        return torch.cat([rgb, extra], 1)

    def pose_context(self, ctx: torch.Tensor) -> Optional[torch.Tensor]:
        """The context PoseNet takes for targets whose contexts are ``ctx`` (None unless ``model.pose_context``)."""
        return ctx if self.pose_takes_context else None

    def window_depth_input(self, rgb: torch.Tensor, flow: torch.Tensor, first: int) -> torch.Tensor:
        """DispNet's input (B·m)×C×H×W of window frames ``first``..L−1 (frame 0's flow input is zeros)."""
        b, n = rgb.shape[:2]
        frames = rgb[:, first:].flatten(0, 1)
        if not self.flow_channels:
            return frames
        flows = flow if first == 1 else torch.cat([flow.new_zeros(b, 1, *flow.shape[2:]), flow], 1)
        extra = flow_pixels(flows.flatten(0, 1))
        if first == 0:  # frame 0 has no incoming flow: zeros, as a stream's first frame
            extra = extra.reshape(b, n, *extra.shape[1:])
            extra = torch.cat([torch.zeros_like(extra[:, :1]), extra[:, 1:]], 1).flatten(0, 1)
        return torch.cat([frames, extra], 1)

    def contexts(self, flow: torch.Tensor) -> torch.Tensor:
        """Per-frame context B×L×D from flows B×(L−1)×2×H×W (frame 0 gets zeros)."""
        b, n = flow.shape[:2]
        codes = self.flow_encoder(flow.flatten(0, 1)).reshape(b, n, -1)
        if self.sequence is not None:
            codes, _ = self.sequence(codes)
        return torch.cat([codes.new_zeros(b, 1, codes.shape[-1]), codes], 1)

    def terms_and_preds(self, batch: Dict[str, torch.Tensor], weights: LossWeights, all_disps: bool
                        ) -> Tuple[Dict[str, torch.Tensor], Dict[str, Any]]:
        window, flow_all, K = batch["rgb"], batch["flow"], batch["K"]
        ns = self.cfg.scales
        ctx_all = self.contexts(flow_all)
        # loss.context_frames = c ≥ 1: frames 0..c−1 feed only the contexts, the loss sees frames c−1..L−1
        # (frame c−1 as a source only); below rgb, flow and ctx are that tail's, whose frame 0 is window frame o
        o = self._tail_start(weights, window.shape[1])
        rgb, flow, ctx = window[:, o:], flow_all[:, o:], ctx_all[:, o:]
        b, n, _, h, w = rgb.shape
        both = weights.pair_warp == "both"
        # frame 0 is a target only of the backward warps (pair_warp=both) of a whole window; its disparity is
        # computed for those or for the cycle term
        targets_from = 0 if both and weights.context_frames == 0 else 1
        first = 0 if weights.cycle > 0 else targets_from
        m = n - first
        disps = self.disp_net(self.window_depth_input(rgb, flow, first), ctx[:, first:].flatten(0, 1))
        disps_bl = [d.reshape(b, m, *d.shape[1:]) for d in disps]  # frames first..n−1, per scale
        prev, cur = rgb[:, :-1].flatten(0, 1), rgb[:, 1:].flatten(0, 1)
        disp_cur = [d[:, 1 - first:].flatten(0, 1) for d in disps_bl]
        pose_ctx = self.pose_context(ctx[:, 1:].flatten(0, 1))
        pose, masks = self.pose_net(prev, cur, disp_cur[0], context=pose_ctx)
        T = pose_vec_to_mat(pose)  # (B·(n−1))×4×4
        K_rep = K[:, None].expand(b, n - 1, 3, 3).flatten(0, 1)
        T_bl = T.reshape(b, n - 1, 4, 4)
        if weights.pair_reduce == "min":
            photo, reg, scale0 = self._lowest_errors(rgb, K, disps_bl, first, targets_from, T_bl, masks, weights)
        else:
            photo, reg, scale0 = appearance_over_scales(cur, prev, disp_cur, T, K_rep, masks, weights, ns)
            if both or weights.pair_span > 1:
                photo = self._wider_warps(rgb, K, disps_bl, first, targets_from, T_bl, photo, weights)
        terms = {"photometric": photo, "mask_reg": reg,
                 "smooth": smoothness_over_scales(disps, rgb[:, first:].flatten(0, 1), ns, weights)}
        if self.preset.trajectory:
            terms["trajectory"] = self._trajectory(rgb, disps_bl[0], first, T_bl, weights, ctx)
        if weights.cycle > 0:
            back, _ = self.pose_net(cur, prev, disps_bl[0][:, :-1].flatten(0, 1), with_mask=False,
                                    context=pose_ctx)
            terms["cycle"] = L.cycle_loss(T, pose_vec_to_mat(back))
        disp, disp_frames = disps_bl[0], list(range(o + first, o + n))
        if all_disps and disp_frames[0] > 0:  # the window's earlier frames, for pictures and tests (no gradients)
            with torch.no_grad():
                earlier = [self.disp_net(self.depth_input(window[:, t], flow_all[:, t - 1] if t else None),
                                         ctx_all[:, t])[0] for t in range(disp_frames[0])]
            disp, disp_frames = torch.cat([torch.stack(earlier, 1), disp], 1), list(range(o + n))
        preds = {"disp": disp, "disp_frames": disp_frames, "T_src_tgt": T_bl,
                 "pose_vec": pose.reshape(b, n - 1, 6), "target": rgb[:, 1:],
                 "target_frames": list(range(o + 1, o + n))}
        preds.update({k: v.reshape(b, n - 1, *v.shape[1:]) for k, v in scale0.items()})
        return terms, preds

    @staticmethod
    def _tail_start(weights: LossWeights, n: int) -> int:
        """The first window frame the loss sees, ``loss.context_frames − 1`` (0 without context frames); ConfigError
        when the option leaves a window of ``n`` frames no target."""
        if weights.context_frames >= n:
            raise ConfigError(f"loss.context_frames={weights.context_frames} leaves windows of {n} frames no target "
                              f"frame; give it at most {n - 1}, or lengthen the windows (--seq-len).")
        return max(weights.context_frames - 1, 0)

    def _wider_warps(self, rgb: torch.Tensor, K: torch.Tensor, disps_bl: List[torch.Tensor], first: int,
                     targets_from: int, T_cons: torch.Tensor, photo_adjacent: torch.Tensor, weights: LossWeights
                     ) -> torch.Tensor:
        """The photometric term over every (target, source) pair of the window that ``loss.pair_warp`` and
        ``loss.pair_span`` name, a mean over the pairs as SfMLearner's over its sources.

        ``photo_adjacent`` is the term of the masked pairs (frame t from frame t−1). A span k > 1 warps frame t
        from frame t−k through the composed pose T_{t−k,t} (:func:`~savo.train.losses.compose_chain` of
        ``T_cons`` B×(L−1)×4×4); ``pair_warp=both`` also warps frame t−k from frame t through its inverse.
        These pairs have no explainability mask (PoseNet predicts one per adjacent pair). ``disps_bl``: the
        per-scale disparities of frames ``first``..L−1, B×(L−first)×1×h×w."""
        parts, counts = [photo_adjacent], [rgb.shape[1] - 1]
        for pair in self._pairs(rgb, K, disps_bl, first, targets_from, T_cons, weights, adjacent=False):
            parts.append(appearance_over_scales(pair["targets"], pair["sources"], pair["disps"], pair["T"],
                                                pair["K"], None, weights, self.cfg.scales)[0])
            counts.append(len(pair["frames"]))
        return sum(p * c for p, c in zip(parts, counts)) / sum(counts)

    def _pairs(self, rgb: torch.Tensor, K: torch.Tensor, disps_bl: List[torch.Tensor], first: int, targets_from: int,
               T_cons: torch.Tensor, weights: LossWeights, adjacent: bool = True) -> Iterator[Dict[str, Any]]:
        """Every group of (target, source) pairs the loss warps: for each span k ≤ ``loss.pair_span`` frame t
        from frame t−k through T_{t−k,t} (:func:`~savo.train.losses.compose_chain` of ``T_cons``
        B×(L−1)×4×4), and with ``pair_warp=both`` frame t−k from frame t through its inverse. Each group:
        ``targets``, ``sources`` (B·P)×3×H×W for P target frames, ``disps`` their per-scale disparities (from
        ``disps_bl``, frames ``first``..L−1), ``T`` and ``K``, ``frames`` the target frames' range, and
        ``adjacent`` (frame t from t−1: the pairs PoseNet's explainability masks belong to; ``adjacent=False``
        leaves that group out). No target lies before frame ``targets_from``; an empty group is left out."""
        b, n = rgb.shape[:2]
        both = weights.pair_warp == "both"
        for k in range(1, min(weights.pair_span, n - 1) + 1):
            T_k = T_cons if k == 1 else L.compose_chain(T_cons, torch.arange(0, n - k, device=rgb.device), k)
            for direction in ((1, -1) if both else (1,)):
                if k == 1 and direction > 0 and not adjacent:
                    continue
                # forward: frames k..n−1 from t−k through T_k's rows 0..; backward: frames t from t+k through the
                # inverse of row t
                frames = range(k, n) if direction > 0 else range(targets_from, n - k)
                if not frames:
                    continue
                sources = [t - direction * k for t in frames]
                T_rows = (T_k if direction > 0 else invert_se3(T_k[:, targets_from:])).flatten(0, 1)
                yield {"targets": rgb[:, list(frames)].flatten(0, 1), "sources": rgb[:, sources].flatten(0, 1),
                       "disps": [d[:, [t - first for t in frames]].flatten(0, 1) for d in disps_bl],
                       "T": T_rows, "K": K[:, None].expand(b, len(frames), 3, 3).flatten(0, 1), "frames": frames,
                       "adjacent": k == 1 and direction > 0}

    def _lowest_errors(self, rgb: torch.Tensor, K: torch.Tensor, disps_bl: List[torch.Tensor], first: int,
                       targets_from: int, T_cons: torch.Tensor, masks: List[torch.Tensor], weights: LossWeights
                       ) -> Tuple[torch.Tensor, torch.Tensor, Dict[str, torch.Tensor]]:
        """``loss.pair_reduce=min``: the photometric term as, per pixel of each target frame, the lowest error
        of the pairs :meth:`_pairs` names (:func:`~savo.train.losses.min_over_pairs`, monodepth2's
        minimum reprojection: a pixel hidden from one source is scored from another), averaged over scales.

        The adjacent pairs (frame t from t−1) keep their explainability masks ``masks``; their mask regulariser
        and scale-0 maps are returned as :func:`~savo.train.losses.appearance_over_scales` gives them."""
        b, n = rgb.shape[:2]
        ns = self.cfg.scales
        per_scale: List[Tuple[List[torch.Tensor], List[torch.Tensor]]] = [([], []) for _ in range(ns)]
        present: List[torch.Tensor] = []
        reg, scale0 = rgb.new_zeros(()), {}
        for pair in self._pairs(rgb, K, disps_bl, first, targets_from, T_cons, weights):
            adjacent, lo, hi = pair["adjacent"], pair["frames"][0], pair["frames"][-1] + 1
            errors, reg_k, scale0_k = L.errors_over_scales(pair["targets"], pair["sources"], pair["disps"], pair["T"],
                                                           pair["K"], masks if adjacent else None, weights, ns)
            if adjacent:
                reg, scale0 = reg_k, scale0_k
            for s, (err, counted) in enumerate(errors):
                for maps, value in zip(per_scale[s], (err, counted)):
                    value = value.reshape(b, hi - lo, *value.shape[1:])
                    pad = value.new_zeros(b, 1, *value.shape[2:])
                    maps.append(torch.cat([pad.expand(b, lo, *value.shape[2:]), value,
                                           pad.expand(b, n - hi, *value.shape[2:])], 1))
            present.append(rgb.new_zeros(b, n))
            present[-1][:, lo:hi] = 1.0
        photo = sum(L.min_over_pairs(e, c, present, weights.photo_norm) for e, c in per_scale) / ns
        return photo, reg, scale0

    def _trajectory(self, rgb: torch.Tensor, disp: torch.Tensor, first: int, T_cons: torch.Tensor,
                    weights: LossWeights, ctx: torch.Tensor) -> torch.Tensor:
        """Trajectory consistency over every interval k < L: PoseNet(t−k, t, disp t) vs composed T_{t−k,t}.

        ``disp`` holds the finest disparities of frames ``first``..L−1 (B×(L−first)×1×H×W), ``ctx`` every
        frame's context B×L×D (a PoseNet that takes one gets the target's)."""
        n = rgb.shape[1]
        ks = [k for k in weights.intervals if k < n]
        if not ks:
            return rgb.new_zeros(())
        src_i, tgt_i, composed = [], [], []
        for k in ks:
            starts = torch.arange(0, n - k, device=rgb.device)
            src_i += list(range(0, n - k))
            tgt_i += list(range(k, n))
            composed.append(L.compose_chain(T_cons, starts, k))  # B×(L−k)×4×4
        disp_tgt = disp[:, [t - first for t in tgt_i]]  # B×P×1×H×W
        direct, _ = self.pose_net(rgb[:, src_i].flatten(0, 1), rgb[:, tgt_i].flatten(0, 1),
                                  disp_tgt.flatten(0, 1), with_mask=False,
                                  context=self.pose_context(ctx[:, tgt_i].flatten(0, 1)))
        T_direct = pose_vec_to_mat(direct).reshape(rgb.shape[0], len(src_i), 4, 4)
        T_composed = torch.cat(composed, 1)
        if weights.trajectory_units == "depth":
            # translations in units of the target's mean depth: the term is then as blind as the warp to the
            # scale that no term anchors (docs/learning.md, "The trajectory term and the depth scale"). With
            # pose_scale=depth the gradients through m cancel; with the free scale m is a constant here, else
            # the term would shrink by pulling DispNet's disparities down.
            m = disp_tgt.mean(dim=(2, 3, 4))  # B×P
            if self.cfg.pose_scale != "depth":
                m = m.detach()
            T_direct, T_composed = in_depth_units(T_direct, m), in_depth_units(T_composed, m)
        return L.trajectory_loss(T_direct, T_composed, weights.trajectory_detach)

    # --------------------------------------------------------------- streaming
    def _code(self, flow: Optional[torch.Tensor], state: Dict[str, Any], like: torch.Tensor) -> torch.Tensor:
        """This frame's context B×D: zeros for the first frame, else the (LSTM-carried) code of its flow."""
        if flow is None:
            return like.new_zeros(like.shape[0], self.context_dim)
        ctx = self.flow_encoder(flow)
        if self.sequence is not None:
            out, state["lstm"] = self.sequence(ctx[:, None], state.get("lstm"))
            ctx = out[:, 0]
        return ctx

    @torch.no_grad()
    def predict_step(self, prev_rgb: Optional[torch.Tensor], rgb: torch.Tensor, flow: Optional[torch.Tensor],
                     state: Dict[str, Any]) -> Tuple[torch.Tensor, torch.Tensor, Dict[str, Any]]:
        state = dict(state)
        flow = flow if prev_rgb is not None else None
        ctx = self._code(flow, state, rgb)
        disp = self.disp_net(self.depth_input(rgb, flow), ctx)[0]
        if prev_rgb is None:
            eye = torch.eye(4, dtype=rgb.dtype, device=rgb.device).expand(rgb.shape[0], 4, 4).clone()
            return disp, eye, state
        pose, _ = self.pose_net(prev_rgb, rgb, disp, with_mask=False, context=self.pose_context(ctx))
        return disp, pose_vec_to_mat(pose), state

    @torch.no_grad()
    def predict_stream(self, frames: Frames, want_depth: bool = False, batch: int = 16) -> StreamPrediction:
        """:meth:`predict_step` over a stream, ``batch`` frames per pass of the convolutional networks.

        Within a chunk the flow codes come from one FlowEncoder pass, the LSTM runs over them
        in order from the carried state, then DispNet sees the chunk's frames with their
        contexts in one pass and PoseNet the chunk's (previous, current) pairs in another.
        The first frame of the stream gets a zero context and no pose, as in predict_step.
        """
        state: Any = None
        prev: Optional[torch.Tensor] = None  # the last frame of the previous chunk
        steps, disps = [], []
        for chunk in chunks(frames, batch):
            rgb = torch.stack([x for x, _ in chunk], 1)  # B×n×3×H×W
            b, n = rgb.shape[:2]
            first = prev is None  # this chunk starts the stream: its first frame has no flow, context 0
            flows = [f for _, f in chunk[1:]] if first else [f for _, f in chunk]
            ctx = rgb.new_zeros(b, n, self.context_dim)
            flow_in = None
            if flows:
                flow_in = torch.stack(flows, 1)  # B×f×2×H×W, into the chunk's last f frames
                codes = self.flow_encoder(flow_in.flatten(0, 1)).reshape(b, len(flows), -1)
                if self.sequence is not None:
                    codes, state = self.sequence(codes, state)
                ctx[:, n - len(flows):] = codes
            disp_in = rgb.flatten(0, 1)
            if self.flow_channels:
                extra = rgb.new_zeros(b, n, self.flow_channels, *rgb.shape[-2:])
                if flow_in is not None:
                    extra[:, n - len(flows):] = flow_pixels(flow_in.flatten(0, 1)).reshape(b, len(flows), 2,
                                                                                             *rgb.shape[-2:])
                disp_in = torch.cat([disp_in, extra.flatten(0, 1)], 1)
            disp = self.disp_net(disp_in, ctx.flatten(0, 1))[0].reshape(b, n, 1, *rgb.shape[-2:])
            chain = rgb if first else torch.cat([prev[:, None], rgb], 1)  # frames with the one before each
            cur_disp = disp[:, 1:] if first else disp
            cur_ctx = ctx[:, 1:] if first else ctx
            if chain.shape[1] > 1:
                pose, _ = self.pose_net(chain[:, :-1].flatten(0, 1), chain[:, 1:].flatten(0, 1),
                                        cur_disp.flatten(0, 1), with_mask=False,
                                        context=self.pose_context(cur_ctx.flatten(0, 1)))
                steps.append(pose_vec_to_mat(pose).reshape(b, chain.shape[1] - 1, 4, 4).float().cpu())
            if want_depth:
                disps.append(disp[:, :, 0].float().cpu())
            prev = rgb[:, -1]
        if prev is None:
            raise ValueError("predict_stream needs at least one frame")
        T_all = torch.cat(steps, 1) if steps else torch.zeros(prev.shape[0], 0, 4, 4)
        return StreamPrediction(T_all, torch.cat(disps, 1) if want_depth else None)

    @torch.no_grad()
    def first_frame_disparity(self, rgb: torch.Tensor) -> torch.Tensor:
        return self.disp_net(self.depth_input(rgb, None), rgb.new_zeros(rgb.shape[0], self.context_dim))[0]
