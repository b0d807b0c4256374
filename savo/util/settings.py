"""Where KITTI lives and the defaults of each command, said once: environment and ``savo.toml``.

Sources, earlier ones win: the command-line options; ``SAVO_KITTI_RAW`` and ``SAVO_KITTI_ODOMETRY``;
``savo.toml`` in the working directory; ``$XDG_CONFIG_HOME/savo/config.toml`` (``SAVO_CONFIG=FILE``
replaces the two files by one). A file holds a ``[kitti]`` table (``raw``, ``odometry``) and one table per
command whose keys are its options without the dashes (docs/settings.md has the format). An unknown
table or key, or a value of the wrong type, is a :class:`SettingsFileError` naming the file, the key and
the fix; a command that needs a KITTI tree nobody named raises :class:`KittiNotConfigured`.

This module reads files and the environment only; the command-line layer hands it its click commands
(:meth:`Settings.default_map`) to check option keys and values with the options' own types.
"""

from __future__ import annotations

import difflib
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Tuple

from savo.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

#: The KITTI trees: [kitti] key -> environment variable.
KITTI_ENV = {"raw": "SAVO_KITTI_RAW", "odometry": "SAVO_KITTI_ODOMETRY"}
#: Environment variable naming the one settings file to read instead of the usual two.
CONFIG_ENV = "SAVO_CONFIG"
PROJECT_FILE = "savo.toml"
#: Options that act rather than set: not allowed as file defaults.
ACTIONS = frozenset({"help", "overwrite", "resume", "fresh", "verify", "list-flows", "debug", "version"})


class SettingsFileError(ConfigError):
    """A settings file is unreadable, not TOML, or holds an unknown table, key or a bad value."""


class KittiNotConfigured(ConfigError):
    """A command needs a KITTI tree that neither the command line, the environment nor a file names."""


@dataclass(frozen=True)
class Setting:
    """One value and where it came from (``"--data-root"``, ``"SAVO_KITTI_RAW"``, a file, ``"default"``)."""

    value: Any
    source: str


def _display(path: Path, cwd: Path) -> str:
    """A file path as a user would write it: relative to the working directory, or with ``~``."""
    path = Path(path)
    try:
        return os.path.join(".", str(path.resolve().relative_to(cwd.resolve())))
    except ValueError:
        pass
    home = Path.home()
    try:
        return str(Path("~") / path.resolve().relative_to(home.resolve()))
    except ValueError:
        return str(path)


def settings_files(cwd: Optional[Path] = None, environ: Optional[Mapping[str, str]] = None) -> List[Path]:
    """The settings files savo reads, lowest priority first (each may be missing)."""
    env = os.environ if environ is None else environ
    cwd = Path.cwd() if cwd is None else Path(cwd)
    if env.get(CONFIG_ENV):
        return [Path(env[CONFIG_ENV]).expanduser()]
    xdg = env.get("XDG_CONFIG_HOME")
    user_dir = Path(xdg).expanduser() if xdg else Path(env.get("HOME", str(Path.home()))) / ".config"
    return [user_dir / "savo" / "config.toml", cwd / PROJECT_FILE]


