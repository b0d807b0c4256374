"""Atomic file writing: nothing appears under its final name until it is whole.

Every writer of savo goes through these: the data is written to a temporary
name in the destination folder (same file system), then renamed with
``os.replace``; on any failure the temporary file is removed and the final
name is left as it was.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


@contextmanager
def atomic_path(path: "os.PathLike[str] | str") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` when the block succeeds.

    For writers that want a file name (``torch.save``, ``savefig``, h5py). Creates
    missing parent folders. The file gets the permissions of a newly created
    file (0666 less the umask), not the private 0600 of a temporary file.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        if os.path.exists(tmp):
            os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, final)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: "os.PathLike[str] | str", data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; return the final path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: "os.PathLike[str] | str", text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically; return the final path."""
    return atomic_write_bytes(path, text.encode("utf-8"))
