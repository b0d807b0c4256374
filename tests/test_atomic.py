"""savo.atomic: whole files under final names, ordinary permissions, nothing left on failure."""

from __future__ import annotations

import os
import stat

import pytest

from savo.atomic import atomic_path, atomic_write_text


def test_written_files_get_ordinary_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        path = atomic_write_text(tmp_path / "sub" / "a.txt", "hello")
    finally:
        os.umask(old)
    assert path.read_text() == "hello"
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # 0666 less the umask, not mkstemp's private 0600


def test_a_failed_write_leaves_nothing_and_keeps_the_old_file(tmp_path):
    path = atomic_write_text(tmp_path / "b.txt", "old")
    with pytest.raises(RuntimeError):
        with atomic_path(path) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["b.txt"]
