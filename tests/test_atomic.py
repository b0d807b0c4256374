"""savo.util.atomic: whole files under final names, ordinary permissions, nothing left on failure."""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

import pytest

from savo.util.atomic import atomic_path, atomic_write_text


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


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/fd")
def test_a_durable_write_syncs_the_file_before_its_rename_and_the_folder_after(tmp_path, monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        real_fsync(fd)

    def replace(src, dst):
        events.append(("replace", str(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    path = atomic_write_text(tmp_path / "c.json", "{}", durable=True)
    assert path.read_text() == "{}"
    (kind0, tmp), (kind1, final), (kind2, folder) = events
    assert (kind0, kind1, kind2) == ("fsync", "replace", "fsync")
    assert Path(tmp).name.startswith(".c.json.") and final == str(path) and folder == str(tmp_path)
    events.clear()
    atomic_write_text(tmp_path / "plain.txt", "x")  # not durable: renamed only
    assert [kind for kind, _ in events] == ["replace"]


def test_leftovers_of_killed_writers_are_found(tmp_path):
    from savo.util.atomic import leftovers

    (tmp_path / ".last.pt.abc123.tmp").write_bytes(b"half")
    (tmp_path / ".best.pt.x.tmp").write_bytes(b"half")
    (tmp_path / "last.pt").write_bytes(b"whole")
    assert [p.name for p in leftovers(tmp_path / "last.pt")] == [".last.pt.abc123.tmp"]
