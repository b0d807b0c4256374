"""`savo train` behind the CLI: defaults, what to do with an existing run, then the trainer.

Without --data the shards of ``cache/kitti`` are used, without --out the run goes
to ``runs/<ablation>`` (:mod:`savo.util.defaults`). A run folder that already holds a
run is handled like `savo prep` handles its output:

- the same options as that run: it is continued (as with ``--resume``), so an
  interrupted ``savo train --ablation full`` finishes when typed again;
- other options: refused with the differing options named, unless ``--resume``
  (continue it with the new options, e.g. more ``--steps``) or ``--overwrite``
  (delete that run's files and start over).

The first line printed names the data, the run folder and which of these happened.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional

from savo.errors import ConfigError, file_error

#: config.json fields that say how a run is executed, not what it is: not compared.
_RUNTIME_FIELDS = ("resume", "device", "workers", "out", "threads", "compile")
#: What a run folder holds (trainer.py); ``--overwrite`` deletes these and nothing else.
RUN_FILES = ("config.json", "config_history.json", "metrics.csv", "loss_curves.png", "samples.png", "checkpoints",
             "tb")


def run_train_command(*, data: Optional[Path] = None, ablation: Optional[str] = None,
                      out: Optional[Path] = None, resume: bool = False, overwrite: bool = False,
                      config_file: Optional[Path] = None, overrides: Iterable[str] = (), progress: bool = True,
                      **options: Any) -> str:
    """Build the configuration from the command-line options, train, and return the summary.

    ``options`` are TrainConfig fields (None or False = not given). With ``resume``, the
    run folder's config.json is the base, so ``savo train --out RUN --resume`` needs
    nothing else; options given again override it (e.g. more --steps).
    """
    from savo.util.defaults import run_folder, train_data
    from savo.train.config import TrainConfig, build_config, load_config_file, parse_overrides
    from savo.train.trainer import train

    if resume and overwrite:
        raise ConfigError("--resume continues the run in --out and --overwrite starts it over; pass one of them.")
    overrides = tuple(overrides)
    from_file = load_config_file(config_file) if config_file is not None else {}
    from_set = parse_overrides(overrides)
    name = from_set.get("ablation") or ablation or from_file.get("ablation") or TrainConfig().ablation
    why: Dict[str, str] = {}
    if out is None and "out" not in from_set and "out" not in from_file:
        out, why["out"] = run_folder(str(name)), " (the default --out)"
    run_dir = Path(from_set.get("out") or out or from_file["out"])
    saved_path = run_dir / "config.json"
    has_run = saved_path.is_file()
    if resume and not has_run:
        raise file_error(run_dir, "holds no config.json, so there is no run to resume",
                         fix="drop --resume to start a new run there", cls=ConfigError)
    if data is None and "data" not in from_set and "data" not in from_file and not resume:
        chosen = train_data()
        data, why["data"] = chosen.value, f" ({chosen.source})"

    cli = {k: (None if v is False else v) for k, v in options.items()}
    cli.update(data=data, ablation=ablation, out=out, resume=True if resume else None)
    action = ", resuming it (--resume)" if resume else ""
    base = load_config_file(saved_path) if resume else None
    if has_run and not resume:
        if overwrite:
            if os.environ.get("RANK", "0") == "0":  # under torchrun one process deletes
                remove_run(run_dir)
            action = ", starting it over (--overwrite)"
        else:
            saved = load_config_file(saved_path)
            wanted = build_config(cli=cli, config_file=config_file, overrides=overrides)
            differences = differing_options(saved, wanted.to_dict())
            if differences:
                raise file_error(run_dir, f"holds a run with other options ({'; '.join(differences)})",
                                 fix="pass --resume to continue it with these options, --overwrite to start over, "
                                     "or choose another --out", cls=ConfigError)
            base, resume, action = saved, True, ", continuing the run there (same options)"
            cli["resume"] = True
    config = build_config(cli=cli, config_file=config_file, overrides=overrides, base=base)
    if not resume and config.resume:
        config = config.replace(resume=False)
    from savo.util.runtime import set_threads

    set_threads(config.threads)  # before the first torch operation; None: all cores
    note = (f"savo train: {config.ablation} on {config.data}{why.get('data', '')} into "
            f"{config.out}{why.get('out', '')}{action}.")
    summary = str(train(config, progress=progress))
    return f"{note}\n{summary}" if summary else ""


def differing_options(saved: Mapping[str, Any], wanted: Mapping[str, Any]) -> List[str]:
    """The options in which two TrainConfig dicts differ, as typed: ``--steps 1000 there, --steps 5 now``.

    Fields of how a run is executed (device, workers, ...) are not compared; an unset
    ``size`` (the shards' size) matches any; ``data`` compares as resolved paths.
    """
    from savo.train.config import as_typed

    found = []
    for key in sorted(set(saved) | set(wanted)):
        old, new = saved.get(key), wanted.get(key)
        if key in _RUNTIME_FIELDS or (key == "size" and new is None):
            continue
        if key == "data" and old is not None and new is not None:
            if Path(str(old)).resolve() == Path(str(new)).resolve():
                continue
        if key in ("loss", "model") and isinstance(old, dict) and isinstance(new, dict):
            prefix = "w_" if key == "loss" else "model."
            for sub in sorted(set(old) | set(new)):
                if _normal(old.get(sub)) != _normal(new.get(sub)):
                    found.append(f"--set {prefix}{sub}={_shown(old.get(sub))} there, "
                                 f"--set {prefix}{sub}={_shown(new.get(sub))} now")
            continue
        if _normal(old) != _normal(new):
            found.append(f"{as_typed(key, old)} there, {as_typed(key, new)} now")
    return found


def _normal(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def _shown(value: Any) -> str:
    return "default" if value is None else str(value)


def remove_run(run_dir: Path) -> None:
    """Delete a run's own files (:data:`RUN_FILES`) from ``run_dir``; anything else there is left alone."""
    for name in RUN_FILES:
        path = Path(run_dir) / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()
