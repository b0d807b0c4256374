"""`savo export`: a checkpoint's networks as ONNX models, checked against torch with onnxruntime.

Models (docs/export.md), each with a dynamic batch B and the training size H×W:

- ``disp.onnx``: the depth network. Sequential presets: ``image`` B×3×H×W in
  [0, 1] and ``context`` B×D (zeros for a stream's first frame; with
  ``model.disp_flow=pixels`` also ``flow`` B×2×H×W, the flow into the frame,
  zeros for the first) → ``disp`` B×1×H×W (disparity = 1/depth, network
  scale); ``sfmlearner``: ``image`` only.
- ``pose.onnx``: sequential presets: ``prev``, ``cur`` B×3×H×W, ``disp`` (of
  ``cur``) and, with ``model.pose_context`` (the default), ``context`` (of
  ``cur``) → ``T`` B×4×4 = ``T_{t−1,t}`` (``T_w_c[t] = T_w_c[t−1] @ T``);
  ``sfmlearner``: ``frames`` B×L×3×H×W (one snippet) → ``T`` B×(L−1)×4×4, its
  consecutive steps.
- ``motion.onnx`` (sequential presets): the flow encoder and one LSTM step,
  ``flow`` B×2×H×W (pixels, frame t−1 → t) and the state ``h``, ``c``
  1×B×hidden (zeros at the start) → ``context`` B×D, ``h_out``, ``c_out``;
  without the LSTM (``flow-wgan``) ``flow`` → ``context``.

The adapters below are the one place that says how the networks are called:
each ``forward`` mirrors what ``SequentialSystem.predict_step`` and
``SnippetSystem.predict_step`` call, and :func:`check_export` holds the
exported models, run as docs/export.md runs them, against the system's own
``predict_step`` carried along a stream. ``export.json`` beside them records the opset, sizes, the
flow backend the inputs need and every model's inputs and outputs.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import torch
import torch.nn as nn

from savo.errors import SavoError
from savo.geometry import pose_vec_to_mat

#: ONNX opset of the exported models (onnxruntime 1.16 and later run it).
OPSET = 17
#: Largest relative difference (max |onnx − torch| / max |torch|, per output) the check accepts.
TOLERANCE = 1e-4
#: What `savo export` writes beside the models.
MANIFEST = "export.json"


class ExportError(SavoError):
    """An exported model does not reproduce the checkpoint's networks."""


# --------------------------------------------------------------------------- adapters (what predict_step calls)
class MotionStep(nn.Module):
    """Flow encoder, then one LSTM step: ``(flow, h, c) -> (context, h_out, c_out)``; without the LSTM
    ``flow -> context`` (``SequentialSystem._code``)."""

    def __init__(self, system) -> None:
        super().__init__()
        self.flow_encoder = system.flow_encoder
        self.sequence = system.sequence

    def forward(self, flow: torch.Tensor, h: Optional[torch.Tensor] = None, c: Optional[torch.Tensor] = None):
        code = self.flow_encoder(flow)
        if self.sequence is None:
            return code
        out, (h_out, c_out) = self.sequence(code[:, None], (h, c))
        return out[:, 0], h_out, c_out


class SequentialDisp(nn.Module):
    """``(image, context[, flow]) -> disp``: the finest disparity of ``disp_net(depth_input(image, flow), ctx)``
    (``flow`` only with ``model.disp_flow=pixels``; zeros for a frame without one give what None gives)."""

    def __init__(self, system) -> None:
        super().__init__()
        self.system = system

    def forward(self, image: torch.Tensor, context: torch.Tensor, flow: Optional[torch.Tensor] = None):
        return self.system.disp_net(self.system.depth_input(image, flow), context)[0]


class SequentialPose(nn.Module):
    """``(prev, cur, disp[, context]) -> T``: ``pose_vec_to_mat`` of ``pose_net(prev, cur, disp, context=...)``
    (``context`` only with ``model.pose_context``)."""

    def __init__(self, system) -> None:
        super().__init__()
        self.system = system

    def forward(self, prev: torch.Tensor, cur: torch.Tensor, disp: torch.Tensor,
                context: Optional[torch.Tensor] = None) -> torch.Tensor:
        pose, _ = self.system.pose_net(prev, cur, disp, with_mask=False, context=context)
        return pose_vec_to_mat(pose)


class SnippetDisp(nn.Module):
    """``image -> disp``: the finest disparity of the single-image DispNet."""

    def __init__(self, system) -> None:
        super().__init__()
        self.disp_net = system.disp_net

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.disp_net(image)[0]


