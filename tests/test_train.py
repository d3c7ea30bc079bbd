"""Training, checkpoints, resume, evaluation and prediction, end to end on a tiny synthetic folder."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from motionpred import cli, losses
from motionpred.config import Config, apply_override, load_config
from motionpred.errors import MotionpredError
from motionpred.predict import Predictor
from motionpred.train import train

# small and fast: every test here trains for seconds
SMALL = {"mlp": {"num_blocks": 2}, "st_attention": {"hidden": 16, "heads": 2, "ff_hidden": 32},
         "seq2seq": {"hidden": 16}, "rnn": {"hidden": 16}, "transformer_encoder": {"hidden": 16, "heads": 2}}


def config(data: Path, model: str = "mlp", epochs: int = 2, **train_kw) -> Config:
    cfg = Config()
    cfg.data.path = str(data)
    cfg.data.train_stride = 4
    cfg.model.name = model
    cfg.model.params = dict(SMALL.get(model, {}))
    cfg.train.epochs = epochs
    cfg.train.batch_size = 32
    cfg.train.tensorboard = False
    for k, v in train_kw.items():
        setattr(cfg.train, k, v)
    return cfg


def records(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_train_writes_metrics_and_loadable_checkpoints(tiny_prepared, tmp_path):
    cfg = config(tiny_prepared)
    cfg.loss = losses.parse_loss("mse+outlier:vel=0.1,acc=0.1")
    result = train(cfg, tmp_path / "run", progress=False)
    assert result.epochs == 2 and result.stopped == "epochs"
    recs = records(tmp_path / "run")
    assert [r["epoch"] for r in recs] == [1, 2]
    for r in recs:
        assert set(r["val_mae"]) == {"2", "4", "6", "8"}
        assert {"train_loss", "val_loss", "lr", "seconds", "windows_per_s"} <= set(r)
        assert {"mse", "outlier.velocity", "outlier.acceleration"} == set(r["train_parts"])
    for name in ("last.pt", "best.pt"):
        ckpt = torch.load(tmp_path / "run" / name, weights_only=True)  # plain types and tensors only
        assert ckpt["format"] == "motionpred-checkpoint" and ckpt["version"] == 1
        assert ckpt["config"]["model"]["name"] == "mlp"
    # the checkpoint alone rebuilds the model
    predictor = Predictor.from_checkpoint(tmp_path / "run" / "best.pt")
    out = predictor.predict(torch.zeros(3, 20, 38, 3))
    assert out.shape == (3, 8, 38, 3) and torch.isfinite(out).all()


def test_a_model_reading_its_last_frames_trains_on_the_windows_of_that_length(tiny_prepared, tmp_path, caplog):
    """The gcn with input_frames 8 of the 20 observed frames trains on windows of 8 + 8 frames,
    as LTD and PGBIG do (12 more per training clip at stride 1); other models on 20 + 8."""
    import logging

    from motionpred.dataset import PreparedData

    data = PreparedData(tiny_prepared)
    short, full = data.windows("train", 4, observed=8), data.windows("train", 4)
    assert len(short) > len(full)
    cfg = config(tiny_prepared, "gcn", epochs=1)
    cfg.model.params = {"hidden": 8, "num_blocks": 1, "input_frames": 8}
    with caplog.at_level(logging.INFO, logger="motionpred.train"):
        train(cfg, tmp_path / "gcn", progress=False)
        train(config(tiny_prepared, "mlp", epochs=1), tmp_path / "mlp", progress=False)
    counts = [int(m.group(1)) for m in re.finditer(r"(\d+) training windows", caplog.text)]
    assert counts == [len(short), len(full)], caplog.text


@pytest.mark.parametrize("model", ["st_attention", "mlp"])
def test_inference_copy_in_bf16_predicts_close_to_float32(tiny_prepared, tmp_path, model):
    train(config(tiny_prepared, model, epochs=1), tmp_path / model, progress=False)
    predictor = Predictor.from_checkpoint(tmp_path / model / "best.pt")
    fast = predictor.inference_copy(torch.bfloat16)
    assert next(fast.model.parameters()).dtype == torch.bfloat16
    assert next(predictor.model.parameters()).dtype == torch.float32  # the original is untouched
    src = torch.randn(4, 20, 38, 3) * 0.3
    expected, got = predictor.predict(src), fast.predict(src)
    assert got.dtype == torch.float32 and got.shape == expected.shape == (4, 8, 38, 3)
    scale = expected.abs().max()
    assert (got - expected).abs().max() <= 0.02 * scale + 1e-3, (got - expected).abs().max()
    assert not torch.equal(got, expected)  # it did run in bf16


def test_same_seed_same_numbers(tiny_prepared, tmp_path):
    for name in ("a", "b"):
        train(config(tiny_prepared, "st_attention", epochs=1), tmp_path / name, progress=False)
    a, b = records(tmp_path / "a")[0], records(tmp_path / "b")[0]
    assert a["train_loss"] == b["train_loss"] and a["val_mae"] == b["val_mae"]
    c = config(tiny_prepared, "st_attention", epochs=1, seed=1)
    train(c, tmp_path / "c", progress=False)
    assert records(tmp_path / "c")[0]["train_loss"] != a["train_loss"]


def test_resume_continues_where_it_stopped(tiny_prepared, tmp_path):
    train(config(tiny_prepared, "st_attention", epochs=2), tmp_path / "full", progress=False)
    train(config(tiny_prepared, "st_attention", epochs=1), tmp_path / "part", progress=False)
    train(config(tiny_prepared, "st_attention", epochs=2), tmp_path / "part", resume=True, progress=False)
    full, part = records(tmp_path / "full"), records(tmp_path / "part")
    assert [r["epoch"] for r in part] == [1, 2]
    assert part[1]["train_loss"] == full[1]["train_loss"] and part[1]["val_mae"] == full[1]["val_mae"]
    with pytest.raises(MotionpredError, match="--resume"):
        train(config(tiny_prepared), tmp_path / "full", progress=False)


def test_resume_after_a_kill_between_metrics_and_checkpoint_repeats_no_epoch(tiny_prepared, tmp_path):
    run = tmp_path / "run"
    train(config(tiny_prepared, "mlp", epochs=1), run, progress=False)
    # as if killed after writing epoch 2's line but before saving its last.pt
    line = json.dumps({**records(run)[0], "epoch": 2})
    with open(run / "metrics.jsonl", "a", encoding="utf-8") as f:
        f.write(line + "\n")
    train(config(tiny_prepared, "mlp", epochs=2), run, resume=True, progress=False)
    assert [r["epoch"] for r in records(run)] == [1, 2]


@pytest.mark.parametrize("optimizer", ["adam", "adamw", "sgd", "noam"])
def test_optimizers(tiny_prepared, tmp_path, optimizer):
    cfg = config(tiny_prepared, epochs=1)
    cfg.optim.name = optimizer
    cfg.optim.warmup = 5
    assert train(cfg, tmp_path / optimizer, progress=False).epochs == 1
    assert np.isfinite(records(tmp_path / optimizer)[0]["train_loss"])


@pytest.mark.parametrize("rep", ["rotmat", "quat", "6d"])
def test_representations_train_and_evaluate(tiny_prepared, tmp_path, rep):
    cfg = config(tiny_prepared, epochs=1)
    cfg.data.representation = rep
    cfg.loss = losses.parse_loss("geodesic+outlier:vel=0.1")
    train(cfg, tmp_path / rep, progress=False)
    ckpt = torch.load(tmp_path / rep / "last.pt", weights_only=True)
    assert ckpt["model"]["joint_dim"] == {"rotmat": 9, "quat": 4, "6d": 6}[rep]
    assert np.isfinite(records(tmp_path / rep)[0]["val_mae"]["8"])


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(tiny_prepared, tmp_path, monkeypatch):
    run = tmp_path / "run"
    train(config(tiny_prepared, epochs=1), run, progress=False)
    good = (run / "last.pt").read_bytes()
    original = losses.MotionLoss.forward

    def poisoned(self, *args):
        total, parts = original(self, *args)
        return total * float("nan"), parts

    monkeypatch.setattr(losses.MotionLoss, "forward", poisoned)
    result = train(config(tiny_prepared, epochs=3), run, resume=True, progress=False)
    assert result.stopped == "nan" and result.epochs == 1
    assert (run / "last.pt").read_bytes() == good


def test_time_budget_stops_cleanly(tiny_prepared, tmp_path):
    result = train(config(tiny_prepared, epochs=1000, max_minutes=0.05, patience=10_000), tmp_path / "run",
                   progress=False)
    assert result.stopped == "time" and 1 <= result.epochs < 1000
    assert (tmp_path / "run" / "best.pt").exists()


def test_config_overrides_and_errors(tmp_path):
    cfg = load_config(None, ["model.hidden=64", "train.epochs=3", "optim.name=sgd", "loss.outlier.vel=0.05",
                             "train.max_minutes=none", "train.bf16=true"])
    assert cfg.model.params == {"hidden": 64} and cfg.train.epochs == 3 and cfg.optim.name == "sgd"
    assert cfg.loss.outlier.vel == 0.05 and cfg.train.max_minutes is None and cfg.train.bf16 is True
    with pytest.raises(MotionpredError, match="unknown config key 'train.epoch'.*epochs"):
        apply_override(Config(), "train.epoch=3")
    with pytest.raises(MotionpredError, match="bad value"):
        apply_override(Config(), "train.epochs=many")
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"train": {"epochs": 7}, "model": {"name": "rnn", "params": {"hidden": 8}}}))
    cfg = load_config(path)
    assert cfg.train.epochs == 7 and cfg.model.name == "rnn" and cfg.model.params == {"hidden": 8}
    assert Config.from_dict(cfg.to_dict()) == cfg


def test_unknown_model_hparam_fails_cleanly(tiny_prepared, tmp_path, capsys):
    code = cli.main(["train", "--data", str(tiny_prepared), "--model", "mlp", "--out", str(tmp_path / "r"),
                     "--set", "model.no_such_field=1", "--epochs", "1", "-q"])
    assert code == 2
    assert "no_such_field" in capsys.readouterr().err


def test_cli_train_evaluate_predict(tiny_prepared, tmp_path, capsys):
    from synthetic import write_expmap

    run = tmp_path / "run"
    assert cli.main(["train", "--data", str(tiny_prepared), "--model", "mlp", "--out", str(run), "--epochs", "1",
                     "--set", "model.num_blocks=2", "--set", "data.train_stride=4", "-q"]) == 0
    report_path = tmp_path / "report.json"
    assert cli.main(["evaluate", str(run), "--data", str(tiny_prepared), "--baseline", "--json",
                     str(report_path), "-q"]) == 0
    shown = capsys.readouterr().out
    assert "zero_velocity" in shown and "mae@8" in shown and "per action" in shown
    reports = json.loads(report_path.read_text())
    assert [r["model"] for r in reports] == ["run", "zero_velocity"]
    assert set(reports[0]["mae"]) == {"2", "4", "6", "8"} and "walking" in reports[0]["per_action"]

    zv = tmp_path / "zv.json"
    assert cli.main(["evaluate", "--model", "zero_velocity", "--data", str(tiny_prepared), "--json", str(zv),
                     "-q"]) == 0
    assert json.loads(zv.read_text())["mae"] == reports[1]["mae"]

    clip = tmp_path / "clip.txt"
    write_expmap(clip, 100, seed=5)
    for out in (tmp_path / "continued.bvh", tmp_path / "continued.npz"):
        assert cli.main(["predict", str(run), str(clip), "--out", str(out)]) == 0
        import motionpred

        motion = motionpred.load(out)
        assert motion.num_frames == 50 + 8 and motion.num_joints == 38  # 100 frames at 120 -> 50 at 60, + 8
    assert cli.main(["predict", str(run), str(tmp_path / "missing.txt"), "--out", str(tmp_path / "x.npz")]) == 2


def test_tensorboard_events_when_installed(tiny_prepared, tmp_path):
    pytest.importorskip("torch.utils.tensorboard", reason="tensorboard is not installed")
    cfg = config(tiny_prepared, epochs=1)
    cfg.train.tensorboard = True
    train(cfg, tmp_path / "run", progress=False)
    events = list((tmp_path / "run" / "tb").glob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 100


def test_train_prints_zero_velocity_beside_the_best_and_warns_when_not_better(tiny_prepared, tmp_path, capsys,
                                                                             caplog):
    run = tmp_path / "run"
    # one epoch at a learning rate this small cannot beat repeating the last frame
    code = cli.main(["train", "--data", str(tiny_prepared), "--model", "mlp", "--epochs", "1", "--lr", "1e-9",
                     "--set", "data.train_stride=8", "--set", "train.tensorboard=false", "--out", str(run), "-q"])
    out = capsys.readouterr().out
    assert code == 0
    best = next(line for line in out.splitlines() if line.startswith("best validation MAE"))
    zero = next(line for line in out.splitlines() if line.startswith("zero-velocity:"))
    assert best.count("@") == zero.count("@") == 4
    assert "no better than repeating the last observed frame" in caplog.text


def test_augmented_training_is_seeded_and_resumable(tiny_prepared, tmp_path):
    """Time-reversed windows change what is learnt, the same seed reproduces it, and a resumed run
    draws the same augmentation as an uninterrupted one."""
    def augmented(epochs: int) -> Config:
        cfg = config(tiny_prepared, "mlp", epochs=epochs)
        cfg.data.augment = "reverse"
        return cfg

    train(augmented(2), tmp_path / "a", progress=False)
    train(augmented(2), tmp_path / "b", progress=False)
    train(config(tiny_prepared, "mlp", epochs=2), tmp_path / "plain", progress=False)
    train(augmented(1), tmp_path / "part", progress=False)
    train(augmented(2), tmp_path / "part", resume=True, progress=False)
    a, b, plain, part = (records(tmp_path / n) for n in ("a", "b", "plain", "part"))
    assert a[1]["train_loss"] == b[1]["train_loss"] == part[1]["train_loss"]
    assert a[1]["val_mae"] == part[1]["val_mae"]
    assert a[0]["train_loss"] != plain[0]["train_loss"]


def test_dataloader_workers_give_the_same_training(tiny_prepared, tmp_path):
    """Batches gathered by two DataLoader worker processes are the ones the training process
    gathers itself: the same numbers."""
    train(config(tiny_prepared, "mlp", epochs=2), tmp_path / "main", progress=False)
    train(config(tiny_prepared, "mlp", epochs=2, workers=2), tmp_path / "workers", progress=False)
    a, b = records(tmp_path / "main"), records(tmp_path / "workers")
    assert [r["train_loss"] for r in a] == [r["train_loss"] for r in b]
    assert [r["val_mae"] for r in a] == [r["val_mae"] for r in b]


def test_window_datasets_pickle_as_their_folder(tiny_prepared):
    """A spawn-started worker receives the folder and the window index, not the arrays."""
    import pickle

    from motionpred.dataset import WindowDataset

    windows = WindowDataset(tiny_prepared, "train", stride=3)
    blob = pickle.dumps(windows)
    assert len(blob) < 4096 + windows.index.nbytes
    again = pickle.loads(blob)
    positions = np.arange(min(5, len(windows)))
    for x, y in zip(windows.batch(positions), again.batch(positions)):
        assert torch.equal(x, y)


def test_validation_loss_and_errors_come_from_one_pass_and_match_the_saved_model(tiny_prepared, tmp_path):
    """An epoch's val_loss is the loss of the model it saved, averaged over every validation window
    (batches of unequal size weighted by their windows), and its val_mae that model's: the single
    forward pass that gives both changes neither. 6d, so features are not the radians."""
    from motionpred import representations
    from motionpred.dataset import PreparedData, WindowDataset
    from motionpred.evaluate import run_model, validation_mae
    from motionpred.losses import MotionLoss

    cfg = config(tiny_prepared, epochs=1, eval_batch_size=7)
    cfg.data.representation = "6d"
    cfg.loss = losses.parse_loss("mse+outlier:vel=0.1,acc=0.1")
    train(cfg, tmp_path / "run", progress=False)
    rec, = records(tmp_path / "run")
    predictor = Predictor.from_checkpoint(tmp_path / "run" / "last.pt")
    data = PreparedData(tiny_prepared)
    val = WindowDataset(data, "validation")
    assert len(val) % 7, "the test wants a last batch smaller than the others"
    loss_fn = MotionLoss(cfg.loss, data.meta["kinematics"], "6d", data.num_joints, constant=data.constant_channels,
                         scale=predictor.normalizer.std.numpy())
    src, tgt = val.batch(np.arange(len(val)))  # every window in one batch
    src = src.reshape(len(val), src.shape[1], -1, 3)
    tgt = tgt.reshape(len(val), tgt.shape[1], -1, 3)
    feats = predictor.predict_features(src)
    with torch.no_grad():
        loss, _ = loss_fn(feats, representations.encode(tgt, "6d"), representations.encode(src, "6d"))
    assert rec["val_loss"] == pytest.approx(float(loss), rel=1e-5)
    assert rec["val_mae"] == pytest.approx(validation_mae(predictor, val, data, batch_size=7), rel=1e-12)
    with_loss, without = run_model(predictor, val, 7, loss_fn=loss_fn), run_model(predictor, val, 7)
    assert without.loss is None and np.array_equal(with_loss.pred, without.pred)


def test_checkpoints_are_chosen_on_the_mean_over_the_validation_actions_with_test_windows(tmp_path):
    """A validation split spread unevenly over actions, one of them without test files (as cmu60's
    held-out files are 88 % basketball_signal and directing_traffic): the score that chooses
    best.pt, and zero-velocity's beside it, is each scored action's MAE averaged, not the window
    mean; evaluate's per-action numbers agree."""
    from synthetic import write_expmap

    from motionpred.dataset import PrepareConfig, PreparedData, WindowDataset, prepare
    from motionpred.evaluate import evaluate, scored_actions, validation_mae_scored, zero_velocity_predictor

    src = tmp_path / "src"
    for name, frames, seeds in (("walking", 200, (1, 2)), ("running", 200, (3, 4)), ("jumping", 900, (5, 6))):
        for i, seed in enumerate(seeds, start=1):
            write_expmap(src / "train" / name / f"{name}_{i}.txt", frames, seed=seed)
    for name, seed in (("walking", 7), ("running", 8)):
        write_expmap(src / "test" / name / f"{name}_1.txt", 200, seed=seed)
    data = PreparedData(prepare([src], tmp_path / "prepared", PrepareConfig(src_len=20, tgt_len=8, eval_stride=10),
                                progress=False).out)
    val = WindowDataset(data, "validation")
    assert set(val.actions()) == {"walking", "running", "jumping"} and val.actions().count("jumping") > len(val) / 2
    assert scored_actions(val, data) == ["running", "walking"]

    zero = zero_velocity_predictor(data)
    overall, scored = validation_mae_scored(zero, val, data)
    report = evaluate(zero, data, split="validation")
    for h in overall:
        assert overall[h] == pytest.approx(report["mae"][h], rel=1e-9)
        assert scored[h] == pytest.approx(np.mean([report["per_action"][a]["mae"][h] for a in ("running", "walking")]),
                                          rel=1e-9)
        assert scored[h] != pytest.approx(overall[h], rel=1e-3)

    cfg = Config.from_dict({"data": {"path": str(data.root)}, "model": {"name": "mlp"},
                            "train": {"epochs": 3, "batch_size": 16, "tensorboard": False}})
    result = train(cfg, tmp_path / "run", progress=False)
    history = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    last = str(max(int(h) for h in overall))
    best = min(history, key=lambda r: r["val_mae_scored"][last])
    assert result.best_mae == best["val_mae_scored"] and result.score_key == last
    assert result.actions == ["running", "walking"]
    assert result.baseline_mae == pytest.approx(scored)


