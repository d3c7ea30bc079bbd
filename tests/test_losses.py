"""Losses: spec parsing, kinematic terms zero inside the bounds and positive outside, gradients,
and agreement with a direct re-computation of the paper's formulas."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from motionpred import losses
from motionpred.errors import MotionpredError
from motionpred.losses import LossConfig, MotionLoss, TermConfig, parse_loss

J = 4


def fake_stats(seed: int = 0) -> dict:
    """Statistics shaped like a prepared folder's: percentiles 0..100 increasing, containing 0."""
    rng = np.random.default_rng(seed)
    stats = {}
    for kind in ("aa", "rot"):
        stats[kind] = {}
        for quantity in ("velocity", "acceleration"):
            spread = rng.uniform(0.02, 0.1, size=(J, 3))
            pct = np.linspace(-1, 1, 101)[:, None, None] * spread  # (101, J, 3), 50th = 0
            stats[kind][quantity] = {"mean": rng.normal(scale=0.01, size=(J, 3)).tolist(),
                                     "std": spread.tolist(), "percentiles": pct.tolist()}
    return stats


def test_parse_and_round_trip():
    cfg = parse_loss("mse+outlier:vel=0.1,acc=0.2,kin=rot,jump=0+deviation:vel=0.5,k=1.5")
    assert cfg.base == "mse"
    assert cfg.outlier == TermConfig(vel=0.1, acc=0.2, kin="rot", jump=False)
    assert cfg.deviation == TermConfig(vel=0.5, k=1.5)
    assert parse_loss(losses.loss_spec(cfg)) == cfg
    assert parse_loss("geodesic") == LossConfig(base="geodesic")


@pytest.mark.parametrize("spec, message", [
    ("mae", "unknown base loss 'mae'.*mse, l1"), ("mse+outliers:vel=1", "unknown loss term 'outliers'"),
    ("mse+outlier:speed=1", "unknown key 'speed'"), ("mse+outlier:vel=abc", "bad value 'abc'"),
    ("mse+outlier:kin=euler", "kin must be"), ("", "empty loss spec"),
    ("mpjpe:ramp=0", "ramp must be > 0, got '0'"), ("mpjpe:ramp=nan", "ramp must be > 0"),
    ("mpjpe:stages=-1", "stages must be >= 0")])
def test_parse_errors(spec, message):
    with pytest.raises(MotionpredError, match=message):
        parse_loss(spec)


@pytest.mark.parametrize("base", ["mse", "l1", "smooth_l1", "mpjpe", "geodesic"])
def test_the_ramp_weighs_the_predicted_frames_on_a_line_from_first_to_last(base):
    """ramp=R: frame t of T weighted 1 + (R - 1) t / (T - 1), scaled to mean 1; R = 1 is the plain
    base loss; an error in the last frame alone costs R times the same error in the first."""
    gen = torch.Generator().manual_seed(3)
    pred, tgt = (0.3 * torch.randn(2, 6, J * 3, generator=gen, dtype=torch.float64) for _ in range(2))
    plain = make_loss(base)
    ramped = make_loss(f"{base}:ramp=4")
    assert ramped.cfg.ramp == 4.0 and parse_loss(losses.loss_spec(ramped.cfg)) == ramped.cfg
    assert losses.loss_spec(plain.cfg) == base  # the default stays out of the spec
    weights = losses.frame_weights(6, 4.0)
    torch.testing.assert_close(weights, torch.tensor([1.0, 1.6, 2.2, 2.8, 3.4, 4.0]) / 2.5)
    per_frame = torch.stack([plain.base_loss(pred[:, t:t + 1], tgt[:, t:t + 1]) for t in range(6)])
    torch.testing.assert_close(plain(pred, tgt, pred[:, :2])[0], per_frame.mean())
    torch.testing.assert_close(ramped(pred, tgt, pred[:, :2])[0], (per_frame * weights.double()).mean())
    still = tgt[:, :1].repeat(1, 6, 1)  # every frame alike, so the same change is the same error
    first, last = still.clone(), still.clone()
    first[:, 0] += 0.2
    last[:, -1] += 0.2
    cost = lambda p: float(ramped(p, still, still[:, :2])[0])  # noqa: E731
    assert cost(last) == pytest.approx(4 * cost(first)) and cost(first) > 0


