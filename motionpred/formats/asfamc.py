"""Acclaim ASF/AMC files (CMU's original mocap format): `read(amc_path, asf=None, fps=120.0) -> Motion`.

An .amc file holds the motion, its .asf the skeleton. The .asf is `asf` when given, else the one
beside the .amc named by the subject prefix (``01_01.amc`` -> ``01.asf``), else the only .asf in
that folder.

Conventions (the Acclaim spec as CMU's VICON files use it)
- Angles: the ASF's ``:units angle deg|rad`` applies to the ASF (bone ``axis``, root
  ``orientation``); an AMC's ``:DEGREES`` / ``:RADIANS`` line applies to the AMC, which otherwise
  follows the ASF's unit.
- A bone's ``axis ax ay az ORDER`` defines its axis rotation C: rotations by ax, ay, az about the
  fixed x, y, z axes, applied in the sequence ORDER names. For ``XYZ``: ``C = Rz(az) @ Ry(ay) @
  Rx(ax)`` (scipy ``Rotation.from_euler("xyz", [ax, ay, az])``; column vectors); for ``ZYX``:
  ``C = Rx(ax) @ Ry(ay) @ Rz(az)``: the extrinsic (lower-case) Euler orders of
  `motionpred.rotations`, which does every conversion of this module. (The three numbers are
  taken as the x, y, z angles whatever ORDER says; CMU's files only use ``XYZ``, where every
  reading agrees.)
- The AMC values of a bone are its ``dof`` channels in the order the ``dof`` line lists them. Its
  motion rotation M composes the rx/ry/rz values (0 for the missing ones) the same way as C, in
  the bone's axis ORDER: for ``XYZ``, ``M = Rz(rz) @ Ry(ry) @ Rx(rx)``. (Another reading composes
  M in the ``dof`` line's order; CMU's dof lines are all in rx, ry, rz order, so it agrees there.
  The CMU BVH conversion of trial 01_01 matches this reader's rotations to its 1e-4 deg rounding.)
- The bone's local rotation, in world-aligned rest coordinates, is ``L = C @ M @ C^-1``: the
  column-vector form of Acclaim's row-vector ``L = C^-1 M C B``. Global rotations chain as
  ``G = G_parent @ L``, as `Skeleton.forward_kinematics` does.
- The root: its AMC values come in the sequence of its ``order`` line (e.g. ``TX TY TZ RX RY RZ``),
  which is also the sequence its rotations are applied in about the fixed axes (CMU's notes on
  the Acclaim format), so ``RX RY RZ`` gives ``M = Rz @ Ry @ Rx``. Its C comes from
  ``orientation`` in the ``axis`` order and its rest offset is ``position``; both are zero in
  every CMU file, whose notes say VICON keeps them zero because tools disagree on how to apply
  them.
- Joints are ``"root"`` then the bones, depth-first in :hierarchy order (parent before child). A
  joint sits where its parent bone ends: ``offset[j] = length[p] * direction[p]`` of its parent bone
  p (zero below the root). A bone's rotation thus moves its children; the tips of leaf bones
  (toes, fingers, head top) are not joints.
- Lengths are kept as the file's numbers (bone lengths and the AMC root translation share them),
  so ``units=None``. For CMU (``:units length 0.45``) meters are ``value * (1 / 0.45) * 0.0254``.
- Bones without rotation dofs get the identity. Translation (``tx ty tz``) and stretch (``l``)
  dofs of non-root bones are read and checked but not represented: a `Motion` moves only its root.
- fps: AMC files do not store it; CMU's are 120 fps, hence the ``fps=120.0`` default.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from motionpred.errors import MotionFileError
from motionpred.formats._common import cut, file_errors, listed, shown, whole_number
from motionpred.formats.bvh import MAX_ROTATION_DEGREES
from motionpred.motion import MAX_ROTATION, Motion, fps_problem
from motionpred.rotations import euler_to_quat_np, quat_multiply_np, quat_to_aa_np
from motionpred.skeleton import MAX_LENGTH, Skeleton

CMU_FPS = 120.0  # every CMU AMC file; AMC itself does not record a frame rate

_ROTATION_DOFS = ("rx", "ry", "rz")
_BONE_DOFS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")
_ROOT_DOFS = ("tx", "ty", "tz", "rx", "ry", "rz")
_AXIS_LETTERS = "xyz"
_ROOT = "root"


@dataclass
class _Bone:
    name: str
    line: int  # of its `begin`, for messages
    direction: np.ndarray | None = None  # (3,) unit vector in world rest coordinates
    length: float | None = None
    axis_angles: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) about x, y, z; ASF unit
    axis_order: str = "xyz"  # lower case: about fixed axes, applied in this sequence
    dofs: tuple[str, ...] = ()  # as listed, lower case


@dataclass
class AsfSkeleton:
    """What an ASF file defines, with joints in the order `read` gives them (J = bones + 1)."""

    path: Path
    names: list[str]  # (J,) "root" first
    parents: list[int]  # (J,)
    offsets: np.ndarray  # (J, 3) where each joint sits relative to its parent, at rest
    axis_quats: np.ndarray  # (J, 4) C of each joint as (x, y, z, w) (root: from `orientation`)
    rotation_orders: list[str]  # (J,) lower-case sequence each joint's dof rotations are applied in
    dofs: list[tuple[str, ...]]  # (J,) the AMC value order of each joint (root: its `order` line)
    angle_unit: str  # "deg" or "rad": the ASF's, and the AMC's default
    length_scale: float  # `:units length`, recorded only (see the module docstring)

    def skeleton(self) -> Skeleton:
        return Skeleton(names=self.names, parents=self.parents, offsets=self.offsets, units=None,
                        up_axis="y", row_vector=False)


def read(path: str | os.PathLike, asf: str | os.PathLike | None = None,
         fps: float = CMU_FPS) -> Motion:
    """Read an .amc file (and its .asf skeleton) into a `Motion`.

    Returns rotations (T, J, 3) as local axis-angle radians, root translation (T, 3) in the file's
    length units (None when the root has no translation dofs), at `fps` frames per second, which the
    AMC format does not store (CMU's files are 120 fps). Raises `MotionFileError` naming the file,
    the line and the problem.
    """
    path = Path(path)
    problem = fps_problem(fps)
    if problem is not None:
        raise MotionFileError(path, f"the fps asked for (AMC files do not store one): {problem}")
    asf_path = Path(asf) if asf is not None else find_asf(path)
    skel = read_asf(asf_path)
    with file_errors(asf_path):
        skeleton = skel.skeleton()
    values, in_degrees = _parse_amc(path, skel)  # (T, D)
    local = _local_quats(values, in_degrees, skel)  # (T, J, 4)
    aa = quat_to_aa_np(local)  # (T, J, 3)

    translation = None
    root_dofs = skel.dofs[0]
    if any(d.startswith("t") for d in root_dofs):
        translation = np.zeros((values.shape[0], 3))  # (T, 3); a missing axis stays 0
        for column, dof in enumerate(root_dofs):
            if dof.startswith("t"):
                translation[:, _AXIS_LETTERS.index(dof[1])] = values[:, column]
    with file_errors(path):
        return Motion(rotations=aa, fps=fps, skeleton=skeleton, root_translation=translation,
                      source=str(path))


def find_asf(amc_path: str | os.PathLike) -> Path:
    """The .asf for an .amc: ``<subject>.asf`` beside it (``01_01.amc`` -> ``01.asf``), else the only
    .asf in its folder; otherwise a `MotionFileError` that says what was looked for."""
    amc_path = Path(amc_path)
    folder = amc_path.parent
    subject = amc_path.stem.split("_")[0]
    named = folder / f"{subject}.asf"
    if named.is_file():
        return named
    candidates = sorted(p for p in folder.glob("*") if p.suffix.lower() == ".asf" and p.is_file())
    if len(candidates) == 1:
        return candidates[0]
    found = ("none" if not candidates else
             f"{len(candidates)}: {listed(p.name for p in candidates)}")
    raise MotionFileError(amc_path, f"cannot find its skeleton: no {named.name} beside it, and the "
                          f"folder's .asf files are {found}; pass asf=<path to the .asf>")


def read_asf(path: str | os.PathLike) -> AsfSkeleton:
    """Parse an ASF file: units, root, bones and hierarchy. Raises `MotionFileError`."""
    path = Path(path)
    lines = _clean_lines(path, _read_text(path, "ASF skeleton"), asf=True)
    if not lines:
        raise MotionFileError(path, "the ASF file holds nothing but comments")

    units = {"angle": "deg", "length": 1.0}
    root_order: tuple[str, ...] | None = None
    root_axis = "xyz"
    root_position = np.zeros(3)
    root_orientation = np.zeros(3)
    bones: dict[str, _Bone] = {}
    children: dict[str, list[str]] = {}
    parent_of: dict[str, str] = {}
    section = None
    bone: _Bone | None = None
    hierarchy_open = False
    for line, tokens in lines:
        head = tokens[0].lower()
        if head.startswith(":"):
            if bone is not None:
                raise MotionFileError(path, f"bone {cut(bone.name) or '?'} (begun at line {bone.line}) "
                                      f"has no `end` before {tokens[0]}", line=line)
            section = head
            continue
        if section == ":units":
            if head == "angle":
                unit = tokens[1].lower() if len(tokens) > 1 else ""
                if unit not in ("deg", "rad"):
                    raise MotionFileError(path, f"`angle` must be deg or rad, found {shown(unit)}", line=line)
                units["angle"] = unit
            elif head == "length":
                units["length"] = _numbers(path, tokens[1:], 1, line, "length", MAX_LENGTH)[0]
        elif section == ":root":
            if head == "order":
                root_order = tuple(t.lower() for t in tokens[1:])
                bad = [t for t in root_order if t not in _ROOT_DOFS]
                if bad or len(set(root_order)) != len(root_order):
                    raise MotionFileError(path, f"root `order` must list distinct tokens of "
                                          f"{' '.join(d.upper() for d in _ROOT_DOFS)}, found "
                                          f"{shown(' '.join(tokens[1:]))}", line=line)
            elif head == "axis":
                root_axis = _axis_order(path, tokens[1] if len(tokens) > 1 else "", line)
            elif head == "position":
                root_position = _numbers(path, tokens[1:], 3, line, "position", MAX_LENGTH)
            elif head == "orientation":
                root_orientation = _numbers(path, tokens[1:], 3, line, "orientation",
                                            MAX_ROTATION_DEGREES)
        elif section == ":bonedata":
            if head == "begin":
                if bone is not None:
                    raise MotionFileError(path, f"`begin` inside bone {shown(bone.name)} (begun at line "
                                          f"{bone.line}): a missing `end`", line=line)
                bone = _Bone(name="", line=line)
            elif head == "end":
                if bone is None:
                    raise MotionFileError(path, "`end` without `begin`", line=line)
                _check_bone(path, bone)
                if bone.name in bones or bone.name == _ROOT:
                    raise MotionFileError(path, f"bone name {shown(bone.name)} is defined twice",
                                          line=bone.line)
                bones[bone.name] = bone
                bone = None
            elif bone is None:
                raise MotionFileError(path, f"{shown(tokens[0])} outside a bone's begin ... end", line=line)
            elif head == "name":
                bone.name = tokens[1] if len(tokens) > 1 else ""
            elif head == "direction":
                bone.direction = _numbers(path, tokens[1:], 3, line, "direction", MAX_LENGTH)
            elif head == "length":
                bone.length = float(_numbers(path, tokens[1:], 1, line, "length", MAX_LENGTH)[0])
            elif head == "axis":
                if len(tokens) != 5:
                    raise MotionFileError(path, "`axis` needs three angles and an order such as XYZ, "
                                          f"found {shown(' '.join(tokens[1:]))}", line=line)
                bone.axis_angles = _numbers(path, tokens[1:4], 3, line, "axis", MAX_ROTATION_DEGREES)
                bone.axis_order = _axis_order(path, tokens[4], line)
            elif head == "dof":
                dofs = tuple(t.lower() for t in tokens[1:])
                bad = [t for t in dofs if t not in _BONE_DOFS]
                if bad or len(set(dofs)) != len(dofs):
                    raise MotionFileError(path, f"`dof` must list distinct tokens of "
                                          f"{' '.join(_BONE_DOFS)}, found {shown(' '.join(tokens[1:]))}",
                                          line=line)
                bone.dofs = dofs
            # id, limits (and their continuation lines), bodymass, cofmass and vendor keys carry
            # nothing a Motion holds.
        elif section == ":hierarchy":
            if head == "begin":
                hierarchy_open = True
            elif head == "end":
                hierarchy_open = False
            elif not hierarchy_open:
                raise MotionFileError(path, f"{shown(tokens[0])} outside the hierarchy's begin ... end",
                                      line=line)
            else:
                parent = tokens[0]
                if parent != _ROOT and parent not in bones:
                    raise MotionFileError(path, f"unknown bone {shown(parent)} in :hierarchy (bones: "
                                          f"{listed(bones)})", line=line)
                for child in tokens[1:]:
                    if child not in bones:
                        raise MotionFileError(path, f"unknown bone {shown(child)} in :hierarchy", line=line)
                    if child in parent_of:
                        raise MotionFileError(path, f"bone {shown(child)} is given two parents "
                                              f"({shown(parent_of[child])} and {shown(parent)})", line=line)
                    parent_of[child] = parent
                    children.setdefault(parent, []).append(child)
        # other sections (:version, :name, :documentation, vendor extensions) say nothing we use
    if bone is not None:
        raise MotionFileError(path, f"bone {cut(bone.name) or '?'} (begun at line {bone.line}) "
                              "has no `end`")
    if root_order is None:
        raise MotionFileError(path, "no :root `order` line: the AMC's root values cannot be read")
    if not bones:
        raise MotionFileError(path, "no bones (:bonedata is missing or empty)")

    # Depth-first from the root, children in :hierarchy order: parents before children.
    names = [_ROOT]
    parents = [-1]
    stack = [(c, 0) for c in reversed(children.get(_ROOT, []))]
    while stack:
        name, parent = stack.pop()
        if name in names:
            raise MotionFileError(path, f"bone {shown(name)} is its own ancestor in :hierarchy")
        names.append(name)
        parents.append(parent)
        stack.extend((c, len(names) - 1) for c in reversed(children.get(name, [])))
    unattached = [b for b in bones if b not in names]
    if unattached:
        raise MotionFileError(path, f"bones not connected to the root by :hierarchy: "
                              f"{listed(unattached)}", key=":hierarchy")

    to_rad = np.pi / 180.0 if units["angle"] == "deg" else 1.0
    num_joints = len(names)
    offsets = np.zeros((num_joints, 3))
    offsets[0] = root_position
    axis_angles = np.zeros((num_joints, 3))
    axis_angles[0] = root_orientation
    axis_orders = [root_axis]  # (J,) the sequence each C is composed in
    # The root's rotations are applied in the sequence of its `order` line.
    root_rot = [d[1] for d in root_order if d.startswith("r")]
    root_rot += [a for a in _AXIS_LETTERS if a not in root_rot]  # absent axes are 0: any place works
    rotation_orders = ["".join(root_rot)]
    dofs: list[tuple[str, ...]] = [root_order]
    for j in range(1, num_joints):
        b = bones[names[j]]
        if parents[j] > 0:
            p = bones[names[parents[j]]]
            offsets[j] = p.length * p.direction
        axis_angles[j] = b.axis_angles
        axis_orders.append(b.axis_order)
        rotation_orders.append(b.axis_order)
        dofs.append(b.dofs)
    axis_quats = _fixed_axes_quats(axis_angles[:, None] * to_rad, axis_orders)[:, 0]  # (J, 4)
    return AsfSkeleton(path=path, names=names, parents=parents, offsets=offsets,
                       axis_quats=axis_quats, rotation_orders=rotation_orders, dofs=dofs,
                       angle_unit=units["angle"], length_scale=float(units["length"]))


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8-sig", errors="replace")
    except FileNotFoundError:
        raise MotionFileError(path, f"no such file (the {what})") from None
    except OSError as err:
        raise MotionFileError(path, f"cannot read the {what} ({err.strerror or err})") from None


def _clean_lines(path: Path, text: str, asf: bool) -> list[tuple[int, list[str]]]:
    """Non-blank lines as (1-based line number, tokens), comments removed. In an ASF, commas and
    parentheses are whitespace too (the Acclaim spec; they wrap `limits`)."""
    if not text.strip():
        raise MotionFileError(path, "the file is empty")
    table = str.maketrans(",()", "   ") if asf else None
    out = []
    for i, raw in enumerate(text.splitlines()):
        comment = raw.find("#")
        if comment >= 0:
            raw = raw[:comment]
        if table is not None:
            raw = raw.translate(table)
        tokens = raw.split()
        if tokens:
            out.append((i + 1, tokens))
    return out


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _numbers(path: Path, tokens: list[str], count: int, line: int, what: str,
             bound: float) -> np.ndarray:
    """`count` numbers, finite and within +-`bound` (MAX_LENGTH for lengths; for ASF angles, whose
    unit may be declared after them, MAX_ROTATION in degrees, the looser of the two units)."""
    if len(tokens) != count or not all(_is_number(t) for t in tokens):
        raise MotionFileError(path, f"`{what}` needs {count} number(s), found {shown(' '.join(tokens))}",
                              line=line)
    values = np.array([float(t) for t in tokens])
    if not np.isfinite(values).all():
        raise MotionFileError(path, f"`{what}` must be finite, found {shown(' '.join(tokens))}", line=line)
    if not (np.abs(values) <= bound).all():
        raise MotionFileError(path, f"`{what}` must lie within +-{bound:g}, found {shown(' '.join(tokens))}",
                              line=line)
    return values


def _axis_order(path: Path, token: str, line: int) -> str:
    order = token.lower()
    if len(order) != 3 or sorted(order) != list(_AXIS_LETTERS):
        raise MotionFileError(path, f"an axis order must be a permutation of XYZ, found {shown(token)}",
                              line=line)
    return order


def _check_bone(path: Path, bone: _Bone) -> None:
    if not bone.name:
        raise MotionFileError(path, "a bone without a `name`", line=bone.line)
    missing = [k for k, v in (("direction", bone.direction), ("length", bone.length)) if v is None]
    if missing:
        raise MotionFileError(path, f"bone {shown(bone.name)} has no {' or '.join(missing)}", line=bone.line)


def _fixed_axes_quats(angles: np.ndarray, orders: list[str]) -> np.ndarray:
    """Rotations about the fixed axes: angles (J, T, 3) radians about x, y, z, applied in each
    joint's `orders[j]` sequence (lower case), -> quaternions (J, T, 4) as (x, y, z, w).

    Rotating about fixed axes a1, then a2, then a3 is R = R_a3 @ R_a2 @ R_a1, the extrinsic Euler
    order "a1a2a3". Joints sharing an order are converted together.
    """
    out = np.empty(angles.shape[:2] + (4,))
    for order in dict.fromkeys(orders):
        joints = [j for j, o in enumerate(orders) if o == order]
        in_sequence = angles[joints][..., [_AXIS_LETTERS.index(a) for a in order]]  # (k, T, 3)
        out[joints] = euler_to_quat_np(in_sequence, order)
    return out


def _parse_amc(path: Path, skel: AsfSkeleton) -> tuple[np.ndarray, bool]:
    """The AMC's values (T, D): per frame, each joint's dof values in `skel.dofs` order, joints in
    skeleton order. Returns them and whether the angles are in degrees."""
    text = _read_text(path, "AMC motion")
    if not text.strip():
        raise MotionFileError(path, "the file is empty")
    lines = text.splitlines()

    # Columns of each joint that has values; joints without dofs may appear with none, or not at all.
    slot_of: dict[str, int] = {}
    slot_dofs: list[tuple[str, ...]] = []
    for j, name in enumerate(skel.names):
        if skel.dofs[j]:
            slot_of[name] = len(slot_dofs)
            slot_dofs.append(skel.dofs[j])
    no_dof = {name for j, name in enumerate(skel.names) if not skel.dofs[j]}
    num_slots = len(slot_dofs)
    expected = [len(d) for d in slot_dofs]

    in_degrees = skel.angle_unit == "deg"
    flat: list[str] = []  # every value token, frame after frame, slot after slot
    value_lines: list[list[int]] = []  # (T, slots) the line each slot's values came from
    frame_tokens: list[list[str] | None] = []
    frame_lines: list[int] = []
    frame_number = None
    frame_line = 0

    slot_names = [name for name in skel.names if name in slot_of]  # (slots,)

    def finish_frame() -> None:
        missing = [slot_names[s] for s in range(num_slots) if frame_tokens[s] is None]
        if missing:
            raise MotionFileError(path, f"frame {frame_number} has no values for "
                                  f"{listed(missing)}", line=frame_line)
        for tokens in frame_tokens:
            flat.extend(tokens)
        value_lines.append(frame_lines)

    for i, raw in enumerate(lines):
        comment = raw.find("#")
        if comment >= 0:
            raw = raw[:comment]
        parts = raw.split()
        if not parts:
            continue
        head = parts[0]
        number = whole_number(head) if len(parts) == 1 else None
        if number is not None:
            if frame_number is not None:
                finish_frame()
                if number != frame_number + 1:
                    raise MotionFileError(path, f"frame {number} follows frame {frame_number}: "
                                          "frames must be numbered consecutively", line=i + 1)
            frame_number, frame_line = number, i + 1
            frame_tokens = [None] * num_slots
            frame_lines = [0] * num_slots
            continue
        if head.startswith(":"):
            if frame_number is not None:
                raise MotionFileError(path, f"header keyword {cut(head)} after the first frame", line=i + 1)
            keyword = head.upper()
            if keyword == ":DEGREES":
                in_degrees = True
            elif keyword == ":RADIANS":
                in_degrees = False
            continue  # :FULLY-SPECIFIED and other keywords change nothing here
        if frame_number is None:
            raise MotionFileError(path, f"expected a frame number before the values of {shown(head)}",
                                  line=i + 1)
        slot = slot_of.get(head)
        if slot is None:
            if head in no_dof and len(parts) == 1:
                continue  # a bone without dofs may be listed with no values
            if head in no_dof:
                raise MotionFileError(path, f"bone {shown(head)} has no dof in the ASF but {len(parts) - 1} "
                                      "values here", line=i + 1)
            raise MotionFileError(path, f"unknown bone {shown(head)}: {skel.path.name} defines "
                                  f"{listed(skel.names)}", line=i + 1)
        if len(parts) - 1 != expected[slot]:
            raise MotionFileError(path, f"{cut(head)} has {len(parts) - 1} values in frame {frame_number}, "
                                  f"expected {expected[slot]} ({' '.join(slot_dofs[slot])})", line=i + 1)
        if frame_tokens[slot] is not None:
            raise MotionFileError(path, f"{cut(head)} appears twice in frame {frame_number} (first at line "
                                  f"{frame_lines[slot]})", line=i + 1)
        frame_tokens[slot] = parts[1:]
        frame_lines[slot] = i + 1
    if frame_number is None:
        raise MotionFileError(path, "no frames: the AMC file has a header but no frame numbers")
    finish_frame()

    num_frames = len(value_lines)
    columns = sum(expected)
    try:
        values = np.array(flat, dtype=np.float64).reshape(num_frames, columns)
    except ValueError:
        values = None
    dof_names = [dof for dofs in slot_dofs for dof in dofs]  # (D,) what each column is
    rotation_bound = MAX_ROTATION_DEGREES if in_degrees else MAX_ROTATION
    bounds = np.array([rotation_bound if dof in _ROTATION_DOFS else MAX_LENGTH
                       for dof in dof_names])  # (D,)
    if values is None or not (np.abs(values) <= bounds).all():  # NaN compares False
        _explain_bad_value(path, flat, values, value_lines, expected, slot_names, dof_names, bounds)
    return values, in_degrees


def _explain_bad_value(path: Path, flat: list[str], values: np.ndarray | None,
                       value_lines: list[list[int]], expected: list[int], slot_names: list[str],
                       dof_names: list[str], bounds: np.ndarray) -> None:
    """Find the first non-numeric, non-finite or out-of-bounds AMC value and raise, naming its line."""
    columns = sum(expected)
    if values is None:
        index = next(k for k, tok in enumerate(flat) if not _is_number(tok))
        problem = f"non-numeric value {shown(flat[index])}"
    else:
        index = int(np.argmax(~(np.abs(values) <= bounds).reshape(-1)))  # the first bad one
        dof = dof_names[index % columns]
        limit = "MAX_ROTATION" if dof in _ROTATION_DOFS else "MAX_LENGTH"
        problem = (f"value {shown(flat[index])} is not finite" if not np.isfinite(values.reshape(-1)[index])
                   else f"{dof} value {shown(flat[index])} is beyond +-{bounds[index % columns]:g} ({limit})")
    frame, column = divmod(index, columns)
    slot = int(np.searchsorted(np.cumsum(expected), column, side="right"))
    raise MotionFileError(path, f"{problem} for {slot_names[slot]}", line=value_lines[frame][slot])


def _local_quats(values: np.ndarray, in_degrees: bool, skel: AsfSkeleton) -> np.ndarray:
    """Per-frame local rotations L = C @ M @ C^-1 of every joint: values (T, D) -> quaternions (T, J, 4)."""
    num_frames, num_joints = values.shape[0], len(skel.names)
    to_rad = np.pi / 180.0 if in_degrees else 1.0
    angles = np.zeros((num_joints, num_frames, 3))  # (J, T, 3) about x, y, z; 0 for absent dofs
    column = 0
    for j, dofs in enumerate(skel.dofs):
        for dof in dofs:
            if dof in _ROTATION_DOFS:
                angles[j, :, _AXIS_LETTERS.index(dof[1])] = values[:, column] * to_rad
            column += 1
    motion = _fixed_axes_quats(angles, skel.rotation_orders)  # (J, T, 4)
    c = skel.axis_quats[:, None]  # (J, 1, 4)
    c_inverse = c * np.array([-1.0, -1.0, -1.0, 1.0])  # the conjugate inverts a unit quaternion
    local = quat_multiply_np(quat_multiply_np(c, motion), c_inverse)  # (J, T, 4)
    return np.ascontiguousarray(np.swapaxes(local, 0, 1))  # (T, J, 4)
