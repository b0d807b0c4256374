"""The ``savo`` command line: a thin click layer over the library.

Each command parses its options, calls one library function and prints its
summary. Library modules are imported inside the commands, so ``savo --help``
starts instantly. Errors a user can cause are :class:`savo.errors.SavoError`;
they are printed as one line and the process exits with status 2. Any other
exception is a bug: one line names it (type, message, where in savo) and the
process exits 1. ``--debug`` shows the traceback instead of either line.
"""

from __future__ import annotations

import contextlib
import sys
import traceback
from pathlib import Path
from typing import Optional, Tuple

import click

from savo import __version__
from savo.errors import SavoError

EXIT_USAGE = 2
EXIT_BUG = 1


def parse_size(value: Optional[str]) -> Optional[Tuple[int, int]]:
    """Parse ``WxH`` into (W, H) pixels."""
    if value is None:
        return None
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{value!r} is not a size; write it as WxH, e.g. 416x128.")
    if w <= 0 or h <= 0:
        raise click.BadParameter(f"{value!r} has a non-positive side; write it as WxH, e.g. 416x128.")
    return w, h


class GroupedCommand(click.Command):
    """A command whose --help lists its options under headings (``groups``: heading → option names)."""

    groups: Tuple[Tuple[str, Tuple[str, ...]], ...] = ()

    def format_options(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        records = {p.name: p.get_help_record(ctx) for p in self.get_params(ctx)}
        listed = {name for _, names in self.groups for name in names}
        sections = [(heading, [records[n] for n in names if records.get(n)]) for heading, names in self.groups]
        sections.append(("Other options", [r for n, r in records.items() if r and n not in listed]))
        for heading, rows in sections:
            if rows:
                with formatter.section(heading):
                    formatter.write_dl(rows)


def grouped(*groups: Tuple[str, Tuple[str, ...]]) -> type:
    """A :class:`GroupedCommand` class with these option groups (for ``@cli.command(cls=...)``)."""
    return type("Grouped", (GroupedCommand,), {"groups": tuple(groups)})


#: savo train's options by purpose (its --help headings).
TRAIN_GROUPS = (
    ("Data", ("data", "seq_len", "size", "workers")),
    ("Model", ("ablation", "width_mult", "compile")),
    ("Loss and optimisation", ("steps", "epochs", "batch_size", "lr", "critic_steps", "grad_clip", "seed",
                               "skip_nonfinite")),
    ("Run folder and logging", ("out", "resume", "overwrite", "log_every", "val_every", "ckpt_every",
                                "tensorboard")),
    ("Configuration", ("config_file", "overrides")),
    ("Machine", ("device", "threads")),
)


def _size_option(default: Optional[str], help_text: str):
    return click.option("--size", default=default, show_default=default is not None,
                        callback=lambda ctx, p, v: parse_size(v), help=help_text)


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="savo")
@click.option("--debug", is_flag=True, help="Show the full traceback on errors.")
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """savo: self-supervised deep visual odometry on KITTI.

    \b
    Pipeline:  savo synth | KITTI | your video  ->  savo prep  ->  savo train  ->  savo eval
    (savo predict: your images and videos; savo export: ONNX)
    Quick look at everything on a laptop:  savo demo

    \b
    Where KITTI lives, said once: SAVO_KITTI_RAW / SAVO_KITTI_ODOMETRY, or [kitti] raw / odometry
    in ./savo.toml or ~/.config/savo/config.toml (also defaults of every command); see savo config.
    """
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug
    from savo.util.settings import load_settings

    try:  # savo.toml and the environment: defaults of every command (savo config shows them)
        ctx.obj["settings"] = load_settings(commands=cli.commands)
        ctx.default_map = ctx.obj["settings"].default_map
    except SavoError as exc:  # raised by the command that runs, so that --help still works
        ctx.obj["settings"] = exc


def _settings():
    """The settings the group loaded (raising their error now, if they had one)."""
    found = (click.get_current_context().find_root().obj or {}).get("settings")
    if isinstance(found, Exception):
        raise found
    if found is None:  # a command invoked without the group (tests of a single command)
        from savo.util.settings import load_settings

        found = load_settings(commands=cli.commands)
    return found


