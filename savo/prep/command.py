"""`savo prep` behind the CLI: turn click options into a PrepConfig, run, and return the summary.

Without --data-root, --layout or --out the defaults of :mod:`savo.util.defaults` apply
(the configured KITTI tree, its detected layout, ``cache/kitti``); the first line
printed says which tree, layout and output folder were used. Own footage
(``--layout frames`` or ``video``) needs --data-root; its --out defaults to
``cache/<name of the folder or video>``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional, Tuple

if TYPE_CHECKING:
    from savo.util.settings import Settings


def run_prep_command(*, data_root: Optional[Path] = None, layout: Optional[str] = None, out: Optional[Path] = None,
                     verify_dir: Optional[Path] = None, list_flows: bool = False, seqs: Optional[str] = None,
                     drive_patterns: Tuple[str, ...] = (), exclude_scenes: Optional[Path] = None,
                     flow_name: str = "farneback", flow_params: Tuple[str, ...] = (), min_flow: Optional[float] = None,
                     size: Optional[Tuple[int, int]] = None, progress: bool = True,
                     settings: Optional["Settings"] = None, **options: Any) -> str:
    """Run one `savo prep` invocation (prep, ``--verify`` or ``--list-flows``) and return what to print.

    ``settings`` (where KITTI lives) defaults to :func:`savo.util.settings.load_settings`.
    """
    from savo.prep.config import PrepConfig, parse_flow_params, parse_seqs, read_scene_list

    if list_flows:
        from savo.prep.flow import describe_backends

        return describe_backends()
    if verify_dir is not None:
        from savo.prep.verifier import verify

        return str(verify(verify_dir))
    from savo.util.defaults import prep_inputs
    from savo.prep.pipeline import prep
    from savo.prep.sources import OWN_LAYOUTS
    from savo.util.settings import load_settings

    if layout in OWN_LAYOUTS:
        chosen = own_inputs(data_root, layout, out)
    else:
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


def own_inputs(data_root: Optional[Path], layout: str, out: Optional[Path]):
    """--data-root (required) and --out (default ``cache/<name>``) of own footage, with the line saying so."""
    from savo.util.defaults import PrepInputs
    from savo.errors import ConfigError

    if data_root is None:
        what = "a video file or a folder of videos" if layout == "video" else "a folder of frames (or of such folders)"
        raise ConfigError(f"--layout {layout} needs --data-root: {what}.")
    name = Path(data_root).stem if Path(data_root).is_file() else Path(data_root).name
    target = Path(out) if out is not None else Path("cache") / name
    note = (f"{layout} {data_root} (--layout {layout}), writing {target}"
            f"{'' if out is not None else ' (the default --out)'}.")
    return PrepInputs(Path(data_root), layout, target, note)
