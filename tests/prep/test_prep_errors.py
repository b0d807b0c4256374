"""Bad input: no KITTI layout, unknown backend, truncated PNG (fail or cut), full disk, changed config."""

import errno
import os

import pytest

from savo.errors import ConfigError, DataError, SavoError, ShardError
from savo.prep import PrepConfig, prep, verify
from savo.prep import shards as shards_mod

from prep_helpers import make_odometry_tree, positions, read_shard


def _cfg(root, out, **kw):
    base = dict(data_root=root, layout="odometry", out=out, size=(128, 40), workers=1, split="test")
    base.update(kw)
    return PrepConfig(**base)


def test_root_without_kitti_layout(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match=r"sequences/NN/image_X"):
        prep(_cfg(tmp_path / "empty", tmp_path / "o"), progress=False)


def test_unknown_flow_backend_lists_known(tmp_path):
    with pytest.raises(ConfigError, match="farneback.*coarse2fine|coarse2fine.*farneback"):
        prep(_cfg(tmp_path, tmp_path / "o", flow="raft"), progress=False)


def test_truncated_png_is_named_or_cuts_the_run(tmp_path):
    root = make_odometry_tree(tmp_path / "odo", {"00": positions([4] * 23)})
    bad = root / "sequences" / "00" / "image_0" / "000012.png"
    bad.write_bytes(bad.read_bytes()[:200])
    with pytest.raises(DataError, match="000012.png"):
        prep(_cfg(root, tmp_path / "a"), progress=False)
    s = prep(_cfg(root, tmp_path / "b", skip_bad_frames=True), progress=False)
    assert s.counts["bad_frame"] == 1 and s.counts["kept"] == 23 and s.shards == 2
    names = sorted(p.name for p in (tmp_path / "b" / "shards" / "test").glob("*.h5"))
    assert names == ["00_image_0_000000.h5", "00_image_0_000013.h5"]
    assert list(read_shard(tmp_path / "b" / "shards" / "test" / names[1])["frame_index"]) == list(range(13, 24))


def test_full_disk_keeps_finished_shards_and_resumes(tmp_path, monkeypatch):
    root = make_odometry_tree(tmp_path / "odo", {"00": positions([4] * 29)})
    out = tmp_path / "o"
    real_append = shards_mod.ShardWriter.append
    calls = {"n": 0}

    def append(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 25:                       # mid-way through the third shard of 10 frames
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_append(self, *args, **kwargs)

    monkeypatch.setattr(shards_mod.ShardWriter, "append", append)
    with pytest.raises(SavoError, match="disk filled up"):
        prep(_cfg(root, out, shard_frames=10), progress=False)
    files = sorted(p.name for p in out.rglob("*") if p.is_file())
    assert files == ["00_image_0_000000.h5", "00_image_0_000010.h5", "manifest.json"]   # no temp files
    monkeypatch.setattr(shards_mod.ShardWriter, "append", real_append)
    s = prep(_cfg(root, out, shard_frames=10), progress=False)
    assert s.shards == 3 and s.shards_reused == 2 and s.counts["kept"] == 30
    assert verify(out).frames == 30


def test_changed_configuration_is_refused_unless_overwrite(tmp_path):
    root = make_odometry_tree(tmp_path / "odo", {"00": positions([4] * 11)})
    out = tmp_path / "o"
    prep(_cfg(root, out), progress=False)
    first = (out / "shards" / "test" / "00_image_0_000000.h5").stat().st_mtime_ns
    again = prep(_cfg(root, out, workers=2), progress=False)      # workers do not change the output
    assert again.shards_reused == 1 and again.frames_processed == 0
    assert (out / "shards" / "test" / "00_image_0_000000.h5").stat().st_mtime_ns == first
    with pytest.raises(ShardError, match="size"):
        prep(_cfg(root, out, size=(64, 20)), progress=False)
    s = prep(_cfg(root, out, size=(64, 20), overwrite=True), progress=False)
    assert s.shards == 1 and read_shard(out / "shards" / "test" / "00_image_0_000000.h5")["rgb"].shape[1:3] == (20, 64)


def test_a_truncated_or_deleted_finished_shard_is_redone_not_reused(tmp_path):
    import hashlib

    root = make_odometry_tree(tmp_path / "odo", {"00": positions([4] * 29)})
    out = tmp_path / "o"
    prep(_cfg(root, out, shard_frames=10), progress=False)
    shards = sorted((out / "shards" / "test").glob("*.h5"))
    assert [p.name for p in shards] == ["00_image_0_000000.h5", "00_image_0_000010.h5", "00_image_0_000020.h5"]
    digests = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in shards}
    kept_mtime = shards[0].stat().st_mtime_ns
    shards[1].write_bytes(shards[1].read_bytes()[:4096])   # a truncated copy under the final name
    shards[2].unlink()                                     # a deleted one
    again = prep(_cfg(root, out, shard_frames=10), progress=False)
    assert again.shards == 3 and again.shards_reused == 1 and again.frames_processed == 20
    assert {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in shards} == digests
    assert shards[0].stat().st_mtime_ns == kept_mtime       # the whole shard was left alone
    assert verify(out).frames == 30