# --------------------------------------------------------------------------- synth
@cli.command()
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Dataset root to write (must be empty unless --overwrite).")
@click.option("--layout", type=click.Choice(["raw", "odometry"]), default="raw", show_default=True,
              help="KITTI layout to write.")
@click.option("--drives", type=int, default=1, show_default=True, help="Number of drives / sequences.")
@click.option("--frames", type=int, default=100, show_default=True, help="Frames per drive (at --fps).")
@click.option("--fps", type=float, default=10.0, show_default=True,
              help="Frame rate, a multiple of 10: at 30, frames 0, 3, 6, ... are the 10 fps drive's frames.")
@_size_option("1242x375", "Image size WxH.")
@click.option("--seed", type=int, default=0, show_default=True, help="World seed; same seed, same bytes.")
@click.option("--stereo", is_flag=True, help="Also render the right camera (image_03 / image_3).")
@click.option("--overwrite", is_flag=True, help="Replace the contents of a non-empty --out.")
@click.option("--workers", type=int, default=1, show_default=True,
              help="Processes rendering frames (the output bytes do not depend on it).")
@click.option("--masks", is_flag=True,
              help="Also write a mask of the independently moving cars beside each depth map "
                   "(moving_02/ or moving_2/, 255 = moving).")
def synth(out, layout, drives, frames, fps, size, seed, stereo, overwrite, workers, masks):
    """Render a synthetic street world in a real KITTI layout, with exact ground truth.

    \b
    Examples:
      savo synth --out data/synth_raw --layout raw --drives 3 --frames 200 --size 416x128
      savo synth --out data/synth_odo --layout odometry --drives 1 --stereo
    """
    _settings()  # a broken savo.toml stops every command, not only those that read KITTI
    from savo.synth import synthesize

    summary = synthesize(out=out, layout=layout, drives=drives, frames=frames, size=size,
                         seed=seed, stereo=stereo, overwrite=overwrite, workers=workers, masks=masks, fps=fps)
    click.echo(str(summary))


# --------------------------------------------------------------------------- prep
@cli.command()
@click.option("--data-root", type=click.Path(path_type=Path),
              help="Root of a KITTI raw or odometry tree (or savo synth output) [default: the configured raw "
                   "tree, else odometry; see savo config]; with --layout frames/video your own footage.")
@click.option("--layout", type=click.Choice(["raw", "odometry", "frames", "video"]),
              help="Layout of --data-root: a KITTI tree [default: detected], or your own footage: frames (a folder "
                   "of frames, or of such folders), video (a video file or a folder of videos).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path),
              help="Output folder [default: cache/kitti (raw) or cache/kitti_odometry; _test added for --split test; "
                   "cache/<name> for frames/video].")
@click.option("--intrinsics", type=click.Path(dir_okay=False, path_type=Path),
              help="frames/video: the camera's calibration: OpenCV YAML/XML/JSON (camera_matrix, "
                   "distortion_coefficients), a KITTI calib.txt, or the 9 numbers of K.")
@click.option("--fx", type=float, default=None, help="frames/video: focal length x in pixels (with --fy --cx --cy).")
@click.option("--fy", type=float, default=None, help="frames/video: focal length y in pixels.")
@click.option("--cx", type=float, default=None, help="frames/video: principal point x in pixels.")
@click.option("--cy", type=float, default=None, help="frames/video: principal point y in pixels.")
@click.option("--guess-intrinsics", type=float, default=None, metavar="FOV_DEG",
              help="frames/video without a calibration: assume this horizontal field of view in degrees "
                   "(principal point at the centre, no distortion), accepting the error.")
@click.option("--fps-stride", type=int, default=None, help="frames/video: keep every Nth frame (e.g. 3 for 30 fps).")
@click.option("--target-fps", type=float, default=None,
              help="video: keep the frames that bring it nearest this rate (e.g. 10, KITTI's).")
@click.option("--split", type=click.Choice(["train", "test"]), default="train", show_default=True,
              help="train drops static frames and sets aside validation drives; test keeps every frame.")
@click.option("--seqs", default=None, help="Sequences: 00-08, 09,10 or names.")
@click.option("--drives", "drive_patterns", multiple=True, help="Glob pattern(s) of raw drive names.")
@click.option("--exclude-scenes", type=click.Path(dir_okay=False, path_type=Path),
              help="File listing drives to leave out (e.g. the Eigen test scenes).")
