"""Result tables and number formatting: the one place that turns results into Markdown and CSV.

``savo eval`` (:mod:`savo.eval.command`), ``savo ablate`` (:mod:`savo.commands.ablate`)
and ``savo demo`` (:mod:`savo.commands.demo`) print their results with these. A table
is a list of :class:`Row` (a label and the values of its columns by key) over
columns ``[(key, heading), ...]``; numbers are written by :func:`format_number`
(4 decimals below 10, else 2), missing or non-finite values as the table's
``missing`` text.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

Columns = Sequence[Tuple[str, str]]

#: The pose metrics of :func:`savo.eval.run.score_trajectory`, as every pose table shows them.
POSE_COLUMNS: Tuple[Tuple[str, str], ...] = (
    ("ate", "ATE (m)"), ("snippet_ate_mean", "5-frame ATE"), ("snippet_ate_std", "± std"), ("t_err", "t_err (%)"),
    ("r_err", "r_err (°/100 m)"), ("rpe_trans", "RPE t (m)"), ("rpe_rot", "RPE r (°)"))
#: The depth errors of :func:`savo.eval.depth.depth_errors`, with the headings of the published tables.
DEPTH_COLUMNS: Tuple[Tuple[str, str], ...] = (
    ("abs_diff", "Abs Diff"), ("abs_rel", "Abs Rel"), ("sq_rel", "Sq Rel"), ("rmse", "RMSE"), ("rmse_log", "RMSE log"),
    ("a1", "δ<1.25"), ("a2", "δ<1.25²"), ("a3", "δ<1.25³"))
#: Column keys (before any ``_<sequence>`` suffix) where a higher value is better.
HIGHER_IS_BETTER = ("a1", "a2", "a3")
#: Row kinds that are measured here (and so compete for the bold best value).
MEASURED = ("savo", "baseline")


@dataclass
class Row:
    """One table row: label, kind (savo, baseline, published, report), values, ± std and ± spread per column key.

    ``std`` is a spread within one result (e.g. over snippets), ``spread`` half the range over seeds.
    """

    label: str
    kind: str
    values: Dict[str, Any]
    std: Dict[str, Any] = field(default_factory=dict)
    spread: Dict[str, Any] = field(default_factory=dict)


def is_number(value: Any) -> bool:
    """True for a finite int or float (not None, NaN, inf or a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def format_number(value: Any, missing: str = "") -> str:
    """``value`` with 4 decimals below 10 and 2 from 10 on; ``missing`` for None or a non-finite value."""
    if not is_number(value):
        return missing
    return f"{value:.4f}" if abs(value) < 10 else f"{value:.2f}"


def _interval(row: Row, key: str) -> Tuple[float, float]:
    value, spread = row.values[key], row.spread.get(key)
    half = spread if is_number(spread) else 0.0
    return value - half, value + half


def separated_best(rows: Sequence[Row], keys: Iterable[str]) -> Dict[str, int]:
    """Per column key, the index of the measured row with the best value (max for δ thresholds, min otherwise),
    only where its interval value ± spread is disjoint from every other measured row's (a row without a
    spread is a point)."""
    marked = {}
    for key in keys:
        found = [i for i, r in enumerate(rows) if r.kind in MEASURED and is_number(r.values.get(key))]
        if not found:
            continue
        higher = key.split("_")[0] in HIGHER_IS_BETTER
        pick = (max if higher else min)(found, key=lambda i: rows[i].values[key])
        lo, hi = _interval(rows[pick], key)
        if all((lo > _interval(rows[i], key)[1]) if higher else (hi < _interval(rows[i], key)[0])
               for i in found if i != pick):
            marked[key] = pick
    return marked


def markdown_table(columns: Columns, rows: Sequence[Row], *, first: str = "method", missing: str = "",
                   mark_best: bool = False) -> str:
    """A Markdown table of ``rows`` over ``columns`` = [(key, heading)], headed ``first`` over the labels.

    A row's ``std`` or ``spread`` of a column is written after its value (``0.0210 ± 0.0170``). With
    ``mark_best`` the best measured value of each column is bold where it is separated from the
    others (:func:`separated_best`).
    """
    best = separated_best(rows, [k for k, _ in columns]) if mark_best else {}

    def cell(i: int, row: Row, key: str) -> str:
        value = row.values.get(key)
        text = format_number(value, missing)
        extra = row.std.get(key) if is_number(row.std.get(key)) else row.spread.get(key)
        if is_number(value) and is_number(extra):
            text += f" ± {format_number(extra)}"
        return f"**{text}**" if best.get(key) == i else text

    lines = [f"| {first} | " + " | ".join(h for _, h in columns) + " |", "|---|" + "---|" * len(columns)]
    lines += [f"| {r.label} | " + " | ".join(cell(i, r, k) for k, _ in columns) + " |" for i, r in enumerate(rows)]
    return "\n".join(lines)


def tables_csv(tables: Sequence[Tuple[str, Columns, Sequence[Row]]]) -> str:
    """One CSV of every ``(name, columns, rows)`` table: table, kind, method, then each key, ``<key>_spread``
    and ``<key>_std``.

    Values are written in full (``repr``), blank where a row has none.
    """
    keys: List[str] = []
    for _, columns, _ in tables:
        for k, _ in columns:
            if k not in keys:
                keys.append(k)
    header = ["table", "kind", "method"]
    for k in keys:
        header += [k, f"{k}_spread", f"{k}_std"]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for name, _, rows in tables:
        for r in rows:
            cells = [name, r.kind, r.label]
            for k in keys:
                cells += [_full(r.values.get(k)), _full(r.spread.get(k)), _full(r.std.get(k))]
            writer.writerow(cells)
    return buf.getvalue()


def _full(value: Optional[Any]) -> str:
    return repr(float(value)) if is_number(value) else ""
