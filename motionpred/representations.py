"""What a model sees: joint rotations encoded per joint, and the z-score normalisation.

Representations (per joint feature size): ``aa`` axis-angle (3, the paper's), ``rotmat`` the
row-major rotation matrix (9), ``quat`` the quaternion (x, y, z, w) with w >= 0 (4), ``6d`` the
first two matrix columns (6); and ``xyz``, joint positions (3) in mm: not rotations at all but
the positions of a benchmark protocol's forward kinematics (root-relative, the protocol's
predicted joints), which a folder made by ``prepare --protocol`` holds beside the rotations.
A frame of J joints becomes J * joint_dim features, each joint's features contiguous. Decoding maps any model output back to a valid rotation: rotation matrices
are projected onto SO(3) (through the quaternion), quaternions normalised, 6D vectors orthonormalised.
"""

from __future__ import annotations

import numpy as np
import torch

from motionpred import rotations
from motionpred.errors import MotionpredError

JOINT_DIM = {"aa": 3, "rotmat": 9, "quat": 4, "6d": 6, "xyz": 3}
POSITIONS = "xyz"  # the one representation of joint positions; the others encode rotations


def is_rotation(rep: str) -> bool:
    """True for the representations of joint rotations, False for "xyz" (joint positions)."""
    joint_dim(rep)  # an unknown name raises
    return rep != POSITIONS


def joint_dim(rep: str) -> int:
    if rep not in JOINT_DIM:
        raise MotionpredError(f"unknown representation {rep!r}; known: {', '.join(JOINT_DIM)}")
    return JOINT_DIM[rep]


def encode(aa: torch.Tensor, rep: str) -> torch.Tensor:
    """(..., J, 3) axis-angle (positions for "xyz") -> (..., J * joint_dim) features."""
    jd = joint_dim(rep)
    if rep in ("aa", POSITIONS):
        feats = aa
    elif rep == "rotmat":
        feats = rotations.aa_to_rotmat(aa).flatten(-2)  # (..., J, 9)
    elif rep == "quat":
        feats = rotations.aa_to_quat(aa)  # (..., J, 4), w >= 0
    else:
        feats = rotations.aa_to_sixd(aa)  # (..., J, 6)
    return feats.reshape(aa.shape[:-2] + (aa.shape[-2] * jd,))


def project_to_rotation(mats: torch.Tensor) -> torch.Tensor:
    """A valid rotation matrix near each (..., 3, 3) matrix: through the quaternion (Shepperd's
    method normalises it). Unlike an SVD projection its gradient is finite at exact rotations,
    where the SVD's repeated singular values make the backward pass divide by zero."""
    return rotations.quat_to_rotmat(rotations.rotmat_to_quat(mats))


def decode_rotmat(feats: torch.Tensor, rep: str, num_joints: int) -> torch.Tensor:
    """(..., J * joint_dim) features -> (..., J, 3, 3) valid rotation matrices."""
    jd = joint_dim(rep)
    if rep == POSITIONS:
        raise MotionpredError("the xyz representation holds joint positions, not rotations")
    x = feats.reshape(feats.shape[:-1] + (num_joints, jd))  # (..., J, jd)
    if rep == "aa":
        return rotations.aa_to_rotmat(x)
    if rep == "rotmat":
        return project_to_rotation(x.reshape(x.shape[:-1] + (3, 3)))
    if rep == "quat":
        return rotations.quat_to_rotmat(x)
    return rotations.sixd_to_rotmat(x)


def decode(feats: torch.Tensor, rep: str, num_joints: int) -> torch.Tensor:
    """(..., J * joint_dim) features -> (..., J, 3) axis-angle radians (positions for "xyz")."""
    if rep in ("aa", POSITIONS):
        return feats.reshape(feats.shape[:-1] + (num_joints, 3))
    return rotations.rotmat_to_aa(decode_rotmat(feats, rep, num_joints))


# The one rule for constant dimensions: a training std below STD_FLOOR (radians for rotations,
# mm for positions) means the dimension does not move in the training data (47 of the CMU
# training files' 114 axis-angle channels). The normaliser scales such a dimension by 1 rather than
# divide by ~0; the kinematic loss terms and the plausibility metric leave its joint axis out,
# since a std of 1e-6 would turn a 1e-5 rad difference into a large z-score or an "outside".
STD_FLOOR = 1e-4


def constant_dims(std: np.ndarray) -> np.ndarray:
    """(D,) training std -> (D,) bool: the dimensions that count as constant (std < STD_FLOOR)."""
    return np.asarray(std, dtype=np.float64) < STD_FLOOR


class Normalizer:
    """Per-dimension z-scoring with training statistics: x -> (x - mean) / std."""

    def __init__(self, mean: np.ndarray | torch.Tensor, std: np.ndarray | torch.Tensor):
        self.mean = torch.as_tensor(np.asarray(mean), dtype=torch.float32)  # (D,)
        std = torch.as_tensor(np.asarray(std), dtype=torch.float32)
        self.std = torch.where(torch.from_numpy(constant_dims(std.numpy())), torch.ones_like(std), std)  # (D,)

    @classmethod
    def fit(cls, frames: torch.Tensor) -> "Normalizer":
        """From training frames (N, D)."""
        frames = frames.double()
        return cls(frames.mean(0).float(), frames.std(0, unbiased=False).float())

    def to(self, device: torch.device | str) -> "Normalizer":
        self.mean, self.std = self.mean.to(device), self.std.to(device)
        return self

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean

    def state(self) -> dict:
        return {"mean": self.mean.cpu(), "std": self.std.cpu()}
