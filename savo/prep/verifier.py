"""`savo prep --verify`: re-read every shard of a prep output and check it against the manifest."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from savo.errors import ShardError, file_error
from savo.prep.manifest import FORMAT_VERSION, read_manifest
from savo.prep.shards import sha256_file

ATTRS = ("format", "source", "sequence", "camera", "orig_size", "size", "flow_backend", "flow_params",
         "savo_version", "config_hash")


@dataclass
class VerifyReport:
    """What :func:`verify` checked; ``str()`` is the line the CLI prints."""

    out: Path
    shards: int
    frames: int
    bytes: int

    def __str__(self) -> str:
        return (f"verify: {self.out}: {self.shards} shards, {self.frames} frames, {self.bytes / 1e6:.1f} MB: "
                "checksums, shapes, dtypes and attributes all good")


def _check(ok: bool, path: Path, problem: str) -> None:
    if not ok:
        raise file_error(path, problem, fix="re-run the same savo prep command after deleting this shard",
                         cls=ShardError)


def check_shard(path: Path, entry: dict, config_hash: str) -> int:
    """Check one shard's layout against docs/conventions.md "Shard format"; return its frame count."""
    import h5py

    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise file_error(path, f"cannot be opened as HDF5 ({exc})", fix="delete it and re-run savo prep",
                         cls=ShardError) from None
    with fh:
        missing = [k for k in ("rgb", "flow", "K", "frame_index", "timestamps") if k not in fh]
        _check(not missing, path, f"lacks the datasets {', '.join(missing)}")
        missing = [a for a in ATTRS if a not in fh.attrs]
        _check(not missing, path, f"lacks the attributes {', '.join(missing)}")
        _check(int(fh.attrs["format"]) == FORMAT_VERSION, path, f"has format {fh.attrs['format']}, not {FORMAT_VERSION}")
        _check(fh.attrs["config_hash"] == config_hash, path, "was written with another configuration than the manifest's")
        w, h = (int(v) for v in fh.attrs["size"])
        n = fh["rgb"].shape[0]
        _check(n == entry["frames"], path, f"holds {n} frames, the manifest says {entry['frames']}")
        expect = {"rgb": ((n, h, w, 3), np.uint8), "flow": ((n - 1, h, w, 2), np.float16), "K": ((3, 3), np.float32),
                  "frame_index": ((n,), np.int32), "timestamps": ((n,), np.float64), "poses": ((n, 4, 4), np.float64)}
        for key, (shape, dtype) in expect.items():
            if key in fh:
                ds = fh[key]
                _check(ds.shape == shape and ds.dtype == dtype, path,
                       f"dataset {key} is {ds.dtype}{ds.shape}, expected {np.dtype(dtype)}{shape}")
        json.loads(fh.attrs["flow_params"])
        for key in ("rgb", "flow"):
            if fh[key].shape[0]:
                _check(fh[key].chunks[0] == 1, path, f"dataset {key} is not chunked one frame per chunk")
    return n


def verify(out_dir: Path) -> VerifyReport:
    """Check every shard listed in the manifest: present, checksum, shapes, dtypes, flow count = frames − 1.

    Raises ShardError naming the first bad shard.
    """
    out = Path(out_dir)
    manifest = read_manifest(out)
    if not manifest.get("complete"):
        raise file_error(out / "manifest.json", "records an unfinished prep run",
                         fix="re-run the same savo prep command to finish it", cls=ShardError)
    frames = size = 0
    for entry in manifest["shards"]:
        path = out / entry["path"]
        _check(path.is_file(), path, "is listed in manifest.json but missing")
        _check(sha256_file(path) == entry["sha256"], path, "does not match its checksum in manifest.json")
        frames += check_shard(path, entry, manifest["config_hash"])
        size += path.stat().st_size
    return VerifyReport(out, len(manifest["shards"]), frames, size)
