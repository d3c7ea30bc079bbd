"""Evaluation: a model on fixed windows of a prepared folder, with the field's metrics.

Reported per horizon (frames, default the quarters of the prediction: 6/12/18/24 for 24 frames):
- ``mae``: fairmotion's Euler-angle MAE exactly as fairmotion computes it (cumulative sum of
  the window-mean per-frame L2 error over the Euler angles whose target varies);
- ``geodesic``: mean joint rotation angle error at that frame (radians);
- ``mpjpe``: mean joint position error at that frame by forward kinematics (skeleton units);
and the kinematic plausibility of the prediction against the ground truth: the share of
velocities/accelerations outside the training split's 1st-99th percentile bounds, and the jump
into the first predicted frame. Overall and per action; per action the Euler dimension mask is
the one fairmotion would compute on that action's windows alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from motionpred import metrics, models, representations, rotations
from motionpred.dataset import PreparedData, WindowDataset
from motionpred.errors import MotionpredError
from motionpred.formats import skeletons
from motionpred.predict import Predictor
from motionpred.skeleton import Skeleton

PLAUSIBILITY_PERCENTILES = (1.0, 99.0)


def default_horizons(tgt_len: int) -> tuple[int, ...]:
    """The quarters of the prediction length: (6, 12, 18, 24) for 24 frames, (3, 5, 8, 10) for 10."""
    return tuple(sorted({max(1, math.floor(tgt_len * q / 4 + 0.5)) for q in (1, 2, 3, 4)}))


def check_horizons(horizons: Sequence[int], tgt_len: int, name: str = "horizons") -> list[int]:
    """The horizons as a list, each a distinct frame 1..tgt_len of the prediction; MotionpredError
    naming `name` (e.g. the flag --horizons) otherwise."""
    expected = f"distinct frames in 1..{tgt_len} (the prediction length)"
    horizons = list(horizons)
    if not horizons:
        raise MotionpredError(f"{name}: expected {expected}, got none")
    for h in horizons:
        if isinstance(h, bool) or not isinstance(h, (int, np.integer)) or not 1 <= h <= tgt_len:
            raise MotionpredError(f"{name}: expected {expected}, got {h!r}")
    if len(set(horizons)) != len(horizons):
        raise MotionpredError(f"{name}: expected {expected}, got {', '.join(map(str, horizons))}")
    return [int(h) for h in horizons]


def parse_horizons(text: str, tgt_len: int, name: str = "--horizons") -> list[int]:
    """"6,12,24" -> [6, 12, 24], checked against the prediction length."""
    try:
        horizons = [int(h) for h in text.split(",")]
    except ValueError:
        raise MotionpredError(f"{name}: expected frames in 1..{tgt_len}, comma-separated, got {text!r}") from None
    return check_horizons(horizons, tgt_len, name)


def check_joints(joints: Sequence[int], num_joints: int, name: str = "joints") -> list[int]:
    """The joints as a list of distinct indices 0..num_joints-1; MotionpredError naming `name` otherwise."""
    expected = f"distinct joint indices in 0..{num_joints - 1} or joint names"
    joints = list(joints)
    if not joints:
        raise MotionpredError(f"{name}: expected {expected}, got none")
    for j in joints:
        if isinstance(j, bool) or not isinstance(j, (int, np.integer)) or not 0 <= j < num_joints:
            raise MotionpredError(f"{name}: expected {expected}, got {j!r}")
    if len(set(joints)) != len(joints):
        raise MotionpredError(f"{name}: expected {expected}, got {', '.join(map(str, joints))}")
    return [int(j) for j in joints]


def parse_joints(text: str, skeleton: Skeleton, name: str = "--joints") -> list[int] | None:
    """"all" -> None (every joint); "3,LeftArm" -> their indices, names looked up in the skeleton."""
    if text.strip() == "all":
        return None
    joints = []
    for item in (t.strip() for t in text.split(",")):
        try:
            joints.append(int(item))
        except ValueError:
            try:
                joints.append(skeleton.index(item))
            except MotionpredError as err:
                raise MotionpredError(f"{name}: {err}") from None
    return check_joints(joints, len(skeleton), name)


def default_joints(data: PreparedData) -> list[int] | None:
    """fairmotion's 15 major joints on SMPL data; all joints otherwise."""
    if data.skeleton.names == skeletons.smpl_skeleton().names:
        return list(metrics.SMPL_MAJOR_JOINTS)
    return None


def zero_velocity_predictor(data: PreparedData) -> Predictor:
    """The baseline needs no training: it repeats the last observed frame."""
    model = models.build("zero_velocity", data.num_joints, 3, data.src_len, data.tgt_len)
    return Predictor(model=model, representation="aa", normalizer=representations.Normalizer(data.mean, data.std),
                     num_joints=data.num_joints, src_len=data.src_len, tgt_len=data.tgt_len, fps=data.fps,
                     skeleton=data.skeleton, name="zero_velocity")


@dataclass
class Predictions:
    src: np.ndarray  # (N, S, J, 3) observed, radians
    pred: np.ndarray  # (N, T, J, 3) predicted
    tgt: np.ndarray  # (N, T, J, 3) ground truth
    actions: list[str]  # (N,)


