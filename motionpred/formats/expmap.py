"""Exp-map text files: the CMU benchmark of Li et al. (117 columns) and Human3.6M (99 columns).

One frame per line, comma-separated floats: columns 0-2 the root position, then 3 exponential-map
(axis-angle, radians) values per joint, joint j in columns 3 + 3j .. 5 + 3j; joint 0 is the root
rotation. The layout is chosen by the column count:

- 117 = 3 + 38 x 3: the CMU benchmark, on `skeletons.cmu_expmap_skeleton()`; 120 fps by default
  (the benchmark's recordings are CMU's 120 fps captures).
- 99 = 3 + 32 x 3: Human3.6M, on `skeletons.h36m_expmap_skeleton()`; 50 fps by default (the
  exp-map release of Human3.6M is at 50 fps; benchmark code often keeps every second frame).

The files store no frame rate, so `read(path, fps=...)` overrides the default. Rotations are the
numbers in the file, unchanged: both benchmarks use a row-vector convention, which the skeleton's
`row_vector=True` carries to forward kinematics. Blank lines (empty or whitespace only) are skipped; line numbers in errors count every line.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from motionpred.errors import MotionFileError
from motionpred.formats import skeletons
from motionpred.formats._common import file_errors, shown
from motionpred.motion import MAX_ROTATION, Motion, fps_problem
from motionpred.skeleton import MAX_LENGTH, Skeleton

ROOT_POSITION_COLUMNS = 3  # columns 0-2
VALUES_PER_JOINT = 3  # one exp-map vector per joint


@dataclass(frozen=True)
class Layout:
    name: str
    num_joints: int
    default_fps: float
    skeleton: Callable[[], Skeleton]

    @property
    def num_columns(self) -> int:
        return ROOT_POSITION_COLUMNS + VALUES_PER_JOINT * self.num_joints


CMU_LAYOUT = Layout("CMU exp-map benchmark", len(skeletons.CMU_EXPMAP_NAMES), 120.0,
                    skeletons.cmu_expmap_skeleton)
H36M_LAYOUT = Layout("Human3.6M exp-map", len(skeletons.H36M_EXPMAP_NAMES), 50.0,
                     skeletons.h36m_expmap_skeleton)
LAYOUTS: dict[int, Layout] = {layout.num_columns: layout for layout in (CMU_LAYOUT, H36M_LAYOUT)}


def _expected_columns() -> str:
    return " or ".join(f"{n} ({layout.name}: {ROOT_POSITION_COLUMNS} root position + "
                       f"{layout.num_joints} joints x {VALUES_PER_JOINT})"
                       for n, layout in LAYOUTS.items())


def read(path: str | os.PathLike, fps: float | None = None) -> Motion:
    """Read an exp-map text file.

    Returns a Motion with rotations (T, J, 3) = columns 3.. reshaped per joint, root_translation
    (T, 3) = columns 0-2, and the layout's skeleton; fps is `fps` or the layout's default.
    Raises MotionFileError naming the file and, where it applies, the line.
    """
    path = Path(path)
    data = _parse(path)  # (T, C)
    num_frames, num_columns = data.shape
    layout = LAYOUTS.get(num_columns)
    if layout is None:
        raise MotionFileError(path, f"{num_columns} columns per line; expected {_expected_columns()}",
                              line=_line_of_row(path, 0))
    if fps is not None and fps_problem(fps) is not None:
        raise MotionFileError(path, f"the fps asked for (exp-map files do not store one): "
                              f"{fps_problem(fps)}")
    # (C,) the largest |value| of each column: root position, then exp-map radians
    bounds = np.full(num_columns, MAX_ROTATION)
    bounds[:ROOT_POSITION_COLUMNS] = MAX_LENGTH
    beyond = np.abs(data) > bounds  # (T, C); `_parse` refused NaN and Inf
    if beyond.any():
        row, col = (int(i) for i in np.unravel_index(np.argmax(beyond), beyond.shape))
        what = ("a root position (MAX_LENGTH)" if col < ROOT_POSITION_COLUMNS
                else "an exp-map value in radians (MAX_ROTATION)")
        raise MotionFileError(path, f"column {col + 1} is {data[row, col]:g}, beyond +-{bounds[col]:g} "
                              f"for {what}", line=_line_of_row(path, row))
    rotations = data[:, ROOT_POSITION_COLUMNS:].reshape(num_frames, layout.num_joints, VALUES_PER_JOINT)
    with file_errors(path):
        return Motion(rotations=rotations, fps=layout.default_fps if fps is None else float(fps),
                      skeleton=layout.skeleton(),
                      root_translation=data[:, :ROOT_POSITION_COLUMNS].copy(), source=str(path))


def _parse(path: Path) -> np.ndarray:
    """All numbers of the file as (T, C) float64, validated; bad input raises MotionFileError.

    numpy's C text parser is the fast path (the 96-file CMU set in about half a second). Only when
    it fails, or finds NaN/Inf, is the file re-read line by line in Python, to name the bad line
    (or to read a file the fast parser refuses but which is fine, e.g. whitespace-only lines).
    """
    try:
        with warnings.catch_warnings():
            # an empty file makes loadtxt warn; it is reported as an error below
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(path, delimiter=",", comments=None, dtype=np.float64, ndmin=2,
                              encoding="latin-1")
    except OSError as err:
        raise MotionFileError(path, f"cannot read file ({err.strerror or err})") from None
    except ValueError:
        data = _parse_slowly(path)
    if data.size == 0:
        raise MotionFileError(path, "empty file: no frames")
    finite = np.isfinite(data)
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        raise MotionFileError(path, f"column {col + 1} is {data[row, col]}; values must be finite",
                              line=_line_of_row(path, int(row)))
    return data


def _data_lines(path: Path) -> Iterator[tuple[int, str]]:
    """(line number from 1, line) for every line that is not blank."""
    with open(path, encoding="latin-1", newline=None) as f:
        for number, line in enumerate(f, start=1):
            if line.strip():
                yield number, line


def _line_of_row(path: Path, row: int) -> int | None:
    """The file line holding data row `row` (blank lines are not rows)."""
    for i, (number, _) in enumerate(_data_lines(path)):
        if i == row:
            return number
    return None


def _parse_slowly(path: Path) -> np.ndarray:
    """The (T, C) table parsed in Python, raising MotionFileError at the first malformed line."""
    rows: list[list[float]] = []
    for number, line in _data_lines(path):
        tokens = line.rstrip("\r\n").split(",")
        if not rows:
            if len(tokens) not in LAYOUTS:
                raise MotionFileError(path, f"{len(tokens)} columns; expected {_expected_columns()}",
                                      line=number)
        elif len(tokens) != len(rows[0]):
            raise MotionFileError(path, f"{len(tokens)} columns, but the lines before have "
                                  f"{len(rows[0])}", line=number)
        row = []
        for col, token in enumerate(tokens, start=1):
            try:
                if "_" in token:  # float() accepts "1_000"; a number table should not
                    raise ValueError(token)
                value = float(token)
            except ValueError:
                raise MotionFileError(path, f"column {col} is {shown(token.strip())}, not a number",
                                      line=number) from None
            if not math.isfinite(value):
                raise MotionFileError(path, f"column {col} is {value}; values must be finite",
                                      line=number)
            row.append(value)
        rows.append(row)
    if not rows:
        return np.empty((0, 0))
    return np.array(rows, dtype=np.float64)  # (T, C)
