"""The shard files of a prep output (docs/conventions.md "Shard format"; the manifest: :mod:`savo.prep.manifest`).

A shard holds one contiguous run of kept frames of one stream:
``rgb`` uint8 (N, H, W, 3), ``flow`` float16 (N-1, H, W, 2), ``K`` float32
(3, 3), ``frame_index`` int32 (N), ``timestamps`` float64 (N), and
optionally ``poses`` float64 (N, 4, 4) T_w_c; frame-sized chunks, each with
HDF5's fletcher32 checksum (checked by HDF5 on every read, so a corrupted
chunk is a read error, never wrong pixels). It is written in blocks of frames
to a temporary name in the same folder, synced to disk and renamed when
complete, so memory stays at one block and a file under its final name is whole.
"""

from __future__ import annotations

import errno
import functools
import hashlib
import os
from pathlib import Path
from typing import Any, Callable, Dict, Optional

import numpy as np

from savo.errors import SavoError, file_error

TEMP_MARK = ".tmp-"


class DiskFullError(SavoError):
    """The output disk filled up while writing a shard."""


def is_disk_full(exc: BaseException) -> bool:
    """True for an OSError caused by a full disk (h5py reports it in the message only)."""
    return isinstance(exc, OSError) and (exc.errno == errno.ENOSPC or "No space left" in str(exc))


def disk_full_error(path: Path) -> DiskFullError:
    """The one-sentence error for a full disk while writing ``path``."""
    return file_error(path, "the disk filled up while writing this shard (finished shards are kept)",
                      fix="free some space or choose another --out, then run the same command again to resume",
                      cls=DiskFullError)


def temp_path(final: Path) -> Path:
    """Temporary name beside ``final`` that no reader mistakes for a shard."""
    return final.with_name(f".{final.name}{TEMP_MARK}{os.getpid()}")


def half_candidates() -> Dict[str, Callable[[np.ndarray, np.ndarray], None]]:
    """OpenCV's float32 → float16 conversions that this build may have, fastest first, as ``convert(src, dst)``.

    OpenCV 4 has ``cv2.convertFp16`` (F16C; about 25x numpy's cast at 416x128x2; half floats as int16 bits).
    OpenCV 5 dropped it, but its arithmetic writes ``CV_16F`` (``multiply`` by 1; about 3x numpy).
    """
    import cv2

    def convert_fp16(src, dst):
        cv2.convertFp16(src, dst=dst.view(np.int16))

    def multiply(src, dst):
        cv2.multiply(src, 1.0, dst=dst, dtype=cv2.CV_16F)

    found = {"convertFp16": convert_fp16} if hasattr(cv2, "convertFp16") else {}
    found["multiply"] = multiply
    return found


@functools.lru_cache(maxsize=1)
def half_converter() -> Callable[[np.ndarray, np.ndarray], None]:
    """The first of :func:`half_candidates` that runs here and rounds a probe exactly as numpy does
    (nearest even; signed zeros, subnormals, overflow to infinity, NaN), else numpy's own cast."""
    import cv2

    probe = np.array([[1.0, -0.0, 1e-7, 0.1, 65519.0, 65520.0, -np.inf, np.nan]], np.float32)
    with np.errstate(over="ignore"):
        want = probe.astype(np.float16).view(np.uint16)
    for convert in half_candidates().values():
        out = np.zeros(probe.shape, np.float16)
        try:
            convert(probe, out)
        except cv2.error:  # e.g. OpenCV 4's arithmetic has no CV_16F
            continue
        if np.array_equal(out.view(np.uint16), want):
            return convert
    return lambda src, dst: np.copyto(dst, src, casting="same_kind")


