"""Motion: one clip of joint rotations on a skeleton, with resampling to a target frame rate."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from motionpred.errors import MotionpredError
from motionpred.rotations import slerp_aa_np
from motionpred.skeleton import MAX_LENGTH, Skeleton, short_name

# A source/target fps ratio this close to an integer k is treated as exact decimation by k:
# AMASS stores rates such as 120.00004, which must decimate to 60 fps, not be interpolated.
INTEGER_RATIO_TOLERANCE = 1e-3

# Plausible frame rates. Optical mocap records at 30-2000 Hz (Vicon and Qualisys reach ~10 kHz at
# reduced resolution), video at 24-240; 1e5 leaves a factor of ten above all of them. Below, one
# frame per 1000 s is no longer motion. The bounds exist to refuse a corrupt header (BVH
# `Frame Time: 1e-320` is 1e320 fps, `1e300` is 1e-300 fps) at the file, not to second-guess data.
MIN_FPS = 1e-3
MAX_FPS = 1e5

# The largest |value| of an axis-angle component, radians. Real exp maps lie within a few
# multiples of pi (unwrapped ones drift to some tens of pi); 1000 rad is 159 turns, and still
# spaced 6e-5 rad apart in the float32 the prepared dataset stores, so nothing real is refused,
# while 1e300 (whose squares overflow the dataset's statistics) is.
MAX_ROTATION = 1e3

# resample() refuses to make more than this many rotation values (frames x joints x 3): 2 GiB of
# float64 before slerp's temporaries. A 4-hour SMPL-H clip at 120 fps is 2^26 values, so even 4x
# upsampling of it passes; `--fps 1e9` on a 10 s clip (3.4e11 values) is refused before allocating.
MAX_RESAMPLED_VALUES = 2 ** 28


def fps_problem(fps: float) -> str | None:
    """What is wrong with `fps` as a frame rate (not a number, not finite, not positive, outside
    [MIN_FPS, MAX_FPS]), or None when it is plausible. Readers raise it naming the file and key."""
    try:
        fps = float(fps)
    except (TypeError, ValueError, OverflowError):
        return f"frame rate must be a number, got {fps!r}"
    if not math.isfinite(fps):
        return f"frame rate must be a finite number, got {fps}"
    if fps <= 0:
        return f"frame rate must be positive, got {fps:g} fps"
    if not MIN_FPS <= fps <= MAX_FPS:
        return f"frame rate must lie between {MIN_FPS:g} and {MAX_FPS:g} fps, got {fps:g} fps"
    return None


def first_out_of_bounds(values: np.ndarray, bound: float) -> tuple[tuple[int, ...], float] | None:
    """The index and value of the first entry of `values` that is NaN, infinite or beyond
    +-`bound`, or None when there is none. Readers use it to name the line or key of the value."""
    bad = ~(np.abs(values) <= bound)  # (...) NaN compares False, so it is caught too
    if not bad.any():
        return None
    index = tuple(int(i) for i in np.unravel_index(np.argmax(bad), bad.shape))  # argmax: first True
    return index, float(values[index])


def out_of_bounds_problem(what: str, location: str, value: float, bound: float, unit: str) -> str:
    """The message for a value `first_out_of_bounds` found: "{what} contain NaN or Inf: {location}
    is nan" or "{what} beyond +-{bound} {unit}: {location} is 1e+300"."""
    if not math.isfinite(value):
        return f"{what} contain NaN or Inf: {location} is {value}"
    return f"{what} beyond +-{bound:g} {unit}: {location} is {value:g}"


