"""BVH (Biovision Hierarchy) files: `read(path) -> Motion` and `write(motion, path)`.

Conventions
- Rotation channels are Euler angles in degrees, intrinsic, composed in the order the joint's own
  CHANNELS line lists them: ``Zrotation Yrotation Xrotation`` with values (a, b, c) is
  ``R = Rz(a) @ Ry(b) @ Rx(c)``, i.e. scipy ``Rotation.from_euler("ZYX", [a, b, c], degrees=True)``
  (the BVH convention of `motionpred.rotations`, which does every conversion of this module).
  Any order, any subset (one, two or three axes) and even repeated axes are accepted per joint.
- Column vectors, as in `motionpred.skeleton`: a joint's global rotation is its parent's global
  rotation times its local rotation, and its position is the parent's position plus the parent's
  global rotation applied to the joint's OFFSET.
- The root's position channels become `Motion.root_translation` (missing axes are 0; no position
  channel at all gives None). The root OFFSET stays in ``skeleton.offsets[0]``: forward kinematics
  adds both, as BVH players do.
- Position channels of non-root joints cannot be represented by a `Motion` (which holds one
  translation, the root's); their rotation is kept and their translation dropped, with a warning
  when it is not all zero.
- ``fps = 1 / Frame Time``, then snapped to the nearest integer when within `FPS_SNAP_TOLERANCE`
  (relative): files store the frame time rounded (CMU's ``0.0083333`` is 120.0005 fps), and the
  rest of motionpred decides exact decimation by comparing rates. The tolerance is wide enough to
  also turn NTSC rates (29.97, 59.94) into 30 and 60, a 0.1% change of speed.
- End Sites are not joints: the `Motion`'s skeleton holds the ROOT/JOINT entries only, in file
  order (which is parent-before-child). `read_end_sites` returns their offsets by joint name, and
  `write(..., end_sites=...)` puts them back.
- The skeleton has ``units=None`` (BVH does not say), ``up_axis="y"``, ``row_vector=False``.

Reading is vectorised: the MOTION block goes through ``np.loadtxt`` in one call, and the Euler
angles of all frames and joints are composed as quaternions and taken to axis-angle in numpy
(`rotations.euler_to_quat_np`, `rotations.quat_to_aa_np`), one pass per distinct channel order;
the slow, line-by-line scan runs only to explain an error. Tests check the result against scipy's
``from_euler``. (Single-threaded numpy on purpose: torch's thread pool made the same conversion
5-10x slower whenever other processes held the CPUs.)
"""

from __future__ import annotations

import io
import itertools
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
from numpy.typing import ArrayLike

from motionpred._io import atomic_path
from motionpred.errors import MotionFileError, MotionpredError
from motionpred.formats._common import cut, file_errors, listed, shown, whole_number
from motionpred.motion import MAX_FPS, MAX_ROTATION, MIN_FPS, Motion
from motionpred.rotations import aa_to_euler_np, euler_to_quat_np, quat_to_aa_np
from motionpred.skeleton import MAX_LENGTH, Skeleton

# 1/Frame Time within this relative distance of an integer is taken to be that integer.
FPS_SNAP_TOLERANCE = 1e-3

# Decimals written for offsets, translations and Euler angles (degrees): 1e-6 deg is 2e-8 rad,
# far below the 1e-5 round-trip tolerance, while keeping files about as small as common exporters'.
WRITE_DECIMALS = 6

# Blocks deeper than this are written without further indentation: the braces carry the structure,
# and indenting every line of a 3000-joint chain by its depth would write 27 million tabs.
MAX_INDENT_DEPTH = 64

# The bound on a rotation channel, degrees: motionpred's MAX_ROTATION (radians), 159 turns.
MAX_ROTATION_DEGREES = float(np.rad2deg(MAX_ROTATION))

# Canonical spelling of every channel name, looked up case-insensitively.
_CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CHANNELS = {name.lower(): name for name in _CHANNEL_NAMES}
_POSITION_AXIS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}

# What write() emits: the root's 6 channels and every other joint's 3, matching the Euler order.
_WRITE_ROOT_CHANNELS = "Xposition Yposition Zposition Zrotation Yrotation Xrotation"
_WRITE_JOINT_CHANNELS = "Zrotation Yrotation Xrotation"
_WRITE_EULER_ORDER = "ZYX"

