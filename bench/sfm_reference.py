"""A reference SfMLearner, written independently of savo's training code, for side-by-side learning benchmarks.

It is the yardstick of bench/learn.py (``--presets reference,...``): if savo's
``sfmlearner`` preset learns slower than this on the same shards and budget,
the cause is in savo's recipe. It shares nothing with ``savo.train`` or
``savo.geometry``: its own networks, its own warp (Euler-angle poses, as
SfmLearner-Pytorch), its own loss and its own shard reader; only the shard
format (docs/contracts.md) and the held-out scoring of bench/learn.py are
common.

The recipe is the published one (Zhou et al., CVPR 2017, and the released
PyTorch training options):

- DispNetS (7 down / 7 up, skips, 4 disparity scales, 10·sigmoid + 0.01) on the
  target frame; PoseExpNet (7 stride-2 convs, pose ×0.01, explainability
  decoder) on the target and its sources stacked; 3-frame snippets, target in
  the centre.
- Images normalised to (x − 0.5) / 0.5 for the networks and the loss.
- Photometric loss: mean of |target − warped| · valid · mask over all pixels,
  summed over sources and the 4 scales (images area-downsampled to each
  scale, K scaled).
- Explainability: binary cross-entropy of each mask toward 1, summed over
  scales, weight 0.2.
- Smoothness: L1 of the second-order gradients of the predicted *depth* maps,
  weight 0.1, divided by 2.3 per scale (the PyTorch release; ``--smooth-on disp``
  and ``--smooth-decay 2`` give the original TensorFlow variant).
- Adam, lr 2e-4, betas (0.9, 0.999), batch 4; random horizontal flip and
  random scale (1–1.15) and crop, intrinsics following.

    python bench/sfm_reference.py --data CACHE --out DIR --minutes 10 [--threads 1]

writes ``DIR/reference.pt`` (state dicts) and ``DIR/metrics.csv``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


# ----------------------------------------------------------------------------- networks
def _conv(cin: int, cout: int, k: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, (k - 1) // 2), nn.ReLU(inplace=True))


def _crop_to(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    return x[:, :, : ref.shape[2], : ref.shape[3]]


def _xavier(module: nn.Module) -> None:
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)


class RefDispNet(nn.Module):
    """DispNetS: image B×3×H×W (normalised) → 4 disparities, finest first."""

    def __init__(self) -> None:
        super().__init__()
        down = [32, 64, 128, 256, 512, 512, 512]
        ks = [7, 5, 3, 3, 3, 3, 3]
        up = [512, 512, 256, 128, 64, 32, 16]
        self.down = nn.ModuleList()
        c = 3
        for co, k in zip(down, ks):
            self.down.append(nn.Sequential(_conv(c, co, k, 2), _conv(co, co, k)))
            c = co
        self.up = nn.ModuleList()
        self.iconv = nn.ModuleList()
        skips = [down[5], down[4], down[3], down[2], down[1], down[0], 0]
        for i, co in enumerate(up):
            self.up.append(nn.Sequential(nn.ConvTranspose2d(c, co, 3, 2, 1, output_padding=1), nn.ReLU(inplace=True)))
            self.iconv.append(_conv(co + skips[i] + (1 if i >= 4 else 0), co, 3))
            c = co
        self.pred = nn.ModuleList([nn.Conv2d(up[i], 1, 3, padding=1) for i in (3, 4, 5, 6)])
        _xavier(self)

    def forward(self, x: torch.Tensor) -> List[torch.Tensor]:
        feats = []
        h = x
        for block in self.down:
            h = block(h)
            feats.append(h)
        refs = [feats[5], feats[4], feats[3], feats[2], feats[1], feats[0], x]
        disps: List[torch.Tensor] = []
        for i in range(7):
            h = _crop_to(self.up[i](h), refs[i])
            parts = [h] if i == 6 else [h, refs[i]]
            if i >= 4:
                parts.append(_crop_to(F.interpolate(disps[-1], scale_factor=2, mode="bilinear",
                                                    align_corners=False), refs[i]))
            h = self.iconv[i](torch.cat(parts, 1))
            if i >= 3:
                disps.append(10.0 * torch.sigmoid(self.pred[i - 3](h)) + 0.01)
        return disps[::-1]


class RefPoseExpNet(nn.Module):
    """PoseExpNet: target + S sources (normalised, stacked) → poses B×S×6 (t, Euler xyz) and 4 masks B×S×h×w."""

    def __init__(self, n_src: int = 2) -> None:
        super().__init__()
        planes = [16, 32, 64, 128, 256, 256, 256]
        ks = [7, 5, 3, 3, 3, 3, 3]
        self.enc = nn.ModuleList()
        c = 3 * (1 + n_src)
        for co, k in zip(planes, ks):
            self.enc.append(_conv(c, co, k, 2))
            c = co
        self.pose = nn.Conv2d(planes[6], 6 * n_src, 1)
        up = [256, 128, 64, 32, 16]
        self.up = nn.ModuleList()
        c = planes[4]
        for co in up:
            self.up.append(nn.Sequential(nn.ConvTranspose2d(c, co, 4, 2, 1), nn.ReLU(inplace=True)))
            c = co
        self.mask = nn.ModuleList([nn.Conv2d(up[i], n_src, 3, padding=1) for i in (1, 2, 3, 4)])
        self.n_src = n_src
        _xavier(self)

    def forward(self, tgt: torch.Tensor, srcs: torch.Tensor) -> Tuple[torch.Tensor, List[torch.Tensor]]:
        x = torch.cat([tgt, srcs.flatten(1, 2)], 1)
        feats = []
        h = x
        for layer in self.enc:
            h = layer(h)
            feats.append(h)
        pose = 0.01 * self.pose(h).mean((2, 3)).view(-1, self.n_src, 6)
        refs = [feats[3], feats[2], feats[1], feats[0], x]
        m = feats[4]
        masks = []
        for i, layer in enumerate(self.up):
            m = _crop_to(layer(m), refs[i])
            if i >= 1:
                masks.append(torch.sigmoid(self.mask[i - 1](m)))
        return pose, masks[::-1]


# ----------------------------------------------------------------------------- geometry
def euler_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    """Rotation matrices B×3×3 of Euler angles B×3 (x, y, z in radians), R = Rx · Ry · Rz."""
    x, y, z = angles[:, 0], angles[:, 1], angles[:, 2]
    one, zero = torch.ones_like(x), torch.zeros_like(x)
    cx, sx, cy, sy, cz, sz = x.cos(), x.sin(), y.cos(), y.sin(), z.cos(), z.sin()
    rx = torch.stack([one, zero, zero, zero, cx, -sx, zero, sx, cx], 1).view(-1, 3, 3)
    ry = torch.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], 1).view(-1, 3, 3)
    rz = torch.stack([cz, -sz, zero, sz, cz, zero, zero, zero, one], 1).view(-1, 3, 3)
    return rx @ ry @ rz


def pose_to_matrix(pose: torch.Tensor) -> torch.Tensor:
    """4×4 transforms B×4×4 (target camera → source camera) of pose vectors B×6 (t, Euler)."""
    T = torch.zeros(pose.shape[0], 4, 4, dtype=pose.dtype, device=pose.device)
    T[:, :3, :3] = euler_to_matrix(pose[:, 3:])
    T[:, :3, 3] = pose[:, :3]
    T[:, 3, 3] = 1.0
    return T


def warp(src: torch.Tensor, depth: torch.Tensor, pose: torch.Tensor, K: torch.Tensor
         ) -> Tuple[torch.Tensor, torch.Tensor]:
    """Source image sampled at the target pixels' projections: (warped B×3×h×w, valid B×1×h×w).

    depth B×1×h×w of the target, pose B×6 target → source, K B×3×3 at h×w;
    pixel centres at integers, bilinear sampling, zeros outside.
    """
    b, _, h, w = depth.shape
    v, u = torch.meshgrid(torch.arange(h, dtype=depth.dtype), torch.arange(w, dtype=depth.dtype), indexing="ij")
    pix = torch.stack([u, v, torch.ones_like(u)]).view(1, 3, -1)
    cam = (torch.inverse(K) @ pix) * depth.view(b, 1, -1)
    T = pose_to_matrix(pose)
    p = K @ (T[:, :3, :3] @ cam + T[:, :3, 3:])
    z = p[:, 2].clamp(min=1e-3)
    gx = 2 * (p[:, 0] / z) / (w - 1) - 1
    gy = 2 * (p[:, 1] / z) / (h - 1) - 1
    grid = torch.stack([gx, gy], -1).view(b, h, w, 2)
    warped = F.grid_sample(src, grid, padding_mode="zeros", align_corners=True)
    valid = (grid.abs().max(-1)[0] <= 1).unsqueeze(1).float()
    return warped, valid


# ----------------------------------------------------------------------------- loss
@dataclass
class Recipe:
    photo: float = 1.0
    mask: float = 0.2
    smooth: float = 0.1
    smooth_on: str = "depth"        # depth (PyTorch release) | disp (TensorFlow original)
    smooth_decay: float = 2.3       # per-scale divisor (2.3 PyTorch, 2 TensorFlow)


def second_order_smoothness(maps: Sequence[torch.Tensor], decay: float) -> torch.Tensor:
    loss, weight = 0.0, 1.0
    for m in maps:
        dx = m[:, :, :, 1:] - m[:, :, :, :-1]
        dy = m[:, :, 1:] - m[:, :, :-1]
        dxx, dxy = dx[:, :, :, 1:] - dx[:, :, :, :-1], dx[:, :, 1:] - dx[:, :, :-1]
        dyx, dyy = dy[:, :, :, 1:] - dy[:, :, :, :-1], dy[:, :, 1:] - dy[:, :, :-1]
        loss = loss + weight * (dxx.abs().mean() + dxy.abs().mean() + dyx.abs().mean() + dyy.abs().mean())
        weight /= decay
    return loss


def loss_terms(disp_net: RefDispNet, pose_net: RefPoseExpNet, tgt: torch.Tensor, srcs: torch.Tensor,
               K: torch.Tensor, recipe: Recipe) -> Dict[str, torch.Tensor]:
    """tgt B×3×H×W and srcs B×S×3×H×W normalised; K B×3×3 → photometric, mask, smooth, total."""
    disps = disp_net(tgt)
    pose, masks = pose_net(tgt, srcs)
    H = tgt.shape[2]
    photo = tgt.new_zeros(())
    reg = tgt.new_zeros(())
    for disp, mask in zip(disps, masks):
        h, w = disp.shape[2:]
        down = H / h
        Ks = K.clone()
        Ks[:, :2] = Ks[:, :2] / down
        tgt_s = F.interpolate(tgt, (h, w), mode="area")
        for i in range(srcs.shape[1]):
            src_s = F.interpolate(srcs[:, i], (h, w), mode="area")
            warped, valid = warp(src_s, 1.0 / disp, pose[:, i], Ks)
            photo = photo + ((tgt_s - warped) * valid * mask[:, i:i + 1]).abs().mean()
        reg = reg + F.binary_cross_entropy(mask, torch.ones_like(mask))
    maps = [1.0 / d for d in disps] if recipe.smooth_on == "depth" else disps
    smooth = second_order_smoothness(maps, recipe.smooth_decay)
    total = recipe.photo * photo + recipe.mask * reg + recipe.smooth * smooth
    return {"photometric": photo, "mask": reg, "smooth": smooth, "total": total}


# ----------------------------------------------------------------------------- data
class Snippets:
    """3-frame snippets (centre = target) of every train-split shard listed in ``<data>/manifest.json``."""

    def __init__(self, data: Path, split: str = "train", length: int = 3) -> None:
        import h5py

        manifest = json.loads((Path(data) / "manifest.json").read_text())
        self.frames: List[np.ndarray] = []
        self.K: List[np.ndarray] = []
        self.index: List[Tuple[int, int]] = []
        for entry in manifest["shards"]:
            if entry["split"] != split:
                continue
            with h5py.File(Path(data) / entry["path"], "r") as f:
                rgb, K = f["rgb"][()], f["K"][()]
            s = len(self.frames)
            self.frames.append(rgb)
            self.K.append(K.astype(np.float32))
            self.index += [(s, i) for i in range(len(rgb) - length + 1)]
        if not self.index:
            raise SystemExit(f"{data}: no {split} shard with {length} frames")
        self.length = length

    def batch(self, rng: np.random.Generator, size: int) -> Tuple[torch.Tensor, torch.Tensor]:
        """(B×L×3×H×W in [0, 1], B×3×3) with flip and scale-crop augmentation."""
        rgbs, Ks = [], []
        for j in rng.integers(0, len(self.index), size):
            s, i = self.index[j]
            x = torch.from_numpy(self.frames[s][i:i + self.length]).permute(0, 3, 1, 2).float() / 255.0
            K = torch.from_numpy(self.K[s]).clone()
            _, _, h, w = x.shape
            if rng.random() < 0.5:
                x = x.flip(-1)
                K[0, 2] = w - 1 - K[0, 2]
            sx, sy = rng.uniform(1.0, 1.15, 2)
            H2, W2 = int(round(h * sy)), int(round(w * sx))
            x = F.interpolate(x, (H2, W2), mode="area")
            oy, ox = int(rng.integers(0, H2 - h + 1)), int(rng.integers(0, W2 - w + 1))
            x = x[:, :, oy:oy + h, ox:ox + w]
            K[0] *= W2 / w
            K[1] *= H2 / h
            K[0, 2] -= ox
            K[1, 2] -= oy
            rgbs.append(x)
            Ks.append(K)
        return torch.stack(rgbs), torch.stack(Ks)


def normalise(x: torch.Tensor) -> torch.Tensor:
    return (x - 0.5) / 0.5


# ----------------------------------------------------------------------------- training and inference
class Reference:
    """The two networks and their optimiser; ``train(seconds | steps)`` can be called repeatedly."""

    def __init__(self, data: Path, seed: int = 0, batch: int = 4, lr: float = 2e-4,
                 recipe: Optional[Recipe] = None) -> None:
        torch.manual_seed(seed)
        self.data = Snippets(data)
        self.disp, self.pose = RefDispNet(), RefPoseExpNet(self.data.length - 1)
        self.opt = torch.optim.Adam(list(self.disp.parameters()) + list(self.pose.parameters()), lr,
                                    betas=(0.9, 0.999))
        self.rng = np.random.default_rng(seed)
        self.batch = batch
        self.recipe = recipe or Recipe()
        self.steps = 0
        self.log: List[Dict[str, float]] = []

    def train(self, seconds: Optional[float] = None, steps: Optional[int] = None) -> int:
        self.disp.train()
        self.pose.train()
        t0 = time.perf_counter()
        done = 0
        c = self.data.length // 2
        while True:
            if steps is not None and done >= steps:
                break
            if seconds is not None and time.perf_counter() - t0 >= seconds:
                break
            rgb, K = self.data.batch(self.rng, self.batch)
            x = normalise(rgb)
            srcs = torch.cat([x[:, :c], x[:, c + 1:]], 1)
            terms = loss_terms(self.disp, self.pose, x[:, c], srcs, K, self.recipe)
            self.opt.zero_grad()
            terms["total"].backward()
            self.opt.step()
            self.steps += 1
            done += 1
            if self.steps % 25 == 0:
                self.log.append({"step": self.steps, **{k: float(v.detach()) for k, v in terms.items()}})
        return self.steps

    @torch.no_grad()
    def predict(self, frames: Sequence[np.ndarray]) -> Tuple[np.ndarray, List[np.ndarray]]:
        """T_w_c (N×4×4) and depth maps (h×w) of consecutive uint8 H×W×3 frames at the training size.

        As savo scores its ``sfmlearner``: the step t−1 → t comes from the snippet centred on t
        (shifted back at the end of the stream), T_{t−1,t} = T_{t−1,c} @ inv(T_{t,c}) with
        T_{c,c} = I; composed as T_w_c[t] = T_w_c[t−1] @ T_{t−1,t}.
        """
        self.disp.eval()
        self.pose.eval()
        x = [normalise(torch.from_numpy(f).permute(2, 0, 1)[None].float() / 255.0) for f in frames]
        depths = [1.0 / self.disp(xi)[0][0, 0].numpy() for xi in x]
        n, length = len(x), self.data.length
        c = length // 2
        padded = x + [x[-1]] * max(0, length - n)
        poses = [np.eye(4)]
        for t in range(1, n):
            start = min(max(t - c, 0), len(padded) - length)
            snip = padded[start:start + length]
            pose, _ = self.pose(snip[c], torch.stack(snip[:c] + snip[c + 1:], 1))
            T_sc = pose_to_matrix(pose[0].double()).numpy()
            T_ic = list(T_sc[:c]) + [np.eye(4)] + list(T_sc[c:])
            i = t - 1 - start
            poses.append(poses[-1] @ T_ic[i] @ np.linalg.inv(T_ic[i + 1]))
        return np.stack(poses), depths

    def save(self, path: Path) -> None:
        torch.save({"disp": self.disp.state_dict(), "pose": self.pose.state_dict(), "steps": self.steps}, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="savo prep output folder")
    ap.add_argument("--out", required=True)
    ap.add_argument("--minutes", type=float, default=None)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    ref = Reference(Path(args.data), seed=args.seed)
    ref.train(seconds=None if args.minutes is None else args.minutes * 60, steps=args.steps)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ref.save(out / "reference.pt")
    with open(out / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(ref.log[0]) if ref.log else ["step"])
        w.writeheader()
        w.writerows(ref.log)
    print(f"{ref.steps} steps")


if __name__ == "__main__":
    main()
