"""The streaming predictor: frame by frame it predicts what the Predictor predicts on the same
window (PyTorch, TorchScript and ONNX Runtime backends), resamples as `prepare` does, follows its
start rule, maps another skeleton, refuses bad frames without changing its state; and
`motionpred stream` replays a file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from motionpred import cli, formats, rotations
from motionpred.deploy import export
from motionpred.deploy.stream import StreamingPredictor, joint_map_by_name
from motionpred.errors import MotionpredError
from motionpred.predict import Predictor

SRC, TGT = 20, 8  # tiny_prepared's lengths


@pytest.fixture(scope="module")
def run(tiny_prepared, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("stream") / "run"
    assert cli.main(["train", "--data", str(tiny_prepared), "--model", "mlp", "--epochs", "1", "--batch-size", "64",
                     "--set", "model.num_blocks=2", "--set", "train.tensorboard=false", "--out", str(out), "-q"]) == 0
    return out


@pytest.fixture(scope="module")
def clip(tiny_prepared) -> Path:
    """A 120 fps exp-map file of the model's skeleton (one of the files tiny_prepared was made from)."""
    return Path(tiny_prepared).parent / "src" / "test" / "walking" / "walking_1.txt"


def frames_60(clip: Path) -> np.ndarray:
    return formats.load(clip).resample(60.0).rotations.astype(np.float32)  # (F, J, 3)


def test_frame_by_frame_equals_the_predictor_on_the_window(run, clip):
    import motionpred.stream

    assert motionpred.stream.StreamingPredictor is StreamingPredictor  # the documented name
    frames = frames_60(clip)
    stream = StreamingPredictor(run)
    predictor = Predictor.from_checkpoint(run / "best.pt")
    for f in range(SRC + 5):
        assert stream.push(frames[f]) == 1
    window = torch.from_numpy(frames[5:SRC + 5][None])
    np.testing.assert_array_equal(stream.observed(), frames[5:SRC + 5])
    np.testing.assert_allclose(stream.predict(), predictor.predict(window)[0].numpy(), atol=1e-6)


@pytest.mark.parametrize("fmt, suffix", [("torchscript", ".pt"), ("onnx", ".onnx")])
def test_exported_backends_stream_what_the_checkpoint_streams(run, clip, tmp_path, fmt, suffix):
    if fmt == "onnx":
        pytest.importorskip("onnxruntime", reason="ONNX Runtime is the optional extra motionpred[export]")
    path = tmp_path / f"model{suffix}"
    assert cli.main(["export", str(run), "--format", fmt, "--out", str(path)]) == 0
    frames = frames_60(clip)
    exported, checkpoint = StreamingPredictor(path), StreamingPredictor(run)
    assert exported.backend.kind == ("onnxruntime" if fmt == "onnx" else "torchscript")
    for f in range(SRC + 3):
        exported.push(frames[f])
        checkpoint.push(frames[f])
    np.testing.assert_allclose(exported.predict(), checkpoint.predict(), atol=1e-5)


def test_the_start_holds_the_first_frame(run, clip):
    frames = frames_60(clip)
    stream = StreamingPredictor(run)
    with pytest.raises(MotionpredError, match="no frame has been pushed"):
        stream.predict()
    for f in range(3):
        stream.push(frames[f])
    assert stream.filled == 3
    expected = np.concatenate([np.repeat(frames[:1], SRC - 3, axis=0), frames[:3]])
    np.testing.assert_array_equal(stream.observed(), expected)
    assert stream.predict().shape == (TGT, len(frames[0]), 3)


def test_a_faster_source_is_decimated_as_prepare_does(run, clip):
    motion = formats.load(clip)  # 120 fps
    stream = StreamingPredictor(run, source_fps=motion.fps)
    emitted = [stream.push(frame) for frame in motion.rotations[:2 * SRC + 1]]
    assert emitted == [1, 0] * SRC + [1]
    np.testing.assert_array_equal(stream.observed(), motion.resample(60.0).rotations[1:SRC + 1].astype(np.float32))