# Braces are tokens of their own even when written against a name ("Hips{"), as some exporters do.
_TOKEN = re.compile(r"[{}]|[^\s{}]+")
_WRITE_NAME = re.compile(r"[^\s{}]+")  # a name write() can emit as one token
_FRAMES = re.compile(r"^\s*Frames\s*:\s*(\S*)\s*$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"^\s*Frame\s+Time\s*:\s*(\S*)\s*$", re.IGNORECASE)


@dataclass
class BvhHierarchy:
    """The HIERARCHY section of a BVH file (J joints, End Sites kept apart)."""

    names: list[str]  # (J,) ROOT first, then JOINTs in file order
    parents: list[int]  # (J,) -1 for the root; every parent comes before its children
    offsets: np.ndarray  # (J, 3) OFFSET of each joint from its parent
    channels: list[tuple[str, ...]]  # (J,) each joint's CHANNELS, canonical spelling, file order
    end_sites: dict[str, np.ndarray] = field(default_factory=dict)  # joint name -> End Site OFFSET (3,)

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)


@dataclass
class _Block:
    """An open ``{ ... }`` block while parsing: a joint (index >= 0) or an End Site (joint = -1)."""

    joint: int
    line: int  # where the block's keyword is, for "never closed" messages
    title: str  # "JOINT Spine", "End Site of Head", for messages
    offset: np.ndarray | None = None
    owner: int = -1  # for an End Site, the joint it ends


def read(path: str | os.PathLike) -> Motion:
    """Read a BVH file into a `Motion`: rotations (T, J, 3) axis-angle radians, local to the parent.

    Raises `MotionFileError` naming the file, the line where known, and the problem.
    """
    path = Path(path)
    lines = _read_lines(path)
    hierarchy, motion_index = _parse_hierarchy(path, lines)
    if motion_index is None:
        raise MotionFileError(path, "no MOTION section: the file ends after the HIERARCHY "
                              "(expected a line 'MOTION', then 'Frames: N' and 'Frame Time: dt')")
    num_frames, frame_time, data_start = _parse_motion_header(path, lines, motion_index)
    values = _parse_values(path, lines, data_start, num_frames, hierarchy)  # (T, C)
    rotations, translation = _channels_to_motion(path, values, hierarchy)

    fps = 1.0 / frame_time  # within [MIN_FPS, MAX_FPS]: the header's check
    nearest = round(fps)
    if nearest >= 1 and abs(fps - nearest) <= FPS_SNAP_TOLERANCE * nearest:
        fps = float(nearest)

    with file_errors(path):
        skeleton = Skeleton(names=hierarchy.names, parents=hierarchy.parents,
                            offsets=hierarchy.offsets, units=None, up_axis="y", row_vector=False)
        return Motion(rotations=rotations, fps=fps, skeleton=skeleton, root_translation=translation,
                      source=str(path))


def read_hierarchy(path: str | os.PathLike) -> BvhHierarchy:
    """The HIERARCHY of a BVH file (names, parents, offsets, channels, End Sites); no MOTION needed."""
    path = Path(path)
    hierarchy, _ = _parse_hierarchy(path, _read_lines(path))
    return hierarchy


