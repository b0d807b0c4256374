"""Run-folder logs: metrics.csv, TensorBoard (the `tb` extra) and the end-of-run pictures.

``metrics.csv`` has one row per logged step: ``step``, then a column per loss
term (the mean over the steps since the previous row), then ``val_*`` columns
on rows where validation ran (empty elsewhere), then ``lr``.
The whole file is rewritten atomically on every flush, so it is never half
written; on resume, rows after the checkpoint's step are dropped.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from savo.util.atomic import atomic_write_bytes


class MetricsLog:
    """Rows of metrics.csv, kept in memory and rewritten atomically on :meth:`flush`."""

    def __init__(self, path: Path, resume_step: Optional[int] = None) -> None:
        self.path = Path(path)
        self.rows: List[Dict[str, Any]] = []
        if resume_step is not None and self.path.is_file():
            with open(self.path, newline="") as f:
                for row in csv.DictReader(f):
                    if int(row["step"]) <= resume_step:
                        self.rows.append({k: float(v) if k != "step" else int(v)
                                          for k, v in row.items() if v not in ("", None)})

    def log(self, step: int, values: Dict[str, float]) -> None:
        """Add (or merge into) the row of ``step``."""
        if self.rows and self.rows[-1]["step"] == step:
            self.rows[-1].update(values)
        else:
            self.rows.append({"step": int(step), **values})

    def columns(self) -> List[str]:
        seen: Dict[str, None] = {"step": None}
        for row in self.rows:
            for key in row:
                seen.setdefault(key, None)
        train = [k for k in seen if k not in ("step", "lr") and not k.startswith("val_")]
        val = [k for k in seen if k.startswith("val_")]
        return ["step", *train, *val, *(["lr"] if "lr" in seen else [])]

    def flush(self) -> None:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=self.columns(), restval="", lineterminator="\n")
        writer.writeheader()
        for row in self.rows:
            writer.writerow({k: (repr(float(v)) if k != "step" else v) for k, v in row.items()})
        atomic_write_bytes(self.path, buf.getvalue().encode())


def summary_writer_class(mode: str) -> Tuple[Optional[type], Optional[str]]:
    """TensorBoard's SummaryWriter for ``TrainConfig.tensorboard``, or None and the sentence saying why not.

    ``auto``: the writer when tensorboard is installed, else None and a note
    naming the extra that brings it; ``on``: the writer, or MissingExtraError
    (before training starts); ``off``: None and no note.
    """
    from savo.util.extras import MissingExtraError, import_extra

    if mode == "off":
        return None, None
    try:
        module = import_extra("torch.utils.tensorboard", "tb", "--tensorboard on" if mode == "on" else "writing them")
    except MissingExtraError as exc:
        if mode == "on":
            raise
        return None, f"No TensorBoard logs were written: {exc}"
    return module.SummaryWriter, None


class TensorBoardLog:
    """A SummaryWriter under ``<run>/tb`` when ``writer_class`` is one; otherwise does nothing."""

    def __init__(self, folder: Path, purge_step: Optional[int] = None, writer_class: Optional[type] = None) -> None:
        self.writer = None
        if writer_class is not None:
            self.writer = writer_class(log_dir=str(folder), purge_step=purge_step)

    def log(self, step: int, values: Dict[str, float]) -> None:
        if self.writer is None:
            return
        for key, value in values.items():
            group = "val" if key.startswith("val_") else "train"
            self.writer.add_scalar(f"{group}/{key}", value, step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _save_figure(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def plot_loss_curves(rows: Sequence[Dict[str, Any]], path: Path) -> Optional[Path]:
    """Plot every loss term (and validation loss) against the step into ``path`` (PNG)."""
    if not rows:
        return None
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    keys = [k for k in rows[0] if k not in ("step", "lr")]
    keys += [k for r in rows for k in r if k.startswith("val_") and k not in keys]
    keys = list(dict.fromkeys(keys))
    train_keys = [k for k in keys if not k.startswith("val_")]
    val_keys = [k for k in keys if k.startswith("val_")]
    fig, axes = plt.subplots(1, 2 if val_keys else 1, figsize=(11 if val_keys else 6, 4), squeeze=False)
    for ax, group, title in ((axes[0, 0], train_keys, "training"),
                             *(((axes[0, 1], val_keys, "validation"),) if val_keys else ())):
        for key in group:
            pts = [(r["step"], r[key]) for r in rows if key in r and math.isfinite(r[key])]
            if pts:
                xs, ys = zip(*pts)
                ax.plot(xs, ys, label=key, lw=1.5 if key.endswith("total") else 1.0)
        ax.set_xlabel("step")
        ax.set_title(f"{title} losses")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    _save_figure(fig, path)
    plt.close(fig)
    return path


def plot_samples(rgb: np.ndarray, disp: np.ndarray, warped: Optional[np.ndarray], path: Path) -> Path:
    """Picture of target frames, predicted disparity and the warped source views.

    rgb: N×H×W×3 in [0, 1] (targets); disp: N×H×W; warped: N×H×W×3 or None.
    Rows: target, disparity (magma), warped source, |target − warped|.
    """
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    n = rgb.shape[0]
    rows = 2 if warped is None else 4
    h, w = rgb.shape[1:3]
    fig, axes = plt.subplots(rows, n, figsize=(2.6 * n * w / max(h, 1) / 3 + 1, 1.1 * rows + 0.5),
                             squeeze=False)
    for i in range(n):
        panels = [("target", rgb[i], None), ("disparity", disp[i], "magma")]
        if warped is not None:
            panels += [("warped source", np.clip(warped[i], 0, 1), None),
                       ("|target - warped|", np.abs(rgb[i] - warped[i]).mean(-1), "gray")]
        for r, (title, img, cmap) in enumerate(panels):
            ax = axes[r, i]
            ax.imshow(img, cmap=cmap)
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_ylabel(title, fontsize=7)
    _save_figure(fig, path)
    plt.close(fig)
    return path
