"""The one exception family of savo.

Every error a user can cause by bad input or options is a :class:`SavoError`
whose message is one sentence: what is wrong, where (file and line when there
is one), and how to fix it. The CLI prints the message alone and exits 2.
"""

from __future__ import annotations

import os
from typing import Optional


class SavoError(Exception):
    """Base class of every error savo raises on bad input."""


class DataError(SavoError):
    """A dataset file is missing, unreadable or malformed."""


class ConfigError(SavoError):
    """An option, preset or configuration value is invalid."""


class ShardError(DataError):
    """A prep output (shard set, manifest) is missing, stale or corrupt."""


class CheckpointError(SavoError):
    """A checkpoint is not savo's, of another format, or does not fit the run."""


class SavoWarning(UserWarning):
    """Settings that run but cannot give a useful result (e.g. loss weights under which depth comes out flat).

    Issued with :func:`warnings.warn` when the work starts; the CLI prints each as one line
    ``savo: warning: ...`` on standard error.
    """


def file_error(path: "os.PathLike[str] | str", problem: str, *, line: Optional[int] = None,
               fix: Optional[str] = None, cls: type = DataError) -> SavoError:
    """Build an error whose message names the file (and line) and the fix.

    >>> str(file_error("calib.txt", "key P2 is missing", line=None, fix="add a P2: line"))
    'calib.txt: key P2 is missing; add a P2: line.'
    """
    where = f"{os.fspath(path)}" + (f", line {line}" if line is not None else "")
    msg = f"{where}: {problem}"
    if fix:
        msg += f"; {fix}"
    if not msg.endswith("."):
        msg += "."
    return cls(msg)
