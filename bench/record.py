"""The JSON record every benchmark writes beside its table: its figures and the exact command that made them.

    {"bench": "model", "command": "python bench/model.py --sizes 128x64 --json model.json",
     "machine": {"cores": 2, "cpu": "...", "python": "3.11.9", "torch": "2.13.0", "load_before": [...],
                 "load_after": [...]},
     ...the benchmark's own keys ("rows", ...)}

``python bench/report.py --collect FILE ...`` copies records into docs/results/ and turns them into the
README's and docs/results.md's tables (bench/report.py).
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import sys
from pathlib import Path
from typing import Any, Dict, Optional, Sequence


def command(bench: str, argv: Optional[Sequence[str]] = None) -> str:
    """The command line that runs ``bench/<bench>.py`` with ``argv`` (default: this process's arguments), as
    typed from the project root."""
    args = list(sys.argv[1:] if argv is None else argv)
    return shlex.join(["python", f"bench/{bench}.py", *args])


def cpu_model() -> str:
    """The CPU's model name (Linux), else the platform's processor string."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine(load_before: Optional[Sequence[float]] = None) -> dict:
    """Cores, CPU, Python and torch versions, and the load average before (``load_before``) and now."""
    out = {"cores": os.cpu_count(), "cpu": cpu_model(), "python": platform.python_version()}
    torch = sys.modules.get("torch")
    if torch is not None:
        out["torch"] = torch.__version__
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:
        out["opencv"] = cv2.__version__
    if load_before is not None:
        out["load_before"] = [round(v, 2) for v in load_before]
    out["load_after"] = [round(v, 2) for v in os.getloadavg()]
    return out


def write(path: "Path | str", bench: str, results: Dict[str, Any], argv: Optional[Sequence[str]] = None,
          load_before: Optional[Sequence[float]] = None) -> Path:
    """Write the record of benchmark ``bench`` (``bench/<bench>.py``): this command, this machine and the
    keys of ``results``, to ``path``, whole or not at all."""
    from savo.util.atomic import atomic_write_text

    path = Path(path)
    record = {"bench": bench, "command": command(bench, argv), "machine": machine(load_before), **results}
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(record, indent=1) + "\n")
    return path