@click.option("--camera", default=None, help="Camera folder, e.g. image_02 or image_0.")
@_size_option("416x128", "Stored frame size WxH.")
@click.option("--flow", "flow_name", default="farneback", show_default=True, help="Flow backend (see --list-flows).")
@click.option("--workers", type=int, default=None, help="Parallel workers [default: all cores].")
@click.option("--flow-param", "flow_params", multiple=True, metavar="KEY=VALUE",
              help="Backend parameter, e.g. --flow-param winsize=21 (Farneback: pyr_scale, levels, winsize, "
                   "iterations, poly_n, poly_sigma; see --list-flows).")
@click.option("--min-flow", type=float, default=None,
              help="Static-frame threshold (train split): median flow in stored pixels [default: 1.0].")
@click.option("--window", type=int, default=9, show_default=True,
              help="Training window: shorter runs of kept frames are not written (train split).")
@click.option("--shard-frames", type=int, default=1000, show_default=True,
              help="Most frames per task and shard; longer streams are split.")
@click.option("--include-test-drives", is_flag=True,
              help="Keep the test drives in a train split: on raw, the 28 scenes of the Eigen depth test split "
                   "and 2011_09_30_drive_0033/0034 (odometry 09/10); on odometry, 09 and 10.")
@click.option("--val-fraction", type=float, default=0.1, show_default=True, help="Share of drives for validation.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the validation split.")
@click.option("--skip-bad-frames", is_flag=True, help="Cut a run at an unreadable frame instead of failing.")
@click.option("--backend", type=click.Choice(["auto", "fork", "loky", "dask"]), default="auto", show_default=True,
              help="Worker processes: forked from savo (fork), joblib's loky, or a dask.distributed cluster; "
                   "auto = fork on Linux, loky elsewhere.")
@click.option("--scheduler", default=None, help="dask scheduler address, e.g. tcp://10.0.0.1:8786.")
@click.option("--overwrite", is_flag=True, help="Replace shards written with another configuration.")
@click.option("--verify", "verify_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Re-read every shard of this prep output and check it.")
@click.option("--list-flows", is_flag=True, help="List the installed flow backends.")
def prep(**opts):
    """Turn a KITTI tree, or your own frames or video, into HDF5 shards of frames, optical flow and intrinsics.

    \b
    Examples:
      savo prep --flow farneback                  # the configured KITTI raw tree -> cache/kitti
      savo prep --data-root ~/kitti/raw --layout raw --out cache/kitti --flow farneback
      savo prep --data-root ~/kitti/odometry --layout odometry --split test --seqs 09,10 --out cache/odo_test
      savo prep --data-root ~/kitti/raw --layout raw --out cache/big --backend dask --scheduler tcp://head:8786
      savo prep --data-root my_drive.mp4 --layout video --intrinsics calib.yaml --target-fps 10
      savo prep --data-root my_frames/ --layout frames --intrinsics K.txt --fps-stride 3
      savo prep --verify cache/kitti
      savo prep --list-flows
    """
    from savo.prep import run_prep_command

    click.echo(run_prep_command(settings=_settings(), **opts))


# --------------------------------------------------------------------------- train
@cli.command(cls=grouped(*TRAIN_GROUPS))
@click.option("--data", type=click.Path(file_okay=False, path_type=Path),
              help="Prep output folder (shards) [default: cache/kitti].")
@click.option("--ablation", default=None, help="Preset: sfmlearner, flow-lstm, ..., full [default: full].")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), help="Run folder [default: runs/<ablation>].")
@click.option("--steps", type=int, default=None, help="Generator steps [default: 1000].")
@click.option("--batch-size", type=int, default=None, help="Windows per step and process [default: 4].")
@click.option("--seq-len", type=int, default=None, help="Frames per training window [default: 9].")
@_size_option(None, "Training image size WxH (default: the shards' size).")
@click.option("--width-mult", type=float, default=None, help="Channel width multiplier of every network [default: 1].")
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default=None, help="[default: auto]")
@click.option("--seed", type=int, default=None, help="Seed of weights, batch order and augmentation [default: 0].")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its last checkpoint, with the options "
              "given now (a run with the same options continues without it).")
@click.option("--overwrite", is_flag=True, help="Delete the run in --out and start over.")
@click.option("--config", "config_file", type=click.Path(dir_okay=False, path_type=Path),
              help="JSON file of options (command-line options win).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Any other option of the configuration, e.g. --set w_smooth=0.05.")
