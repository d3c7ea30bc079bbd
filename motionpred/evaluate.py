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
from typing import TYPE_CHECKING, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from motionpred import metrics, models, representations, rotations
from motionpred.dataset import PreparedData, WindowDataset
from motionpred.errors import MotionpredError
from motionpred.formats import skeletons
from motionpred.predict import Predictor
from motionpred.skeleton import Skeleton

if TYPE_CHECKING:
    from motionpred.losses import MotionLoss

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


def zero_velocity_predictor(data: PreparedData, representation: str = "aa") -> Predictor:
    """The baseline needs no training: it repeats the last observed frame (of the rotations, or
    of the protocol's joint positions for "xyz": the same prediction, seen as positions)."""
    if representation == representations.POSITIONS:
        joints = len(data.xyz_joints)
        normalizer = representations.Normalizer(np.zeros(3 * joints), np.ones(3 * joints))
    else:
        representation, joints = "aa", data.num_joints
        normalizer = representations.Normalizer(data.mean, data.std)
    model = models.build("zero_velocity", joints, 3, data.src_len, data.tgt_len)
    return Predictor(model=model, representation=representation, normalizer=normalizer,
                     num_joints=joints, src_len=data.src_len, tgt_len=data.tgt_len, fps=data.fps,
                     skeleton=data.skeleton, name="zero_velocity")


@dataclass
class Predictions:
    src: np.ndarray  # (N, S, J, 3) observed, radians
    pred: np.ndarray  # (N, T, J, 3) predicted
    tgt: np.ndarray  # (N, T, J, 3) ground truth
    actions: list[str]  # (N,)
    loss: float | None = None  # the mean over windows of run_model's loss_fn, when it was given one


def run_model(predictor: Predictor, dset: WindowDataset, batch_size: int = 256, progress: bool = False,
              bf16: bool = False, loss_fn: MotionLoss | None = None) -> Predictions:
    """Predict every window of a dataset (in order). With `loss_fn` (a `losses.MotionLoss`), also
    its mean over the windows, from the same forward pass (training's validation needs both)."""
    if predictor.src_len != dset.src_len or predictor.tgt_len != dset.tgt_len:
        raise MotionpredError(f"the model maps {predictor.src_len} -> {predictor.tgt_len} frames, the data "
                              f"has windows of {dset.src_len} -> {dset.tgt_len}")
    srcs, preds, tgts = [], [], []
    num_joints, rep = predictor.num_joints, predictor.representation
    loss_sum = 0.0
    batches = range(0, len(dset), batch_size)
    for start in tqdm(batches, desc="evaluate", unit="batch", disable=not progress, leave=False):
        src, tgt = dset.batch(np.arange(start, min(start + batch_size, len(dset))))
        src = src.reshape(src.shape[0], src.shape[1], num_joints, 3)
        tgt = tgt.reshape(tgt.shape[0], tgt.shape[1], num_joints, 3)
        feats = predictor.predict_features(src, autocast_bf16=bf16)
        with torch.inference_mode():
            if loss_fn is not None:
                device = feats.device
                loss, _ = loss_fn(feats, representations.encode(tgt.to(device), rep),
                                  representations.encode(src.to(device), rep))
                loss_sum += float(loss) * src.shape[0]
            pred = representations.decode(feats, rep, num_joints)
        srcs.append(src.numpy())
        preds.append(pred.cpu().double().numpy())
        tgts.append(tgt.numpy())
    if not srcs:
        raise MotionpredError(f"the {dset.split} split has no evaluation windows")
    return Predictions(src=np.concatenate(srcs).astype(np.float64), pred=np.concatenate(preds),
                       tgt=np.concatenate(tgts).astype(np.float64), actions=dset.actions(),
                       loss=loss_sum / len(dset) if loss_fn is not None else None)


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
    constant = data.constant_channels
    result["plausibility"] = {"prediction": metrics.plausibility(p.src, p.pred, bounds, constant=constant),
                              "ground_truth": metrics.plausibility(p.src, p.tgt, bounds, constant=constant)}
    return result


