"""Export: every registered model with weights, as ONNX (run by ONNX Runtime) and TorchScript (run
by torch.jit.load), returns what the PyTorch Predictor returns on real CMU test windows, at batch 1
and 64; the metadata travels in the file; the command line writes safely."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from motionpred import cli, models, representations
from motionpred.dataset import PrepareConfig, PreparedData, WindowDataset, prepare
from motionpred.deploy import export
from motionpred.predict import Predictor

SMALL = {"rnn": {"hidden": 16}, "seq2seq": {"hidden": 16}, "transformer_encoder": {"hidden": 16, "heads": 2},
         "st_attention": {"hidden": 16, "heads": 2, "ff_hidden": 32}, "mlp": {"num_blocks": 3},
         "gcn": {"hidden": 16, "num_blocks": 1}}
# the rotation representations on models whose output is an offset from the last observed frame, so
# that (as for a trained model) their outputs are near valid rotations: far from one, the decode's
# normalisation (Gram-Schmidt, a quaternion's norm) amplifies any two implementations' rounding
CASES = [(name, "aa") for name in sorted(SMALL)] + [("mlp", "6d"), ("transformer_encoder", "quat"),
                                                    ("gcn", "rotmat")]
TOLERANCE = 1e-5  # float32: the exported graph against the Predictor


def test_every_model_with_weights_is_covered():
    assert set(SMALL) == set(models.names()) - {"zero_velocity"}


@pytest.fixture(scope="module")
def real(cmu_expmap_dir, tmp_path_factory) -> tuple[PreparedData, np.ndarray]:
    """A folder of the real CMU walking files (30 observed -> 10 predicted at 60 fps) and 64 of its
    test windows' observed frames (64, 30, 38, 3)."""
    src = tmp_path_factory.mktemp("export_src")
    for split in ("train", "test"):
        (src / split / "walking").mkdir(parents=True)
        for path in sorted((cmu_expmap_dir / split / "walking").glob("walking_[12].txt")):
            (src / split / "walking" / path.name).write_bytes(path.read_bytes())
    out = tmp_path_factory.mktemp("export") / "prepared"
    data = PreparedData(prepare([src], out, PrepareConfig(src_len=30, tgt_len=10, eval_stride=2), progress=False).out)
    windows = WindowDataset(data, "test")
    assert len(windows) >= 64
    observed, _ = windows.batch(np.arange(64))
    return data, observed.reshape(64, 30, data.num_joints, 3).numpy()


def predictor_for(data: PreparedData, name: str, rep: str) -> Predictor:
    torch.manual_seed(0)
    jd = representations.joint_dim(rep)
    model = models.build(name, data.num_joints, jd, data.src_len, data.tgt_len, **SMALL[name]).eval()
    with torch.no_grad():
        # zero-initialised output layers would hide the model; small weights there keep the
        # predictions near the observed motion, as a trained model's are (6D and rotation-matrix
        # outputs far from a rotation make the decode's Gram-Schmidt amplify rounding differences)
        for p in model.parameters():
            if not p.any():
                p.normal_(0.0, 0.005)
    frames = torch.from_numpy(np.asarray(data.rotations[:5000], dtype=np.float64))
    normalizer = representations.Normalizer.fit(representations.encode(frames, rep))
    return Predictor(model=model, representation=rep, normalizer=normalizer, num_joints=data.num_joints,
                     src_len=data.src_len, tgt_len=data.tgt_len, fps=data.fps, skeleton=data.skeleton, name=name)


def meta_of(predictor: Predictor) -> dict:
    return export.metadata(predictor, "cmu60", list(predictor.skeleton.names))


@pytest.mark.parametrize("name, rep", CASES)
def test_torchscript_equals_the_predictor(real, tmp_path, name, rep):
    data, observed = real
    predictor = predictor_for(data, name, rep)
    path = export.export(predictor, tmp_path / "model.pt", "torchscript", meta_of(predictor))
    loaded = torch.jit.load(str(path))
    for batch in (1, 64):
        src = torch.from_numpy(observed[:batch])
        want = predictor.predict(src)
        got = loaded(src)
        assert got.shape == (batch, data.tgt_len, data.num_joints, 3)
        torch.testing.assert_close(got, want, atol=TOLERANCE, rtol=TOLERANCE)
    assert export.read_metadata(path) == meta_of(predictor)


@pytest.mark.parametrize("name, rep", CASES)
def test_onnx_in_onnxruntime_equals_the_predictor(real, tmp_path, name, rep):
    pytest.importorskip("onnx", reason="ONNX export needs the optional extra motionpred[export]")
    ort = pytest.importorskip("onnxruntime", reason="ONNX Runtime is the optional extra motionpred[export]")
    data, observed = real
    predictor = predictor_for(data, name, rep)
    path = export.export(predictor, tmp_path / "model.onnx", "onnx", meta_of(predictor))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for batch in (1, 64):
        src = observed[:batch]
        want = predictor.predict(torch.from_numpy(src)).numpy()
        got, = session.run(None, {export.INPUT_NAME: src})
        assert got.shape == (batch, data.tgt_len, data.num_joints, 3)
        np.testing.assert_allclose(got, want, atol=TOLERANCE, rtol=TOLERANCE)
    assert export.read_metadata(path) == meta_of(predictor)


def test_export_command(tiny_prepared, tmp_path, capsys):
    run = tmp_path / "run"
    assert cli.main(["train", "--data", str(tiny_prepared), "--model", "mlp", "--epochs", "1", "--batch-size", "64",
                     "--set", "model.num_blocks=2", "--set", "train.tensorboard=false", "--out", str(run), "-q"]) == 0
    out = tmp_path / "mlp.pt"
    assert cli.main(["export", str(run), "--format", "torchscript", "--out", str(out)]) == 0
    meta = export.read_metadata(out)
    assert meta["model"] == "mlp" and meta["src_len"] == 20 and meta["tgt_len"] == 8 and meta["fps"] == 60.0
    assert len(meta["joint_names"]) == PreparedData(tiny_prepared).num_joints
    capsys.readouterr()
    # an existing file is replaced only with --overwrite; a model without weights has nothing to export
    assert cli.main(["export", str(run), "--format", "torchscript", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert cli.main(["export", str(run), "--format", "torchscript", "--out", str(out), "--overwrite"]) == 0
    assert cli.main(["export", str(run), "--format", "tflite", "--out", str(tmp_path / "x")]) == 2
    assert "--format" in capsys.readouterr().err
