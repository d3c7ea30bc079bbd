"""The benchmark protocols' metric building blocks: the SRNN Euler convention, the per-frame Euler
L2 error, the protocols' forward-kinematics skeletons and the per-frame MPJPE.

The references here are direct transcriptions of the prose in protocols.md (§0.3, §0.4, §1, §3,
§4) in numpy, written independently of the implementation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from motionpred import metrics
from motionpred import rotations as rot
from motionpred.formats import expmap as expmap_format
from motionpred.formats import skeletons as format_skeletons
from motionpred.protocols import skeletons as psk

# float32 epsilon, the epsilon of the numpy reference's Rodrigues formula (§0.3)
NUMPY_RODRIGUES_EPS = np.finfo(np.float32).eps


# --- §0.3 transcribed as numpy references -----------------------------------------------------

def ref_expmap_to_rotmat(r: np.ndarray, eps: float = NUMPY_RODRIGUES_EPS) -> np.ndarray:
    """§0.3 Rodrigues: k = r / (theta + eps), R = I + sin(theta) K + (1 - cos(theta)) K^2.
    eps=0 is the exact formula (the zero rotation then gives I)."""
    theta = np.linalg.norm(r)
    k = r / (theta + eps) if theta + eps > 0 else np.zeros(3)
    big_k = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * big_k + (1 - np.cos(theta)) * big_k @ big_k


def ref_rotmat_to_euler(r: np.ndarray) -> np.ndarray:
    """§0.3 RotMat2Euler, special cases included, one matrix at a time."""
    if r[0, 2] == 1 or r[0, 2] == -1:
        e3 = 0.0
        delta = np.arctan2(r[0, 1], r[0, 2])
        if r[0, 2] == -1:
            e2, e1 = np.pi / 2, delta
        else:
            e2, e1 = -np.pi / 2, delta
    else:
        e2 = -np.arcsin(r[0, 2])
        c = np.cos(e2)
        e1 = np.arctan2(r[1, 2] / c, r[2, 2] / c)
        e3 = np.arctan2(r[0, 1] / c, r[0, 0] / c)
    return np.array([e1, e2, e3])


def ref_expmap_rows_to_euler(rows: np.ndarray, eps: float = NUMPY_RODRIGUES_EPS) -> np.ndarray:
    """(..., 3K) exp-map channels -> (..., 3K) Euler channels, every triplet converted."""
    flat = rows.reshape(-1, 3)
    out = np.stack([ref_rotmat_to_euler(ref_expmap_to_rotmat(t, eps)) for t in flat])
    return out.reshape(rows.shape)


def random_rotmats(n: int, seed: int = 0) -> np.ndarray:
    return Rotation.random(n, random_state=seed).as_matrix()


# --- 1. the SRNN Euler convention ---------------------------------------------------------------

def test_srnn_euler_matches_the_transcribed_reference_on_random_rotations():
    mats = random_rotmats(500)
    ours = rot.rotmat_to_euler_srnn(torch.from_numpy(mats)).numpy()
    ref = np.stack([ref_rotmat_to_euler(m) for m in mats])
    np.testing.assert_allclose(ours, ref, atol=1e-10)


def test_srnn_euler_is_extrinsic_xyz_of_the_transpose_as_scipy_reads_it():
    mats = random_rotmats(200, seed=1)
    ours = rot.rotmat_to_euler_srnn(torch.from_numpy(mats)).numpy()
    scipy_xyz = Rotation.from_matrix(np.swapaxes(mats, -1, -2)).as_euler("xyz")
    np.testing.assert_allclose(ours, scipy_xyz, atol=1e-10)
    # and the decomposition holds: R^T = Rz(E3) Ry(E2) Rx(E1), i.e. R = Rx(-E1) Ry(-E2) Rz(-E3)
    rebuilt = rot.euler_to_rotmat(-torch.from_numpy(ours), "XYZ").numpy()
    np.testing.assert_allclose(rebuilt, mats, atol=1e-10)


@pytest.mark.parametrize("r02", [1.0, -1.0])
@pytest.mark.parametrize("angle", [0.0, 0.3, -2.0, np.pi])
def test_srnn_euler_special_cases_follow_the_reference(r02, angle):
    # R[0, 2] = +-1 exactly: a rotation about y by -+pi/2 composed with one about x
    base = np.array([[0.0, 0.0, r02], [0.0, 1.0, 0.0], [-r02, 0.0, 0.0]])
    c, s = np.cos(angle), np.sin(angle)
    mat = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]]) @ base  # row 0 stays (0, 0, r02)
    assert mat[0, 2] == r02
    ours = rot.rotmat_to_euler_srnn(torch.from_numpy(mat)).numpy()
    np.testing.assert_array_equal(ours, ref_rotmat_to_euler(mat))
    assert ours[2] == 0.0 and ours[1] == (np.pi / 2 if r02 < 0 else -np.pi / 2)


def test_srnn_euler_negative_zero_gives_minus_pi_as_numpy_does():
    mat = np.array([[0.0, -0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    ours = rot.rotmat_to_euler_srnn(torch.from_numpy(mat)).numpy()
    np.testing.assert_array_equal(ours, ref_rotmat_to_euler(mat))


def test_srnn_euler_past_one_is_the_special_case_not_nan():
    mat = np.eye(3)[[2, 1, 0]] * np.array([1.0, 1.0, -1.0])[:, None]  # R[0, 2] = 1
    mat[0, 2] = 1.0 + 1e-7
    out = rot.rotmat_to_euler_srnn(torch.from_numpy(mat)).numpy()
    assert np.isfinite(out).all() and out[1] == -np.pi / 2


def test_srnn_euler_any_batch_shape_and_batched_equals_single():
    mats = torch.from_numpy(random_rotmats(24, seed=2)).reshape(2, 3, 4, 3, 3)
    batched = rot.rotmat_to_euler_srnn(mats)
    assert batched.shape == (2, 3, 4, 3)
    single = rot.rotmat_to_euler_srnn(mats[1, 2, 3])
    torch.testing.assert_close(batched[1, 2, 3], single)
    with pytest.raises(ValueError, match="rotmat_to_euler_srnn"):
        rot.rotmat_to_euler_srnn(torch.zeros(3, 4))


def test_srnn_euler_gradcheck_and_float32():
    aa = torch.tensor([[0.3, -0.2, 0.5], [1.0, 0.4, -0.7]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a: rot.rotmat_to_euler_srnn(rot.aa_to_rotmat(a)), (aa,))
    out32 = rot.rotmat_to_euler_srnn(rot.aa_to_rotmat(aa.detach().float()))
    assert out32.dtype == torch.float32


def test_expmap_to_srnn_euler_matches_the_reference_with_its_epsilon():
    rng = np.random.default_rng(3)
    rows = rng.normal(scale=1.0, size=(4, 5, 99))
    rows[0, 0, 3:6] = 0.0  # the zero rotation, where k = r / (theta + eps) matters most
    rows[0, 1, 6:9] = 1e-7
    ours = metrics.expmap_to_euler_srnn(rows)
    np.testing.assert_allclose(ours, ref_expmap_rows_to_euler(rows, eps=0.0), atol=1e-9)
    # the reference's eps moves R by ~1e-7, the angles by up to ~1e-5 near gimbal lock: far
    # below the 3 decimals the tables print
    np.testing.assert_allclose(ours, ref_expmap_rows_to_euler(rows), atol=1e-4)


# --- 2. the per-frame Euler L2 error -------------------------------------------------------------

H36M_COLUMNS = 99
CMU_COLUMNS = 117


def random_rows(shape: tuple[int, ...], seed: int = 0, scale: float = 0.5) -> np.ndarray:
    return np.random.default_rng(seed).normal(scale=scale, size=shape)


@pytest.mark.parametrize("columns", [H36M_COLUMNS, CMU_COLUMNS])
@pytest.mark.parametrize("channels", metrics.EULER_L2_CHANNELS)
def test_euler_l2_is_zero_at_the_ground_truth(columns, channels):
    gt = random_rows((3, 10, columns))
    err = metrics.euler_l2_error(gt, gt.copy(), channels=channels)
    assert err.per_window.shape == (3, 10) and err.mean.shape == (10,)
    np.testing.assert_array_equal(err.per_window, 0.0)


@pytest.mark.parametrize("channels", metrics.EULER_L2_CHANNELS)
def test_euler_l2_ignores_the_global_channels(channels):
    gt = random_rows((2, 6, H36M_COLUMNS), seed=1)
    pred = gt + random_rows(gt.shape, seed=2, scale=0.1)
    base = metrics.euler_l2_error(pred, gt, channels=channels).per_window
    pred2, gt2 = pred.copy(), gt.copy()
    pred2[..., :6] = random_rows((2, 6, 6), seed=3, scale=3.0)
    gt2[..., :6] = random_rows((2, 6, 6), seed=4, scale=3.0)
    np.testing.assert_array_equal(metrics.euler_l2_error(pred2, gt2, channels=channels).per_window, base)


def test_euler_l2_of_known_rotations():
    # joint 4 turned by a about z, joint 9 by b about x, everything else the zero rotation:
    # SRNN Euler of R_z(a) is (0, 0, -a) and of R_x(b) is (-b, 0, 0), so the error is sqrt(a^2 + b^2)
    a, b = 0.3, -0.4
    gt = np.zeros((1, 4, H36M_COLUMNS))
    pred = gt.copy()
    pred[0, :, 3 + 3 * 4 + 2] = a
    pred[0, :, 3 + 3 * 9 + 0] = b
    err = metrics.euler_l2_error(pred, gt)
    np.testing.assert_allclose(err.per_window, np.hypot(a, b), atol=1e-12)
    np.testing.assert_allclose(metrics.expmap_to_euler_srnn(pred[0, 0, 15:18]), [0, 0, -a], atol=1e-12)
    # per frame, not cumulative: a frame-dependent error stays at each frame
    pred[0, :, 3 + 3 * 9] = b * np.arange(1, 5)
    err = metrics.euler_l2_error(pred, gt)
    np.testing.assert_allclose(err.mean, np.hypot(a, b * np.arange(1, 5)), atol=1e-12)


def test_euler_l2_gt_std_keeps_only_channels_that_move_in_each_window():
    # window 0: the ground truth moves joint 2 about x; window 1: it stays still.
    # The prediction is off by 0.2 about z on joint 5 (still in the GT) and by 0.1 on joint 2's x.
    frames = 5
    gt = np.zeros((2, frames, H36M_COLUMNS))
    gt[0, :, 3 + 3 * 2] = np.linspace(0.0, 0.5, frames)
    pred = gt.copy()
    pred[:, :, 3 + 3 * 2] += 0.1
    pred[:, :, 3 + 3 * 5 + 2] = 0.2
    all_ch = metrics.euler_l2_error(pred, gt, channels="all").per_window
    np.testing.assert_allclose(all_ch, np.hypot(0.1, 0.2), atol=1e-12)
    moving = metrics.euler_l2_error(pred, gt, channels="gt_std").per_window
    np.testing.assert_allclose(moving[0], 0.1, atol=1e-12)  # joint 5 is still in the GT: not counted
    np.testing.assert_allclose(moving[1], 0.0, atol=1e-12)  # nothing moves in window 1
    np.testing.assert_allclose(metrics.euler_l2_error(pred, gt, "gt_std").mean, moving.mean(axis=0))


def test_euler_l2_matches_the_transcribed_metric():
    # §1 LTD/HisRep: zero columns 0-5 of both, convert every triplet, L2 over all channels
    gt = random_rows((3, 7, CMU_COLUMNS), seed=5)
    pred = gt + random_rows(gt.shape, seed=6, scale=0.2)
    p, g = pred.copy(), gt.copy()
    p[..., :6] = 0
    g[..., :6] = 0
    pe, ge = ref_expmap_rows_to_euler(p, eps=0.0), ref_expmap_rows_to_euler(g, eps=0.0)
    ref = np.sqrt(((pe - ge) ** 2).sum(-1))
    np.testing.assert_allclose(metrics.euler_l2_error(pred, gt).per_window, ref, atol=1e-9)
    used = np.std(ge, axis=1, keepdims=True) > 1e-4
    ref_std = np.sqrt((np.where(used, (pe - ge) ** 2, 0)).sum(-1))
    np.testing.assert_allclose(metrics.euler_l2_error(pred, gt, "gt_std").per_window, ref_std, atol=1e-9)


def test_fill_from_ground_truth_channels_and_joints():
    gt = random_rows((2, 3, 12), seed=7)
    pred = random_rows((2, 3, 12), seed=8)
    filled = metrics.fill_from_ground_truth(pred, gt, [4, 5, 9])
    np.testing.assert_array_equal(filled[..., [4, 5, 9]], pred[..., [4, 5, 9]])
    others = [c for c in range(12) if c not in (4, 5, 9)]
    np.testing.assert_array_equal(filled[..., others], gt[..., others])
    np.testing.assert_array_equal(metrics.fill_from_ground_truth(pred[..., [4, 5, 9]], gt, [4, 5, 9]), filled)
    # joints: (B, T, J, 3) along axis -2
    gt_j, pred_j = gt.reshape(2, 3, 4, 3), pred.reshape(2, 3, 4, 3)
    filled_j = metrics.fill_from_ground_truth(pred_j[:, :, [1, 3]], gt_j, [1, 3], axis=-2)
    np.testing.assert_array_equal(filled_j[:, :, [1, 3]], pred_j[:, :, [1, 3]])
    np.testing.assert_array_equal(filled_j[:, :, [0, 2]], gt_j[:, :, [0, 2]])
    with pytest.raises(ValueError, match="fill_from_ground_truth: pred must be"):
        metrics.fill_from_ground_truth(pred[..., :5], gt, [4, 5, 9])
    with pytest.raises(ValueError, match="unknown channels 'bogus'; known: all, gt_std"):
        metrics.euler_l2_error(gt[..., :9], gt[..., :9], channels="bogus")


# --- 3. the protocols' forward-kinematics skeletons ---------------------------------------------

def rest_positions(parents, offsets) -> np.ndarray:
    out = np.zeros((len(parents), 3))
    for j, p in enumerate(parents):
        out[j] = offsets[j] + (out[p] if p >= 0 else 0)
    return out


def ref_row_vector_fk(rows: np.ndarray, parents, offsets) -> np.ndarray:
    """§0.4 transcribed: row-vector recursion, joints whose parent is 0 get neither the root
    rotation nor translation, x_0 = offset_0. rows: (3 + 3J,) -> (J, 3)."""
    num_joints = len(parents)
    pos = np.zeros((num_joints, 3))
    rots = [None] * num_joints
    pos[0] = offsets[0]
    rots[0] = ref_expmap_to_rotmat(rows[3:6], eps=0.0)
    for i in range(1, num_joints):
        r = ref_expmap_to_rotmat(rows[3 + 3 * i: 6 + 3 * i], eps=0.0)
        p = parents[i]
        if p > 0:
            rots[i] = r @ rots[p]
            pos[i] = offsets[i] @ rots[p] + pos[p]
        else:
            rots[i] = r
            pos[i] = offsets[i]
    return pos


def ref_smpl_chain(aa: np.ndarray, parents, rest_joints) -> np.ndarray:
    """§4 transcribed: root rotation zeroed, G_0 = [R_0 | J_0], G_i = G_p [R_i | J_i - J_p]."""
    aa = aa.copy()
    aa[0] = 0.0
    num_joints = len(parents)
    g = [None] * num_joints
    for i in range(num_joints):
        t = np.eye(4)
        t[:3, :3] = Rotation.from_rotvec(aa[i]).as_matrix()
        t[:3, 3] = rest_joints[i] - (rest_joints[parents[i]] if i > 0 else 0)
        g[i] = t if i == 0 else g[parents[i]] @ t
    return np.stack([m[:3, 3] for m in g])


@pytest.mark.parametrize("make, table", [
    (psk.h36m_skeleton, np.array(psk.H36M_OFFSETS_MM)),
    (psk.cmu_skeleton, 70.0 * np.array(psk.CMU_OFFSETS_UNSCALED)),
])
def test_zero_pose_gives_the_rest_positions(make, table):
    skel = make()
    rows = np.zeros((2, 3 + 3 * skel.num_joints))
    pos = psk.expmap_rows_to_positions(rows, skel)
    np.testing.assert_allclose(pos, np.broadcast_to(rest_positions(skel.parents, table), pos.shape), atol=1e-9)


def test_amass_zero_pose_gives_the_mean_shape_joints_in_mm():
    pos = psk.smplh_poses_to_positions(np.zeros((3, 156)))
    assert pos.shape == (3, 22, 3)
    np.testing.assert_allclose(pos[1], 1000.0 * np.array(psk.AMASS_REST_JOINTS_M), atol=1e-9)


@pytest.mark.parametrize("make", [psk.h36m_skeleton, psk.cmu_skeleton])
def test_benchmark_fk_matches_the_transcribed_recursion(make):
    skel = make()
    rows = random_rows((4, 3 + 3 * skel.num_joints), seed=9, scale=0.8)
    ours = psk.expmap_rows_to_positions(rows, skel)
    ref = np.stack([ref_row_vector_fk(r, skel.parents, skel.offsets) for r in rows])
    np.testing.assert_allclose(ours, ref, atol=1e-9)


def test_amass_fk_matches_the_transcribed_smpl_chain():
    poses = random_rows((3, 52, 3), seed=10, scale=0.6)
    ours = psk.smplh_poses_to_positions(poses)
    rest = 1000.0 * np.array(psk.AMASS_REST_JOINTS_M)
    ref = np.stack([ref_smpl_chain(p[:22], psk.AMASS_PARENTS, rest) for p in poses])
    np.testing.assert_allclose(ours, ref, atol=1e-9)
    np.testing.assert_allclose(psk.smplh_poses_to_positions(poses.reshape(3, 156)), ours)


def test_h36m_static_joints_are_the_values_protocols_md_gives():
    # §0.4 (iii): joints 0, 1, 6, 11 are (0,0,0), (-132.95,0,0), (132.95,0,0), (0,0.1,0) whatever the
    # pose, root rotation and translation included
    rows = random_rows((5, 99), seed=11, scale=1.5)
    pos = psk.expmap_rows_to_positions(rows, psk.h36m_skeleton())
    want = np.array([[0, 0, 0], [-132.95, 0, 0], [132.95, 0, 0], [0, 0.1, 0]])
    np.testing.assert_allclose(pos[:, [0, 1, 6, 11]], np.broadcast_to(want, (5, 4, 3)), atol=5e-3)
    assert list(psk.H36M_JOINTS.gt_copied) == [0, 1, 6, 11]


@pytest.mark.parametrize("make, joints", [(psk.h36m_skeleton, psk.H36M_JOINTS),
                                          (psk.cmu_skeleton, psk.CMU_JOINTS)])
def test_root_rotation_and_translation_do_not_move_any_joint(make, joints):
    skel = make()
    rows = random_rows((3, 3 + 3 * skel.num_joints), seed=12)
    moved = rows.copy()
    moved[:, :6] = random_rows((3, 6), seed=13, scale=2.0)
    np.testing.assert_allclose(psk.expmap_rows_to_positions(moved, skel),
                               psk.expmap_rows_to_positions(rows, skel), atol=1e-12)
    # and the duplicated joints sit exactly on their sources in any pose (zero-length bones or
    # equal offsets from one parent), which is why the benchmarks copy them
    pos = psk.expmap_rows_to_positions(rows, skel)
    np.testing.assert_allclose(pos[:, list(joints.duplicate_targets)],
                               pos[:, list(joints.duplicate_sources)], atol=1e-9)


def test_joint_sets_are_the_ones_protocols_md_lists():
    h = psk.H36M_JOINTS
    ignored = {0, 1, 6, 11, 16, 20, 23, 24, 28, 31}
    assert set(h.used) == set(range(32)) - ignored and len(h.used) == 22
    assert set(h.gt_copied) | set(h.duplicate_targets) == ignored
    # §0.4's column form of the 66 dims
    spans = [(6, 17), (21, 32), (36, 47), (51, 59), (63, 68), (75, 83), (87, 92)]
    assert list(h.used_dims) == [c for lo, hi in spans for c in range(lo, hi + 1)]
    c = psk.CMU_JOINTS
    cmu_ignored = {0, 1, 2, 7, 8, 13, 16, 20, 24, 27, 29, 33, 36}
    assert set(c.used) == set(range(38)) - cmu_ignored and len(c.used_dims) == 75
    assert set(c.gt_copied) | set(c.duplicate_targets) == cmu_ignored
    a = psk.AMASS_JOINTS
    assert a.scored == tuple(range(4, 22)) and len(a.used_dims) == 54


def test_tables_agree_with_the_format_skeletons():
    np.testing.assert_array_equal(psk.h36m_skeleton().offsets, np.array(format_skeletons.H36M_EXPMAP_OFFSETS))
    assert psk.H36M_PARENTS == format_skeletons.H36M_EXPMAP_PARENTS
    assert psk.CMU_PARENTS == format_skeletons.CMU_EXPMAP_PARENTS
    # the reference's 5-decimal table x 70 against the 4-decimal file table
    np.testing.assert_allclose(psk.cmu_skeleton().offsets, np.array(format_skeletons.CMU_EXPMAP_OFFSETS), atol=4e-4)
    assert psk.AMASS_PARENTS == format_skeletons.SMPL_PARENTS[:22]


def test_cmu_table_is_the_data_sets_skeleton_json(cmu_expmap_dir):
    table = json.loads((cmu_expmap_dir / "skeleton.json").read_text())
    assert tuple(table["parents"]) == psk.CMU_PARENTS
    np.testing.assert_allclose(psk.cmu_skeleton().offsets, np.array(table["offsets"]), atol=4e-4)


def test_fk_of_real_cmu_frames_keeps_the_bone_lengths(cmu_expmap_dir):
    rows = np.loadtxt(cmu_expmap_dir / "test" / "walking" / "walking_1.txt", delimiter=",")[::2][:200]
    assert rows.shape[1] == CMU_COLUMNS
    skel = psk.cmu_skeleton()
    pos = psk.expmap_rows_to_positions(rows, skel)  # (T, 38, 3)
    parents = skel.parents
    bones = np.linalg.norm(pos[:, 1:] - pos[:, parents[1:]], axis=-1)  # (T, 37)
    np.testing.assert_allclose(bones, np.broadcast_to(np.linalg.norm(skel.offsets[1:], axis=-1), bones.shape),
                               atol=1e-9)
    assert pos[:, 1:].std(axis=0).max() > 10.0  # the frames do move the body


# --- 4. MPJPE per frame ---------------------------------------------------------------------------

def test_mpjpe_is_zero_at_the_ground_truth_and_known_for_one_moved_joint():
    gt = random_rows((2, 4, 32, 3), seed=14, scale=100.0)
    err = metrics.mpjpe_per_frame(gt, gt.copy())
    assert err.per_window.shape == (2, 4) and err.mean.shape == (4,)
    np.testing.assert_array_equal(err.per_window, 0.0)
    pred = gt.copy()
    pred[1, 2, 7] += [3.0, 4.0, 0.0]  # 5 mm on one of 32 joints, in one frame of one window
    err = metrics.mpjpe_per_frame(pred, gt)
    want = np.zeros((2, 4))
    want[1, 2] = 5.0 / 32
    np.testing.assert_allclose(err.per_window, want, atol=1e-12)
    np.testing.assert_allclose(err.mean, want.mean(axis=0), atol=1e-12)
    # AMASS-style subset: the mean over the scored joints only
    np.testing.assert_allclose(metrics.mpjpe_per_frame(pred, gt, joints=range(4, 22)).per_window[1, 2], 5.0 / 18)
    np.testing.assert_array_equal(metrics.mpjpe_per_frame(pred, gt, joints=range(8, 22)).per_window, 0.0)


@pytest.mark.parametrize("make, joints", [(psk.h36m_skeleton, psk.H36M_JOINTS),
                                          (psk.cmu_skeleton, psk.CMU_JOINTS)])
def test_gt_filled_prediction_from_the_used_joints_is_exact(make, joints):
    skel = make()
    gt = psk.expmap_rows_to_positions(random_rows((2, 5, 3 + 3 * skel.num_joints), seed=15), skel)
    used_only = gt[:, :, list(joints.used)]  # what a model predicting perfectly outputs
    filled = metrics.fill_from_ground_truth(used_only, gt, joints.used, axis=-2)
    filled = metrics.copy_joints(filled, joints.duplicate_targets, joints.duplicate_sources)
    np.testing.assert_array_equal(metrics.mpjpe_per_frame(filled, gt).per_window, 0.0)
    # an error on the used joints is diluted by the joints that are exact: the all-joint mean
    # (what the tables report) is smaller than the used-joint mean
    noisy = used_only + 10.0
    filled = metrics.copy_joints(metrics.fill_from_ground_truth(noisy, gt, joints.used, axis=-2),
                                 joints.duplicate_targets, joints.duplicate_sources)
    all_joints = metrics.mpjpe_per_frame(filled, gt).mean
    used = metrics.mpjpe_per_frame(filled, gt, joints=joints.used).mean
    np.testing.assert_allclose(used, 10.0 * np.sqrt(3), atol=1e-9)
    dup_of_used = sum(s in joints.used for s in joints.duplicate_sources)
    np.testing.assert_allclose(all_joints, used * (len(joints.used) + dup_of_used) / skel.num_joints, atol=1e-9)


def test_fill_rules_agree_with_the_protocol_modules():
    # the protocol modules list the same joint sets for describing a protocol; they must not drift
    from motionpred.protocols import amass, cmu_li, h36m

    for module, rule in ((h36m, psk.H36M_JOINTS), (cmu_li, psk.CMU_JOINTS)):
        assert module.PREDICTED_JOINTS == rule.used
        assert module.STATIC_JOINTS == rule.gt_copied
        assert module.DUPLICATE_JOINTS == rule.duplicate_targets
        assert module.DUPLICATE_SOURCES == rule.duplicate_sources
    assert cmu_li.SKELETON_SCALE == psk.CMU_OFFSET_SCALE
    assert amass.SCORED_JOINTS == psk.AMASS_JOINTS.scored