def evaluate(predictor: Predictor, data: PreparedData, split: str = "test", horizons: Sequence[int] | None = None,
             joints: Sequence[int] | None | str = "default", batch_size: int = 256, progress: bool = False,
             per_action: bool = True, bf16: bool = False) -> dict:
    """The full report for one split: overall and per action."""
    if predictor.representation == representations.POSITIONS:
        raise MotionpredError(f"{predictor.name}: a position (xyz) model is scored on its protocol's tables: "
                              "`motionpred evaluate --protocol NAME`")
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


def scored_actions(dset: WindowDataset, data: PreparedData) -> list[str]:
    """The validation actions the test tables score, in order: in a protocol folder those with test
    files (the protocol's record of what is missing); elsewhere those the folder's test split has.
    Validation windows are spread unevenly over actions (cmu-li's tails are 81 % basketball_signal
    and directing_traffic, cmu60's held-out files 88 %, and neither action has a test file), so
    the checkpoint is chosen on the mean over these actions, as the tables average actions."""
    actions = set(dset.actions())
    if data.protocol:
        unscored = set(data.protocol.get("missing", {}).get("test", []))
    else:
        unscored = actions - set(WindowDataset(data, "test").actions())
    return sorted(actions - unscored)


def validation_mpjpe(predictor: Predictor, dset: WindowDataset, data: PreparedData, batch_size: int = 256,
                     bf16: bool = False) -> dict[str, float]:
    """A position model's per-frame error on a dataset of positions (mm, mean over its joints
    and windows): at the default horizons, "mean" over all predicted frames and windows, and, in
    a protocol folder, "scored_mean": the mean over the `scored_actions` of each action's mean,
    as the tables average actions. Used every epoch; the protocol's filled, all-joint MPJPE is
    `evaluate_protocol`'s."""
    return mpjpe_summary(run_model(predictor, dset, batch_size, bf16=bf16), dset, data)


def mpjpe_summary(p: Predictions, dset: WindowDataset, data: PreparedData) -> dict[str, float]:
    """`validation_mpjpe` of predictions `run_model` made on `dset`."""
    errors = metrics.mpjpe_per_frame(p.pred, p.tgt)
    per_frame = errors.mean  # (T,)
    out = {str(h): float(per_frame[h - 1]) for h in default_horizons(p.pred.shape[1])}
    out["mean"] = float(per_frame.mean())
    if data.protocol:
        actions = np.asarray(dset.actions())
        per_window = errors.per_window.mean(axis=1)  # (N,)
        means = [per_window[actions == a].mean() for a in scored_actions(dset, data)]
        if means:
            out["scored_mean"] = float(np.mean(means))
    return out


def validation_mae(predictor: Predictor, dset: WindowDataset, data: PreparedData, batch_size: int = 256,
                   bf16: bool = False) -> dict[str, float]:
    """MAE at the default horizons on a dataset, over all its windows."""
    return validation_mae_scored(predictor, dset, data, batch_size, bf16)[0]


def validation_mae_scored(predictor: Predictor, dset: WindowDataset, data: PreparedData, batch_size: int = 256,
                          bf16: bool = False) -> tuple[dict[str, float], dict[str, float] | None]:
    """MAE at the default horizons over all windows, and the mean over the `scored_actions` of
    each action's MAE (None when the split names no scored action). Used every epoch: an angle
    model's checkpoint is chosen on the second at the last horizon."""
    return mae_summary(run_model(predictor, dset, batch_size, bf16=bf16), dset, data)


def mae_summary(p: Predictions, dset: WindowDataset,
                data: PreparedData) -> tuple[dict[str, float], dict[str, float] | None]:
    """`validation_mae_scored` of predictions `run_model` made on `dset`."""
    joints = default_joints(data)
    horizons = default_horizons(p.pred.shape[1])
    pred_r, tgt_r = _rotmat(p.pred), _rotmat(p.tgt)
    overall = {str(h): v for h, v in metrics.euler_mae(pred_r, tgt_r, horizons, joints).items()}
    actions = np.asarray(p.actions)
    scored = scored_actions(dset, data)
    if not scored:
        return overall, None
    per_action = [metrics.euler_mae(pred_r[actions == a], tgt_r[actions == a], horizons, joints) for a in scored]
    return overall, {str(h): float(np.mean([m[h] for m in per_action])) for h in horizons}


