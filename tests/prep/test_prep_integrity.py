"""Nothing corrupted is reused or read: a byte flipped in a finished shard is rebuilt by the next prep (the log says
why), and the training loader refuses the damaged frames in one sentence, never serving wrong pixels."""

import hashlib
import json
import warnings

import h5py
import numpy as np
import pytest
import torch

from savo.errors import SavoWarning, ShardError
from savo.prep import PrepConfig, prep, verify
from savo.train.data import ShardWindows, collate_windows, served

from prep_helpers import make_odometry_tree, positions

SEQ = 4


@pytest.fixture
def prepped(tmp_path):
    root = make_odometry_tree(tmp_path / "odo", {"00": positions([3] * 11)})
    config = PrepConfig(data_root=root, layout="odometry", out=tmp_path / "out", split="test", size=(64, 20),
                        workers=1)
    prep(config, progress=False)
    return config


def _only_shard(out):
    entries = json.loads((out / "manifest.json").read_text())["shards"]
    assert len(entries) == 1
    return out / entries[0]["path"], entries[0]


def _flip_byte_of_frame(path, frame: int) -> None:
    """Flip one byte inside the stored rgb chunk of ``frame`` (found through HDF5's chunk index)."""
    with h5py.File(path, "r") as fh:
        info = fh["rgb"].id.get_chunk_info(frame)
    data = bytearray(path.read_bytes())
    data[info.byte_offset + info.size // 2] ^= 0x5A
    path.write_bytes(bytes(data))


def _windows(out):
    with warnings.catch_warnings():
        warnings.simplefilter("error", SavoWarning)  # savo's shards carry checksums: no warning
        return ShardWindows(out, "test", SEQ)


def test_a_flipped_byte_is_refused_by_the_loader_and_rebuilt_by_the_next_prep(prepped, tmp_path):
    path, entry = _only_shard(prepped.out)
    good = _windows(prepped.out)
    before = [good[i] for i in range(len(good))]
    good.close()
    with h5py.File(path, "r") as fh:
        assert all(fh[k].fletcher32 for k in fh)  # every dataset checksummed

    _flip_byte_of_frame(path, 5)
    assert path.stat().st_size == entry["bytes"]  # the size check alone would have reused it
    damaged = _windows(prepped.out)
    for i in range(len(damaged)):
        if i <= 5 < i + SEQ:  # windows holding frame 5: one sentence naming the shard and the way out
            with pytest.raises(ShardError) as info:
                damaged[i]
            message = str(info.value)
            assert message.startswith(f"{path}: cannot be read at frames {i}-{i + SEQ - 1}")
            assert f"savo prep --verify {prepped.out}" in message and "\n" not in message
        else:  # the others are served exactly as before
            for key in ("rgb", "flow", "K"):
                assert torch.equal(damaged[i][key], before[i][key])
    damaged.close()
    with pytest.raises(ShardError, match="checksum"):
        verify(prepped.out)

    summary = prep(prepped, progress=False)
    assert summary.shards_reused == 0
    rel = path.relative_to(prepped.out).as_posix()
    assert f"rebuilt {rel}: its sha256 differs from the one manifest.json records" in str(summary)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == entry["sha256"]  # the same bytes as the first prep
    assert verify(prepped.out).frames == 12
    again = prep(prepped, progress=False)  # whole again: reused, nothing rebuilt
    assert again.shards_reused == 1 and "rebuilt" not in str(again)


def test_a_shard_of_another_size_or_gone_is_rebuilt_and_said_so(prepped):
    path, entry = _only_shard(prepped.out)
    rel = path.relative_to(prepped.out).as_posix()
    with open(path, "ab") as fh:
        fh.write(b"\0")
    summary = prep(prepped, progress=False)
    assert f"rebuilt {rel}: {entry['bytes'] + 1} bytes, manifest.json records {entry['bytes']}" in str(summary)
    path.unlink()
    assert f"rebuilt {rel}: missing" in str(prep(prepped, progress=False))
    assert hashlib.sha256(path.read_bytes()).hexdigest() == entry["sha256"]


def test_a_damaged_frame_read_by_a_loader_worker_is_the_same_one_sentence(prepped):
    path, _ = _only_shard(prepped.out)
    _flip_byte_of_frame(path, 0)
    loader = torch.utils.data.DataLoader(_windows(prepped.out), batch_size=1, num_workers=1,
                                         collate_fn=collate_windows)
    with pytest.raises(ShardError) as info:
        for _ in served(loader):
            pass
    message = str(info.value)
    assert message.startswith(f"{path}: cannot be read at frames 0-{SEQ - 1}") and "\n" not in message
    assert "DataLoader" not in message and "Traceback" not in message


def test_shards_written_without_checksums_load_and_say_what_they_lack(prepped, tmp_path):
    path, _ = _only_shard(prepped.out)
    with_sums = _windows(prepped.out)
    expected = with_sums[3]
    with_sums.close()
    plain = tmp_path / "plain.h5"  # the same shard as savo wrote it before it added the checksums
    with h5py.File(path, "r") as src, h5py.File(plain, "w") as dst:
        for key in src:
            dst.create_dataset(key, data=src[key][()], chunks=src[key].chunks, maxshape=src[key].maxshape)
        dst.attrs.update(dict(src.attrs))
    plain.replace(path)
    with pytest.warns(SavoWarning, match=r"1 of the 1 test shards .* carry no per-frame checksums") as record:
        windows = ShardWindows(prepped.out, "test", SEQ)
    assert f"savo prep --verify {prepped.out}" in str(record[0].message)
    for key in ("rgb", "flow", "K"):
        assert torch.equal(windows[3][key], expected[key])
    assert np.isfinite(windows[3]["flow"].numpy()).all()