@click.option("--epochs", type=int, default=None, help="Train for this many epochs instead of --steps.")
@click.option("--lr", type=float, default=None, help="Generator learning rate (Adam) [default: 2e-4].")
@click.option("--critic-steps", type=int, default=None, help="Critic updates per generator step.")
@click.option("--grad-clip", type=float, default=None, help="Clip the gradient norm to this (0 = off).")
@click.option("--log-every", type=int, default=None, help="Steps between metrics.csv rows [default: 10].")
@click.option("--val-every", type=int, default=None, help="Steps between validations [default: 500].")
@click.option("--ckpt-every", type=int, default=None, help="Steps between checkpoints [default: 500].")
@click.option("--workers", type=int, default=None, help="DataLoader workers per process [default: 0].")
@click.option("--threads", type=int, default=None,
              help="CPU threads of torch per process [default: OMP_NUM_THREADS, else SLURM_CPUS_PER_TASK, else "
                   "all cores; shared among torchrun's processes].")
@click.option("--compile", "compile", is_flag=True, default=None,
              help="torch.compile the networks (off by default; see docs/model.md for when it pays).")
@click.option("--skip-nonfinite", is_flag=True, default=None,
              help="Skip (and count) batches whose loss is NaN or infinite instead of stopping.")
@click.option("--tensorboard", type=click.Choice(["auto", "on", "off"]), default=None,
              help="TensorBoard logs in <out>/tb: auto writes them when tensorboard is installed (the tb extra), "
                   "on requires it [default: auto].")
def train(**opts):
    """Train depth and ego-motion networks on prep shards.

    \b
    Examples:
      savo train --ablation full                  # cache/kitti -> runs/full
      savo train --data cache/kitti --ablation full --out runs/full
      savo train --data cache/kitti --ablation sfmlearner --out runs/sfm --steps 2000 --batch-size 4
      savo train --out runs/full --resume
      torchrun --nproc_per_node 2 -m savo.cli train --data cache/kitti --ablation full --out runs/ddp
    """
    _settings()
    from savo.train import run_train_command

    click.echo(run_train_command(**opts))


# --------------------------------------------------------------------------- eval
@cli.command(name="eval")
@click.option("--data-root", type=click.Path(file_okay=False, path_type=Path),
              help="KITTI tree [default: the configured odometry tree; the raw tree for --split-file].")
@click.option("--seq", default=None, help="Odometry sequence, e.g. 09 (or a raw drive name).")
@click.option("--checkpoint", type=click.Path(dir_okay=False, path_type=Path),
              help="savo checkpoint (.pt) [default: the best checkpoint of the most recent run in runs/].")
@click.option("--run", default=None, help="Score the best checkpoint of this run (a name in runs/ or a folder).")
@click.option("--poses", type=click.Path(dir_okay=False, path_type=Path), help="Score an existing KITTI pose file.")
@click.option("--method", type=click.Choice(["orb", "zero"]), default=None, help="Classical baseline.")
@click.option("--depth", is_flag=True, help="Score depth instead of poses: the Eigen split (--split-file) or the "
              "dense depth maps of a sequence (--seq).")
@click.option("--split-file", type=click.Path(dir_okay=False, path_type=Path), help="Depth test frames (Eigen split).")
@click.option("--depth-dir", type=click.Path(file_okay=False, path_type=Path),
              help="Dense depth PNGs (depth x 256) of --seq [default: the depth folder beside its images].")
@click.option("--align", type=click.Choice(["none", "se3", "scale", "sim3"]), default="sim3", show_default=True,
              help="Alignment of the prediction onto the ground truth before ATE, KITTI errors and RPE.")
@click.option("--segment-lengths", default=None,
              help="KITTI segment lengths in metres, e.g. 10,20,40 for short sequences [default: 100,...,800].")
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True)
@click.option("--threads", type=int, default=None,
              help="CPU threads of torch [default: OMP_NUM_THREADS, else SLURM_CPUS_PER_TASK, else all cores].")
@click.option("--batch", type=int, default=16, show_default=True,
              help="Frames per DispNet pass of a checkpoint's inference (results do not depend on it).")
