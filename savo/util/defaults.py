"""Defaults that chain: what each command reads and writes when the user does not say.

::

    savo prep    --data-root  the configured KITTI tree (raw, else odometry; see savo.util.settings)
                 --layout     detected from the tree
                 --out        cache/kitti (raw) or cache/kitti_odometry; a test split adds _test
    savo train   --data       cache/kitti (else cache/kitti_odometry, the other thing savo prep writes)
                 --out        runs/<ablation>
    savo eval    --data-root  the configured odometry tree (the raw tree for --split-file)
                 --checkpoint the best checkpoint (best.pt, else last.pt) of the most recent run in
                              runs/ (the run whose checkpoint was written last); --run NAME picks another
                 --out        results/<run> for a run's checkpoint, else results/
    savo predict --checkpoint as savo eval

Paths are relative to the working directory. Every function here returns what
it chose with a short phrase saying why, which the commands print, so a user
always sees which data, run and checkpoint a command used.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

from savo.errors import ConfigError, DataError, file_error
from savo.util.settings import KITTI_ENV, KittiNotConfigured, Setting, Settings

#: What `savo prep` writes by default, by layout (train split).
PREP_OUT = {"raw": Path("cache") / "kitti", "odometry": Path("cache") / "kitti_odometry"}
#: Where `savo train` puts runs by default, and where `savo eval` / `savo predict` look for them.
RUNS = Path("runs")
RESULTS = Path("results")


def prep_out(layout: str, split: str = "train") -> Path:
    """Default output folder of `savo prep` for ``layout`` and ``split``."""
    base = PREP_OUT[layout]
    return base if split == "train" else base.with_name(base.name + "_" + split)


@dataclass(frozen=True)
class PrepInputs:
    """The tree, layout and output folder `savo prep` uses, with the line that says where each came from."""

    data_root: Path
    layout: str
    out: Path
    note: str


def prep_inputs(settings: Settings, data_root: Optional[Path] = None, layout: Optional[str] = None,
                out: Optional[Path] = None, split: str = "train") -> PrepInputs:
    """Fill in `savo prep`'s --data-root, --layout and --out (module docstring)."""
    from savo.kitti import tree_layouts

    key = None  # the [kitti] setting the tree came from, when it did
    if data_root is not None:
        root = kitti_tree(settings, data_root, layout or "raw or odometry", "savo prep")
    else:
        key = layout or next((k for k in ("raw", "odometry") if settings.kitti_root(k)), None)
        if key is None:
            raise KittiNotConfigured(
                "savo prep needs a KITTI tree and none is configured: set SAVO_KITTI_RAW=DIR (or "
                "SAVO_KITTI_ODOMETRY=DIR) in the environment, or write `[kitti] raw = \"DIR\"` (or odometry) in "
                "savo.toml (or ~/.config/savo/config.toml), or pass --data-root DIR.")
        root = settings.require_kitti(key, command="savo prep")
    path = Path(root.value)
    how = "--layout"
    if layout is None:
        found = tree_layouts(path)
        if not found:
            raise file_error(path, f"holds no KITTI images (from {root.source})",
                             fix="expected <date>/<date>_drive_<NNNN>_sync/image_0X/data/*.png (raw) or "
                                 "sequences/NN/image_X/*.png (odometry)")
        if len(found) > 1:
            raise ConfigError(f"{path} holds both raw drives and odometry sequences; pass --layout raw or "
                              f"--layout odometry.")
        layout, how = found[0], "detected"
        if key is not None and key != layout:
            where = root.source if root.source == KITTI_ENV[key] else f"`[kitti] {key}` in {root.source}"
            raise ConfigError(f"{path} ({where}) holds a KITTI {layout} tree, not the {key} tree; point {where} "
                              f"at the {key} tree (and {KITTI_ENV[layout]} at this one).")
    target = Path(out) if out is not None else prep_out(layout, split)
    note = (f"KITTI {layout} tree {path} (from {root.source}), layout {layout} ({how}), "
            f"writing {target}{'' if out is not None else ' (the default --out)'}.")
    return PrepInputs(path, layout, target, note)


# --------------------------------------------------------------------------- train
def train_data() -> Setting:
    """Default --data of `savo train`: the first of cache/kitti, cache/kitti_odometry that holds a shard set."""
    for layout in ("raw", "odometry"):
        candidate = PREP_OUT[layout]
        if (candidate / "manifest.json").is_file():
            return Setting(candidate, "the default --data" if layout == "raw" else
                           f"the default --data, as {PREP_OUT['raw']} holds no shard set")
    raise ConfigError(f"savo train reads {PREP_OUT['raw']} by default (what `savo prep` writes from the KITTI raw "
                      f"tree) and it holds no shard set; run `savo prep` first or pass --data.")


def run_folder(ablation: str) -> Path:
    """Default --out of `savo train`: runs/<ablation>."""
    return RUNS / ablation


