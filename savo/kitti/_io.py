"""Low-level file helpers shared by the KITTI readers and writers.

Reading: :func:`read_lines` turns a missing or unreadable file into a
:class:`savo.errors.DataError`; :func:`parse_floats` names the line of a
malformed number. Writing: :func:`atomic_write_bytes` writes a temp file in the
destination folder and renames it into place, so a crash never leaves half a file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Optional

import numpy as np

from savo.util.atomic import atomic_write_bytes
from savo.errors import file_error


def read_lines(path: "os.PathLike[str] | str", what: str) -> list[str]:
    """Return the lines of a text file (without line ends); DataError if missing or unreadable.

    ``what`` describes the file for the fix hint, e.g. ``"a KITTI pose file"``.
    """
    p = Path(path)
    if not p.is_file():
        raise file_error(p, "file not found", fix=f"expected {what} here")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise file_error(p, f"cannot be read as text ({exc.__class__.__name__})",
                         fix=f"expected {what}") from exc
    return text.splitlines()


def parse_floats(path: "os.PathLike[str] | str", line_no: int, fields: Iterable[str],
                 expected: Optional[int], what: str) -> np.ndarray:
    """Parse whitespace-split number strings of one line into float64.

    Raises a DataError naming ``path`` and 1-based ``line_no`` when a field is not a
    number or when ``expected`` is given and the count differs.
    """
    fields = list(fields)
    try:
        values = np.array([float(f) for f in fields], dtype=np.float64)
    except ValueError as exc:
        raise file_error(path, f"{what} holds a value that is not a number", line=line_no,
                         fix="each field must be a decimal number") from exc
    if expected is not None and values.size != expected:
        raise file_error(path, f"{what} has {values.size} numbers", line=line_no,
                         fix=f"expected {expected}")
    return values


def atomic_write_text(path: "os.PathLike[str] | str", lines: Iterable[str], final_newline: bool = True) -> Path:
    """Write text lines joined by ``\\n`` atomically (see :func:`atomic_write_bytes`)."""
    text = "\n".join(lines)
    if final_newline and text:
        text += "\n"
    return atomic_write_bytes(path, text.encode("utf-8"))


def parse_key_values(path: "os.PathLike[str] | str", lines: list[str]) -> dict[str, tuple[int, str]]:
    """Split ``KEY: value`` lines into ``{key: (line_no, value_text)}``; blank lines are skipped.

    A non-blank line without a ``:`` is a DataError naming its line.
    """
    out: dict[str, tuple[int, str]] = {}
    for i, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        key, sep, rest = raw.partition(":")
        if not sep or not key.strip():
            raise file_error(path, "line is not of the form 'KEY: values'", line=i,
                             fix="each line must start with a key name followed by a colon")
        out[key.strip()] = (i, rest.strip())
    return out


def format_row(values: Iterable[float], precision: int = 6) -> str:
    """Format numbers as KITTI does: ``%.{precision}e`` separated by single spaces."""
    return " ".join(f"{float(v):.{precision}e}" for v in values)
