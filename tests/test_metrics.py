"""Metrics agree with fairmotion 0.0.4 and scipy, and have the properties they should."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from motionpred import metrics
from motionpred.skeleton import Skeleton

# Agreement with the reference: both sides use scipy in float64, so only summation order differs.
TOL = 1e-9
N, T, J = 20, 24, 15


def random_rotmats(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Uniformly random rotation matrices, shape + (3, 3)."""
    count = int(np.prod(shape))
    return Rotation.random(count, random_state=rng).as_matrix().reshape(shape + (3, 3))


def perturb(rng: np.random.Generator, rotmat: np.ndarray, scale: float) -> np.ndarray:
    """rotmat @ a random rotation of about `scale` radians: a prediction near the target."""
    noise = Rotation.from_rotvec(rng.normal(scale=scale, size=rotmat.shape[:-2] + (3,)).reshape(-1, 3))
    return rotmat @ noise.as_matrix().reshape(rotmat.shape)


def make_pair(seed: int = 0, num_joints: int = J) -> tuple[np.ndarray, np.ndarray]:
    """(pred, tgt), each (N, T, num_joints, 3, 3), with dimensions the std mask must drop:
    joint 0 of the target is the identity everywhere (3 constant dims), joint 1 turns about X
    only (Y and Z constant at 0) and the last joint varies by less than the 1e-4 threshold."""
    rng = np.random.default_rng(seed)
    tgt = random_rotmats(rng, (N, T, num_joints))
    tgt[:, :, 0] = np.eye(3)
    tgt[:, :, 1] = Rotation.from_euler("X", rng.uniform(-2, 2, size=(N * T, 1))).as_matrix().reshape(N, T, 3, 3)
    tgt[:, :, -1] = Rotation.from_rotvec(
        [0.3, -0.2, 0.5] + rng.normal(scale=1e-6, size=(N * T, 3))).as_matrix().reshape(N, T, 3, 3)
    pred = perturb(rng, tgt, 0.2)
    return pred, tgt


def max_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


# --- agreement with fairmotion ---------------------------------------------------------------

def test_euler_angle_error_matches_fairmotion_euler_diff() -> None:
    fm_metrics = pytest.importorskip("fairmotion.tasks.motion_prediction.metrics")
    pred, tgt = make_pair()
    ours = metrics.euler_angle_error(pred, tgt)
    ref = fm_metrics.euler_diff(pred, tgt)
    assert ours.shape == ref.shape == (N, T)
    err = max_diff(ours, ref)
    assert err <= TOL, f"max abs difference to fairmotion euler_diff {err:.3e} > {TOL:.0e}"
    # the fixture really exercises the mask: 3 + 2 + 3 of the 45 dimensions are dropped
    used = metrics.euler_used_dims(tgt)
    assert used.shape == (J * 3,) and int((~used).sum()) == 8, f"dropped dims: {np.flatnonzero(~used)}"


def test_euler_mae_matches_fairmotion_calculate_metrics() -> None:
    """fairmotion's calculate_metrics takes 24-joint SMPL 4x4 transforms and scores the 15 major
    joints; ours gets the same rotations and joints=SMPL_MAJOR_JOINTS."""
    fm_test = pytest.importorskip("fairmotion.tasks.motion_prediction.test")
    from fairmotion.data import amass_dip

    assert tuple(amass_dip.SMPL_MAJOR_JOINTS) == metrics.SMPL_MAJOR_JOINTS
    pred, tgt = make_pair(seed=1, num_joints=24)
    tgt[:, :, 1] = np.eye(3)  # a scored joint that never moves: its dims must be dropped
    to_transform = np.zeros(pred.shape[:3] + (4, 4))  # (N, T, 24, 4, 4)
    to_transform[..., 3, 3] = 1.0
    pred_t, tgt_t = to_transform.copy(), to_transform.copy()
    pred_t[..., :3, :3], tgt_t[..., :3, :3] = pred, tgt
    ref = fm_test.calculate_metrics(pred_t, tgt_t)
    ours = metrics.euler_mae(pred, tgt, joints=metrics.SMPL_MAJOR_JOINTS)
    assert list(ours) == list(ref) == list(metrics.FAIRMOTION_HORIZONS)
    err = max(abs(ours[h] - ref[h]) for h in ref)
    assert err <= TOL, f"max abs difference to fairmotion calculate_metrics {err:.3e}: {ours} vs {ref}"


