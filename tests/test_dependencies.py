"""Every import in savo/ is of the standard library, savo itself or a declared runtime dependency.

Read from the source (every ``import`` statement, at module level or inside a
function), so an import that only a rarely used code path runs is checked too.
The optional packages (the extras) must not appear in any import statement:
savo reaches them only through ``savo.util.extras.import_extra``. `.ci/run` checks
the same at run time in a virtual environment holding only ``pip install -e .``.
"""

from __future__ import annotations

import ast
import re
import sys
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

from savo.util.extras import EXTRAS

REPO = Path(__file__).resolve().parent.parent
SAVO = REPO / "savo"
# imported by way of a runtime dependency, but needing an extra's package
EXTRA_SUBMODULES = {"torch.utils.tensorboard": "tb"}


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _runtime_dependencies() -> set:
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    return {_normal(re.match(r"[A-Za-z0-9_.\-]+", req).group(0)) for req in project["dependencies"]}


def _imports():
    """(file, line, dotted module name) of every absolute import statement under savo/."""
    for path in sorted(SAVO.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    yield path, node.lineno, alias.name
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                yield path, node.lineno, node.module
                for alias in node.names:  # from torch.utils import tensorboard
                    yield path, node.lineno, f"{node.module}.{alias.name}"


def test_the_scan_sees_the_imports_it_checks():
    found = {(p.relative_to(REPO).as_posix(), name) for p, _, name in _imports()}
    assert ("savo/synth/world.py", "scipy.spatial") in found and ("savo/cli.py", "click") in found
    assert ("savo/prep/verifier.py", "h5py") in found  # an import inside a function


def test_every_import_is_stdlib_savo_or_a_declared_dependency():
    declared = _runtime_dependencies()
    providers = packages_distributions()
    extra_modules = {m: extra for extra, modules in EXTRAS.items() for m in modules}
    problems = {}  # one per statement
    for path, line, name in _imports():
        if (path, line) in problems:
            continue
        where = f"{path.relative_to(REPO)}:{line} imports {name}"
        top = name.split(".")[0]
        if top in ("savo", "__future__") or top in sys.stdlib_module_names:
            continue
        extra = extra_modules.get(top) or next((e for m, e in EXTRA_SUBMODULES.items()
                                                if name == m or name.startswith(m + ".")), None)
        if extra:
            problems[path, line] = f"{where}, a package of the {extra} extra: use savo.util.extras.import_extra"
            continue
        if _normal(top) in declared:  # a distribution of the import's own name (tomli, on Python < 3.11)
            continue
        dists = {_normal(d) for d in providers.get(top, ())}
        if not dists:
            problems[path, line] = f"{where}, which no installed distribution provides"
        elif not dists & declared:
            problems[path, line] = f"{where} (from {', '.join(sorted(dists))}), not in pyproject's dependencies"
    assert not problems, "\n".join(problems.values())
