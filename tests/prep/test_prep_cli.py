"""`savo prep` through the command line: list, run, verify, and one-line errors with exit 2."""

import pytest

from savo.cli import main


def test_cli_prep_verify_and_list(odometry_snippet, tmp_path, capsys):
    main(["prep", "--list-flows"])
    assert "farneback" in capsys.readouterr().out
    out = tmp_path / "o"
    main(["prep", "--data-root", str(odometry_snippet), "--layout", "odometry", "--out", str(out),
          "--split", "test", "--seqs", "s1", "--size", "64x20", "--workers", "1"])
    text = capsys.readouterr().out
    assert "21 seen, 21 kept" in text and "frames/s" in text
    main(["prep", "--verify", str(out)])
    assert "1 shards, 21 frames" in capsys.readouterr().out


@pytest.mark.parametrize("args, words", [
    (["--layout", "odometry", "--out", "x"], "--data-root"),
    (["--data-root", "{tmp}", "--layout", "odometry", "--out", "{tmp}/o", "--flow", "nope"], "coarse2fine"),
    (["--verify", "{tmp}"], "manifest.json"),
])
def test_cli_errors_are_one_line_exit_2(args, words, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["prep", *(a.replace("{tmp}", str(tmp_path)) for a in args)])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("savo: error:") and words in err and "\n" not in err
