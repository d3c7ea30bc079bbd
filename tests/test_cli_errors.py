"""Bad arguments and config values: one line on stderr naming the option or key, what was expected
and what was found, exit status 2, no traceback, and nothing written at the output path."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motionpred import cli
from motionpred.config import Config, load_config
from motionpred.dataset import PrepareConfig, PreparedData
from motionpred.errors import MotionpredError
from synthetic import write_expmap, write_layout


def fails(capsys, argv: list[str], *needles: str) -> str:
    """Run the CLI in-process: exit 2 and one stderr line holding every needle; returns the line."""
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def run_module(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "motionpred", *args], capture_output=True, text=True,
                          env=dict(os.environ), timeout=120)


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()}


# ----------------------------------------------------------------------------------------------
# train: every value is checked once the configuration is built, before the run folder exists

TRAIN_CASES = [
    (["--lr", "nan"], "--lr: expected a finite number > 0, got nan"),
    (["--lr", "inf"], "--lr: expected a finite number > 0, got inf"),
    (["--lr", "-1"], "--lr: expected a finite number > 0, got -1.0"),
    (["--lr", "0"], "--lr: expected a finite number > 0, got 0.0"),
    (["--batch-size", "0"], "--batch-size: expected an integer >= 1, got 0"),
    (["--batch-size", "-4"], "--batch-size: expected an integer >= 1, got -4"),
    (["--epochs", "0"], "--epochs: expected an integer >= 1, got 0"),
    (["--epochs", "-1"], "--epochs: expected an integer >= 1, got -1"),
    (["--max-minutes", "-1"], "--max-minutes: expected a finite number > 0, got -1.0"),
    (["--max-minutes", "nan"], "--max-minutes: expected a finite number > 0, got nan"),
    (["--max-minutes", "0"], "--max-minutes: expected a finite number > 0, got 0.0"),
    (["--seed", "-1"], "--seed: expected an integer in [0, "),
    (["--device", "bogus"], "--device: expected auto, cpu, cuda, cuda:N or mps, got 'bogus'"),
    (["--device", "cuda:x"], "--device: expected auto, cpu, cuda, cuda:N or mps, got 'cuda:x'"),
    (["--device", "meta"], "--device: expected auto, cpu, cuda, cuda:N or mps, got 'meta'"),
    (["--model", "nosuch"], "--model: expected one of gcn, mlp, rnn, seq2seq, st_attention, "),
    (["--loss", "bogus"], "--loss: unknown base loss 'bogus'"),
    (["--loss", "mse+outlier:vel=-1"], "--loss outlier.vel: expected a finite number >= 0, got -1.0"),
    (["--loss", "mse+deviation:acc=nan"], "--loss deviation.acc: expected a finite number >= 0, got nan"),
    (["--loss", "mse+outlier:vel=0.1,lo=50,hi=10"], "--loss outlier.hi: expected a percentile >= lo (50), got 10.0"),
    (["--set", "data.train_stride=0"], "config data.train_stride: expected an integer >= 1, got 0"),
    (["--set", "data.train_fraction=0"], "config data.train_fraction: expected a number in (0, 1], got 0.0"),
    (["--set", "data.train_fraction=1.5"], "config data.train_fraction: expected a number in (0, 1], got 1.5"),
    (["--set", "data.representation=euler"], "config data.representation: expected one of aa, rotmat, quat, 6d, xyz, "
                                             "got 'euler'"),
    (["--set", "train.eval_batch_size=0"], "config train.eval_batch_size: expected an integer >= 1, got 0"),
    (["--set", "train.patience=0"], "config train.patience: expected an integer >= 1, got 0"),
    (["--set", "train.threads=-1"], "config train.threads: expected an integer >= 0, got -1"),
    (["--set", "train.teacher_forcing_until=2"], "config train.teacher_forcing_until: expected a number in "
                                                 "[0, 1], got 2.0"),
    (["--set", "train.epochs=[1]"], "config train.epochs: expected an integer, got [1]"),
    (["--set", "train.epochs=2.5"], "config train.epochs: expected an integer, got 2.5"),
    (["--set", "train.batch_size={}"], "config train.batch_size: expected an integer, got {}"),
    (["--set", "optim.lr=true"], "config optim.lr: expected a number, got true"),
    (["--set", "train.epochs=many"], "config train.epochs: bad value 'many', expected an integer"),
    (["--set", "train.bf16=maybe"], "config train.bf16: bad value 'maybe', expected true or false"),
    (["--set", "train.bf16=2"], "config train.bf16: expected true or false, got 2"),
    (["--set", "train.device=7"], "config train.device: expected a string, got 7"),
    (["--set", "optim.name=lbfgs"], "config optim.name: expected one of adam, adamw, sgd, noam, got 'lbfgs'"),
    (["--set", "optim.weight_decay=-1"], "config optim.weight_decay: expected a finite number >= 0, got -1.0"),
    (["--set", "optim.weight_decay=NaN"], "config optim.weight_decay: expected a finite number >= 0, got nan"),
    (["--set", "optim.momentum=1"], "config optim.momentum: expected a number in [0, 1), got 1.0"),
    (["--set", "optim.ema=1"], "config optim.ema: expected a number in [0, 1), got 1.0"),
    (["--set", "optim.swa=1.5"], "config optim.swa: expected a number in [0, 1], got 1.5"),
    (["--set", "data.speed_max=1"], "config data.speed_max: expected a finite number > 1, got 1"),
    (["--set", "data.balance=2"], "config data.balance: expected a number in [0, 1], got 2"),
    (["--set", "loss.ramp=0"], "config loss.ramp: expected a finite number > 0, got 0"),
    (["--set", "optim.swa=0.1", "--set", "optim.ema=0.99"],
     "config optim.swa: expected 0 with optim.ema (one average of the weights at a time), got 0.1"),
    (["--set", "optim.warmup=0"], "config optim.warmup: expected an integer >= 1, got 0"),
    (["--set", "optim.grad_clip=-1"], "config optim.grad_clip: expected a finite number >= 0, got -1.0"),
    (["--set", "optim.grad_clip=Infinity"], "config optim.grad_clip: expected a finite number >= 0, got inf"),
    (["--set", "loss.base=l3"], "config loss.base: expected one of mse, l1, smooth_l1, geodesic, mpjpe, got 'l3'"),
    (["--set", "loss.outlier.vel=-0.1"], "config loss.outlier.vel: expected a finite number >= 0, got -0.1"),
    (["--set", "loss.outlier.vel=[1]"], "config loss.outlier.vel: expected a number, got [1]"),
    (["--set", "loss.outlier.hi=150"], "config loss.outlier.hi: expected a number in [0, 100], got 150.0"),
    (["--set", "loss.deviation.k=-1"], "config loss.deviation.k: expected a finite number >= 0, got -1.0"),
    (["--set", "loss.outlier.jump=abc"], "config loss.outlier.jump: bad value 'abc', expected true or false"),
    (["--set", "loss.outlier=1"], "config loss.outlier: expected a table"),
    (["--set", "model.hidden=abc"], "config model.params.hidden: expected an integer, got 'abc'"),
    (["--set", "model.dropout=[0.1]"], "config model.params.dropout: expected a number, got [0.1]"),
    (["--set", "model.residual=1"], "config model.params.residual: expected true or false, got 1"),
    (["--set", "model.no_such_field=1"], "config model.params.no_such_field: model 'st_attention' has no such"),
    (["--set", "model.heads=3"], "config model.params: model 'st_attention': heads (3) must divide hidden"),
    (["--set", "model.params=5"], "config model.params: expected a table"),
    (["--set", "data=5"], "config data: expected a table, got 5"),
    (["--set", "noequals"], "--set expects key=value, got 'noequals'"),
    # a --set after a flag names the key it set
    (["--lr", "0.1", "--set", "optim.lr=-2"], "config optim.lr: expected a finite number > 0, got -2.0"),
]


@pytest.mark.parametrize("args,message", TRAIN_CASES, ids=[" ".join(a) for a, _ in TRAIN_CASES])
def test_train_bad_value_is_one_line_and_no_run(tiny_prepared, tmp_path, capsys, args, message):
    run = tmp_path / "run"
    fails(capsys, ["train", "--data", str(tiny_prepared), "--out", str(run), "-q", *args], message)
    assert not run.exists()


def test_train_bad_value_in_config_file_names_the_key(tiny_prepared, tmp_path, capsys):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"train": {"batch_size": 0}}))
    fails(capsys, ["train", "--data", str(tiny_prepared), "--out", str(tmp_path / "run"), "--config", str(path)],
          "config train.batch_size: expected an integer >= 1, got 0")
    path.write_text(json.dumps({"model": {"name": "rnn", "params": {"hidden": "wide"}}}))
    fails(capsys, ["train", "--data", str(tiny_prepared), "--out", str(tmp_path / "run"), "--config", str(path)],
          "config model.params.hidden: expected an integer, got 'wide'")
    # the flag wins over the file, and is named as the flag
    path.write_text(json.dumps({"optim": {"lr": 0.01}}))
    fails(capsys, ["train", "--data", str(tiny_prepared), "--out", str(tmp_path / "run"), "--config", str(path),
                   "--lr", "nan"], "--lr: expected a finite number > 0, got nan")
    assert not (tmp_path / "run").exists()


def test_train_bad_values_at_process_level(tiny_prepared, tmp_path):
    for args in (["--lr", "nan"], ["--set", "model.hidden=abc"]):
        proc = run_module("train", "--data", str(tiny_prepared), "--out", str(tmp_path / "run"), *args)
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert args[-1].split("=")[0].removeprefix("model.") in proc.stderr
        assert not (tmp_path / "run").exists()


def test_config_is_validated_where_it_is_built():
    assert Config().validate() == Config()
    assert Config.from_dict(Config().to_dict()) == Config()
    cfg = load_config(None, ["optim.lr=0.01", "train.device=cuda:1", "model.attention_dropout=null",
                             "train.max_minutes=none", "loss.outlier.vel=0.1"])
    assert cfg.optim.lr == 0.01 and cfg.model.params == {"attention_dropout": None}
    with pytest.raises(MotionpredError, match=r"config train.epochs: expected an integer >= 1, got 0"):
        Config.from_dict({"train": {"epochs": 0}})
    bad = Config()
    bad.optim.lr = float("nan")  # set from Python: validate() is what train() can call
    with pytest.raises(MotionpredError, match="config optim.lr: expected a finite number > 0, got nan"):
        bad.validate()
    with pytest.raises(MotionpredError, match="--lr: expected"):
        bad.validate({"optim.lr": "--lr"})


@pytest.fixture(scope="module")
def finished_run(tiny_prepared, tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("resume") / "run"
    assert cli.main(["train", "--data", str(tiny_prepared), "--model", "zero_velocity", "--epochs", "1",
                     "--out", str(run), "-q"]) == 0
    return run


@pytest.mark.parametrize("args,message", [
    (["--lr", "0.1"], "--resume: a resumed run keeps its configuration; only --epochs and --max-minutes may be "
                      "given with it, got --lr"),
    (["--set", "train.epochs=3", "--model", "mlp"], "got --model, --set"),
    (["--out", "elsewhere"], "got --out"),
    (["--seed", "0"], "got --seed"),
    (["--epochs", "0"], "--epochs: expected an integer >= 1, got 0"),
    (["--max-minutes", "nan"], "--max-minutes: expected a finite number > 0, got nan"),
])
def test_resume_takes_only_the_budget(finished_run, capsys, args, message):
    before = snapshot(finished_run)
    fails(capsys, ["train", "--resume", str(finished_run), "-q", *args], message)
    assert snapshot(finished_run) == before


def test_resume_with_a_longer_budget_still_trains(tiny_prepared, tmp_path, capsys):
    run = tmp_path / "run"
    base = ["train", "--data", str(tiny_prepared), "--model", "zero_velocity", "--out", str(run), "-q"]
    assert cli.main(base + ["--epochs", "1"]) == 0
    assert cli.main(["train", "--resume", str(run), "--epochs", "2", "--max-minutes", "5", "-q"]) == 0
    assert "epochs: 2" in capsys.readouterr().out
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 2


# ----------------------------------------------------------------------------------------------
# evaluate

EVALUATE_CASES = [
    (["--horizons", "abc"], "--horizons: expected frames in 1..8, comma-separated, got 'abc'"),
    (["--horizons", "0"], "--horizons: expected distinct frames in 1..8 (the prediction length), got 0"),
    (["--horizons", "999"], "--horizons: expected distinct frames in 1..8 (the prediction length), got 999"),
    (["--horizons", "2,,4"], "--horizons: expected frames in 1..8, comma-separated, got '2,,4'"),
    (["--horizons", "4,4"], "--horizons: expected distinct frames in 1..8 (the prediction length), got 4, 4"),
    (["--joints", "999"], "--joints: expected distinct joint indices in 0..37 or joint names, got 999"),
    (["--joints", "-1"], "--joints: expected distinct joint indices in 0..37 or joint names, got -1"),
    (["--joints", "nosuchjoint"], "--joints: unknown joint 'nosuchjoint'; this skeleton has: "),
    (["--device", "bogus"], "--device: expected auto, cpu, cuda, cuda:N or mps, got 'bogus'"),
]


@pytest.mark.parametrize("args,message", EVALUATE_CASES, ids=[" ".join(a) for a, _ in EVALUATE_CASES])
def test_evaluate_bad_argument(tiny_prepared, tmp_path, capsys, args, message):
    out = tmp_path / "report.json"
    fails(capsys, ["evaluate", "--model", "zero_velocity", "--data", str(tiny_prepared), "--json", str(out), "-q",
                   *args], message)
    assert not out.exists()


def test_evaluate_checks_horizons_and_joints_from_python(tiny_prepared):
    from motionpred.evaluate import evaluate, zero_velocity_predictor

    data = PreparedData(tiny_prepared)
    predictor = zero_velocity_predictor(data)
    with pytest.raises(MotionpredError, match="horizons: expected distinct frames in 1..8"):
        evaluate(predictor, data, horizons=[9])
    with pytest.raises(MotionpredError, match="joints: expected distinct joint indices in 0..37"):
        evaluate(predictor, data, joints=[38])
    report = evaluate(predictor, data, horizons=[2, 8], joints=[0, 5], per_action=False)
    assert list(report["mae"]) == ["2", "8"] and report["joints"] == [0, 5]


def test_evaluate_bad_horizon_at_process_level(tiny_prepared):
    proc = run_module("evaluate", "--model", "zero_velocity", "--data", str(tiny_prepared), "--horizons", "999")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "motionpred evaluate: error: --horizons: expected distinct frames in 1..8 (the prediction length), got 999"]


# ----------------------------------------------------------------------------------------------
# prepare: PrepareConfig.validate(), before any file is read

@pytest.fixture(scope="module")
def layout(tmp_path_factory) -> Path:
    return write_layout(tmp_path_factory.mktemp("layout") / "src", frames=200)


PREPARE_CASES = [
    (["--split", "lists"], "--split lists: expected --split-lists DIR"),
    (["--split", "hash", "--split-lists", "lists"], "--split-lists: expected with --split lists (or auto), "
                                                    "got --split hash"),
    (["--eval-stride", "-1"], "--eval-stride: expected an integer >= 1, got -1"),
    (["--eval-stride", "0"], "--eval-stride: expected an integer >= 1, got 0"),
    (["--eval-window", "0"], "--eval-window: expected an integer >= --src-len + --tgt-len = 144, got 0"),
    (["--eval-window", "-5"], "--eval-window: expected an integer >= --src-len + --tgt-len = 144, got -5"),
    (["--eval-window", "100"], "--eval-window: expected an integer >= --src-len + --tgt-len = 144, got 100"),
    (["--eval-windowing", "fairmotion", "--src-len", "170"], "--eval-windowing fairmotion: its 180-frame windows "
                                                              "are shorter than --src-len + --tgt-len = 194"),
    (["--fps", "nan"], "--fps: expected a finite number > 0, got nan"),
    (["--fps", "0"], "--fps: expected a finite number > 0, got 0.0"),
    (["--fps", "-1"], "--fps: expected a finite number > 0, got -1.0"),
    (["--fps", "inf"], "--fps: expected a finite number > 0, got inf"),
    (["--src-len", "1"], "--src-len: expected an integer >= 2, got 1"),
    (["--src-len", "-3"], "--src-len: expected an integer >= 2, got -3"),
    (["--tgt-len", "0"], "--tgt-len: expected an integer >= 1, got 0"),
    (["--max-jump", "nan"], "--max-jump: expected a finite number > 0, got nan"),
    (["--max-jump", "0"], "--max-jump: expected a finite number > 0, got 0.0"),
    (["--max-jump", "-1"], "--max-jump: expected a finite number > 0, got -1.0"),
    (["--val-fraction", "-0.1"], "--val-fraction: expected a number in [0, 1), got -0.1"),
    (["--val-fraction", "1"], "--val-fraction: expected a number in [0, 1), got 1.0"),
    (["--test-fraction", "nan"], "--test-fraction: expected a number in [0, 1), got nan"),
    (["--val-fraction", "0.6", "--test-fraction", "0.5"], "--val-fraction, --test-fraction: expected a sum < 1 "
                                                          "(some files must train), got 0.6 + 0.5"),
    (["--format", "fbx"], "--format: expected one of expmap, bvh, "),
]


@pytest.mark.parametrize("args,message", PREPARE_CASES, ids=[" ".join(a) for a, _ in PREPARE_CASES])
def test_prepare_bad_argument(layout, tmp_path, capsys, args, message):
    out = tmp_path / "prepared"
    fails(capsys, ["prepare", str(layout), "--out", str(out), "-q", *args], message)
    assert not out.exists()


def test_prepare_config_validate_from_python():
    assert PrepareConfig().validate() == PrepareConfig()
    with pytest.raises(MotionpredError, match="--fps: expected a finite number > 0, got nan"):
        PrepareConfig(fps=float("nan")).validate()
    with pytest.raises(MotionpredError, match="--src-len: expected an integer >= 2, got 2.5"):
        PrepareConfig(src_len=2.5).validate()


def test_prepare_bad_fps_at_process_level(layout, tmp_path):
    proc = run_module("prepare", str(layout), "--out", str(tmp_path / "prepared"), "--fps", "nan")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "motionpred prepare: error: --fps: expected a finite number > 0, got nan"]
    assert not (tmp_path / "prepared").exists()


# ----------------------------------------------------------------------------------------------
# convert

@pytest.mark.parametrize("fps,shown", [("nan", "nan"), ("0", "0.0"), ("-1", "-1.0"), ("inf", "inf")])
def test_convert_bad_fps(tmp_path, capsys, fps, shown):
    clip = tmp_path / "clip.txt"
    write_expmap(clip, 20, seed=1)
    out = tmp_path / "clip.npz"
    fails(capsys, ["convert", str(clip), "--out", str(out), "--fps", fps],
          f"--fps: expected a finite number > 0, got {shown}")
    assert not out.exists()


# ----------------------------------------------------------------------------------------------
# info: a broken prepared folder names the file or key

def _copy_meta(tiny_prepared: Path, folder: Path) -> dict:
    """A new folder, and the tiny prepared folder's meta.json to change and write into it."""
    folder.mkdir()
    return json.loads((tiny_prepared / "meta.json").read_text())


