"""Does each repair of the paper's st_attention model help? Same data, seed, loss and time budget.

    python benchmarks/repairs.py --data PREPARED_DIR [--minutes 5] [--out runs/repairs] [--json F]

Trains four variants of `st_attention` at the paper's size (hidden 256, 4 heads, 2 + 2 layers)
with the outlier loss, each for the same wall-clock budget on the same training windows:
the paper's model, + residual to the last observed frame, + spatial attention over joints, and
both; then evaluates each on the test split beside zero-velocity and prints a Markdown table.
Finished runs are reused (delete the folder to retrain).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import torch

from motionpred._io import atomic_write_text
from motionpred import losses
from motionpred.config import Config
from motionpred.dataset import PreparedData
from motionpred.evaluate import evaluate, zero_velocity_predictor
from motionpred.predict import Predictor
from motionpred.train import train

VARIANTS = {
    "paper": {},
    "residual": {"residual": True},
    "joints": {"spatial": "joints"},
    "residual+joints": {"residual": True, "spatial": "joints"},
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, type=Path)
    parser.add_argument("--minutes", type=float, default=5.0)
    parser.add_argument("--out", type=Path, default=Path("runs/repairs"))
    parser.add_argument("--loss", default="mse+outlier:vel=0.1,acc=0.1")
    parser.add_argument("--stride", type=int, default=2, help="training window stride")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    data = PreparedData(args.data)

    reports = []
    for name, params in VARIANTS.items():
        run = args.out / name
        if not (run / "best.pt").exists():
            cfg = Config()
            cfg.data.path = str(args.data)
            cfg.data.train_stride = args.stride
            cfg.model.name = "st_attention"
            cfg.model.params = dict(params)
            cfg.loss = losses.parse_loss(args.loss)
            cfg.train.epochs = 1000
            cfg.train.max_minutes = args.minutes
            cfg.train.seed = args.seed
            print(f"training {name} for {args.minutes} min", file=sys.stderr)
            train(cfg, run, progress=False)
        predictor = Predictor.from_checkpoint(run / "best.pt")
        predictor.name = name
        epochs = sum(1 for _ in open(run / "metrics.jsonl"))
        report = evaluate(predictor, data, "test", per_action=False)
        report["epochs"] = epochs
        reports.append(report)
    baseline = evaluate(zero_velocity_predictor(data), data, "test", per_action=False)
    baseline["epochs"] = 0
    reports.append(baseline)

    horizons = list(baseline["mae"])
    print(f"st_attention repairs, {args.minutes:g} min each, loss {args.loss}, seed {args.seed}, "
          f"test split ({baseline['windows']} windows), Euler MAE:\n")
    print("| variant | epochs | " + " | ".join(f"MAE@{h}" for h in horizons) + " | vs zero-velocity @"
          f"{horizons[-1]} |")
    print("|---|---|" + "---|" * len(horizons) + "---|")
    zv = baseline["mae"][horizons[-1]]
    for r in reports:
        change = (r["mae"][horizons[-1]] - zv) / zv * 100
        print(f"| {r['model']} | {r['epochs']} | " + " | ".join(f"{r['mae'][h]:.3f}" for h in horizons)
              + f" | {change:+.1f} % |")
    if args.json:
        atomic_write_text(args.json, json.dumps({"minutes": args.minutes, "loss": args.loss, "seed": args.seed,
                                                 "machine": platform.processor() or platform.machine(),
                                                 "torch": torch.__version__, "reports": reports}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
