"""Joint velocities and accelerations of rotation sequences, two ways.

- ``aa``: finite differences of axis-angle values, as the paper computes them. Axis-angle values
  jump by about 2*pi when an angle crosses +-pi; the paper treats any |difference| > 4 (rad/frame
  for velocity, rad/frame^2 for acceleration) as such a wrap and leaves it out.
- ``rot``: the angular velocity log(R_t^T R_{t+1}) between consecutive frames (rad/frame) and its
  first difference; this has no wrap at pi (the paper's suggested future work).

All functions take (..., T, J, 3) axis-angle tensors, with time on dimension -3, and return the
quantity with T-1 (velocity) or T-2 (acceleration) frames, plus a boolean mask of the values that
count (all True for ``rot``).
"""

from __future__ import annotations

import torch

from motionpred import rotations

KINEMATICS = ("aa", "rot")  # of joint rotations
# Of joint positions (the "xyz" representation): plain finite differences, in the positions' units.
POSITION_KINEMATICS = "xyz"
KINDS = KINEMATICS + (POSITION_KINEMATICS,)
# The paper's threshold for an axis-angle wrap, rad/frame and rad/frame^2.
PAPER_MAX_DELTA = 4.0


def _diff(x: torch.Tensor) -> torch.Tensor:
    return x[..., 1:, :, :] - x[..., :-1, :, :]


def aa_velocity(aa: torch.Tensor, max_delta: float = PAPER_MAX_DELTA) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., T, J, 3) -> velocity (..., T-1, J, 3) and mask |v| <= max_delta."""
    vel = _diff(aa)
    return vel, vel.abs() <= max_delta


def aa_acceleration(aa: torch.Tensor, max_delta: float = PAPER_MAX_DELTA) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., T, J, 3) -> acceleration (..., T-2, J, 3) (difference of raw velocities) and mask
    |a| <= max_delta, thresholded on its own as the paper does."""
    acc = _diff(_diff(aa))
    return acc, acc.abs() <= max_delta


def rot_velocity(aa: torch.Tensor) -> torch.Tensor:
    """(..., T, J, 3) -> angular velocity (..., T-1, J, 3), rad/frame, in each joint's moving frame."""
    mats = rotations.aa_to_rotmat(aa)  # (..., T, J, 3, 3)
    return rotations.relative_rotation_log(mats[..., :-1, :, :, :], mats[..., 1:, :, :, :])


def velocity(aa: torch.Tensor, kind: str, max_delta: float = PAPER_MAX_DELTA) -> tuple[torch.Tensor, torch.Tensor]:
    """Velocity of the given kind ("aa" or "rot") and its mask. (..., T, J, 3) -> (..., T-1, J, 3)."""
    if kind == "aa":
        return aa_velocity(aa, max_delta)
    if kind == "rot":
        vel = rot_velocity(aa)
        return vel, torch.ones_like(vel, dtype=torch.bool)
    if kind == POSITION_KINEMATICS:
        vel = _diff(aa)
        return vel, torch.ones_like(vel, dtype=torch.bool)
    raise ValueError(f"unknown kinematics {kind!r}; known: {', '.join(KINDS)}")


def acceleration(aa: torch.Tensor, kind: str, max_delta: float = PAPER_MAX_DELTA) -> tuple[torch.Tensor, torch.Tensor]:
    """Acceleration of the given kind and its mask. (..., T, J, 3) -> (..., T-2, J, 3)."""
    if kind == "aa":
        return aa_acceleration(aa, max_delta)
    if kind == "rot":
        acc = _diff(rot_velocity(aa))
        return acc, torch.ones_like(acc, dtype=torch.bool)
    if kind == POSITION_KINEMATICS:
        acc = _diff(_diff(aa))
        return acc, torch.ones_like(acc, dtype=torch.bool)
    raise ValueError(f"unknown kinematics {kind!r}; known: {', '.join(KINDS)}")


def velocity_and_acceleration(aa: torch.Tensor, kind: str, max_delta: float = PAPER_MAX_DELTA
                              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Both quantities and their masks at once (the rotation log is computed only once)."""
    if kind == "rot":
        vel = rot_velocity(aa)
        acc = _diff(vel)
        return vel, torch.ones_like(vel, dtype=torch.bool), acc, torch.ones_like(acc, dtype=torch.bool)
    return velocity(aa, kind, max_delta) + acceleration(aa, kind, max_delta)