# --------------------------------------------------------------------------- runs and checkpoints
def run_checkpoint(folder: Path) -> Optional[Path]:
    """The checkpoint to score in a run folder: best.pt, else last.pt; None when it has neither."""
    for name in ("best.pt", "last.pt"):
        path = Path(folder) / "checkpoints" / name
        if path.is_file():
            return path
    return None


def find_runs(runs: Path = RUNS) -> List[Path]:
    """Run folders under ``runs`` that hold a checkpoint, the most recently written first."""
    runs = Path(runs)
    if not runs.is_dir():
        return []
    found = [p for p in runs.iterdir() if p.is_dir() and run_checkpoint(p) is not None]

    def written(folder: Path) -> float:
        return max(p.stat().st_mtime for p in (folder / "checkpoints").glob("*.pt"))

    return sorted(found, key=lambda p: (written(p), p.name), reverse=True)


@dataclass(frozen=True)
class CheckpointChoice:
    """A checkpoint and the run it belongs to (None for a loose file), with the phrase saying why."""

    path: Path
    run: Optional[str]
    note: str


def run_of(checkpoint: Path) -> Optional[Path]:
    """The run folder of a checkpoint at ``<run>/checkpoints/<name>.pt``, or None for a loose file."""
    parent = Path(checkpoint).parent
    if parent.name == "checkpoints" and (parent.parent / "config.json").is_file():
        return parent.parent
    return None


def choose_checkpoint(checkpoint: Optional[Path] = None, run: Optional[str] = None, runs: Path = RUNS,
                      command: str = "savo eval") -> CheckpointChoice:
    """--checkpoint as given, else the best checkpoint of --run NAME, else of the most recent run in ``runs``."""
    if checkpoint is not None and run is not None:
        raise ConfigError(f"{command} got both --checkpoint and --run; pass one.")
    if checkpoint is not None:
        folder = run_of(Path(checkpoint))
        return CheckpointChoice(Path(checkpoint), folder.name if folder else None, f"checkpoint {checkpoint}")
    if run is not None:
        folder = Path(run) if ("/" in str(run) or Path(run).is_absolute()) else Path(runs) / run
        if not folder.is_dir():
            names = [p.name for p in find_runs(runs)]
            have = f"{runs}/ holds {', '.join(names)}" if names else f"{runs}/ holds no trained run"
            raise ConfigError(f"--run {run}: {folder} is not a run folder ({have}); pass one of them or --checkpoint.")
        path = run_checkpoint(folder)
        if path is None:
            raise file_error(folder / "checkpoints", "holds neither best.pt nor last.pt",
                             fix=f"train it with `savo train --out {folder}` or pick another --run", cls=ConfigError)
        return CheckpointChoice(path, folder.name, f"checkpoint {path} (--run {run})")
    found = find_runs(runs)
    if not found:
        raise ConfigError(f"{command} scores the best checkpoint of the most recent run in {runs}/ by default, and "
                          f"there is none; train one with `savo train --ablation full`, or pass --checkpoint or "
                          f"--run.")
    path = run_checkpoint(found[0])
    others = f"; --run NAME picks another of {', '.join(p.name for p in found[1:])}" if len(found) > 1 else ""
    return CheckpointChoice(path, found[0].name, f"checkpoint {path} (the most recent run in {runs}/{others})")


def results_folder(choice: Optional[CheckpointChoice]) -> Path:
    """Default --out of `savo eval`: results/<run> for a run's checkpoint, else results/."""
    return RESULTS / choice.run if choice is not None and choice.run else RESULTS


def kitti_tree(settings: Settings, data_root: Optional[Path], layout: str, command: str) -> Setting:
    """--data-root as given (it must exist), else the configured tree of ``layout``."""
    if data_root is not None:
        found = Setting(Path(data_root), "--data-root")
        if not Path(data_root).is_dir():
            raise DataError(f"{data_root}: folder not found (--data-root); give the root of a KITTI {layout} tree.")
        return found
    return settings.require_kitti(layout, command=command)


def describe_settings(settings: Settings) -> str:
    """What ``savo config`` prints: the settings with their sources, then the defaults that chain, as they stand."""
    runs = find_runs()
    latest = run_checkpoint(runs[0]) if runs else None
    now = f"now {latest}" if latest else f"none yet in {RUNS}/"
    chain = "\n".join([
        "Defaults that chain, when the option is not given:",
        f"  savo prep     --data-root the raw tree (else odometry), --layout detected, "
        f"--out {PREP_OUT['raw']} (raw) or {PREP_OUT['odometry']}",
        f"  savo train    --data {PREP_OUT['raw']}, --out {RUNS}/<ablation>",
        f"  savo eval     --data-root the odometry tree, --checkpoint the best of the most recent run in {RUNS}/ "
        f"({now}), --out {RESULTS}/<run>",
        "  savo predict  --checkpoint as savo eval"])
    return settings.describe(chain)
