"""Running a trained checkpoint over frames: trajectories, depth maps, and depth against dense ground truth.

Frames are prepared exactly as ``savo prep`` prepared the training shards: read,
resized with ``cv2.INTER_AREA`` to the shard size, flow between consecutive
resized grayscale frames with the flow backend and parameters the shards were
made with (the checkpoint's ``prep`` record; older checkpoints name their
shard set's ``manifest.json`` through ``data``); when the run trained at another size
than the shards', frames and flow are then resized as the training loader
does (:func:`savo.train.data.resize_window`). Camera intrinsics are not needed:
no network takes K.

Conventions (docs/conventions.md): ``T_src_tgt`` (src = t−1, tgt = t) maps
points of camera t into camera t−1, so the trajectory composes as
``T_w_c[t] = T_w_c[t−1] @ T_src_tgt`` with ``T_w_c[0] = I``. Depth is
``1 / disparity`` (up to scale).

A stream runs through :meth:`SavoSystem.predict_stream` of the checkpoint's
system, whatever its kind: the sequential model goes frame by frame carrying
the LSTM state, the snippet model (``sfmlearner``) reads each step off the
snippet centred on its target (savo.train.snippet). ``batch`` (default
:data:`DEFAULT_BATCH`) frames go through DispNet (and PoseNet, and the flow
encoder) per pass; the LSTM still steps frame by frame, and the results equal
those of ``batch=1`` to float rounding (tested to 1e-5). The Eigen protocol's
depth predictor batches test frames the same way (:func:`depth_predictor`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from savo.errors import CheckpointError, DataError, ShardError, file_error
from savo.prep.manifest import prep_record, read_manifest

#: Frames per network pass of checkpoint inference (``savo eval --batch``).
DEFAULT_BATCH = 16


@dataclass(frozen=True)
class FramePrep:
    """How a run's frames were made: shard size (W, H), training size (W, H), flow backend and parameters."""

    shard_size: Tuple[int, int]
    train_size: Tuple[int, int]
    flow: str
    flow_params: Dict[str, Any]


def frame_prep(description: Dict[str, Any], checkpoint: "Path | str") -> FramePrep:
    """The FramePrep of a run description (config.json content).

    Taken from the description's ``prep`` record (written by the trainer), else, for older
    checkpoints, from the manifest of the shard set it was trained on; CheckpointError naming
    the checkpoint when neither is there.
    """
    cfg = description.get("config", {})
    train_size = tuple(int(v) for v in (cfg.get("size") or description["model_config"]["size"]))
    prep = description.get("prep") or {}
    if not (prep.get("flow") and prep.get("size")):  # not recorded in the checkpoint: its shard set's manifest
        try:
            prep = prep_record(read_manifest(Path(str(cfg.get("data", "")))))
        except ShardError as exc:
            raise file_error(checkpoint, f"was trained on {cfg.get('data')!r}, whose manifest.json (which names "
                             "the flow backend) cannot be read",
                             fix="run from the folder it was trained in or restore the shard set",
                             cls=CheckpointError) from exc
        if not prep["flow"] or not prep["size"]:
            raise file_error(checkpoint, f"was trained on {cfg.get('data')!r}, whose manifest.json records no "
                             "flow backend or size", fix="re-prep the data with `savo prep` and retrain",
                             cls=CheckpointError)
    return FramePrep(tuple(int(v) for v in prep["size"]), train_size, str(prep["flow"]),
                     dict(prep.get("flow_params") or {}))


class FrameSource:
    """Turns image paths into network inputs (1×3×H×W in [0, 1] and 1×2×H×W flow, px of the training size)."""

    def __init__(self, prep: FramePrep, device: "torch.device | str") -> None:
        from savo.prep.flow import load_backend

        self.prep = prep
        self.device = device
        self.backend = load_backend(prep.flow, **prep.flow_params)
        self.undistort = None  # savo predict --intrinsics: ``undistort(image, where) -> image`` before resizing

    def tensors(self, rgb: np.ndarray, flow: Optional[np.ndarray]):
        """Torch inputs at the training size from a shard-size frame and the flow into it (or None)."""
        import torch

        from savo.train.data import resize_window

        x = torch.from_numpy(rgb).permute(2, 0, 1)[None].float().div_(255.0)
        f = torch.from_numpy(np.ascontiguousarray(flow, dtype=np.float32)).permute(2, 0, 1)[None] \
            if flow is not None else torch.zeros(1, 2, *x.shape[-2:])
        if self.prep.train_size != self.prep.shard_size:
            x, f, _ = resize_window(x, f, torch.eye(3), self.prep.train_size)
        return x.to(self.device), (f.to(self.device) if flow is not None else None)

    def sequence(self, paths: Sequence["Path | str"], desc: str = "", progress: bool = True):
        """Yield (rgb tensor, flow tensor or None) for consecutive frames, with a progress bar."""
        from savo.kitti import read_image

        yield from self.images((read_image(p) for p in paths), desc, progress, total=len(paths))

    def images(self, images: Iterable[np.ndarray], desc: str = "", progress: bool = True,
               total: Optional[int] = None):
        """As :meth:`sequence`, for consecutive uint8 RGB frames of any size (a video's frames)."""
        from tqdm import tqdm

        from savo.prep.frames import resize_frame, to_gray

        last_gray = None
        for image in tqdm(images, desc=desc, unit="frame", disable=not progress, leave=False, total=total):
            if self.undistort is not None:
                image = self.undistort(image, desc)
            rgb = resize_frame(image, self.prep.shard_size)
            gray = to_gray(rgb)
            flow = self.backend(last_gray, gray) if last_gray is not None else None
            last_gray = gray
            yield self.tensors(rgb, flow)