class SnippetPose(nn.Module):
    """``frames -> T``: the consecutive steps ``T_{t−1,t}`` of one snippet (``SnippetSystem.snippet_poses``)."""

    def __init__(self, system) -> None:
        super().__init__()
        self.system = system

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.system.snippet_poses(frames)[0]


@dataclass
class Model:
    """One model to export: its adapter, file, inputs (name → shape, ``B`` for the batch) and outputs."""

    name: str
    module: nn.Module
    inputs: Dict[str, Tuple[Any, ...]]
    outputs: Dict[str, Tuple[Any, ...]]
    batch_axis: Dict[str, int] = field(default_factory=dict)   # axis of B in each input/output (default 0)

    @property
    def file(self) -> str:
        return f"{self.name}.onnx"


def models_of(system) -> List[Model]:
    """The models of a system (module docstring), in the order a stream runs them."""
    w, h = system.cfg.size
    image = ("B", 3, h, w)
    if system.flow_encoder is None:
        n = system.cfg.seq_len
        return [Model("disp", SnippetDisp(system), {"image": image}, {"disp": ("B", 1, h, w)}),
                Model("pose", SnippetPose(system), {"frames": ("B", n, 3, h, w)}, {"T": ("B", n - 1, 4, 4)})]
    d = system.context_dim
    models = []
    if system.sequence is not None:
        hidden = system.sequence.hidden
        state = (1, "B", hidden)
        models.append(Model("motion", MotionStep(system), {"flow": ("B", 2, h, w), "h": state, "c": state},
                            {"context": ("B", d), "h_out": state, "c_out": state},
                            {"h": 1, "c": 1, "h_out": 1, "c_out": 1}))
    else:
        models.append(Model("motion", MotionStep(system), {"flow": ("B", 2, h, w)}, {"context": ("B", d)}))
    disp_inputs = {"image": image, "context": ("B", d)}
    if system.flow_channels:
        disp_inputs["flow"] = ("B", 2, h, w)
    models.append(Model("disp", SequentialDisp(system), disp_inputs, {"disp": ("B", 1, h, w)}))
    pose_inputs = {"prev": image, "cur": image, "disp": ("B", 1, h, w)}
    if system.pose_takes_context:
        pose_inputs["context"] = ("B", d)
    models.append(Model("pose", SequentialPose(system), pose_inputs, {"T": ("B", 4, 4)}))
    return models


# --------------------------------------------------------------------------- export and checks
def _example(model: Model, batch: int, rng: np.random.Generator) -> Dict[str, np.ndarray]:
    """Inputs of plausible ranges: images in [0, 1], flow of a few pixels, disparities in [0.1, 2], states and
    contexts of unit scale."""
    out = {}
    for name, shape in model.inputs.items():
        shape = tuple(batch if s == "B" else s for s in shape)
        if name in ("image", "prev", "cur", "frames"):
            x = rng.random(shape)
        elif name == "flow":
            x = rng.normal(0.0, 3.0, shape)
        elif name == "disp":
            x = rng.uniform(0.1, 2.0, shape)
        else:
            x = rng.normal(0.0, 0.5, shape)
        out[name] = x.astype(np.float32)
    return out


def export_model(model: Model, path: Path, opset: int = OPSET) -> None:
    """Write ``model`` to ``path`` (atomically) as ONNX with a dynamic batch axis."""
    from savo.util.atomic import atomic_path

    example = _example(model, 1, np.random.default_rng(0))
    dynamic = {name: {model.batch_axis.get(name, 0): "batch"} for name in (*model.inputs, *model.outputs)}
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notices and tracer warnings
        torch.onnx.export(model.module, tuple(torch.from_numpy(v) for v in example.values()), str(tmp),
                          input_names=list(model.inputs), output_names=list(model.outputs), dynamic_axes=dynamic,
                          opset_version=opset, dynamo=False)


def relative_error(got: np.ndarray, want: np.ndarray, name: str = "") -> float:
    """max |got − want| / max |want| (0 for two zero arrays); for a transform (``name`` T) of ``T − I``, the
    motion, so that a near-identity step is not measured against the 1s of its rotation."""
    want = np.asarray(want, np.float64)
    got = np.asarray(got, np.float64)
    if name.endswith("T") and want.shape[-2:] == (4, 4):
        got, want = got - np.eye(4), want - np.eye(4)
    scale = float(np.abs(want).max()) if want.size else 0.0
    diff = float(np.abs(got - want).max()) if want.size else 0.0
    return diff / scale if scale > 0 else diff