def test_info_meta_without_arrays(tiny_prepared, tmp_path, capsys):
    folder = tmp_path / "broken"
    folder.mkdir()
    shutil.copy(tiny_prepared / "meta.json", folder / "meta.json")
    fails(capsys, ["info", str(folder)], f"{folder / 'rotations.npy'}: missing")


def test_info_meta_with_a_wrong_array(tiny_prepared, tmp_path, capsys):
    folder = tmp_path / "broken"
    folder.mkdir()
    shutil.copy(tiny_prepared / "meta.json", folder / "meta.json")
    np.save(folder / "rotations.npy", np.zeros((10, 5), dtype=np.float32))
    fails(capsys, ["info", str(folder)], f"{folder / 'rotations.npy'}: shape (10, 5), expected (")
    (folder / "rotations.npy").write_bytes(b"not an array")
    fails(capsys, ["info", str(folder)], f"{folder / 'rotations.npy'}: not a readable .npy array")


def test_info_meta_missing_keys(tiny_prepared, tmp_path, capsys):
    folder = tmp_path / "broken"
    meta = _copy_meta(tiny_prepared, folder)
    del meta["clips"], meta["kinematics"]
    (folder / "meta.json").write_text(json.dumps(meta))
    fails(capsys, ["info", str(folder)], f"{folder / 'meta.json'}: missing key(s) clips, kinematics")
    meta = _copy_meta(tiny_prepared, tmp_path / "broken2")
    meta["skeleton"] = {"names": ["a"]}
    (tmp_path / "broken2" / "meta.json").write_text(json.dumps(meta))
    fails(capsys, ["info", str(tmp_path / "broken2")], "meta.json", "skeleton")


