"""Skeleton: joint names, parents and rest offsets, with batched forward kinematics in torch.

Conventions
- Joints are ordered so that every parent comes before its children (parents[0] == -1 is the
  root); forward kinematics is then one loop over joints, batched over every leading dimension.
- Column vectors: a joint's global rotation is ``G[j] = G[parent] @ R[j]`` and its position
  ``x[j] = x[parent] + G[parent] @ offset[j]``; the root's position is its offset plus the clip's
  root translation.
- ``row_vector=True`` marks data written for the row-vector convention of the exp-map benchmark
  code (``R_child = R_local @ R_parent``, ``x_child = offset @ R_parent + x_parent``). That is the
  column convention applied to the transposed local rotations, which is what FK does for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from motionpred import rotations
from motionpred.errors import MotionpredError

UP_AXES = ("x", "y", "z")

# The largest |value| of an offset or a root translation, in the skeleton's units. Mocap volumes
# are tens of metres and even a long inertial-suit walk in mm stays below 1e7 (10 km); at 1e7 the
# float32 of the prepared dataset still resolves 1 unit, and squares summed for statistics stay
# far inside float32's range. Beyond it, a value is a corrupt file (1e300 makes FK overflow).
MAX_LENGTH = 1e7


# A joint name in a message is cut to this many characters (a corrupt file can hold megabytes).
SHOWN_NAME_CHARS = 60


def short_name(name: str) -> str:
    """A joint's name for a message."""
    return name if len(name) <= SHOWN_NAME_CHARS else name[:SHOWN_NAME_CHARS] + "..."


@dataclass(eq=False)
class Skeleton:
    names: list[str]
    parents: np.ndarray  # (J,) int64, -1 for the root
    offsets: np.ndarray  # (J, 3) float64, each joint's rest offset from its parent
    units: str | None = None  # length unit of offsets and translations ("mm", "cm", "m", "inch") if known
    up_axis: str = "y"  # the world's up axis, for rendering
    row_vector: bool = False  # see the module docstring
    _index: dict[str, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.names = [str(n) for n in self.names]
        self.parents = np.asarray(self.parents, dtype=np.int64).reshape(-1)
        self.offsets = np.asarray(self.offsets, dtype=np.float64)
        num_joints = len(self.names)
        if self.parents.shape != (num_joints,):
            raise MotionpredError(f"skeleton: {num_joints} names but {self.parents.shape[0]} parents")
        if self.offsets.shape != (num_joints, 3):
            raise MotionpredError(f"skeleton: offsets must be ({num_joints}, 3), got {self.offsets.shape}")
        if num_joints == 0 or self.parents[0] != -1:
            raise MotionpredError("skeleton: joint 0 must be the root (parent -1)")
        for j in range(1, num_joints):
            if not 0 <= self.parents[j] < j:
                raise MotionpredError(
                    f"skeleton: joint {j} ({self.names[j]!r}) has parent {self.parents[j]}; "
                    "parents must come before their children")
        if len(set(self.names)) != num_joints:
            raise MotionpredError("skeleton: joint names are not unique")
        for j, name in enumerate(self.names):
            try:
                name.encode("utf-8")
            except UnicodeEncodeError:  # a lone surrogate: no file or terminal can hold the name
                raise MotionpredError(f"skeleton: joint {j}'s name {short_name(repr(name))} is not "
                                      "valid Unicode text") from None
        bad = ~(np.abs(self.offsets) <= MAX_LENGTH)  # (J, 3); NaN compares False
        if bad.any():
            j = int(np.argmax(bad.any(axis=1)))
            kind = ("finite" if not np.isfinite(self.offsets[j]).all()
                    else f"within +-{MAX_LENGTH:g} (MAX_LENGTH)")
            raise MotionpredError(f"skeleton: joint {j} ({short_name(self.names[j])}) has offset "
                                  f"{self.offsets[j].tolist()}; offsets must be {kind}")
        if self.up_axis not in UP_AXES:
            raise MotionpredError(f"skeleton: up_axis must be one of {UP_AXES}, got {self.up_axis!r}")
        self._index = {name: j for j, name in enumerate(self.names)}

    def __len__(self) -> int:
        return len(self.names)

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """The index of a joint by name; an unknown name raises, listing the known ones."""
        try:
            return self._index[name]
        except KeyError:
            raise MotionpredError(
                f"unknown joint {name!r}; this skeleton has: {', '.join(self.names)}") from None

    def children(self, joint: int) -> list[int]:
        return [j for j in range(len(self.names)) if self.parents[j] == joint]

    def to_dict(self) -> dict:
        """Plain types, for JSON and checkpoints."""
        return {"names": list(self.names), "parents": self.parents.tolist(),
                "offsets": self.offsets.tolist(), "units": self.units, "up_axis": self.up_axis,
                "row_vector": self.row_vector}

    @classmethod
    def from_dict(cls, d: dict) -> "Skeleton":
        return cls(names=d["names"], parents=d["parents"], offsets=d["offsets"], units=d.get("units"),
                   up_axis=d.get("up_axis", "y"), row_vector=bool(d.get("row_vector", False)))

    def same_structure(self, other: "Skeleton") -> bool:
        return self.names == other.names and np.array_equal(self.parents, other.parents)

    def forward_kinematics(self, local_rotmats: torch.Tensor,
                           root_translation: torch.Tensor | None = None) -> torch.Tensor:
        """Global joint positions from local rotation matrices.

        local_rotmats: (..., J, 3, 3); root_translation: (..., 3) or None. Returns (..., J, 3)
        in the skeleton's units. Differentiable; runs on the tensors' device and dtype.
        """
        num_joints = len(self.names)
        if local_rotmats.shape[-3:] != (num_joints, 3, 3):
            raise ValueError(f"forward_kinematics: expected (..., {num_joints}, 3, 3), "
                             f"got {tuple(local_rotmats.shape)}")
        if self.row_vector:
            local_rotmats = local_rotmats.transpose(-1, -2)
        offsets = torch.as_tensor(self.offsets, dtype=local_rotmats.dtype, device=local_rotmats.device)
        global_rot: list[torch.Tensor] = []
        positions: list[torch.Tensor] = []
        for j in range(num_joints):
            p = int(self.parents[j])
            if p < 0:
                pos = offsets[j].expand(local_rotmats.shape[:-3] + (3,))
                if root_translation is not None:
                    pos = pos + root_translation
                rot = local_rotmats[..., j, :, :]
            else:
                pos = positions[p] + (global_rot[p] @ offsets[j].unsqueeze(-1)).squeeze(-1)
                rot = global_rot[p] @ local_rotmats[..., j, :, :]
            positions.append(pos)
            global_rot.append(rot)
        return torch.stack(positions, dim=-2)  # (..., J, 3)

    def positions(self, aa: np.ndarray | torch.Tensor,
                  root_translation: np.ndarray | torch.Tensor | None = None) -> np.ndarray:
        """Numpy convenience: axis-angle rotations (..., J, 3) -> positions (..., J, 3), float64."""
        aa_t = torch.as_tensor(np.asarray(aa), dtype=torch.float64)
        trans_t = None if root_translation is None else torch.as_tensor(
            np.asarray(root_translation), dtype=torch.float64)
        with torch.no_grad():
            return self.forward_kinematics(rotations.aa_to_rotmat(aa_t), trans_t).numpy()
