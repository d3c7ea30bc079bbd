"""Training-window augmentation: time reversal, left-right mirroring and speed changes.

Each is applied to a random half of a batch's windows, drawn from the training loop's own numpy
generator (so a seeded run is reproduced, resumed runs included):

- ``reverse``: the whole window (observed + predicted frames) played backwards. Joint motion
  reversed in time is still motion a body can make; the predicted frames become the past of
  the observed ones. Any representation.
- ``mirror``: positions reflected through the body's sagittal plane: each left joint swapped
  with its right twin and the lateral coordinate negated. Only for positions (``xyz``): a local
  rotation mirrors to another rotation only when the two sides' bone frames are mirror images,
  which the skeletons of the readers do not promise.
- ``speed``: the window read by the model played faster or slower, by a factor drawn
  log-uniformly in [1/m, m] (m = ``data.speed_max``, `SPEED_MAX` by default), resampled by
  linear interpolation between frames and anchored at its last frame, so a faster copy reads
  further into the window's past: the unread frames of a model that reads only its last ones
  (LTD's and PGBIG's 10 of 50), down to the clip's first frame (a window that starts before its
  clip repeats that frame, and the factor is lowered so that no repeat is read). A model that
  reads every frame of the window has no past to read: its copies only slow down. Only for
  positions (``xyz``): interpolating joint rotations channel by channel is not a rotation's
  interpolation.

Left and right twins are found by name (``lfemur``/``rfemur``, ``LeftArm``/``RightArm``,
``L_Hip``/``R_Hip``, ``left_knee``/``right_knee``); the lateral axis is the axis along which the
twins' mean positions differ most. The same `Mirror` serves prediction: a position model can
average its prediction of a window with the mirror image of its prediction of the mirrored
window (`Predictor.mirror_averaged`).
"""

from __future__ import annotations

import re

import numpy as np
import torch

from motionpred.errors import MotionpredError

AUGMENTATIONS = ("reverse", "mirror", "speed")
# augmentations that need joint positions (data.representation=xyz)
POSITION_AUGMENTATIONS = ("mirror", "speed")
# the speed augmentation's fastest factor by default (data.speed_max); the slowest is its inverse
SPEED_MAX = 1.2
# name prefixes that mark a side, tried in this order (longest first, so "left" beats "l")
_SIDES = (("left_", "right_"), ("left", "right"), ("l_", "r_"), ("l", "r"))


def _twin(name: str) -> str | None:
    """The other side's name of a left or right joint name; None for a central one."""
    lower = name.lower()
    for left, right in _SIDES:
        for this, other in ((left, right), (right, left)):
            if lower.startswith(this) and len(lower) > len(this):
                rest = name[len(this):]
                # keep the original's capitalisation of the prefix ("Left" -> "Right")
                prefix = name[:len(this)]
                twin = other.capitalize() if prefix[:1].isupper() else other
                if len(prefix) > 1 and prefix.isupper():
                    twin = other.upper()
                return twin + rest
    return None


def mirror_permutation(names: list[str]) -> np.ndarray:
    """(J,) index of each joint's twin (its own index for a central joint).

    MotionpredError if a side's joint has no twin in `names`, or no joint has one."""
    index = {n: i for i, n in enumerate(names)}
    perm = np.arange(len(names))
    for i, name in enumerate(names):
        twin = _twin(name)
        if twin is None or twin == name:
            continue
        if twin not in index:
            if re.match(r"(?i)(left|right)", name):
                raise MotionpredError(f"mirror augmentation: joint {name!r} has no twin {twin!r}")
            continue  # "lowerback" starts with "l" but is central
        perm[i] = index[twin]
    if (perm == np.arange(len(names))).all():
        raise MotionpredError("mirror augmentation: no left/right joint pairs found among the joint names "
                              f"({', '.join(names[:6])}, ...)")
    if (perm[perm] != np.arange(len(names))).any():
        raise MotionpredError("mirror augmentation: the left/right pairing of the joint names is not one to one")
    return perm


def lateral_axis(mean_positions: np.ndarray, perm: np.ndarray) -> int:
    """The axis (0..2) along which twin joints' mean positions (J, 3) differ most."""
    paired = perm != np.arange(len(perm))
    diff = np.abs(mean_positions[paired] - mean_positions[perm[paired]]).sum(axis=0)  # (3,)
    return int(np.argmax(diff))


class Mirror:
    """Left-right reflection of joint positions: twins swapped, the lateral coordinate negated.

    Its own inverse. `names` are the J joints' names, `mean_positions` (J, 3) their mean
    positions (from which the lateral axis is found)."""

    def __init__(self, names: list[str], mean_positions: np.ndarray):
        self.perm = torch.from_numpy(mirror_permutation(list(names)))  # (J,)
        self.axis = lateral_axis(np.asarray(mean_positions, dtype=float).reshape(-1, 3), self.perm.numpy())

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """(..., J, 3) positions -> (..., J, 3) their mirror image (a new tensor)."""
        mirrored = x[..., self.perm.to(x.device), :]  # twins swapped
        mirrored[..., self.axis] = -mirrored[..., self.axis]
        return mirrored


