"""Training windows served from prep shards.

:class:`ShardWindows` is a torch ``Dataset`` over ``<data>/shards/<split>/*.h5``
(docs/conventions.md "Shard format", listed by ``<data>/manifest.json``).
Item ``i`` is a window of ``seq_len`` consecutive frames of one shard (a
window never crosses a shard boundary) with the ``seq_len - 1`` flows between
them and the intrinsics::

    {"rgb": L×3×H×W float32 in [0, 1], "flow": (L-1)×2×H×W float32 px, "K": 3×3 float32}

HDF5 files are opened read-only and lazily, in the process that reads them
(each DataLoader worker has its own handles), and only the window's frames are
read, never a whole shard. HDF5 checks each frame's fletcher32 checksum as it
reads it; a corrupted frame is a ShardError naming the shard and ``savo prep
--verify``. Shards written without those checksums still load, with one
SavoWarning saying so.

Keys: the dataset accepts any integer ``key``; the window is ``key % len(self)``
and the augmentation draws come from ``numpy.random.default_rng([seed, key])``.
:class:`WindowSampler` yields ``epoch * len(dataset) + index`` so every epoch
augments differently, yet a batch's content depends only on (seed, epoch,
position), which makes resumed runs and any number of workers reproducible.

Conventions: pixel centres sit at integer coordinates 0..W-1; resizing W×H to
W'×H' scales fx by W'/W, fy by H'/H and moves the principal point by the pixel-centre rule
``(c + 0.5)·s − 0.5`` (docs/conventions.md); ``flow[i]`` moves
a pixel of frame i to its place in frame i+1, in pixels of the served size.
"""

from __future__ import annotations

import bisect
import math
import os
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset, Sampler

from savo.errors import ShardError, file_error
from savo.intrinsics import scale_intrinsics
from savo.prep.manifest import FORMAT_VERSION, read_manifest

MAX_OPEN_FILES = 32


@dataclass(frozen=True)
class Augment:
    """Geometry-preserving augmentation of a window (all draws shared by its frames).

    flip: probability of a horizontal flip (flow u negated and mirrored, cx -> W-1-cx).
    jitter: amplitude of brightness, contrast and saturation changes (0 = off).
    max_scale: scale-and-crop upper bound (1.0 = off): the window is enlarged by
        s ~ U(1, max_scale) and cropped back to W×H at a random offset; K and flow follow.
    """

    flip: float = 0.5
    jitter: float = 0.1
    max_scale: float = 1.0


@dataclass(frozen=True)
class ShardInfo:
    """One shard of the split: its file, frame count and first global window index."""

    path: Path
    frames: int
    first_window: int


def available_splits(data_dir: Path, manifest: Optional[Dict[str, Any]] = None) -> List[str]:
    """The splits that the manifest of ``data_dir`` (``manifest``, when already read) lists a shard for."""
    return sorted({str(s.get("split")) for s in (manifest or read_manifest(data_dir))["shards"]})


