"""Rotation conversions, for any batch shape: the one rotation vocabulary of motionpred.

Two families share one set of names and conventions:
- torch (no suffix): differentiable, float32 or float64, used by models, losses and kinematics;
- numpy (suffix ``_np``): float64 numpy arrays in and out, not differentiable, used by the file
  readers and writers, `Motion.resample` and the metrics. Some are written out in numpy (the
  readers' hot path: scipy is 10-20x slower there); the others call scipy, where agreement with
  scipy to the last bit is the point (fairmotion's metric) or scipy is the reference anyway.

Glossary (one vocabulary, used everywhere in motionpred)
- aa:     axis-angle / rotation vector / exponential map, (..., 3), radians; |aa| is the angle.
- rotmat: rotation matrix, (..., 3, 3), acting on column vectors (x' = R @ x).
- quat:   unit quaternion, (..., 4), **scalar last (x, y, z, w)** as scipy and roma store it;
          q and -q are the same rotation; conversions to quat return w >= 0 (the torch ones;
          `euler_to_quat_np` returns the product as composed, either sign).
- sixd:   the 6D representation of Zhou et al. 2019, (..., 6): the first two columns of the
          rotation matrix, concatenated (column 0 then column 1).
- euler:  angles in radians, (..., n), about the axes an order string names, following scipy:
          upper case ("XYZ", "ZYX", ...) is intrinsic (about the moving axes, R = R_X(a) R_Y(b) R_Z(c)),
          lower case ("xyz") is extrinsic (about the fixed axes, R = R_z(c) R_y(b) R_x(a)), and the
          extrinsic "abc" is the intrinsic "CBA" of the reversed angles. R_X(a) is the rotation by a
          about x: [[1, 0, 0], [0, cos a, -sin a], [0, sin a, cos a]], and likewise for y and z.
- euler_srnn: the exp-map benchmarks' Euler angles, see below.

Units: radians everywhere. Files that store degrees (BVH, most AMC) are converted by their reader
(np.deg2rad) or writer (np.rad2deg) at the file boundary, never here.

The Euler conventions in use (the order strings above)
- BVH: each joint's CHANNELS line, intrinsic, in the order written: ``Zrotation Yrotation
  Xrotation`` (a, b, c) is "ZYX", R = R_Z(a) R_Y(b) R_X(c). Any length (1-3 channels) and
  repeated axes occur, hence `euler_to_quat_np` takes any sequence; the writer uses "ZYX".
- ASF/AMC: rotations about the fixed axes, applied in the sequence the bone's ``axis`` order
  (or the root's ``order`` line) names: ``XYZ`` is extrinsic "xyz", R = R_z(rz) R_y(ry) R_x(rx).
- fairmotion's Euler MAE: scipy's intrinsic "XYZ", ``Rotation.from_matrix(R).as_euler("XYZ")``,
  i.e. `rotmat_to_euler_np(R, "XYZ")`: the middle angle in [-pi/2, pi/2], the others in (-pi, pi];
  scipy first projects a non-orthonormal matrix to the nearest rotation, and at gimbal lock sets
  the third angle to 0 (with a warning).
- The exp-map benchmarks (SRNN's RotMat2Euler, used by Martinez et al., LTD, HisRep, siMLPe and
  PGBIG): ``euler_srnn`` = (E1, E2, E3), the extrinsic "xyz" decomposition of the *transposed*
  matrix, R^T = R_z(E3) R_y(E2) R_x(E1), i.e. E2 = -asin(R[0, 2]), E1 = atan2(R[1, 2], R[2, 2]),
  E3 = atan2(R[0, 1], R[0, 0]), with the benchmark's own answer where R[0, 2] is exactly +-1;
  defined once in `rotmat_to_euler_srnn` (`aa_to_euler_srnn_np` is its numpy entry point).

The torch functions work in float32 and float64 and keep gradients finite at the zero rotation:
the sin(t)/t-type factors switch to their Taylor series below a small angle, and square roots
are only taken of quantities kept away from zero in the branch whose value is used.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation, Slerp

__all__ = [
    "aa_to_rotmat", "rotmat_to_aa", "aa_to_quat", "quat_to_aa", "quat_to_rotmat", "rotmat_to_quat",
    "rotmat_to_sixd", "sixd_to_rotmat", "aa_to_sixd", "sixd_to_aa", "euler_to_rotmat",
    "rotmat_to_euler", "rotmat_to_euler_srnn", "geodesic_angle", "relative_rotation", "relative_rotation_log", "skew",
    # numpy / scipy, for readers, writers, resampling and metrics
    "euler_to_quat_np", "quat_to_aa_np", "quat_multiply_np", "rotmat_to_aa_np", "aa_to_euler_np",
    "rotmat_to_euler_np", "aa_to_euler_srnn_np", "slerp_aa_np",
]

# Below this squared angle (rad^2) the Taylor series are exact to machine precision in float64
# (the first dropped term is O(t^4) ~ 1e-16) and well within float32 precision.
_SMALL_ANGLE_SQ = 1e-8


def _check_last(x: torch.Tensor, shape: tuple[int, ...], name: str) -> None:
    if tuple(x.shape[x.ndim - len(shape):]) != shape or x.ndim < len(shape):
        raise ValueError(f"{name}: expected shape (..., {', '.join(map(str, shape))}), got {tuple(x.shape)}")


def skew(v: torch.Tensor) -> torch.Tensor:
    """The cross-product matrix [v]x with [v]x @ u == v x u. (..., 3) -> (..., 3, 3)."""
    _check_last(v, (3,), "skew")
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(v.shape[:-1] + (3, 3))


def aa_to_rotmat(aa: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula. (..., 3) -> (..., 3, 3).

    R = I + a K + b K^2 with K = [aa]x, a = sin(t)/t, b = (1 - cos t)/t^2 = 2 sin^2(t/2)/t^2
    (the half-angle form avoids the cancellation of 1 - cos t in float32).
    """
    _check_last(aa, (3,), "aa_to_rotmat")
    t2 = (aa * aa).sum(-1)  # (...,)
    small = t2 < _SMALL_ANGLE_SQ
    t2_safe = torch.where(small, torch.ones_like(t2), t2)
    t = torch.sqrt(t2_safe)
    a = torch.where(small, 1.0 - t2 / 6.0, torch.sin(t) / t)
    b = torch.where(small, 0.5 - t2 / 24.0, 2.0 * torch.sin(0.5 * t) ** 2 / t2_safe)
    k = skew(aa)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand(k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def aa_to_quat(aa: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 4) unit quaternion (x, y, z, w) with w >= 0 for angles <= pi."""
    _check_last(aa, (3,), "aa_to_quat")
    t2 = (aa * aa).sum(-1, keepdim=True)
    small = t2 < _SMALL_ANGLE_SQ
    t2_safe = torch.where(small, torch.ones_like(t2), t2)
    t = torch.sqrt(t2_safe)
    # sin(t/2)/t, Taylor: 1/2 - t^2/48
    s = torch.where(small, 0.5 - t2 / 48.0, torch.sin(0.5 * t) / t)
    w = torch.where(small, 1.0 - t2 / 8.0, torch.cos(0.5 * t))
    return torch.cat([aa * s, w], dim=-1)


def quat_to_aa(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternion (x, y, z, w), any norm > 0 -> (..., 3) axis-angle with angle in [0, pi]."""
    _check_last(quat, (4,), "quat_to_aa")
    quat = quat / quat.norm(dim=-1, keepdim=True)
    # q and -q are one rotation; w >= 0 picks the angle in [0, pi].
    quat = torch.where(quat[..., 3:] < 0, -quat, quat)
    v, w = quat[..., :3], quat[..., 3:]
    s2 = (v * v).sum(-1, keepdim=True)  # sin^2(t/2)
    small = s2 < _SMALL_ANGLE_SQ
    s = torch.sqrt(torch.where(small, torch.ones_like(s2), s2))
    # angle / sin(t/2) = 2 atan2(s, w) / s; Taylor in s for small s: 2/w - (2/3) s^2 / w^3
    factor = torch.where(small, 2.0 / w - (2.0 / 3.0) * s2 / w ** 3, 2.0 * torch.atan2(s, w) / s)
    return v * factor


def quat_to_rotmat(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternion (x, y, z, w), any norm > 0 -> (..., 3, 3)."""
    _check_last(quat, (4,), "quat_to_rotmat")
    quat = quat / quat.norm(dim=-1, keepdim=True)
    x, y, z, w = quat.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    rows = [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)]
    return torch.stack(rows, dim=-1).reshape(quat.shape[:-1] + (3, 3))


def rotmat_to_quat(rotmat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) unit quaternion (x, y, z, w) with w >= 0.

    Shepperd's method: of the four ways to recover the quaternion, use the one whose pivot
    component (w, x, y or z) is largest, so the division is always by a value >= 1/2.
    """
    _check_last(rotmat, (3, 3), "rotmat_to_quat")
    m = rotmat
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # 4 * (w^2, x^2, y^2, z^2) for a rotation matrix
    four_sq = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                           1 - m00 + m11 - m22, 1 - m00 - m11 + m22], dim=-1)  # (..., 4)
    pivot = torch.argmax(four_sq, dim=-1, keepdim=True)  # (..., 1)
    # Each candidate row is (x, y, z, w) * 4 * pivot_component; clamp keeps unused branches finite.
    root = 2.0 * torch.sqrt(four_sq.clamp(min=0.25))  # = 4 * |component| where it is the pivot
    cand_w = torch.stack([m21 - m12, m02 - m20, m10 - m01, four_sq[..., 0]], -1)
    cand_x = torch.stack([four_sq[..., 1], m01 + m10, m02 + m20, m21 - m12], -1)
    cand_y = torch.stack([m01 + m10, four_sq[..., 2], m12 + m21, m02 - m20], -1)
    cand_z = torch.stack([m02 + m20, m12 + m21, four_sq[..., 3], m10 - m01], -1)
    cands = torch.stack([cand_w, cand_x, cand_y, cand_z], dim=-2) / root[..., :, None]  # (..., 4, 4)
    quat = torch.gather(cands, -2, pivot[..., None].expand(pivot.shape[:-1] + (1, 4))).squeeze(-2)
    quat = quat / quat.norm(dim=-1, keepdim=True)
    return torch.where(quat[..., 3:] < 0, -quat, quat)


