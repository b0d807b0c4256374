"""CI check of an install with the runtime dependencies only (``pip install -e .``, no extras).

Imports every module of savo (so each module-level import is of a declared
dependency, and the extras are only imported where they are used), then runs
``savo --version``, ``savo --help`` and every subcommand's ``--help``, the
subcommands read from the click group so that new ones are covered too.
"""

from __future__ import annotations

import importlib
import pkgutil
import shutil
import subprocess
import sys


def _raise(name: str) -> None:
    raise  # noqa: PLE0704 - re-raises the import error pkgutil caught while walking ``name``


def main() -> int:
    import savo

    names = ["savo"] + sorted(m.name for m in pkgutil.walk_packages(savo.__path__, "savo.", onerror=_raise))
    for name in names:
        importlib.import_module(name)
    print(f"imported all {len(names)} modules of savo")

    from savo.cli import cli

    exe = shutil.which("savo")
    if exe is None:
        print("the savo command is not on PATH", file=sys.stderr)
        return 1
    runs = [["--version"], ["--help"]] + [[name, "--help"] for name in sorted(cli.commands)]
    for args in runs:
        done = subprocess.run([exe, *args], capture_output=True, text=True)
        if done.returncode != 0 or not done.stdout.strip():
            print(f"savo {' '.join(args)} exited {done.returncode}:\n{done.stdout}{done.stderr}", file=sys.stderr)
            return 1
    print(f"savo --version, --help and the --help of all {len(cli.commands)} subcommands "
          f"({', '.join(sorted(cli.commands))}) work")
    return 0


if __name__ == "__main__":
    sys.exit(main())