def smooth_motion(batch: int = 3, frames: int = 30, scale: float = 0.01) -> torch.Tensor:
    t = torch.arange(frames, dtype=torch.float64)[None, :, None, None]
    phase = torch.rand(batch, 1, J, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    return 0.3 + scale * torch.sin(0.1 * t + 6 * phase)  # (B, T, J, 3), tiny velocities


def make_loss(spec: str, rep: str = "aa") -> MotionLoss:
    return MotionLoss(parse_loss(spec), fake_stats(), rep, J).double()


@pytest.mark.parametrize("term", ["outlier:vel=1,acc=1", "outlier:vel=1,acc=1,kin=rot",
                                  "deviation:vel=1,acc=1,k=3", "deviation:vel=1,acc=1,kin=rot,k=3"])
def test_terms_are_zero_inside_bounds_and_positive_outside(term):
    loss = make_loss(f"mse+{term}")
    seq = smooth_motion(scale=1e-4)  # velocities ~1e-5: inside every bound
    src, tgt = seq[:, :20], seq[:, 20:]
    flat = lambda x: x.reshape(x.shape[0], x.shape[1], -1)  # noqa: E731
    total, parts = loss(flat(tgt), flat(tgt), flat(src))
    assert float(total) == 0.0 and all(float(v) == 0.0 for v in parts.values()), parts
    wild = tgt.clone()
    wild[:, ::2] += 0.5  # zig-zag: big velocities and accelerations
    total, parts = loss(flat(wild), flat(tgt), flat(src))
    kin = {k: float(v) for k, v in parts.items() if k != "mse"}
    assert len(kin) == 2 and all(v > 0 for v in kin.values()), kin


def test_jump_into_the_prediction_counts_only_with_jump():
    seq = smooth_motion(scale=1e-4)
    src, tgt = seq[:, :20].clone(), seq[:, 20:].clone()
    pred = tgt + 0.5  # a constant offset: smooth inside, a jump at the first frame
    flat = lambda x: x.reshape(x.shape[0], x.shape[1], -1)  # noqa: E731
    with_jump = make_loss("mse+outlier:vel=1")(flat(pred), flat(tgt), flat(src))[1]["outlier.velocity"]
    without = make_loss("mse+outlier:vel=1,jump=0")(flat(pred), flat(tgt), flat(src))[1]["outlier.velocity"]
    assert float(with_jump) > 0 and float(without) == 0.0


def paper_outlier(v: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, factor: float) -> torch.Tensor:
    """The paper's code, re-typed from its description: wraps set to zero, factor inside the square."""
    v = torch.where(v.abs() > 4.0, torch.zeros_like(v), v)
    upper = ((torch.maximum(v, hi) - hi) * factor) ** 2
    lower = ((lo - torch.minimum(v, lo)) * factor) ** 2
    return upper.mean() + lower.mean()


def paper_deviation(v: torch.Tensor, mean: torch.Tensor, std: torch.Tensor, factor: float) -> torch.Tensor:
    v = torch.where(v.abs() > 4.0, torch.zeros_like(v), v)
    return (((v - mean) / std).abs() * factor).mean()


def test_aa_terms_equal_the_paper_formulas_on_random_data():
    rng = torch.Generator().manual_seed(1)
    src = torch.randn(5, 10, J, 3, generator=rng, dtype=torch.float64)
    pred = torch.randn(5, 24, J, 3, generator=rng, dtype=torch.float64) * 2.5  # some |v| > 4 too
    stats = fake_stats(2)
    flat = lambda x: x.reshape(x.shape[0], x.shape[1], -1)  # noqa: E731
    f = 0.3
    # the paper's code: differences only inside the prediction (jump=0); its factor f is weight f^2
    cfg = parse_loss(f"mse+outlier:vel={f * f},acc={f * f},jump=0")
    parts = MotionLoss(cfg, stats, "aa", J).double()(flat(pred), flat(pred), flat(src))[1]
    vel = pred[:, 1:] - pred[:, :-1]
    acc = vel[:, 1:] - vel[:, :-1]
    for name, values in (("velocity", vel), ("acceleration", acc)):
        pct = torch.tensor(stats["aa"][name]["percentiles"], dtype=torch.float64)
        expected = paper_outlier(values, pct[1], pct[99], f)
        assert torch.allclose(parts[f"outlier.{name}"], expected, atol=1e-12), name
    # the deviation term, on motion without wraps (every |v|, |a| <= 4, where the paper's formula
    # applies as written): equal to the paper's code, mean(|(v - mean) / std| * f)
    small = pred * 0.1
    small_vel = small[:, 1:] - small[:, :-1]
    small_acc = small_vel[:, 1:] - small_vel[:, :-1]
    assert bool((small_vel.abs() <= 4.0).all() and (small_acc.abs() <= 4.0).all())
    cfg = parse_loss(f"mse+deviation:vel={f},acc={f},jump=0")
    parts = MotionLoss(cfg, stats, "aa", J).double()(flat(small), flat(small), flat(src))[1]
    for name, values in (("velocity", small_vel), ("acceleration", small_acc)):
        mean = torch.tensor(stats["aa"][name]["mean"], dtype=torch.float64)
        std = torch.tensor(stats["aa"][name]["std"], dtype=torch.float64)
        expected = paper_deviation(values, mean, std, f)
        assert expected > 0.1  # the values do deviate: the comparison is not 0 == 0
        assert torch.allclose(parts[f"deviation.{name}"], expected, atol=1e-12), name
    # with wraps (|v| > 4): the paper's code zeroes them and then penalises the zero's deviation
    # from the mean; here they are left out (contribute 0), the rest is the paper's formula
    parts = MotionLoss(cfg, stats, "aa", J).double()(flat(pred), flat(pred), flat(src))[1]
    for name, values in (("velocity", vel), ("acceleration", acc)):
        mean = torch.tensor(stats["aa"][name]["mean"], dtype=torch.float64)
        std = torch.tensor(stats["aa"][name]["std"], dtype=torch.float64)
        mask = values.abs() <= 4.0
        assert not bool(mask.all())
        expected = (((values - mean) / std).abs() * f * mask).mean()
        assert torch.allclose(parts[f"deviation.{name}"], expected, atol=1e-12), name


def test_deviation_with_k_penalises_only_beyond_k_std():
    loss = make_loss("mse+deviation:vel=1,k=1.5,jump=0")
    stats = fake_stats()["aa"]["velocity"]
    mean = torch.tensor(stats["mean"], dtype=torch.float64)
    std = torch.tensor(stats["std"], dtype=torch.float64)
    base = torch.zeros(1, 5, J, 3, dtype=torch.float64)
    inside = base.clone()
    inside[:, 1:] = torch.cumsum((mean + 1.4 * std).expand(1, 4, J, 3), dim=1)  # velocity mean + 1.4 std
    outside = base.clone()
    outside[:, 1:] = torch.cumsum((mean + 2.0 * std).expand(1, 4, J, 3), dim=1)
    flat = lambda x: x.reshape(1, x.shape[1], -1)  # noqa: E731
    assert float(loss(flat(inside), flat(inside), flat(base))[1]["deviation.velocity"]) == 0.0
    value = float(loss(flat(outside), flat(outside), flat(base))[1]["deviation.velocity"])
    assert value == pytest.approx(0.5, rel=1e-6)  # every velocity is 0.5 std beyond the band


@pytest.mark.parametrize("spec", ["mse+outlier:vel=1,acc=1", "l1+deviation:vel=1,k=0.5",
                                  "smooth_l1+outlier:vel=1,kin=rot", "geodesic+outlier:acc=1"])
def test_gradients_are_correct(spec):
    loss = make_loss(spec)
    rng = torch.Generator().manual_seed(3)
    src = (0.3 * torch.randn(2, 4, J * 3, generator=rng, dtype=torch.float64))
    tgt = (0.3 * torch.randn(2, 5, J * 3, generator=rng, dtype=torch.float64))
    pred = (tgt + 0.2 * torch.randn(2, 5, J * 3, generator=rng, dtype=torch.float64)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda p: loss(p, tgt, src)[0], (pred,), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("rep", ["rotmat", "quat", "6d"])
def test_terms_work_through_other_representations(rep):
    from motionpred import representations

    seq = smooth_motion(scale=1e-4).float()
    loss = MotionLoss(parse_loss("mse+outlier:vel=1,acc=1"), fake_stats(), rep, J)
    enc = lambda x: representations.encode(x, rep)  # noqa: E731
    src, tgt = seq[:, :20], seq[:, 20:]
    _, parts = loss(enc(tgt), enc(tgt), enc(src))
    assert float(parts["outlier.velocity"]) < 1e-10
    pred = enc(tgt + 0.3 * torch.randn_like(tgt)).requires_grad_(True)
    total, parts = loss(pred, enc(tgt), enc(src))
    total.backward()
    assert float(parts["outlier.velocity"].detach()) > 0 and torch.isfinite(pred.grad).all()


def test_base_losses_are_zero_at_the_ground_truth():
    seq = smooth_motion().reshape(3, 30, -1)
    for base in losses.BASE_LOSSES:
        total, _ = make_loss(base)(seq[:, 20:], seq[:, 20:], seq[:, :20])
        assert float(total) == pytest.approx(0.0, abs=1e-6), base


# -- constant channels: one rule for the normaliser, the kinematic terms and the plausibility metric

def _clips_with_still_channels(seed: int = 0) -> tuple[list[np.ndarray], np.ndarray]:
    """Training clips (T, J, 3) in which joint 1's x and joint 3's z axes sit at a constant but
    for float32 rounding jitter (std ~1e-7, as six CMU channels do), and their (J, 3) mask."""
    rng = np.random.default_rng(seed)
    clips = []
    for _ in range(4):
        t = np.arange(200)[:, None, None]
        aa = 0.4 * np.sin(0.05 * t + rng.uniform(0, 6, (1, J, 3))) + 0.01 * rng.normal(size=(200, J, 3))
        aa[:, 1, 0] = np.float32(0.3) + rng.normal(scale=1e-7, size=200)
        aa[:, 3, 2] = np.float32(-1.2) + rng.normal(scale=1e-7, size=200)
        clips.append(aa)
    still = np.zeros((J, 3), dtype=bool)
    still[1, 0] = still[3, 2] = True
    return clips, still


ALL_TERMS = ["mse+outlier:vel=1,acc=1", "mse+outlier:vel=1,acc=1,kin=rot", "mse+deviation:vel=1,acc=1",
             "mse+deviation:vel=1,acc=1,k=1.5", "mse+deviation:vel=1,acc=1,kin=rot",
             "mse+match:vel=1,acc=1", "mse+outlier:vel=1,acc=1,jump=0+deviation:vel=1,acc=1,jump=0"]


def test_constant_channels_are_the_normalisers():
    from motionpred import representations

    clips, still = _clips_with_still_channels()
    std = np.concatenate([c.reshape(len(c), -1) for c in clips]).std(0)  # (J*3,)
    assert np.array_equal(representations.constant_dims(std).reshape(J, 3), still)
    norm = representations.Normalizer(np.zeros(J * 3), std)
    assert np.array_equal((norm.std.numpy() == 1.0).reshape(J, 3), still)


@pytest.mark.parametrize("spec", ALL_TERMS)
def test_noise_far_below_the_training_spread_scores_as_ground_truth(spec):
    """Ground truth plus 1e-5 rad of noise (the training motion moves ~1e-2 rad a frame) must
    score as the ground truth does; before the shared rule, the still channels' 1e-7 std made
    the deviation term 40x larger for such noise."""
    from motionpred.dataset import kinematic_statistics

    clips, still = _clips_with_still_channels()
    stats = kinematic_statistics(clips, 4.0)
    loss = MotionLoss(parse_loss(spec), stats, "aa", J, constant=still).double()
    truth = torch.from_numpy(np.stack([c[:40] for c in clips]))  # (B, 40, J, 3)
    src, tgt = truth[:, :20].reshape(4, 20, -1), truth[:, 20:].reshape(4, 20, -1)
    noisy = tgt + 1e-5 * torch.randn(tgt.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    _, exact = loss(tgt, tgt, src)
    _, near = loss(noisy, tgt, src)
    for name in exact:
        if name == "mse":
            continue
        assert near[name].item() == pytest.approx(exact[name].item(), rel=0.05, abs=1e-3), name
    # without the mask the deviation terms do blow up: the test can fail
    if "deviation" in spec and "kin=rot" not in spec:
        _, unmasked = MotionLoss(parse_loss(spec), stats, "aa", J).double()(noisy, tgt, src)
        assert unmasked["deviation.velocity"] > 3 * exact["deviation.velocity"] + 0.1


def test_plausibility_leaves_out_the_constant_channels():
    from motionpred import metrics
    from motionpred.dataset import kinematic_statistics

    clips, still = _clips_with_still_channels()
    pct = kinematic_statistics(clips, 4.0)["aa"]
    bounds = {q: (np.asarray(pct[q]["percentiles"][1]), np.asarray(pct[q]["percentiles"][99]))
              for q in ("velocity", "acceleration")}
    truth = np.stack([c[:40] for c in clips])
    src, tgt = truth[:, :20], truth[:, 20:]
    noisy = tgt + 1e-5 * np.random.default_rng(2).normal(size=tgt.shape)
    exact = metrics.plausibility(src, tgt, bounds, constant=still)
    near = metrics.plausibility(src, noisy, bounds, constant=still)
    for key in ("velocity", "acceleration"):
        assert near[key] == pytest.approx(exact[key], abs=0.01), key
    unmasked = metrics.plausibility(src, noisy, bounds)
    assert unmasked["velocity"] > exact["velocity"] + 0.05  # two of 12 axes counted as "outside"


def test_noise_on_real_cmu_scores_as_ground_truth(cmu_expmap_dir, tmp_path):
    """The measurement of issue 12 on the real CMU files: before the shared rule, ground truth
    plus 1e-4 rad raised the velocity deviation term from 0.22 to 8.4 and the plausibility
    share from 0.013 to 0.09 (cmu-li validation windows)."""
    from motionpred import evaluate, metrics
    from motionpred.dataset import PrepareConfig, PreparedData, WindowDataset, prepare

    out = tmp_path / "prepared"
    prepare([cmu_expmap_dir / "train" / "walking"], out, PrepareConfig(src_len=20, tgt_len=10), progress=False)
    data = PreparedData(out)
    dset = WindowDataset(data, "validation" if len(WindowDataset(data, "validation")) else "train")
    src, tgt = dset.batch(np.arange(min(len(dset), 200)))
    src, tgt = src.double(), tgt.double()
    noisy = tgt + 1e-4 * torch.randn(tgt.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    loss = MotionLoss(parse_loss("mse+deviation:vel=1,acc=1+outlier:vel=1,acc=1"), data.meta["kinematics"], "aa",
                      data.num_joints, constant=data.constant_channels).double()
    _, exact = loss(tgt, tgt, src)
    _, near = loss(noisy, tgt, src)
    for name in ("deviation.velocity", "deviation.acceleration", "outlier.velocity", "outlier.acceleration"):
        assert near[name].item() == pytest.approx(exact[name].item(), rel=0.1, abs=1e-3), name
    bounds = evaluate.plausibility_bounds(data)
    shape = (len(src), -1, data.num_joints, 3)
    p_exact = metrics.plausibility(src.reshape(shape).numpy(), tgt.reshape(shape).numpy(), bounds,
                                   constant=data.constant_channels)
    p_near = metrics.plausibility(src.reshape(shape).numpy(), noisy.reshape(shape).numpy(), bounds,
                                  constant=data.constant_channels)
    assert p_near["velocity"] == pytest.approx(p_exact["velocity"], abs=0.005)


# -- the paper's settings by name ----------------------------------------------------------------

def test_presets_are_the_papers_settings():
    cfg = parse_loss("paper-outlier-acc")
    assert cfg.base == "mse" and cfg.space == "zscore"
    assert cfg.outlier == TermConfig(vel=0.01, acc=0.01, jump=False)  # f = 0.1 inside the square
    assert parse_loss("paper-deviation").deviation == TermConfig(vel=0.1, jump=False)  # f outside, k = 0
    for name, spec in losses.PRESETS.items():
        assert parse_loss(losses.loss_spec(parse_loss(name))) == parse_loss(spec)
    with pytest.raises(MotionpredError, match="space must be one of values, zscore"):
        parse_loss("mse:space=radians")
    with pytest.raises(MotionpredError, match="or a preset: paper-mse"):
        parse_loss("paper")


def test_zscore_base_is_the_mse_of_the_normalised_output():
    rng = torch.Generator().manual_seed(3)
    std = torch.rand(J * 3, generator=rng, dtype=torch.float64) + 0.1
    mean = torch.randn(J * 3, generator=rng, dtype=torch.float64)
    pred, tgt = (torch.randn(2, 6, J * 3, generator=rng, dtype=torch.float64) for _ in range(2))
    loss = MotionLoss(parse_loss("paper-mse"), fake_stats(), "aa", J, scale=std.numpy()).double()
    total, parts = loss(pred, tgt, tgt[:, :2])
    expected = (((pred - mean) / std - (tgt - mean) / std) ** 2).mean()
    torch.testing.assert_close(total, expected)
    with pytest.raises(MotionpredError, match="needs the normaliser's std"):
        MotionLoss(parse_loss("paper-mse"), fake_stats(), "aa", J)
