"""The prep configuration: what `savo prep` reads, how it selects, and what it writes.

Only the fields that change the bytes of the shards enter :func:`config_hash`;
how the work is run (workers, joblib backend, scheduler) does not.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

from savo.errors import ConfigError

#: Raw drives recorded as odometry sequences 09 and 10: left out of training by default.
TEST_DRIVES_RAW = ("2011_09_30_drive_0033", "2011_09_30_drive_0034")
#: Odometry sequences used for pose evaluation: left out of training by default.
TEST_SEQUENCES_ODOMETRY = ("09", "10")

#: Layouts of --data-root: KITTI trees, and your own footage (savo.prep.sources).
LAYOUTS = ("raw", "odometry", "frames", "video")
#: How the tasks run (savo.prep.parallel).
BACKENDS = ("auto", "fork", "loky", "dask")
#: Fields that say how the work is run, not what is written: not recorded.
_RUNTIME = ("out", "workers", "backend", "scheduler", "overwrite")
#: Fields that are recorded in the manifest but do not change any shard byte.
_UNHASHED = ("skip_bad_frames",)
#: Options of your own footage (``--layout frames`` or ``video``); not recorded for KITTI trees.
OWN_FIELDS = ("intrinsics", "fx", "fy", "cx", "cy", "guess_intrinsics", "fps_stride", "target_fps")


@dataclass(frozen=True)
class PrepConfig:
    """Everything that decides what `savo prep` writes.

    Sizes are (W, H) pixels of the stored frames; ``min_flow`` is the median
    flow magnitude in stored pixels below which a train/val frame counts as
    static; ``window`` is the shortest run written on the train/val splits.
    Layouts ``frames`` and ``video`` (your own footage, savo.prep.sources) take
    the camera from ``intrinsics`` (a file), ``fx fy cx cy`` or ``guess_intrinsics``
    (a horizontal field of view, degrees) and keep every ``fps_stride``-th frame
    (or the stride that brings each video to ``target_fps``).
    """

    data_root: Path
    layout: str
    out: Path
    split: str = "train"
    seqs: Optional[Tuple[str, ...]] = None
    drive_patterns: Tuple[str, ...] = ()
    exclude_scenes: Tuple[str, ...] = ()
    camera: Optional[str] = None
    size: Tuple[int, int] = (416, 128)
    flow: str = "farneback"
    flow_params: Dict[str, Any] = field(default_factory=dict)
    min_flow: float = 1.0
    window: int = 9
    val_fraction: float = 0.1
    seed: int = 0
    shard_frames: int = 1000
    include_test_drives: bool = False
    skip_bad_frames: bool = False
    workers: Optional[int] = None
    backend: str = "auto"
    scheduler: Optional[str] = None
    overwrite: bool = False
    intrinsics: Optional[Path] = None
    fx: Optional[float] = None
    fy: Optional[float] = None
    cx: Optional[float] = None
    cy: Optional[float] = None
    guess_intrinsics: Optional[float] = None
    fps_stride: Optional[int] = None
    target_fps: Optional[float] = None

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ConfigError(f"--layout must be raw, odometry, frames or video, not {self.layout!r}.")
        _check_own_options(self)
        if self.split not in ("train", "test"):
            raise ConfigError(f"--split must be train or test, not {self.split!r}.")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"--val-fraction {self.val_fraction} is outside [0, 1); use e.g. 0.1.")
        if self.window < 2:
            raise ConfigError(f"--window {self.window} is below 2; a run needs at least one flow field.")
        if self.shard_frames < 2:
            raise ConfigError(f"--shard-frames {self.shard_frames} is below 2; use e.g. 1000.")
        if self.min_flow < 0:
            raise ConfigError(f"--min-flow {self.min_flow} is negative; use e.g. 1.0 (pixels).")
        if self.backend not in BACKENDS:
            raise ConfigError(f"--backend must be auto, fork, loky or dask, not {self.backend!r}.")
        if self.backend == "fork" and "fork" not in multiprocessing.get_all_start_methods():
            raise ConfigError("--backend fork needs a platform that forks processes (Linux, macOS); "
                              "use --backend loky here.")
        if self.backend == "dask" and not self.scheduler:
            raise ConfigError("--backend dask needs --scheduler ADDRESS, e.g. tcp://10.0.0.1:8786.")
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"--workers {self.workers} is below 1; leave it out to use every core.")
        if min(self.size) < 8:
            raise ConfigError(f"--size {self.size[0]}x{self.size[1]} is too small; use at least 8 pixels a side.")

    def record(self, flow_params: Dict[str, Any]) -> Dict[str, Any]:
        """JSON-ready dict of the configuration, with the backend's effective parameters."""
        rec = asdict(self)
        rec["data_root"] = str(Path(self.data_root).resolve())
        for key in _RUNTIME:
            rec.pop(key)
        rec["size"] = list(self.size)
        rec["seqs"] = list(self.seqs) if self.seqs is not None else None
        rec["drive_patterns"] = list(self.drive_patterns)
        rec["exclude_scenes"] = sorted(self.exclude_scenes)
        rec["flow_params"] = dict(sorted(flow_params.items()))
        if self.layout in ("raw", "odometry"):
            for key in OWN_FIELDS:
                rec.pop(key)
        elif self.intrinsics is not None:
            rec["intrinsics"] = str(Path(self.intrinsics).resolve())
        if self.split == "test":  # a test split keeps every frame: these do not apply
            rec.update(min_flow=None, window=None, val_fraction=None)
        return rec


