"""motionpred's own `.npz`: one Motion with its skeleton, readable by plain numpy without pickle.

Keys (every value a plain numeric, bool or unicode array, so `np.load(path, allow_pickle=False)`
reads it anywhere):

| key | shape, dtype | meaning |
|---|---|---|
| `rotations` | (T, J, 3) float64 | axis-angle, radians |
| `fps` | () float64 | frames per second |
| `names` | (J,) unicode | joint names |
| `parents` | (J,) int64 | parent index, -1 for the root |
| `offsets` | (J, 3) float64 | rest offset of each joint from its parent |
| `root_translation` | (T, 3) float64, or (0, 3) for "none" | root translation, skeleton units |
| `units` | () unicode | length unit, "" when unknown |
| `up_axis` | () unicode | "x", "y" or "z" |
| `row_vector` | () bool | the skeleton's rotation convention (see motionpred.skeleton) |
| `version` | () int64 | this layout's version, 1 |

A clip without root translation is stored as a (0, 3) array, so a (0, 3) array reads back as
None (a clip of zero frames therefore never has a translation). `read` requires `rotations`,
`fps`, `names`, `parents` and `offsets`; the others default to none, "", "y", False and 1.
The clip's `source` is not stored: a read clip's source is the file it was read from.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from motionpred._io import atomic_path
from motionpred.errors import MotionFileError
from motionpred.formats import open_npz
from motionpred.formats._common import file_errors, listed
from motionpred.motion import Motion, fps_problem
from motionpred.skeleton import Skeleton

VERSION = 1
REQUIRED_KEYS = ("rotations", "fps", "names", "parents", "offsets")


def write(motion: Motion, path: str | os.PathLike) -> None:
    """Write `motion` to `path` atomically (a killed write never leaves a partial file)."""
    skeleton = motion.skeleton
    trans = motion.root_translation
    arrays = {
        "rotations": np.asarray(motion.rotations, dtype=np.float64),  # (T, J, 3)
        "fps": np.array(motion.fps, dtype=np.float64),
        "names": np.array(skeleton.names, dtype=np.str_),  # (J,) '<U..', not object: no pickle
        "parents": np.asarray(skeleton.parents, dtype=np.int64),
        "offsets": np.asarray(skeleton.offsets, dtype=np.float64),  # (J, 3)
        "root_translation": (np.zeros((0, 3)) if trans is None
                             else np.asarray(trans, dtype=np.float64)),  # (T, 3) | (0, 3)
        "units": np.array(skeleton.units or "", dtype=np.str_),
        "up_axis": np.array(skeleton.up_axis, dtype=np.str_),
        "row_vector": np.array(bool(skeleton.row_vector)),
        "version": np.array(VERSION, dtype=np.int64),
    }
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)


def read(path: str | os.PathLike) -> Motion:
    """Read a file written by `write` (or by any tool following the key table above)."""
    path = Path(path)
    with open_npz(path) as npz:
        keys = set(npz.files)
        for key in REQUIRED_KEYS:
            if key not in keys:
                raise MotionFileError(path, f"missing; a motionpred .npz holds {', '.join(REQUIRED_KEYS)} "
                                      f"(keys found: [{listed(sorted(keys), quote=True)}])", key=key)
        values = {key: npz[key] for key in keys}

    version = int(_scalar(path, values, "version", "iu", VERSION))
    if version > VERSION:
        raise MotionFileError(path, f"layout version {version} is newer than this motionpred reads "
                              f"({VERSION}); upgrade motionpred", key="version")
    rotations = _numbers(path, values, "rotations")
    if rotations.ndim != 3 or rotations.shape[2] != 3:
        raise MotionFileError(path, f"shape {rotations.shape}; expected (T, J, 3)", key="rotations")
    num_frames, num_joints = rotations.shape[:2]
    names = values["names"]
    if names.dtype.kind not in "US" or names.shape != (num_joints,):
        raise MotionFileError(path, f"{names.dtype} of shape {names.shape}; expected ({num_joints},) "
                              "strings, one per joint of 'rotations'", key="names")
    parents = values["parents"]
    if parents.dtype.kind not in "iu" or parents.shape != (num_joints,):
        raise MotionFileError(path, f"{parents.dtype} of shape {parents.shape}; expected ({num_joints},) "
                              "integers", key="parents")
    offsets = _numbers(path, values, "offsets")
    if offsets.shape != (num_joints, 3):
        raise MotionFileError(path, f"shape {offsets.shape}; expected ({num_joints}, 3)", key="offsets")
    trans = None
    if "root_translation" in values:
        trans = _numbers(path, values, "root_translation")
        if trans.shape == (0, 3):
            trans = None
        elif trans.shape != (num_frames, 3):
            raise MotionFileError(path, f"shape {trans.shape}; expected ({num_frames}, 3), or (0, 3) "
                                  "for none", key="root_translation")
    fps = float(_scalar(path, values, "fps", "fiu", None))
    problem = fps_problem(fps)
    if problem is not None:
        raise MotionFileError(path, problem, key="fps")
    units = str(_scalar(path, values, "units", "US", "")) or None
    up_axis = str(_scalar(path, values, "up_axis", "US", "y"))
    row_vector = bool(_scalar(path, values, "row_vector", "b", False))

    with file_errors(path):
        skeleton = Skeleton(names=[_text(n) for n in names.tolist()], parents=parents, offsets=offsets,
                            units=units, up_axis=up_axis, row_vector=row_vector)
        return Motion(rotations=rotations, fps=fps, skeleton=skeleton, root_translation=trans,
                      source=str(path))


def _numbers(path: Path, values: dict[str, np.ndarray], key: str) -> np.ndarray:
    value = values[key]
    if value.dtype.kind not in "fiu":
        raise MotionFileError(path, f"expected numbers, found dtype {value.dtype}", key=key)
    return value.astype(np.float64)


def _scalar(path: Path, values: dict[str, np.ndarray], key: str, kinds: str, default):
    """The single value of a 0-d (or 1-element) array of one of `kinds`, or `default` if absent."""
    if key not in values:
        if default is None:
            raise MotionFileError(path, "missing", key=key)
        return default
    value = values[key]
    if value.size != 1 or value.dtype.kind not in kinds:
        raise MotionFileError(path, f"expected a single value, found {value.dtype} of shape {value.shape}",
                              key=key)
    item = value.reshape(()).item()
    return _text(item) if isinstance(item, bytes) else item


def _text(item: str | bytes) -> str:
    return item.decode("utf-8", errors="replace") if isinstance(item, bytes) else str(item)