@dataclass
class StreamRun:
    """What one pass over a stream gives: T_w_c (N, 4, 4) and, if asked, disparities (N, H, W) at training size;
    ``seconds`` of the whole pass (reading frames, flow and networks) and the ``batch`` it ran with."""

    poses: np.ndarray
    disps: Optional[np.ndarray]
    seconds: float = 0.0
    batch: int = 1

    @property
    def frames_per_s(self) -> float:
        return len(self.poses) / self.seconds if self.seconds > 0 else float("nan")

    def info(self) -> Dict[str, Any]:
        """The inference figures a results JSON records: frames, seconds, frames/s, batch, threads."""
        import torch

        return {"inference_frames": len(self.poses), "inference_s": self.seconds,
                "frames_per_s": self.frames_per_s, "inference_batch": self.batch,
                "threads": torch.get_num_threads()}


def compose(T_src_tgt: Sequence[np.ndarray]) -> np.ndarray:
    """(N, 4, 4) T_w_c from N−1 relative poses T_{t−1,t}: ``T_w_c[t] = T_w_c[t−1] @ T_{t−1,t}``, T_w_c[0] = I."""
    poses = [np.eye(4)]
    for T in T_src_tgt:
        poses.append(poses[-1] @ np.asarray(T, dtype=np.float64))
    return np.stack(poses)


def check_batch(batch: Any) -> int:
    """``batch`` as a frame count; ConfigError naming --batch unless a positive integer."""
    from savo.errors import ConfigError

    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ConfigError(f"--batch {batch} is invalid: it is the number of frames per network pass, so pass a "
                          f"positive whole number such as {DEFAULT_BATCH}.")
    return batch


def run_system(system, source: FrameSource, paths: Sequence["Path | str"], want_depth: bool = False,
               progress: bool = True, batch: int = DEFAULT_BATCH) -> StreamRun:
    """Run ``system`` (eval mode) over the frames ``paths`` in order (its ``predict_stream``), ``batch`` frames
    per network pass."""
    import torch

    if len(paths) == 0:
        raise DataError("The stream holds no frames; give a sequence with images.")
    batch = check_batch(batch)
    start = time.perf_counter()
    with torch.no_grad():
        run = system.predict_stream(source.sequence(paths, "inference", progress), want_depth, batch=batch)
    disps = run.disp[0].numpy() if want_depth else None
    return StreamRun(compose(run.T_src_tgt[0].double().numpy()), disps, time.perf_counter() - start, batch)


def load(checkpoint: "Path | str", device: str = "auto"):
    """(system in eval mode, FrameSource) of a checkpoint; CheckpointError for a foreign or other-version file."""
    from savo.util.runtime import resolve_device
    from savo.train.checkpoint import load_system

    dev = resolve_device(device)
    system, description = load_system(Path(checkpoint), dev)
    return system, FrameSource(frame_prep(description, checkpoint), dev)


def predict_trajectory(checkpoint: "Path | str", stream, device: str = "auto",
                       progress: bool = True, batch: int = DEFAULT_BATCH) -> np.ndarray:
    """(N, 4, 4) T_w_c of every frame of ``stream`` (first = I, in the network's scale)."""
    system, source = load(checkpoint, device)
    return run_system(system, source, stream.image_paths, progress=progress, batch=batch).poses


def disp_to_depth(disp: np.ndarray, size: Tuple[int, int]) -> np.ndarray:
    """Depth = 1/disparity resized (bilinear) to ``size`` = (W, H)."""
    import cv2

    depth = 1.0 / np.maximum(disp.astype(np.float32), 1e-6)
    return cv2.resize(depth, tuple(size), interpolation=cv2.INTER_LINEAR)


