"""The command line: prepare/info/convert, user errors without tracebacks, python -m."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import motionpred
from motionpred import cli
from synthetic import write_expmap, write_layout


def run_module(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "motionpred", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=120)


def test_python_dash_m_help():
    proc = run_module("--help")
    assert proc.returncode == 0
    for command in ("download", "prepare", "info", "convert", "train", "evaluate", "predict"):
        assert command in proc.stdout


def test_prepare_and_info(tmp_path, capsys):
    src = write_layout(tmp_path / "src", frames=300)
    assert cli.main(["prepare", str(src), "--out", str(tmp_path / "out"), "-q"]) == 0
    out = capsys.readouterr().out
    assert "| split" in out and "walking" in out and "(all)" in out and "jump filter" in out
    assert cli.main(["info", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "fps: 60" in out and "joints: 38" in out and "validation" in out


def test_user_errors_exit_2_without_traceback(tmp_path):
    (tmp_path / "empty").mkdir()
    proc = run_module("prepare", str(tmp_path / "empty"), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert "no motion files found" in proc.stderr and "Traceback" not in proc.stderr
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    proc = run_module("convert", str(bad), "--out", str(tmp_path / "x.npz"))
    assert proc.returncode == 2 and "bad.bvh" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x.npz").exists()
    proc = run_module("info", str(tmp_path))
    assert proc.returncode == 2 and "not a prepared folder" in proc.stderr


def test_convert_expmap_to_npz_and_bvh(tmp_path, capsys):
    clip = tmp_path / "clip.txt"
    values = write_expmap(clip, 50, seed=3)
    npz = tmp_path / "clip.npz"
    assert cli.main(["convert", str(clip), "--out", str(npz)]) == 0
    with np.load(npz, allow_pickle=False) as f:  # readable without motionpred
        assert {"rotations", "fps", "names", "parents", "offsets", "root_translation"} <= set(f.files)
        assert np.allclose(f["rotations"].reshape(50, -1), values[:, 3:])
        assert float(f["fps"]) == 120.0
    bvh = tmp_path / "clip.bvh"
    assert cli.main(["convert", str(npz), "--out", str(bvh), "--fps", "60"]) == 0
    back = motionpred.load(bvh)
    assert back.num_frames == 25 and back.num_joints == 38 and back.fps == pytest.approx(60.0)
    # the BVH holds the same poses: compare joint positions by forward kinematics
    original = motionpred.load(clip).resample(60)
    assert np.allclose(back.positions(), original.positions(), atol=1e-3)
    assert cli.main(["convert", str(clip), "--out", str(tmp_path / "clip.xyz")]) == 2


def test_train_with_refused_hparams_exits_2_without_traceback(tiny_prepared, tmp_path):
    proc = run_module("train", "--data", str(tiny_prepared), "--model", "st_attention",
                      "--set", "model.heads=3", "--epochs", "1", "--out", str(tmp_path / "run"))
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and "heads" in proc.stderr and "st_attention" in proc.stderr
    assert not (tmp_path / "run" / "last.pt").exists()
