"""Skeleton forward kinematics and Motion resampling."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation, Slerp

from motionpred import Motion, MotionpredError, Skeleton
from motionpred import motion as motion_module
from motionpred import rotations as rot


def chain(n: int = 4) -> Skeleton:
    """A straight chain along +x with unit bones."""
    offsets = np.zeros((n, 3))
    offsets[1:, 0] = 1.0
    return Skeleton(names=[f"j{i}" for i in range(n)], parents=[-1] + list(range(n - 1)), offsets=offsets)


def naive_fk(skel: Skeleton, aa: np.ndarray, trans: np.ndarray | None) -> np.ndarray:
    """Reference FK with scipy, one joint and one frame at a time."""
    T, J, _ = aa.shape
    out = np.zeros((T, J, 3))
    for t in range(T):
        glob = [None] * J
        for j in range(J):
            local = Rotation.from_rotvec(aa[t, j])
            if skel.row_vector:
                local = local.inv()
            p = skel.parents[j]
            if p < 0:
                glob[j] = local
                out[t, j] = skel.offsets[j] + (0 if trans is None else trans[t])
            else:
                glob[j] = glob[p] * local
                out[t, j] = out[t, p] + glob[p].apply(skel.offsets[j])
    return out


def test_fk_of_rest_pose_is_cumulative_offsets():
    skel = chain(4)
    pos = skel.positions(np.zeros((1, 4, 3)))
    assert np.allclose(pos[0, :, 0], [0, 1, 2, 3]) and np.allclose(pos[0, :, 1:], 0)


def test_fk_known_pose():
    skel = chain(3)
    aa = np.zeros((1, 3, 3))
    aa[0, 1, 2] = np.pi / 2  # joint 1 turns +90 deg about z: joint 2 goes from (2,0,0) to (1,1,0)
    assert np.allclose(skel.positions(aa)[0, 2], [1, 1, 0])


@pytest.mark.parametrize("row_vector", [False, True])
def test_fk_matches_naive_reference(row_vector):
    rng = np.random.default_rng(0)
    parents = [-1, 0, 1, 2, 1, 4, 0, 6]
    skel = Skeleton(names=[f"j{i}" for i in range(8)], parents=parents,
                    offsets=rng.normal(size=(8, 3)), row_vector=row_vector)
    aa = rng.normal(size=(5, 8, 3))
    trans = rng.normal(size=(5, 3))
    assert np.allclose(skel.positions(aa, trans), naive_fk(skel, aa, trans), atol=1e-10)


def test_fk_batched_and_differentiable():
    skel = chain(5)
    aa = torch.randn(2, 3, 5, 3, dtype=torch.float64, requires_grad=True)
    pos = skel.forward_kinematics(rot.aa_to_rotmat(aa))
    assert pos.shape == (2, 3, 5, 3)
    single = skel.forward_kinematics(rot.aa_to_rotmat(aa[1, 2]))
    assert torch.allclose(pos[1, 2], single)
    pos.sum().backward()
    assert torch.isfinite(aa.grad).all()


def test_skeleton_validation_and_unknown_joint():
    with pytest.raises(MotionpredError, match="parents must come before"):
        Skeleton(names=["a", "b", "c"], parents=[-1, 2, 0], offsets=np.zeros((3, 3)))
    with pytest.raises(MotionpredError, match="root"):
        Skeleton(names=["a"], parents=[0], offsets=np.zeros((1, 3)))
    with pytest.raises(MotionpredError, match="unknown joint 'elbow'.*j0, j1"):
        chain(2).index("elbow")
    skel = chain(3)
    assert Skeleton.from_dict(skel.to_dict()).same_structure(skel)


def test_motion_validation():
    skel = chain(2)
    with pytest.raises(MotionpredError, match=r"\(T, J, 3\)"):
        Motion(np.zeros((4, 2)), 60, skel)
    with pytest.raises(MotionpredError, match="3 joints, the skeleton 2"):
        Motion(np.zeros((4, 3, 3)), 60, skel)
    bad = np.zeros((4, 2, 3))
    bad[1, 0, 0] = np.nan
    with pytest.raises(MotionpredError, match="clip.bvh: rotations contain NaN"):
        Motion(bad, 60, skel, source="clip.bvh")
    with pytest.raises(MotionpredError, match="root_translation"):
        Motion(np.zeros((4, 2, 3)), 60, skel, root_translation=np.zeros((3, 3)))


def smooth_clip(frames: int, fps: float, joints: int = 3) -> Motion:
    t = np.arange(frames) / fps
    aa = np.stack([np.stack([np.sin(t * (j + 1)), np.cos(t) * 0.5, 0.3 * t], -1) for j in range(joints)], 1)
    trans = np.stack([t, 2 * t, np.sin(t)], -1)
    return Motion(aa, fps, chain(joints), root_translation=trans, source="synthetic")


@pytest.mark.parametrize("fps", [120.0, 120.00004])
def test_resample_integer_ratio_is_exact_decimation(fps):
    clip = smooth_clip(241, fps)
    out = clip.resample(60)
    assert out.fps == 60.0 and out.num_frames == 121
    assert np.array_equal(out.rotations, clip.rotations[::2])
    assert np.array_equal(out.root_translation, clip.root_translation[::2])


@pytest.mark.parametrize("fps", [100.0, 250.0, 30.0])
def test_resample_non_integer_ratio_slerps(fps):
    clip = smooth_clip(int(fps * 2) + 1, fps)  # 2 s
    out = clip.resample(60)
    assert out.fps == 60.0
    assert out.num_frames == 121  # 0 .. 2 s inclusive at 60 fps
    t_src = np.arange(clip.num_frames) / fps
    t_out = np.arange(out.num_frames) / 60.0
    for j in range(clip.num_joints):
        ref = Slerp(t_src, Rotation.from_rotvec(clip.rotations[:, j]))(t_out)
        got = Rotation.from_rotvec(out.rotations[:, j])
        assert np.allclose((got * ref.inv()).magnitude(), 0, atol=1e-9)
    assert np.allclose(out.root_translation[:, 0], t_out)
    # a smooth motion resampled stays close to the analytic one
    assert np.allclose(out.root_translation[:, 1], 2 * t_out)


def test_slicing_keeps_everything_aligned():
    clip = smooth_clip(50, 60)
    part = clip[10:20]
    assert part.num_frames == 10 and part.root_translation.shape == (10, 3)
    assert np.array_equal(part.rotations, clip.rotations[10:20])


@pytest.mark.parametrize("offset, problem", [
    (np.nan, r"joint 1 \(j1\) has offset \[nan, 0.0, 0.0\]; offsets must be finite"),
    (np.inf, r"joint 1 \(j1\) has offset \[inf, 0.0, 0.0\]; offsets must be finite"),
    (1e300, r"joint 1 \(j1\) has offset \[1e\+300, 0.0, 0.0\]; offsets must be within \+-1e\+07"),
])
def test_skeleton_refuses_non_finite_and_absurd_offsets_naming_the_joint(offset, problem):
    offsets = np.zeros((3, 3))
    offsets[1, 0] = offset
    with pytest.raises(MotionpredError, match=problem):
        Skeleton(names=["j0", "j1", "j2"], parents=[-1, 0, 1], offsets=offsets)


def test_skeleton_refuses_names_that_are_not_unicode_text():
    with pytest.raises(MotionpredError, match="joint 1's name 'b\\\\udcff' is not valid Unicode"):
        Skeleton(names=["a", "b\udcff"], parents=[-1, 0], offsets=np.zeros((2, 3)))


def test_motion_refuses_absurd_rotations_and_translations():
    skel = chain(2)
    rot = np.zeros((4, 2, 3))
    rot[2, 1, 1] = 1e300
    with pytest.raises(MotionpredError, match=r"clip.npz: rotations beyond \+-1000 rad \(MAX_ROTATION\): "
                                              r"frame 2, joint 1 \(j1\), axis y is 1e\+300"):
        Motion(rot, 60, skel, source="clip.npz")
    Motion(np.full((4, 2, 3), 100.0), 60, skel)  # unwrapped exp maps of many turns are kept
    trans = np.zeros((4, 3))
    trans[3, 2] = -1e9
    with pytest.raises(MotionpredError, match=r"root_translation values beyond \+-1e\+07 units "
                                              r"\(MAX_LENGTH\): frame 3, axis z is -1e\+09"):
        Motion(np.zeros((4, 2, 3)), 60, skel, root_translation=trans)


@pytest.mark.parametrize("fps", [0.0, -30.0, float("nan"), float("inf"), 1e-300, 1e300])
def test_motion_refuses_implausible_fps(fps):
    with pytest.raises(MotionpredError, match="frame rate"):
        Motion(np.zeros((4, 2, 3)), fps, chain(2), source="clip.bvh")


@pytest.mark.parametrize("fps, problem", [
    (float("nan"), "the target frame rate must be a finite number, got nan"),
    (0.0, "the target frame rate must be positive, got 0 fps"),
    (-60.0, "the target frame rate must be positive, got -60 fps"),
    (float("inf"), "the target frame rate must be a finite number, got inf"),
    (1e9, "the target frame rate must lie between 0.001 and 100000 fps, got 1e+09 fps"),
])
def test_resample_refuses_bad_target_fps(fps, problem):
    clip = smooth_clip(50, 60)
    with pytest.raises(MotionpredError, match=f"synthetic: cannot resample: {re.escape(problem)}"):
        clip.resample(fps)


def test_resample_refuses_an_output_beyond_the_size_bound_before_allocating(monkeypatch):
    clip = smooth_clip(601, 60, joints=3)  # 10 s
    # 10 s at 1e5 fps on 3 joints is 1e6 frames x 9 = 9e6 values; lower the bound below it
    monkeypatch.setattr(motion_module, "MAX_RESAMPLED_VALUES", 10 ** 6)
    with pytest.raises(MotionpredError, match=r"synthetic: resampling 601 frames at 60 fps to 100000 fps "
                                              r"would make 1000001 frames x 3 joints x 3 = 9e\+06 values "
                                              r"\(0.0671 GiB\); the limit is 1e\+06 values \(0.00745 GiB\)"):
        clip.resample(1e5)
    assert clip.resample(1000).num_frames == 10001  # below the bound: fine
