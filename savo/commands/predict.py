"""`savo predict`: run a trained checkpoint on your own images, a folder of frames or a video.

Writes under ``out`` (each file whole or not at all; docs/predict.md): ``depth/<stem>.png`` (KITTI's
uint16 depth × 256 at the image's size) and ``.npy``, ``preview/<stem>.png``, and for ``--dir`` /
``--video`` ``poses.txt`` (KITTI format, first = identity) and ``trajectory.png``; ``preview.mp4`` with
``--preview-video``. Depth and trajectory are in the network's scale (monocular: one unknown factor).

Frames are prepared as for training (:mod:`savo.eval.infer`): resized with area interpolation to the
run's shard size, then its training size. ``--dir`` and ``--video`` are consecutive frames (flow as the
checkpoint's prep computed it, the LSTM state carried); single images are independent, each the first
frame of a sequence for a sequential preset.
"""

from __future__ import annotations

from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

import numpy as np

from savo.errors import ConfigError, DataError, file_error
from savo.media import IMAGE_SUFFIXES
from savo.media import natural_key as _natural_key

#: Largest depth a 16-bit PNG of depth × 256 holds (metres).
MAX_PNG_DEPTH = 65535 / 256.0
#: Widest preview video (frame and disparity side by side), pixels.
PREVIEW_WIDTH = 1920
#: The preview video of --preview-video, under --out.
PREVIEW_VIDEO = "preview.mp4"


@dataclass
class PredictSummary:
    """What `savo predict` wrote."""

    out: Path
    checkpoint_note: str
    images: int
    notes: List[str] = field(default_factory=list)
    poses: Optional[Path] = None
    trajectory: Optional[Path] = None
    previews: bool = True
    video: Optional[Path] = None

    def __str__(self) -> str:
        lines = [f"savo predict: {self.checkpoint_note}; {self.images} images."]
        lines += [f"note: {n}" for n in self.notes]
        wrote = (f"wrote {self.images} depth maps to {self.out / 'depth'} (uint16 PNG of depth × 256, as KITTI, and "
                 f".npy; in the network's scale)" + (f" and previews to {self.out / 'preview'}" if self.previews else ""))
        if self.poses is not None:
            wrote += f"; the trajectory to {self.poses} (KITTI poses) and {self.trajectory}"
        if self.video is not None:
            wrote += f"; the preview video to {self.video}"
        return "\n".join(lines + [wrote + "."])


def _is_image(path: Path) -> bool:
    import cv2

    have = getattr(cv2, "haveImageReader", None)
    return bool(have(str(path))) if have is not None else path.suffix.lower() in IMAGE_SUFFIXES


