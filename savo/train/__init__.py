"""Training: shard dataset, networks, losses, ablation presets and the training loop.

Importing this package is cheap: torch and the networks load inside the
functions. ``run_train_command`` is what ``savo train`` calls.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Optional


def run_train_command(*, data: Optional[Path] = None, ablation: Optional[str] = None,
                      out: Optional[Path] = None, resume: bool = False, config_file: Optional[Path] = None,
                      overrides: Iterable[str] = (), progress: bool = True, **options: Any) -> str:
    """Build the configuration from the command-line options, train, and return the summary.

    ``options`` are TrainConfig fields (None = not given). With ``resume``, the
    run folder's config.json is the base, so ``savo train --out RUN --resume``
    needs nothing else; options given again override it (e.g. more --steps).
    """
    from savo.errors import ConfigError, file_error
    from savo.train.config import build_config, load_config_file
    from savo.train.trainer import train

    base = None
    if resume:
        if out is None:
            raise ConfigError("--resume needs --out, the run folder to continue.")
        saved = Path(out) / "config.json"
        if not saved.is_file():
            raise file_error(out, "holds no config.json, so there is no run to resume",
                             fix="drop --resume to start a new run there", cls=ConfigError)
        base = load_config_file(saved)
    cli = {k: (None if v is False else v) for k, v in options.items()}
    cli.update(data=data, ablation=ablation, out=out, resume=True if resume else None)
    config = build_config(cli=cli, config_file=config_file, overrides=overrides, base=base)
    if not resume and config.resume:
        config = config.replace(resume=False)
    return str(train(config, progress=progress))


__all__ = ["run_train_command"]