@click.option("--allow-train-overlap", is_flag=True,
              help="Score frames of drives the checkpoint was trained on (refused by default); the results "
                   "JSON records them.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path),
              help="Results folder [default: results/<run> for a run's checkpoint, else results].")
def eval_(**opts):
    """Score trajectories (KITTI odometry) or depth (Eigen split, or dense depth maps).

    \b
    Examples:
      savo eval --seq 09                          # the most recent run in runs/, the configured odometry tree
      savo eval --seq 09 --run sfmlearner
      savo eval --data-root ~/kitti/odometry --seq 09 --checkpoint runs/full/checkpoints/best.pt
      savo eval --data-root ~/kitti/odometry --seq 09 --poses my_09.txt
      savo eval --data-root ~/kitti/odometry --seq 09 --method orb
      savo eval --data-root ~/kitti/odometry --seq 09 --method zero --align scale
      savo eval --depth --data-root ~/kitti/raw --split-file eigen_test_files.txt --checkpoint best.pt
      savo eval --depth --data-root data/synth_odo --seq 00   # dense depth maps, as savo synth writes
    """
    from savo.eval import run_eval_command

    click.echo(run_eval_command(settings=_settings(), **opts))


# --------------------------------------------------------------------------- predict
@cli.command()
@click.argument("images", nargs=-1, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--dir", "folder", type=click.Path(file_okay=False, path_type=Path),
              help="A folder of consecutive frames: depth of each and the trajectory.")
@click.option("--video", type=click.Path(dir_okay=False, path_type=Path),
              help="A video (mp4, mov, avi, ...): depth of its frames and the trajectory.")
@click.option("--fps-stride", type=int, default=None,
              help="--dir/--video: run every Nth frame (as savo prep --fps-stride).")
@click.option("--target-fps", type=float, default=None,
              help="--video: run the frames nearest this rate (as savo prep --target-fps).")
@click.option("--preview-video", is_flag=True,
              help="--dir/--video: also write preview.mp4, each frame beside its colourised depth.")
@click.option("--intrinsics", type=click.Path(dir_okay=False, path_type=Path),
              help="Calibration with distortion (as savo prep --intrinsics): undistort every image first.")
@click.option("--checkpoint", type=click.Path(dir_okay=False, path_type=Path),
              help="savo checkpoint (.pt) [default: the best checkpoint of the most recent run in runs/].")
@click.option("--run", default=None, help="Use the best checkpoint of this run (a name in runs/ or a folder).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("predictions"),
              show_default=True, help="Output folder: depth/, preview/ (and poses.txt, trajectory.png for --dir and "
              "--video).")
@click.option("--batch-size", type=int, default=8, show_default=True, help="Images per network pass.")
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True)
def predict(**opts):
    """Depth of your own images (and the trajectory of a folder of frames or a video) with a trained checkpoint.

    \b
    Writes depth/<name>.png (uint16, depth x 256, as KITTI), depth/<name>.npy, preview/<name>.png;
    with --dir or --video also poses.txt (KITTI format) and trajectory.png (a video's frames are
    named by number, 000042, and shown in preview.mp4 with --preview-video instead of preview PNGs).
    Depth and motion are in the network's scale (monocular). Images of another size are resized as
    savo prep resizes KITTI.

    \b
    Examples:
      savo predict --checkpoint runs/full/checkpoints/best.pt photo1.png photo2.jpg --out pred
      savo predict --dir ~/kitti/odometry/sequences/09/image_2 --out pred_09
      savo predict --run sfmlearner --dir my_drive/ --device cuda
      savo predict --video my_drive.mp4 --target-fps 10 --preview-video --out pred_drive
    """
    _settings()
    from savo.commands.predict import run_predict_command

    click.echo(run_predict_command(**opts))


# --------------------------------------------------------------------------- export
@cli.command()
@click.option("--checkpoint", type=click.Path(dir_okay=False, path_type=Path),
              help="savo checkpoint (.pt) [default: the best checkpoint of the most recent run in runs/].")
@click.option("--run", default=None, help="Export the best checkpoint of this run (a name in runs/ or a folder).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path),
              help="Folder of the ONNX models and export.json [default: export/<run>].")