def to_float16(src: np.ndarray, dst: np.ndarray) -> None:
    """Write float32 ``src`` into the float16 array ``dst`` of the same shape, bit for bit as
    ``src.astype(np.float16)`` (OpenCV's F16C conversion where it has one: the prep worker's flow)."""
    if src.shape != dst.shape or dst.dtype != np.float16:
        raise ValueError(f"cannot convert {src.shape} into a float16 array of {dst.shape} ({dst.dtype})")
    src = np.ascontiguousarray(src, np.float32)
    if src.ndim in (2, 3) and dst.flags.c_contiguous:  # one OpenCV image (H x W x C): converted in place
        half_converter()(src, dst)
    else:
        np.copyto(dst, src, casting="same_kind")


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class ShardWriter:
    """Append frames (and the flow from the previous frame) to a shard, then commit it.

    Use as a context manager; leaving without :meth:`commit` removes the
    temporary file.
    """

    BLOCK = 16  # frames buffered between HDF5 writes (416×128: about 6 MB)

    def __init__(self, final: Path, size, K: np.ndarray, attrs: Dict[str, Any], with_poses: bool) -> None:
        import h5py

        self.final = Path(final)
        self.tmp = temp_path(self.final)
        self.n = 0
        self._written = 0
        w, h = size
        # one block of frames waits here between writes: rgb and flow in preallocated buffers (no stacking, the
        # flow converted to float16 straight into its slot), the rest as (frame, time, pose) per frame
        self._rgb_block = np.empty((self.BLOCK, h, w, 3), np.uint8)
        self._flow_block = np.empty((self.BLOCK, h, w, 2), np.float16)
        self._flows_pending = 0
        self._pending: list = []
        self.file = h5py.File(self.tmp, "w", track_order=True)
        for key, value in attrs.items():
            self.file.attrs[key] = value
        check = {"fletcher32": True}  # every dataset chunked with a checksum (module docstring)
        self.file.create_dataset("K", data=np.asarray(K, np.float32), chunks=(3, 3), **check)
        self.rgb = self.file.create_dataset("rgb", (0, h, w, 3), np.uint8, maxshape=(None, h, w, 3), chunks=(1, h, w, 3),
                                            **check)
        self.flow = self.file.create_dataset("flow", (0, h, w, 2), np.float16, maxshape=(None, h, w, 2),
                                             chunks=(1, h, w, 2), **check)
        self.index = self.file.create_dataset("frame_index", (0,), np.int32, maxshape=(None,), chunks=(256,), **check)
        self.times = self.file.create_dataset("timestamps", (0,), np.float64, maxshape=(None,), chunks=(256,), **check)
        self.poses = (self.file.create_dataset("poses", (0, 4, 4), np.float64, maxshape=(None, 4, 4), chunks=(64, 4, 4),
                                               **check) if with_poses else None)

    def append(self, rgb: np.ndarray, flow: Optional[np.ndarray], frame: int, time: float,
               pose: Optional[np.ndarray]) -> None:
        """Add one frame; ``flow`` (from the previous frame to this one) is None for the first.

        Frames are buffered and written ``BLOCK`` at a time (one HDF5 call per dataset
        and block instead of one per frame); :meth:`commit` writes the rest.
        """
        if (flow is None) != (self.n == 0):
            raise ValueError("flow is given for every frame but the first of a shard")
        k = len(self._pending)
        if rgb.shape != self._rgb_block.shape[1:] or (flow is not None and flow.shape != self._flow_block.shape[1:]):
            raise ValueError(f"frame {frame}: rgb {rgb.shape} / flow {None if flow is None else flow.shape} do not "
                             f"match the shard's {self._rgb_block.shape[1:]} / {self._flow_block.shape[1:]}")
        self._rgb_block[k] = rgb
        if flow is not None:
            to_float16(flow, self._flow_block[self._flows_pending])
            self._flows_pending += 1
        self._pending.append((frame, time, pose))
        self.n += 1
        if len(self._pending) >= self.BLOCK:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        start, k = self._written, len(self._pending)
        frame, time, pose = zip(*self._pending)
        end = start + k
        self.rgb.resize(end, axis=0)
        self.rgb[start:end] = self._rgb_block[:k]
        nf = self._flows_pending
        if nf:
            self.flow.resize(end - 1, axis=0)
            self.flow[end - 1 - nf:end - 1] = self._flow_block[:nf]
        self.index.resize(end, axis=0)
        self.index[start:end] = np.asarray(frame, np.int32)
        self.times.resize(end, axis=0)
        self.times[start:end] = np.asarray(time, np.float64)
        if self.poses is not None:
            self.poses.resize(end, axis=0)
            self.poses[start:end] = np.stack(pose)
        self._written, self._pending, self._flows_pending = end, [], 0

    def commit(self) -> Dict[str, Any]:
        """Close, sync and rename to the final name (:func:`savo.util.atomic.durable_replace`), and return
        ``{"path", "frames", "sha256", "bytes"}``."""
        from savo.util.atomic import durable_replace

        self._flush()
        self.file.close()
        record = {"file": self.final.name, "frames": self.n, "sha256": sha256_file(self.tmp),
                  "bytes": self.tmp.stat().st_size}
        durable_replace(self.tmp, self.final)
        return record

    def discard(self) -> None:
        """Close and remove the temporary file (a close that fails, e.g. on a full disk, is ignored)."""
        try:
            self.file.close()
        except OSError:
            pass
        self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> "ShardWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.tmp.exists():
            self.discard()


def write_shard(final: Path, rgb: np.ndarray, flow: np.ndarray, K: np.ndarray, frame_index, timestamps,
                attrs: Dict[str, Any], poses: Optional[np.ndarray] = None) -> Dict[str, Any]:
    """Write a whole shard from arrays (N frames, N-1 flows) atomically; see :class:`ShardWriter`."""
    with ShardWriter(final, (rgb.shape[2], rgb.shape[1]), K, attrs, poses is not None) as writer:
        for i in range(len(rgb)):
            writer.append(rgb[i], flow[i - 1] if i else None, int(frame_index[i]), float(timestamps[i]),
                          None if poses is None else poses[i])
        return writer.commit()