@dataclass(eq=False)
class Motion:
    rotations: np.ndarray  # (T, J, 3) axis-angle, radians
    fps: float
    skeleton: Skeleton
    root_translation: np.ndarray | None = None  # (T, 3) in the skeleton's units
    source: str = ""  # where the clip came from (a path), for messages and provenance

    def __post_init__(self) -> None:
        self.rotations = np.asarray(self.rotations, dtype=np.float64)
        where = self.source or "motion"
        if self.rotations.ndim != 3 or self.rotations.shape[2] != 3:
            raise MotionpredError(f"{where}: rotations must be (T, J, 3), got {self.rotations.shape}")
        if self.rotations.shape[1] != len(self.skeleton):
            raise MotionpredError(f"{where}: rotations have {self.rotations.shape[1]} joints, "
                                  f"the skeleton {len(self.skeleton)}")
        bad = first_out_of_bounds(self.rotations, MAX_ROTATION)
        if bad is not None:
            (frame, joint, axis), value = bad
            name = short_name(self.skeleton.names[joint])
            location = f"frame {frame}, joint {joint} ({name}), axis {'xyz'[axis]}"
            raise MotionpredError(f"{where}: " + out_of_bounds_problem(
                "rotations", location, value, MAX_ROTATION, "rad (MAX_ROTATION)"))
        problem = fps_problem(self.fps)
        if problem is not None:
            raise MotionpredError(f"{where}: {problem}")
        self.fps = float(self.fps)
        if self.root_translation is not None:
            self.root_translation = np.asarray(self.root_translation, dtype=np.float64)
            if self.root_translation.shape != (self.rotations.shape[0], 3):
                raise MotionpredError(f"{where}: root_translation must be ({self.rotations.shape[0]}, 3), "
                                      f"got {self.root_translation.shape}")
            bad = first_out_of_bounds(self.root_translation, MAX_LENGTH)
            if bad is not None:
                (frame, axis), value = bad
                raise MotionpredError(f"{where}: " + out_of_bounds_problem(
                    "root_translation values", f"frame {frame}, axis {'xyz'[axis]}", value, MAX_LENGTH,
                    "units (MAX_LENGTH)"))

    @property
    def num_frames(self) -> int:
        return self.rotations.shape[0]

    @property
    def num_joints(self) -> int:
        return self.rotations.shape[1]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    def __len__(self) -> int:
        return self.num_frames

    def __getitem__(self, frames: slice) -> "Motion":
        if not isinstance(frames, slice):
            raise TypeError("Motion supports slicing by frames only, e.g. motion[10:130]")
        trans = None if self.root_translation is None else self.root_translation[frames]
        return replace(self, rotations=self.rotations[frames], root_translation=trans)

    def positions(self) -> np.ndarray:
        """Global joint positions (T, J, 3) by forward kinematics on the clip's own skeleton."""
        return self.skeleton.positions(self.rotations, self.root_translation)

    def resample(self, fps: float) -> "Motion":
        """This clip at `fps`: exact decimation when fps divides the clip's rate, slerp otherwise.

        Decimation keeps frames 0, k, 2k, ...; interpolation samples times 0, 1/fps, ... up to the
        last frame, slerping each joint's rotation and interpolating the translation linearly.
        """
        where = self.source or "motion"
        problem = fps_problem(fps)
        if problem is not None:
            raise MotionpredError(f"{where}: cannot resample: the target {problem}")
        fps = float(fps)
        ratio = self.fps / fps
        step = round(ratio)
        if abs(ratio - step) < INTEGER_RATIO_TOLERANCE * max(step, 1) and step >= 1:
            return replace(self[::step], fps=fps) if step > 1 else replace(self, fps=fps)
        if self.num_frames < 2:
            raise MotionpredError(f"{where}: cannot resample a clip of {self.num_frames} frame(s)")
        t_src = np.arange(self.num_frames) / self.fps
        stop = t_src[-1] + 1e-9
        num_out = math.ceil(stop / (1.0 / fps))  # np.arange's length, known before it allocates
        values = num_out * self.num_joints * 3
        if values > MAX_RESAMPLED_VALUES:
            raise MotionpredError(
                f"{where}: resampling {self.num_frames} frames at {self.fps:g} fps to {fps:g} fps would "
                f"make {num_out} frames x {self.num_joints} joints x 3 = {values:.3g} values "
                f"({values * 8 / 2 ** 30:.3g} GiB); the limit is {MAX_RESAMPLED_VALUES:.3g} values "
                f"({MAX_RESAMPLED_VALUES * 8 / 2 ** 30:.3g} GiB)")
        t_out = np.arange(0.0, stop, 1.0 / fps)  # (T',)
        out = slerp_aa_np(t_src, self.rotations, t_out)  # (T', J, 3), each joint on its own
        trans = None
        if self.root_translation is not None:
            trans = np.stack([np.interp(t_out, t_src, self.root_translation[:, k]) for k in range(3)], -1)
        return replace(self, rotations=out, root_translation=trans, fps=fps)