class ShardWindows(Dataset):
    """Windows of ``seq_len`` consecutive frames of the shards of one split.

    Args:
        data_dir: prep output folder (holds manifest.json and shards/).
        split: "train", "val" or "test".
        seq_len: frames per window (>= 2).
        augment: an :class:`Augment`, or None for none (validation).
        size: (W, H) to serve, resizing the stored frames (K and flow follow); None = stored size.
        seed: seed of the augmentation draws.
        manifest: ``data_dir``'s manifest, when the caller has read it (else read here).
    """

    def __init__(self, data_dir: Path, split: str = "train", seq_len: int = 9, *,
                 augment: Optional[Augment] = None, size: Optional[Tuple[int, int]] = None,
                 seed: int = 0, manifest: Optional[Dict[str, Any]] = None) -> None:
        import h5py

        self.data_dir = Path(data_dir)
        self.split = split
        self.seq_len = int(seq_len)
        self.augment = augment
        self.seed = int(seed)
        if self.seq_len < 2:
            raise ShardError(f"seq_len must be at least 2 (got {seq_len}); pass --seq-len 3 or more.")
        manifest = manifest or read_manifest(self.data_dir)
        entries = [s for s in manifest["shards"] if s.get("split") == split]
        if not entries:
            raise file_error(self.data_dir / "manifest.json", f"lists no shards of split {split!r}",
                             fix="run `savo prep` on more drives or choose another split", cls=ShardError)
        shards: List[ShardInfo] = []
        stored: Optional[Tuple[int, int]] = None
        longest = 0
        first = 0
        unchecked: List[Path] = []  # shards whose frames carry no fletcher32 checksum
        for entry in sorted(entries, key=lambda s: s["path"]):
            path = self.data_dir / entry["path"]
            if not path.is_file():
                raise file_error(path, "is listed in manifest.json but missing",
                                 fix="re-run `savo prep` to rewrite the shard set", cls=ShardError)
            try:
                with h5py.File(path, "r") as f:
                    fmt = f.attrs.get("format", FORMAT_VERSION)
                    if str(np.asarray(fmt).item() if np.ndim(fmt) == 0 else fmt) != str(FORMAT_VERSION):
                        raise file_error(path, f"has shard format {fmt!r}, this savo reads {FORMAT_VERSION}",
                                         fix="re-run `savo prep` with this version of savo", cls=ShardError)
                    n, h, w, c = f["rgb"].shape
                    if c != 3 or f["flow"].shape != (n - 1, h, w, 2) or f["K"].shape != (3, 3):
                        raise file_error(path, "has rgb/flow/K datasets of unexpected shapes",
                                         fix="re-run `savo prep` to rewrite it", cls=ShardError)
                    if not (f["rgb"].fletcher32 and f["flow"].fletcher32):
                        unchecked.append(path)
            except ShardError:
                raise
            except (OSError, KeyError, ValueError) as exc:
                raise file_error(path, f"is not a readable savo shard ({exc})",
                                 fix="re-run `savo prep` to rewrite it", cls=ShardError) from exc
            if stored is None:
                stored = (w, h)
            elif stored != (w, h):
                raise file_error(path, f"holds {w}x{h} frames while other shards hold {stored[0]}x{stored[1]}",
                                 fix="prep every drive at one --size", cls=ShardError)
            longest = max(longest, n)
            windows = n - self.seq_len + 1
            if windows > 0:
                shards.append(ShardInfo(path, n, first))
                first += windows
        if not shards:
            raise file_error(self.data_dir, f"has no {split} shard with {self.seq_len} frames "
                             f"(the longest has {longest})",
                             fix=f"pass --seq-len {max(2, longest)} or less, or prep longer drives", cls=ShardError)
        assert stored is not None
        if unchecked:
            _warn_unchecked(self.data_dir, split, unchecked, len(entries))
        self.shards = shards
        self.stored_size = stored
        self.size = tuple(size) if size is not None else stored
        self._starts = [s.first_window for s in shards]
        self._length = first
        self._handles: "OrderedDict[int, object]" = OrderedDict()
        self._pid = os.getpid()

    # ------------------------------------------------------------------ files
    def __len__(self) -> int:
        return self._length

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_handles"] = OrderedDict()
        return state

    def _file(self, shard: int):
        """The open read-only handle of shard ``shard`` in this process (LRU of MAX_OPEN_FILES)."""
        import h5py

        if self._pid != os.getpid():  # forked into a worker: never share the parent's handles
            self._handles = OrderedDict()
            self._pid = os.getpid()
        handle = self._handles.get(shard)
        if handle is None:
            handle = h5py.File(self.shards[shard].path, "r")
            self._handles[shard] = handle
            while len(self._handles) > MAX_OPEN_FILES:
                _, old = self._handles.popitem(last=False)
                old.close()
        else:
            self._handles.move_to_end(shard)
        return handle

    def close(self) -> None:
        """Close the HDF5 handles this process opened."""
        for handle in self._handles.values():
            handle.close()
        self._handles.clear()

    def locate(self, index: int) -> Tuple[Path, int]:
        """(shard path, first frame) of window ``index``."""
        shard = bisect.bisect_right(self._starts, index) - 1
        return self.shards[shard].path, index - self._starts[shard]

    # ------------------------------------------------------------------ items
    def __getitem__(self, key: int) -> Dict[str, torch.Tensor]:
        key = int(key)
        index = key % self._length
        shard = bisect.bisect_right(self._starts, index) - 1
        start = index - self._starts[shard]
        try:
            f = self._file(shard)
            rgb_np = f["rgb"][start:start + self.seq_len]
            flow_np = f["flow"][start:start + self.seq_len - 1]
            K = torch.from_numpy(np.asarray(f["K"], dtype=np.float32))
        except (OSError, KeyError) as exc:  # a checksum that does not match, or a damaged file
            raise file_error(self.shards[shard].path, f"cannot be read at frames {start}-{start + self.seq_len - 1} "
                             f"(HDF5: {exc}), so it is damaged",
                             fix=f"check the shard set with `savo prep --verify {self.data_dir}` and rebuild what it "
                                 "names by running the same savo prep command again", cls=ShardError) from None
        rgb_u8 = torch.from_numpy(rgb_np).permute(0, 3, 1, 2)
        flow_f16 = torch.from_numpy(flow_np).permute(0, 3, 1, 2)
        rgb = torch.empty(rgb_u8.shape, dtype=torch.float32).copy_(rgb_u8).div_(255.0)
        flow = torch.empty(flow_f16.shape, dtype=torch.float32).copy_(flow_f16)
        if self.size != self.stored_size:
            rgb, flow, K = resize_window(rgb, flow, K, self.size)
        if self.augment is not None:
            rng = np.random.default_rng([self.seed, key])
            rgb, flow, K = augment_window(rgb, flow, K, self.augment, rng)
        return {"rgb": rgb.contiguous(), "flow": flow.contiguous(), "K": K}


