"""Evaluation metrics for predicted joint rotations: fairmotion's Euler MAE, joint angles,
joint positions and kinematic plausibility; and, at the bottom, the exp-map benchmarks' per-frame
Euler L2 error and MPJPE (H3.6M, CMU-Li, AMASS protocols; see protocols.md).

Conventions
- Rotations are local joint rotations: rotation matrices (N, T, J, 3, 3) or axis-angle
  (N, T, J, 3), with N windows, T predicted frames, J joints; radians throughout.
- Every function takes numpy arrays or torch tensors, computes in float64 and returns numpy
  arrays or plain Python floats. Nothing here trains, reads files or keeps state.

fairmotion's Euler MAE (fairmotion 0.0.4, ``tasks/motion_prediction``: ``metrics.euler_diff`` and
``test.calculate_metrics``), which the paper's numbers use:
1. every joint rotation is converted to Euler angles with scipy's
   ``Rotation.from_matrix(R).as_euler("XYZ")`` (intrinsic X-Y-Z). ``from_matrix`` first projects a
   matrix onto the nearest rotation, so non-orthonormal predictions (the rotmat representation)
   are read as the rotation they are closest to, not entry by entry;
2. the angles are laid out as rows of J*3 values, one row per (window, frame): N*T rows;
3. a dimension (joint, axis) is used only where the *target* angles vary over all N*T rows:
   population std (ddof=0) > 1e-4. This drops joints that never move in the data;
4. per row, the L2 norm over the used dimensions; back to (N, T);
5. mean over the windows, then for each horizon h the SUM of the first h per-frame values
   (a cumulative error, not a mean over frames).
On AMASS fairmotion scores only the 15 major SMPL joints, ``SMPL_MAJOR_JOINTS``.

The used-dimension mask depends on the set being scored. fairmotion scores its whole test set
at once; a figure for a subset (one action) computed alone would use the subset's own mask,
which can drop or keep different dimensions. ``euler_used_dims`` computes a mask once (e.g. on the
whole test set) and the ``used_dims`` argument applies it to any subset; by default each call
computes the mask on the target it is given, exactly as fairmotion would on that set.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
import torch

from motionpred import kinematics, rotations
from motionpred.skeleton import Skeleton

__all__ = [
    "SMPL_MAJOR_JOINTS", "FAIRMOTION_HORIZONS", "EULER_STD_THRESHOLD", "EULER_ORDER",
    "euler_angles", "euler_used_dims", "euler_angle_error", "euler_mae", "euler_mae_curve",
    "geodesic_error", "mpjpe", "position_units", "plausibility",
    "PerFrameError", "EULER_L2_CHANNELS", "BENCHMARK_GLOBAL_CHANNELS", "expmap_to_euler_srnn",
    "fill_from_ground_truth", "copy_joints", "euler_l2_error", "mpjpe_per_frame",
]

# The 15 SMPL joints fairmotion scores on AMASS (fairmotion.data.amass_dip.SMPL_MAJOR_JOINTS):
# hips, knees, ankles, spine2, neck, collars, head, shoulders, elbows; no root, feet, hands.
SMPL_MAJOR_JOINTS: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19)
# The horizons (frames) fairmotion reports the MAE at.
FAIRMOTION_HORIZONS: tuple[int, ...] = (6, 12, 18, 24)
# A target Euler dimension counts only where its std over all rows exceeds this (radians).
EULER_STD_THRESHOLD = 1e-4
# scipy's intrinsic X-Y-Z, as fairmotion's conversions.R2E uses by default.
EULER_ORDER = "XYZ"

ArrayLike = np.ndarray | torch.Tensor


def _to_numpy(x: ArrayLike) -> np.ndarray:
    """A float64 numpy array from an array or tensor (detached, on the CPU)."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _to_tensor(x: ArrayLike) -> torch.Tensor:
    return torch.as_tensor(_to_numpy(x), dtype=torch.float64)