def predict_stream(checkpoint: "Path | str", stream, device: str = "auto", progress: bool = True,
                   batch: int = DEFAULT_BATCH) -> Tuple[np.ndarray, List[np.ndarray]]:
    """One pass over ``stream``: (N, 4, 4) T_w_c and the depth of each frame at its original size."""
    from savo.kitti import stream_image_size

    system, source = load(checkpoint, device)
    run = run_system(system, source, stream.image_paths, want_depth=True, progress=progress, batch=batch)
    size = stream_image_size(stream)
    return run.poses, [disp_to_depth(d, size) for d in run.disps]


def predict_depth_sequence(checkpoint: "Path | str", stream, device: str = "auto",
                           progress: bool = True, batch: int = DEFAULT_BATCH) -> List[np.ndarray]:
    """Depth (up to scale) of each frame of ``stream`` at its original image size, the LSTM state carried."""
    return predict_stream(checkpoint, stream, device=device, progress=progress, batch=batch)[1]


def previous_frames(image_path: "Path | str", count: int) -> List[Path]:
    """Up to ``count`` frames before ``image_path`` in its folder (same name width and suffix), oldest first.

    Stops at the first missing frame number going back.
    """
    path = Path(image_path)
    stem = path.stem
    if not stem.isdigit():
        return []
    found = []
    for k in range(1, count + 1):
        n = int(stem) - k
        candidate = path.with_name(f"{n:0{len(stem)}d}{path.suffix}")
        if n < 0 or not candidate.is_file():
            break
        found.append(candidate)
    return found[::-1]


def depth_predictor(checkpoint: "Path | str", device: str = "auto",
                    batch: int = DEFAULT_BATCH) -> Callable[[Path], np.ndarray]:
    """``image_path -> H×W depth`` at the image's original size, for :func:`savo.eval.run.run_depth_eval`.

    Sequential presets first run the up to ``seq_len − 1`` frames before the test frame in
    its folder (where they exist) through the sequence model, from a fresh state.
    The callable's ``many(paths)`` gives the depths of a list of test frames, ``batch`` at a
    time: frames whose windows (history + frame) have the same length go through the
    networks side by side (the batch dimension), each from its own fresh state, which gives
    what one call per frame gives.
    """
    from savo.kitti.images import png_size

    system, source = load(checkpoint, device)
    history = system.history_frames
    batch = check_batch(batch)

    def predict(image_path: Path) -> np.ndarray:
        return many([image_path])[0]

    def many(image_paths: Sequence["Path | str"]) -> List[np.ndarray]:
        import torch

        windows = [previous_frames(p, history) + [Path(p)] for p in image_paths]
        found: Dict[int, np.ndarray] = {}
        by_length: Dict[int, List[int]] = {}
        for i, window in enumerate(windows):
            by_length.setdefault(len(window), []).append(i)
        for members in by_length.values():
            for group in range(0, len(members), batch):
                idx = members[group:group + batch]
                inputs = [list(source.sequence(windows[i], progress=False)) for i in idx]
                frames = [(torch.cat([w[t][0] for w in inputs], 0),
                           None if inputs[0][t][1] is None else torch.cat([w[t][1] for w in inputs], 0))
                          for t in range(len(inputs[0]))]
                with torch.no_grad():
                    run = system.predict_stream(iter(frames), True, batch=len(frames))
                for k, i in enumerate(idx):
                    path = Path(image_paths[i])
                    size = png_size(path) if path.suffix.lower() == ".png" else _image_size(path)
                    found[i] = disp_to_depth(run.disp[k, -1].numpy(), size)
        return [found[i] for i in range(len(windows))]

    predict.many = many  # type: ignore[attr-defined]
    predict.batch = batch  # type: ignore[attr-defined]
    return predict


def _image_size(path: "Path | str") -> Tuple[int, int]:
    from savo.kitti import read_image

    image = read_image(path)
    return image.shape[1], image.shape[0]


# --------------------------------------------------------------------------- dense ground truth
#: Crop of the dense-depth protocol: KITTI's Garg crop (the same fractions of rows and columns as on
#: the Eigen split), so synthetic and KITTI depth tables read alike; ``crop="none"`` scores every pixel.
DENSE_CROP = "garg"