# ----------------------------------------------------------------------------------------------
# the field's benchmark tables (a folder made by `prepare --protocol`)

def _frames(data: PreparedData, windows: np.ndarray, offset: int, length: int) -> np.ndarray:
    """(N, length) frame indices into the folder's arrays: `length` frames from `offset` of each window."""
    starts = np.asarray([data.clips[c]["start"] for c in windows[:, 0]], dtype=np.int64) + windows[:, 1]
    return starts[:, None] + offset + np.arange(length)


class _TableScorer:
    """Per-window errors of one window rule's windows for every table of that rule."""

    def __init__(self, data: PreparedData, protocol, representation: str):
        from motionpred.protocols import skeletons as protocol_skeletons

        self.data, self.protocol, self.rep = data, protocol, representation
        self.fill = protocol_skeletons.PROTOCOL_JOINTS[protocol.name]
        self.positions_of = lambda aa: protocol_skeletons.protocol_positions(protocol.name, aa)
        meta = data.protocol
        self.angle_channels = meta.get("angle_channels")
        # the training mean of every exp-map row channel (Martinez fills unpredicted ones with it)
        self.mean_row = np.concatenate([np.zeros(3), data.mean.astype(np.float64)])

    def _rows(self, aa: np.ndarray) -> np.ndarray:
        """(N, T, J, 3) axis-angle -> (N, T, 3 + 3J) exp-map rows; translation zero (the metric zeroes it)."""
        flat = aa.reshape(aa.shape[0], aa.shape[1], -1)
        return np.concatenate([np.zeros(flat.shape[:2] + (3,)), flat], axis=-1)

    def errors(self, table, pred: np.ndarray, gt_aa: np.ndarray, gt_pos: np.ndarray) -> np.ndarray | None:
        """(N, T) per-window, per-frame errors of `table`; None when the model cannot be scored on it
        (angles of a position model). pred: (N, T, J, 3) axis-angle or (N, T, P, 3) positions."""
        if table.metric == "euler_l2":
            if self.rep == representations.POSITIONS or self.angle_channels is None:
                return None
            gt_rows = self._rows(gt_aa)
            base = gt_rows if table.fill == "ground_truth" else np.broadcast_to(self.mean_row, gt_rows.shape)
            full = metrics.fill_from_ground_truth(self._rows(pred), base, self.angle_channels)
            return metrics.euler_l2_error(full, gt_rows, channels=table.channels).per_window
        if self.rep == representations.POSITIONS:
            full = metrics.fill_from_ground_truth(pred, gt_pos, self.fill.used, axis=-2)
        else:
            with torch.no_grad():
                pos = self.positions_of(torch.from_numpy(pred)).numpy()  # (N, T, J_fk, 3)
            full = metrics.fill_from_ground_truth(pos, gt_pos, self.fill.used, axis=-2)
        full = metrics.copy_joints(full, self.fill.duplicate_targets, self.fill.duplicate_sources)
        return metrics.mpjpe_per_frame(full, gt_pos, self.fill.scored).per_window


def _aggregate(per_window: np.ndarray, actions: np.ndarray, pooled: bool, frames: Sequence[int],
               labels: Sequence[str]) -> dict:
    """Per action and overall values at the reported frames: the mean over actions of the per-action
    means (the tables'), or over all windows pooled (AMASS)."""
    per_action = {}
    for action in sorted(set(actions.tolist())):
        curve = per_window[actions == action].mean(axis=0)
        per_action[action] = {"windows": int((actions == action).sum()),
                              "values": {lab: float(curve[k]) for k, lab in zip(frames, labels)}}
    if pooled:
        curve = per_window.mean(axis=0)
    else:
        curve = np.mean([per_window[actions == a].mean(axis=0) for a in per_action], axis=0)
    return {"mean": {lab: float(curve[k]) for k, lab in zip(frames, labels)}, "per_action": per_action,
            "curve": [float(v) for v in curve]}