def _check_pair(pred: np.ndarray, tgt: np.ndarray, tail: tuple[int, ...], fn: str) -> None:
    """pred and tgt must both be (N, T, J, *tail) and equal in shape."""
    want = "(N, T, J, " + ", ".join(map(str, tail)) + ")"
    for name, a in (("pred", pred), ("tgt", tgt)):
        if a.ndim != 3 + len(tail) or a.shape[3:] != tail:
            raise ValueError(f"{fn}: {name} must be {want}, got {a.shape}")
    if pred.shape != tgt.shape:
        raise ValueError(f"{fn}: pred and tgt differ in shape: {pred.shape} vs {tgt.shape}")


def _select_joints(x: np.ndarray, joints: Sequence[int] | None, fn: str) -> np.ndarray:
    """x[:, :, joints] for (N, T, J, ...) arrays; all joints when joints is None."""
    if joints is None:
        return x
    idx = np.asarray(list(joints), dtype=np.int64)
    num_joints = x.shape[2]
    if idx.ndim != 1 or idx.size == 0 or idx.min() < -num_joints or idx.max() >= num_joints:
        raise ValueError(f"{fn}: joints must be a non-empty list of indices below {num_joints}, "
                         f"got {list(joints)}")
    return x[:, :, idx]


def euler_angles(rotmat: ArrayLike) -> np.ndarray:
    """Euler angles as fairmotion computes them: scipy's from_matrix(...).as_euler("XYZ").

    (..., 3, 3) -> (..., 3), radians; the middle angle in [-pi/2, pi/2], the others in (-pi, pi].
    scipy (through ``rotations.rotmat_to_euler_np``), not the torch ``rotations.rotmat_to_euler``,
    so that non-orthonormal matrices are projected to the nearest rotation and gimbal lock is
    resolved exactly as in fairmotion.
    """
    r = _to_numpy(rotmat)
    if r.ndim < 2 or r.shape[-2:] != (3, 3):
        raise ValueError(f"euler_angles: expected (..., 3, 3), got {r.shape}")
    if not np.all(np.isfinite(r)):
        # scipy's projection (an SVD) would fail with an unhelpful LinAlgError
        bad = int((~np.isfinite(r)).any(axis=(-1, -2)).sum())
        raise ValueError(f"euler_angles: {bad} of the rotation matrices contain NaN or inf")
    return rotations.rotmat_to_euler_np(r, EULER_ORDER)  # (..., 3)


def euler_used_dims(tgt_rotmat: ArrayLike, joints: Sequence[int] | None = None) -> np.ndarray:
    """fairmotion's mask of the Euler dimensions that count: target std over all N*T rows > 1e-4.

    tgt_rotmat: (N, T, J, 3, 3). Returns a boolean (J'*3,) mask, J' = len(joints) or J, laid out
    joint-major ([j0x, j0y, j0z, j1x, ...]) as fairmotion's reshape to (-1, J*3) lays them out.
    """
    tgt = _to_numpy(tgt_rotmat)
    _check_pair(tgt, tgt, (3, 3), "euler_used_dims")
    tgt = _select_joints(tgt, joints, "euler_used_dims")
    rows = euler_angles(tgt).reshape(-1, tgt.shape[2] * 3)  # (N*T, J*3)
    # np.std is the population std (ddof=0), as in fairmotion
    return np.std(rows, axis=0) > EULER_STD_THRESHOLD


def euler_angle_error(pred_rotmat: ArrayLike, tgt_rotmat: ArrayLike,
                      joints: Sequence[int] | None = None,
                      used_dims: np.ndarray | None = None) -> np.ndarray:
    """fairmotion's per-frame Euler angle error (``euler_diff``), radians.

    pred_rotmat, tgt_rotmat: (N, T, J, 3, 3) local joint rotations. joints: score only these
    joints (selected before everything else). used_dims: a boolean (J'*3,) mask from
    ``euler_used_dims``; None computes it from this tgt_rotmat, as fairmotion does.
    Returns (N, T): per window and frame, the L2 norm of the Euler angle differences over the
    used dimensions (0 where no dimension is used).
    """
    pred = _to_numpy(pred_rotmat)
    tgt = _to_numpy(tgt_rotmat)
    _check_pair(pred, tgt, (3, 3), "euler_angle_error")
    pred = _select_joints(pred, joints, "euler_angle_error")
    tgt = _select_joints(tgt, joints, "euler_angle_error")
    num_windows, num_frames, num_joints = tgt.shape[:3]
    pred_rows = euler_angles(pred).reshape(-1, num_joints * 3)  # (N*T, J*3)
    tgt_rows = euler_angles(tgt).reshape(-1, num_joints * 3)  # (N*T, J*3)
    if used_dims is None:
        mask = np.std(tgt_rows, axis=0) > EULER_STD_THRESHOLD
    else:
        mask = np.asarray(used_dims, dtype=bool).reshape(-1)
        if mask.shape != (num_joints * 3,):
            raise ValueError(f"euler_angle_error: used_dims must have {num_joints * 3} entries "
                             f"({num_joints} joints x 3), got {np.shape(used_dims)}")
    # No wrap-around at +-pi: fairmotion subtracts the angles as they are.
    diff = tgt_rows[:, mask] - pred_rows[:, mask]  # (N*T, D_used)
    return np.sqrt(np.sum(diff * diff, axis=1)).reshape(num_windows, num_frames)