def _warn_unchecked(data_dir: Path, split: str, unchecked: List[Path], total: int) -> None:
    """One SavoWarning for shards written without per-frame checksums (before savo wrote them)."""
    import warnings

    from savo.errors import SavoWarning

    warnings.warn(f"{len(unchecked)} of the {total} {split} shards of {data_dir} (e.g. {unchecked[0].name}) carry no "
                  "per-frame checksums, so a corrupted byte in them would be read as a wrong pixel; check them with "
                  f"`savo prep --verify {data_dir}`, or re-prep with --overwrite to add the checksums.",
                  SavoWarning, stacklevel=3)


# ---------------------------------------------------------------------- geometry-keeping transforms
def resize_window(rgb: torch.Tensor, flow: torch.Tensor, K: torch.Tensor,
                  size: Tuple[int, int]) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Resize a window to ``size`` = (W', H'); flow values and K scale with it.

    rgb L×3×H×W, flow (L-1)×2×H×W px, K 3×3 -> the same at H'×W'.
    """
    w_new, h_new = size
    h, w = rgb.shape[-2:]
    sx, sy = w_new / w, h_new / h
    rgb = F.interpolate(rgb, size=(h_new, w_new), mode="bilinear", align_corners=False,
                        antialias=sx < 1 or sy < 1).clamp_(0.0, 1.0)
    flow = F.interpolate(flow, size=(h_new, w_new), mode="bilinear", align_corners=False)
    flow = flow * torch.tensor([sx, sy], dtype=flow.dtype).view(1, 2, 1, 1)
    return rgb, flow, scale_intrinsics(K, sx, sy)  # pixel-centre rule, as the resampling


def flip_window(rgb: torch.Tensor, flow: torch.Tensor,
                K: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Mirror a window left-right: images and flow mirrored, flow u negated, cx -> W-1-cx.

    Conventions: the mirrored camera sees the world with x negated, so a pose
    T_a_b becomes S T_a_b S with S = diag(-1, 1, 1, 1) and depth maps mirror.
    """
    w = rgb.shape[-1]
    rgb = rgb.flip(-1)
    flow = flow.flip(-1)
    flow[:, 0].neg_()
    K = K.clone()
    K[0, 2] = (w - 1) - K[0, 2]
    return rgb, flow, K