@pytest.mark.parametrize("native", [False, True])
def test_bf16_autocast_only_where_the_hardware_has_bf16_products(tiny_prepared, tmp_path, monkeypatch, caplog,
                                                                 native):
    """train.bf16 asks for bf16 autocast; on a device without bf16 matrix products (an AVX2 CPU:
    hundreds of times slower than float32, and no bf16 LSTM at all) the run trains in float32,
    warns once naming the option, and records the precision it used in every epoch."""
    import logging

    from motionpred import machine, predict

    monkeypatch.setattr(machine, "native_bf16", lambda device: native)
    used = []
    forward = predict.Predictor.forward_features

    def spy(self, *args, autocast_bf16=False, **kwargs):  # records what training asks for, runs float32
        used.append(autocast_bf16)
        return forward(self, *args, **kwargs)

    monkeypatch.setattr(predict.Predictor, "forward_features", spy)
    with caplog.at_level(logging.INFO, logger="motionpred.train"):
        train(config(tiny_prepared, epochs=1, bf16=True), tmp_path / "run", progress=False)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING and "bf16" in r.getMessage()]
    assert used[0] is native and (True in used) is native  # the first is a training step; False: the baseline's
    assert [r["precision"] for r in records(tmp_path / "run")] == ["bf16 autocast" if native else "float32"]
    if native:
        assert not warnings
    else:
        assert len(warnings) == 1 and warnings[0].startswith("train.bf16: ") and "float32" in warnings[0]


