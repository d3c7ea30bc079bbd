"""Figures: training curves, horizon, joint kinematics; PNG and SVG with real content; user errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from motionpred import cli, plots
from motionpred.config import Config
from motionpred.dataset import PreparedData
from motionpred.errors import MotionpredError
from motionpred.evaluate import zero_velocity_predictor
from motionpred.predict import Predictor
from motionpred.train import train

MIN_COLORS = 40  # antialiased lines, text and fills give hundreds; a blank or failed figure a few


@pytest.fixture(scope="module")
def two_runs(tiny_prepared, tmp_path_factory) -> list[Path]:
    """Two tiny runs of three epochs that differ in the optimizer (the paper's Fig. 4)."""
    root = tmp_path_factory.mktemp("runs")
    runs = []
    for optimizer, lr in (("adam", 1e-3), ("sgd", 1e-2)):
        cfg = Config()
        cfg.data.path, cfg.data.train_stride = str(tiny_prepared), 4
        cfg.model.name, cfg.model.params = "mlp", {"num_blocks": 2}
        cfg.optim.name, cfg.optim.lr = optimizer, lr
        cfg.train.epochs, cfg.train.batch_size, cfg.train.tensorboard = 3, 32, False
        runs.append(train(cfg, root / optimizer, progress=False).run)
    return runs


def assert_png(path: Path, min_colors: int = MIN_COLORS) -> None:
    assert path.is_file()
    with Image.open(path) as im:
        assert im.format == "PNG" and im.width > 300 and im.height > 200
        colors = im.convert("RGB").getcolors(maxcolors=1 << 20)
    assert len(colors) >= min_colors


def assert_svg(path: Path, min_paths: int = 20) -> None:
    text = path.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text
    assert text.count("<path") >= min_paths


def test_curves_png_and_svg(two_runs, tmp_path):
    assert_png(plots.plot_curves(two_runs, tmp_path / "c.png"))
    assert_svg(plots.plot_curves(two_runs, tmp_path / "c.svg", labels=["Adam", "SGD"], x="minutes"))
    svg = (tmp_path / "c.svg").read_text()
    assert "Date" not in svg  # no timestamp: the same runs give the same file


def test_curves_errors_name_the_problem(two_runs, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(MotionpredError, match="no metrics.jsonl"):
        plots.plot_curves([tmp_path / "empty"], tmp_path / "c.png")
    with pytest.raises(MotionpredError, match="no such run folder"):
        plots.plot_curves([tmp_path / "missing"], tmp_path / "c.png")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "metrics.jsonl").write_text('{"epoch": 1, "train_loss": 1.0}\n{oops\n')
    with pytest.raises(MotionpredError, match=r"metrics.jsonl:2"):
        plots.plot_curves([bad], tmp_path / "c.png")
    with pytest.raises(MotionpredError, match="figures are"):
        plots.plot_curves(two_runs, tmp_path / "c.jpg")
    assert not (tmp_path / "c.png").exists()


def test_horizon_against_zero_velocity(two_runs, tiny_prepared, tmp_path):
    data = PreparedData(tiny_prepared)
    zv = plots.horizon_mae(zero_velocity_predictor(data), data, "test")
    assert zv.shape == (8,) and np.all(np.diff(zv) > 0)  # cumulative
    run = plots.horizon_mae(Predictor.from_checkpoint(two_runs[0]), data, "test")
    curves = [plots.HorizonCurve("adam", run), plots.HorizonCurve("zero-velocity", zv, baseline=True)]
    assert_png(plots.plot_horizon(curves, data.fps, tmp_path / "h.png", marks=(2, 4, 6, 8)))
    assert_svg(plots.plot_horizon(curves, data.fps, tmp_path / "h.svg"))


def test_joint_marks_what_the_losses_penalise(tiny_prepared, tmp_path):
    data = PreparedData(tiny_prepared)
    series = plots.joint_series(data, 0, data.skeleton.index("lfemur"), 0)
    assert len(series["angle"]) == len(series["velocity"]) == data.clips[0]["frames"]
    assert np.isnan(series["velocity"][0]) and np.isnan(series["acceleration"][0])
    assert np.allclose(series["velocity"][1:], np.diff(series["angle"]))
    assert_png(plots.plot_joint(data, "lfemur", "x", tmp_path / "j.png", frames="10:120", k=1.0, lo=5, hi=95))
    assert_svg(plots.plot_joint(data, "rtibia", "z", tmp_path / "j.svg", clip="test/walking/walking_1", kin="rot"))
    with pytest.raises(MotionpredError, match="unknown joint 'femur'"):
        plots.plot_joint(data, "femur", "x", tmp_path / "x.png")
    with pytest.raises(MotionpredError, match="axis must be one of x, y, z"):
        plots.plot_joint(data, "lfemur", "w", tmp_path / "x.png")
    with pytest.raises(MotionpredError, match="ambiguous"):
        plots.plot_joint(data, "lfemur", "x", tmp_path / "x.png", clip="walking_1")
    with pytest.raises(MotionpredError, match="no clip 'jogging_1'"):
        plots.plot_joint(data, "lfemur", "x", tmp_path / "x.png", clip="jogging_1")
    with pytest.raises(MotionpredError, match="do not select"):
        plots.plot_joint(data, "lfemur", "x", tmp_path / "x.png", frames="500:600")
    assert not (tmp_path / "x.png").exists()


def test_find_clip_by_name_suffix_or_index(tiny_prepared):
    data = PreparedData(tiny_prepared)
    names = [c["name"] for c in data.clips]
    assert plots.find_clip(data, "running_2") == names.index("train/running/running_2")
    assert plots.find_clip(data, "train/walking/walking_1") == names.index("train/walking/walking_1")
    assert plots.find_clip(data, "3") == 3
    assert data.clips[plots.find_clip(data, None)]["split"] == "train"


def test_cli_plots(two_runs, tiny_prepared, tmp_path, capsys):
    runs = [str(r) for r in two_runs]
    assert cli.main(["plot", "curves", *runs, "--labels", "Adam,SGD", "--out", str(tmp_path / "c.png")]) == 0
    assert cli.main(["plot", "horizon", runs[0], "--data", str(tiny_prepared), "--out", str(tmp_path / "h.svg")]) == 0
    out = capsys.readouterr().out
    assert "zero-velocity: @2:" in out
    assert cli.main(["plot", "joint", "--data", str(tiny_prepared), "--joint", "lhumerus", "--axis", "y",
                     "--clip", "test/running/running_1", "--out", str(tmp_path / "j.png")]) == 0
    assert_png(tmp_path / "c.png")
    assert_svg(tmp_path / "h.svg")
    assert_png(tmp_path / "j.png")
    assert cli.main(["plot", "joint", "--data", str(tiny_prepared), "--joint", "nope", "--axis", "x",
                     "--out", str(tmp_path / "n.png")]) == 2
    err = capsys.readouterr().err
    assert "unknown joint 'nope'" in err and "Traceback" not in err
    assert cli.main(["plot", "curves", str(tmp_path), "--out", str(tmp_path / "n.png")]) == 2
    assert "no metrics.jsonl" in capsys.readouterr().err
    assert cli.main(["plot", "curves", *runs, "--labels", "one", "--out", str(tmp_path / "n.png")]) == 2
    assert "1 labels for 2 runs" in capsys.readouterr().err


def test_importing_does_not_load_matplotlib():
    import subprocess
    import sys

    code = ("import sys, motionpred.plots, motionpred.render, motionpred.sweep, motionpred.cli; "
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('matplotlib'))))")
    proc = subprocess.run([sys.executable, "-c", "import json; " + code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == []
