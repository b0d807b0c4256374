"""The preset → model-kind factory: which :class:`~savo.train.system.SavoSystem` subclass a preset builds.

``make_system(preset, model_cfg)`` is how savo builds a system: a
:class:`~savo.train.sequential.SequentialSystem` for the presets with a flow
code, a :class:`~savo.train.snippet.SnippetSystem` for ``sfmlearner``
(docs/train.md, "Adding a preset or a model kind").
"""

from __future__ import annotations

from typing import Optional

from savo.train.config import ModelConfig
from savo.train.presets import Preset, get_preset
from savo.train.sequential import SequentialSystem
from savo.train.snippet import SnippetSystem
from savo.train.system import SavoSystem


def system_class(preset: "str | Preset") -> type:
    """The SavoSystem subclass of a preset's kind: SequentialSystem for flow presets, SnippetSystem otherwise."""
    return SequentialSystem if get_preset(preset).flow_code else SnippetSystem


def make_system(preset: "str | Preset", model_cfg: Optional[ModelConfig] = None) -> SavoSystem:
    """Every network of ``preset`` with ``model_cfg`` (None: the defaults), in the class of its kind."""
    return system_class(preset)(preset, model_cfg)