def euler_mae_curve(pred_rotmat: ArrayLike, tgt_rotmat: ArrayLike,
                    joints: Sequence[int] | None = None,
                    used_dims: np.ndarray | None = None) -> np.ndarray:
    """fairmotion's MAE at every horizon: curve[h - 1] is the MAE at h frames. Returns (T,).

    Arguments as for ``euler_angle_error``; the window-mean error summed over frames 1..h.
    """
    per_frame = euler_angle_error(pred_rotmat, tgt_rotmat, joints, used_dims).mean(axis=0)  # (T,)
    return np.cumsum(per_frame)


def euler_mae(pred_rotmat: ArrayLike, tgt_rotmat: ArrayLike,
              horizons: Sequence[int] = FAIRMOTION_HORIZONS,
              joints: Sequence[int] | None = None,
              used_dims: np.ndarray | None = None) -> dict[int, float]:
    """fairmotion's Euler MAE (``calculate_metrics``): {h: sum of the window-mean error over the
    first h frames}, radians.

    pred_rotmat, tgt_rotmat: (N, T, J, 3, 3); other arguments as for ``euler_angle_error``.
    For fairmotion's AMASS numbers pass 24-joint SMPL data with ``joints=SMPL_MAJOR_JOINTS``.
    A horizon outside 1..T raises ValueError (fairmotion would silently sum fewer frames).
    """
    per_frame = euler_angle_error(pred_rotmat, tgt_rotmat, joints, used_dims).mean(axis=0)  # (T,)
    num_frames = per_frame.shape[0]
    result: dict[int, float] = {}
    for h in horizons:
        if int(h) != h or not 1 <= h <= num_frames:
            raise ValueError(f"euler_mae: horizon {h} is outside 1..{num_frames} "
                             f"(the prediction has {num_frames} frames)")
        # a plain sum of the prefix, as fairmotion does, rather than a cumsum entry, so the
        # floating-point result is the same operation as the reference
        result[int(h)] = float(np.sum(per_frame[: int(h)]))
    return result


def geodesic_error(pred_rotmat: ArrayLike, tgt_rotmat: ArrayLike,
                   joints: Sequence[int] | None = None) -> np.ndarray:
    """Mean joint angle error per frame: the angle of R_pred R_tgt^T, radians in [0, pi].

    pred_rotmat, tgt_rotmat: (N, T, J, 3, 3). Mean over windows and (the selected) joints.
    Returns (T,). Unlike the Euler error it has no wrap-around and weights all joints equally.
    """
    pred = _to_numpy(pred_rotmat)
    tgt = _to_numpy(tgt_rotmat)
    _check_pair(pred, tgt, (3, 3), "geodesic_error")
    pred = _select_joints(pred, joints, "geodesic_error")
    tgt = _select_joints(tgt, joints, "geodesic_error")
    with torch.no_grad():
        angle = rotations.geodesic_angle(torch.from_numpy(pred), torch.from_numpy(tgt))  # (N, T, J)
    return angle.numpy().mean(axis=(0, 2))


def position_units(skeleton: Skeleton) -> str:
    """The unit of ``mpjpe`` for this skeleton: its ``units`` or "skeleton units" if unknown."""
    return skeleton.units or "skeleton units"


