"""Your own video, end to end with no code: savo prep --layout video, savo train, savo predict --video,
savo eval --poses; and `savo predict --video` against `savo predict --dir` on the same frames.

The video is a savo synth drive written with OpenCV's VideoWriter (lossless FFV1, so that its frames decode
to the PNGs' bytes and --video can be held against --dir exactly; MPEG-4 for the phone-like chain).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("torch")
pytestmark = pytest.mark.usefixtures("one_torch_thread")

FRAMES = 12




def _video(path: Path, pngs: list, fourcc: str, fps: float = 10.0) -> Path:
    frames = [cv2.imread(str(p)) for p in pngs]
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    for frame in frames:
        writer.write(frame)
    writer.release()
    return path


@pytest.fixture(scope="module")
def chain(savo, tmp_path_factory):
    """The phone-video chain in a folder: a drive as drive.mp4 with calib.txt, prepped, trained two steps."""
    from savo.synth import synthesize

    base = tmp_path_factory.mktemp("own_video")
    synthesize(base / "synth", "odometry", frames=FRAMES, size=(128, 40), seed=4, progress=False)
    seq = base / "synth" / "sequences" / "00"
    pngs = sorted((seq / "image_2").glob("*.png"))
    video = _video(base / "drive.mp4", pngs, "mp4v")
    code, out, err = savo("prep", "--data-root", video, "--layout", "video", "--intrinsics", seq / "calib.txt",
                          "--out", base / "cache", "--size", "64x32", "--window", "3", "--min-flow", "0",
                          "--workers", "1")
    assert code == 0, err
    code, out, err = savo("train", "--data", base / "cache", "--ablation", "flow-lstm", "--out", base / "run",
                          "--steps", "2", "--batch-size", "1", "--seq-len", "3", "--width-mult", "0.25",
                          "--device", "cpu", "--threads", "1", "--tensorboard", "off")
    assert code == 0, err
    checkpoint = next((base / "run" / "checkpoints").glob("*.pt"))
    return {"base": base, "video": video, "pngs": pngs, "seq": seq, "checkpoint": checkpoint}


def test_phone_video_chain_prep_train_predict_eval(savo, chain, tmp_path):
    base = chain["base"]
    code, out, err = savo("predict", "--checkpoint", chain["checkpoint"], "--video", chain["video"],
                          "--preview-video", "--out", tmp_path / "pred", "--device", "cpu")
    assert code == 0, err
    assert "drive.mp4 (10 fps): 12 of its 12 frames read." in out and "the preview video to" in out
    depth = sorted((tmp_path / "pred" / "depth").glob("*.png"))
    assert [p.stem for p in depth] == [f"{i:06d}" for i in range(FRAMES)]
    assert cv2.imread(str(depth[0]), cv2.IMREAD_UNCHANGED).shape == (40, 128)
    assert not (tmp_path / "pred" / "preview").exists()
    cap = cv2.VideoCapture(str(tmp_path / "pred" / "preview.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == FRAMES and cap.get(cv2.CAP_PROP_FPS) == 10.0
    ok, first = cap.read()
    cap.release()
    assert ok and first.shape == (40, 256, 3)
    frame0 = cv2.imread(str(chain["pngs"][0]))
    assert np.abs(first[:, :128].astype(float) - frame0).mean() < 6  # left: the frame (MPEG-4 twice)
    assert np.abs(first[:, 128:].astype(float) - frame0).mean() > 20  # right: the depth colours
    code, out, err = savo("eval", "--data-root", base / "synth", "--seq", "00", "--poses", tmp_path / "pred" / "poses.txt",
                          "--out", tmp_path / "scores", "--segment-lengths", "1,2")
    assert code == 0, err
    assert (tmp_path / "scores" / "00.json").is_file()


def test_predict_video_equals_predict_dir_on_the_same_frames(chain, tmp_path):
    """A lossless video of the drive's PNGs: --video gives what --dir gives, also at a stride."""
    from savo.commands.predict import predict

    lossless = _video(tmp_path / "drive.avi", chain["pngs"], "FFV1")
    kw = dict(device="cpu", progress=False)
    for stride in (1, 2):
        folder = tmp_path / f"frames{stride}"
        folder.mkdir()
        for p in chain["pngs"][::stride]:
            (folder / p.name).symlink_to(p)
        a = predict(chain["checkpoint"], video=lossless, out=tmp_path / f"v{stride}", fps_stride=stride, **kw)
        b = predict(chain["checkpoint"], folder=folder, out=tmp_path / f"d{stride}", **kw)
        assert a.images == b.images == len(chain["pngs"][::stride])
        np.testing.assert_allclose(np.loadtxt(a.poses), np.loadtxt(b.poses), rtol=1e-6, atol=1e-7)
        for k, p in enumerate(chain["pngs"][::stride]):
            np.testing.assert_array_equal(np.load(tmp_path / f"v{stride}" / "depth" / f"{k * stride:06d}.npy"),
                                          np.load(tmp_path / f"d{stride}" / "depth" / f"{p.stem}.npy"))


def test_predict_dir_preview_video(savo, chain, tmp_path):
    folder = chain["seq"] / "image_2"
    code, out, err = savo("predict", "--checkpoint", chain["checkpoint"], "--dir", folder, "--preview-video",
                          "--fps-stride", "3", "--out", tmp_path / "p", "--device", "cpu")
    assert code == 0, err
    cap = cv2.VideoCapture(str(tmp_path / "p" / "preview.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 4
    assert sorted(p.stem for p in (tmp_path / "p" / "preview").glob("*.png")) == ["000000", "000003", "000006",
                                                                                  "000009"]


@pytest.mark.parametrize("args, message", [
    (["--video", "VIDEO", "--dir", "DIR"], "savo predict takes one input: images, --dir FOLDER or --video FILE."),
    (["IMAGE", "--preview-video"], "--fps-stride, --target-fps and --preview-video apply to consecutive frames"),
    (["--dir", "DIR", "--target-fps", "10"], "a folder of frames has no frame rate; give --fps-stride N instead"),
    (["--video", "BROKEN"], "broken.mp4: cannot be opened as a video by OpenCV"),
])
def test_predict_bad_input_is_one_sentence_and_writes_nothing(savo, chain, tmp_path, args, message):
    broken = tmp_path / "broken.mp4"
    broken.write_text("no video")
    where = {"VIDEO": chain["video"], "DIR": chain["seq"] / "image_2", "IMAGE": chain["pngs"][0], "BROKEN": broken}
    code, out, err = savo("predict", "--checkpoint", chain["checkpoint"], *[where.get(a, a) for a in args],
                          "--out", tmp_path / "p", "--device", "cpu")
    assert code == 2 and message in err and err.count("\n") == 1, err
    assert not (tmp_path / "p").exists()
