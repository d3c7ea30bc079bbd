"""What the paper's kinematic terms have to act on: how often a trained model's predicted
velocities and accelerations leave the training split's percentile bounds (the outlier loss's)
or its mean +- k std band (the deviation loss's), against how often the ground truth does, and
the terms' values beside the base loss (docs/benchmarks.md, "The paper's outlier loss on the
benchmark recipe"):

    python benchmarks/kinematic_bounds.py runs/standard/RUN --data runs/standard/prepared-cmu-li \
        --split validation --json /tmp/bounds.json

Per checkpoint (best.pt, last.pt), on up to --windows windows of the split (drawn with a fixed
seed): for velocity and acceleration (with the jump from the last observed frames, as the terms'
default), the share of moving joint axes outside [lo, hi] percentiles and outside mean +- k std
at predicted frames 1, 6, 12, 18 and the last, and over all frames; then the base loss and each
term at weight 1 (a term's weight multiplies these) for the prediction and for the ground truth.
A model whose predictions leave the bounds less often than the truth gives the terms little to do.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from motionpred import representations
from motionpred._io import atomic_write_text
from motionpred.dataset import PreparedData, WindowDataset
from motionpred.errors import MotionpredError
from motionpred.losses import MotionLoss, kinematic_quantity, parse_loss
from motionpred.predict import Predictor
from motionpred.train import model_joints, window_source

QUANTITIES = ("velocity", "acceleration")
FRAMES = (1, 6, 12, 18)  # predicted frames reported (1-based), and the last


def measure(predictor: Predictor, data: PreparedData, split: str, windows: int, lo: float, hi: float,
            k: float, seed: int = 0) -> dict:
    """The shares outside the bounds (prediction and truth, by frame) and the terms at weight 1."""
    rep = predictor.representation
    num_joints = model_joints(data, rep)
    positions = rep == representations.POSITIONS
    ds = WindowDataset(data, split, source=window_source(rep))
    if len(ds) == 0:
        raise MotionpredError(f"{data.root}: no {split} windows")
    chosen = np.sort(np.random.default_rng(seed).choice(len(ds), min(windows, len(ds)), replace=False))
    src, tgt = ds.batch(chosen)  # (B, S, J*3), (B, T, J*3): radians, or mm for positions
    src_j = src.reshape(*src.shape[:2], num_joints, 3)  # (B, S, J, 3)
    tgt_j = tgt.reshape(*tgt.shape[:2], num_joints, 3)  # (B, T, J, 3)
    pred = predictor.predict_features(src_j)  # (B, T, D) de-normalised
    src_f, tgt_f = representations.encode(src_j, rep), representations.encode(tgt_j, rep)
    stats = data.position_kinematics() if positions else data.meta["kinematics"]
    base = "mpjpe" if positions else "mse"
    cfg = parse_loss(f"{base}+outlier:vel=1,acc=1,lo={lo:g},hi={hi:g}+deviation:vel=1,acc=1,k={k:g}")
    loss = MotionLoss(cfg, stats, rep, num_joints, constant=None if positions else data.constant_channels)
    with torch.no_grad():
        _, on_pred = loss(pred, tgt_f, src_f)
        _, on_truth = loss(tgt_f, tgt_f, src_f)
    out = {"windows": int(len(chosen)), "split": split, "bounds": {"lo": lo, "hi": hi, "k": k},
           "terms_at_weight_1": {name: {"prediction": float(on_pred[name]), "truth": float(on_truth[name])}
                                 for name in on_pred}}
    pred_j = representations.decode(pred, rep, num_joints)  # (B, T, J, 3)
    frames = [f - 1 for f in FRAMES if f < tgt.shape[1]] + [tgt.shape[1] - 1]
    for quantity in QUANTITIES:
        lo_b = getattr(loss, f"outlier_{loss.cfg.outlier.kin}_{quantity}_lo")  # (J, 3)
        hi_b = getattr(loss, f"outlier_{loss.cfg.outlier.kin}_{quantity}_hi")
        mean = getattr(loss, f"deviation_{loss.cfg.deviation.kin}_{quantity}_mean")
        std = getattr(loss, f"deviation_{loss.cfg.deviation.kin}_{quantity}_std")
        row = {}
        for who, seq in (("prediction", pred_j), ("truth", tgt_j)):
            values, mask = kinematic_quantity(seq, src_j[:, -2:], loss.cfg.outlier, quantity)  # (B, T', J, 3)
            counted = mask * loss.moving  # moving joint axes, values inside the 4 rad rule
            values = values[:, -tgt.shape[1]:]  # one value per predicted frame (the jump's at frame 1)
            counted = counted[:, -tgt.shape[1]:]
            outside = ((values < lo_b) | (values > hi_b)).float() * counted
            beyond = ((values - mean).abs() > k * std).float() * counted
            per_frame = counted.sum(dim=(0, 2, 3)).clamp_min(1)  # (T,)
            for name, flags in (("outside_percentiles", outside), ("beyond_k_std", beyond)):
                share = flags.sum(dim=(0, 2, 3)) / per_frame  # (T,)
                row[f"{who}_{name}"] = {"by_frame": {str(f + 1): float(share[f]) for f in frames},
                                        "all_frames": float(flags.sum() / counted.sum().clamp_min(1))}
        out[quantity] = row
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (best.pt, last.pt)")
    parser.add_argument("--data", type=Path, required=True, help="the prepared folder the runs trained on")
    parser.add_argument("--split", default="validation", help="windows of this split (default: validation)")
    parser.add_argument("--windows", type=int, default=2048, help="at most this many windows (default 2048)")
    parser.add_argument("--lo", type=float, default=1.0, help="lower percentile bound (the outlier loss's: 1)")
    parser.add_argument("--hi", type=float, default=99.0, help="upper percentile bound (the outlier loss's: 99)")
    parser.add_argument("--k", type=float, default=1.5, help="deviation band in std units (the paper's text: 1.5)")
    parser.add_argument("--json", type=Path, help="write the measurements as JSON")
    args = parser.parse_args()
    if args.windows < 1 or not 0 <= args.lo < args.hi <= 100 or args.k < 0:
        print("kinematic_bounds: --windows must be >= 1, 0 <= --lo < --hi <= 100 and --k >= 0", file=sys.stderr)
        return 2
    try:
        data = PreparedData(args.data)
        result = {}
        for run in args.runs:
            for checkpoint in ("best", "last"):
                path = run / f"{checkpoint}.pt"
                if not path.exists():
                    continue
                row = measure(Predictor.from_checkpoint(path), data, args.split, args.windows,
                              args.lo, args.hi, args.k)
                result[f"{run.name} {checkpoint}"] = row
                print(f"{run.name} {checkpoint}.pt, {row['windows']} {args.split} windows")
                for quantity in QUANTITIES:
                    for name, label in (("outside_percentiles", f"outside [{args.lo:g}, {args.hi:g}] pct"),
                                        ("beyond_k_std", f"beyond {args.k:g} std")):
                        cells = []
                        for who in ("prediction", "truth"):
                            share = row[quantity][f"{who}_{name}"]
                            frames = " / ".join(f"{100 * v:.1f}" for v in share["by_frame"].values())
                            cells.append(f"{who} {frames} (all {100 * share['all_frames']:.1f}) %")
                        print(f"  {quantity}, {label}, frames {' / '.join(row[quantity]['prediction_' + name]['by_frame'])}: "
                              + "; ".join(cells))
                print("  at weight 1, prediction / truth: " + "; ".join(
                    f"{name} {v['prediction']:.4g} / {v['truth']:.4g}" for name, v in row["terms_at_weight_1"].items()))
    except (MotionpredError, OSError) as exc:
        print(f"kinematic_bounds: {exc}", file=sys.stderr)
        return 2
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