@pytest.mark.parametrize("model", ["mlp", "gcn"])  # the gcn's batch norms: their statistics are averaged too
def test_ema_saves_the_moving_average_of_the_weights_after_each_step(tiny_prepared, tmp_path, model):
    """optim.ema=d: the checkpoint's weights are E_1 = W_1, E_k = d E_(k-1) + (1 - d) W_k over the
    weights W_k after each step (one step an epoch here), the trained W_k beside them; a resumed
    run continues both."""
    def run(name: str, epochs: int, ema: float = 0.0, resume: bool = False) -> dict:
        cfg = config(tiny_prepared, model, epochs=epochs, batch_size=100_000)  # one batch: one step an epoch
        if model == "gcn":
            cfg.model.params = {"hidden": 16, "num_blocks": 1}
        cfg.optim.ema = ema
        train(cfg, tmp_path / name, resume=resume, progress=False)
        return torch.load(tmp_path / name / "last.pt", weights_only=True)

    w1, w2, w3 = (run(f"plain{k}", k)["state_dict"] for k in (1, 2, 3))
    assert any(not torch.equal(w1[k], w2[k]) for k in w1)  # the steps moved the weights
    averaged = run("ema", 3, ema=0.75)
    for k in w1:
        if not w1[k].is_floating_point():
            continue
        expected = 0.75 * (0.75 * w1[k].double() + 0.25 * w2[k].double()) + 0.25 * w3[k].double()
        torch.testing.assert_close(averaged["state_dict"][k].double(), expected, rtol=1e-5, atol=1e-6)
        assert torch.equal(averaged["trained_state_dict"][k], w3[k]), k
    assert averaged["ema_steps"] == 3
    run("part", 1, ema=0.75)
    resumed = run("part", 3, ema=0.75, resume=True)
    for k in averaged["state_dict"]:
        assert torch.equal(resumed["state_dict"][k], averaged["state_dict"][k]), k
        assert torch.equal(resumed["trained_state_dict"][k], averaged["trained_state_dict"][k]), k
    # what evaluate and predict load is the average
    predictor = Predictor.from_checkpoint(tmp_path / "ema" / "last.pt")
    for k, v in predictor.model.state_dict().items():
        assert torch.equal(v.cpu(), averaged["state_dict"][k]), k