def rotmat_to_aa(rotmat: torch.Tensor) -> torch.Tensor:
    """The rotation log: (..., 3, 3) -> (..., 3) axis-angle with angle in [0, pi].

    Goes through the quaternion, which is well conditioned at every angle including pi
    (where the antisymmetric part of R vanishes and the direct formula breaks down).
    """
    return quat_to_aa(rotmat_to_quat(rotmat))


def rotmat_to_sixd(rotmat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): column 0 then column 1."""
    _check_last(rotmat, (3, 3), "rotmat_to_sixd")
    return torch.cat([rotmat[..., :, 0], rotmat[..., :, 1]], dim=-1)


def sixd_to_rotmat(sixd: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt; any input with independent halves is valid."""
    _check_last(sixd, (6,), "sixd_to_rotmat")
    a1, a2 = sixd[..., :3], sixd[..., 3:]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)  # columns


def aa_to_sixd(aa: torch.Tensor) -> torch.Tensor:
    return rotmat_to_sixd(aa_to_rotmat(aa))


def sixd_to_aa(sixd: torch.Tensor) -> torch.Tensor:
    return rotmat_to_aa(sixd_to_rotmat(sixd))


_AXIS = {"x": 0, "y": 1, "z": 2}


def _parse_order(order: str) -> tuple[list[int], bool]:
    """'XYZ' -> ([0, 1, 2], intrinsic=True); 'zyx' -> ([2, 1, 0], False)."""
    if len(order) != 3 or not (order.isupper() or order.islower()) or \
            any(c not in _AXIS for c in order.lower()):
        raise ValueError(f"Euler order must be 3 letters of x/y/z, all upper case (intrinsic) or all "
                         f"lower case (extrinsic), got {order!r}")
    axes = [_AXIS[c] for c in order.lower()]
    if axes[0] == axes[1] or axes[1] == axes[2]:
        raise ValueError(f"Euler order {order!r} repeats an axis twice in a row")
    return axes, order.isupper()


