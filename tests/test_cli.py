"""The command line: help everywhere, version, one-line errors (exit 2 for bad input, exit 1 for a bug)."""

import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from savo import __version__
from savo.cli import cli, main, parse_size

COMMANDS = ["synth", "prep", "train", "eval", "predict", "export", "ablate", "demo", "config"]


def test_version():
    result = CliRunner().invoke(cli, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help_with_examples(command):
    result = CliRunner().invoke(cli, [command, "--help"])
    assert result.exit_code == 0, result.output
    assert "Example" in result.output


def test_parse_size():
    assert parse_size("416x128") == (416, 128)
    assert parse_size("1242X375") == (1242, 375)


def test_bad_size_exits_2():
    result = CliRunner().invoke(cli, ["synth", "--out", "x", "--size", "banana"])
    assert result.exit_code == 2
    assert "WxH" in result.output


def test_savo_error_is_one_line_and_exit_2(tmp_path, capsys):
    # A data folder that is not a shard set is a SavoError in `savo train`.
    with pytest.raises(SystemExit) as info:
        main(["train", "--data", str(tmp_path / "nothing"), "--ablation", "full", "--out", str(tmp_path / "run")])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("savo: error:")
    assert "\n" not in err and "Traceback" not in err


def test_help_is_fast_and_imports_no_torch():
    code = "import sys, savo.cli; assert 'torch' not in sys.modules and 'cv2' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def _required_args(command, tmp_path):
    """The options a command cannot run without, each given a path under tmp_path."""
    args = []
    for param in cli.commands[command].params:
        if param.required and isinstance(param, click.Option):
            args += [param.opts[0], str(tmp_path / param.name)]
    return args


def test_commands_list_is_the_groups():
    assert sorted(COMMANDS) == sorted(cli.commands)


@pytest.mark.parametrize("command", sorted(cli.commands))
def test_a_bug_in_any_command_is_one_line_naming_it_and_exit_1(command, tmp_path, monkeypatch, capsys):
    def broken(**kwargs):
        raise RuntimeError(f"boom in\n{command}")

    monkeypatch.setattr(cli.commands[command], "callback", broken)
    with pytest.raises(SystemExit) as info:
        main([command, *_required_args(command, tmp_path)])
    assert info.value.code == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"savo: unexpected error RuntimeError: boom in {command} at ")
    assert "bug" in err and "savo --debug" in err
    # with --debug the exception itself propagates (the console shows its traceback)
    with pytest.raises(RuntimeError, match="boom"):
        main(["--debug", command, *_required_args(command, tmp_path)])


def _run_savo_without(module, argv):
    """Run the console entry point in a fresh interpreter in which ``module`` cannot be imported."""
    code = ("import sys\n"
            f"for name in {[module, module + '.spatial']!r}:\n"
            "    sys.modules[name] = None\n"
            "from savo.cli import main\n"
            f"main({argv!r})\n")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)


def test_a_missing_runtime_dependency_names_the_module_and_where_it_is_imported(tmp_path):
    # The failure a fresh install without scipy showed: one line, the module, the savo line importing it.
    done = _run_savo_without("scipy", ["synth", "--out", str(tmp_path / "s"), "--frames", "2", "--size", "64x32"])
    assert done.returncode == 1
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert done.stderr.startswith("savo: unexpected error ModuleNotFoundError: ")
    # The line named is savo's first import of scipy on the way to the synth command (roads.py, imported
    # by world.py), found here independently of the error handler: in the source file itself.
    import savo.synth.roads as roads

    source = Path(roads.__file__).read_text().splitlines()
    line = next(n for n, text in enumerate(source, 1) if text.startswith("from scipy"))
    assert "scipy" in done.stderr and f"at savo/synth/roads.py:{line}" in done.stderr and "savo --debug" in done.stderr
    debug = _run_savo_without("scipy", ["--debug", "synth", "--out", str(tmp_path / "s")])
    assert debug.returncode == 1 and "Traceback" in debug.stderr and "roads.py" in debug.stderr


def test_train_fields_named_by_their_options_are_options_of_savo_train():
    # error messages name these TrainConfig fields by `--` + the field with dashes: those must exist
    from savo.train.config import CLI_FIELDS, FIELD_TYPES

    options = {opt for p in cli.commands["train"].params for opt in getattr(p, "opts", [])}
    for key in CLI_FIELDS:
        assert key in FIELD_TYPES and "--" + key.replace("_", "-") in options, key


def test_a_subcommand_help_with_settings_imports_no_torch(tmp_path):
    code = ("import sys; from savo.cli import main\n"
            "try:\n    main(['train', '--help'])\nexcept SystemExit:\n    pass\n"
            "assert 'torch' not in sys.modules and 'cv2' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path, capture_output=True)


def test_savo_train_help_lists_every_option_once_under_its_purpose():
    from savo.cli import TRAIN_GROUPS

    text = CliRunner().invoke(cli, ["train", "--help"]).output
    headings = [h for h, _ in TRAIN_GROUPS]
    where = [text.index(f"\n{h}:\n") for h in headings]
    assert where == sorted(where)  # in the order of TRAIN_GROUPS
    names = [n for _, group in TRAIN_GROUPS for n in group]
    assert len(names) == len(set(names))
    params = {p.name for p in cli.commands["train"].params}
    assert set(names) == params  # every option has a group, and no group names a missing one
    sections = dict(zip(headings, (text[a:b] for a, b in zip(where, where[1:] + [text.index("\nOther options:")]))))
    assert "--lr FLOAT" in sections["Loss and optimisation"] and "--threads INTEGER" in sections["Machine"]
    assert text.count("--seq-len") == 1
