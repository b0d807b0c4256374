"""savo export: every preset's networks to ONNX, onnxruntime against torch, and docs/export.md run as printed.

The parity tests build each preset with ``make_system(preset, ModelConfig(...))`` at a tiny size and width,
so options added to the models are exported and checked too; the stream check holds the exported models,
run as the docs run them, against the system's own ``predict_step``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("onnxruntime")
pytestmark = pytest.mark.usefixtures("one_torch_thread")

DOC = Path(__file__).resolve().parent.parent / "docs" / "export.md"


def _tiny(preset: str, **model):
    """The preset's system at 64x32, width x0.25, 3-frame windows, with lively weights: He-normal convs and linear
    layers with biases of 0.1 (the networks' own init shrinks activations layer after layer, so that untrained
    outputs hardly depend on their inputs)."""
    import torch
    import torch.nn as nn

    from savo.train.config import ModelConfig
    from savo.train.kinds import make_system

    system = make_system(preset, ModelConfig(size=(64, 32), width_mult=0.25, seq_len=3, **model)).eval()
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for m in system.modules():
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu", generator=g)
                if m.bias is not None:
                    m.bias.normal_(0.0, 0.1, generator=g)
            elif isinstance(m, nn.LSTM):
                for p in m.parameters():
                    p.normal_(0.0, m.hidden_size ** -0.5, generator=g)
    return system


def _export(system, folder: Path):
    from savo.commands import export as E

    models = E.models_of(system)
    for model in models:
        E.export_model(model, folder / model.file)
    return models, E.load_sessions(folder, models)


def _kinds():
    """One preset per distinct set of exported networks (the names and shapes of their weights): presets that
    differ only in what trains them (GAN, trajectory loss) export the same models."""
    from savo.train.presets import PRESETS

    seen = {}
    for name in PRESETS:
        system = _tiny(name)
        parts = [getattr(system, p) for p in ("disp_net", "pose_net", "flow_encoder", "sequence")]
        key = tuple((i, k, tuple(v.shape)) for i, part in enumerate(parts) if part is not None
                    for k, v in part.state_dict().items())
        seen.setdefault(key, name)
    return sorted(seen.values())


def test_the_kinds_cover_both_systems_with_and_without_the_lstm():
    from savo.train.presets import PRESETS

    kinds = _kinds()
    assert "sfmlearner" in kinds and "flow-wgan" in kinds and any(PRESETS[k].lstm for k in kinds)


#: The motion-context options that change what the exported models take: the report's context (the code in
#: DispNet's bottleneck, none in PoseNet) and DispNet's flow pixels (an extra ``flow`` input).
CONTEXTS = {"report": dict(context_inject="bottleneck", flow_init="xavier", pose_context=False),
            "pixels": dict(disp_flow="pixels")}


@pytest.mark.parametrize("preset, context", [(p, None) for p in _kinds()] + [("full", c) for c in CONTEXTS])
def test_every_preset_kind_exports_and_onnxruntime_reproduces_torch(preset, context, tmp_path):
    import onnx

    from savo.commands import export as E

    system = _tiny(preset, **CONTEXTS.get(context, {}))
    models, sessions = _export(system, tmp_path)
    names = {m.name for m in models}
    assert names == ({"disp", "pose"} if preset == "sfmlearner" else {"motion", "disp", "pose"})
    inputs = {m.name: set(m.inputs) for m in models}
    if preset != "sfmlearner":  # the defaults give PoseNet the context; the options add or remove inputs
        assert ("context" in inputs["pose"]) == (context != "report")
        assert ("flow" in inputs["disp"]) == (context == "pixels")
    for model in models:
        proto = onnx.load(str(tmp_path / model.file))
        onnx.checker.check_model(proto)
        assert proto.opset_import[0].version == E.OPSET
        for value in proto.graph.input:  # the batch is dynamic; every other axis is the training size's
            dims = [d.dim_param or d.dim_value for d in value.type.tensor_type.shape.dim]
            want = [("batch" if s == "B" else s) for s in model.inputs[value.name]]
            assert dims == want, (model.name, value.name, dims)
    errors = E.check_models(sessions, models, tmp_path, batch=3)
    errors.update(E.check_export(sessions, system, tmp_path, frames=4, batch=2))
    print(preset, {k: f"{v:.1e}" for k, v in errors.items()})
    assert max(errors.values()) <= E.TOLERANCE


def test_the_stream_check_catches_an_adapter_that_no_longer_mirrors_the_system(tmp_path, monkeypatch):
    """A PoseNet adapter that feeds the frames the wrong way round exports fine and runs; the check refuses it."""
    from savo.commands import export as E
    from savo.geometry import pose_vec_to_mat

    monkeypatch.setattr(E.SequentialPose, "forward", lambda self, prev, cur, disp, context=None: pose_vec_to_mat(
        self.system.pose_net(cur, prev, disp, with_mask=False, context=context)[0]))
    system = _tiny("full")
    models, sessions = _export(system, tmp_path)
    E.check_models(sessions, models, tmp_path)  # each model is what its (wrong) adapter computes
    with pytest.raises(E.ExportError, match="no longer mirror the system; update them"):
        E.check_export(sessions, system, tmp_path)


# --------------------------------------------------------------------------- the command and the docs


@pytest.fixture(scope="module")
def trained(savo, tmp_path_factory):
    """A synthetic drive, its shards at 64x32 and a flow-lstm checkpoint trained for one step (width x0.25)."""
    from savo.synth import synthesize

    base = tmp_path_factory.mktemp("export")
    synthesize(base / "odo", "odometry", frames=8, size=(128, 40), seed=2, progress=False)
    code, _, err = savo("prep", "--data-root", base / "odo", "--layout", "odometry", "--out", base / "cache",
                        "--size", "64x32", "--window", "3", "--min-flow", "0", "--val-fraction", "0",
                        "--workers", "1")
    assert code == 0, err
    code, _, err = savo("train", "--data", base / "cache", "--ablation", "flow-lstm", "--out", base / "run", "--steps", "1",
                        "--batch-size", "1", "--seq-len", "3", "--width-mult", "0.25", "--device", "cpu",
                        "--threads", "1", "--tensorboard", "off")
    assert code == 0, err
    return {"base": base, "checkpoint": base / "run" / "checkpoints" / "last.pt",
            "frames": base / "odo" / "sequences" / "00" / "image_2"}


def test_savo_export_writes_checked_models_and_the_docs_snippet_runs_them(savo, trained, tmp_path, monkeypatch):
    code, out, err = savo("export", "--checkpoint", trained["checkpoint"], "--out", tmp_path / "export" / "full")
    assert code == 0, err
    assert out.startswith(f"savo export: flow-lstm at 64x32 -> {tmp_path / 'export' / 'full'}: motion.onnx, disp.onnx, "
                          "pose.onnx (ONNX opset 17, dynamic batch) and export.json; onnxruntime reproduces torch to ")
    spec = json.loads((tmp_path / "export" / "full" / "export.json").read_text())
    assert spec["size"] == spec["shard_size"] == [64, 32] and spec["flow"] == "farneback"
    assert max(spec["errors"].values()) <= spec["tolerance"] == 1e-4
    assert not [p for p in (tmp_path / "export" / "full").iterdir() if p.name.startswith(".")]

    # savo predict --dir on the same frames, then the docs' snippet with onnxruntime alone
    code, _, err = savo("predict", "--checkpoint", trained["checkpoint"], "--dir", trained["frames"],
                        "--out", tmp_path / "pred", "--device", "cpu")
    assert code == 0, err
    (tmp_path / "frames").symlink_to(trained["frames"])
    snippet = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(snippet, str(DOC), "exec"), scope)
    poses = np.stack(scope["poses"])
    want = np.tile(np.eye(4), (len(poses), 1, 1))
    want[:, :3] = np.loadtxt(tmp_path / "pred" / "poses.txt").reshape(-1, 3, 4)
    steps = np.linalg.norm(np.diff(want[:, :3, 3], axis=0), axis=1)
    assert steps.max() > 0
    np.testing.assert_allclose(poses[:, :3], want[:, :3], atol=1e-4 * max(steps.max(), 1e-3))
    for path, disp in zip(sorted(trained["frames"].glob("*.png")), scope["disps"]):
        # savo predict writes depth at the image's size; at the network's size its depth is 1 / disp
        from savo.eval.infer import disp_to_depth

        np.testing.assert_allclose(disp_to_depth(disp, (128, 40)),
                                   np.load(tmp_path / "pred" / "depth" / f"{path.stem}.npy"), rtol=1e-4)


def test_savo_export_without_the_extra_is_one_sentence(savo, trained, tmp_path, hide_modules):
    hide_modules("onnxruntime")
    code, out, err = savo("export", "--checkpoint", trained["checkpoint"], "--out", tmp_path / "e")
    assert code == 2
    assert err == ("savo: error: savo export needs the onnxruntime package, which is not installed; install it "
                   "with pip install -e '.[export]' in the savo folder.\n")
    assert not (tmp_path / "e").exists()
