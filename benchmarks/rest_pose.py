"""What the rest-pose first frame of the CMU exp-map files does to the kinematic statistics and losses.

    python benchmarks/rest_pose.py [--data $MOTIONPRED_DATA/cmu-expmap] [--json docs/rest_pose.json]

Every file of the CMU exp-map release starts with a near-rest pose: all but 7 of its 117 values
are zero, and the next frame is the recording's first real pose, one jump of up to 2.6 rad
away (under the 4 rad filter, so it is kept). The script reads the training files as cmu60 does
(`motionpred prepare`'s defaults: every 2nd frame, 60 fps), computes the training split's
velocity and acceleration statistics (dataset.kinematic_statistics) with and without each file's
first frame, and compares, over the moving channels (representations.constant_dims):

- the std per joint axis: ratio with / without;
- the 1st and 99th percentiles (the outlier loss's and the plausibility metric's bounds);
- channels that move only because of that frame (constant without it);
- the outlier and deviation terms (weight 1, jump=0, as the paper) on the ground truth of every
  120 + 24 window starting at frame 1 of each training file, scored with either statistics.

Prints Markdown tables; ``--json`` writes the numbers (no recordings).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import torch

from motionpred._io import atomic_write_text
from motionpred.dataset import kinematic_statistics
from motionpred.formats import expmap
from motionpred.kinematics import PAPER_MAX_DELTA
from motionpred.losses import MotionLoss, parse_loss
from motionpred.representations import constant_dims

FPS = 60.0  # cmu60's frame rate (PrepareConfig's default)
SRC_LEN, TGT_LEN = 120, 24  # cmu60's window
WINDOW_STRIDE = 30  # windows every this many frames, as cmu60's evaluation windows


def statistics(clips: list[np.ndarray]) -> tuple[dict, np.ndarray]:
    """Kinematic statistics of clips (T, J, 3) and the (J, 3) mask of their moving channels."""
    std = np.concatenate([c.reshape(len(c), -1) for c in clips]).std(0)
    return kinematic_statistics(clips, PAPER_MAX_DELTA), ~constant_dims(std).reshape(-1, 3)


def compare(full: dict, dropped: dict, moving: np.ndarray) -> dict:
    out = {}
    for kind in ("aa", "rot"):
        for quantity in ("velocity", "acceleration"):
            a, b = full[kind][quantity], dropped[kind][quantity]
            std_a, std_b = np.asarray(a["std"])[moving], np.asarray(b["std"])[moving]
            pct_a, pct_b = np.asarray(a["percentiles"]), np.asarray(b["percentiles"])
            row = {"channels": int(moving.sum()), "only_frame0_moves": int((std_b == 0).sum())}
            ok = std_b > 0
            ratio = std_a[ok] / std_b[ok]
            row["std_ratio"] = {"median": float(np.median(ratio)), "p90": float(np.percentile(ratio, 90)),
                                "max": float(ratio.max())}
            for p in (1, 99):
                lo_a, lo_b = pct_a[p][moving], pct_b[p][moving]
                defined = np.abs(lo_b) > 0
                r = lo_a[defined] / lo_b[defined]
                row[f"p{p}_ratio"] = {"median": float(np.median(r)), "p90": float(np.percentile(r, 90)),
                                      "max": float(r.max()), "channels": int(defined.sum())}
            out[f"{kind}.{quantity}"] = row
    return out


def window_losses(clips: list[np.ndarray], stats: dict, moving: np.ndarray) -> dict:
    """Mean kinematic terms of the ground truth of windows from frame 1 on, under `stats`."""
    windows = [c[s:s + SRC_LEN + TGT_LEN] for c in clips
               for s in range(1, len(c) - SRC_LEN - TGT_LEN + 1, WINDOW_STRIDE)]
    batch = torch.from_numpy(np.stack(windows)).reshape(len(windows), SRC_LEN + TGT_LEN, -1)  # (N, S + T, J*3)
    src, tgt = batch[:, :SRC_LEN], batch[:, SRC_LEN:]
    joints = moving.shape[0]
    out = {"windows": len(windows)}
    for kind in ("aa", "rot"):
        spec = f"mse+outlier:vel=1,acc=1,jump=0,kin={kind}+deviation:vel=1,acc=1,jump=0,kin={kind}"
        loss = MotionLoss(parse_loss(spec), stats, "aa", joints, constant=~moving).double()
        with torch.no_grad():
            _, parts = loss(tgt, tgt, src)
        out[kind] = {k: float(v) for k, v in parts.items() if k != "mse"}
    return out


def markdown(result: dict) -> str:
    lines = [f"Training files: {result['files']} ({result['frames']} frames at {FPS:g} fps); the first frame's "
             f"jump into frame 1: median {result['first_jump']['median']:.2f}, max {result['first_jump']['max']:.2f} "
             "rad (largest axis-angle change).", "",
             "| statistic | moving channels | constant without frame 0 | std ratio (median / p90 / max) "
             "| p1 ratio (median / p90) | p99 ratio (median / p90) |", "|---|---|---|---|---|---|"]
    for key, row in result["statistics"].items():
        s, p1, p99 = row["std_ratio"], row["p1_ratio"], row["p99_ratio"]
        lines.append(f"| {key} | {row['channels']} | {row['only_frame0_moves']} | {s['median']:.3f} / {s['p90']:.3f} "
                     f"/ {s['max']:.1f} | {p1['median']:.3f} / {p1['p90']:.3f} | {p99['median']:.3f} / "
                     f"{p99['p90']:.3f} |")
    lines += ["", f"Ground truth of {result['losses']['with']['windows']} windows (from frame 1), "
              "kinematic terms at weight 1 (jump=0), with the statistics with / without frame 0:", "",
              "| kinematics | term | with frame 0 | without |", "|---|---|---|---|"]
    for kind in ("aa", "rot"):
        for term, value in result["losses"]["with"][kind].items():
            lines.append(f"| {kind} | {term} | {value:.4f} | {result['losses']['without'][kind][term]:.4f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    root = os.environ.get("MOTIONPRED_DATA")
    parser.add_argument("--data", type=Path, default=Path(root) / "cmu-expmap" if root else None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    if args.data is None or not (args.data / "train").is_dir():
        print(f"rest_pose: no cmu-expmap folder with train/ ({args.data}); set MOTIONPRED_DATA or pass --data",
              file=sys.stderr)
        return 2
    files = sorted((args.data / "train").glob("*/*.txt"))
    clips = [expmap.read(f).resample(FPS).rotations.astype(np.float64) for f in files]  # (T, J, 3) each
    full, moving = statistics(clips)
    dropped, moving_dropped = statistics([c[1:] for c in clips])
    jumps = [float(np.abs(c[1] - c[0]).max()) for c in clips]
    result = {"files": len(files), "frames": int(sum(len(c) for c in clips)),
              "first_jump": {"median": float(np.median(jumps)), "max": max(jumps)},
              "statistics": compare(full, dropped, moving),
              "losses": {"with": window_losses(clips, full, moving),
                         "without": window_losses(clips, dropped, moving_dropped)}}
    print(markdown(result))
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