def test_euler_mae_matches_fairmotion_logic_on_15_joints() -> None:
    fm_metrics = pytest.importorskip("fairmotion.tasks.motion_prediction.metrics")
    pred, tgt = make_pair(seed=2)
    per_frame = np.mean(fm_metrics.euler_diff(pred, tgt), axis=0)
    ref = {h: np.sum(per_frame[:h]) for h in (1, 6, 12, 18, 24)}
    ours = metrics.euler_mae(pred, tgt, horizons=(1, 6, 12, 18, 24))
    err = max(abs(ours[h] - ref[h]) for h in ref)
    assert err <= TOL, f"max abs difference {err:.3e}: {ours} vs {ref}"
    curve = metrics.euler_mae_curve(pred, tgt)
    assert curve.shape == (T,)
    err = max_diff(curve, np.cumsum(per_frame))
    assert err <= TOL, f"curve differs from fairmotion's cumulative error by {err:.3e}"


def test_euler_angles_match_fairmotion_R2E() -> None:
    conversions = pytest.importorskip("fairmotion.ops.conversions")
    rng = np.random.default_rng(3)
    rotmat = random_rotmats(rng, (50,))
    # slightly non-orthonormal matrices, as a rotmat-representation model outputs them
    rotmat[25:] += rng.normal(scale=1e-3, size=(25, 3, 3))
    err = max_diff(metrics.euler_angles(rotmat), conversions.R2E(rotmat))
    assert err <= TOL, f"euler_angles differs from fairmotion R2E by {err:.3e}"


# --- properties of the Euler metric ----------------------------------------------------------

def test_euler_error_zero_at_ground_truth() -> None:
    _, tgt = make_pair(seed=4)
    assert np.all(metrics.euler_angle_error(tgt, tgt) == 0.0)
    assert all(v == 0.0 for v in metrics.euler_mae(tgt, tgt).values())


def test_euler_mae_non_decreasing_in_horizon() -> None:
    pred, tgt = make_pair(seed=5)
    curve = metrics.euler_mae_curve(pred, tgt)
    assert np.all(np.diff(curve) >= 0), f"curve decreases: {curve}"
    mae = metrics.euler_mae(pred, tgt, horizons=range(1, T + 1))
    values = [mae[h] for h in range(1, T + 1)]
    assert values == sorted(values)
    assert max_diff(values, curve) <= TOL


def test_euler_joint_subset_equals_sliced_arrays() -> None:
    pred, tgt = make_pair(seed=6)
    joints = [0, 3, 4, 9, 14]
    sliced = metrics.euler_angle_error(pred[:, :, joints], tgt[:, :, joints])
    subset = metrics.euler_angle_error(pred, tgt, joints=joints)
    assert np.array_equal(subset, sliced)
    assert metrics.euler_mae(pred, tgt, joints=joints) == metrics.euler_mae(pred[:, :, joints], tgt[:, :, joints])
    assert np.array_equal(metrics.euler_used_dims(tgt, joints), metrics.euler_used_dims(tgt[:, :, joints]))


def test_euler_used_dims_makes_windows_independent() -> None:
    """With a fixed mask a window's error no longer depends on the others (batched == single);
    without it, a subset's own mask can differ, as fairmotion's would on that subset."""
    pred, tgt = make_pair(seed=7)
    used = metrics.euler_used_dims(tgt)
    whole = metrics.euler_angle_error(pred, tgt, used_dims=used)
    assert np.array_equal(whole, metrics.euler_angle_error(pred, tgt))
    for i in (0, 7):
        single = metrics.euler_angle_error(pred[i:i + 1], tgt[i:i + 1], used_dims=used)
        assert max_diff(single, whole[i:i + 1]) <= TOL
    # one window of a joint that turns only between windows: constant inside the window
    tgt2 = tgt.copy()
    tgt2[:, :, 2] = Rotation.from_euler("Y", np.repeat(np.linspace(-1, 1, N), T)[:, None]).as_matrix().reshape(N, T, 3, 3)
    assert metrics.euler_used_dims(tgt2)[7] and not metrics.euler_used_dims(tgt2[:1])[7]