def _published_beside(pub, entry: dict) -> dict:
    """A published row set beside a table's values: theirs and ours, each as the mean over the
    actions both have (and at the horizons both report), so the two numbers compare."""
    theirs = dict(pub.per_action)
    common = [a for a in entry["per_action"] if a in theirs]
    labels = [lab for lab in pub.labels_ms if lab in entry["mean"]]
    out = {"method": pub.method, "source": pub.source, "labels_ms": list(pub.labels_ms),
           "per_action": {a: dict(zip(pub.labels_ms, v)) for a, v in theirs.items()},
           "mean": dict(zip(pub.labels_ms, pub.mean)) if pub.mean else None, "mean_over": list(pub.mean_over),
           "common_actions": common, "checkpoint": pub.checkpoint}
    if common:
        index = {lab: i for i, lab in enumerate(pub.labels_ms)}
        out["common_mean"] = {lab: float(np.mean([theirs[a][index[lab]] for a in common])) for lab in labels}
        out["ours_common_mean"] = {lab: float(np.mean([entry["per_action"][a]["values"][lab] for a in common]))
                                   for lab in labels}
    return out


def evaluate_protocol(predictor: Predictor, data: PreparedData, batch_size: int = 256, progress: bool = False,
                      baseline: bool = True, bf16: bool = False, observed_frames: int | None = None) -> dict:
    """Every table of the folder's protocol (angles and 3D, each window rule) for one model, and
    zero-velocity's on the same windows: the report `evaluate --protocol` prints and writes.

    Errors are per frame at the horizons (not cumulative), per action and as the tables average
    them; horizons are labelled as the tables label them (`label_ms`), with the time they really
    span in these files (`real_ms`). Models may be angle models (scored on both metrics, 3D by the
    protocol's FK) or position ("xyz") models (3D only). `observed_frames` scores on the windows of
    that many observed frames instead of those of the frames the model reads (at least those, at
    most the folder's): models of different input lengths then compare on the same windows."""
    from motionpred import protocols

    if not data.protocol:
        raise MotionpredError(f"{data.root}: not a protocol folder; prepare it with "
                              "`motionpred prepare SRC --protocol NAME --out DIR`")
    protocol = protocols.get(data.protocol["name"])
    if predictor.src_len != data.src_len or predictor.tgt_len != data.tgt_len:
        raise MotionpredError(f"the model maps {predictor.src_len} -> {predictor.tgt_len} frames; {data.root} "
                              f"holds {protocol.name} windows of {data.src_len} -> {data.tgt_len} (prepare it "
                              f"with --src-len {predictor.src_len} --tgt-len {predictor.tgt_len})")
    frames = list(protocol.reachable_horizons(data.tgt_len))
    labels = [f"{(k + 1) * protocol.label_ms_per_frame:g}" for k in frames]
    real = protocol.horizon_real_ms(data.tgt_len)
    models_to_score = [("model", predictor)]
    if baseline:
        models_to_score.append(("zero_velocity", zero_velocity_predictor(data, predictor.representation)))
    scorer = _TableScorer(data, protocol, predictor.representation)
    source = "positions" if predictor.representation == representations.POSITIONS else "rotations"
    tables: dict[str, dict] = {}
    # a model that reads only its last frames is scored on the windows of that input length
    # (PGBIG's "all" rule has T - I - O + 1 per file: more, and earlier, for a smaller I)
    observed = predictor.observed_frames
    if observed_frames is not None:
        if not predictor.observed_frames <= observed_frames <= data.src_len:
            raise MotionpredError(f"observed_frames: the model reads {predictor.observed_frames} frames and "
                                  f"{data.root} holds {data.src_len}; got {observed_frames}")
        observed = observed_frames
    for rule in dict.fromkeys(t.window_rule for t in protocol.tables):
        windows = data.protocol_windows(rule, observed)
        rule_tables = [t for t in protocol.tables if t.window_rule == rule]
        actions = np.asarray([data.clips[c]["action"] for c in windows[:, 0]])
        errors = {(name, t.name): [] for name, _ in models_to_score for t in rule_tables}
        dset = WindowDataset(data, "test", source=source, windows=windows)
        for start in tqdm(range(0, len(windows), batch_size), desc=f"evaluate {rule}", unit="batch",
                          disable=not progress, leave=False):
            pos = np.arange(start, min(start + batch_size, len(windows)))
            src, _ = dset.batch(pos)
            tgt_frames = _frames(data, windows[pos], data.src_len, data.tgt_len)
            gt_aa = np.asarray(data.rotations[tgt_frames], dtype=np.float64)  # (B, T, J, 3)
            gt_pos = np.asarray(data.positions[tgt_frames], dtype=np.float64)  # (B, T, J_fk, 3)
            for name, model in models_to_score:
                s = src.reshape(src.shape[0], src.shape[1], model.num_joints, 3)
                pred = model.predict(s, autocast_bf16=bf16 and name == "model").cpu().double().numpy()
                for t in rule_tables:
                    err = scorer.errors(t, pred, gt_aa, gt_pos)
                    if err is not None:
                        errors[(name, t.name)].append(err)
        for t in rule_tables:
            metric = next(m for m in protocol.metrics if m.name == t.metric)
            entry = {"metric": t.metric, "unit": metric.unit, "window_rule": rule, "used_by": t.used_by,
                     "channels": t.channels if t.metric == "euler_l2" else None,
                     "fill": t.fill if t.metric == "euler_l2" else "protocol joints", "windows": int(len(windows)),
                     "observed_frames": observed}
            if not errors[("model", t.name)] or not len(windows):
                entry["skipped"] = ("a position (xyz) model predicts no angles" if t.metric == "euler_l2" and len(windows)
                                    else "no test window of this rule fits the files")
                tables[t.name] = entry
                continue
            entry.update(_aggregate(np.concatenate(errors[("model", t.name)]), actions, protocol.pooled, frames, labels))
            if baseline:
                zero = _aggregate(np.concatenate(errors[("zero_velocity", t.name)]), actions, protocol.pooled,
                                  frames, labels)
                entry["zero_velocity"] = {"mean": zero["mean"], "per_action": zero["per_action"]}
            entry["published"] = [_published_beside(pub, entry) for pub in protocol.published if pub.table == t.name]
            tables[t.name] = entry
    tables = {t.name: tables[t.name] for t in protocol.tables}  # in the protocol's order
    meta = data.protocol
    return {
        "protocol": protocol.name, "model": predictor.name, "representation": predictor.representation,
        "mirror_averaged": predictor.mirror is not None,
        "src_len": data.src_len, "tgt_len": data.tgt_len, "observed_frames": observed, "fps": data.fps,
        "horizon_frames": [k + 1 for k in frames], "label_ms": labels,
        "real_ms": None if real is None else [round(r, 1) for r in real],
        "time_labels": (f"columns are the tables' labels, {protocol.label_ms_per_frame:g} ms per predicted frame"
                        + ("" if real is None or protocol.real_ms_per_frame == protocol.label_ms_per_frame else
                           f"; in these files a frame is {protocol.real_ms_per_frame:.1f} ms, so the "
                           f"{labels[-1]} ms column is {real[-1]:.0f} ms of motion")),
        "aggregation": "windows pooled" if protocol.pooled else "mean over actions of the per-action means",
        "decimation": protocol.decimation,
        "joints_3d": {"predicted": list(scorer.fill.used), "from_ground_truth": list(scorer.fill.gt_copied),
                      "duplicates": dict(zip(map(str, scorer.fill.duplicate_targets), scorer.fill.duplicate_sources)),
                      "scored": list(scorer.fill.scored)},
        "angle_channels": scorer.angle_channels,
        "missing": meta.get("missing", {}), "validation": meta.get("validation"),
        "tables": tables,
    }
