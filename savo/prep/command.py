"""`savo prep` behind the CLI: turn click options into a PrepConfig, run, and return the summary.

Without --data-root, --layout or --out the defaults of :mod:`savo.defaults` apply
(the configured KITTI tree, its detected layout, ``cache/kitti``); the first line
printed says which tree, layout and output folder were used.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional, Tuple

if TYPE_CHECKING:
    from savo.settings import Settings


def run_prep_command(*, data_root: Optional[Path] = None, layout: Optional[str] = None, out: Optional[Path] = None,
                     verify_dir: Optional[Path] = None, list_flows: bool = False, seqs: Optional[str] = None,
                     drive_patterns: Tuple[str, ...] = (), exclude_scenes: Optional[Path] = None,
                     flow_name: str = "farneback", flow_params: Tuple[str, ...] = (), min_flow: Optional[float] = None,
                     size: Optional[Tuple[int, int]] = None, progress: bool = True,
                     settings: Optional["Settings"] = None, **options: Any) -> str:
    """Run one `savo prep` invocation (prep, ``--verify`` or ``--list-flows``) and return what to print.

    ``settings`` (where KITTI lives) defaults to :func:`savo.settings.load_settings`.
    """
    from savo.prep.config import PrepConfig, parse_flow_params, parse_seqs, read_scene_list

    if list_flows:
        from savo.prep.flow import describe_backends

        return describe_backends()
    if verify_dir is not None:
        from savo.prep.verifier import verify

        return str(verify(verify_dir))
    from savo.defaults import prep_inputs
    from savo.prep.pipeline import prep
    from savo.settings import load_settings

    chosen = prep_inputs(settings if settings is not None else load_settings(), data_root, layout, out,
                         split=options.get("split") or "train")
    config = PrepConfig(data_root=chosen.data_root, layout=chosen.layout, out=chosen.out, seqs=parse_seqs(seqs),
                        drive_patterns=tuple(drive_patterns),
                        exclude_scenes=read_scene_list(exclude_scenes) if exclude_scenes else (),
                        flow=flow_name, flow_params=parse_flow_params(tuple(flow_params)),
                        **({"size": tuple(size)} if size else {}),
                        **({"min_flow": min_flow} if min_flow is not None else {}),
                        **{k: v for k, v in options.items() if v is not None})
    return chosen.note + "\n" + str(prep(config, progress=progress))