class Augmenter:
    """Applies the named augmentations to batches of windows (B, S, J, 3), (B, T, J, 3)."""

    def __init__(self, kinds: list[str] | tuple[str, ...], positions: bool, names: list[str] | None = None,
                 mean_positions: np.ndarray | None = None, observed: int | None = None,
                 speed_max: float = SPEED_MAX):
        # a model that reads only its last `observed` frames trains on windows of observed + T
        # frames (PreparedData.windows): reversal plays those backwards, not the unread padding
        self.observed = observed
        unknown = [k for k in kinds if k not in AUGMENTATIONS]
        if unknown:
            raise MotionpredError(f"unknown augmentation {unknown[0]!r}; known: {', '.join(AUGMENTATIONS)}")
        self.reverse = "reverse" in kinds
        self.mirror = "mirror" in kinds
        self.speed = "speed" in kinds
        if not (isinstance(speed_max, (int, float)) and 1 < speed_max < float("inf")):
            raise MotionpredError(f"data.speed_max: expected a finite number > 1, got {speed_max!r}")
        self.speed_range = (1 / speed_max, float(speed_max))
        for kind in POSITION_AUGMENTATIONS:
            if kind in kinds and not positions:
                raise MotionpredError(f"data.augment: {kind} needs the xyz representation (positions); "
                                      "joint rotations do not mirror on every skeleton, nor interpolate channel "
                                      "by channel")
        if self.mirror:
            self.mirror_of = Mirror(names, mean_positions)

    def __bool__(self) -> bool:
        return self.reverse or self.mirror or self.speed

    def __call__(self, src: torch.Tensor, tgt: torch.Tensor, rng: np.random.Generator
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """src (B, S, J, 3), tgt (B, T, J, 3) -> the same shapes, a random half of each changed."""
        if not self:
            return src, tgt
        batch, src_len = src.shape[0], src.shape[1]
        window = torch.cat([src, tgt], dim=1)  # (B, S + T, J, 3)
        if self.speed:
            pick = rng.random(batch) < 0.5
            factors = np.exp(rng.uniform(*np.log(self.speed_range), size=batch))
            if pick.any():
                read = window.shape[1] - (0 if self.observed is None else src_len - self.observed)
                window[pick] = resample(window[pick], factors[pick], read)
        if self.reverse:
            pick = torch.from_numpy(rng.random(batch) < 0.5).to(window.device)
            first = 0 if self.observed is None else src_len - self.observed
            window[pick, first:] = window[pick, first:].flip(1)
        if self.mirror:
            pick = torch.from_numpy(rng.random(batch) < 0.5).to(window.device)
            window[pick] = self.mirror_of(window[pick])  # (b, S + T, J, 3)
        return window[:, :src_len], window[:, src_len:]


def resample(window: torch.Tensor, factors: np.ndarray, read: int) -> torch.Tensor:
    """(B, W, J, 3) windows with their last `read` frames played `factors` (B,) times as fast.

    Frame k of the last `read` becomes the window at time (W - 1) - (read - 1 - k) * factor,
    linearly interpolated: the last frame stays, a faster copy reaches further back. A window's
    leading frames equal to its first (a clip's first frame repeated before it starts) are never
    read between: its factor is lowered to reach at most its last repeat (the clip's real first
    frame), and never below 1 for that reason. The frames before the last `read` are unchanged."""
    b, w = window.shape[:2]
    same = (window == window[:, :1]).flatten(2).all(-1)  # (B, W) frame equals the window's first
    first_real = same.to(torch.int64).cumprod(1).sum(1).cpu().numpy() - 1  # index of the last leading repeat
    reach = (w - 1 - first_real) / max(read - 1, 1)  # the fastest factor that stays on real frames
    factors = np.minimum(factors, np.maximum(reach, 1.0))
    k = np.arange(read)
    times = (w - 1) - (read - 1 - k)[None, :] * factors[:, None]  # (B, read), float64
    lo = np.clip(np.floor(times), 0, w - 1).astype(np.int64)
    hi = np.minimum(lo + 1, w - 1)
    weight = torch.from_numpy(times - lo).to(window.dtype).to(window.device)[..., None, None]
    rows = torch.arange(b, device=window.device)[:, None]
    lo, hi = torch.from_numpy(lo).to(window.device), torch.from_numpy(hi).to(window.device)
    out = window.clone()
    out[:, w - read:] = window[rows, lo] * (1 - weight) + window[rows, hi] * weight
    return out