def list_images(images: Sequence["Path | str"] = (), folder: "Path | str | None" = None) -> Tuple[List[Path], List[str]]:
    """The images to run, in order, and notes (files of ``folder`` that were not taken).

    Exactly one of ``images`` and ``folder``. A given file that is not an image, a
    folder without images, or two images with the same file stem (their outputs
    would collide) is a SavoError naming the file.
    """
    if bool(images) == (folder is not None):
        raise ConfigError("savo predict needs images: name them (savo predict A.png B.png) or give a folder of "
                          "consecutive frames with --dir, not both.")
    notes: List[str] = []
    if folder is not None:
        folder = Path(folder)
        if not folder.is_dir():
            raise file_error(folder, "folder not found", fix="give --dir a folder of consecutive frames",
                             cls=ConfigError)
        files = sorted((p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")), key=_natural_key)
        paths = [p for p in files if p.suffix.lower() in IMAGE_SUFFIXES]
        others = [p.name for p in files if p.suffix.lower() not in IMAGE_SUFFIXES]
        if not paths:
            raise file_error(folder, "holds no images", fix=f"give --dir a folder of {', '.join(IMAGE_SUFFIXES)} "
                             "frames", cls=ConfigError)
        if others:
            shown = ", ".join(others[:3]) + (f" and {len(others) - 3} more" if len(others) > 3 else "")
            notes.append(f"ignored {len(others)} file(s) of {folder} that are not images ({shown}).")
    else:
        paths = [Path(p) for p in images]
    for path in paths:
        if not path.is_file():
            raise file_error(path, "file not found", fix="give savo predict existing images", cls=DataError)
        if not _is_image(path):
            raise file_error(path, "is not an image savo can read", fix="give PNG or JPEG images (or any format "
                             "OpenCV reads)", cls=DataError)
    stems: dict = {}
    for path in paths:
        if path.stem in stems:
            raise file_error(path, f"has the same name as {stems[path.stem]}, so their depth maps would collide",
                             fix="predict them into different --out folders", cls=ConfigError)
        stems[path.stem] = path
    return paths, notes


def size_note(sizes: Sequence[Tuple[int, int]], shard_size: Tuple[int, int], train_size: Tuple[int, int]) -> Optional[str]:
    """The one line saying that images of another size than the training frames are resized, or None."""
    other = sorted({tuple(s) for s in sizes if tuple(s) != tuple(shard_size)})
    if not other:
        return None
    shown = ", ".join(f"{w}x{h}" for w, h in other[:3]) + (" and others" if len(other) > 3 else "")
    aspect = shard_size[0] / shard_size[1]
    stretched = any(abs((w / h) / aspect - 1) > 0.02 for w, h in other)
    chain = f"{shard_size[0]}x{shard_size[1]}" + (f", then {train_size[0]}x{train_size[1]}"
                                                  if tuple(train_size) != tuple(shard_size) else "")
    return (f"images of {shown} are resized as savo prep resizes KITTI (area interpolation) to the model's "
            f"{chain}{', stretching them to its aspect ratio' if stretched else ''}; depth is written at each "
            f"image's own size.")


def colourise(disp: np.ndarray) -> np.ndarray:
    """uint8 H×W×3 RGB of a disparity map (magma; 0 … 95th percentile, as monodepth2 shows disparity)."""
    import cv2

    top = float(np.percentile(disp, 95)) or 1.0
    grey = np.clip(disp / top * 255.0, 0, 255).astype(np.uint8)
    return cv2.cvtColor(cv2.applyColorMap(grey, cv2.COLORMAP_MAGMA), cv2.COLOR_BGR2RGB)


def depth_png(depth: np.ndarray) -> np.ndarray:
    """uint16 KITTI depth image (round(depth × 256), clipped to 1 … 65535 so that no pixel reads as 'none')."""
    return np.clip(np.rint(np.asarray(depth, dtype=np.float64) * 256.0), 1, 65535).astype(np.uint16)


def write_outputs(out: Path, path: Path, image: np.ndarray, disp: np.ndarray, preview_png: bool = True) -> np.ndarray:
    """depth/<stem>.png, depth/<stem>.npy and (``preview_png``) preview/<stem>.png of one image (atomic writes);
    returns the colourised disparity at the image's size."""
    from savo.util.atomic import atomic_path
    from savo.eval.infer import disp_to_depth
    from savo.kitti import write_png

    h, w = image.shape[:2]
    depth = disp_to_depth(disp, (w, h)).astype(np.float32)
    write_png(out / "depth" / f"{path.stem}.png", depth_png(depth))
    with atomic_path(out / "depth" / f"{path.stem}.npy") as tmp, open(tmp, "wb") as fh:
        np.save(fh, depth)
    preview = colourise(1.0 / np.maximum(depth, 1e-6))
    if preview_png:
        write_png(out / "preview" / f"{path.stem}.png", np.concatenate([image, preview], axis=0))
    return preview


def side_by_side(image: np.ndarray, preview: np.ndarray, width: int = PREVIEW_WIDTH) -> np.ndarray:
    """The frame beside its colourised disparity, scaled down (area) so the pair is at most ``width`` wide
    (even sides, as video codecs want)."""
    import cv2

    pair = np.concatenate([image, preview], axis=1)
    h, w = pair.shape[:2]
    s = min(1.0, width / w)
    size = (max(2, int(w * s) // 2 * 2), max(2, int(h * s) // 2 * 2))
    return pair if size == (w, h) else cv2.resize(pair, size, interpolation=cv2.INTER_AREA)


def predict(checkpoint: "Path | str", images: Sequence["Path | str"] = (), folder: "Path | str | None" = None,
            out: "Path | str" = Path("predictions"), batch_size: int = 8, device: str = "auto",
            progress: bool = True, checkpoint_note: Optional[str] = None,
            video: "Path | str | None" = None, fps_stride: Optional[int] = None,
            target_fps: Optional[float] = None, preview_video: bool = False,
            intrinsics: "Path | str | None" = None) -> PredictSummary:
    """Depth of every image (and, for ``folder`` or ``video``, the trajectory) with a savo checkpoint; see the
    module docstring.

    ``fps_stride`` / ``target_fps``:
    which frames of ``folder`` or ``video`` to run (as ``savo prep``'s); ``preview_video`` writes
    ``preview.mp4`` of a ``folder`` or ``video``; ``intrinsics`` (a calibration file with distortion)
    undistorts every image first, as ``savo prep --intrinsics`` did for training, and the outputs are
    those of the undistorted images.
    """
    import torch
    from tqdm import tqdm

    from savo.eval.infer import load, run_system
    from savo.kitti import read_image
    from savo.kitti.images import png_size
    from savo.prep.frames import resize_frame
    from savo.prep.sources import check_stride, frame_stride

    if not isinstance(batch_size, int) or batch_size < 1:
        raise ConfigError(f"--batch-size {batch_size} is not a positive number of images; use e.g. 8.")
    check_stride(fps_stride, target_fps)
    if video is not None:
        if images or folder is not None:
            raise ConfigError("savo predict takes one input: images, --dir FOLDER or --video FILE.")
        return _predict_video(checkpoint, Path(video), Path(out), batch_size, device, progress, checkpoint_note,
                              fps_stride, target_fps, preview_video, intrinsics)
    if folder is None and (fps_stride is not None or target_fps is not None or preview_video):
        raise ConfigError("--fps-stride, --target-fps and --preview-video apply to consecutive frames (--dir or "
                          "--video), not to single images.")
    paths, notes = list_images(images, folder)
    if folder is not None:
        paths = paths[::frame_stride(fps_stride, target_fps, None, Path(folder))]
    out = Path(out)
    undistort = Undistorter(intrinsics)
    system, source = load(checkpoint, device)
    source.undistort = undistort
    prep = source.prep
    note = size_note([png_size(p) for p in paths], prep.shard_size, prep.train_size)
    if note:
        notes.append(note)
    summary = PredictSummary(out, checkpoint_note or f"checkpoint {checkpoint}", len(paths), notes)
    bar = dict(unit="image", disable=not progress, dynamic_ncols=True)
    if folder is not None:
        run = run_system(system, source, paths, want_depth=True, progress=progress, batch=batch_size)
        with _preview(out, preview_video, PREVIEW_FPS) as write_frame:
            for path, disp in tqdm(list(zip(paths, run.disps)), desc="savo predict: writing", **bar):
                image = undistort(read_image(path), path)
                write_frame(image, write_outputs(out, path, image, disp))
        _trajectory(summary, run.poses, f"{Path(folder).name}: {len(paths)} frames, trajectory up to scale")
        summary.video = out / PREVIEW_VIDEO if preview_video else None
        return summary
    if system.history_frames:
        notes.append(f"{system.preset.name} is a sequence model: each image gets the depth of a first frame (no "
                     "motion code); give consecutive frames with --dir for depth from the sequence and the trajectory.")
    with tqdm(total=len(paths), desc="savo predict", **bar) as progress_bar:
        for start in range(0, len(paths), batch_size):
            chunk = paths[start:start + batch_size]
            originals = [undistort(read_image(p), p) for p in chunk]
            x = torch.cat([source.tensors(resize_frame(im, prep.shard_size), None)[0] for im in originals])
            with torch.no_grad():
                disp = system.first_frame_disparity(x)
            for path, image, d in zip(chunk, originals, disp[:, 0].float().cpu().numpy()):
                write_outputs(out, path, image, d)
            progress_bar.update(len(chunk))
    return summary


#: Frame rate of the preview video of a folder of frames (a video's keeps its own rate over the stride).
PREVIEW_FPS = 10.0


def _predict_video(checkpoint, video: Path, out: Path, batch_size: int, device: str, progress: bool,
                   checkpoint_note: Optional[str], fps_stride, target_fps,
                   preview_video: bool, intrinsics) -> PredictSummary:
    """:func:`predict` of the frames of a video: one pass through the networks, a second to write at full size."""
    import torch
    from tqdm import tqdm

    from savo.eval.infer import compose, load
    from savo.media import probe_video, read_video
    from savo.prep.sources import frame_stride

    info = probe_video(video)
    stride = frame_stride(fps_stride, target_fps, info.fps, video)
    numbers = list(range(0, info.frames, stride))
    undistort = Undistorter(intrinsics)
    undistort(np.zeros((info.size[1], info.size[0], 3), np.uint8), video)  # a calibration that does not fit: now
    system, source = load(checkpoint, device)
    source.undistort = undistort
    rate = f"{info.fps:g} fps" if info.fps else "no stated frame rate"
    notes = [f"{video.name} ({rate}): {len(numbers)} of its {info.frames} frames read"
             f"{'' if stride == 1 else f', one in {stride}'}."]
    note = size_note([info.size], source.prep.shard_size, source.prep.train_size)
    if note:
        notes.append(note)
    summary = PredictSummary(out, checkpoint_note or f"checkpoint {checkpoint}", len(numbers), notes, previews=False)
    frames = source.images(read_video(video, numbers, info.frames), "savo predict: inference", progress,
                           total=len(numbers))
    with torch.no_grad():
        run = system.predict_stream(frames, True, batch=batch_size)
    disps = run.disp[0].numpy()
    with _preview(out, preview_video, info.fps / stride if info.fps else PREVIEW_FPS) as write_frame:
        for n, image, disp in tqdm(zip(numbers, read_video(video, numbers, info.frames), disps), total=len(numbers),
                                   desc="savo predict: writing", unit="frame", disable=not progress):
            image = undistort(image, video)
            write_frame(image, write_outputs(out, Path(f"{n:06d}"), image, disp, preview_png=False))
    _trajectory(summary, compose(run.T_src_tgt[0].double().numpy()),
                f"{video.name}: {len(numbers)} frames, trajectory up to scale")
    summary.video = out / PREVIEW_VIDEO if preview_video else None
    return summary


class Undistorter:
    """``undistort(image, where) -> image``: the camera of a calibration file removed from images (remap maps
    made once per image size, as savo prep makes them); images as they are without a file or distortion."""

    def __init__(self, intrinsics: "Path | str | None") -> None:
        from savo.calibration import read_calibration

        self.camera = read_calibration(intrinsics) if intrinsics is not None else None
        self.maps: dict = {}

    def __call__(self, image: np.ndarray, where: "Path | str") -> np.ndarray:
        if self.camera is None:
            return image
        import cv2

        size = (image.shape[1], image.shape[0])
        if size not in self.maps:
            intr = self.camera.at(size, where)
            self.maps[size] = intr.undistort_maps() if intr.distorted else None
        maps = self.maps[size]
        return image if maps is None else cv2.remap(image, maps[0], maps[1], cv2.INTER_LINEAR)


@contextmanager
def _preview(out: Path, wanted: bool, fps: float):
    """Yield ``write(image, colourised disparity)``: a frame of ``out/preview.mp4`` when ``wanted``, else nothing.
    Every frame is fitted to the size of the first (a folder may hold frames of several sizes)."""
    if not wanted:
        yield lambda image, preview: None
        return
    import cv2

    from savo.media import video_writer

    state: dict = {}
    with ExitStack() as stack:
        def write(image: np.ndarray, preview: np.ndarray) -> None:
            pair = side_by_side(image, preview)
            if "write" not in state:
                state["size"] = (pair.shape[1], pair.shape[0])
                state["write"] = stack.enter_context(video_writer(out / PREVIEW_VIDEO, fps, state["size"]))
            if (pair.shape[1], pair.shape[0]) != state["size"]:
                pair = cv2.resize(pair, state["size"], interpolation=cv2.INTER_AREA)
            state["write"](pair)

        yield write


def _trajectory(summary: PredictSummary, poses: np.ndarray, title: str) -> None:
    """Write poses.txt (KITTI format) and trajectory.png of a stream's ``poses`` (T_w_c) into the summary's folder."""
    from savo.eval.run import plot_trajectories
    from savo.kitti import write_poses

    summary.poses, summary.trajectory = summary.out / "poses.txt", summary.out / "trajectory.png"
    write_poses(summary.poses, poses)
    plot_trajectories(summary.trajectory, None, {"prediction (network scale)": poses}, title)


def run_predict_command(*, images: Sequence[Path] = (), folder: Optional[Path] = None,
                        checkpoint: Optional[Path] = None, run: Optional[str] = None,
                        out: "Path | str" = Path("predictions"), batch_size: int = 8, device: str = "auto",
                        progress: bool = True, video: Optional[Path] = None,
                        fps_stride: Optional[int] = None, target_fps: Optional[float] = None,
                        preview_video: bool = False, intrinsics: Optional[Path] = None, **_ignored) -> str:
    """Body of ``savo predict``: pick the checkpoint (:func:`savo.util.defaults.choose_checkpoint`), predict, summarise."""
    from savo.util.defaults import choose_checkpoint

    choice = choose_checkpoint(checkpoint, run, command="savo predict")
    return str(predict(choice.path, images=tuple(images), folder=folder, out=out, batch_size=batch_size,
                       device=device, progress=progress, checkpoint_note=choice.note, video=video, fps_stride=fps_stride, target_fps=target_fps, preview_video=preview_video,
                       intrinsics=intrinsics))