def scale_crop_window(rgb: torch.Tensor, flow: torch.Tensor, K: torch.Tensor, scale: float,
                      offset: Tuple[int, int]) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Enlarge a window by ``scale`` and crop it back to its size at ``offset`` = (ox, oy) px.

    K: scaled by the actual width ratio (pixel-centre rule), then cx -= ox (likewise y); flow scales.
    """
    h, w = rgb.shape[-2:]
    w_big, h_big = max(w, round(w * scale)), max(h, round(h * scale))
    rgb, flow, K = resize_window(rgb, flow, K, (w_big, h_big))
    ox, oy = offset
    rgb = rgb[..., oy:oy + h, ox:ox + w]
    flow = flow[..., oy:oy + h, ox:ox + w]
    K = K.clone()
    K[0, 2] -= ox
    K[1, 2] -= oy
    return rgb, flow, K


def jitter_window(rgb: torch.Tensor, brightness: float, contrast: float, saturation: float) -> torch.Tensor:
    """Colour jitter with one set of factors for every frame of the window (values stay in [0, 1])."""
    def luma(x: torch.Tensor) -> torch.Tensor:
        return 0.299 * x[:, 0:1] + 0.587 * x[:, 1:2] + 0.114 * x[:, 2:3]

    # brightness then contrast about the window's mean luma, folded into one affine map
    mean = float(luma(rgb).mean()) * brightness
    out = rgb * (brightness * contrast)
    out += mean * (1.0 - contrast)
    # saturation: blend with the luma of the result
    gray = luma(out).mul_(1.0 - saturation)
    out.mul_(saturation).add_(gray)
    return out.clamp_(0.0, 1.0)


def augment_window(rgb: torch.Tensor, flow: torch.Tensor, K: torch.Tensor, augment: Augment,
                   rng: np.random.Generator) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Apply ``augment`` with draws from ``rng`` (scale-crop, then flip, then colour jitter)."""
    h, w = rgb.shape[-2:]
    scale = float(rng.uniform(1.0, augment.max_scale)) if augment.max_scale > 1.0 else 1.0
    flip = bool(rng.random() < augment.flip)
    jit = [float(v) for v in rng.uniform(1.0 - augment.jitter, 1.0 + augment.jitter, size=3)]
    if scale > 1.0:
        w_big, h_big = max(w, round(w * scale)), max(h, round(h * scale))
        offset = (int(rng.integers(0, w_big - w + 1)), int(rng.integers(0, h_big - h + 1)))
        if (w_big, h_big) != (w, h):
            rgb, flow, K = scale_crop_window(rgb, flow, K, scale, offset)
    if flip:
        rgb, flow, K = flip_window(rgb, flow, K)
    if augment.jitter > 0:
        rgb = jitter_window(rgb, *jit)
    return rgb, flow, K


# ---------------------------------------------------------------------- sampling
class WindowSampler(Sampler[int]):
    """Shuffled window keys, split across distributed ranks, resumable mid-epoch.

    Epoch ``e`` permutes the ``n`` windows with a generator seeded by ``seed + e``,
    pads the permutation to a multiple of ``world_size`` (as DistributedSampler
    does) and gives rank ``r`` the elements r, r + world_size, ... Each element
    is yielded as the key ``e * n + index`` (see :class:`ShardWindows`).
    ``set_epoch(e, skip)`` selects the epoch and skips its first ``skip`` keys
    (to resume inside an epoch).
    """

    def __init__(self, n: int, *, shuffle: bool = True, seed: int = 0, rank: int = 0,
                 world_size: int = 1) -> None:
        self.n = int(n)
        self.shuffle = shuffle
        self.seed = int(seed)
        self.rank = int(rank)
        self.world_size = int(world_size)
        self.epoch = 0
        self.skip = 0

    def set_epoch(self, epoch: int, skip: int = 0) -> None:
        self.epoch = int(epoch)
        self.skip = int(skip)

    def per_rank(self) -> int:
        """Keys each rank gets per epoch."""
        return math.ceil(self.n / self.world_size)

    def keys(self) -> List[int]:
        """This rank's keys of the current epoch, before skipping."""
        if self.shuffle:
            gen = torch.Generator().manual_seed(self.seed + self.epoch)
            order = torch.randperm(self.n, generator=gen).tolist()
        else:
            order = list(range(self.n))
        total = self.per_rank() * self.world_size
        order = (order * math.ceil(total / self.n))[:total]
        return [self.epoch * self.n + i for i in order[self.rank::self.world_size]]

    def __iter__(self) -> Iterator[int]:
        return iter(self.keys()[self.skip:])

    def __len__(self) -> int:
        return self.per_rank() - self.skip


def served(loader: Iterable[Dict[str, torch.Tensor]]) -> Iterator[Dict[str, torch.Tensor]]:
    """The batches of ``loader``; a SavoError raised in one of its worker processes (which torch re-raises
    with the worker's traceback in the message) is raised again as its own one sentence."""
    from savo.errors import SavoError

    try:
        yield from loader
    except SavoError as exc:
        text = str(exc)
        if not text.startswith("Caught "):
            raise
        last = text.strip().splitlines()[-1]
        raise type(exc)(last.split(": ", 1)[1] if ": " in last else last) from None


def collate_windows(items: Sequence[Dict[str, torch.Tensor]]) -> Dict[str, torch.Tensor]:
    """Stack window dicts into a batch: rgb B×L×3×H×W, flow B×(L-1)×2×H×W, K B×3×3."""
    return {k: torch.stack([it[k] for it in items]) for k in items[0]}
