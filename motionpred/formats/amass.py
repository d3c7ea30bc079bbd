"""AMASS `.npz` files (SMPL-H, SMPL or SMPL-X poses) -> 24-joint SMPL `Motion`.

Keys read
- `poses` (N, 156) SMPL-H (52 joints x 3: 22 body, 15 left-hand, 15 right-hand), (N, 72) SMPL
  (24 joints x 3) or (N, 165) SMPL-X (55 joints x 3: 22 body, jaw, 2 eyes, 15 + 15 hand joints);
  axis-angle, radians. Joint 0 is the root orientation, which maps the body into AMASS's z-up world.
- `trans` (N, 3): the root translation in metres; optional (root_translation None without it).
- `mocap_framerate` (older releases) or `mocap_frame_rate` (newer, SMPL-X): float, e.g. 120.00004.
  `read(path, fps=...)` overrides it, and then the file need not have one.
- `gender`: str, bytes or a 0-d string array; not part of `Motion`; `read_gender` decodes it.
- `betas`, `dmpls` are ignored: the skeleton is the SMPL template's (skeletons.smpl_skeleton),
  not the subject's shape.

From SMPL-H/SMPL-X to SMPL: the 22 body joints are kept as they are; SMPL's left_hand and
right_hand joints take the first joint of each hand (left_index1 / right_index1; for SMPL-H
pose columns 66:69 and 111:114). fairmotion's AMASS loader keeps only the 22 body joints; the
hand mapping is the usual SMPL-H -> SMPL reduction and an approximation (see skeletons.py).

Files are opened with `np.load(allow_pickle=False)`: a key that would need pickle is refused
with a clear error rather than unpickled.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from motionpred.errors import MotionFileError
from motionpred.formats import open_npz, skeletons
from motionpred.formats._common import file_errors, listed
from motionpred.formats._npz_archive import NpzArchive
from motionpred.motion import (MAX_ROTATION, Motion, first_out_of_bounds, fps_problem,
                               out_of_bounds_problem)
from motionpred.skeleton import MAX_LENGTH

AXIS_ANGLE = 3  # values per joint in `poses`
FRAMERATE_KEYS = ("mocap_framerate", "mocap_frame_rate")  # older / newer AMASS releases

# poses columns -> (model name, first left-hand joint, first right-hand joint); None for SMPL,
# whose 24 joints are taken as they are
POSE_LAYOUTS: dict[int, tuple[str, int | None, int | None]] = {
    skeletons.SMPLH_NUM_JOINTS * AXIS_ANGLE: ("SMPL-H", skeletons.SMPLH_LEFT_HAND_FIRST_JOINT,
                                              skeletons.SMPLH_RIGHT_HAND_FIRST_JOINT),
    len(skeletons.SMPL_NAMES) * AXIS_ANGLE: ("SMPL", None, None),
    # SMPL-X: 22 body joints, jaw (22), left eye (23), right eye (24), then each hand's 15 joints
    55 * AXIS_ANGLE: ("SMPL-X", 25, 40),
}


def read(path: str | os.PathLike, fps: float | None = None) -> Motion:
    """Read an AMASS .npz as a 24-joint SMPL Motion.

    Returns rotations (N, 24, 3) axis-angle radians, root_translation (N, 3) metres or None,
    fps from the file (or `fps`), skeleton `smpl_skeleton(up_axis="z")`.
    """
    path = Path(path)
    with open_npz(path) as npz:
        keys = set(npz.files)
        if "poses" not in keys:
            hint = (" (this looks like an AMASS shape file: betas and gender only)"
                    if keys and keys <= {"betas", "gender"} else "")
            raise MotionFileError(path, f"no 'poses' array{hint}; keys found: "
                                  f"[{listed(sorted(keys), quote=True)}]", key="poses")
        poses = _array(npz, path, "poses")
        trans = _array(npz, path, "trans") if "trans" in keys else None
        frame_rate = _frame_rate(npz, path, keys) if fps is None else None

    if poses.ndim != 2 or poses.shape[1] not in POSE_LAYOUTS:
        expected = ", ".join(f"(N, {n}) {model}" for n, (model, _, _) in POSE_LAYOUTS.items())
        raise MotionFileError(path, f"shape {poses.shape}; expected {expected}", key="poses")
    _check_bounded(path, "poses", poses, MAX_ROTATION, "rad (MAX_ROTATION)")
    num_frames = poses.shape[0]
    if num_frames == 0:
        raise MotionFileError(path, "no frames (shape (0, ...))", key="poses")
    model, left_hand, right_hand = POSE_LAYOUTS[poses.shape[1]]
    joints = poses.reshape(num_frames, -1, AXIS_ANGLE)  # (N, 52 | 24 | 55, 3)
    if left_hand is None:
        rotations = joints.copy()
    else:
        rotations = np.concatenate([joints[:, :skeletons.SMPL_NUM_BODY_JOINTS],
                                    joints[:, [left_hand, right_hand]]], axis=1)  # (N, 24, 3)

    if trans is not None:
        if trans.shape != (num_frames, 3):
            raise MotionFileError(path, f"shape {trans.shape}; expected ({num_frames}, 3) to match "
                                  f"the {num_frames} frames of 'poses'", key="trans")
        _check_bounded(path, "trans", trans, MAX_LENGTH, "m (MAX_LENGTH)")

    if fps is None:
        fps = frame_rate
    elif fps_problem(fps) is not None:
        raise MotionFileError(path, f"the fps asked for: {fps_problem(fps)}")
    with file_errors(path):
        return Motion(rotations=rotations, fps=float(fps), skeleton=skeletons.smpl_skeleton(up_axis="z"),
                      root_translation=trans, source=str(path))


def read_gender(path: str | os.PathLike) -> str | None:
    """The file's `gender` as text ("male", "female", "neutral"), or None when it has none.

    AMASS stores it as str, bytes, or a 0-d unicode/bytes array depending on the release.
    """
    path = Path(path)
    with open_npz(path) as npz:
        if "gender" not in npz.files:
            return None
        value = _array(npz, path, "gender")
    if value.dtype.kind not in "US" or value.size != 1:
        raise MotionFileError(path, f"expected a string, found {value.dtype} of shape {value.shape}",
                              key="gender")
    item = value.reshape(()).item()
    return item.decode("utf-8", errors="replace") if isinstance(item, bytes) else str(item)


def _array(npz: NpzArchive, path: Path, key: str) -> np.ndarray:
    """One array of the archive; keys that are not numbers (but `gender`, a string) raise."""
    value = npz[key]
    if key not in ("gender",) and value.dtype.kind not in "fiub":
        raise MotionFileError(path, f"expected numbers, found dtype {value.dtype}", key=key)
    return value.astype(np.float64) if value.dtype.kind in "fiub" else value


def _frame_rate(npz: NpzArchive, path: Path, keys: set[str]) -> float:
    for key in FRAMERATE_KEYS:
        if key in keys:
            value = _array(npz, path, key)
            if value.size != 1:
                raise MotionFileError(path, f"expected one number, found shape {value.shape}", key=key)
            rate = float(value.reshape(()))
            problem = fps_problem(rate)
            if problem is not None:
                raise MotionFileError(path, problem, key=key)
            return rate
    raise MotionFileError(path, f"no frame rate: neither of {', '.join(FRAMERATE_KEYS)} is present "
                          f"(pass fps=... to read it anyway); keys found: "
                          f"[{listed(sorted(keys), quote=True)}]",
                          key=FRAMERATE_KEYS[0])


def _check_bounded(path: Path, key: str, values: np.ndarray, bound: float, unit: str) -> None:
    bad = first_out_of_bounds(values, bound)
    if bad is not None:
        index, value = bad
        raise MotionFileError(path, out_of_bounds_problem("values", f"index {index}", value, bound, unit),
                              key=key)
