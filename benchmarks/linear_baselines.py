"""Linear predictors on the cmu-li 3D table: how far a model must go beyond extrapolation.

    python benchmarks/linear_baselines.py --data PREPARED [--json docs/linear_baselines.json]

PREPARED is a folder made by ``motionpred prepare $MOTIONPRED_DATA/cmu-expmap --protocol cmu-li``.
Every row is scored by `motionpred.evaluate.evaluate_protocol`, the code that scores the trained
models in docs/standard.md, on PGBIG's all-windows 3D table (`3d-all`, mm, mean over actions):

- zero-velocity: the last observed frame, repeated;
- constant velocity: x_N + k (x_N - x_{N-1}) for the k-th predicted frame;
- damped velocity: the step shrinks by `DAMPING` a frame, x_N + (d + ... + d^k)(x_N - x_{N-1});
- least squares on the last n observed frames: one (n -> T) matrix shared by every coordinate of
  every joint, mapping the observed frames' offsets from the last one to the predicted frames'
  offsets, fitted in closed form (numpy lstsq, float64) on every training window's joint
  positions. No test window is looked at.

These have no hidden state and nothing to tune: they say how much of a horizon's error is what a
linear extrapolation of each coordinate already removes, which puts the first horizons of the
published rows (PGBIG: 9.68 mm at 80 ms) in perspective.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

import numpy as np
import torch
from torch import nn

from motionpred._io import atomic_write_text
from motionpred.dataset import PreparedData, WindowDataset
from motionpred.evaluate import evaluate_protocol, zero_velocity_predictor

TABLE = "3d-all"
DAMPING = 0.9
LEAST_SQUARES_FRAMES = (2, 10, 20, 50)


class Extrapolation(nn.Module):
    """x_N + c_k (x_N - x_{N-1}) for predicted frame k = 1..T, with c_k = sum of damping^1..k."""

    def __init__(self, tgt_len: int, damping: float):
        super().__init__()
        steps = torch.cumsum(damping ** torch.arange(1, tgt_len + 1, dtype=torch.float64), 0)
        self.register_buffer("steps", steps.float().view(1, -1, 1))

    def forward(self, src: torch.Tensor) -> torch.Tensor:
        return src[:, -1:] + self.steps * (src[:, -1:] - src[:, -2:-1])


class LeastSquares(nn.Module):
    """x_N + W^T (x[-n:] - x_N): W (n, T) shared by every feature."""

    def __init__(self, weights: np.ndarray):
        super().__init__()
        self.frames = weights.shape[0]
        self.register_buffer("weights", torch.as_tensor(weights, dtype=torch.float32))

    def forward(self, src: torch.Tensor) -> torch.Tensor:
        x = src[:, -self.frames:]
        last = x[:, -1:]
        return last + torch.einsum("bnd,nt->btd", x - last, self.weights)


def fit_least_squares(src: np.ndarray, tgt: np.ndarray, frames: int) -> np.ndarray:
    """src (B, S, D), tgt (B, T, D) -> W (frames, T) minimising |(x - x_N) W - (y - x_N)|^2 over
    every window and feature."""
    x = src[:, -frames:]
    last = x[:, -1:]
    inputs = (x - last).transpose(0, 2, 1).reshape(-1, frames)
    targets = (tgt - last).transpose(0, 2, 1).reshape(-1, tgt.shape[1])
    weights, *_ = np.linalg.lstsq(inputs, targets, rcond=None)
    return weights


def score(data: PreparedData, model: nn.Module, name: str) -> dict:
    predictor = zero_velocity_predictor(data, "xyz")
    predictor.model = model
    predictor.name = name
    report = evaluate_protocol(predictor, data, baseline=False)
    return report["tables"][TABLE]["mean"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="benchmarks/linear_baselines.py", description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="a folder made by prepare --protocol cmu-li")
    parser.add_argument("--json", type=Path, help="write the rows here (numbers only)")
    args = parser.parse_args(argv)
    data = PreparedData(args.data)
    if not data.protocol or data.protocol.get("name") != "cmu-li":
        print(f"linear_baselines: {args.data}: not a cmu-li folder (prepare it with --protocol cmu-li)",
              file=sys.stderr)
        return 2
    train = WindowDataset(data, "train", source="positions")
    src, tgt = train.batch(np.arange(len(train)))
    src, tgt = src.double().numpy(), tgt.double().numpy()
    rows = {"zero-velocity": score(data, Extrapolation(data.tgt_len, 0.0), "zero-velocity"),
            "constant velocity": score(data, Extrapolation(data.tgt_len, 1.0), "constant velocity"),
            f"damped velocity ({DAMPING})": score(data, Extrapolation(data.tgt_len, DAMPING), "damped velocity")}
    for frames in LEAST_SQUARES_FRAMES:
        if frames <= data.src_len:
            rows[f"least squares, last {frames} frames"] = score(
                data, LeastSquares(fit_least_squares(src, tgt, frames)), f"least squares {frames}")
    labels = list(next(iter(rows.values())))
    print(f"| {TABLE}, mean over actions (mm) | " + " | ".join(f"{lab} ms" for lab in labels) + " |")
    print("|---|" + "---|" * len(labels))
    for name, values in rows.items():
        print(f"| {name} | " + " | ".join(f"{values[lab]:.2f}" for lab in labels) + " |")
    if args.json:
        atomic_write_text(args.json, json.dumps({
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "data": str(args.data), "table": TABLE, "train_windows": len(train), "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
