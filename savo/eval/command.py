"""`savo eval` behind the CLI: fill in the tree, checkpoint and output folder, then score.

Pose (``--seq``): the trajectory of ``--checkpoint``, ``--poses`` or ``--method``;
with none of them, the best checkpoint of ``--run NAME`` or of the most recent
run in ``runs/`` (:func:`savo.util.defaults.choose_checkpoint`). The tree is
``--data-root``, else the configured odometry tree (:mod:`savo.util.settings`).

Depth (``--depth``): with ``--split-file``, the Eigen protocol against projected
LiDAR on the raw tree (``depth.json``); with ``--seq``, dense depth maps of that
sequence (uint16 PNG, depth × 256, 0 = none: what ``savo synth`` writes beside the
images, or KITTI's annotated depth) from the folder beside the images or
``--depth-dir`` (``depth_<seq>.json``).

A checkpoint is not scored on drives its run was trained or validated on
(:mod:`savo.eval.overlap`) unless ``--allow-train-overlap``; the results JSON
records the check (``train_overlap``).

The first line printed names the tree and the checkpoint and why they were chosen.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Optional, Sequence

from savo.errors import ConfigError

if TYPE_CHECKING:
    from savo.util.settings import Settings


def run_eval_command(data_root: Optional[Path] = None, seq: Optional[str] = None,
                     checkpoint: Optional[Path] = None, run: Optional[str] = None, poses: Optional[Path] = None,
                     method: Optional[str] = None, depth: bool = False, split_file: Optional[Path] = None,
                     depth_dir: Optional[Path] = None, align: str = "sim3", device: str = "auto",
                     out: "Path | str | None" = None, segment_lengths: "str | Sequence[float] | None" = None,
                     settings: Optional["Settings"] = None, threads: Optional[int] = None,
                     batch: Optional[int] = None, allow_train_overlap: bool = False,
                     **_ignored) -> str:
    """Body of ``savo eval``; returns the printed summary (a Markdown table and the output paths).

    ``threads``: torch's CPU threads (None: as the machine says, savo.util.runtime.resolve_threads), set before
    anything else; ``allow_train_overlap``: score drives the checkpoint was trained on (module docstring);
    ``batch``: frames per network pass of a checkpoint's inference (None: savo.eval.infer.DEFAULT_BATCH).
    """
    from savo.util.defaults import choose_checkpoint, kitti_tree, results_folder
    from savo.eval.infer import DEFAULT_BATCH, check_batch
    from savo.util.runtime import set_threads
    from savo.util.settings import load_settings

    set_threads(threads)
    batch = check_batch(DEFAULT_BATCH if batch is None else batch)

    settings = settings if settings is not None else load_settings()
    if depth:
        if poses is not None or method is not None:
            raise ConfigError("savo eval --depth scores a checkpoint's depth; --poses and --method score "
                              "trajectories, so drop them or --depth.")
        if split_file is None and seq is None:
            raise ConfigError("savo eval --depth needs --split-file (the Eigen split, scored against LiDAR on the "
                              "raw tree) or --seq (a sequence with dense depth maps, as savo synth writes); pass one.")
        choice = choose_checkpoint(checkpoint, run)
        out = Path(out) if out is not None else results_folder(choice)
        if split_file is not None:
            if depth_dir is not None:
                raise ConfigError("--depth-dir goes with --depth --seq; the Eigen split (--split-file) is scored "
                                  "against LiDAR, so drop one of them.")
            return _depth_split(kitti_tree(settings, data_root, "raw", "savo eval --depth"), split_file, choice,
                                out, device, batch, allow_train_overlap)
        return _depth_dense(kitti_tree(settings, data_root, "odometry", "savo eval --depth"), seq, depth_dir,
                            choice, out, device, batch, allow_train_overlap)
    if seq is None:
        raise ConfigError("savo eval needs --seq (the odometry sequence to score, e.g. 09); pass it.")
    if depth_dir is not None or split_file is not None:
        raise ConfigError("--split-file and --depth-dir go with --depth; add --depth or drop them.")
    return _pose(settings, data_root, seq, checkpoint, run, poses, method, align, device, out, segment_lengths,
                 batch, allow_train_overlap)


def _speed(result) -> list:
    """The inference line of a result that holds the figures (a checkpoint's), else nothing."""
    if not result.get("inference_frames"):
        return []
    threads = f", {result['threads']} threads" if result.get("threads") else ""
    batch = f", batch {result['inference_batch']}" if result.get("inference_batch") else ""
    return ["", f"inference: {result['inference_frames']} frames in {result['inference_s']:.1f} s "
                f"({result['frames_per_s']:.1f} frames/s{batch}{threads})"]


def _stream_drive(stream) -> str:
    """The drive a stream of find_sequence belongs to (raw: its drive; odometry: the sequence)."""
    return stream.drive or stream.sequence


def _pose(settings, data_root, seq, checkpoint, run, poses, method, align, device, out, segment_lengths,
          batch, allow_train_overlap) -> str:
    from savo.eval.overlap import check_overlap
    from savo.util.defaults import choose_checkpoint, kitti_tree, results_folder
    from savo.eval.run import (evaluate_sequence, find_sequence, format_table, parse_lengths,
                               predictor_for)

    lengths = parse_lengths(segment_lengths)
    choice = None
    if poses is None and method is None:
        choice = choose_checkpoint(checkpoint, run)
        checkpoint = choice.path
    elif run is not None:
        raise ConfigError("--run picks a checkpoint to score; --poses and --method score something else, so pass "
                          "one of them.")
    name, predictor = predictor_for(poses=poses, method=method, checkpoint=checkpoint, device=device, batch=batch)
    tree = kitti_tree(settings, data_root, "odometry", "savo eval")
    stream = find_sequence(tree.value, seq)
    out = Path(out) if out is not None else results_folder(choice)
    overlap = (check_overlap(checkpoint, [_stream_drive(stream)], allow_train_overlap, f"sequence {stream.sequence}")
               if checkpoint is not None else None)
    lines = [_where(tree, choice)]
    result = evaluate_sequence(stream, predictor, name, out, align, lengths,
                               extra={"train_overlap": overlap.record()} if overlap else None)
    lines += [f"sequence {stream.sequence} ({stream.camera}, {result['frames']} frames, "
              f"{result['gt_length_m']:.1f} m), {align} alignment", "", format_table({name: result})]
    if result["kitti_note"]:
        lines += ["", f"note: {result['kitti_note']}."]
    lines += _speed(result)
    if overlap is not None and overlap.note():
        lines += ["", overlap.note()]
    lines += ["", f"wrote {out / (stream.sequence + '.json')}, {out / ('pred_' + stream.sequence + '.txt')}, "
                  f"{out / ('trajectory_' + stream.sequence + '.png')}"]
    return "\n".join(lines)


def _where(tree, choice) -> str:
    what = f"KITTI tree {tree.value} (from {tree.source})"
    return f"{what}; {choice.note}." if choice is not None else f"{what}."


def _notes(overlap) -> list:
    return ["", overlap.note()] if overlap.note() else []


def _depth_split(tree, split_file, choice, out: Path, device: str, batch: int, allow_train_overlap: bool) -> str:
    from savo.eval.depth import parse_split_file
    from savo.eval.overlap import check_overlap
    from savo.eval.run import depth_predictor, format_depth_bands, format_depth_table, run_depth_eval

    drives = dict.fromkeys(entry.folder for entry in parse_split_file(split_file))
    overlap = check_overlap(choice.path, drives, allow_train_overlap, f"the split file {split_file}")
    result = run_depth_eval(tree.value, split_file, depth_predictor(choice.path, device, batch), out,
                            extra={"train_overlap": overlap.record()})
    return "\n".join([_where(tree, choice),
                      f"depth, {result['images']} frames of {split_file}, {result['crop']} crop, median scaling",
                      "", format_depth_table(result, choice.path.name), "",
                      format_depth_bands(result, choice.path.name), *_speed({**result, "inference_batch": batch}),
                      *_notes(overlap), "", f"wrote {out / 'depth.json'}"])


def _depth_dense(tree, seq: str, depth_dir: Optional[Path], choice, out: Path, device: str, batch: int,
                 allow_train_overlap: bool) -> str:
    from savo.eval.infer import evaluate_depth_on_stream
    from savo.eval.overlap import check_overlap
    from savo.eval.run import find_sequence, format_depth_bands, format_depth_table, write_json

    stream = find_sequence(tree.value, seq)
    overlap = check_overlap(choice.path, [_stream_drive(stream)], allow_train_overlap, f"sequence {stream.sequence}")
    result = evaluate_depth_on_stream(choice.path, stream, depth_dir=depth_dir, device=device, batch=batch)
    result["checkpoint"] = str(choice.path)
    result["train_overlap"] = overlap.record()
    target = out / f"depth_{stream.sequence}.json"
    write_json(target, result)
    return "\n".join([_where(tree, choice),
                      f"depth, {result['images']} frames of sequence {stream.sequence} against the dense depth in "
                      f"{result['depth_dir']}, {result['crop']} crop, median scaling",
                      "", format_depth_table(result, choice.path.name), "", format_depth_bands(result, choice.path.name),
                      *_speed(result), *_notes(overlap), "", f"wrote {target}"])
