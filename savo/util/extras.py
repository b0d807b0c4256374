"""The optional dependencies of savo and the one way its code imports them.

``pip install -e .`` installs everything savo needs to synthesise, prep,
train, evaluate and run the demo. Three features need more, each brought by an
extra of ``pyproject.toml``:

- ``tb``: tensorboard, for TensorBoard logs of ``savo train`` (``<run>/tb``);
- ``dask``: dask and dask.distributed, for ``savo prep --backend dask``;
- ``export``: onnx and onnxruntime, for ``savo export`` (ONNX models checked against torch).

Those packages are imported only through :func:`import_extra`, inside the
function that needs them, so every module of savo imports without them and a
missing one is reported in one sentence naming the extra.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from savo.errors import SavoError

# extra of pyproject.toml -> the top-level modules its packages provide
EXTRAS = {
    "tb": ("tensorboard",),
    "dask": ("dask", "distributed"),
    "export": ("onnx", "onnxruntime"),
}


class MissingExtraError(SavoError):
    """A feature that was asked for needs an optional dependency that is not installed."""


def import_extra(module: str, extra: str, feature: str) -> ModuleType:
    """Import ``module``, whose dependencies come with ``extra``; raise MissingExtraError when they are missing.

    ``feature`` names what needs it, as the start of the sentence, e.g.
    ``"--backend dask"``. An import error of anything other than the extra's own
    packages (a broken installation) propagates unchanged.
    """
    provides = EXTRAS[extra]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        missing = (exc.name or "").split(".")[0]
        if missing not in provides:
            raise
        raise MissingExtraError(f"{feature} needs the {missing} package, which is not installed; install it with "
                                f"pip install -e '.[{extra}]' in the savo folder.") from None