def test_euler_accepts_torch_and_rejects_bad_input() -> None:
    pred, tgt = make_pair(seed=8)
    from_torch = metrics.euler_angle_error(torch.from_numpy(pred).float(), torch.from_numpy(tgt))
    assert max_diff(from_torch, metrics.euler_angle_error(pred.astype(np.float32), tgt)) == 0.0
    with pytest.raises(ValueError, match="horizon 25"):
        metrics.euler_mae(pred, tgt, horizons=(6, 25))
    with pytest.raises(ValueError, match="differ in shape"):
        metrics.euler_angle_error(pred[:, :-1], tgt)
    with pytest.raises(ValueError, match="used_dims"):
        metrics.euler_angle_error(pred, tgt, used_dims=np.ones(J * 3 - 1, dtype=bool))
    bad = pred.copy()
    bad[0, 0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        metrics.euler_angle_error(bad, tgt)


# --- joint angles and positions -------------------------------------------------------------

def test_geodesic_error_matches_scipy() -> None:
    pred, tgt = make_pair(seed=9)
    ref = (Rotation.from_matrix(pred.reshape(-1, 3, 3)) * Rotation.from_matrix(tgt.reshape(-1, 3, 3)).inv()
           ).magnitude().reshape(N, T, J).mean(axis=(0, 2))
    ours = metrics.geodesic_error(pred, tgt)
    assert ours.shape == (T,)
    assert max_diff(ours, ref) <= TOL
    joints = [2, 5]
    assert max_diff(metrics.geodesic_error(pred, tgt, joints),
                    metrics.geodesic_error(pred[:, :, joints], tgt[:, :, joints])) == 0.0
    assert np.all(metrics.geodesic_error(tgt, tgt) < 1e-7)


def two_joint_chain(bone: float = 0.7, units: str | None = "m") -> Skeleton:
    return Skeleton(names=["root", "tip"], parents=np.array([-1, 0]),
                    offsets=np.array([[0.0, 0.0, 0.0], [bone, 0.0, 0.0]]), units=units)


def test_mpjpe_two_joint_chain() -> None:
    """A 90 degree turn of the root moves the tip from (L, 0, 0) to (0, L, 0): sqrt(2) L; the root
    itself stays put, so the mean over the 2 joints is sqrt(2) L / 2."""
    bone = 0.7
    skel = two_joint_chain(bone)
    tgt = np.zeros((3, 4, 2, 3))  # (N, T, J, 3)
    pred = tgt.copy()
    pred[:, 2, 0] = [0.0, 0.0, np.pi / 2]  # frame 2: root turned about z
    err = metrics.mpjpe(pred, tgt, skel)
    assert err.shape == (4,)
    assert max_diff(err, [0.0, 0.0, np.sqrt(2) * bone / 2, 0.0]) <= TOL
    assert max_diff(metrics.mpjpe(pred, tgt, skel, joints=[1]), [0.0, 0.0, np.sqrt(2) * bone, 0.0]) <= TOL
    # the shared root translation cancels
    trans = np.random.default_rng(10).normal(size=(3, 4, 3))
    assert max_diff(metrics.mpjpe(pred, tgt, skel, root_translation=trans), err) <= TOL
    assert np.all(metrics.mpjpe(tgt, tgt, skel) == 0.0)
    assert metrics.position_units(skel) == "m"
    assert metrics.position_units(two_joint_chain(units=None)) == "skeleton units"


# --- plausibility ---------------------------------------------------------------------------

def wide_bounds(num_joints: int, vel: float, acc: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    ones = np.ones((num_joints, 3))
    return {"velocity": (-vel * ones, vel * ones), "acceleration": (-acc * ones, acc * ones)}


def test_plausibility_smooth_sequence_inside_bounds() -> None:
    rng = np.random.default_rng(11)
    frames = np.linspace(0, 1, 30)[None, :, None, None] * rng.uniform(-1, 1, size=(4, 1, 3, 3))  # (4, 30, 3, 3)
    src, seq = frames[:, :10], frames[:, 10:]
    for kind in ("aa", "rot"):
        for include_jump in (True, False):
            out = metrics.plausibility(src, seq, wide_bounds(3, 0.5, 0.5), kind=kind, include_jump=include_jump)
            assert out["velocity"] == 0.0 and out["acceleration"] == 0.0, (kind, include_jump, out)
            assert all(isinstance(v, float) for v in out.values())


def test_plausibility_counts_the_jump_only_when_included() -> None:
    n, s, t, j = 2, 5, 6, 3
    src = np.zeros((n, s, j, 3))
    seq = np.zeros((n, t, j, 3))
    seq[:, :, 1, 2] = 1.0  # joint 1 jumps to 1 rad about z at the first predicted frame, then holds
    bounds = wide_bounds(j, 0.5, 0.5)
    without = metrics.plausibility(src, seq, bounds, include_jump=False)
    assert without["velocity"] == 0.0 and without["acceleration"] == 0.0
    with_jump = metrics.plausibility(src, seq, bounds, include_jump=True)
    # one velocity (+1) and two accelerations (+1, -1) per window, of t * j * 3 values each
    assert with_jump["velocity"] == pytest.approx(1 / (t * j * 3))
    assert with_jump["acceleration"] == pytest.approx(2 / (t * j * 3))
    assert with_jump["jump"] == pytest.approx(1.0 / j)
    assert with_jump["jump_aa"] == pytest.approx(1.0 / (j * 3))
    rot = metrics.plausibility(src, seq, bounds, kind="rot", include_jump=True)
    assert rot["velocity"] > 0.0


def test_plausibility_masked_values_are_not_counted() -> None:
    """A step above max_delta is taken for an axis-angle wrap: left out of share and total."""
    n, s, t, j = 1, 3, 4, 2
    src = np.zeros((n, s, j, 3))
    seq = np.zeros((n, t, j, 3))
    seq[:, :, 0, 0] = 5.0  # > max_delta: not counted
    seq[:, :, 1, 0] = 1.0  # outside the bounds: counted
    out = metrics.plausibility(src, seq, wide_bounds(j, 0.5, 100.0), include_jump=True)
    assert out["velocity"] == pytest.approx(1 / (t * j * 3 - 1))


def test_plausibility_leaves_out_channels_that_never_move_in_training() -> None:
    """lo == hi (a channel constant in the training data): not counted, even when it moves."""
    n, s, t, j = 1, 3, 4, 2
    src = np.zeros((n, s, j, 3))
    seq = np.zeros((n, t, j, 3))
    seq[:, :, 0, 0] = np.arange(1, t + 1) * 0.01  # moves where training never moved
    seq[:, :, 1, 1] = np.arange(1, t + 1) * 1.0  # fast, outside the (non-degenerate) bounds
    bounds = wide_bounds(j, 0.5, 100.0)
    for key in ("velocity", "acceleration"):
        lo, hi = bounds[key]
        lo[0, 0] = hi[0, 0] = 0.0
    out = metrics.plausibility(src, seq, bounds, include_jump=True)
    assert out["velocity"] == pytest.approx(t / (t * (j * 3 - 1)))  # joint 1's t velocities
    assert out["acceleration"] == 0.0


def test_plausibility_jump_is_the_angle_put_in() -> None:
    rng = np.random.default_rng(12)
    n, j = 5, 4
    base = Rotation.random(n * j, random_state=rng)
    angles = rng.uniform(0.1, 3.0, size=n * j)
    axes = rng.normal(size=(n * j, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    turned = base * Rotation.from_rotvec(axes * angles[:, None])
    src = np.repeat(base.as_rotvec().reshape(n, 1, j, 3), 2, axis=1)  # (n, 2, j, 3)
    seq = turned.as_rotvec().reshape(n, 1, j, 3)
    out = metrics.plausibility(src, seq, wide_bounds(j, 10.0, 10.0))
    assert out["jump"] == pytest.approx(angles.mean(), abs=TOL)


def test_plausibility_rejects_bad_input() -> None:
    src, seq = np.zeros((2, 1, 3, 3)), np.zeros((2, 4, 3, 3))
    with pytest.raises(ValueError, match="at least 2"):
        metrics.plausibility(src, seq, wide_bounds(3, 1, 1), include_jump=True)
    with pytest.raises(ValueError, match="acceleration"):
        metrics.plausibility(src, seq, {"velocity": wide_bounds(3, 1, 1)["velocity"]}, include_jump=False)
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        metrics.plausibility(src, seq, wide_bounds(2, 1, 1), include_jump=False)