def _axis_rotmat(axis: int, angle: torch.Tensor) -> torch.Tensor:
    """Elementary rotation about x, y or z. (...,) -> (..., 3, 3)."""
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    if axis == 0:
        rows = [one, zero, zero, zero, c, -s, zero, s, c]
    elif axis == 1:
        rows = [c, zero, s, zero, one, zero, -s, zero, c]
    else:
        rows = [c, -s, zero, s, c, zero, zero, zero, one]
    return torch.stack(rows, dim=-1).reshape(angle.shape + (3, 3))


def euler_to_rotmat(euler: torch.Tensor, order: str) -> torch.Tensor:
    """(..., 3) angles in radians -> (..., 3, 3). Any of the 12 orders, intrinsic or extrinsic."""
    _check_last(euler, (3,), "euler_to_rotmat")
    axes, intrinsic = _parse_order(order)
    mats = [_axis_rotmat(ax, euler[..., i]) for i, ax in enumerate(axes)]
    # intrinsic: R = R_1 R_2 R_3; extrinsic: R = R_3 R_2 R_1
    return mats[0] @ mats[1] @ mats[2] if intrinsic else mats[2] @ mats[1] @ mats[0]


def rotmat_to_euler(rotmat: torch.Tensor, order: str) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) angles in radians, as scipy's `Rotation.as_euler(order)` returns them
    away from gimbal lock: the middle angle in [-pi/2, pi/2], the others in (-pi, pi].

    Tait-Bryan orders only (three different axes), which is what BVH, ASF and the metric use.
    """
    _check_last(rotmat, (3, 3), "rotmat_to_euler")
    axes, intrinsic = _parse_order(order)
    if len(set(axes)) != 3:
        raise ValueError(f"rotmat_to_euler supports Tait-Bryan orders (3 different axes), got {order!r}")
    if not intrinsic:
        # extrinsic 'abc' is intrinsic 'CBA' with the angles reversed
        return rotmat_to_euler(rotmat, order[::-1].upper()).flip(-1)
    i, j, k = axes
    # +1 for cyclic orders (XYZ, YZX, ZXY), -1 for the others
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    r = rotmat
    cos_b = torch.sqrt(r[..., i, i] ** 2 + r[..., i, j] ** 2)
    b = torch.atan2(sign * r[..., i, k], cos_b)
    a = torch.atan2(-sign * r[..., j, k], r[..., k, k])
    c = torch.atan2(-sign * r[..., i, j], r[..., i, i])
    return torch.stack([a, b, c], dim=-1)


def rotmat_to_euler_srnn(rotmat: torch.Tensor) -> torch.Tensor:
    """The exp-map benchmarks' Euler angles (SRNN's RotMat2Euler). (..., 3, 3) -> (..., 3) radians.

    Away from R[0, 2] = +-1 this is ``rotmat_to_euler(R^T, "xyz")``: E2 = -asin(R[0, 2]) in
    [-pi/2, pi/2], E1 = atan2(R[1, 2], R[2, 2]) and E3 = atan2(R[0, 1], R[0, 0]) in (-pi, pi]
    (the reference divides both atan2 arguments by cos E2 >= 0, which changes nothing).
    Where R[0, 2] is exactly +-1 the benchmark code answers E3 = 0, E2 = -+pi/2 and
    E1 = atan2(R[0, 1], R[0, 2]), which is 0 or +-pi for a rotation matrix (R[0, 1] = 0 there):
    not a decomposition of R, but what every published number was computed with, so it is kept.
    |R[0, 2]| > 1 (rounding in a nearly orthonormal matrix) takes the same branch, where the
    reference's asin would give NaN. Gradients are those of the general branch; the special
    branch is constant (and at exactly +-1 the gradient is undefined, as the angles jump).
    """
    _check_last(rotmat, (3, 3), "rotmat_to_euler_srnn")
    general = rotmat_to_euler(rotmat.transpose(-1, -2), "xyz")  # (..., 3) = (E1, E2, E3)
    r01, r02 = rotmat[..., 0, 1], rotmat[..., 0, 2]
    special = r02.abs() >= 1.0  # (...,)
    half_pi = torch.full_like(r02, torch.pi / 2)
    e2_special = torch.where(r02 < 0, half_pi, -half_pi)
    e1_special = torch.atan2(r01, torch.sign(r02))
    special_euler = torch.stack([e1_special, e2_special, torch.zeros_like(r02)], dim=-1)
    return torch.where(special[..., None], special_euler, general)


def relative_rotation(rotmat_from: torch.Tensor, rotmat_to: torch.Tensor) -> torch.Tensor:
    """The rotation D with rotmat_to = rotmat_from @ D (expressed in the moving frame of `from`).

    For consecutive frames of a joint's local rotation this is the frame-to-frame change, whose
    log is the angular velocity in rad/frame; unlike differences of axis-angle values it has no
    jump when the angle crosses pi. (..., 3, 3), (..., 3, 3) -> (..., 3, 3).
    """
    return rotmat_from.transpose(-1, -2) @ rotmat_to


def relative_rotation_log(rotmat_from: torch.Tensor, rotmat_to: torch.Tensor) -> torch.Tensor:
    """log(R_from^T R_to) as axis-angle (..., 3): angular velocity between two frames, rad/frame."""
    return rotmat_to_aa(relative_rotation(rotmat_from, rotmat_to))


def geodesic_angle(rotmat_a: torch.Tensor, rotmat_b: torch.Tensor) -> torch.Tensor:
    """The angle in [0, pi] of the rotation between a and b, arccos((tr(A B^T) - 1) / 2).

    Computed as atan2(|v|, tr - 1) with v the antisymmetric part (|v| = 2 sin t, tr - 1 = 2 cos t),
    which keeps full precision and finite gradients near 0 and pi where arccos does not.
    (..., 3, 3), (..., 3, 3) -> (...,).
    """
    _check_last(rotmat_a, (3, 3), "geodesic_angle")
    _check_last(rotmat_b, (3, 3), "geodesic_angle")
    d = rotmat_a @ rotmat_b.transpose(-1, -2)
    v = torch.stack([d[..., 2, 1] - d[..., 1, 2], d[..., 0, 2] - d[..., 2, 0], d[..., 1, 0] - d[..., 0, 1]], -1)
    trace = d[..., 0, 0] + d[..., 1, 1] + d[..., 2, 2]
    v2 = (v * v).sum(-1)
    tiny = torch.finfo(d.dtype).tiny
    norm_v = torch.sqrt(v2.clamp(min=tiny))
    return torch.atan2(norm_v, trace - 1.0)


# ---------------------------------------------------------------------------------------------
# numpy / scipy: float64 arrays, not differentiable (see the module's top for the conventions)


def _check_last_np(x: np.ndarray, shape: tuple[int, ...], name: str) -> None:
    if x.ndim < len(shape) or tuple(x.shape[x.ndim - len(shape):]) != shape:
        raise ValueError(f"{name}: expected shape (..., {', '.join(map(str, shape))}), got {x.shape}")


def _parse_sequence(order: str) -> tuple[list[int], bool]:
    """A sequence of elementary rotations of any length, repeats allowed: 'ZYX' -> ([2, 1, 0], True),
    'zxz' -> ([2, 0, 2], False). Upper case is intrinsic, lower case extrinsic, as for `_parse_order`."""
    if not order or not (order.isupper() or order.islower()) or any(c not in _AXIS for c in order.lower()):
        raise ValueError(f"Euler order must be letters of x/y/z, all upper case (intrinsic) or all "
                         f"lower case (extrinsic), got {order!r}")
    return [_AXIS[c] for c in order.lower()], order.isupper()


def euler_to_quat_np(euler: np.ndarray, order: str) -> np.ndarray:
    """Elementary rotations composed in `order`: (..., n) radians -> (..., 4) unit quaternions
    (x, y, z, w), w of either sign.

    `order` has n letters (any n >= 1, repeated axes allowed, as BVH channel lists are): upper case
    is intrinsic, R = R_1 @ R_2 @ ... @ R_n; lower case is extrinsic (fixed axes, as ASF/AMC),
    R = R_n @ ... @ R_1. For three different axes this is scipy's ``Rotation.from_euler(order,
    euler)``. Composed as quaternion products in numpy: an order of magnitude faster than
    scipy's from_euler on a BVH file's rotations (benchmarks/bench_bvh.py), and from_euler
    refuses one- and two-axis sequences and repeats other than the proper Euler ones.
    """
    euler = np.asarray(euler, dtype=np.float64)
    axes, intrinsic = _parse_sequence(order)
    if euler.ndim < 1 or euler.shape[-1] != len(axes):
        raise ValueError(f"euler_to_quat_np: order {order!r} needs (..., {len(axes)}) angles, "
                         f"got {euler.shape}")
    if not intrinsic:
        # extrinsic a1 a2 a3 is R_3 R_2 R_1: the intrinsic composition of the reversed sequence
        euler, axes = euler[..., ::-1], axes[::-1]
    half = 0.5 * euler
    sin, cos = np.sin(half), np.cos(half)  # (..., n)
    zero = np.zeros(euler.shape[:-1])
    quat = [zero, zero, zero, cos[..., 0]]  # components x, y, z, w of the first elementary rotation
    quat[axes[0]] = sin[..., 0]
    for i in range(1, len(axes)):
        # q <- q * e with e = (s on axis a, w): the elementary quaternion of the next rotation.
        a = axes[i]
        b, c = (a + 1) % 3, (a + 2) % 3  # cyclic successors: e_a x e_b = e_c
        s, w = sin[..., i], cos[..., i]
        q_a, q_b, q_c, q_w = quat[a], quat[b], quat[c], quat[3]
        # (v, q_w) * (s e_a, w) = (q_w s e_a + w v + s v x e_a, q_w w - s v_a), v x e_a = q_c e_b - q_b e_c
        quat[a] = q_w * s + w * q_a
        quat[b] = w * q_b + s * q_c
        quat[c] = w * q_c - s * q_b
        quat[3] = q_w * w - s * q_a
    return np.stack(quat, axis=-1)


# Below this |v| = sin(angle / 2), angle / sin(angle / 2) is 2 / w to float64 precision (the next
# Taylor term is (1/3) |v|^2 ~ 1e-17).
_SMALL_HALF_SINE = 1e-8


def quat_to_aa_np(quat: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w), any norm > 0 -> (..., 3) axis-angle, angle in [0, pi].

    The numpy twin of `quat_to_aa`: q and -q are one rotation, and w >= 0 picks the angle in
    [0, pi]; the angle comes from atan2, accurate at every angle.
    """
    quat = np.asarray(quat, dtype=np.float64)
    _check_last_np(quat, (4,), "quat_to_aa_np")
    quat = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    quat = np.where(quat[..., 3:] < 0, -quat, quat)
    vector, w = quat[..., :3], quat[..., 3:]
    half_sine = np.linalg.norm(vector, axis=-1, keepdims=True)  # sin(angle / 2)
    small = half_sine < _SMALL_HALF_SINE  # there w ~ 1; elsewhere w may be 0 (angle pi)
    factor = np.where(small, 2.0 / np.where(small, w, 1.0),
                      2.0 * np.arctan2(half_sine, w) / np.where(small, 1.0, half_sine))
    return vector * factor


