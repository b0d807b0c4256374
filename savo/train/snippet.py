"""SfMLearner's snippet model (preset ``sfmlearner``): single-image DispNet and the snippet PoseExpNet.

Pairing of frames: the window is one SfMLearner snippet (L = 3 or 5 as in
SfMLearner; any L ≥ 2 works, but the PoseNet is built for ``ModelConfig.seq_len``
frames and a batch of another length is a ConfigError): the target is the
centre frame c = L // 2 and every other frame is a source. The PoseNet sees
them stacked and predicts ``T_{s,c}`` for each source s (frame order, centre
skipped); ``preds["warped" / "valid" / "mask"]`` index those sources. DispNet
runs on the target only with gradients (the other frames' disparities are
filled in without gradients only when ``system.losses(..., all_disps=True)``
asks). The consecutive poses ``preds["T_src_tgt"]`` are derived:
``T_{t−1,t} = T_{t−1,c} @ inv(T_{t,c})`` (:meth:`SnippetSystem.snippet_poses`).

Streaming has no state to carry: :meth:`SnippetSystem.predict_stream` runs
every L-frame snippet of the stream (one starting at each frame; a stream
shorter than L is padded by repeating its last frame) and takes each step
t−1 → t as the mean of the L−1
predictions of it by the snippets that hold it (:func:`mean_of_overlapping_steps`;
the first and last steps are held by fewer). That costs what one snippet per
step costs and uses every prediction the network makes; on the held-out drives
of bench/learn.py it lowered the 5-frame ATE and the step-length jitter
(docs/notes/snippet-steps.md).
:meth:`SnippetSystem.predict_step` (one frame at a time, no future frames) runs
the snippet ending at the new frame instead, its first frames padded with the
stream's first frame.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Tuple

import torch

from savo.errors import ConfigError
from savo.geometry import compose, invert_se3, mat_to_pose_vec, pose_vec_to_mat
from savo.train.models import SfMDispNet, SfMPoseNet, scale_translation
from savo.train.losses import appearance_over_scales, smoothness_over_scales
from savo.train.config import LossWeights
from savo.train.system import Frames, SavoSystem, StreamPrediction, chunks


class SnippetSystem(SavoSystem):
    """SfMDispNet (one image → disparity) and SfMPoseNet (centre target + L−1 sources → T_{s,c}), discriminator."""

    def build_networks(self) -> None:
        w = self.cfg.width_mult
        self.disp_net = SfMDispNet(w, self.cfg.input_norm, norm=self.cfg.disp_norm)
        self.pose_net = SfMPoseNet(self.cfg.seq_len - 1, w, self.cfg.explainability, self.cfg.input_norm,
                                   self.cfg.pose_out_scale)

    def check_inputs(self, batch: Dict[str, torch.Tensor], b: int, n: int, h: int, w: int) -> None:
        if n != self.cfg.seq_len:
            raise ConfigError(f"the sfmlearner PoseNet was built for snippets of {self.cfg.seq_len} frames, "
                              f"got {n}; set seq_len to {n} or feed {self.cfg.seq_len}-frame windows.")

    def snippet_poses(self, rgb: torch.Tensor, with_mask: bool = False, disp_c: Optional[torch.Tensor] = None
                      ) -> Tuple[torch.Tensor, torch.Tensor, Optional[List[torch.Tensor]]]:
        """(consecutive ``T_{t−1,t}`` B×(L−1)×4×4, ``T_{s,c}`` B×S×4×4, masks or None) of a snippet B×L×3×H×W.

        With ``ModelConfig.pose_scale = "depth"`` the translations are in units of the centre frame's
        mean depth (:func:`savo.train.models.scale_translation`), from ``disp_c`` (B×1×H×W) or, when
        not given, from a DispNet pass over the centre frame."""
        n = rgb.shape[1]
        c = n // 2
        src_idx = [i for i in range(n) if i != c]
        pose, masks = self.pose_net(rgb[:, c], rgb[:, src_idx], with_mask=with_mask)
        if self.cfg.pose_scale == "depth":
            pose = scale_translation(pose, disp_c if disp_c is not None else self.disp_net(rgb[:, c])[0])
        T_sc = pose_vec_to_mat(pose)  # B×S×4×4, T_{s,c}
        eye = torch.eye(4, dtype=T_sc.dtype, device=T_sc.device).expand(rgb.shape[0], 1, 4, 4)
        T_ic = torch.cat([T_sc[:, :c], eye, T_sc[:, c:]], 1)  # T_{i,c} for every frame i
        T_cons = compose(T_ic[:, :-1], invert_se3(T_ic[:, 1:]))
        return T_cons, T_sc, masks

    def terms_and_preds(self, batch: Dict[str, torch.Tensor], weights: LossWeights, all_disps: bool
                        ) -> Tuple[Dict[str, torch.Tensor], Dict[str, Any]]:
        rgb, K = batch["rgb"], batch["K"]
        b, n, _, h, w = rgb.shape
        ns = self.cfg.scales
        c = n // 2
        src_idx = [i for i in range(n) if i != c]
        s = len(src_idx)
        disps = self.disp_net(rgb[:, c])
        if all_disps:  # the other frames' disparities, for pictures and tests only (no gradients)
            with torch.no_grad():
                others = self.disp_net(rgb[:, src_idx].flatten(0, 1))[0].reshape(b, s, 1, h, w)
            disp_all = torch.cat([others[:, :c], disps[0][:, None], others[:, c:]], 1)
        else:
            disp_all = disps[0][:, None]
        T_cons, T_sc, masks = self.snippet_poses(rgb, with_mask=True, disp_c=disps[0])
        targets = rgb[:, c:c + 1].expand(b, s, 3, h, w)
        rep = [d[:, None].expand(b, s, *d.shape[1:]).flatten(0, 1) for d in disps]
        masks_flat = [m.flatten(0, 1)[:, None] for m in masks] if masks is not None else None
        K_rep = K[:, None].expand(b, s, 3, 3).flatten(0, 1)
        photo, reg, scale0 = appearance_over_scales(targets.flatten(0, 1), rgb[:, src_idx].flatten(0, 1), rep,
                                                    T_sc.flatten(0, 1), K_rep, masks_flat, weights, ns)
        terms = {"photometric": photo, "mask_reg": reg, "smooth": smoothness_over_scales(disps, rgb[:, c], ns, weights)}
        preds = {"disp": disp_all, "disp_frames": list(range(n)) if all_disps else [c], "T_src_tgt": T_cons,
                 "T_src_tgt_snippet": T_sc, "sources": src_idx, "target": targets, "target_frames": [c] * s}
        preds.update({k: v.reshape(b, s, *v.shape[1:]) for k, v in scale0.items()})
        return terms, preds

    # --------------------------------------------------------------- streaming
    @torch.no_grad()
    def predict_step(self, prev_rgb: Optional[torch.Tensor], rgb: torch.Tensor, flow: Optional[torch.Tensor],
                     state: Dict[str, Any]) -> Tuple[torch.Tensor, torch.Tensor, Dict[str, Any]]:
        """One frame: the snippet of the last L frames ending here (``state["frames"]``); see the module docstring."""
        state = dict(state)
        length = self.cfg.seq_len
        disp = self.disp_net(rgb)[0]
        frames = ((state.get("frames") or []) + [rgb])[-length:]
        disps = ((state.get("disps") or []) + [disp])[-length:]  # kept so no frame goes through DispNet twice
        state["frames"], state["disps"] = frames, disps
        if len(frames) == 1:
            return disp, torch.eye(4, dtype=rgb.dtype, device=rgb.device).expand(rgb.shape[0], 4, 4).clone(), state
        pad = length - len(frames)
        padded = [frames[0]] * pad + frames
        disp_c = ([disps[0]] * pad + disps)[length // 2] if self.cfg.pose_scale == "depth" else None
        T_all = self.snippet_poses(torch.stack(padded, 1), disp_c=disp_c)[0]
        return disp, T_all[:, -1], state

    @torch.no_grad()
    def predict_stream(self, frames: Frames, want_depth: bool = False, batch: int = 16) -> StreamPrediction:
        """Snippets over the whole stream (module docstring); every frame's disparity on its own.

        Every L-frame snippet of the stream, and each step the mean of its L−1 predictions.
        ``batch`` snippets go through PoseNet, and ``batch`` frames through DispNet, per pass. With
        ``pose_scale="depth"`` each snippet's translations take the centre frame's disparity of that pass.
        """
        images = [rgb for rgb, _ in frames]
        n, length = len(images), self.cfg.seq_len
        if n == 0:
            raise ValueError("predict_stream needs at least one frame")
        b = images[0].shape[0]
        disp = None
        if want_depth or self.cfg.pose_scale == "depth":
            parts = []
            for group in chunks([(x, None) for x in images], batch):
                x = torch.stack([img for img, _ in group], 1)  # B×k×3×H×W
                parts.append(self.disp_net(x.flatten(0, 1))[0].reshape(b, len(group), 1, *x.shape[-2:]))
            disp = torch.cat(parts, 1)  # B×N×1×H×W
        padded = images + [images[-1]] * max(0, length - n)
        c = length // 2
        starts = list(range(len(padded) - length + 1))  # every snippet once
        parts = []
        for group in chunks([(s, None) for s in starts], batch):
            first = [s for s, _ in group]
            snippets = torch.cat([torch.stack(padded[s:s + length], 1) for s in first], 0)  # (k·B)×L×3×H×W
            disp_c = (torch.cat([disp[:, min(s + c, n - 1)] for s in first], 0)
                      if self.cfg.pose_scale == "depth" else None)
            parts.append(self.snippet_poses(snippets, disp_c=disp_c)[0].reshape(len(first), b, length - 1, 4, 4)
                         .float().cpu())
        T_snip = torch.cat(parts, 0) if parts else torch.zeros(0, b, length - 1, 4, 4)  # start × B × step in snippet
        T_all = mean_of_overlapping_steps(T_snip, n)
        return StreamPrediction(T_all, disp[:, :, 0].float().cpu() if want_depth else None)

    @torch.no_grad()
    def first_frame_disparity(self, rgb: torch.Tensor) -> torch.Tensor:
        return self.disp_net(rgb)[0]


def mean_of_overlapping_steps(T_snip: torch.Tensor, n: int) -> torch.Tensor:
    """B×(n−1)×4×4 consecutive steps of an n-frame stream from the consecutive poses of its snippets.

    ``T_snip``: S×B×(L−1)×4×4, row s the steps ``T_{s+j, s+j+1}`` (j = 0 .. L−2) of the snippet
    starting at frame s (S = n − L + 1, or one padded snippet when n < L; steps past frame n − 1
    are padding and dropped). Step t−1 → t is the mean of its predictions by every snippet that
    holds it: translations averaged, rotations by the mean of their rotation vectors (the
    predictions of one step differ by fractions of a degree, where this is the geodesic mean
    to well under 1 %).
    """
    s_count, b, per = T_snip.shape[:3]
    sums = torch.zeros(b, max(n - 1, 0), 6, dtype=torch.float64)
    counts = torch.zeros(max(n - 1, 0), dtype=torch.float64)
    vec = mat_to_pose_vec(T_snip.double())  # translation, rotation vector
    for s in range(s_count):
        last = min(s + per, n - 1)  # steps s .. last − 1 of the stream
        if last > s:
            sums[:, s:last] += vec[s, :, :last - s]
            counts[s:last] += 1
    return pose_vec_to_mat(sums / counts.clamp_min(1)[None, :, None]).float()