def _read_toml(path: Path, shown: str) -> Dict[str, Any]:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SettingsFileError(f"{shown}: cannot be read ({exc.strerror or exc}); fix its permissions "
                                f"or remove it.") from exc
    try:
        return tomllib.loads(data.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SettingsFileError(f"{shown}: is not valid TOML ({exc}); fix the syntax (see "
                                f"docs/settings.md).") from exc


def _suggest(word: str, choices: List[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _file_path(value: str, file: Path, cwd: Path) -> str:
    """A path written in ``file``: ``~`` expanded, relative ones taken from the file's folder."""
    p = Path(value).expanduser()
    if not p.is_absolute() and file.parent.resolve() != cwd.resolve():
        p = file.parent / p
    return str(p)


@dataclass(frozen=True)
class Settings:
    """The KITTI trees and the per-command option defaults, each with its source.

    ``files``: every file looked at, lowest priority first, with whether it exists.
    ``kitti``: ``"raw"`` / ``"odometry"`` -> Setting (path string), only those set.
    ``options``: command -> option key (dashed) -> Setting (the value as written).
    """

    files: Tuple[Tuple[str, bool], ...] = ()
    kitti: Mapping[str, Setting] = field(default_factory=dict)
    options: Mapping[str, Mapping[str, Setting]] = field(default_factory=dict)
    default_map: Dict[str, Dict[str, Any]] = field(default_factory=dict)

    # ------------------------------------------------------------------ KITTI
    def kitti_root(self, layout: str) -> Optional[Setting]:
        """The configured tree of ``layout`` (``raw`` or ``odometry``) as a Setting of a Path, or None."""
        found = self.kitti.get(layout)
        return Setting(Path(found.value), found.source) if found else None

    def require_kitti(self, layout: str, option: str = "--data-root", command: str = "savo") -> Setting:
        """The configured tree of ``layout``; KittiNotConfigured (one sentence, both ways to set it) when none is."""
        found = self.kitti_root(layout)
        if found is None:
            raise KittiNotConfigured(
                f"{command} needs the KITTI {layout} tree and none is configured: set {KITTI_ENV[layout]}=DIR "
                f"in the environment, or write `[kitti] {layout} = \"DIR\"` in savo.toml (or "
                f"~/.config/savo/config.toml), or pass {option} DIR.")
        check_tree_exists(found, layout)
        return found

    # ------------------------------------------------------------------ `savo config`
    def describe(self, chain: str = "") -> str:
        """What ``savo config`` prints: the effective settings in TOML, each with its source as a comment."""
        lines = ["# savo config: effective settings. Command-line options win, then the environment",
                 f"# ({', '.join(KITTI_ENV.values())}), then these files (later ones win):"]
        for shown, exists in self.files:
            lines.append(f"#   {shown}  ({'read' if exists else 'not found'})")
        lines += ["", "[kitti]"]
        width = max([len(_assignment(k, s.value)) for k, s in self.kitti.items()] +
                    [len(_assignment(k, s.value)) for table in self.options.values() for k, s in table.items()] +
                    [24])
        for key, env in KITTI_ENV.items():
            found = self.kitti.get(key)
            if found:
                lines.append(f"{_assignment(key, found.value):<{width}}  # {found.source}")
            else:
                lines.append(f"# {key}: not set ({env}=DIR or `{key} = \"DIR\"` here)")
        for command in sorted(self.options):
            if self.options[command]:
                lines += ["", f"[{command}]"]
                lines += [f"{_assignment(k, s.value):<{width}}  # {s.source}"
                          for k, s in sorted(self.options[command].items())]
        if chain:
            lines += ["", *("# " + line if line else "#" for line in chain.splitlines())]
        return "\n".join(lines)


def _assignment(key: str, value: Any) -> str:
    return f"{key} = {_toml_value(value)}"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(str(value))


def check_tree_exists(found: Setting, layout: str) -> None:
    """ConfigError naming the setting's source when the configured KITTI folder does not exist."""
    path = Path(found.value)
    if path.is_dir():
        return
    fix = (f"point {found.source} at the KITTI {layout} tree" if found.source in KITTI_ENV.values()
           else f"fix `{layout} = ...` under [kitti] in {found.source}")
    raise ConfigError(f"{path}: folder not found (the KITTI {layout} tree, from {found.source}); {fix}.")


# --------------------------------------------------------------------------- loading
def load_settings(commands: Optional[Mapping[str, Any]] = None, cwd: Optional[Path] = None,
                  environ: Optional[Mapping[str, str]] = None) -> Settings:
    """Read the environment and the settings files; with ``commands`` (name -> click command) check
    every option default against the options of that command and build click's ``default_map``.

    Raises SettingsFileError naming the file and key for anything it cannot use.
    """
    env = os.environ if environ is None else environ
    cwd = Path.cwd() if cwd is None else Path(cwd)
    files = settings_files(cwd, env)
    if env.get(CONFIG_ENV) and not files[0].is_file() and str(files[0]) != os.devnull:
        raise SettingsFileError(f"{files[0]}: file not found (named by {CONFIG_ENV}); point {CONFIG_ENV} at a "
                                f"settings file or unset it.")
    kitti: Dict[str, Setting] = {}
    options: Dict[str, Dict[str, Setting]] = {}
    seen = []
    for path in files:
        shown = _display(path, cwd) if str(path) != os.devnull else str(path)
        exists = path.is_file() or str(path) == os.devnull
        seen.append((shown, exists and str(path) != os.devnull))
        if not exists or str(path) == os.devnull:
            continue
        data = _read_toml(path, shown)
        for section, table in data.items():
            if section != "kitti" and commands is not None and section not in commands:
                choices = ["kitti"] + sorted(c for c in commands if c != "config")
                raise SettingsFileError(
                    f"{shown}: unknown table [{section}]{_suggest(section, choices)}; the tables are "
                    f"{', '.join('[' + c + ']' for c in choices)}.")
            if not isinstance(table, dict):
                raise SettingsFileError(f"{shown}: {section} = {_toml_value(table)} is a value, not a table; "
                                        f"write it as [{section}] followed by key = value lines.")
            if section == "kitti":
                kitti.update(_kitti_table(table, path, shown, cwd))
                continue
            merged = options.setdefault(section, {})
            for key, value in _option_table(section, table, shown).items():
                if isinstance(value, str) and _is_path_option(commands, section, key):
                    value = _file_path(value, path, cwd)
                merged[key] = Setting(value, shown)
    for key, var in KITTI_ENV.items():
        if env.get(var):
            kitti[key] = Setting(str(Path(env[var]).expanduser()), var)
    settings = Settings(files=tuple(seen), kitti=kitti, options=options)
    if commands is not None:
        settings = Settings(files=settings.files, kitti=kitti, options=options,
                            default_map=_default_map(options, commands))
    return settings


def _kitti_table(table: Mapping[str, Any], path: Path, shown: str, cwd: Path) -> Dict[str, Setting]:
    out = {}
    for key, value in table.items():
        if key not in KITTI_ENV:
            raise SettingsFileError(f"{shown}: [kitti] has no key {key!r}{_suggest(key, list(KITTI_ENV))}; "
                                    f"the keys are raw and odometry (the two KITTI trees).")
        if not isinstance(value, str) or not value.strip():
            raise SettingsFileError(f"{shown}: [kitti] {key} = {_toml_value(value)} is not a folder; write it "
                                    f"as {key} = \"/path/to/kitti/{key}\".")
        out[key] = Setting(_file_path(value, path, cwd), shown)
    return out


def _option_table(section: str, table: Mapping[str, Any], shown: str) -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    for raw_key, value in table.items():
        key = raw_key.replace("_", "-")
        if key in out:
            raise SettingsFileError(f"{shown}: [{section}] sets {key!r} twice ({raw_key!r} is the same key); "
                                    f"keep one.")
        if isinstance(value, dict):
            raise SettingsFileError(f"{shown}: [{section}] {raw_key} is a table; give it a value as "
                                    f"`savo {section} --{key}` takes it.")
        out[key] = value
    return out


def _options_of(command: Any) -> Dict[str, Any]:
    """Dashed option key -> click Option of a click command (long names only)."""
    import click

    found = {}
    for param in command.params:
        if isinstance(param, click.Option):
            for opt in param.opts:
                if opt.startswith("--"):
                    found[opt[2:]] = param
    return found


def _is_path_option(commands: Optional[Mapping[str, Any]], section: str, key: str) -> bool:
    import click

    if commands is None or section not in commands:
        return False
    param = _options_of(commands[section]).get(key)
    return param is not None and isinstance(param.type, click.Path)


def _default_map(options: Mapping[str, Mapping[str, Setting]], commands: Mapping[str, Any]) -> Dict[str, Dict[str, Any]]:
    """click ``default_map`` from the file defaults, each value checked with its option's own type."""
    import click

    result: Dict[str, Dict[str, Any]] = {}
    for section, table in options.items():
        command = commands[section]
        known = _options_of(command)
        allowed = sorted(k for k in known if k not in ACTIONS)
        for key, setting in table.items():
            where = f"{setting.source}: [{section}] {key}"
            if key in ACTIONS and key in known:
                raise SettingsFileError(f"{where} cannot be set in a file (it acts, it does not set a default); "
                                        f"pass --{key} on the command line instead.")
            if key not in known:
                raise SettingsFileError(
                    f"{setting.source}: [{section}] has no key {key!r}{_suggest(key, allowed)}; the keys are the "
                    f"options of `savo {section} --help` without the dashes.")
            param = known[key]
            value = setting.value
            if param.multiple:
                value = [value] if isinstance(value, (str, int, float)) and not isinstance(value, bool) else value
                if not isinstance(value, list) or any(isinstance(v, (list, dict)) for v in value):
                    raise SettingsFileError(f"{where} = {_toml_value(setting.value)} is not a list of values; write "
                                            f"it as {key} = [\"A\", \"B\"].")
            elif isinstance(value, (list, dict)):
                raise SettingsFileError(f"{where} = {_toml_value(value)} is a list; --{key} takes one value, "
                                        f"e.g. {key} = {_example(param)}.")
            try:
                param.process_value(click.Context(command, info_name=section), value)
            except (click.BadParameter, TypeError, ValueError, AttributeError) as exc:
                reason = exc.message if isinstance(exc, click.ClickException) else str(exc)
                raise SettingsFileError(f"{where} = {_toml_value(value)} is invalid ({reason.rstrip('.')}); give it "
                                        f"a value as `savo {section} --{key}` takes it, e.g. "
                                        f"{key} = {_example(param)}.") from exc
            result.setdefault(section, {})[param.name] = value
    return result


def _example(param: Any) -> str:
    """An example TOML value for an option: its default when it has one, else a value of its type."""
    import click

    if param.is_flag:
        return "true"
    default = param.default if not callable(param.default) else None
    if default is not None and not isinstance(default, (list, tuple)):
        return _toml_value(str(default) if isinstance(default, Path) else default)
    if isinstance(param.type, click.Choice):
        return _toml_value(param.type.choices[0])
    examples = {click.INT: "1", click.FLOAT: "0.5", click.BOOL: "true"}
    if param.type in examples:
        return examples[param.type]
    return "\"...\""
