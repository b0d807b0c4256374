"""Where KITTI lives and command defaults: environment, savo.toml, the user config, `savo config`.

Everything here is files and folders; no network, no torch.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from savo.cli import cli, main
from savo.util.defaults import choose_checkpoint, find_runs, prep_inputs, prep_out, results_folder
from savo.errors import ConfigError, SavoError
from savo.util.settings import KittiNotConfigured, SettingsFileError, load_settings

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib


@pytest.fixture
def home(tmp_path, monkeypatch):
    """A working directory and a home of their own, reading the real settings files (SAVO_CONFIG unset)."""
    monkeypatch.delenv("SAVO_CONFIG")
    monkeypatch.delenv("XDG_CONFIG_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return tmp_path


def _tree(root: Path, layout: str) -> Path:
    """The folder skeleton of a KITTI tree (tree_layouts looks at folders only)."""
    if layout == "raw":
        (root / "2011_09_26" / "2011_09_26_drive_0001_sync" / "image_02" / "data").mkdir(parents=True)
    else:
        (root / "sequences" / "09" / "image_2").mkdir(parents=True)
    return root


def _user_config(home: Path, text: str) -> Path:
    path = home / "home" / ".config" / "savo" / "config.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def _commands():
    return cli.commands


# --------------------------------------------------------------------------- precedence
def test_command_line_then_environment_then_savo_toml_then_user_config(home, monkeypatch):
    for name in ("a", "b", "c", "d"):
        _tree(home / name, "raw")
    _user_config(home, f'[kitti]\nraw = "{home / "d"}"\nodometry = "{home / "d"}"\n')
    s = load_settings(_commands())
    assert (s.kitti_root("raw").value, s.kitti_root("raw").source) == (home / "d", "~/.config/savo/config.toml")
    Path("savo.toml").write_text(f'[kitti]\nraw = "{home / "c"}"\n')
    s = load_settings(_commands())
    assert (s.kitti_root("raw").value, s.kitti_root("raw").source) == (home / "c", os.path.join(".", "savo.toml"))
    assert s.kitti_root("odometry").value == home / "d"  # the user config still fills what savo.toml leaves out
    monkeypatch.setenv("SAVO_KITTI_RAW", str(home / "b"))
    s = load_settings(_commands())
    assert (s.kitti_root("raw").value, s.kitti_root("raw").source) == (home / "b", "SAVO_KITTI_RAW")
    chosen = prep_inputs(s, data_root=home / "a")
    assert chosen.data_root == home / "a" and "--data-root" in chosen.note
    chosen = prep_inputs(s)
    assert chosen.data_root == home / "b" and "SAVO_KITTI_RAW" in chosen.note


def test_xdg_config_home_and_paths_relative_to_the_file(home, monkeypatch):
    xdg = home / "xdg"
    (xdg / "savo").mkdir(parents=True)
    (xdg / "savo" / "config.toml").write_text('[kitti]\nodometry = "trees/odo"\nraw = "~/raw"\n')
    monkeypatch.setenv("XDG_CONFIG_HOME", str(xdg))
    s = load_settings(_commands())
    assert s.kitti_root("odometry").value == xdg / "savo" / "trees" / "odo"
    assert s.kitti_root("raw").value == home / "home" / "raw"


def test_savo_config_env_names_the_one_file(home, monkeypatch):
    other = home / "elsewhere.toml"
    other.write_text('[kitti]\nraw = "/data/raw"\n')
    Path("savo.toml").write_text('[kitti]\nraw = "/not/this"\n')
    monkeypatch.setenv("SAVO_CONFIG", str(other))
    assert load_settings(_commands()).kitti_root("raw").value == Path("/data/raw")
    monkeypatch.setenv("SAVO_CONFIG", str(home / "missing.toml"))
    with pytest.raises(SettingsFileError, match="missing.toml: file not found .*SAVO_CONFIG"):
        load_settings(_commands())


def test_file_defaults_reach_the_options_and_the_command_line_wins(home):
    Path("savo.toml").write_text('[train]\nsteps = 7\nbatch_size = 3\n[prep]\nsize = "64x32"\nflow-param = "winsize=5"\n')
    s = load_settings(_commands())
    assert s.default_map == {"train": {"steps": 7, "batch_size": 3},
                             "prep": {"size": "64x32", "flow_params": ["winsize=5"]}}
    # through click: a file default fills an option that is not typed, a typed one wins
    ctx = cli.commands["train"].make_context("train", ["--steps", "9"], default_map=s.default_map["train"])
    assert (ctx.params["steps"], ctx.params["batch_size"]) == (9, 3)
    ctx = cli.commands["prep"].make_context("prep", [], default_map=s.default_map["prep"])
    assert ctx.params["size"] == (64, 32) and ctx.params["flow_params"] == ("winsize=5",)


# --------------------------------------------------------------------------- bad files
@pytest.mark.parametrize("text, words", [
    ('[train]\nstepz = 3\n', ["savo.toml", "[train]", "'stepz'", "did you mean 'steps'", "savo train --help"]),
    ('[train]\nsteps = "many"\n', ["savo.toml", "[train] steps", "'many' is not a valid integer",
                                   "savo train --steps", "steps = 1"]),
    ('[prep]\nsize = [416, 128]\n', ["savo.toml", "[prep] size", "takes one value", 'size = "416x128"']),
    ('[prep]\nsize = "big"\n', ["savo.toml", "[prep] size", "WxH"]),
    ('[trian]\nsteps = 3\n', ["savo.toml", "[trian]", "did you mean 'train'"]),
    ('[kitti]\nraw = 3\n', ["savo.toml", "[kitti] raw", 'raw = "/path/to/kitti/raw"']),
    ('[kitti]\nlidar = "x"\n', ["savo.toml", "'lidar'", "raw and odometry"]),
    ('[train]\nresume = true\n', ["savo.toml", "[train] resume", "pass --resume on the command line"]),
    ('[eval]\ndevice = "gpu"\n', ["savo.toml", "[eval] device", "'gpu' is not one of", 'device = "auto"']),
    ('[kitti]\nraw = "/x"\nodometry = {a = 1}\n', ["savo.toml", "[kitti] odometry", "is not a folder"]),
    ('[train\nsteps = 1\n', ["savo.toml", "not valid TOML", "line 1"]),
    ('[train]\nseq-len = 3\nseq_len = 4\n', ["savo.toml", "'seq-len' twice"]),
])
def test_bad_settings_file_names_file_key_and_fix(home, text, words):
    Path("savo.toml").write_text(text)
    with pytest.raises(SettingsFileError) as info:
        load_settings(_commands())
    message = str(info.value)
    for word in words:
        assert word in message, message
    assert "\n" not in message


def test_a_broken_savo_toml_stops_every_command_in_one_line_but_not_help(home, capsys):
    Path("savo.toml").write_text('[train]\nstepz = 3\n')
    with pytest.raises(SystemExit) as info:
        main(["synth", "--out", "x", "--size", "64x32", "--frames", "2"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("savo: error:") and "stepz" in err and "\n" not in err
    assert not Path("x").exists()
    result = CliRunner().invoke(cli, ["train", "--help"])
    assert result.exit_code == 0 and "--ablation" in result.output


# --------------------------------------------------------------------------- KITTI not configured
@pytest.mark.parametrize("argv, names", [
    (["prep", "--flow", "farneback"], ["SAVO_KITTI_RAW", "savo.toml", "[kitti] raw", "--data-root"]),
    (["prep", "--layout", "odometry"], ["SAVO_KITTI_ODOMETRY", "savo.toml", "[kitti] odometry", "--data-root"]),
    (["eval", "--seq", "09", "--method", "zero"], ["SAVO_KITTI_ODOMETRY", "savo.toml", "[kitti] odometry"]),
    (["eval", "--depth", "--split-file", "s.txt", "--checkpoint", "c.pt"], ["SAVO_KITTI_RAW", "[kitti] raw"]),
])
def test_no_kitti_configured_is_one_sentence_naming_both_ways(home, capsys, argv, names):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("savo: error:") and "\n" not in err and err.count(". ") == 0
    for name in names:
        assert name in err, err


def test_kitti_folder_missing_or_of_the_other_layout(home, monkeypatch):
    monkeypatch.setenv("SAVO_KITTI_RAW", str(home / "nowhere"))
    with pytest.raises(ConfigError, match="nowhere: folder not found .*SAVO_KITTI_RAW"):
        prep_inputs(load_settings(_commands()))
    monkeypatch.setenv("SAVO_KITTI_RAW", str(_tree(home / "odo", "odometry")))
    with pytest.raises(ConfigError, match="holds a KITTI odometry tree, not the raw tree; point SAVO_KITTI_RAW"):
        prep_inputs(load_settings(_commands()))


def test_prep_defaults_detect_the_layout_and_chain_the_output(home, monkeypatch):
    assert prep_out("raw") == Path("cache/kitti") and prep_out("odometry") == Path("cache/kitti_odometry")
    assert prep_out("odometry", "test") == Path("cache/kitti_odometry_test")
    monkeypatch.setenv("SAVO_KITTI_ODOMETRY", str(_tree(home / "odo", "odometry")))
    chosen = prep_inputs(load_settings(_commands()))  # no raw tree configured: the odometry tree
    assert (chosen.layout, chosen.out) == ("odometry", Path("cache/kitti_odometry"))
    assert "detected" in chosen.note
    both = _tree(_tree(home / "both", "raw"), "odometry")
    with pytest.raises(ConfigError, match="both raw drives and odometry sequences; pass --layout"):
        prep_inputs(load_settings(_commands()), data_root=both)
    assert prep_inputs(load_settings(_commands()), data_root=both, layout="raw").layout == "raw"


# --------------------------------------------------------------------------- runs
def _run(root: Path, name: str, files, when: float) -> Path:
    folder = root / name
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "config.json").write_text("{}")
    for f in files:
        path = folder / "checkpoints" / f
        path.write_bytes(b"")
        os.utime(path, (when, when))
    return folder


def test_the_most_recent_run_and_its_best_checkpoint(home):
    runs = Path("runs")
    _run(runs, "old", ["last.pt", "best.pt"], 1_000)
    _run(runs, "new", ["last.pt"], 2_000)
    (runs / "empty").mkdir()
    assert [p.name for p in find_runs(runs)] == ["new", "old"]
    choice = choose_checkpoint()
    assert choice.path == runs / "new" / "checkpoints" / "last.pt" and choice.run == "new"
    assert "the most recent run in runs/" in choice.note and "old" in choice.note
    assert results_folder(choice) == Path("results/new")
    choice = choose_checkpoint(run="old")
    assert choice.path == runs / "old" / "checkpoints" / "best.pt" and "--run old" in choice.note
    loose = choose_checkpoint(Path("somewhere/model.pt"))
    assert loose.run is None and results_folder(loose) == Path("results")
    assert choose_checkpoint(runs / "old" / "checkpoints" / "last.pt").run == "old"
    with pytest.raises(ConfigError, match="--run nope: runs/nope is not a run folder .*holds new, old"):
        choose_checkpoint(run="nope")
    with pytest.raises(ConfigError, match="runs/empty/checkpoints: holds neither best.pt nor last.pt"):
        choose_checkpoint(run="empty")


def test_no_run_yet(home):
    with pytest.raises(ConfigError, match="most recent run in runs/ by default, and there is none; .*savo train"):
        choose_checkpoint()


# --------------------------------------------------------------------------- savo config
def test_savo_config_prints_values_with_sources_as_toml(home, monkeypatch):
    _user_config(home, '[kitti]\nodometry = "/data/odometry"\n[eval]\ndevice = "cpu"\n')
    Path("savo.toml").write_text('[kitti]\nraw = "/data/raw"\n[train]\nsteps = 20000\nbatch-size = 8\n')
    monkeypatch.setenv("SAVO_KITTI_RAW", "/fast/raw")
    result = CliRunner().invoke(cli, ["config"])
    assert result.exit_code == 0, result.output
    out = result.output
    lines = {line.split("#")[0].strip(): line.split("#")[-1].strip() for line in out.splitlines() if " = " in line}
    assert lines['raw = "/fast/raw"'] == "SAVO_KITTI_RAW"
    assert lines['odometry = "/data/odometry"'] == "~/.config/savo/config.toml"
    assert lines["steps = 20000"] == os.path.join(".", "savo.toml")
    assert lines['device = "cpu"'] == "~/.config/savo/config.toml"
    assert "(read)" in out and "cache/kitti" in out and "runs/<ablation>" in out
    parsed = tomllib.loads(out)  # the output is TOML: it can start a savo.toml
    assert parsed == {"kitti": {"raw": "/fast/raw", "odometry": "/data/odometry"},
                      "eval": {"device": "cpu"}, "train": {"steps": 20000, "batch-size": 8}}


def test_errors_are_savo_errors():
    assert issubclass(SettingsFileError, SavoError) and issubclass(KittiNotConfigured, SavoError)
