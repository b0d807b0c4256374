"""Frame times: odometry ``times.txt`` (seconds since the first frame) and raw
``timestamps.txt`` (KITTI's ``YYYY-MM-DD HH:MM:SS.nnnnnnnnn``).

Conventions: raw timestamps are read as UTC (KITTI writes local time without a zone;
only differences matter to savo) and returned as float64 POSIX seconds. float64 keeps
about 0.25 microsecond resolution at 2011 dates, so nanoseconds survive only to
that level: the integer second is exact, the fraction is rounded.
"""

from __future__ import annotations

import calendar
import math
import os
import time

import numpy as np

from savo.errors import file_error
from savo.kitti._io import atomic_write_text, parse_floats, read_lines


def read_times(path: "os.PathLike[str] | str") -> np.ndarray:
    """Read an odometry ``times.txt`` (one number of seconds per line) into (N,) float64."""
    lines = read_lines(path, "a KITTI odometry times.txt (one number of seconds per line)")
    vals = [parse_floats(path, i, line.split(), 1, "time")[0]
            for i, line in enumerate(lines, start=1) if line.strip()]
    return np.array(vals, dtype=np.float64)


def write_times(path: "os.PathLike[str] | str", seconds: np.ndarray) -> None:
    """Write seconds as an odometry ``times.txt`` (``%e`` with 6 decimals, as KITTI)."""
    atomic_write_text(path, [f"{float(s):.6e}" for s in np.asarray(seconds, dtype=np.float64).ravel()])


def _parse_timestamp(path: "os.PathLike[str] | str", line_no: int, text: str) -> float:
    expected = "expected 'YYYY-MM-DD HH:MM:SS.nnnnnnnnn'"
    whole, _, frac = text.strip().partition(".")
    try:
        tm = time.strptime(whole, "%Y-%m-%d %H:%M:%S")
    except ValueError as exc:
        raise file_error(path, f"'{text.strip()}' is not a KITTI timestamp", line=line_no, fix=expected) from exc
    if frac and not frac.isdigit():
        raise file_error(path, f"'{text.strip()}' has a malformed fraction of a second", line=line_no,
                         fix=expected)
    fraction = int(frac) / 10 ** len(frac) if frac else 0.0
    return float(calendar.timegm(tm)) + fraction


def read_timestamps(path: "os.PathLike[str] | str") -> np.ndarray:
    """Read a raw ``timestamps.txt`` into (N,) float64 POSIX seconds (UTC reading)."""
    lines = read_lines(path, "a KITTI raw timestamps.txt ('YYYY-MM-DD HH:MM:SS.nnnnnnnnn' per line)")
    return np.array([_parse_timestamp(path, i, line) for i, line in enumerate(lines, start=1)
                     if line.strip()], dtype=np.float64)


def format_timestamp(seconds: float) -> str:
    """Format POSIX seconds (UTC) as ``YYYY-MM-DD HH:MM:SS.nnnnnnnnn``."""
    whole = math.floor(seconds)
    nanos = int(round((seconds - whole) * 1e9))
    if nanos >= 1_000_000_000:
        whole, nanos = whole + 1, nanos - 1_000_000_000
    return time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(whole)) + f".{nanos:09d}"


def write_timestamps(path: "os.PathLike[str] | str", seconds: np.ndarray) -> None:
    """Write POSIX seconds as a raw ``timestamps.txt`` (atomic)."""
    atomic_write_text(path, [format_timestamp(float(s)) for s in np.asarray(seconds, dtype=np.float64).ravel()])
