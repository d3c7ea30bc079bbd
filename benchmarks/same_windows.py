"""Score runs' checkpoints on the cmu-li windows of a given number of observed frames, so that
models reading different input lengths compare on the same windows (docs/benchmarks.md,
"Mirroring with all 50 observed frames, and at batch 32"):

    python benchmarks/same_windows.py runs/standard/gcn-xyz-skip-stages-mirror-seed1 --observed 50 \
        --data runs/standard/prepared-cmu-li --mirror-average --json /tmp/same.json

Prints, per checkpoint (best, last; plain and, with --mirror-average, mirror-averaged), the 3d-all
means over the six scored actions and the five with training files, and the cells at or below PGBIG.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import standard  # noqa: E402  (benchmarks/standard.py: the comparison with PGBIG)

from motionpred._io import atomic_write_text  # noqa: E402
from motionpred.dataset import PreparedData  # noqa: E402
from motionpred.errors import MotionpredError  # noqa: E402
from motionpred.evaluate import evaluate_protocol  # noqa: E402
from motionpred.predict import Predictor  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (best.pt, last.pt)")
    parser.add_argument("--data", type=Path, required=True, help="a folder prepared with --protocol cmu-li")
    parser.add_argument("--observed", type=int, required=True, help="score on the windows of this many observed frames")
    parser.add_argument("--mirror-average", action="store_true", help="also score mirror-averaged predictions")
    parser.add_argument("--json", type=Path, help="write the means as JSON")
    args = parser.parse_args()
    try:
        data = PreparedData(args.data)
        out = {}
        for run in args.runs:
            for checkpoint in ("best", "last"):
                for averaged in (False, True) if args.mirror_average else (False,):
                    predictor = Predictor.from_checkpoint(run / f"{checkpoint}.pt", mirror_average=averaged)
                    report = evaluate_protocol(predictor, data, observed_frames=args.observed)
                    comparison = standard.compare(report)
                    labels = comparison["labels_ms"]
                    row = {"windows": report["tables"][standard.MAIN_TABLE]["windows"],
                           **{title: [comparison["means"][title][lab]["ours"] for lab in labels]
                              for title in comparison["means"]},
                           "cells_met": sum(cells[lab]["met"] for cells in comparison["per_action"].values()
                                            for lab in labels)}
                    key = f"{run.name} {standard.row_name('', 'tail', checkpoint, averaged).strip()}".strip()
                    out[key] = row
                    print(f"{key}: {row['windows']} windows; " + "; ".join(
                        f"{title}: {' / '.join(f'{v:.2f}' for v in row[title])}" for title in comparison["means"])
                        + f"; {row['cells_met']} cells at or below PGBIG", flush=True)
    except (MotionpredError, OSError) as exc:
        print(f"same_windows: {exc}", file=sys.stderr)
        return 2
    if args.json:
        atomic_write_text(args.json, json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