def read_end_sites(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """End Site offsets (3,) by the name of the joint they end, for `write(..., end_sites=...)`."""
    return read_hierarchy(path).end_sites


def write(motion: Motion, path: str | os.PathLike,
          end_sites: Mapping[str, ArrayLike] | None = None) -> None:
    """Write `motion` as a BVH file, atomically.

    The root gets 6 channels (``Xposition Yposition Zposition Zrotation Yrotation Xrotation``), every
    other joint 3 (``Zrotation Yrotation Xrotation``), and every leaf an End Site whose offset is
    ``end_sites[leaf name]`` if given, else zero (BVH requires the block; importers such as
    Blender's give zero-length end bones a small length of their own). Joints are written
    depth-first, children in skeleton order, which is the skeleton's own order whenever it came from
    a BVH file. A missing root translation is written as zeros.

    A ``row_vector`` skeleton (the exp-map benchmark's convention) is posed by the *transposed*
    local rotations in column-vector forward kinematics (see `motionpred.skeleton`). BVH readers
    use column vectors, so the transposed rotations, i.e. the negated axis-angles, are written: a
    BVH player then shows the same pose, and `read` returns a column-vector skeleton.
    """
    path = Path(path)
    skeleton = motion.skeleton
    for name in skeleton.names:
        if _WRITE_NAME.fullmatch(name) is None:
            raise MotionpredError(f"{path}: cannot write joint name {shown(name)} to BVH: names must be "
                                  "non-empty and hold no whitespace or braces")
    end_sites = {} if end_sites is None else dict(end_sites)
    unknown = sorted(set(end_sites) - set(skeleton.names))
    if unknown:
        raise MotionpredError(f"{path}: end_sites names joints the skeleton lacks: {', '.join(unknown)}")

    children: list[list[int]] = [[] for _ in range(len(skeleton))]
    depth = [0] * len(skeleton)  # (J,) nesting level; parents come before children
    for j in range(1, len(skeleton)):
        children[int(skeleton.parents[j])].append(j)
        depth[j] = depth[int(skeleton.parents[j])] + 1

    order: list[int] = []  # depth-first joint order of the file
    text = io.StringIO()
    text.write("HIERARCHY\n")
    # Depth-first with an explicit stack (a recursive walk overflows Python's stack on deep
    # chains): (joint, False) opens the joint's block, (joint, True) closes it after its children.
    stack = [(0, False)]
    while stack:
        joint, closing = stack.pop()
        tabs = "\t" * min(depth[joint], MAX_INDENT_DEPTH)
        if closing:
            if not children[joint]:
                site = np.zeros(3)
                if skeleton.names[joint] in end_sites:
                    site = np.asarray(end_sites[skeleton.names[joint]], dtype=np.float64).reshape(3)
                text.write(f"{tabs}\tEnd Site\n{tabs}\t{{\n{tabs}\t\tOFFSET {_format_vector(site)}\n"
                           f"{tabs}\t}}\n")
            text.write(f"{tabs}}}\n")
            continue
        order.append(joint)
        keyword = "ROOT" if joint == 0 else "JOINT"
        text.write(f"{tabs}{keyword} {skeleton.names[joint]}\n{tabs}{{\n")
        text.write(f"{tabs}\tOFFSET {_format_vector(skeleton.offsets[joint])}\n")
        channels = _WRITE_ROOT_CHANNELS if joint == 0 else _WRITE_JOINT_CHANNELS
        text.write(f"{tabs}\tCHANNELS {len(channels.split())} {channels}\n")
        stack.append((joint, True))
        stack.extend((child, False) for child in reversed(children[joint]))

    aa = motion.rotations[:, order]  # (T, J, 3) in file order
    if skeleton.row_vector:
        aa = -aa  # the transpose of a rotation is the rotation by the negated axis-angle
    with warnings.catch_warnings():
        # Gimbal lock (|Y| = 90 deg) makes the ZYX split non-unique; scipy still returns angles that
        # compose to the same matrix, which is all a BVH needs, so its warning is noise here.
        warnings.simplefilter("ignore", UserWarning)
        euler = np.rad2deg(aa_to_euler_np(aa.reshape(-1, 3), _WRITE_EULER_ORDER))  # (T*J, 3)
    num_frames = motion.num_frames
    translation = (np.zeros((num_frames, 3)) if motion.root_translation is None
                   else motion.root_translation)
    rows = np.concatenate([translation, euler.reshape(num_frames, -1)], axis=1)  # (T, 3 + 3J)

    # Enough digits that 1 / Frame Time snaps back to the same rate (and to an integer one exactly).
    text.write(f"MOTION\nFrames: {num_frames}\nFrame Time: {1.0 / motion.fps:.10f}\n")
    np.savetxt(text, rows, fmt=f"%.{WRITE_DECIMALS}f", delimiter=" ")
    with atomic_path(path) as tmp:
        tmp.write_text(text.getvalue(), encoding="utf-8")


def _format_vector(v: np.ndarray) -> str:
    return " ".join(f"{float(x):.{WRITE_DECIMALS}f}" for x in v)


def _read_lines(path: Path) -> list[str]:
    try:
        # utf-8-sig drops a byte-order mark; undecodable bytes (names in a legacy code page) must
        # not make an otherwise fine file unreadable.
        text = path.read_text(encoding="utf-8-sig", errors="replace")
    except OSError as err:
        raise MotionFileError(path, f"cannot read the file ({err.strerror or err})") from None
    if not text.strip():
        raise MotionFileError(path, "the file is empty (expected a BVH file starting with HIERARCHY)")
    return text.splitlines()


def _parse_hierarchy(path: Path, lines: list[str]) -> tuple[BvhHierarchy, int | None]:
    """Parse from the HIERARCHY line to the MOTION line. Returns the hierarchy and the 0-based index
    of the MOTION line (None when there is none)."""
    first = next(i for i, line in enumerate(lines) if line.strip())
    first_word = lines[first].split()[0]
    if first_word.upper() != "HIERARCHY":
        raise MotionFileError(path, f"no HIERARCHY section: a BVH file starts with the line "
                              f"'HIERARCHY', found {shown(lines[first].strip()[:60])}", line=first + 1)
    motion_index = next((i for i in range(first + 1, len(lines))
                         if lines[i].strip().upper() == "MOTION"), None)
    end = len(lines) if motion_index is None else motion_index
    tokens = [(tok, i + 1) for i in range(first + 1, end) for tok in _TOKEN.findall(lines[i])]
    if lines[first].split()[1:]:
        raise MotionFileError(path, f"unexpected text after HIERARCHY: {shown(lines[first].strip())}",
                              line=first + 1)

    names: list[str] = []
    index_of: dict[str, int] = {}  # name -> joint, for the duplicate check
    parents: list[int] = []
    offsets: list[np.ndarray | None] = []
    channels: list[tuple[str, ...]] = []
    end_sites: dict[str, np.ndarray] = {}
    stack: list[_Block] = []
    root_closed = False

    def expect_open_brace(k: int, after: str) -> int:
        if k >= len(tokens) or tokens[k][0] != "{":
            found = "the end of the HIERARCHY" if k >= len(tokens) else shown(tokens[k][0])
            line = tokens[min(k, len(tokens) - 1)][1]
            raise MotionFileError(path, f"expected '{{' after {after}, found {found}", line=line)
        return k + 1

    k = 0
    while k < len(tokens):
        tok, line = tokens[k]
        key = tok.upper()
        if key in ("ROOT", "JOINT"):
            if key == "ROOT" and (names or root_closed):
                raise MotionFileError(path, "a second ROOT: motionpred reads BVH files with one "
                                      "skeleton (one ROOT)", line=line)
            if key == "JOINT" and (not stack or stack[-1].joint < 0):
                where = "inside an End Site" if stack else "outside the ROOT's block"
                raise MotionFileError(path, f"JOINT {where}", line=line)
            # The name is the rest of the line up to a brace (names with spaces exist in the wild).
            k += 1
            name_parts = []
            while k < len(tokens) and tokens[k][1] == line and tokens[k][0] not in "{}":
                name_parts.append(tokens[k][0])
                k += 1
            name = " ".join(name_parts)
            if not name:
                raise MotionFileError(path, f"{tok} without a name", line=line)
            if name in index_of:
                raise MotionFileError(path, f"joint name {shown(name)} appears twice (first at joint "
                                      f"{index_of[name]})", line=line)
            parents.append(stack[-1].joint if stack else -1)
            index_of[name] = len(names)
            names.append(name)
            offsets.append(None)
            channels.append(())
            k = expect_open_brace(k, f"{tok} {cut(name)}")
            stack.append(_Block(joint=len(names) - 1, line=line, title=f"{tok} {cut(name)}"))
        elif key == "END":
            if k + 1 >= len(tokens) or tokens[k + 1][0].upper() != "SITE":
                raise MotionFileError(path, f"expected 'End Site', found {shown(tok)} alone", line=line)
            if not stack or stack[-1].joint < 0:
                raise MotionFileError(path, "End Site outside a joint's block", line=line)
            owner = stack[-1].joint
            k = expect_open_brace(k + 2, "End Site")
            stack.append(_Block(joint=-1, line=line, title=f"End Site of {cut(names[owner])}", owner=owner))
        elif key == "OFFSET":
            if not stack:
                raise MotionFileError(path, "OFFSET outside any joint's block", line=line)
            values = tokens[k + 1:k + 4]
            if len(values) < 3 or any(v[1] != line for v in values):
                raise MotionFileError(path, f"OFFSET needs 3 numbers on its line, found "
                                      f"{shown(lines[line - 1].strip())}", line=line)
            stack[-1].offset = _floats(path, [v[0] for v in values], line, "OFFSET")
            k += 4
        elif key == "CHANNELS":
            if not stack or stack[-1].joint < 0:
                raise MotionFileError(path, "CHANNELS outside a joint's block (End Sites have none)",
                                      line=line)
            count_tok = tokens[k + 1][0] if k + 1 < len(tokens) else ""
            count = whole_number(count_tok)
            if count is None:
                raise MotionFileError(path, f"CHANNELS must be followed by the number of channels, "
                                      f"found {shown(count_tok)}", line=line)
            chans = []
            for name_tok, name_line in tokens[k + 2:k + 2 + count]:
                canonical = _CHANNELS.get(name_tok.lower())
                if canonical is None and name_line != line:
                    break  # the line ended before `count` names: reported below, at the CHANNELS line
                if canonical is None:
                    raise MotionFileError(path, f"unknown channel name {shown(name_tok)} (known: "
                                          f"{', '.join(_CHANNEL_NAMES)})", line=name_line)
                chans.append(canonical)
            if len(chans) < count:
                raise MotionFileError(path, f"CHANNELS {count} lists only {len(chans)} channel "
                                      f"name(s): {listed(chans, sep=' ') or '(none)'}", line=line)
            positions = [c for c in chans if c in _POSITION_AXIS]
            if len(set(positions)) < len(positions):  # rotations may repeat an axis (ZXZ); positions not
                raise MotionFileError(path, "a position channel is listed twice: "
                                      f"{listed(chans, sep=' ')}", line=line)
            channels[stack[-1].joint] = tuple(chans)
            k += 2 + count
        elif tok == "}":
            if not stack:
                raise MotionFileError(path, "unbalanced braces: '}' without a matching '{'", line=line)
            block = stack.pop()
            if block.offset is None:
                raise MotionFileError(path, f"{block.title} (line {block.line}) has no OFFSET",
                                      line=line)
            if block.joint >= 0:
                offsets[block.joint] = block.offset
                root_closed = root_closed or block.joint == 0
            elif names[block.owner] not in end_sites:  # a second End Site of one joint: keep the first
                end_sites[names[block.owner]] = block.offset
            k += 1
        elif tok == "{":
            raise MotionFileError(path, "unbalanced braces: '{' that opens no ROOT, JOINT or End Site",
                                  line=line)
        else:
            raise MotionFileError(path, f"unexpected {shown(tok)} in the HIERARCHY (expected ROOT, "
                                  "JOINT, End Site, OFFSET, CHANNELS or a brace)", line=line)

    if stack:
        block = stack[-1]
        until = "the MOTION line" if motion_index is not None else "the end of the file"
        raise MotionFileError(path, f"unbalanced braces: the '{{' of {block.title} is never closed "
                              f"before {until}", line=block.line)
    if not names:
        raise MotionFileError(path, "the HIERARCHY has no ROOT", line=first + 1)
    hierarchy = BvhHierarchy(names=names, parents=parents,
                             offsets=np.stack(offsets).astype(np.float64),  # every block closed: set
                             channels=channels, end_sites=end_sites)
    return hierarchy, motion_index


def _floats(path: Path, tokens: list[str], line: int, what: str) -> np.ndarray:
    """Numbers that are finite and within MAX_LENGTH (OFFSETs)."""
    try:
        values = np.array([float(t) for t in tokens])
    except ValueError:
        raise MotionFileError(path, f"{what} values must be numbers, found {shown(' '.join(tokens))}",
                              line=line) from None
    if not np.isfinite(values).all():
        raise MotionFileError(path, f"{what} values must be finite, found {shown(' '.join(tokens))}",
                              line=line)
    if not (np.abs(values) <= MAX_LENGTH).all():
        raise MotionFileError(path, f"{what} values must lie within +-{MAX_LENGTH:g} (MAX_LENGTH), found "
                              f"{shown(' '.join(tokens))}", line=line)
    return values


def _parse_motion_header(path: Path, lines: list[str], motion_index: int) -> tuple[int, float, int]:
    """`Frames: N` and `Frame Time: dt` after the MOTION line. Returns (N, dt, 0-based index of the
    first data line)."""
    if lines[motion_index].split()[1:]:
        raise MotionFileError(path, "unexpected text after MOTION", line=motion_index + 1)
    header = list(itertools.islice((i for i in range(motion_index + 1, len(lines)) if lines[i].strip()), 2))
    if len(header) < 2:
        raise MotionFileError(path, "the MOTION section needs 'Frames: N' and 'Frame Time: dt' lines",
                              line=motion_index + 1)
    frames_match = _FRAMES.match(lines[header[0]])
    if frames_match is None:
        raise MotionFileError(path, f"expected 'Frames: N' after MOTION, found "
                              f"{shown(lines[header[0]].strip()[:60])}", line=header[0] + 1)
    num_frames = whole_number(frames_match.group(1))
    if num_frames is None:
        raise MotionFileError(path, f"the frame count must be a whole number, found "
                              f"{shown(frames_match.group(1))}", line=header[0] + 1)
    if num_frames == 0:
        raise MotionFileError(path, "Frames: 0 - the file holds no motion", line=header[0] + 1)
    time_match = _FRAME_TIME.match(lines[header[1]])
    if time_match is None:
        raise MotionFileError(path, f"expected 'Frame Time: dt' after 'Frames:', found "
                              f"{shown(lines[header[1]].strip()[:60])}", line=header[1] + 1)
    try:
        frame_time = float(time_match.group(1))
    except ValueError:
        frame_time = float("nan")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise MotionFileError(path, f"Frame Time must be a positive number of seconds, found "
                              f"{shown(time_match.group(1))}", line=header[1] + 1)
    if not 1.0 / MAX_FPS <= frame_time <= 1.0 / MIN_FPS:
        raise MotionFileError(path, f"Frame Time must lie between {1.0 / MAX_FPS:g} and "
                              f"{1.0 / MIN_FPS:g} s (a frame rate of {MIN_FPS:g} to {MAX_FPS:g} fps), found "
                              f"{shown(time_match.group(1))}", line=header[1] + 1)
    return num_frames, frame_time, header[1] + 1


def _parse_values(path: Path, lines: list[str], data_start: int, num_frames: int,
                  hierarchy: BvhHierarchy) -> np.ndarray:
    """The channel values (T, C) of the MOTION block, one frame per line."""
    num_channels = hierarchy.num_channels
    if num_channels == 0:
        raise MotionFileError(path, "no joint has CHANNELS, so frames hold nothing to read")
    data = lines[data_start:]
    values = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # loadtxt warns on input without data; checked below
            values = np.loadtxt(data, dtype=np.float64, comments=None, ndmin=2)
    except ValueError:
        pass  # a ragged or non-numeric block: the scan below says where
    if (values is None or values.shape != (num_frames, num_channels)
            or not (np.abs(values) <= _channel_bounds(hierarchy)).all()):  # NaN compares False
        _explain_bad_values(path, lines, data_start, num_frames, hierarchy)
    return values


def _channel_bounds(hierarchy: BvhHierarchy) -> np.ndarray:
    """(C,) the largest |value| of each channel: MAX_LENGTH for positions, MAX_ROTATION_DEGREES
    for rotations."""
    return np.array([MAX_LENGTH if chan in _POSITION_AXIS else MAX_ROTATION_DEGREES
                     for chans in hierarchy.channels for chan in chans])


def _explain_bad_values(path: Path, lines: list[str], data_start: int, num_frames: int,
                        hierarchy: BvhHierarchy) -> None:
    """Find the first problem in the MOTION block, line by line, and raise it."""
    labels = [f"{cut(name)} {chan}" for name, chans in zip(hierarchy.names, hierarchy.channels)
              for chan in chans]  # (C,) what each column is, for messages
    bounds = _channel_bounds(hierarchy)  # (C,)
    frame = 0
    for i in range(data_start, len(lines)):
        row = lines[i].split()
        if not row:
            continue
        frame += 1
        if len(row) != len(labels):
            raise MotionFileError(path, f"frame {frame} has {len(row)} values, expected {len(labels)} "
                                  "(one per channel of the HIERARCHY)", line=i + 1)
        for c, tok in enumerate(row):
            try:
                value = float(tok)
            except ValueError:
                raise MotionFileError(path, f"non-numeric value {shown(tok)} in frame {frame} "
                                      f"(channel {c + 1}: {labels[c]})", line=i + 1) from None
            if not np.isfinite(value):
                raise MotionFileError(path, f"value {shown(tok)} in frame {frame} is not finite "
                                      f"(channel {c + 1}: {labels[c]})", line=i + 1)
            if abs(value) > bounds[c]:
                unit, name = (("units", "MAX_LENGTH") if labels[c].endswith("position")
                              else ("degrees", "MAX_ROTATION"))
                raise MotionFileError(path, f"value {shown(tok)} in frame {frame} is beyond +-{bounds[c]:g} "
                                      f"{unit} ({name}; channel {c + 1}: {labels[c]})", line=i + 1)
    frames_line = next(i for i in range(data_start - 1, -1, -1) if _FRAMES.match(lines[i])) + 1
    if frame != num_frames:
        raise MotionFileError(path, f"'Frames: {num_frames}' but {frame} frame rows follow",
                              line=frames_line)
    raise MotionFileError(path, "the MOTION block could not be read as numbers", line=frames_line)


def _channels_to_motion(path: Path, values: np.ndarray,
                        hierarchy: BvhHierarchy) -> tuple[np.ndarray, np.ndarray | None]:
    """Channel values (T, C) -> local axis-angle rotations (T, J, 3) and root translation (T, 3)."""
    num_frames, num_joints = values.shape[0], len(hierarchy.names)
    # Joints sharing a rotation-channel order are converted together: (T * k, n) angles per call.
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    translation = None
    dropped: list[str] = []
    column = 0
    for j, chans in enumerate(hierarchy.channels):
        rot_columns = [column + c for c, name in enumerate(chans) if name.endswith("rotation")]
        order = "".join(name[0] for name in chans if name.endswith("rotation"))
        if order:
            joints, columns = groups.setdefault(order, ([], []))
            joints.append(j)
            columns.append(rot_columns)
        for c, name in enumerate(chans):
            if name in _POSITION_AXIS:
                if j == 0:
                    if translation is None:
                        translation = np.zeros((num_frames, 3))
                    translation[:, _POSITION_AXIS[name]] = values[:, column + c]
                elif np.any(values[:, column + c] != 0):
                    dropped.append(hierarchy.names[j])
        column += len(chans)
    if dropped:
        warnings.warn(f"{path}: non-root joints with moving position channels "
                      f"({listed(dict.fromkeys(dropped))}); a Motion keeps only their rotation, "
                      "so their translation is dropped", stacklevel=3)

    rotations = np.zeros((num_frames, num_joints, 3))  # joints without rotation channels: identity
    for order, (joints, columns) in groups.items():
        angles = values[:, np.array(columns)]  # (T, k, n), n = len(order)
        # canonical channel names: `order` is upper case, i.e. intrinsic, as BVH composes them
        quat = euler_to_quat_np(np.deg2rad(angles.reshape(-1, len(order))), order)  # (T*k, 4)
        rotations[:, joints] = quat_to_aa_np(quat).reshape(num_frames, len(joints), 3)
    return rotations, translation


# The names this module defined before `motionpred.rotations` held the conversions, kept for the
# code written against them; new code calls `rotations.euler_to_quat_np` / `rotations.quat_to_aa_np`.
quat_to_aa = quat_to_aa_np


def intrinsic_euler_to_quat(angles: np.ndarray, order: str) -> np.ndarray:
    """`rotations.euler_to_quat_np` with `order` read as intrinsic whatever its case:
    angles (..., n) radians -> (..., 4) quaternions (x, y, z, w)."""
    return euler_to_quat_np(angles, order.upper())
