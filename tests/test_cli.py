"""The command line: help everywhere, version, one-line errors with exit 2."""

import subprocess
import sys

import pytest
from click.testing import CliRunner

from savo import __version__
from savo.cli import cli, main, parse_size

COMMANDS = ["synth", "prep", "train", "eval", "predict", "ablate", "demo", "config"]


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