def test_swa_saves_the_equal_average_of_the_weights_over_the_runs_last_share(tiny_prepared, tmp_path, monkeypatch):
    """optim.swa=0.5 over four one-step epochs: the weights after steps 3 and 4 (the run's second
    half) are averaged with equal weight; until the average holds a step the trained weights are
    validated and saved; a run killed after epoch 3 and resumed ends with the same average."""
    from motionpred import train as train_module

    def run(name: str, epochs: int, swa: float = 0.0, resume: bool = False) -> dict:
        cfg = config(tiny_prepared, "gcn", epochs=epochs, batch_size=100_000)  # one batch: one step an epoch
        cfg.model.params = {"hidden": 16, "num_blocks": 1}  # batch norms: their statistics are averaged too
        cfg.optim.swa = swa
        train(cfg, tmp_path / name, resume=resume, progress=False)
        return torch.load(tmp_path / name / "last.pt", weights_only=True)

    # a constant lr: the 3-epoch run's weights are the 4-epoch run's after its third step
    w3, w4 = run("plain3", 3)["state_dict"], run("plain4", 4)["state_dict"]
    averaged = run("swa", 4, swa=0.5)
    assert [r["swa_steps"] for r in records(tmp_path / "swa")] == [0, 0, 1, 2]
    for k in w4:
        assert torch.equal(averaged["trained_state_dict"][k], w4[k]), k  # averaging does not change training
        if w4[k].is_floating_point():
            expected = (w3[k].double() + w4[k].double()) / 2
            torch.testing.assert_close(averaged["state_dict"][k].double(), expected, rtol=1e-5, atol=1e-6)
    assert averaged["swa_steps"] == 2
    # before the average starts, the trained weights are validated; after, the average
    plain, swa = records(tmp_path / "plain4"), records(tmp_path / "swa")
    assert [r["val_mae"] for r in swa[:2]] == [r["val_mae"] for r in plain[:2]]
    assert swa[2]["val_mae"] == plain[2]["val_mae"]  # an average of one step is that step's weights
    assert swa[3]["val_mae"] != plain[3]["val_mae"]
    predictor = Predictor.from_checkpoint(tmp_path / "swa" / "last.pt")  # what evaluate loads: the average
    for k, v in predictor.model.state_dict().items():
        assert torch.equal(v.cpu(), averaged["state_dict"][k]), k

    original = train_module._write_metrics

    def killed_after_epoch_3(path, history):
        original(path, history)
        if len(history) == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(train_module, "_write_metrics", killed_after_epoch_3)
    with pytest.raises(KeyboardInterrupt):
        run("part", 4, swa=0.5)
    monkeypatch.setattr(train_module, "_write_metrics", original)
    resumed = run("part", 4, swa=0.5, resume=True)
    for k in averaged["state_dict"]:
        assert torch.equal(resumed["state_dict"][k], averaged["state_dict"][k]), k
    assert resumed["swa_steps"] == 2


def test_balanced_training_is_seeded_and_resumable(tiny_prepared, tmp_path):
    """data.balance changes the windows an epoch draws, the same seed repeats them, and a resumed
    run draws what an uninterrupted one does."""
    def balanced(epochs: int) -> Config:
        cfg = config(tiny_prepared, "mlp", epochs=epochs)
        cfg.data.balance = 1.0
        return cfg

    train(balanced(2), tmp_path / "a", progress=False)
    train(balanced(1), tmp_path / "part", progress=False)
    train(balanced(2), tmp_path / "part", resume=True, progress=False)
    train(config(tiny_prepared, "mlp", epochs=2), tmp_path / "plain", progress=False)
    a, part, plain = (records(tmp_path / n) for n in ("a", "part", "plain"))
    assert a[1]["train_loss"] == part[1]["train_loss"] and a[1]["val_mae"] == part[1]["val_mae"]
    assert a[0]["train_loss"] != plain[0]["train_loss"]