def mpjpe(pred_aa: ArrayLike, tgt_aa: ArrayLike, skeleton: Skeleton,
          root_translation: ArrayLike | None = None,
          joints: Sequence[int] | None = None) -> np.ndarray:
    """Mean per-joint position error per frame, in the skeleton's units (``position_units``).

    pred_aa, tgt_aa: (N, T, J, 3) local axis-angle rotations of ``skeleton``'s J joints.
    root_translation: (N, T, 3) or None. The same translation is applied to both, so it cancels
    unless it is given for a reason of its own; None (the default) gives root-relative positions:
    the root sits at its rest offset, but its rotation still turns the whole body, so a wrong
    global orientation counts. joints: average only over these joints (FK still uses all).
    Returns (T,): the Euclidean distance per joint, averaged over windows and joints.
    """
    pred = _to_numpy(pred_aa)
    tgt = _to_numpy(tgt_aa)
    _check_pair(pred, tgt, (3,), "mpjpe")
    trans = None
    if root_translation is not None:
        trans_np = _to_numpy(root_translation)
        if trans_np.shape != pred.shape[:2] + (3,):
            raise ValueError(f"mpjpe: root_translation must be (N, T, 3) = {pred.shape[:2] + (3,)}, "
                             f"got {trans_np.shape}")
        trans = torch.from_numpy(trans_np)
    with torch.no_grad():
        pos_pred = skeleton.forward_kinematics(rotations.aa_to_rotmat(torch.from_numpy(pred)), trans)
        pos_tgt = skeleton.forward_kinematics(rotations.aa_to_rotmat(torch.from_numpy(tgt)), trans)
    dist = torch.linalg.vector_norm(pos_pred - pos_tgt, dim=-1).numpy()  # (N, T, J)
    dist = _select_joints(dist[..., None], joints, "mpjpe")[..., 0]  # (N, T, J')
    return dist.mean(axis=(0, 2))


def _outside_share(values: torch.Tensor, counted: torch.Tensor, lo: torch.Tensor,
                   hi: torch.Tensor) -> float:
    """Share of the counted values (..., J, 3) outside [lo, hi] (J, 3); nan if none counted.

    Joint axes whose training range is a single value (lo == hi: channels that never move in the
    training data, 43 of the CMU benchmark's 114 velocity channels) are not counted: there any
    output that is not exactly that constant would count as outside, whatever the motion."""
    counted = counted & (hi > lo)
    outside = ((values < lo) | (values > hi)) & counted
    total = int(counted.sum())
    return float(outside.sum()) / total if total else float("nan")


def _bounds(bounds: Mapping[str, tuple[ArrayLike, ArrayLike]], key: str,
            num_joints: int) -> tuple[torch.Tensor, torch.Tensor]:
    if key not in bounds:
        raise ValueError(f"plausibility: bounds has no {key!r} entry; it has {sorted(bounds)}")
    try:
        lo, hi = bounds[key]
    except (TypeError, ValueError):
        raise ValueError(f"plausibility: bounds[{key!r}] must be a pair (lo, hi)") from None
    lo_t = _to_tensor(lo)
    hi_t = _to_tensor(hi)
    for name, b in (("lo", lo_t), ("hi", hi_t)):
        if tuple(b.shape) != (num_joints, 3):
            raise ValueError(f"plausibility: bounds[{key!r}] {name} must be ({num_joints}, 3), "
                             f"got {tuple(b.shape)}")
    return lo_t, hi_t