def load_sessions(folder: Path, models: List[Model]) -> Dict[str, Any]:
    """An onnxruntime session (CPU) of every exported model of ``folder``."""
    ort = _onnxruntime()
    options = ort.SessionOptions()
    options.log_severity_level = 3
    return {m.name: ort.InferenceSession(str(folder / m.file), options, providers=["CPUExecutionProvider"])
            for m in models}


def check_models(sessions: Dict[str, Any], models: List[Model], folder: Path, batch: int = 2,
                 seed: int = 1) -> Dict[str, float]:
    """Relative error of every output of every exported model against its adapter, on random inputs of a
    batch other than the one exported with; ExportError naming the first above :data:`TOLERANCE`."""
    rng = np.random.default_rng(seed)
    errors = {}
    for model in models:
        inputs = _example(model, batch, rng)
        with torch.no_grad():
            want = model.module(*(torch.from_numpy(v) for v in inputs.values()))
        want = [want] if isinstance(want, torch.Tensor) else list(want)
        got = sessions[model.name].run(list(model.outputs), inputs)
        for name, g, t in zip(model.outputs, got, want):
            errors[f"{model.name}.{name}"] = err = relative_error(g, t.numpy(), name)
            if not err <= TOLERANCE:
                raise ExportError(f"{folder / model.file}: output {name} differs from torch by {err:.2e} "
                                  f"(relative; at most {TOLERANCE:g} allowed), so it is not written as a success; "
                                  f"report this with the checkpoint's preset and your torch/onnxruntime versions.")
    return errors


def run_stream(sessions, system, frames: List[np.ndarray], flows: List[np.ndarray]) -> Tuple[np.ndarray, np.ndarray]:
    """(T_{t−1,t} B×(N−1)×4×4, disparities B×N×1×H×W) of a stream run through the exported models the way
    docs/export.md runs them: images B×3×H×W, ``flows[t−1]`` the flow into frame t."""
    disp, steps = [], []
    if "motion" not in sessions:  # sfmlearner: every frame alone; each step from the snippet ending at its frame
        n = system.cfg.seq_len
        for t, image in enumerate(frames):
            disp.append(sessions["disp"].run(None, {"image": image})[0])
            if t > 0:
                window = [frames[0]] * max(0, n - t - 1) + frames[max(0, t + 1 - n):t + 1]
                steps.append(sessions["pose"].run(None, {"frames": np.stack(window, 1)})[0][:, -1])
        return np.stack(steps, 1), np.stack(disp, 1)
    b = frames[0].shape[0]
    inputs = {i.name for i in sessions["motion"].get_inputs()}
    disp_takes_flow = "flow" in {i.name for i in sessions["disp"].get_inputs()}
    pose_takes_context = "context" in {i.name for i in sessions["pose"].get_inputs()}
    context = np.zeros((b, system.context_dim), np.float32)
    flow_in = np.zeros_like(flows[0]) if flows else None
    state = {k: np.zeros((1, b, system.sequence.hidden), np.float32) for k in ("h", "c")} if "h" in inputs else {}
    for t, image in enumerate(frames):
        if t > 0:
            flow_in = flows[t - 1]
            out = sessions["motion"].run(None, {"flow": flow_in, **state})
            context = out[0]
            if state:
                state = {"h": out[1], "c": out[2]}
        d = sessions["disp"].run(None, {"image": image, "context": context,
                                        **({"flow": flow_in} if disp_takes_flow else {})})[0]
        if t > 0:
            steps.append(sessions["pose"].run(None, {"prev": frames[t - 1], "cur": image, "disp": d,
                                                     **({"context": context} if pose_takes_context else {})})[0])
        disp.append(d)
    return np.stack(steps, 1), np.stack(disp, 1)


