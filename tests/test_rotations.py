"""Rotations agree with scipy to 1e-6 in float64, round-trip, and have correct, finite gradients."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation, Slerp

from motionpred import rotations as rot

TOL = 1e-6
TAIT_BRYAN = ["".join(p) for p in itertools.permutations("XYZ")]


def random_aa(n: int, seed: int = 0) -> np.ndarray:
    """Random rotation vectors covering the whole ball, plus angles within 1e-6 of 0 and of pi."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0, np.pi, size=n)
    near = rng.uniform(0, 1e-6, size=n // 4)
    angles[: n // 4] = near  # near 0
    angles[n // 4: n // 2] = np.pi - near  # near pi
    angles[n // 2] = 0.0
    return axes * angles[:, None]


def as_t(x: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(x, dtype=torch.float64)


def assert_close(actual: torch.Tensor | np.ndarray, expected: np.ndarray, tol: float = TOL) -> None:
    actual = actual.detach().numpy() if isinstance(actual, torch.Tensor) else actual
    err = np.abs(actual - expected).max()
    assert err <= tol, f"max abs error {err:.3e} > {tol:.1e}"


def same_aa(a: np.ndarray, b: np.ndarray, tol: float = TOL) -> None:
    """Equal rotation vectors, allowing the one ambiguity: at angle pi, aa and -aa are the same."""
    diff = np.abs(a - b).max(-1)
    flipped = np.abs(a + b).max(-1)
    near_pi = np.linalg.norm(b, axis=-1) > np.pi - 1e-5
    ok = (diff <= tol) | (near_pi & (flipped <= tol))
    assert ok.all(), f"{(~ok).sum()} rotation vectors differ; worst {diff[~ok].max():.3e}"


AA = random_aa(400)


def test_aa_to_rotmat_matches_scipy():
    assert_close(rot.aa_to_rotmat(as_t(AA)), Rotation.from_rotvec(AA).as_matrix())


def test_rotmat_to_aa_matches_scipy():
    mats = Rotation.from_rotvec(AA).as_matrix()
    same_aa(rot.rotmat_to_aa(as_t(mats)).numpy(), Rotation.from_matrix(mats).as_rotvec())


def test_quaternions_match_scipy_up_to_sign():
    quat = rot.aa_to_quat(as_t(AA)).numpy()
    ref = Rotation.from_rotvec(AA).as_quat()  # scipy is also (x, y, z, w)
    sign = np.sign((quat * ref).sum(-1, keepdims=True))
    assert_close(quat, ref * sign)
    assert_close(rot.quat_to_rotmat(as_t(ref)), Rotation.from_quat(ref).as_matrix())
    mats = Rotation.from_rotvec(AA).as_matrix()
    from_mat = rot.rotmat_to_quat(as_t(mats)).numpy()
    sign = np.sign((from_mat * ref).sum(-1, keepdims=True))
    assert_close(from_mat, ref * sign)
    assert (from_mat[:, 3] >= 0).all()
    same_aa(rot.quat_to_aa(as_t(ref)).numpy(), Rotation.from_quat(ref).as_rotvec())


def test_quat_sign_does_not_matter():
    q = Rotation.from_rotvec(AA).as_quat()
    assert_close(rot.quat_to_rotmat(as_t(-q)), rot.quat_to_rotmat(as_t(q)).numpy())
    same_aa(rot.quat_to_aa(as_t(-q)).numpy(), rot.quat_to_aa(as_t(q)).numpy())


@pytest.mark.parametrize("order", TAIT_BRYAN + [o.lower() for o in TAIT_BRYAN])
def test_euler_matches_scipy(order):
    mats = Rotation.from_rotvec(AA).as_matrix()
    ref = Rotation.from_matrix(mats).as_euler(order)
    ours = rot.rotmat_to_euler(as_t(mats), order).numpy()
    assert_close(ours, ref)
    assert_close(rot.euler_to_rotmat(as_t(ref), order), Rotation.from_euler(order, ref).as_matrix())


@pytest.mark.parametrize("order", ["XYX", "ZXZ", "zyz"])
def test_proper_euler_to_rotmat_matches_scipy(order):
    angles = np.random.default_rng(1).uniform(-np.pi, np.pi, size=(50, 3))
    assert_close(rot.euler_to_rotmat(as_t(angles), order), Rotation.from_euler(order, angles).as_matrix())


def test_bad_euler_order_raises():
    with pytest.raises(ValueError, match="Euler order"):
        rot.euler_to_rotmat(torch.zeros(3), "XyZ")
    with pytest.raises(ValueError, match="Tait-Bryan"):
        rot.rotmat_to_euler(torch.eye(3), "ZXZ")


def test_sixd_round_trip_and_gram_schmidt():
    mats = as_t(Rotation.from_rotvec(AA).as_matrix())
    assert_close(rot.sixd_to_rotmat(rot.rotmat_to_sixd(mats)), mats.numpy())
    # a perturbed 6D vector still maps to a proper rotation
    noisy = rot.rotmat_to_sixd(mats) + 0.1 * torch.randn(len(AA), 6, dtype=torch.float64)
    r = rot.sixd_to_rotmat(noisy)
    assert_close(r @ r.transpose(-1, -2), np.broadcast_to(np.eye(3), r.shape))
    assert_close(torch.linalg.det(r), np.ones(len(AA)))
    same_aa(rot.sixd_to_aa(rot.aa_to_sixd(as_t(AA))).numpy(), AA)


def test_round_trips():
    t = as_t(AA)
    same_aa(rot.rotmat_to_aa(rot.aa_to_rotmat(t)).numpy(), AA)
    same_aa(rot.quat_to_aa(rot.aa_to_quat(t)).numpy(), AA)
    mats = rot.aa_to_rotmat(t)
    assert_close(rot.quat_to_rotmat(rot.rotmat_to_quat(mats)), mats.numpy())


def test_geodesic_angle_matches_scipy_magnitude():
    rng = np.random.default_rng(2)
    a = Rotation.random(300, random_state=rng)
    delta = Rotation.from_rotvec(random_aa(300, seed=3))
    b = delta * a
    ref = (b * a.inv()).magnitude()
    ours = rot.geodesic_angle(as_t(b.as_matrix()), as_t(a.as_matrix())).numpy()
    assert_close(ours, ref)


def test_relative_rotation_log_is_the_step_between_frames():
    rng = np.random.default_rng(4)
    a = Rotation.random(200, random_state=rng)
    step = random_aa(200, seed=5)
    b = a * Rotation.from_rotvec(step)  # b = a @ exp(step)
    ours = rot.relative_rotation_log(as_t(a.as_matrix()), as_t(b.as_matrix())).numpy()
    same_aa(ours, step)


def test_any_batch_shape_and_batched_equals_single():
    t = as_t(AA[:24]).reshape(2, 3, 4, 3)
    batched = rot.aa_to_rotmat(t)
    assert batched.shape == (2, 3, 4, 3, 3)
    single = rot.aa_to_rotmat(t[1, 2, 3])
    assert_close(batched[1, 2, 3], single.numpy(), tol=0.0)
    assert rot.rotmat_to_euler(batched, "XYZ").shape == (2, 3, 4, 3)
    assert rot.rotmat_to_aa(batched).shape == (2, 3, 4, 3)
    assert rot.geodesic_angle(batched, batched).shape == (2, 3, 4)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes_are_kept(dtype):
    t = torch.as_tensor(AA[:10], dtype=dtype)
    for out in (rot.aa_to_rotmat(t), rot.aa_to_quat(t), rot.rotmat_to_aa(rot.aa_to_rotmat(t)),
                rot.rotmat_to_euler(rot.aa_to_rotmat(t), "XYZ"), rot.aa_to_sixd(t)):
        assert out.dtype == dtype
    tol = 1e-5 if dtype == torch.float32 else TOL
    assert_close(rot.aa_to_rotmat(t).double(), Rotation.from_rotvec(t.double().numpy()).as_matrix(), tol)


def test_wrong_shape_raises():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        rot.aa_to_rotmat(torch.zeros(4, 2))
    with pytest.raises(ValueError, match="3, 3"):
        rot.rotmat_to_quat(torch.zeros(4, 3))


GRAD_AA = torch.tensor(random_aa(8, seed=6)[[1, 2, 5, 6, 7]] * 0.9 + 0.05, dtype=torch.float64)


@pytest.mark.parametrize("fn", [
    rot.aa_to_rotmat, rot.aa_to_quat, rot.aa_to_sixd,
    lambda aa: rot.rotmat_to_aa(rot.aa_to_rotmat(aa)),
    lambda aa: rot.rotmat_to_euler(rot.aa_to_rotmat(aa), "ZYX"),
    lambda aa: rot.sixd_to_rotmat(rot.aa_to_sixd(aa) * 1.3),
    lambda aa: rot.geodesic_angle(rot.aa_to_rotmat(aa), rot.aa_to_rotmat(aa.flip(0))),
], ids=["aa_to_rotmat", "aa_to_quat", "aa_to_sixd", "log", "euler", "sixd", "geodesic"])
def test_gradcheck(fn):
    x = GRAD_AA.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(fn, (x,), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_finite_gradients_at_zero_rotation(dtype):
    for fn in (rot.aa_to_rotmat, rot.aa_to_quat,
               lambda aa: rot.rotmat_to_aa(rot.aa_to_rotmat(aa)),
               lambda aa: rot.geodesic_angle(rot.aa_to_rotmat(aa), torch.eye(3, dtype=dtype))):
        x = torch.zeros(5, 3, dtype=dtype, requires_grad=True)
        fn(x).sum().backward()
        assert torch.isfinite(x.grad).all()
    # the log of a rotation near identity has derivative ~ identity
    x = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    jac = torch.autograd.functional.jacobian(lambda a: rot.rotmat_to_aa(rot.aa_to_rotmat(a)), x)
    assert_close(jac, np.eye(3))


# ---------------------------------------------------------------------------------------------
# numpy / scipy twins: scipy is the reference; batched == single bit for bit

PROPER = ["XYX", "ZXZ", "YZY", "xyx", "zxz", "yzy"]
RNG = np.random.default_rng(11)
EULER = RNG.uniform(-np.pi, np.pi, size=(4, 50, 3))  # any leading shape


def quat_matrices(quat: np.ndarray) -> np.ndarray:
    """(..., 4) (x, y, z, w) -> (..., 3, 3) with scipy."""
    return Rotation.from_quat(quat.reshape(-1, 4)).as_matrix().reshape(quat.shape[:-1] + (3, 3))


def sequence_reference(angles: np.ndarray, order: str) -> np.ndarray:
    """(M, n) angles about the axes of `order`, composed one elementary rotation at a time with
    scipy: intrinsic R = R_1 ... R_n, extrinsic R = R_n ... R_1. -> (M, 3, 3)."""
    out = Rotation.identity(len(angles))
    for i, axis in enumerate(order):
        step = Rotation.from_euler(axis.lower(), angles[:, i:i + 1])  # (M, 1): M rotations
        out = out * step if order.isupper() else step * out
    return out.as_matrix()


@pytest.mark.parametrize("order", TAIT_BRYAN + [o.lower() for o in TAIT_BRYAN] + PROPER)
def test_euler_to_quat_np_matches_scipy(order):
    quat = rot.euler_to_quat_np(EULER, order)
    assert quat.shape == (4, 50, 4)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-15)
    reference = Rotation.from_euler(order, EULER.reshape(-1, 3)).as_matrix().reshape(4, 50, 3, 3)
    np.testing.assert_allclose(quat_matrices(quat), reference, atol=1e-14)


@pytest.mark.parametrize("order", ["X", "z", "YX", "zx", "ZZ", "XYZX", "xzxz", "YYY"])
def test_euler_to_quat_np_takes_any_sequence(order):
    # BVH joints with one or two rotation channels, or repeated ones, which from_euler refuses
    angles = RNG.uniform(-np.pi, np.pi, size=(30, len(order)))
    quat = rot.euler_to_quat_np(angles, order)
    np.testing.assert_allclose(quat_matrices(quat), sequence_reference(angles, order), atol=1e-14)


def test_extrinsic_is_the_reversed_intrinsic_sequence_exactly():
    for order in ("xyz", "zxy", "xzx"):
        np.testing.assert_array_equal(rot.euler_to_quat_np(EULER, order),
                                      rot.euler_to_quat_np(EULER[..., ::-1], order[::-1].upper()))


def test_euler_to_quat_np_rejects_bad_orders_and_shapes():
    for order in ("", "XyZ", "XWZ", "x y"):
        with pytest.raises(ValueError, match="Euler order"):
            rot.euler_to_quat_np(np.zeros(3), order)
    with pytest.raises(ValueError, match=r"needs \(\.\.\., 2\) angles"):
        rot.euler_to_quat_np(np.zeros((5, 3)), "XY")


def test_quat_to_aa_np_matches_scipy_and_torch():
    # the awkward angles: zero, tiny, exactly pi, w < 0 (the same rotation as -q), unnormalised
    special = np.array([[0, 0, 0, 1], [1e-12, 0, 0, 1], [0, 1, 0, 0], [0.6, 0, 0.8, 0],
                        [-0.1, 0.2, 0.3, -0.9], [0, 0, 3, 4]], dtype=float)
    quats = np.concatenate([special, Rotation.from_rotvec(AA).as_quat()])
    aa = rot.quat_to_aa_np(quats)
    assert np.linalg.norm(aa, axis=-1).max() <= np.pi + 1e-12
    np.testing.assert_allclose(Rotation.from_rotvec(aa).as_matrix(), Rotation.from_quat(quats).as_matrix(),
                               atol=1e-14)
    np.testing.assert_allclose(aa[1], [2e-12, 0, 0], rtol=1e-9)
    same_aa(aa, Rotation.from_quat(quats).as_rotvec(), tol=1e-12)
    same_aa(rot.quat_to_aa_np(-quats), aa, tol=1e-12)  # q and -q are one rotation
    same_aa(aa, rot.quat_to_aa(as_t(quats)).numpy(), tol=1e-9)


def test_quat_multiply_np_matches_scipy_and_broadcasts():
    p = Rotation.random(60, random_state=2).as_quat()
    q = Rotation.random(60, random_state=3).as_quat()
    product = rot.quat_multiply_np(p, q)
    reference = (Rotation.from_quat(p) * Rotation.from_quat(q)).as_quat()
    sign = np.sign((product * reference).sum(-1, keepdims=True))
    np.testing.assert_allclose(product, reference * sign, atol=1e-15)
    # (1, 4) against (60, 4), and a (3, 1, 4) x (1, 60, 4) grid
    np.testing.assert_allclose(rot.quat_multiply_np(p[:1], q), rot.quat_multiply_np(np.repeat(p[:1], 60, 0), q),
                               atol=0)
    assert rot.quat_multiply_np(p[:3, None], q[None]).shape == (3, 60, 4)
    # the conjugate is the inverse
    conjugate = p * np.array([-1.0, -1.0, -1.0, 1.0])
    np.testing.assert_allclose(rot.quat_multiply_np(p, conjugate), np.tile([0, 0, 0, 1.0], (60, 1)), atol=1e-15)


MATS = Rotation.from_rotvec(AA).as_matrix()  # (400, 3, 3)


def test_scipy_backed_twins_equal_scipy_exactly():
    np.testing.assert_array_equal(rot.rotmat_to_aa_np(MATS), Rotation.from_matrix(MATS).as_rotvec())
    for order in ("XYZ", "ZYX", "xyz", "yzx"):
        np.testing.assert_array_equal(rot.rotmat_to_euler_np(MATS, order), Rotation.from_matrix(MATS).as_euler(order))
        np.testing.assert_array_equal(rot.aa_to_euler_np(AA, order), Rotation.from_rotvec(AA).as_euler(order))
    # the torch rotmat_to_euler gives the same angles on proper rotations (away from gimbal lock)
    assert_close(rot.rotmat_to_euler(as_t(MATS), "XYZ"), rot.rotmat_to_euler_np(MATS, "XYZ"))


def test_rotmat_to_euler_np_projects_like_scipy():
    # fairmotion's metric depends on it: non-orthonormal predictions are read as the nearest rotation
    noisy = MATS + np.random.default_rng(3).normal(scale=1e-2, size=MATS.shape)
    np.testing.assert_array_equal(rot.rotmat_to_euler_np(noisy, "XYZ"), Rotation.from_matrix(noisy).as_euler("XYZ"))


def test_aa_to_euler_srnn_np_is_the_torch_definition():
    ours = rot.aa_to_euler_srnn_np(AA)
    reference = rot.rotmat_to_euler_srnn(rot.aa_to_rotmat(as_t(AA))).numpy()
    np.testing.assert_array_equal(ours, reference)
    # away from R[0, 2] = +-1: the extrinsic "xyz" angles of R^T as scipy reads them
    assert_close(ours, Rotation.from_matrix(np.swapaxes(MATS, -1, -2)).as_euler("xyz"))


def test_slerp_aa_np_matches_scipy_per_joint():
    times = np.array([0.0, 0.5, 1.2, 2.0, 3.0])
    aa = random_aa(40, seed=8)[:30].reshape(5, 2, 3, 3)  # (T, 2, 3, 3): any trailing batch
    new_times = np.linspace(0.0, 3.0, 17)
    out = rot.slerp_aa_np(times, aa, new_times)
    assert out.shape == (17, 2, 3, 3)
    for i, j in itertools.product(range(2), range(3)):
        reference = Slerp(times, Rotation.from_rotvec(aa[:, i, j]))(new_times).as_rotvec()
        np.testing.assert_array_equal(out[:, i, j], reference)
    # at the sample times it returns the samples (up to aa ~ -aa at pi)
    same_aa(rot.slerp_aa_np(times, aa, times).reshape(-1, 3), aa.reshape(-1, 3), tol=1e-12)
    with pytest.raises(ValueError, match="slerp_aa_np"):
        rot.slerp_aa_np(times[:3], aa, new_times)


def test_numpy_round_trips():
    # aa -> Euler -> quaternion -> aa, and rotmat -> Euler -> quaternion -> rotmat, in every order
    for order in TAIT_BRYAN + [o.lower() for o in TAIT_BRYAN]:
        euler = rot.aa_to_euler_np(AA, order)
        same_aa(rot.quat_to_aa_np(rot.euler_to_quat_np(euler, order)), AA, tol=1e-9)
        back = quat_matrices(rot.euler_to_quat_np(rot.rotmat_to_euler_np(MATS, order), order))
        np.testing.assert_allclose(back, MATS, atol=1e-12)
    same_aa(rot.rotmat_to_aa_np(quat_matrices(rot.euler_to_quat_np(EULER, "ZYX"))),
            rot.quat_to_aa_np(rot.euler_to_quat_np(EULER, "ZYX")).reshape(4, 50, 3), tol=1e-9)


def test_numpy_twins_batched_equal_single_and_keep_shapes():
    euler = EULER[:2, :3]  # (2, 3, 3)
    aa = AA[:6].reshape(2, 3, 3)
    mats = MATS[:6].reshape(2, 3, 3, 3)
    quat = Rotation.from_rotvec(AA[:6]).as_quat().reshape(2, 3, 4)
    cases = [
        (lambda x: rot.euler_to_quat_np(x, "ZYX"), euler),
        (lambda x: rot.euler_to_quat_np(x, "xyz"), euler),
        (rot.quat_to_aa_np, quat),
        (lambda x: rot.quat_multiply_np(x, x), quat),
        (rot.rotmat_to_aa_np, mats),
        (lambda x: rot.rotmat_to_euler_np(x, "XYZ"), mats),
        (lambda x: rot.aa_to_euler_np(x, "ZYX"), aa),
        (rot.aa_to_euler_srnn_np, aa),
    ]
    for fn, x in cases:
        batched = fn(x)
        tail = 4 if batched.shape[-1] == 4 else 3
        assert batched.shape == (2, 3, tail)
        for i, j in itertools.product(range(2), range(3)):
            np.testing.assert_array_equal(batched[i, j], fn(x[i, j]))
    # an empty batch gives an empty answer, not a scipy error
    assert rot.rotmat_to_euler_np(np.zeros((0, 5, 3, 3)), "XYZ").shape == (0, 5, 3)
    assert rot.aa_to_euler_np(np.zeros((0, 3)), "ZYX").shape == (0, 3)
    assert rot.rotmat_to_aa_np(np.zeros((2, 0, 3, 3))).shape == (2, 0, 3)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        rot.rotmat_to_euler_np(np.zeros((4, 3)), "XYZ")


def test_readers_and_metrics_convert_only_through_rotations():
    """One rotation vocabulary: the readers, Motion and the metrics reach scipy's rotations only here."""
    package = Path(rot.__file__).parent
    for name in ("formats/bvh.py", "formats/asfamc.py", "formats/dip.py", "formats/amass.py",
                 "formats/npz.py", "motion.py", "metrics.py"):
        assert "scipy.spatial" not in (package / name).read_text(encoding="utf-8"), name
