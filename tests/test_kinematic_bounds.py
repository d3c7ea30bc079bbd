"""benchmarks/kinematic_bounds.py: what the paper's kinematic terms have to act on."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from motionpred import models, representations
from motionpred.dataset import PreparedData
from motionpred.losses import TermConfig, term_bounds
from motionpred.predict import Predictor

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import kinematic_bounds  # noqa: E402


@pytest.fixture(scope="module")
def zero_velocity(tiny_prepared) -> tuple[PreparedData, Predictor]:
    data = PreparedData(tiny_prepared)
    model = models.build("zero_velocity", data.num_joints, 3, data.src_len, data.tgt_len)
    normalizer = representations.Normalizer(data.mean, data.std)
    return data, Predictor(model=model, representation="aa", normalizer=normalizer, num_joints=data.num_joints,
                           src_len=data.src_len, tgt_len=data.tgt_len, fps=data.fps, skeleton=data.skeleton)


def test_the_training_windows_never_leave_the_bounds_of_their_own_minimum_and_maximum(zero_velocity):
    data, predictor = zero_velocity
    row = kinematic_bounds.measure(predictor, data, "train", windows=64, lo=0.0, hi=100.0, k=1.5)
    for quantity in kinematic_bounds.QUANTITIES:
        truth = row[quantity]["truth_outside_percentiles"]
        assert truth["all_frames"] == 0.0 and set(truth["by_frame"].values()) == {0.0}
        assert row["terms_at_weight_1"][f"outlier.{quantity}"]["truth"] == 0.0
    # the truth moves: some of its values lie beyond 1.5 std of the mean, none of zero-velocity's velocities
    # do where the mean is within 1.5 std of zero
    assert row["velocity"]["truth_beyond_k_std"]["all_frames"] > 0.0
    assert row["terms_at_weight_1"]["mse"]["truth"] == 0.0 < row["terms_at_weight_1"]["mse"]["prediction"]


def test_zero_velocitys_outlier_term_is_its_zero_velocities_against_the_bounds(zero_velocity):
    """Every predicted velocity of zero-velocity is 0 (the jump from the last observed frame too), so the
    term is mean over moving joint axes of relu(0 - hi)^2 + relu(lo - 0)^2, written here by hand."""
    data, predictor = zero_velocity
    lo, hi = 20.0, 80.0  # bounds that exclude zero on some axes
    row = kinematic_bounds.measure(predictor, data, "validation", windows=32, lo=lo, hi=hi, k=0.5)
    stats = data.meta["kinematics"]
    lo_b, hi_b = (b.numpy() for b in term_bounds(stats, TermConfig(lo=lo, hi=hi), "velocity"))  # (J, 3)
    moving = ~np.asarray(data.constant_channels, dtype=bool)  # (J, 3)
    penalty = (np.maximum(-hi_b, 0) ** 2 + np.maximum(lo_b, 0) ** 2) * moving
    expected = penalty.mean()
    assert row["terms_at_weight_1"]["outlier.velocity"]["prediction"] == pytest.approx(expected, rel=1e-5)
    outside = ((lo_b > 0) | (hi_b < 0)) & moving
    share = row["velocity"]["prediction_outside_percentiles"]
    assert share["all_frames"] == pytest.approx(outside.sum() / moving.sum(), rel=1e-6)
    assert set(np.round(list(share["by_frame"].values()), 9)) == {round(share["all_frames"], 9)}
    mean = np.asarray(stats["aa"]["velocity"]["mean"])
    std = np.asarray(stats["aa"]["velocity"]["std"])
    beyond = (np.abs(mean) > 0.5 * std) & moving
    assert row["velocity"]["prediction_beyond_k_std"]["all_frames"] == pytest.approx(beyond.sum() / moving.sum(), rel=1e-6)
    torch.testing.assert_close(torch.tensor(row["terms_at_weight_1"]["mse"]["truth"]), torch.tensor(0.0))


def test_a_folder_that_is_not_prepared_is_one_line_and_exit_2(tmp_path):
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "kinematic_bounds.py"), str(tmp_path / "run"),
                           "--data", str(tmp_path / "nothing")], capture_output=True, text=True)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "nothing" in done.stderr and "Traceback" not in done.stderr
