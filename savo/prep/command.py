"""`savo prep` behind the CLI: turn click options into a PrepConfig, run, and return the summary."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional, Tuple

from savo.errors import ConfigError


def run_prep_command(*, data_root: Optional[Path] = None, layout: Optional[str] = None, out: Optional[Path] = None,
                     verify_dir: Optional[Path] = None, list_flows: bool = False, seqs: Optional[str] = None,
                     drive_patterns: Tuple[str, ...] = (), exclude_scenes: Optional[Path] = None,
                     flow_name: str = "farneback", flow_params: Tuple[str, ...] = (), min_flow: Optional[float] = None,
                     size: Optional[Tuple[int, int]] = None, progress: bool = True, **options: Any) -> str:
    """Run one `savo prep` invocation (prep, ``--verify`` or ``--list-flows``) and return what to print."""
    from savo.prep.config import PrepConfig, parse_flow_params, parse_seqs, read_scene_list

    if list_flows:
        from savo.prep.flow import describe_backends

        return describe_backends()
    if verify_dir is not None:
        from savo.prep.verifier import verify

        return str(verify(verify_dir))
    missing = [name for name, v in (("--data-root", data_root), ("--layout", layout), ("--out", out)) if v is None]
    if missing:
        raise ConfigError(f"savo prep needs {', '.join(missing)}; see `savo prep --help`.")
    from savo.prep.pipeline import prep

    config = PrepConfig(data_root=Path(data_root), layout=layout, out=Path(out), seqs=parse_seqs(seqs),
                        drive_patterns=tuple(drive_patterns),
                        exclude_scenes=read_scene_list(exclude_scenes) if exclude_scenes else (),
                        flow=flow_name, flow_params=parse_flow_params(tuple(flow_params)),
                        **({"size": tuple(size)} if size else {}),
                        **({"min_flow": min_flow} if min_flow is not None else {}),
                        **{k: v for k, v in options.items() if v is not None})
    return str(prep(config, progress=progress))