@pytest.mark.parametrize("content", ["[1, 2]", '"text"', "3"])
def test_info_meta_not_an_object(tmp_path, capsys, content):
    (tmp_path / "meta.json").write_text(content)
    fails(capsys, ["info", str(tmp_path)], f"{tmp_path / 'meta.json'}: expected a JSON object, got ")


def test_info_meta_without_arrays_at_process_level(tiny_prepared, tmp_path):
    shutil.copy(tiny_prepared / "meta.json", tmp_path / "meta.json")
    proc = run_module("info", str(tmp_path))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "rotations.npy: missing" in proc.stderr


# ----------------------------------------------------------------------------------------------
# render

RENDER_CASES = [
    (["--window", "-1"], "--window: expected window indices >= 0, comma-separated, got '-1'"),
    (["--window", "abc"], "--window: expected window indices >= 0, comma-separated, got 'abc'"),
    (["--size", "0"], "--size: expected a finite number > 0, got 0.0"),
    (["--size", "-2"], "--size: expected a finite number > 0, got -2.0"),
    (["--size", "nan"], "--size: expected a finite number > 0, got nan"),
    (["--observed", "-3"], "--observed: expected an integer >= 1, got -3"),
    (["--observed", "0"], "--observed: expected an integer >= 1, got 0"),
    (["--columns", "0"], "--columns: expected an integer >= 1, got 0"),
    (["--start", "-1"], "--start: expected an integer >= 0, got -1"),
    (["--device", "bogus"], "--device: expected auto, cpu, cuda, cuda:N or mps, got 'bogus'"),
]