def read_depth_png(path: "Path | str") -> np.ndarray:
    """H×W depth in metres from a uint16 PNG of depth × 256 (0 = no depth → 0)."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 2 or image.dtype != np.uint16:
        raise file_error(path, "is not a 16-bit single-channel depth PNG",
                         fix="write depth × 256 as uint16 with 0 for no depth (as savo synth does)")
    return image.astype(np.float64) / 256.0


def depth_gt_paths(stream, depth_dir: "Path | str") -> List[Path]:
    """The dense depth PNG of each frame of ``stream`` in ``depth_dir`` (same file stem); DataError if one is missing."""
    depth_dir = Path(depth_dir)
    paths = [depth_dir / f"{Path(p).stem}.png" for p in stream.image_paths]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise file_error(missing[0], f"is missing ({len(missing)} of {len(paths)} depth maps of sequence "
                         f"{stream.sequence} are)", fix="give the folder of the stream's dense depth PNGs")
    return paths


def dense_depth_dir(stream) -> Optional[Path]:
    """Where savo synth puts a stream's dense depth (odometry ``depth_N``, raw ``depth_0N/data``), if it exists."""
    folder = Path(stream.image_paths[0]).parent
    name = stream.camera.replace("image", "depth")
    candidate = folder.parent.parent / name / "data" if folder.name == "data" else folder.parent / name
    return candidate if candidate.is_dir() else None


def evaluate_depth_on_stream(checkpoint: "Path | str", stream, depth_dir: "Path | str | None" = None,
                             device: str = "auto", crop: str = DENSE_CROP, max_depth: float = 80.0,
                             progress: bool = True, batch: int = DEFAULT_BATCH) -> Dict[str, Any]:
    """Depth errors of a checkpoint on every frame of ``stream`` against dense depth PNGs.

    Runs :func:`predict_depth_sequence`, then :func:`score_depths_on_stream`; the result also holds
    ``inference_frames``, ``inference_s``, ``frames_per_s`` (the prediction pass) and ``inference_batch``.
    """
    import torch

    gt_dir = _dense_dir_or_error(stream, depth_dir)
    depth_gt_paths(stream, gt_dir)  # missing ground truth fails before the prediction runs
    start = time.perf_counter()
    preds = predict_depth_sequence(checkpoint, stream, device=device, progress=progress, batch=batch)
    seconds = time.perf_counter() - start
    result = score_depths_on_stream(stream, preds, gt_dir, crop=crop, max_depth=max_depth)
    result.update({"inference_frames": len(preds), "inference_s": seconds,
                   "frames_per_s": len(preds) / seconds if seconds > 0 else float("nan"),
                   "inference_batch": batch, "threads": torch.get_num_threads()})
    return result


def read_dense_depths(stream, depth_dir: "Path | str | None" = None) -> Tuple[Path, List[np.ndarray]]:
    """(the folder, H×W depth in metres of every frame of ``stream``) from its dense depth PNGs.

    ``depth_dir`` defaults to :func:`dense_depth_dir`; DataError naming the folder or file that is missing.
    """
    depth_dir = Path(_dense_dir_or_error(stream, depth_dir))
    return depth_dir, [read_depth_png(p) for p in depth_gt_paths(stream, depth_dir)]


def score_depths_on_stream(stream, preds: List[np.ndarray], depth_dir: "Path | str | None" = None,
                           crop: str = DENSE_CROP, max_depth: float = 80.0) -> Dict[str, Any]:
    """Depth errors of predicted depths (one per frame of ``stream``) against its dense depth PNGs.

    ``depth_dir`` defaults to :func:`dense_depth_dir`. Uses
    :func:`savo.eval.depth.evaluate_depth_maps` (per-image median scaling, cap
    1e-3..``max_depth`` m) with the crop of the KITTI protocol by default
    (``DENSE_CROP`` = ``garg``: the same fractions of rows and columns as on KITTI's
    Eigen split), so synthetic and KITTI depth tables read alike; ``crop="none"``
    scores every pixel with ground truth. ``by_depth``: the Abs Rel split by band of true
    depth (:func:`savo.eval.depth.abs_rel_by_depth`).
    """
    from savo.eval.depth import abs_rel_by_depth, evaluate_depth_maps

    depth_dir, gts = read_dense_depths(stream, depth_dir)
    result = evaluate_depth_maps(gts, preds, crop=crop, max_depth=max_depth)
    result["by_depth"] = abs_rel_by_depth(gts, preds, crop=crop, max_depth=max_depth)
    result.update({"sequence": stream.sequence, "depth_dir": str(depth_dir), "crop": crop})
    return result


def _dense_dir_or_error(stream, depth_dir: "Path | str | None"):
    if depth_dir is None:
        depth_dir = dense_depth_dir(stream)
        if depth_dir is None:
            raise file_error(Path(stream.image_paths[0]).parent, "has no dense depth folder beside it",
                             fix="pass depth_dir or evaluate depth with the Eigen split (--split-file)")
    return depth_dir