def plausibility(src_aa: ArrayLike, seq_aa: ArrayLike,
                 bounds: Mapping[str, tuple[ArrayLike, ArrayLike]], kind: str = "aa",
                 max_delta: float = kinematics.PAPER_MAX_DELTA,
                 include_jump: bool = True, constant: ArrayLike | None = None) -> dict[str, float]:
    """How often a continuation moves outside the velocity / acceleration range of the data.

    src_aa: (N, S, J, 3) observed frames; seq_aa: (N, T, J, 3) a continuation of them (a
    prediction, or the ground truth to compare with). bounds: {"velocity": (lo, hi),
    "acceleration": (lo, hi)}, each (J, 3), of the same ``kind`` of kinematics ("aa": finite
    differences of axis-angle values, rad/frame and rad/frame^2; "rot": angular velocity).
    For kind "aa", values with |v| or |a| > max_delta are taken for an axis-angle wrap and
    not counted (neither as outside nor in the total), as the paper does.

    include_jump: compute the differences on [last observed frame(s), continuation] so that the
    transition counts: T velocities (needs S >= 1) and T accelerations (needs S >= 2). Without
    it, only inside the continuation: T-1 velocities and T-2 accelerations (the paper's loss).

    constant: (J, 3) bool, joint axes that do not move in the training data (the normaliser's
    rule: PreparedData.constant_channels); they are not counted. Their range is a single value or
    a sliver (a velocity std of ~1e-6 rad), so any output that is not that constant to within
    1e-6 would count as outside, whatever the motion.

    Returns plain floats:
    - "velocity", "acceleration": share of the counted values (over windows, frames, joints and
      axes) outside [lo, hi]; nan if no value was counted; the `constant` joint axes and those
      with lo == hi are not counted;
    - "jump": mean over windows and joints of the angle (radians) between the last observed
      frame and the first frame of the continuation;
    - "jump_aa": mean over windows, joints and axes of |aa_first - aa_last_observed| (radians; no
      wrap handling, so a crossing of pi shows up as a value near 2 pi).
    """
    src = _to_tensor(src_aa)
    seq = _to_tensor(seq_aa)
    for name, a in (("src_aa", src), ("seq_aa", seq)):
        if a.ndim != 4 or a.shape[-1] != 3:
            raise ValueError(f"plausibility: {name} must be (N, frames, J, 3), got {tuple(a.shape)}")
    if src.shape[0] != seq.shape[0] or src.shape[2] != seq.shape[2]:
        raise ValueError(f"plausibility: src_aa {tuple(src.shape)} and seq_aa {tuple(seq.shape)} "
                         "differ in windows or joints")
    if seq.shape[1] == 0:
        raise ValueError("plausibility: seq_aa has no frames")
    num_context = 2 if include_jump else 1  # jump needs the last frame; jump acceleration two
    if src.shape[1] < num_context:
        raise ValueError(f"plausibility: src_aa needs at least {num_context} observed frame(s) "
                         f"(include_jump={include_jump}), got {src.shape[1]}")
    num_joints = seq.shape[2]
    vel_lo, vel_hi = _bounds(bounds, "velocity", num_joints)
    acc_lo, acc_hi = _bounds(bounds, "acceleration", num_joints)
    moving = torch.ones(num_joints, 3, dtype=torch.bool)
    if constant is not None:
        fixed = torch.as_tensor(np.asarray(constant, dtype=bool))
        if tuple(fixed.shape) != (num_joints, 3):
            raise ValueError(f"plausibility: constant must be ({num_joints}, 3), got {tuple(fixed.shape)}")
        moving = ~fixed

    with torch.no_grad():
        if include_jump:
            vel, vel_ok = kinematics.velocity(torch.cat([src[:, -1:], seq], dim=1), kind, max_delta)
            acc, acc_ok = kinematics.acceleration(torch.cat([src[:, -2:], seq], dim=1), kind, max_delta)
        else:
            vel, vel_ok = kinematics.velocity(seq, kind, max_delta)  # (N, T-1, J, 3)
            acc, acc_ok = kinematics.acceleration(seq, kind, max_delta)  # (N, T-2, J, 3)
        last, first = src[:, -1], seq[:, 0]  # (N, J, 3)
        jump = rotations.geodesic_angle(rotations.aa_to_rotmat(last), rotations.aa_to_rotmat(first))
    return {
        "velocity": _outside_share(vel, vel_ok & moving, vel_lo, vel_hi),
        "acceleration": _outside_share(acc, acc_ok & moving, acc_lo, acc_hi),
        "jump": float(jump.mean()),
        "jump_aa": float((first - last).abs().mean()),
    }


# ---------------------------------------------------------------------------------------------
# The exp-map benchmarks' metrics (H3.6M, CMU-Li, AMASS protocols of Martinez et al., LTD,
# HisRep, siMLPe, PGBIG), as protocols.md describes them. Both report the error *at* each
# predicted frame (not a cumulative sum as fairmotion does), averaged over windows; a protocol
# module picks the windows, the channels and the horizons.

class PerFrameError(NamedTuple):
    """A per-frame error: ``per_window`` (B, T) for B windows and T predicted frames, and
    ``mean`` (T,) its mean over the windows (the number a benchmark table reports at a frame)."""
    per_window: np.ndarray
    mean: np.ndarray


