"""Sweeps: every combination trained once, resumable, summaries sorted, the plot, user errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from motionpred import cli, sweep
from motionpred.config import Config
from motionpred.errors import MotionpredError


def base_config(data: Path) -> Config:
    cfg = Config()
    cfg.data.path, cfg.data.train_stride = str(data), 6
    cfg.model.name, cfg.model.params = "mlp", {"num_blocks": 1}
    cfg.train.epochs, cfg.train.batch_size, cfg.train.tensorboard = 1, 32, False
    return cfg


GRID = ["model.num_blocks=1,2", "loss.outlier.vel=0,0.05"]


def test_sweep_trains_each_combination_once_and_sorts_the_summary(tiny_prepared, tmp_path):
    axes = [sweep.parse_grid(g) for g in GRID]
    out = tmp_path / "sw"
    first = sweep.run_sweep(base_config(tiny_prepared), axes, out)
    slugs = ["num_blocks-1_loss.outlier.vel-0", "num_blocks-1_loss.outlier.vel-0.05",
             "num_blocks-2_loss.outlier.vel-0", "num_blocks-2_loss.outlier.vel-0.05"]
    assert sorted(first.trained) == sorted(slugs) and first.skipped == []
    # the overrides reached the runs' configs, loss-term keys included
    saved = json.loads((out / slugs[1] / "config.json").read_text())
    assert saved["model"]["params"]["num_blocks"] == 1 and saved["loss"]["outlier"]["vel"] == 0.05
    with open(out / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["slug"] for r in rows] == [r["slug"] for r in first.rows] and len(rows) == 4
    maes = [float(r["val_mae@8"]) for r in rows]
    assert maes == sorted(maes) and [r["rank"] for r in rows] == ["1", "2", "3", "4"]
    assert {"model.num_blocks", "loss.outlier.vel", "test_mae@8", "epochs"} <= set(rows[0])
    md = (out / "summary.md").read_text()
    assert "| rank" in md and "zero-velocity baseline @8" in md
    with Image.open(out / "sweep.png") as im:
        assert len(im.convert("RGB").getcolors(maxcolors=1 << 20)) > 40
    # a second call trains nothing and gives the same summary
    again = sweep.run_sweep(base_config(tiny_prepared), axes, out, plot=False)
    assert again.trained == [] and sorted(again.skipped) == sorted(slugs)
    assert [r["slug"] for r in again.rows] == [r["slug"] for r in first.rows]
    # a combination killed after its checkpoint resumes from last.pt; the others are skipped
    (out / slugs[2] / "result.json").unlink()
    (out / slugs[2] / "train.json").unlink()
    resumed = sweep.run_sweep(base_config(tiny_prepared), axes, out, plot=False)
    assert resumed.trained == [slugs[2]] and len(resumed.rows) == 4
    assert len((out / slugs[2] / "metrics.jsonl").read_text().splitlines()) == 1  # no epoch trained twice
    # the grid may grow; the base config may not change
    grown = sweep.run_sweep(base_config(tiny_prepared), [sweep.parse_grid("model.num_blocks=3"),
                                                         sweep.parse_grid("loss.outlier.vel=0")], out, plot=False)
    assert grown.trained == ["num_blocks-3_loss.outlier.vel-0"] and len(grown.rows) == 5
    assert "num_blocks-3" in (out / "summary.csv").read_text()  # the summary covers every finished one
    changed = base_config(tiny_prepared)
    changed.train.epochs = 2
    with pytest.raises(MotionpredError, match=r"another base configuration .*train.epochs"):
        sweep.run_sweep(changed, axes, out)
    with pytest.raises(MotionpredError, match="holds a sweep over"):
        sweep.run_sweep(base_config(tiny_prepared), axes[:1], out)


def test_bad_grids_fail_before_training(tiny_prepared, tmp_path):
    out = tmp_path / "bad"
    base = base_config(tiny_prepared)
    with pytest.raises(MotionpredError, match="unknown config key"):
        sweep.run_sweep(base, [sweep.parse_grid("train.epoks=1,2")], out)
    with pytest.raises(MotionpredError, match="combination num_blocks-0: .*num_blocks must be >= 1"):
        sweep.run_sweep(base, [sweep.parse_grid("model.num_blocks=1,0")], out)
    with pytest.raises(MotionpredError, match="hiden-8: .*no such hyper-parameter"):
        sweep.run_sweep(base, [sweep.parse_grid("model.hiden=8")], out)
    with pytest.raises(MotionpredError, match="unknown key 'weight'"):
        sweep.run_sweep(base, [sweep.parse_grid("loss.outlier.weight=1")], out)
    assert not out.exists()
    for spec in ("model.hidden", "model.hidden=", "model.hidden=1,,2", "=1,2", "model.hidden=1,1"):
        with pytest.raises(MotionpredError, match="--grid"):
            sweep.parse_grid(spec)


def test_cli_sweep_and_plot(tiny_prepared, tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["sweep", "--data", str(tiny_prepared), "--model", "mlp", "--grid", "model.num_blocks=1,2",
            "--grid", "optim.lr=0.003", "--epochs", "1", "--batch-size", "32", "--set", "data.train_stride=8",
            "--set", "model.input_frames=10", "--set", "train.tensorboard=false", "--out", str(out), "-q"]
    assert cli.main(args) == 0
    text = capsys.readouterr().out
    assert "trained 2, already finished 0" in text and "val_mae@8" in text
    assert cli.main(args) == 0
    assert "trained 0, already finished 2" in capsys.readouterr().out
    assert cli.main(["plot", "sweep", str(out), "--metric", "test_mae", "--out", str(tmp_path / "s.svg")]) == 0
    assert (tmp_path / "s.svg").read_text().count("<path") > 20
    assert cli.main(["plot", "sweep", str(tmp_path), "--out", str(tmp_path / "n.png")]) == 2
    err = capsys.readouterr().err
    assert "no summary.json" in err and "Traceback" not in err
    assert cli.main(args[:-3] + ["--grid", "model.num_blocks=3", "--out", str(tmp_path / "x")]) == 2
    assert "given twice" in capsys.readouterr().err


def test_an_interrupted_sweep_ends_with_the_numbers_of_an_uninterrupted_one(tiny_prepared, tmp_path, monkeypatch):
    from motionpred import train as train_module

    def cfg() -> Config:
        c = base_config(tiny_prepared)
        c.train.epochs, c.train.threads, c.train.patience = 2, 1, 1000
        return c

    axes = [sweep.parse_grid("model.num_blocks=1,2")]
    whole = sweep.run_sweep(cfg(), axes, tmp_path / "whole", plot=False)
    saves = []
    original = train_module.save_checkpoint

    def save(state, path):  # killed after the first epoch of the second combination
        original(state, path)
        saves.append(Path(path).name)
        if saves.count("last.pt") == 3:
            raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(train_module, "save_checkpoint", save)
        with pytest.raises(KeyboardInterrupt):
            sweep.run_sweep(cfg(), axes, tmp_path / "cut", plot=False)
    assert (tmp_path / "cut" / "num_blocks-1" / "result.json").exists()
    assert not (tmp_path / "cut" / "num_blocks-2" / "result.json").exists()
    resumed = sweep.run_sweep(cfg(), axes, tmp_path / "cut", plot=False)
    assert resumed.trained == ["num_blocks-2"] and resumed.skipped == ["num_blocks-1"]

    def scores(rows):
        return {r["slug"]: (r["val_mae"], r["test_mae"], r["epochs"], r["parameters"]) for r in rows}

    assert scores(resumed.rows) == scores(whole.rows)
    record = json.loads((tmp_path / "cut" / "num_blocks-2" / "result.json").read_text())
    assert record["resumed"] and record["git"].keys() == {"commit", "dirty"}


def test_the_sweep_ranks_on_the_validation_score_that_chose_the_checkpoints(tiny_prepared):
    """The summary's validation MAE is train()'s selection score (the mean over the validation
    actions that have test windows), its test MAE evaluate's over all windows."""
    from motionpred.dataset import PreparedData, WindowDataset
    from motionpred.evaluate import evaluate, scored_actions, zero_velocity_predictor

    data = PreparedData(tiny_prepared)
    zero = zero_velocity_predictor(data)
    scores = sweep._scores(zero, data, 64)
    actions = scored_actions(WindowDataset(data, "validation"), data)
    val, test = evaluate(zero, data, split="validation"), evaluate(zero, data, split="test")
    assert len(actions) == 2
    for h, v in scores["val_mae"].items():
        assert v == pytest.approx(np.mean([val["per_action"][a]["mae"][h] for a in actions]), rel=1e-9)
        assert scores["test_mae"][h] == pytest.approx(test["mae"][h], rel=1e-9)
