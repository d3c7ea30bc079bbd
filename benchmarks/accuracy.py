"""Do the paper's claims hold on the CMU benchmark? A grid of model x loss x seed, with intervals.

    python benchmarks/accuracy.py --data PREPARED --out DIR [--grid FILE.json] [--device auto|cpu|cuda]
                                  [--scale X] [--only SUBSTRING] [--publish docs/results.md] [--quick] [--list]

Trains every cell of the grid (default `benchmarks/grids/cpu90.json`: sized for a 2-core CPU in
about 90 minutes) for its epoch budget, evaluates its best-validation checkpoint on the test split,
and writes DIR/results.json and DIR/report.md: MAE at each horizon as mean +- std over seeds,
per action, kinematic plausibility, paired comparisons of each kinematic loss against MSE with
95 % t intervals, and a verdict on each of the paper's four claims. Re-running skips finished
cells. After the grid it trains one cell again to show that a seed reproduces its numbers, and
checks the zero-velocity row against `motionpred evaluate --model zero_velocity`.

On a GPU: the same command with `--device cuda --scale 10` (ten times the epochs).
`--quick` runs a tiny grid (`benchmarks/grids/quick.json`) to check the harness in seconds.
"""

from __future__ import annotations

import argparse
import logging
import shlex
import sys
from pathlib import Path

from motionpred.errors import MotionpredError
from motionpred.experiments import load_grid, run_grid

GRIDS = Path(__file__).resolve().parent / "grids"
DEFAULT_GRID = GRIDS / "cpu90.json"
QUICK_GRID = GRIDS / "quick.json"
EXIT_USER_ERROR = 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="benchmarks/accuracy.py", description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="a folder made by `motionpred prepare`")
    parser.add_argument("--out", required=True, help="where the runs, results.json and report.md go")
    parser.add_argument("--grid", help=f"grid file (default: {DEFAULT_GRID.relative_to(GRIDS.parent.parent)})")
    parser.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    parser.add_argument("--scale", type=float, default=1.0, help="multiply every run's epochs by this")
    parser.add_argument("--only", metavar="SUBSTRING", help="run only the cells whose name contains this "
                        "(zero_velocity always runs)")
    parser.add_argument("--publish", metavar="PATH", help="also write the report here, e.g. docs/results.md")
    parser.add_argument("--quick", action="store_true", help="the tiny smoke-test grid (overrides --grid)")
    parser.add_argument("--list", action="store_true", help="list the cells and exit")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    argv = sys.argv[1:] if argv is None else argv
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    # per-epoch lines of every run would drown the progress bar
    logging.getLogger("motionpred.train").setLevel(logging.WARNING)
    grid_file = QUICK_GRID if args.quick else Path(args.grid) if args.grid else DEFAULT_GRID
    try:
        grid = load_grid(grid_file, args.scale)
        if args.list:
            for cell in grid.cells:
                print(f"{cell.name}  ({cell.epochs} epochs, batch {cell.batch_size})")
            print(f"{len(grid.cells)} cells", file=sys.stderr)
            return 0
        from tqdm.contrib.logging import logging_redirect_tqdm

        with logging_redirect_tqdm():
            results = run_grid(grid, args.data, args.out, device=args.device, only=args.only,
                               progress=not args.quiet, publish=args.publish, scale=args.scale,
                               command="python benchmarks/accuracy.py " + shlex.join(argv))
    except MotionpredError as err:
        print(f"accuracy: error: {err}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("interrupted: finished cells are kept; run the same command to continue", file=sys.stderr)
        return 130
    checks = results["checks"]
    print(f"{args.out}/report.md written ({results['meta']['cells']} cells, "
          f"{results['meta']['trained_now']} run now)")
    for claim in results["aggregate"]["claims"]:
        print(f"claim {claim['number']}: {claim['verdict']}: {claim['title']}")
    failed = [name for name, c in checks.items() if not c["passed"]]
    if failed:
        print(f"check(s) FAILED: {', '.join(failed)}; see the report", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