def check_export(sessions: Dict[str, Any], system, folder: Path, frames: int = 3, batch: int = 1,
                 seed: int = 2) -> Dict[str, float]:
    """Relative error of a random stream through the exported models (:func:`run_stream`) against the system's
    own ``predict_step`` carried frame by frame (``savo.train.system.stream_by_steps``); ExportError above
    :data:`TOLERANCE`, saying that the adapters no longer mirror the system."""
    from savo.train.system import stream_by_steps

    rng = np.random.default_rng(seed)
    w, h = system.cfg.size
    images = [rng.random((batch, 3, h, w)).astype(np.float32) for _ in range(frames)]
    flows = [rng.normal(0.0, 3.0, (batch, 2, h, w)).astype(np.float32) for _ in range(frames - 1)]
    got_T, got_disp = run_stream(sessions, system, images, flows)
    stream = [(torch.from_numpy(images[0]), None)] + [(torch.from_numpy(x), torch.from_numpy(f))
                                                     for x, f in zip(images[1:], flows)]
    with torch.no_grad():
        want = stream_by_steps(system, iter(stream), want_depth=True)
    errors = {"stream.T": relative_error(got_T, want.T_src_tgt.numpy(), "T"),
              "stream.disp": relative_error(got_disp[:, :, 0], want.disp.numpy())}
    for name, err in errors.items():
        if not err <= TOLERANCE:
            raise ExportError(f"{folder}: the exported models run as docs/export.md runs them give {name} "
                              f"{err:.2e} away from savo's own predict_step (relative; at most {TOLERANCE:g}), so "
                              "the adapters of savo/commands/export.py no longer mirror the system; update them.")
    return errors


# --------------------------------------------------------------------------- the command
@dataclass
class ExportSummary:
    """What `savo export` wrote and checked; ``str()`` is the summary the CLI prints."""

    out: Path
    preset: str
    size: Tuple[int, int]
    files: List[str]
    errors: Dict[str, float]
    seconds: float

    def __str__(self) -> str:
        worst = max(self.errors.values()) if self.errors else 0.0
        return (f"savo export: {self.preset} at {self.size[0]}x{self.size[1]} -> {self.out}: "
                f"{', '.join(self.files)} (ONNX opset {OPSET}, dynamic batch) and {MANIFEST}; onnxruntime "
                f"reproduces torch to {worst:.1e} relative at worst (at most {TOLERANCE:g} allowed), each model "
                f"and a 3-frame stream; {self.seconds:.1f} s.")


def _onnxruntime():
    from savo.util.extras import import_extra

    return import_extra("onnxruntime", "export", "savo export")


def export(checkpoint: "Path | str", out: "Path | str", opset: int = OPSET) -> ExportSummary:
    """Export the networks of a savo checkpoint to ``out`` (module docstring) and check them."""
    from savo.eval.infer import frame_prep
    from savo.util.extras import import_extra
    from savo.train.checkpoint import load_system

    start = time.perf_counter()
    import_extra("onnx", "export", "savo export")
    _onnxruntime()
    system, description = load_system(Path(checkpoint), "cpu")
    system.eval()
    prep = frame_prep(description, checkpoint)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    models = models_of(system)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:  # exported and checked beside --out, moved in only when every check passed
        for model in models:
            export_model(model, work / model.file, opset)
        sessions = load_sessions(work, models)
        errors = check_models(sessions, models, out)
        errors.update(check_export(sessions, system, out))
        out.mkdir(exist_ok=True)
        for model in models:
            os.replace(work / model.file, out / model.file)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    record = {"format": "savo-onnx", "opset": opset, "preset": system.preset.name, "checkpoint": str(checkpoint),
              "size": list(system.cfg.size), "shard_size": list(prep.shard_size), "flow": prep.flow,
              "flow_params": prep.flow_params, "context_dim": system.context_dim,
              "lstm_hidden": system.sequence.hidden if system.sequence is not None else None,
              "seq_len": system.cfg.seq_len, "tolerance": TOLERANCE, "errors": errors,
              "models": {m.name: {"file": m.file, "inputs": {k: list(v) for k, v in m.inputs.items()},
                                  "outputs": {k: list(v) for k, v in m.outputs.items()}} for m in models}}
    from savo.util.atomic import atomic_write_text

    atomic_write_text(out / MANIFEST, json.dumps(record, indent=1) + "\n")
    return ExportSummary(out, system.preset.name, tuple(system.cfg.size), [m.file for m in models], errors,
                         time.perf_counter() - start)


def run_export_command(*, checkpoint: Optional[Path] = None, run: Optional[str] = None, out: Optional[Path] = None,
                       opset: int = OPSET, **_ignored) -> str:
    """Body of ``savo export``: pick the checkpoint (as savo predict), export, check, summarise."""
    from savo.util.defaults import choose_checkpoint

    choice = choose_checkpoint(checkpoint, run, command="savo export")
    target = Path(out) if out is not None else Path("export") / (choice.run or Path(choice.path).stem)
    return str(export(choice.path, target, opset))