def quat_multiply_np(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p * q of (x, y, z, w) quaternions, broadcast: (..., 4), (..., 4) -> (..., 4).
    As matrices it is P @ Q."""
    p, q = np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)
    _check_last_np(p, (4,), "quat_multiply_np")
    _check_last_np(q, (4,), "quat_multiply_np")
    pv, pw = p[..., :3], p[..., 3:]
    qv, qw = q[..., :3], q[..., 3:]
    vector = pw * qv + qw * pv + np.cross(pv, qv)
    scalar = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
    return np.concatenate([vector, scalar], axis=-1)


def _scipy_flat(x: np.ndarray, tail: tuple[int, ...], name: str) -> tuple[np.ndarray, tuple[int, ...]]:
    """(..., *tail) -> (M, *tail) for scipy (whose Rotation takes one batch axis) and the batch shape."""
    x = np.asarray(x, dtype=np.float64)
    _check_last_np(x, tail, name)
    batch = x.shape[:x.ndim - len(tail)]
    return x.reshape((-1,) + tail), batch


def rotmat_to_aa_np(rotmat: np.ndarray) -> np.ndarray:
    """scipy's ``Rotation.from_matrix(R).as_rotvec()``: (..., 3, 3) -> (..., 3), angle in [0, pi].

    scipy first projects a non-orthonormal matrix to the nearest rotation; a matrix with
    determinant <= 0 makes it raise ValueError.
    """
    flat, batch = _scipy_flat(rotmat, (3, 3), "rotmat_to_aa_np")
    if flat.shape[0] == 0:
        return np.zeros(batch + (3,))
    return Rotation.from_matrix(flat).as_rotvec().reshape(batch + (3,))


def aa_to_euler_np(aa: np.ndarray, order: str) -> np.ndarray:
    """scipy's ``Rotation.from_rotvec(aa).as_euler(order)``: (..., 3) -> (..., 3) radians.

    At gimbal lock scipy warns (UserWarning) and sets the third angle to 0; the angles still
    compose to the same rotation.
    """
    flat, batch = _scipy_flat(aa, (3,), "aa_to_euler_np")
    if flat.shape[0] == 0:
        return np.zeros(batch + (3,))
    return Rotation.from_rotvec(flat).as_euler(order).reshape(batch + (3,))


def rotmat_to_euler_np(rotmat: np.ndarray, order: str) -> np.ndarray:
    """scipy's ``Rotation.from_matrix(R).as_euler(order)``: (..., 3, 3) -> (..., 3) radians.

    fairmotion's Euler metric is this with order "XYZ". Unlike the torch `rotmat_to_euler`, a
    non-orthonormal matrix is first projected to the nearest rotation, and gimbal lock is resolved
    as scipy does it (third angle 0, with a UserWarning); a determinant <= 0 or NaN / inf entries
    make scipy raise.
    """
    flat, batch = _scipy_flat(rotmat, (3, 3), "rotmat_to_euler_np")
    if flat.shape[0] == 0:
        return np.zeros(batch + (3,))
    return Rotation.from_matrix(flat).as_euler(order).reshape(batch + (3,))


def aa_to_euler_srnn_np(aa: np.ndarray) -> np.ndarray:
    """The benchmarks' Euler angles of axis-angle rotations: (..., 3) -> (..., 3) radians (E1, E2, E3).

    ``rotmat_to_euler_srnn(aa_to_rotmat(aa))`` computed in float64 torch, so that numpy callers
    (the protocol metrics) and torch callers get one convention from one definition.
    """
    aa = np.asarray(aa, dtype=np.float64)
    _check_last_np(aa, (3,), "aa_to_euler_srnn_np")
    with torch.no_grad():
        return rotmat_to_euler_srnn(aa_to_rotmat(torch.from_numpy(aa))).numpy()


def slerp_aa_np(times: np.ndarray, aa: np.ndarray, new_times: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of rotations sampled over time, with scipy's `Slerp`.

    times (T,) increasing, aa (T, ..., 3) the rotations at those times, new_times (T',) within
    [times[0], times[-1]] -> (T', ..., 3) axis-angle. Each trailing index (e.g. each joint) is
    interpolated on its own, along the shorter arc between consecutive samples.
    """
    aa = np.asarray(aa, dtype=np.float64)
    _check_last_np(aa, (3,), "slerp_aa_np")
    times, new_times = np.asarray(times), np.asarray(new_times)
    if times.ndim != 1 or aa.ndim < 2 or aa.shape[0] != times.shape[0]:
        raise ValueError(f"slerp_aa_np: expected times (T,) and aa (T, ..., 3), got {times.shape} "
                         f"and {aa.shape}")
    series = aa.reshape(aa.shape[0], -1, 3)  # (T, K, 3)
    out = np.empty((new_times.shape[0], series.shape[1], 3))
    for k in range(series.shape[1]):
        out[:, k] = Slerp(times, Rotation.from_rotvec(series[:, k]))(new_times).as_rotvec()
    return out.reshape(new_times.shape[:1] + aa.shape[1:])


def slerp_pair_aa_np(a: np.ndarray, b: np.ndarray, u: float | np.ndarray) -> np.ndarray:
    """The rotations a share `u` of the way from `a` to `b` along the shorter arc, every joint at
    once (what `slerp_aa_np` computes between two samples, without building a Slerp per joint).

    a, b (..., 3) axis-angle; u a scalar in [0, 1] or an array broadcasting against (...) ->
    (..., 3): a * exp(u * log(a^-1 b)), with scipy's `Rotation`.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    _check_last_np(a, (3,), "slerp_pair_aa_np")
    if a.shape != b.shape:
        raise ValueError(f"slerp_pair_aa_np: a {a.shape} and b {b.shape} differ")
    ra, rb = Rotation.from_rotvec(a.reshape(-1, 3)), Rotation.from_rotvec(b.reshape(-1, 3))
    step = (ra.inv() * rb).as_rotvec()  # (K, 3), the shorter arc: angle <= pi
    share = np.broadcast_to(np.asarray(u, dtype=np.float64), a.shape[:-1]).reshape(-1, 1)
    return (ra * Rotation.from_rotvec(step * share)).as_rotvec().reshape(a.shape)
