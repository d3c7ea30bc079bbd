"""The 3D joint-position path: the xyz representation, its losses and kinematic terms, the cosine
schedule, and training and selecting a position model on a protocol folder (synthetic H3.6M)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from motionpred import kinematics, losses, models, representations
from motionpred.augment import Augmenter
from motionpred.config import Config
from motionpred.dataset import PreparedData, WindowDataset, prepare_protocol
from motionpred.errors import MotionpredError
from motionpred.evaluate import validation_mpjpe, zero_velocity_predictor
from motionpred.train import cosine_lr, fit_normalizer, train
from synthetic import write_h36m_layout


@pytest.fixture(scope="module")
def h36m(tmp_path_factory) -> PreparedData:
    root = tmp_path_factory.mktemp("h36m")
    write_h36m_layout(root / "src", rows=400, actions=("walking", "eating"))
    prepare_protocol([root / "src"], root / "prepared", "h36m", progress=False)
    return PreparedData(root / "prepared")


def test_xyz_encodes_and_decodes_positions_unchanged():
    x = torch.randn(2, 5, 22, 3, dtype=torch.float64)
    feats = representations.encode(x, "xyz")
    assert feats.shape == (2, 5, 66)
    assert torch.equal(representations.decode(feats, "xyz", 22), x)
    assert not representations.is_rotation("xyz") and representations.is_rotation("6d")
    with pytest.raises(MotionpredError, match="positions, not rotations"):
        representations.decode_rotmat(feats, "xyz", 22)


def test_mpjpe_and_match_losses_are_zero_at_the_ground_truth_and_agree_with_numpy():
    rng = np.random.default_rng(0)
    pred, tgt, src = (torch.from_numpy(rng.normal(size=s)) for s in ((3, 4, 6), (3, 4, 6), (3, 5, 6)))
    loss = losses.MotionLoss(losses.parse_loss("mpjpe+match:vel=1,acc=0.5"), {}, "xyz", 2)
    total, parts = loss(tgt, tgt, src)
    assert float(total) == 0.0
    total, parts = loss(pred, tgt, src)
    p, t, s = (x.numpy().reshape(x.shape[0], x.shape[1], 2, 3) for x in (pred, tgt, src))
    assert float(parts["mpjpe"]) == pytest.approx(np.linalg.norm(p - t, axis=-1).mean())
    # with jump (the default) the velocity includes the step from the last observed frame
    seq_p, seq_t = np.concatenate([s[:, -1:], p], 1), np.concatenate([s[:, -1:], t], 1)
    vel = np.linalg.norm(np.diff(seq_p, axis=1) - np.diff(seq_t, axis=1), axis=-1).mean()
    assert float(parts["match.velocity"]) == pytest.approx(vel)
    seq_p, seq_t = np.concatenate([s[:, -2:], p], 1), np.concatenate([s[:, -2:], t], 1)
    acc = np.linalg.norm(np.diff(seq_p, 2, axis=1) - np.diff(seq_t, 2, axis=1), axis=-1).mean()
    assert float(parts["match.acceleration"]) == pytest.approx(0.5 * acc)


def test_kinematic_terms_of_a_position_model_use_position_statistics(h36m):
    stats = h36m.meta["position_kinematics"]
    joints = h36m.xyz_joints
    assert np.asarray(stats["xyz"]["velocity"]["std"]).shape == (32, 3)  # every FK joint
    # the terms see the model's joints: statistics of those joints only
    sub = h36m.position_kinematics()
    assert np.array_equal(np.asarray(sub["xyz"]["velocity"]["std"]), np.asarray(stats["xyz"]["velocity"]["std"])[joints])
    loss = losses.MotionLoss(losses.parse_loss("mpjpe+outlier:vel=1,acc=1+deviation:vel=1,k=1.5"), sub, "xyz",
                             len(joints))
    assert all(term.kin == kinematics.POSITION_KINEMATICS for _, _, _, term in loss.terms)
    dset = WindowDataset(h36m, "train", stride=50, source="positions")
    src, tgt = dset.batch(np.arange(len(dset)))
    _, parts = loss(tgt.double(), tgt.double(), src.double())
    # the training data lies inside its own percentile bands almost everywhere
    assert float(parts["outlier.velocity"]) < 1e-2 * float(np.mean(np.square(sub["xyz"]["velocity"]["std"])))
    noisy = tgt.double() + 100.0 * torch.randn_like(tgt.double())
    _, noisy_parts = loss(noisy, tgt.double(), src.double())
    assert float(noisy_parts["outlier.velocity"]) > 5 * float(parts["outlier.velocity"]) + 1e-9
    with pytest.raises(MotionpredError, match="kin=rot is for rotations"):
        losses.MotionLoss(losses.parse_loss("mpjpe+outlier:vel=1,kin=rot"), sub, "xyz", len(joints))


def test_positions_windows_are_the_protocol_joints_of_positions_npy(h36m):
    dset = WindowDataset(h36m, "validation", source="positions")
    src, tgt = dset[0]
    clip, start = dset.index[0]
    first = h36m.clips[clip]["start"] + start
    expected = np.asarray(h36m.positions)[first:first + h36m.src_len, h36m.xyz_joints].reshape(h36m.src_len, -1)
    np.testing.assert_array_equal(src.numpy(), expected)
    assert tgt.shape == (h36m.tgt_len, 3 * len(h36m.xyz_joints))
    norm = fit_normalizer(h36m, "xyz", seed=0)
    assert norm.mean.shape == (3 * len(h36m.xyz_joints),)


def test_cosine_schedule_runs_from_lr_to_min_lr():
    assert cosine_lr(1e-3, 1e-5, 0.0) == pytest.approx(1e-3)
    assert cosine_lr(1e-3, 1e-5, 0.5) == pytest.approx((1e-3 + 1e-5) / 2)
    assert cosine_lr(1e-3, 1e-5, 1.0) == pytest.approx(1e-5)
    assert cosine_lr(1e-3, 1e-5, 7.0) == pytest.approx(1e-5)  # past the end: held at min_lr


def test_a_position_model_trains_selects_on_validation_mpjpe_and_beats_nothing_at_first(h36m, tmp_path):
    cfg = Config.from_dict({
        "data": {"path": str(h36m.root), "representation": "xyz", "train_stride": 5},
        "model": {"name": "mlp", "params": {"num_blocks": 2}},
        "loss": {"base": "mpjpe", "match": {"vel": 1.0}, "outlier": {"vel": 0.1}},
        "optim": {"lr": 1e-3, "schedule": "cosine", "min_lr": 1e-5},
        "train": {"epochs": 3, "batch_size": 64, "tensorboard": False, "seed": 1}})
    result = train(cfg, tmp_path / "run", progress=False)
    # a protocol folder: chosen on the mean over the actions its tables score (test_protocol_data)
    assert result.metric == "MPJPE" and result.score_key == "scored_mean"
    history = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in history] == [1, 2, 3]
    # the recorded lr is the cosine's after each epoch: decreasing to min_lr at the end
    lrs = [r["lr"] for r in history]
    assert lrs == sorted(lrs, reverse=True) and lrs[-1] < 0.1 * lrs[0]
    best = min(history, key=lambda r: r["val_mpjpe"]["scored_mean"])
    assert result.best_mae == best["val_mpjpe"]
    # zero-velocity through the same validation function: the mlp starts as zero-velocity
    val = WindowDataset(h36m, "validation", source="positions")
    zero = validation_mpjpe(zero_velocity_predictor(h36m, "xyz"), val, h36m)
    assert result.baseline_mae == pytest.approx(zero)
    assert math.isfinite(result.best_mae["mean"])


def test_the_observed_frames_loss_fits_the_gcns_reconstruction_of_what_it_reads(h36m, tmp_path):
    """loss.observed (LTD's and PGBIG's loss over the whole N + T trajectory): the gcn returns its
    reconstruction of the N frames it reads, the loss adds the base loss on them with the weight,
    and a model without a reconstruction refuses the option by name."""
    model = models.build("gcn", 4, 3, 12, 5, hidden=8, num_blocks=1, input_frames=6)
    torch.nn.init.normal_(model.layer_out.weight, 0.0, 0.1)  # zero at the start: zero-velocity
    model.eval()
    src = torch.randn(3, 12, 12)
    with torch.no_grad():
        (whole,) = model(src, full=True)
        recon, pred = whole[:, :6], whole[:, 6:]
        assert whole.shape == (3, 11, 12)
        torch.testing.assert_close(pred, model(src), atol=0, rtol=0)
        # the whole trajectory is the IDCT of the coefficients: recon and pred are its two parts
        assert not torch.allclose(recon, src[:, -6:], atol=1e-3)
        untrained = models.build("gcn", 4, 3, 12, 5, hidden=8, num_blocks=1, input_frames=6).eval()
        torch.testing.assert_close(untrained(src, full=True)[0][:, :6], src[:, -6:], atol=1e-5, rtol=0)

    cfg = losses.parse_loss("mpjpe:observed=0.4")
    assert cfg.observed == 0.4 and losses.parse_loss(losses.loss_spec(cfg)) == cfg
    fn = losses.MotionLoss(cfg, {}, "xyz", 4)
    tgt = torch.randn(3, 5, 12)
    total, parts = fn(pred, tgt, src, recon)
    expected = (recon - src[:, -6:]).reshape(3, 6, 4, 3).norm(dim=-1).mean()
    torch.testing.assert_close(parts["observed"], 0.4 * expected)
    torch.testing.assert_close(total, parts["mpjpe"] + parts["observed"])
    with pytest.raises(MotionpredError, match="observed must be >= 0"):
        losses.parse_loss("mpjpe:observed=-1")

    base = {"data": {"path": str(h36m.root), "representation": "xyz", "train_stride": 5},
            "loss": {"base": "mpjpe", "observed": 0.4},
            "train": {"epochs": 1, "batch_size": 64, "tensorboard": False}}
    result = train(Config.from_dict({**base, "model": {"name": "gcn", "params": {"hidden": 16, "num_blocks": 1}}}),
                   tmp_path / "gcn", progress=False)
    record = json.loads((tmp_path / "gcn" / "metrics.jsonl").read_text().splitlines()[0])
    assert record["train_parts"]["observed"] > 0 and math.isfinite(result.best_mae["mean"])
    with pytest.raises(MotionpredError, match="loss.observed: expected 0: model 'mlp' does not reconstruct"):
        Config.from_dict({**base, "model": {"name": "mlp", "params": {"num_blocks": 2}}})


def test_pgbigs_smoothed_target_averages_the_predicted_frames_up_to_each():
    """PGBIG's target for its early stages: each predicted frame t the mean of predicted frames
    N..t, the observed frames unchanged; checked against that definition written as a loop."""
    whole = torch.randn(2, 9, 6, dtype=torch.float64)
    expected = whole.clone()
    for t in range(4, 9):
        expected[:, t] = whole[:, 4:t + 1].mean(dim=1)
    torch.testing.assert_close(losses.smoothed(whole, 4), expected)
    # the first predicted frame is itself, and a still trajectory stays still
    torch.testing.assert_close(losses.smoothed(whole, 4)[:, 4], whole[:, 4])
    still = whole[:, :1].expand(-1, 9, -1)
    torch.testing.assert_close(losses.smoothed(still, 4), still)


def test_the_stages_loss_fits_each_early_stage_to_a_target_smoothed_once_more(h36m, tmp_path):
    """model.params.stages = S (PGBIG's progressive stages): the gcn returns S whole trajectories,
    the last its prediction; the loss fits stage s of the S - 1 early ones to the truth smoothed
    S - s times, with the weight; a config that asks for stages the model lacks, or gives stages
    nothing fits, fails by name."""
    model = models.build("gcn", 4, 3, 12, 5, hidden=8, num_blocks=6, input_frames=6, stages=3, dropout=0.0)
    assert model.stages == 3 and len(model.stage_out) == 2
    for layer in (model.layer_out, *model.stage_out):
        torch.nn.init.normal_(layer.weight, 0.0, 0.1)  # zero at the start: zero-velocity
    model.eval()
    src, tgt = torch.randn(3, 12, 12), torch.randn(3, 5, 12)
    with torch.no_grad():
        outs = model(src, full=True)
        assert [o.shape for o in outs] == [(3, 11, 12)] * 3
        torch.testing.assert_close(outs[-1][:, 6:], model(src), atol=0, rtol=0)
        assert not torch.allclose(outs[0], outs[1], atol=1e-3)  # each stage has its own output
    with pytest.raises(ValueError, match="stages must divide num_blocks = 6"):
        models.build("gcn", 4, 3, 12, 5, num_blocks=6, stages=4)

    cfg = losses.parse_loss("mpjpe:stages=0.5")
    assert cfg.stages == 0.5 and losses.parse_loss(losses.loss_spec(cfg)) == cfg
    fn = losses.MotionLoss(cfg, {}, "xyz", 4)
    total, parts = fn(outs[-1][:, 6:], tgt, src, None, outs[:-1])
    whole = torch.cat([src[:, -6:], tgt], dim=1)
    once = losses.smoothed(whole, 6)
    twice = losses.smoothed(once, 6)
    dist = lambda a, b: (a - b).reshape(3, 11, 4, 3).norm(dim=-1).mean()  # noqa: E731
    torch.testing.assert_close(parts["stages"], 0.5 * (dist(outs[0], twice) + dist(outs[1], once)))
    torch.testing.assert_close(total, parts["mpjpe"] + parts["stages"])
    # in training every parameter gets a gradient, the early stages' output layers by this loss alone
    model.train()
    *early, whole = model(src, full=True)
    fn(whole[:, 6:], tgt, src, None, early)[0].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())

    base = {"data": {"path": str(h36m.root), "representation": "xyz", "train_stride": 5},
            "train": {"epochs": 1, "batch_size": 64, "tensorboard": False}}
    gcn = {"name": "gcn", "params": {"hidden": 16, "num_blocks": 2, "stages": 2}}
    result = train(Config.from_dict({**base, "model": gcn, "loss": {"base": "mpjpe", "stages": 1.0}}),
                   tmp_path / "gcn", progress=False)
    record = json.loads((tmp_path / "gcn" / "metrics.jsonl").read_text().splitlines()[0])
    assert record["train_parts"]["stages"] > 0 and math.isfinite(result.best_mae["mean"])
    with pytest.raises(MotionpredError, match="loss.stages: expected a weight > 0 for the early outputs"):
        Config.from_dict({**base, "model": gcn, "loss": {"base": "mpjpe"}})
    with pytest.raises(MotionpredError, match="loss.stages: expected 0: model 'gcn' predicts in one stage "
                                              r"\(set model.params.stages"):
        Config.from_dict({**base, "model": {"name": "gcn"}, "loss": {"base": "mpjpe", "stages": 1.0}})
    with pytest.raises(MotionpredError, match="loss.stages: expected 0: model 'mlp' predicts in one stage, got 1.0"):
        Config.from_dict({**base, "model": {"name": "mlp"}, "loss": {"base": "mpjpe", "stages": 1.0}})


# --- mirror averaging (test-time augmentation) ---------------------------------------------------

def _naive_mirror(x: torch.Tensor, names: list[str], axis: int) -> torch.Tensor:
    """(..., J, 3) mirrored by spelling the twins out: Left <-> Right, L_ <-> R_."""
    swap = {"Left": "Right", "Right": "Left", "L_": "R_", "R_": "L_"}
    twins = []
    for name in names:
        side = next((s for s in swap if name.startswith(s)), None)
        twins.append(names.index(swap[side] + name[len(side):]) if side else names.index(name))
    out = x[..., twins, :].clone()
    out[..., axis] *= -1
    return out


@pytest.fixture(scope="module")
def xyz_run(h36m, tmp_path_factory):
    run = tmp_path_factory.mktemp("xyz-run") / "run"
    cfg = Config.from_dict({
        "data": {"path": str(h36m.root), "representation": "xyz", "train_stride": 10},
        "model": {"name": "mlp", "params": {"num_blocks": 2}},
        "loss": {"base": "mpjpe"}, "optim": {"lr": 1e-3},
        "train": {"epochs": 1, "batch_size": 128, "tensorboard": False, "seed": 0, "device": "cpu"}})
    train(cfg, run, progress=False)
    return run


def test_mirror_averaging_is_the_mean_of_the_window_and_its_mirror_image_and_mirror_equivariant(h36m, xyz_run):
    from motionpred.predict import Predictor

    plain = Predictor.from_checkpoint(xyz_run / "best.pt")
    averaged = Predictor.from_checkpoint(xyz_run / "best.pt", mirror_average=True)
    names = [h36m.skeleton.names[j] for j in h36m.xyz_joints]
    # the lateral axis of training's mirroring (test_augment checks how it is found)
    axis = averaged.mirror.axis
    trained = Augmenter(["mirror"], positions=True, names=names, mean_positions=plain.normalizer.mean.numpy())
    assert trained.mirror_of.axis == axis
    val = WindowDataset(h36m, "validation", source="positions")
    src, _ = val.batch(np.arange(min(16, len(val))))
    src = src.reshape(src.shape[0], src.shape[1], len(names), 3)  # (B, S, J, 3) mm
    joints = (src.shape[0], h36m.tgt_len, len(names), 3)
    once = plain.predict_features(src).reshape(joints)
    of_mirror = plain.predict_features(_naive_mirror(src, names, axis)).reshape(joints)
    expected = 0.5 * (once + _naive_mirror(of_mirror, names, axis))
    got = averaged.predict_features(src).reshape(joints)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-3)
    assert (got - once).abs().max() > 1e-2  # the trained mlp is not symmetric by itself
    # so the averaged model predicts the mirror image of a mirrored window's prediction
    torch.testing.assert_close(averaged.predict_features(_naive_mirror(src, names, axis)).reshape(joints),
                               _naive_mirror(got, names, axis), rtol=1e-5, atol=1e-3)
    # mirror_averaged shares the model and normaliser, it does not copy them
    shared = plain.mirror_averaged(names)
    assert shared.model is plain.model and shared.normalizer is plain.normalizer and plain.mirror is None
    torch.testing.assert_close(shared.predict_features(src).reshape(joints), got)


def test_mirror_averaging_refuses_a_rotation_model_and_training(h36m, xyz_run):
    from motionpred.predict import Predictor

    rotations = zero_velocity_predictor(h36m, "aa")
    with pytest.raises(MotionpredError, match="position \\(xyz\\) model"):
        rotations.mirror_averaged(h36m.skeleton.names)
    averaged = Predictor.from_checkpoint(xyz_run / "best.pt", mirror_average=True)
    with pytest.raises(MotionpredError, match="joint names"):
        Predictor.from_checkpoint(xyz_run / "best.pt").mirror_averaged(["Hips"])
    src = torch.zeros(2, h36m.src_len, averaged.num_joints, 3)
    with pytest.raises(MotionpredError, match="does not train"):
        averaged.forward_features(src, full=True)


def test_training_can_validate_and_choose_on_mirror_averaged_predictions(h36m, xyz_run, tmp_path):
    from motionpred.predict import Predictor

    plain_cfg = json.loads((xyz_run / "config.json").read_text())
    cfg = Config.from_dict({**plain_cfg, "train": {**plain_cfg["train"], "validate_mirror_averaged": True}})
    run = tmp_path / "averaged"
    result = train(cfg, run, progress=False)
    plain, averaged = (json.loads((r / "metrics.jsonl").read_text().splitlines()[-1]) for r in (xyz_run, run))
    # validation does not change training (same seed, same weights) ...
    for key, value in torch.load(xyz_run / "last.pt", weights_only=True)["state_dict"].items():
        torch.testing.assert_close(torch.load(run / "last.pt", weights_only=True)["state_dict"][key], value)
    # ... only what is validated: the averaged predictions, as evaluate --mirror-average makes them
    val = WindowDataset(h36m, "validation", source="positions")
    expected = validation_mpjpe(Predictor.from_checkpoint(run / "last.pt", mirror_average=True), val, h36m)
    assert averaged["val_mpjpe"] == pytest.approx(expected, rel=1e-5)
    assert averaged["val_mpjpe"]["mean"] != pytest.approx(plain["val_mpjpe"]["mean"], rel=1e-4)
    assert result.best_mae == averaged["val_mpjpe"]
    with pytest.raises(MotionpredError, match="train.validate_mirror_averaged: expected false with "
                                              "data.representation=aa"):
        Config.from_dict({"data": {"representation": "aa"}, "train": {"validate_mirror_averaged": True}})


def test_evaluate_protocol_mirror_average_scores_the_averaged_predictions(h36m, xyz_run, tmp_path, capsys):
    from motionpred import cli

    reports = {}
    for flags in ([], ["--mirror-average"]):
        out = tmp_path / f"report{len(flags)}.json"
        assert cli.main(["evaluate", str(xyz_run), "--data", str(h36m.root), "--protocol", "h36m", "--json",
                         str(out), "--device", "cpu", "-q", *flags]) == 0, capsys.readouterr().err
        reports[bool(flags)] = json.loads(out.read_text())
    assert "(mirror-averaged)" in capsys.readouterr().out
    plain, averaged = reports[False], reports[True]
    assert not plain["mirror_averaged"] and averaged["mirror_averaged"]
    assert averaged["model"] == "run (mirror-averaged)"
    table = next(t for t in plain["tables"] if "skipped" not in plain["tables"][t])
    assert plain["tables"][table]["mean"] != averaged["tables"][table]["mean"]
    # zero-velocity is the same on the same windows
    assert plain["tables"][table]["zero_velocity"] == averaged["tables"][table]["zero_velocity"]
    for argv, needle in ((["--model", "zero_velocity", "--protocol", "h36m"], "RUN folders"),
                         ([str(xyz_run)], "--protocol")):
        assert cli.main(["evaluate", *argv, "--data", str(h36m.root), "--mirror-average", "-q"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--mirror-average" in err[0] and needle in err[0], err
