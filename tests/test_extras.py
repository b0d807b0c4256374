"""Optional dependencies: a missing one is named in one sentence with the extra of pyproject.toml that brings it."""

from pathlib import Path

import pytest

from savo.cli import main
from savo.util.extras import EXTRAS, MissingExtraError, import_extra

REPO = Path(__file__).resolve().parent.parent


def test_extras_are_those_of_pyproject():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for extra, modules in EXTRAS.items():
        packages = " ".join(declared[extra])
        assert all(m in packages for m in modules), (extra, declared[extra])
        assert all(m in " ".join(declared["test"]) for m in modules), "the tests exercise every extra"


def test_missing_extra_is_one_sentence_naming_it(hide_modules):
    hide_modules("tensorboard", also=("torch.utils.tensorboard",))
    with pytest.raises(MissingExtraError) as info:
        import_extra("torch.utils.tensorboard", "tb", "--tensorboard on")
    assert str(info.value) == ("--tensorboard on needs the tensorboard package, which is not installed; "
                               "install it with pip install -e '.[tb]' in the savo folder.")


def test_an_unrelated_missing_module_is_not_blamed_on_the_extra():
    with pytest.raises(ModuleNotFoundError) as info:
        import_extra("savo_no_such_module", "dask", "--backend dask")
    assert not isinstance(info.value, MissingExtraError)


def test_prep_dask_backend_without_dask_exits_2_before_writing(hide_modules, odometry_snippet, tmp_path, capsys):
    hide_modules("distributed", "dask")
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as info:
        main(["prep", "--data-root", str(odometry_snippet), "--layout", "odometry", "--out", str(out),
              "--split", "test", "--backend", "dask", "--scheduler", "tcp://127.0.0.1:1"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err == ("savo: error: --backend dask needs the distributed package, which is not installed; "
                   "install it with pip install -e '.[dask]' in the savo folder.\n")
    assert not out.exists()