def run_model(predictor: Predictor, dset: WindowDataset, batch_size: int = 256, progress: bool = False,
              bf16: bool = False) -> Predictions:
    """Predict every window of a dataset (in order)."""
    if predictor.src_len != dset.src_len or predictor.tgt_len != dset.tgt_len:
        raise MotionpredError(f"the model maps {predictor.src_len} -> {predictor.tgt_len} frames, the data "
                              f"has windows of {dset.src_len} -> {dset.tgt_len}")
    srcs, preds, tgts = [], [], []
    num_joints = predictor.num_joints
    batches = range(0, len(dset), batch_size)
    for start in tqdm(batches, desc="evaluate", unit="batch", disable=not progress, leave=False):
        src, tgt = dset.batch(np.arange(start, min(start + batch_size, len(dset))))
        src = src.reshape(src.shape[0], src.shape[1], num_joints, 3)
        pred = predictor.predict(src, autocast_bf16=bf16)
        srcs.append(src.numpy())
        preds.append(pred.cpu().double().numpy())
        tgts.append(tgt.reshape(tgt.shape[0], tgt.shape[1], num_joints, 3).numpy())
    if not srcs:
        raise MotionpredError(f"the {dset.split} split has no evaluation windows")
    return Predictions(src=np.concatenate(srcs).astype(np.float64), pred=np.concatenate(preds),
                       tgt=np.concatenate(tgts).astype(np.float64), actions=dset.actions())


def _rotmat(aa: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return rotations.aa_to_rotmat(torch.from_numpy(aa)).numpy()


def plausibility_bounds(data: PreparedData, kind: str = "aa") -> dict:
    lo_p, hi_p = PLAUSIBILITY_PERCENTILES
    out = {}
    for quantity in ("velocity", "acceleration"):
        pct = data.kinematic_stats(kind, quantity)["percentiles"]
        out[quantity] = (pct[int(lo_p)], pct[int(hi_p)])
    return out


def score(p: Predictions, data: PreparedData, horizons: Sequence[int] | None = None,
          joints: Sequence[int] | None = None, mae_only: bool = False) -> dict:
    """Metrics of a set of predictions: {"mae": {h: ...}, "geodesic": ..., "mpjpe": ...,
    "plausibility": {"prediction": ..., "ground_truth": ...}, "windows": N}."""
    horizons = tuple(horizons or default_horizons(p.pred.shape[1]))
    pred_r, tgt_r = _rotmat(p.pred), _rotmat(p.tgt)
    result: dict = {"windows": int(p.pred.shape[0]),
                    "mae": {str(h): v for h, v in metrics.euler_mae(pred_r, tgt_r, horizons, joints).items()}}
    if mae_only:
        return result
    geo = metrics.geodesic_error(pred_r, tgt_r, joints)
    result["geodesic"] = {str(h): float(geo[h - 1]) for h in horizons}
    pos = metrics.mpjpe(p.pred, p.tgt, data.skeleton, joints=joints)
    result["mpjpe"] = {str(h): float(pos[h - 1]) for h in horizons}
    result["mpjpe_units"] = metrics.position_units(data.skeleton)
    bounds = plausibility_bounds(data)
    result["plausibility"] = {"prediction": metrics.plausibility(p.src, p.pred, bounds),
                              "ground_truth": metrics.plausibility(p.src, p.tgt, bounds)}
    return result


def evaluate(predictor: Predictor, data: PreparedData, split: str = "test", horizons: Sequence[int] | None = None,
             joints: Sequence[int] | None | str = "default", batch_size: int = 256, progress: bool = False,
             per_action: bool = True, bf16: bool = False) -> dict:
    """The full report for one split: overall and per action."""
    if joints == "default":
        joints = default_joints(data)
    elif joints is not None:
        joints = check_joints(joints, data.num_joints)
    if horizons is not None:
        horizons = check_horizons(horizons, data.tgt_len)
    dset = WindowDataset(data, split)
    p = run_model(predictor, dset, batch_size, progress, bf16)
    report = {"model": predictor.name, "split": split, "horizons": list(horizons or default_horizons(data.tgt_len)),
              "fps": data.fps, "joints": "all" if joints is None else list(joints),
              **score(p, data, horizons, joints)}
    if per_action:
        actions = np.asarray(p.actions)
        report["per_action"] = {}
        for action in sorted(set(p.actions)):
            sel = actions == action
            sub = Predictions(p.src[sel], p.pred[sel], p.tgt[sel], [action] * int(sel.sum()))
            report["per_action"][action] = score(sub, data, horizons, joints)
    return report


def validation_mae(predictor: Predictor, dset: WindowDataset, data: PreparedData, batch_size: int = 256,
                   bf16: bool = False) -> dict[str, float]:
    """MAE at the default horizons on a dataset (used every epoch during training)."""
    p = run_model(predictor, dset, batch_size, bf16=bf16)
    return score(p, data, joints=default_joints(data), mae_only=True)["mae"]