# Columns 0-5 of the exp-map benchmark rows: root translation (0-2) and root rotation (3-5),
# which every variant of the Euler metric zeroes (protocols.md §1, §3a).
BENCHMARK_GLOBAL_CHANNELS = 6
# The channel choices of euler_l2_error:
#   "all":    LTD / HisRep (and LTD's CMU test): every Euler channel; the zeroed global ones and
#             the GT-filled unpredicted ones contribute exactly 0.
#   "gt_std": Martinez et al.: only the channels whose ground-truth Euler angle varies over the
#             window's predicted frames, std (ddof=0) > EULER_STD_THRESHOLD, per window.
EULER_L2_CHANNELS = ("all", "gt_std")


def _per_frame(per_window: np.ndarray) -> PerFrameError:
    return PerFrameError(per_window=per_window, mean=per_window.mean(axis=0))


def expmap_to_euler_srnn(channels: ArrayLike) -> np.ndarray:
    """Exp-map channels to the benchmarks' Euler channels, triplet by triplet (§0.3).

    (..., 3K) -> (..., 3K) radians: each triplet (columns 3k..3k+2) goes through Rodrigues and
    ``rotations.rotmat_to_euler_srnn``. The reference Rodrigues divides by theta + eps (float32
    eps) rather than theta; the exact formula used here moves R by ~1e-7 against it, the
    angles by up to ~1e-5 rad near gimbal lock (the tables print 3 decimals).
    A translation triplet is converted too, as LTD/HisRep do; callers zero it first.
    """
    x = _to_numpy(channels)
    if x.ndim < 1 or x.shape[-1] % 3 != 0:
        raise ValueError(f"expmap_to_euler_srnn: expected (..., 3K) exp-map channels, got {x.shape}")
    triplets = x.reshape(x.shape[:-1] + (x.shape[-1] // 3, 3))  # (..., K, 3)
    return rotations.aa_to_euler_srnn_np(triplets).reshape(x.shape)


def fill_from_ground_truth(pred: ArrayLike, gt: ArrayLike, indices: Sequence[int],
                           axis: int = -1) -> np.ndarray:
    """The benchmarks' full prediction: the ground truth with ``indices`` taken from ``pred``.

    gt: any shape; ``indices`` index its ``axis`` (channels (B, T, C) with axis=-1, joints
    (B, T, J, 3) with axis=-2). pred: either the same shape as gt (its entries at ``indices`` are
    used) or gt's shape with len(indices) along ``axis`` (the predicted subset, in that order).
    Everything else is the ground truth, as in LTD/HisRep/siMLPe/PGBIG, whose prediction tensor
    starts as a copy of the GT window. Returns a new float64 array of gt's shape.
    """
    p = _to_numpy(pred)
    out = _to_numpy(gt).copy()
    idx = np.asarray(list(indices), dtype=np.int64)
    size = out.shape[axis]
    if idx.ndim != 1 or (idx.size and (idx.min() < -size or idx.max() >= size)):
        raise ValueError(f"fill_from_ground_truth: indices must be a list of indices below {size}, "
                         f"got {list(indices)}")
    subset_shape = out.shape[:axis % out.ndim] + (idx.size,) + out.shape[axis % out.ndim + 1:]
    if p.shape == out.shape:
        p = np.take(p, idx, axis=axis)
    elif p.shape != subset_shape:
        raise ValueError(f"fill_from_ground_truth: pred must be {out.shape} (like gt) or {subset_shape} "
                         f"(the {idx.size} predicted entries), got {p.shape}")
    moved = np.moveaxis(out, axis, 0)  # a view: writing into it writes into out
    moved[idx] = np.moveaxis(p, axis, 0)
    return out


def copy_joints(positions: ArrayLike, targets: Sequence[int], sources: Sequence[int]) -> np.ndarray:
    """positions (..., J, 3) with joint targets[i] set to joint sources[i] (the benchmarks'
    "joint_equal" filling of duplicated joints). Returns a new float64 array."""
    out = _to_numpy(positions).copy()
    if len(targets) != len(sources):
        raise ValueError(f"copy_joints: {len(targets)} targets but {len(sources)} sources")
    if out.ndim < 2 or out.shape[-1] != 3:
        raise ValueError(f"copy_joints: expected positions (..., J, 3), got {out.shape}")
    out[..., list(targets), :] = out[..., list(sources), :]
    return out


def euler_l2_error(pred_expmap: ArrayLike, gt_expmap: ArrayLike, channels: str = "all",
                   global_channels: int = BENCHMARK_GLOBAL_CHANNELS) -> PerFrameError:
    """The exp-map benchmarks' per-frame Euler error (protocols.md §1, §3a, §6.7), radians.

    pred_expmap, gt_expmap: (B, T, C) rows of the benchmark's column layout (H3.6M C = 99,
    CMU C = 117: 3 translation columns, then one exp-map triplet per joint), for B windows and
    the T predicted frames. Channels the model does not predict must already be filled (with the
    GT for LTD/HisRep: ``fill_from_ground_truth``; with the training mean for Martinez).
    1. the first ``global_channels`` columns (translation and root rotation) are zeroed in both;
    2. every triplet is converted with ``expmap_to_euler_srnn`` (a zeroed one gives 0);
    3. per frame, the L2 norm of the Euler difference over the channels chosen by ``channels``
       (see EULER_L2_CHANNELS), with no per-joint averaging.
    Returns PerFrameError: per_window (B, T) and mean (T,).
    """
    pred = _to_numpy(pred_expmap)
    gt = _to_numpy(gt_expmap)
    if pred.shape != gt.shape:
        raise ValueError(f"euler_l2_error: pred and gt differ in shape: {pred.shape} vs {gt.shape}")
    if gt.ndim != 3 or gt.shape[-1] % 3 != 0:
        raise ValueError(f"euler_l2_error: expected (B, T, C) exp-map rows with C a multiple of 3, "
                         f"got {gt.shape}")
    if channels not in EULER_L2_CHANNELS:
        raise ValueError(f"euler_l2_error: unknown channels {channels!r}; known: {', '.join(EULER_L2_CHANNELS)}")
    if not 0 <= global_channels <= gt.shape[-1]:
        raise ValueError(f"euler_l2_error: global_channels must be in 0..{gt.shape[-1]}, got {global_channels}")
    pred, gt = pred.copy(), gt.copy()
    pred[..., :global_channels] = 0.0
    gt[..., :global_channels] = 0.0
    pred_euler = expmap_to_euler_srnn(pred)  # (B, T, C)
    gt_euler = expmap_to_euler_srnn(gt)  # (B, T, C)
    sq = (gt_euler - pred_euler) ** 2  # (B, T, C); no wrap-around at +-pi, as in every reference
    if channels == "gt_std":
        # Martinez: np.std over the window's predicted frames, per channel (ddof=0)
        used = np.std(gt_euler, axis=1, keepdims=True) > EULER_STD_THRESHOLD  # (B, 1, C)
        sq = np.where(used, sq, 0.0)
    return _per_frame(np.sqrt(sq.sum(axis=-1)))


def mpjpe_per_frame(pred_positions: ArrayLike, gt_positions: ArrayLike,
                    joints: Sequence[int] | None = None) -> PerFrameError:
    """The benchmarks' MPJPE (protocols.md §2, §3b, §4): per window and frame, the Euclidean
    distance of each joint averaged over the joints, then the mean over windows.

    pred_positions, gt_positions: (B, T, J, 3) in the skeleton's units (the protocols' skeletons
    are in mm). The benchmarks average over *all* joints of a GT-filled prediction (H3.6M 32,
    CMU 38: ``fill_from_ground_truth`` and ``copy_joints`` build it) or over a subset (AMASS's
    18): ``joints`` selects it (None: all J). Returns PerFrameError: per_window (B, T), mean (T,).
    """
    pred = _to_numpy(pred_positions)
    gt = _to_numpy(gt_positions)
    _check_pair(pred, gt, (3,), "mpjpe_per_frame")
    pred = _select_joints(pred, joints, "mpjpe_per_frame")
    gt = _select_joints(gt, joints, "mpjpe_per_frame")
    dist = np.linalg.norm(pred - gt, axis=-1)  # (B, T, J')
    return _per_frame(dist.mean(axis=-1))