@click.option("--opset", type=int, default=17, show_default=True, help="ONNX opset of the models.")
def export(**opts):
    """Export a checkpoint's networks to ONNX and check them against torch with onnxruntime.

    \b
    Writes disp.onnx, pose.onnx (and, for the sequential presets, motion.onnx: the flow encoder
    and one LSTM step with its state) with a dynamic batch at the training size, and export.json;
    reports success only when onnxruntime reproduces torch to 1e-4 (relative). Needs the export
    extra: pip install -e '.[export]'. Running the models: docs/export.md.

    \b
    Examples:
      savo export --checkpoint runs/full/checkpoints/best.pt --out export/full
      savo export --run sfmlearner
    """
    _settings()
    from savo.commands.export import run_export_command

    click.echo(run_export_command(**opts))


# --------------------------------------------------------------------------- config
@cli.command()
def config():
    """Print where savo looks for KITTI and the defaults of each command, with where each came from.

    \b
    Sources, earlier ones win: command-line options; SAVO_KITTI_RAW and SAVO_KITTI_ODOMETRY;
    ./savo.toml; ~/.config/savo/config.toml ($XDG_CONFIG_HOME/savo/config.toml). SAVO_CONFIG=FILE
    reads that file instead of the two. The output is TOML: it can start a savo.toml.

    \b
    Example:
      savo config
    """
    from savo.util.defaults import describe_settings

    click.echo(describe_settings(_settings()))


# --------------------------------------------------------------------------- ablate
@cli.command()
@click.option("--data", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Prep output folder (shards) every preset trains on.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Results folder: <out>/<preset>/seed<k>/ runs and evaluations, tables.md, tables.csv, "
              "ablation.json, ablation.png.")
@click.option("--minutes", type=float, default=None,
              help="Wall-clock budget of each preset and seed (per process), in minutes.")
@click.option("--steps", type=int, default=None, help="Step budget of each preset and seed (generator steps).")
@click.option("--seeds", default="0", show_default=True,
              help="Comma-separated seeds: each preset trains once per seed.")
@click.option("--test-root", type=click.Path(file_okay=False, path_type=Path), help="Odometry tree to score pose on.")
@click.option("--seqs", default="09,10", show_default=True, help="Test sequences.")
@click.option("--presets", default=None, help="Comma-separated subset of presets [default: all].")
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True)
@click.option("--batch-size", type=int, default=None)
@click.option("--seq-len", type=int, default=None, help="Frames per training window.")
@_size_option(None, "Training image size WxH (default: the shards' size).")
@click.option("--width-mult", type=float, default=None, help="Channel width multiplier of every network.")
@click.option("--config", "config_file", type=click.Path(dir_okay=False, path_type=Path),
              help="JSON file of training options shared by every preset.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE", help="Any other training option.")
@click.option("--split-file", type=click.Path(dir_okay=False, path_type=Path),
              help="Eigen depth split; without it depth is scored on the dense depth of the test sequences.")
@click.option("--depth-root", type=click.Path(file_okay=False, path_type=Path),
              help="KITTI raw tree of --split-file [default: --test-root].")
@click.option("--align", type=click.Choice(["none", "se3", "scale", "sim3"]), default="sim3", show_default=True)
@click.option("--segment-lengths", default=None,
              help="KITTI segment lengths in metres, e.g. 10,20,40 for short sequences [default: 100,...,800].")
@click.option("--orb/--no-orb", default=True, show_default=True, help="Add the ORB baseline row.")
@click.option("--jobs", type=int, default=1, show_default=True,
              help="Trainings at once, each in its own process.")
@click.option("--threads", type=int, default=None,
              help="CPU threads of torch per training [default: the machine's threads (OMP_NUM_THREADS, else SLURM_CPUS_PER_TASK, else all cores) // --jobs].")
def ablate(**opts):
    """Train every preset once per seed under a budget; the paper's tables as mean ± spread, its claims, a plot.

    \b
    With --minutes and --steps both, each run trains until it has both and both snapshots are
    scored (two tables). Runs already complete are reused, partial ones resumed.

    \b
    Examples:
      savo ablate --data cache/kitti --out runs/ablate --minutes 20 --seeds 0,1 --test-root ~/kitti/odometry
      savo ablate --data cache/synth --out runs/ab --minutes 20 --steps 1500 --seeds 0,1 --jobs 2 --threads 1 \\
          --test-root synth --seqs 01 --presets sfmlearner,full
    """
    _settings()
    from savo.commands.ablate import run_ablate_command

    click.echo(run_ablate_command(**opts, command_line=_command_line(click.get_current_context())))