def test_a_slower_source_is_slerped_as_prepare_does(run, clip):
    slow = formats.load(clip).resample(40.0)  # 40 fps in, the model runs at 60
    stream = StreamingPredictor(run, source_fps=40.0)
    for frame in slow.rotations[:30]:
        stream.push(frame)
    # model frame m lies at source position m * 40 / 60; prepare's resampling slerps the same way
    times = np.arange(30) / 40.0
    wanted = np.arange(stream._emitted) / 60.0
    reference = rotations.slerp_aa_np(times, slow.rotations[:30], wanted)[-SRC:]
    np.testing.assert_allclose(stream.observed(), reference, atol=1e-5)


def test_bad_frames_are_refused_and_change_nothing(run, clip):
    frames = frames_60(clip)
    stream = StreamingPredictor(run)
    for f in range(5):
        stream.push(frames[f])
    before = stream.observed().copy(), stream.filled
    nan = frames[5].copy()
    nan[7, 1] = np.nan
    with pytest.raises(MotionpredError, match=r"joint 7 \(\w+\) axis y is nan"):
        stream.push(nan)
    with pytest.raises(MotionpredError, match=r"expected a frame of shape \(38, 3\), got \(37, 3\)"):
        stream.push(frames[5][:37])
    np.testing.assert_array_equal(stream.observed(), before[0])
    assert stream.filled == before[1]


def test_another_skeleton_is_mapped_by_name(run, clip):
    frames = frames_60(clip)
    model_names = StreamingPredictor(run).joint_names
    # a source that lists the joints backwards and lacks the last one
    source_names = list(reversed(model_names[:-1]))
    joint_map = joint_map_by_name(model_names, source_names)
    assert joint_map[-1] is None and joint_map[0] == model_names[0]
    stream = StreamingPredictor(run, joint_map=joint_map, source_names=source_names)
    plain = StreamingPredictor(run)
    for f in range(SRC):
        stream.push(frames[f][:-1][::-1])
        plain.push(frames[f])
    got, want = stream.observed(), plain.observed()
    np.testing.assert_array_equal(got[:, :-1], want[:, :-1])
    mean = Predictor.from_checkpoint(run / "best.pt").normalizer.mean.numpy().reshape(-1, 3)
    np.testing.assert_allclose(got[:, -1], np.broadcast_to(mean[-1], got[:, -1].shape), atol=1e-6)
    with pytest.raises(MotionpredError, match="maps to 'nosuch'"):
        StreamingPredictor(run, joint_map=["nosuch"] * len(model_names), source_names=source_names)


def test_the_stream_command_writes_every_frames_continuation(run, clip, tmp_path, capsys):
    out = tmp_path / "stream.npz"
    assert cli.main(["stream", str(run), "--input", str(clip), "--out", str(out), "-q"]) == 0
    printed = capsys.readouterr().out
    assert "ms p50" in printed and "torch" in printed
    motion = formats.load(clip)
    with np.load(out) as saved:
        assert saved["predictions"].shape == (motion.num_frames, TGT, motion.num_joints, 3)
        assert float(saved["source_fps"]) == motion.fps and float(saved["fps"]) == 60.0
    # the .bvh: the prediction TGT model frames ahead, lag = TGT * 120 / 60 source frames
    bvh = tmp_path / "ahead.bvh"
    assert cli.main(["stream", str(run), "--input", str(clip), "--out", str(bvh), "-q"]) == 0
    track = formats.load(bvh)
    assert track.num_frames == motion.num_frames and track.fps == motion.fps
    assert cli.main(["stream", str(run), "--input", str(clip), "--out", str(bvh), "-q"]) == 2  # exists
    assert "--overwrite" in capsys.readouterr().err
    assert cli.main(["stream", str(run), "--input", str(clip), "--out", str(tmp_path / "x.npz"), "--horizon", "99",
                     "-q"]) == 2
    assert "--horizon: expected 1..8" in capsys.readouterr().err


def test_the_stream_command_in_real_time(run, tmp_path, clip, capsys):
    short = tmp_path / "short.npz"
    motion = formats.load(clip)
    formats.save(motion[:24], short)  # 0.2 s at 120 fps
    out = tmp_path / "rt.npz"
    assert cli.main(["stream", str(run), "--input", str(short), "--out", str(out), "--realtime", "-q"]) == 0
    assert "came late" in capsys.readouterr().out
    with np.load(out) as saved:
        assert saved["predictions"].shape[0] == 24
