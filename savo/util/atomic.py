"""Atomic file writing: nothing appears under its final name until it is whole.

Every writer of savo goes through these: the data is written to a temporary
name in the destination folder (same file system), then renamed with
``os.replace``; on any failure the temporary file is removed and the final
name is left as it was. ``durable=True`` (checkpoints, shards, manifests, run
configurations) also survives a power loss: the file is flushed to disk
(``fsync``) before the rename and the folder after it, so the old file stays
under the final name until the new one is on disk.
"""

from __future__ import annotations

import glob
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, List


def fsync_file(path: "os.PathLike[str] | str") -> None:
    """Flush a closed file's data to disk."""
    fd = os.open(path, os.O_RDWR | getattr(os, "O_BINARY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(folder: "os.PathLike[str] | str") -> None:
    """Flush a folder's entries (a rename or a new file in it) to disk; a no-op where folders cannot be
    opened or synced (Windows, some network file systems)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def durable_replace(tmp: "os.PathLike[str] | str", final: "os.PathLike[str] | str") -> None:
    """Rename the finished file ``tmp`` to ``final`` so that a power loss at any moment leaves the old or the
    new file under ``final``, whole: ``tmp`` is synced first, the folder after the rename."""
    fsync_file(tmp)
    os.replace(tmp, final)
    fsync_dir(Path(final).parent)


@contextmanager
def atomic_path(path: "os.PathLike[str] | str", durable: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` when the block succeeds.

    For writers that want a file name (``torch.save``, ``savefig``, h5py). Creates
    missing parent folders. The file gets the permissions of a newly created
    file (0666 less the umask), not the private 0600 of a temporary file.
    ``durable``: rename with :func:`durable_replace`.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        if os.path.exists(tmp):
            os.chmod(tmp, 0o666 & ~_umask())
        if durable:
            durable_replace(tmp, final)
        else:
            os.replace(tmp, final)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def leftovers(path: "os.PathLike[str] | str") -> List[Path]:
    """The temporary files that writers of ``path`` killed before their rename left beside it."""
    final = Path(path)
    return sorted(final.parent.glob(f".{glob.escape(final.name)}.*.tmp"))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: "os.PathLike[str] | str", data: bytes, durable: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically (``durable``: see :func:`atomic_path`); return the final path."""
    with atomic_path(path, durable) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: "os.PathLike[str] | str", text: str, durable: bool = False) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically (``durable``: see :func:`atomic_path`); return the final path."""
    return atomic_write_bytes(path, text.encode("utf-8"), durable)