def _check_own_options(config: PrepConfig) -> None:
    """ConfigError for options of own footage that do not fit together (or are given for a KITTI tree)."""
    from savo.calibration import HOW_TO_CALIBRATE
    from savo.prep.sources import check_stride

    values = [config.fx, config.fy, config.cx, config.cy]
    given = [f"--{k.replace('_', '-')}" for k in OWN_FIELDS if getattr(config, k) is not None]
    if config.layout in ("raw", "odometry"):
        if given:
            raise ConfigError(f"{', '.join(given)} appl{'y' if len(given) > 1 else 'ies'} to --layout frames or "
                              f"video; a KITTI {config.layout} tree brings its own calibration and frame rate.")
        return
    if config.camera is not None:
        raise ConfigError(f"--camera applies to KITTI trees; --layout {config.layout} reads one camera.")
    ways = (config.intrinsics is not None) + any(v is not None for v in values) + (config.guess_intrinsics is not None)
    if ways == 0:
        raise ConfigError(f"--layout {config.layout} needs the camera's intrinsics, since savo learns depth and "
                          "motion by warping frames through them and a wrong K bends both; "
                          f"{HOW_TO_CALIBRATE}, or accept the error of a stated horizontal field of view with "
                          "--guess-intrinsics DEGREES.")
    if ways > 1:
        raise ConfigError("give the camera one way: --intrinsics FILE, --fx --fy --cx --cy, or --guess-intrinsics.")
    if any(v is not None for v in values) and None in values:
        missing = [n for n, v in zip(("--fx", "--fy", "--cx", "--cy"), values) if v is None]
        raise ConfigError(f"--fx --fy --cx --cy go together; {', '.join(missing)} missing (pixels of the frames).")
    check_stride(config.fps_stride, config.target_fps)


def config_hash(record: Dict[str, Any]) -> str:
    """Short sha256 of the fields of a config record that change the shards."""
    hashed = {k: v for k, v in record.items() if k not in _UNHASHED}
    return hashlib.sha256(json.dumps(hashed, sort_keys=True).encode()).hexdigest()[:16]


def parse_seqs(text: Optional[str]) -> Optional[Tuple[str, ...]]:
    """Parse ``00-08``, ``09,10`` or names (``s1,s2``), mixed by commas, into sequence names.

    A range ``A-B`` of integers yields names zero-padded to the width of ``A``.
    """
    if text is None or not text.strip():
        return None
    names = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        lo, sep, hi = item.partition("-")
        if sep and lo.isdigit() and hi.isdigit():
            if int(hi) < int(lo):
                raise ConfigError(f"--seqs range {item!r} runs backwards; write it as e.g. 00-08.")
            names.extend(str(i).zfill(len(lo)) for i in range(int(lo), int(hi) + 1))
        else:
            names.append(item)
    return tuple(dict.fromkeys(names))


def parse_flow_params(items: Tuple[str, ...]) -> Dict[str, Any]:
    """Parse ``KEY=VALUE`` strings; values are read as JSON when they parse (numbers, booleans)."""
    params: Dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--flow-param {item!r} is not KEY=VALUE; write it as e.g. winsize=15.")
        try:
            params[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            params[key.strip()] = value
    return params


def read_scene_list(path: Path) -> Tuple[str, ...]:
    """Drive names from an exclusion file.

    One entry per line; the first whitespace-separated token is used, so an
    Eigen split file (``2011_09_26/2011_09_26_drive_0002_sync 0000000069 l``)
    works as is. Folder prefixes and a ``_sync`` suffix are dropped; ``#``
    starts a comment.
    """
    from savo.errors import file_error

    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise file_error(path, f"cannot be read ({exc.strerror})", fix="give an existing scene list to --exclude-scenes")
    scenes = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            token = line.split()[0].rstrip("/").split("/")[-1]
            scenes.append(token[:-5] if token.endswith("_sync") else token)
    return tuple(dict.fromkeys(scenes))