def _command_line(ctx: click.Context) -> str:
    """``savo <command>`` with every option given on the command line or by savo.toml, quoted for a shell."""
    import shlex

    words = ["savo", ctx.info_name or ""]
    for param in ctx.command.params:
        source = ctx.get_parameter_source(param.name)
        value = ctx.params.get(param.name)
        if source in (None, click.core.ParameterSource.DEFAULT) or value is None:
            continue
        if isinstance(param, click.Option) and param.is_flag:
            words.append(param.opts[0] if value else param.secondary_opts[0])
            continue
        for item in value if param.multiple else [value]:
            text = f"{item[0]}x{item[1]}" if isinstance(item, tuple) else str(item)
            words += [param.opts[0], text]
    return " ".join(shlex.quote(w) for w in words)


# --------------------------------------------------------------------------- demo
@cli.command()
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("demo"), show_default=True)
@click.option("--minutes", type=float, default=10.0, show_default=True,
              help="Time budget: picks the sizes and fixed steps (below 2 and 6 minutes, smaller ones) and caps "
                   "the training.")
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the rendered worlds, the split and the training.")
@click.option("--fresh", is_flag=True, help="Start over instead of reusing what --out holds.")
@click.option("--threads", type=int, default=None,
              help="CPU threads of torch [default: OMP_NUM_THREADS, else SLURM_CPUS_PER_TASK, else all cores].")
def demo(out, minutes, device, seed, fresh, threads):
    """Render a synthetic KITTI, prep it, train, evaluate and report, on one machine.

    \b
    Example:
      savo demo --out demo --minutes 10
    """
    _settings()
    from savo.commands.demo import run_demo

    click.echo(run_demo(out=out, minutes=minutes, device=device, fresh=fresh, threads=threads, seed=seed))


def describe_bug(exc: BaseException) -> str:
    """One line for an exception that is not a SavoError: its type, message and where in savo it arose.

    >>> try:
    ...     {}["key"]
    ... except KeyError as exc:
    ...     print(describe_bug(exc).split(" at ")[0])
    savo: unexpected error KeyError: 'key'
    """
    message = " ".join(str(exc).split())
    line = f"savo: unexpected error {type(exc).__name__}" + (f": {message}" if message else "")
    package = Path(__file__).resolve().parent
    frames = traceback.extract_tb(exc.__traceback__)
    inside = [f for f in frames if Path(f.filename).resolve().is_relative_to(package)]
    if inside or frames:
        where = (inside or frames)[-1]
        path = Path(where.filename).resolve()
        shown = path.relative_to(package.parent) if path.is_relative_to(package.parent) else path
        line += f" at {shown.as_posix()}:{where.lineno}"
    return (line + "; this is a bug in savo or its installation, not in your input: re-run with "
            "savo --debug ... to see the traceback, and report it.")


@contextlib.contextmanager
def _savo_warnings_as_lines():
    """Print each :class:`savo.errors.SavoWarning` as one line ``savo: warning: ...`` on standard error
    (other warnings as Python shows them)."""
    import warnings

    from savo.errors import SavoWarning

    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, SavoWarning):
            click.echo(f"savo: warning: {message}", err=True)
        else:
            shown(message, category, filename, lineno, file, line)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = shown


def main(argv: Optional[list] = None) -> None:
    """Console entry point: run the click group and end every error in one line.

    A SavoError (bad input) prints its sentence and exits 2; any other exception
    is a bug and prints :func:`describe_bug`'s line and exits 1. ``--debug``
    re-raises both, so the traceback shows.
    """
    debug = "--debug" in (argv if argv is not None else sys.argv[1:])
    try:
        with _savo_warnings_as_lines():
            cli.main(args=argv, prog_name="savo", standalone_mode=False)
    except SavoError as exc:
        if debug:
            raise
        click.echo(f"savo: error: {exc}", err=True)
        sys.exit(EXIT_USAGE)
    except click.exceptions.Abort:
        click.echo("savo: interrupted.", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except Exception as exc:  # not bad input: a bug, named in one line
        if debug:
            raise
        click.echo(describe_bug(exc), err=True)
        sys.exit(EXIT_BUG)


if __name__ == "__main__":
    main()