@pytest.mark.parametrize("args,message", RENDER_CASES, ids=[" ".join(a) for a, _ in RENDER_CASES])
def test_render_bad_argument(tiny_prepared, tmp_path, capsys, args, message):
    out = tmp_path / "anim.gif"
    fails(capsys, ["render", "--model", "zero_velocity", "--data", str(tiny_prepared), "--out", str(out), *args],
          message)
    assert not out.exists()


# ----------------------------------------------------------------------------------------------
# plot joint

PLOT_JOINT_CASES = [
    (["--k", "nan"], "--k: expected a finite number >= 0, got nan"),
    (["--k", "-1"], "--k: expected a finite number >= 0, got -1.0"),
    (["--lo", "nan"], "--lo: expected a percentile in [0, 100], got nan"),
    (["--hi", "150"], "--hi: expected a percentile in [0, 100], got 150.0"),
    (["--lo", "50", "--hi", "10"], "--hi: expected a percentile > --lo (50), got 10.0"),
    (["--frames", "x"], "frames must be A:B (integers), got 'x'"),
]


@pytest.mark.parametrize("args,message", PLOT_JOINT_CASES, ids=[" ".join(a) for a, _ in PLOT_JOINT_CASES])
def test_plot_joint_bad_argument(tiny_prepared, tmp_path, capsys, args, message):
    out = tmp_path / "joint.png"
    fails(capsys, ["plot", "joint", "--data", str(tiny_prepared), "--joint", "lhumerus", "--axis", "x",
                   "--out", str(out), *args], message)
    assert not out.exists()
