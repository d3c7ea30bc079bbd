"""The forward-kinematics skeletons and joint sets the benchmark protocols score positions with.

Tables are protocols.md's (§0.4 H3.6M, §3b CMU-Li, §4 AMASS), which read them from the reference
code (LTD/HisRep/siMLPe/PGBIG `forward_kinematics.py`, HisRep's `smpl_skeleton.npz`). Indices are
0-based joint indices of each skeleton. Every skeleton here is in millimetres, the unit the
benchmarks report MPJPE in.

How the benchmarks' FK differs from a clip's FK (protocols.md §0.4, §4, §6.6), in one place:
- the root translation is never used and the root rotation is never applied: LTD/HisRep/siMLPe/
  PGBIG skip the root's children in their recursion (x = offset, G = R_local), AMASS zeroes the
  root's axis-angle. Both are `Skeleton.forward_kinematics` with the root's local rotation set to
  the identity and no root translation, which is what `benchmark_forward_kinematics` does;
- H3.6M and CMU use the row-vector recursion of the exp-map files (`row_vector=True`), AMASS the
  column-vector SMPL chain (`row_vector=False`); `Skeleton` already implements both;
- the reference Rodrigues divides by theta + eps (eps ~1e-7); the exact formula used here moves
  positions by ~1e-7 of a bone length, far below the 2 decimals of the tables.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from motionpred import rotations
from motionpred.skeleton import Skeleton

__all__ = [
    "JointFill", "H36M_NAMES", "H36M_PARENTS", "H36M_OFFSETS_MM", "H36M_JOINTS",
    "CMU_NAMES", "CMU_PARENTS", "CMU_OFFSET_SCALE", "CMU_OFFSETS_UNSCALED", "CMU_JOINTS",
    "AMASS_NAMES", "AMASS_PARENTS", "AMASS_REST_JOINTS_M", "AMASS_JOINTS", "AMASS_SMPLH_JOINTS",
    "MM_PER_M", "h36m_skeleton", "cmu_skeleton", "amass_skeleton", "benchmark_forward_kinematics",
    "expmap_rows_to_positions", "smplh_poses_to_positions", "PROTOCOL_SKELETONS", "PROTOCOL_JOINTS",
    "protocol_positions",
]

# Exp-map rows (H3.6M 99, CMU 117 columns): columns 0-2 root translation, then one triplet per
# joint, joint j at 3 + 3j .. 5 + 3j (joint 0 = the root rotation).
EXPMAP_TRANSLATION_COLUMNS = 3
MM_PER_M = 1000.0


@dataclass(frozen=True)
class JointFill:
    """How a protocol completes a 3D prediction before MPJPE: which joints the model predicts and
    how the rest are filled (protocols.md §2, §3b, §4). (The protocol modules' `base.JointSet`
    is a named index list for describing a protocol; this is the rule the metric applies.)

    used: the joints the model predicts (in the protocol's order, 3 dims each);
    gt_copied: joints taken from the ground truth (constant or not predicted);
    duplicate_targets[i] is set to the prediction's duplicate_sources[i] before scoring;
    scored: the joints MPJPE averages over (all joints of the filled prediction, or a subset).
    """
    used: tuple[int, ...]
    gt_copied: tuple[int, ...]
    duplicate_targets: tuple[int, ...]
    duplicate_sources: tuple[int, ...]
    scored: tuple[int, ...]

    @property
    def used_dims(self) -> tuple[int, ...]:
        """The flattened (J*3) position dims of the used joints: 3j, 3j+1, 3j+2."""
        return tuple(3 * j + k for j in self.used for k in range(3))


# ---------------------------------------------------------------------------------------------
# H3.6M (§0.4): 32 joints, mm. Names after HisRep's h36motion3d.py; its unnamed end joints
# ("Site") get their parent's name with "_site".
H36M_NAMES: tuple[str, ...] = (
    "Hips", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "RightToeBase_site",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToeBase_site",
    "Spine", "Spine1", "Neck", "Head", "Head_site",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftHandThumb", "LeftHandThumb_site",
    "L_Wrist_End", "L_Wrist_End_site",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightHandThumb",
    "RightHandThumb_site", "R_Wrist_End", "R_Wrist_End_site",
)
H36M_PARENTS: tuple[int, ...] = (
    -1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14,
    12, 16, 17, 18, 19, 20, 19, 22, 12, 24, 25, 26, 27, 28, 27, 30,
)
H36M_OFFSETS_MM: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0), (-132.948591, 0.0, 0.0), (0.0, -442.894612, 0.0), (0.0, -454.206447, 0.0),
    (0.0, 0.0, 162.767078), (0.0, 0.0, 74.999437),  # 0-5
    (132.948826, 0.0, 0.0), (0.0, -442.894413, 0.0), (0.0, -454.206590, 0.0),
    (0.0, 0.0, 162.767426), (0.0, 0.0, 74.999948),  # 6-10
    (0.0, 0.1, 0.0), (0.0, 233.383263, 0.0), (0.0, 257.077681, 0.0), (0.0, 121.134938, 0.0),
    (0.0, 115.002227, 0.0),  # 11-15
    (0.0, 257.077681, 0.0), (0.0, 151.034226, 0.0), (0.0, 278.882773, 0.0),
    (0.0, 251.733451, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 99.999627), (0.0, 100.000188, 0.0),
    (0.0, 0.0, 0.0),  # 16-23
    (0.0, 257.077681, 0.0), (0.0, 151.031437, 0.0), (0.0, 278.892924, 0.0),
    (0.0, 251.728680, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 99.999888), (0.0, 137.499922, 0.0),
    (0.0, 0.0, 0.0),  # 24-31
)
# 22 predicted joints; 0, 1, 6, 11 are constant under the benchmark FK (GT-copied); 16, 20, 23,
# 24, 28, 31 duplicate 13, 19, 22, 13, 27, 30. MPJPE averages over all 32.
H36M_JOINTS = JointFill(
    used=(2, 3, 4, 5, 7, 8, 9, 10, 12, 13, 14, 15, 17, 18, 19, 21, 22, 25, 26, 27, 29, 30),
    gt_copied=(0, 1, 6, 11),
    duplicate_targets=(16, 20, 23, 24, 28, 31),
    duplicate_sources=(13, 19, 22, 13, 27, 30),
    scored=tuple(range(32)),
)

# ---------------------------------------------------------------------------------------------
# CMU-Li (§3b): 38 joints. The reference hard-codes offsets as 70 x the table below; the result
# is reported as "mm" (it is the benchmark's unit, about 0.76 real mm; see formats/skeletons.py).
# The reference leaves the joints unnamed; these names are formats.skeletons' (CMU's ASF bones).
CMU_NAMES: tuple[str, ...] = (
    "hips", "lhipjoint", "lfemur", "ltibia", "lfoot", "ltoes", "ltoes_end",
    "rhipjoint", "rfemur", "rtibia", "rfoot", "rtoes", "rtoes_end",
    "lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head", "head_end",
    "lclavicle", "lhumerus", "lradius", "lwrist", "lhand", "lfingers", "lfingers_end",
    "lthumb", "lthumb_end",
    "rclavicle", "rhumerus", "rradius", "rwrist", "rhand", "rfingers", "rfingers_end",
    "rthumb", "rthumb_end",
)
CMU_PARENTS: tuple[int, ...] = (
    -1, 0, 1, 2, 3, 4, 5, 0, 7, 8, 9, 10, 11, 0, 13, 14, 15, 16, 17, 18,
    15, 20, 21, 22, 23, 24, 25, 23, 27, 15, 29, 30, 31, 32, 33, 34, 32, 36,
)
CMU_OFFSET_SCALE = 70.0
CMU_OFFSETS_UNSCALED: tuple[tuple[float, float, float], ...] = (
    (0, 0, 0), (0, 0, 0), (1.65674, -1.80282, 0.62477), (2.59720, -7.13576, 0),
    (2.49236, -6.84770, 0), (0.19704, -0.54136, 2.14581), (0, 0, 1.11249),  # 0-6
    (0, 0, 0), (-1.61070, -1.80282, 0.62476), (-2.59502, -7.12977, 0),
    (-2.46780, -6.78024, 0), (-0.23024, -0.63258, 2.13368), (0, 0, 1.11569),  # 7-12
    (0, 0, 0), (0.01961, 2.05450, -0.14112), (0.01021, 2.06436, -0.05921), (0, 0, 0),
    (0.00713, 1.56711, 0.14968), (0.03429, 1.56041, -0.10006), (0.01305, 1.62560, -0.05265),  # 13-19
    (0, 0, 0), (3.54205, 0.90436, -0.17364), (4.86513, 0, 0), (3.35554, 0, 0), (0, 0, 0),
    (0.66117, 0, 0), (0.53306, 0, 0), (0, 0, 0), (0.54120, 0, 0.54120),  # 20-28
    (0, 0, 0), (-3.49802, 0.75994, -0.32616), (-5.02649, 0, 0), (-3.36431, 0, 0), (0, 0, 0),
    (-0.73041, 0, 0), (-0.58887, 0, 0), (0, 0, 0), (-0.59786, 0, 0.59786),  # 29-37
)
# 25 predicted joints; 0, 1, 2, 7, 8, 13 GT-copied; 16, 20, 29, 24, 27, 33, 36 duplicate 15, 15,
# 15, 23, 23, 32, 32. MPJPE averages over all 38.
CMU_JOINTS = JointFill(
    used=(3, 4, 5, 6, 9, 10, 11, 12, 14, 15, 17, 18, 19, 21, 22, 23, 25, 26, 28, 30, 31, 32, 34,
          35, 37),
    gt_copied=(0, 1, 2, 7, 8, 13),
    duplicate_targets=(16, 20, 29, 24, 27, 33, 36),
    duplicate_sources=(15, 15, 15, 23, 23, 32, 32),
    scored=tuple(range(38)),
)

# ---------------------------------------------------------------------------------------------
# AMASS (§4): the first 22 (body) joints of SMPL-H, on HisRep/siMLPe's smpl_skeleton.npz: the
# SMPL-H neutral model's joints for a fixed mean shape (not the zero-shape template), root at 0.
AMASS_SMPLH_JOINTS = 52  # joints in an AMASS `poses` row (156 = 52 x 3 axis-angle values)
AMASS_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
)
AMASS_PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19,
)
AMASS_REST_JOINTS_M: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0), (0.072556, -0.090371, -0.004951), (-0.070992, -0.089911, -0.004264),
    (-0.002926, 0.108151, -0.027961), (0.110657, -0.478935, -0.007167),
    (-0.113762, -0.483914, -0.011530), (0.003585, 0.247255, -0.025113),
    (0.098395, -0.887869, -0.050576), (-0.099592, -0.892082, -0.054003),
    (0.005330, 0.303304, -0.000140), (0.131254, -0.946349, 0.070107),
    (-0.129204, -0.941813, 0.071206), (0.002476, 0.525059, -0.037885),
    (0.086329, 0.428727, -0.034415), (-0.077794, 0.423853, -0.040395),
    (0.008199, 0.596962, 0.018670), (0.179233, 0.462508, -0.043923),
    (-0.173891, 0.458457, -0.050048), (0.447081, 0.447185, -0.072309),
    (-0.432556, 0.443203, -0.073162), (0.705205, 0.458672, -0.072730),
    (-0.693691, 0.452373, -0.077453),
)
# The model predicts and MPJPE scores SMPL joints 4..21 (knees up to wrists); 0-3 are constant
# once the root rotation is zeroed and are neither predicted nor scored; no duplicates.
AMASS_JOINTS = JointFill(
    used=tuple(range(4, 22)),
    gt_copied=(0, 1, 2, 3),
    duplicate_targets=(),
    duplicate_sources=(),
    scored=tuple(range(4, 22)),
)


def h36m_skeleton() -> Skeleton:
    """H3.6M's 32-joint benchmark skeleton (§0.4): row-vector convention, mm."""
    return Skeleton(names=list(H36M_NAMES), parents=np.array(H36M_PARENTS),
                    offsets=np.array(H36M_OFFSETS_MM), units="mm", up_axis="y", row_vector=True)


def cmu_skeleton() -> Skeleton:
    """CMU-Li's 38-joint benchmark skeleton (§3b): row-vector convention, 70 x the table."""
    return Skeleton(names=list(CMU_NAMES), parents=np.array(CMU_PARENTS),
                    offsets=CMU_OFFSET_SCALE * np.array(CMU_OFFSETS_UNSCALED, dtype=np.float64),
                    units="mm", up_axis="y", row_vector=True)


def amass_skeleton() -> Skeleton:
    """AMASS's 22-joint mean-shape SMPL-H body (§4): column-vector SMPL chain, mm.

    Offsets are each joint's rest position minus its parent's; the root's rest position is 0.
    """
    joints = MM_PER_M * np.array(AMASS_REST_JOINTS_M)  # (22, 3) mm
    parents = np.array(AMASS_PARENTS)
    offsets = joints.copy()
    offsets[1:] = joints[1:] - joints[parents[1:]]
    return Skeleton(names=list(AMASS_NAMES), parents=parents, offsets=offsets, units="mm",
                    up_axis="y", row_vector=False)


def benchmark_forward_kinematics(skeleton: Skeleton, local_rotmats: torch.Tensor) -> torch.Tensor:
    """The benchmarks' FK: ``skeleton.forward_kinematics`` with the root's local rotation replaced
    by the identity and no root translation (see the module docstring).

    local_rotmats: (..., J, 3, 3) -> positions (..., J, 3) in the skeleton's units; the root sits
    at its offset (0) and its children at their offsets, whatever the root rotation was.
    """
    eye = torch.eye(3, dtype=local_rotmats.dtype, device=local_rotmats.device)
    root = eye.expand(local_rotmats.shape[:-3] + (1, 3, 3))
    return skeleton.forward_kinematics(torch.cat([root, local_rotmats[..., 1:, :, :]], dim=-3))


def expmap_rows_to_positions(rows: np.ndarray | torch.Tensor, skeleton: Skeleton) -> np.ndarray:
    """Benchmark exp-map rows to joint positions (§0.4, §3b): (..., 3 + 3J) -> (..., J, 3), float64.

    The translation columns are dropped and the root rotation ignored, as the reference FK does
    (so zeroing columns 0-5 first, as the loaders do, changes nothing).
    """
    x = torch.as_tensor(np.asarray(rows), dtype=torch.float64)
    num_joints = skeleton.num_joints
    if x.shape[-1:] != (EXPMAP_TRANSLATION_COLUMNS + 3 * num_joints,):
        raise ValueError(f"expmap_rows_to_positions: expected (..., {EXPMAP_TRANSLATION_COLUMNS + 3 * num_joints}) "
                         f"rows for a {num_joints}-joint skeleton, got {tuple(x.shape)}")
    aa = x[..., EXPMAP_TRANSLATION_COLUMNS:].reshape(x.shape[:-1] + (num_joints, 3))  # (..., J, 3)
    with torch.no_grad():
        return benchmark_forward_kinematics(skeleton, rotations.aa_to_rotmat(aa)).numpy()


def smplh_poses_to_positions(poses: np.ndarray | torch.Tensor,
                             skeleton: Skeleton | None = None) -> np.ndarray:
    """AMASS `poses` to the 22 body joints' positions in mm (§4): (..., 156) or (..., 52, 3)
    axis-angle -> (..., 22, 3), float64. The root rotation is zeroed; translation and betas are
    not used (the mean-shape skeleton stands for every subject)."""
    skeleton = amass_skeleton() if skeleton is None else skeleton
    x = torch.as_tensor(np.asarray(poses), dtype=torch.float64)
    if x.shape[-1:] == (3 * AMASS_SMPLH_JOINTS,):
        x = x.reshape(x.shape[:-1] + (AMASS_SMPLH_JOINTS, 3))
    if x.ndim < 2 or x.shape[-1] != 3 or x.shape[-2] < skeleton.num_joints:
        raise ValueError(f"smplh_poses_to_positions: expected (..., {3 * AMASS_SMPLH_JOINTS}) or "
                         f"(..., J >= {skeleton.num_joints}, 3) axis-angle poses, got {tuple(x.shape)}")
    aa = x[..., : skeleton.num_joints, :]  # (..., 22, 3): the body joints, hands dropped
    with torch.no_grad():
        return benchmark_forward_kinematics(skeleton, rotations.aa_to_rotmat(aa)).numpy()


# The FK skeleton and the joint rule of each protocol that scores 3D positions.
PROTOCOL_SKELETONS = {"cmu-li": cmu_skeleton, "h36m": h36m_skeleton, "amass": amass_skeleton}
PROTOCOL_JOINTS = {"cmu-li": CMU_JOINTS, "h36m": H36M_JOINTS, "amass": AMASS_JOINTS}


def protocol_positions(protocol: str, aa: np.ndarray | torch.Tensor) -> torch.Tensor:
    """Joint positions of a protocol's benchmark FK from a clip's axis-angle rotations:
    (..., J, 3) radians (J >= the FK skeleton's joints; AMASS's first 22 are its body joints) ->
    (..., J_fk, 3) in mm (the benchmarks' unit), on aa's device; float64 for a numpy input.
    Differentiable for a tensor input."""
    skeleton = PROTOCOL_SKELETONS[protocol]()
    x = aa if isinstance(aa, torch.Tensor) else torch.as_tensor(np.asarray(aa), dtype=torch.float64)
    if x.shape[-1] != 3 or x.ndim < 2 or x.shape[-2] < skeleton.num_joints:
        raise ValueError(f"protocol_positions: expected (..., J >= {skeleton.num_joints}, 3) axis-angle for "
                         f"{protocol}, got {tuple(x.shape)}")
    return benchmark_forward_kinematics(skeleton, rotations.aa_to_rotmat(x[..., :skeleton.num_joints, :]))
