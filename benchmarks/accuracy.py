"""Do the paper's claims hold on the CMU benchmark? A grid of model x loss x seed, with intervals.

    python benchmarks/accuracy.py --data PREPARED --out DIR [--grid FILE.json] [--device auto|cpu|cuda]
                                  [--scale X] [--only SUBSTRING] [--publish docs/results.md] [--quick] [--list]

Trains every cell of the grid (default `benchmarks/grids/cpu90.json`: sized for a 2-core CPU in
about 90 minutes) for its epoch budget, evaluates its best-validation checkpoint on the test split,
and writes DIR/results.json (the numbers: every cell's record, with the git commit that trained
it) and DIR/report.md, rendered from that JSON alone (`claims.render`): MAE at each horizon as
mean +- std over seeds, per action, kinematic plausibility, paired comparisons of each kinematic
loss against MSE with 95 % t intervals, and a verdict on each of the paper's four claims.
`--publish docs/results.md` also writes the report there and docs/results.json beside it.
Re-running reuses finished cells and resumes interrupted ones (`motionpred.runner`); a cell
folder run with another configuration is an error naming the keys. After the grid it trains one
cell again to show that a seed reproduces its numbers, and checks the zero-velocity row against
`motionpred evaluate --model zero_velocity`.

    python benchmarks/accuracy.py ... --storage sqlite:///runs/grid.db [--heartbeat S]

is one worker of several sharing the grid (start the same command once per worker, on one machine
or, with a PostgreSQL URL and the folder on a shared filesystem, on several): each cell is trained
once, a killed worker's cell is resumed by another, and every worker that ends writes the same
cells' records (`claim_grid.run_grid`; the queue is Optuna's, as for `motionpred sweep --storage`).

    python benchmarks/accuracy.py --render RESULTS.json [--out REPORT.md]

renders a report again from a results JSON (to standard output without --out).

The issue-12 grid (both settings, paper-faithful and motionpred's, on cmu60 and cmu-li, in
bfloat16 autocast; one core each, so both together fit 120 minutes on a 2-core CPU: measured
times in docs/benchmarks.md and each report's header). From the repository root, with
MOTIONPRED_DATA the data:

    motionpred prepare $MOTIONPRED_DATA/cmu-expmap --out prepared/cmu60
    motionpred prepare $MOTIONPRED_DATA/cmu-expmap --protocol cmu-li --out prepared/cmu-li
    python benchmarks/accuracy.py --grid benchmarks/grids/cpu120-cmu60.json --data prepared/cmu60 \
        --out runs/acc-cmu60 --publish docs/results.md -q &
    python benchmarks/accuracy.py --grid benchmarks/grids/cpu120-cmu-li.json --data prepared/cmu-li \
        --out runs/acc-cmu-li --publish docs/results-cmu-li.md -q &
    wait

Each writes its results JSON beside its report (docs/results.json, docs/results-cmu-li.json);
tests/test_claims.py then checks that each report renders from its JSON byte for byte.

On a GPU: the same command with `--device cuda --scale 10` (ten times the epochs).
`--quick` runs a tiny grid (`benchmarks/grids/quick.json`) to check the harness in seconds.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
from pathlib import Path

import claims
from claim_grid import load_grid, run_grid
from motionpred import runner
from motionpred._io import atomic_write_text, check_output_file
from motionpred.errors import MotionpredError
from motionpred.runner import read_json

GRIDS = Path(__file__).resolve().parent / "grids"
DEFAULT_GRID = GRIDS / "cpu90.json"
QUICK_GRID = GRIDS / "quick.json"
EXIT_USER_ERROR = 2
RESULTS_FILE = "results.json"
REPORT_FILE = "report.md"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="benchmarks/accuracy.py", description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="a folder made by `motionpred prepare`")
    parser.add_argument("--out", help="where the runs, results.json and report.md go (with --render: the "
                        "report's path)")
    parser.add_argument("--grid", help=f"grid file (default: {DEFAULT_GRID.relative_to(GRIDS.parent.parent)})")
    parser.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    parser.add_argument("--scale", type=float, default=1.0, help="multiply every run's epochs by this")
    parser.add_argument("--only", metavar="SUBSTRING", help="run only the cells whose name contains this "
                        "(zero_velocity always runs)")
    parser.add_argument("--publish", metavar="PATH", help="also write the report here, e.g. docs/results.md, "
                        "and the results JSON beside it (docs/results.json)")
    parser.add_argument("--storage", metavar="URL", help="share the grid with other workers through this Optuna "
                        "storage: sqlite:///F.db on one machine, postgresql://... for several (the same "
                        "command started once per worker)")
    parser.add_argument("--heartbeat", type=int, default=None, metavar="S",
                        help="with --storage: seconds between a worker's heartbeats (default "
                        f"{runner.HEARTBEAT_S}); a worker silent for {runner.GRACE_HEARTBEATS} of them is "
                        "taken as dead and its cell is resumed by another")
    parser.add_argument("--render", metavar="RESULTS", help="only render the report of a results JSON")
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
        if args.render:
            return render_file(Path(args.render), args.out)
        grid = load_grid(grid_file, args.scale)
        if args.list:
            for cell in grid.cells:
                print(f"{cell.name}  ({cell.epochs} epochs, batch {cell.batch_size})")
            print(f"{len(grid.cells)} cells", file=sys.stderr)
            return 0
        if not args.data or not args.out:
            raise MotionpredError("--data and --out are required (or --render RESULTS, or --list)")
        if args.heartbeat is not None and (args.storage is None or args.heartbeat < 1):
            raise MotionpredError("--heartbeat: needs --storage" if args.storage is None else
                                  f"--heartbeat: must be at least 1 second, got {args.heartbeat}")
        publish = Path(args.publish) if args.publish else None
        if publish is not None:  # before the hours of training, not after
            check_published(publish)
        from tqdm.contrib.logging import logging_redirect_tqdm

        with logging_redirect_tqdm():
            results = run_grid(grid, args.data, args.out, device=args.device, only=args.only,
                               progress=not args.quiet, scale=args.scale,
                               command="python benchmarks/accuracy.py " + shlex.join(argv),
                               storage=args.storage, heartbeat_s=args.heartbeat or runner.HEARTBEAT_S,
                               finish=lambda results: write(results, Path(args.out), publish))
    except MotionpredError as err:
        print(f"accuracy: error: {err}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("interrupted: finished cells are kept; run the same command to continue", file=sys.stderr)
        return 130
    checks = results["checks"]
    print(f"{Path(args.out) / REPORT_FILE} written ({results['meta']['cells']} cells, "
          f"{results['meta']['trained_now']} trained or resumed now, {results['meta']['evaluated_now']} evaluated)")
    for claim in claims.aggregate_results(results)["claims"]:
        setting = "" if claim.get("setting") is None else f" ({claim['setting']})"
        print(f"claim {claim['number']}{setting}: {claim['verdict']}: {claim['title']}")
    failed = [name for name, c in checks.items() if not c["passed"]]
    if failed:
        print(f"check(s) FAILED: {', '.join(failed)}; see the report", file=sys.stderr)
        return 1
    return 0


def results_text(results: dict) -> str:
    return json.dumps(results, indent=1, sort_keys=True) + "\n"


def write(results: dict, out: Path, publish: Path | None) -> None:
    """OUT/results.json and OUT/report.md, and with `publish` the report there and the JSON beside
    it; the report is rendered from the JSON as written, so the file alone renders it again."""
    text = results_text(results)
    report = claims.render(json.loads(text))
    atomic_write_text(out / RESULTS_FILE, text)
    atomic_write_text(out / REPORT_FILE, report)
    if publish is not None:
        check_published(publish)
        atomic_write_text(publish.with_suffix(".json"), text)
        atomic_write_text(publish, report)


def check_published(path: Path) -> None:
    """A published report (and its results.json) replaces only a report this script wrote."""
    if path.suffix == ".json":
        raise MotionpredError(f"--publish {path}: the report's path needs a suffix other than .json "
                              "(the results JSON goes beside it)")
    for target, ours in ((path, _is_report), (path.with_suffix(".json"), _is_results)):
        check_output_file(target, overwrite=True, option="--publish")
        if target.is_file() and not ours(target):
            raise MotionpredError(f"--publish {path}: {target} exists and is not an accuracy report or its "
                                  "results; not replacing it: move it away or publish elsewhere")


def _is_report(path: Path) -> bool:
    try:
        return path.read_text(encoding="utf-8").startswith(claims.REPORT_TITLE)
    except (OSError, UnicodeDecodeError):
        return False


def _is_results(path: Path) -> bool:
    try:
        return read_json(path).get("format") == claims.RESULTS_FORMAT
    except (MotionpredError, AttributeError, UnicodeDecodeError):
        return False


def render_file(results_path: Path, out: str | None) -> int:
    """--render: the report of a results JSON, to `out` or standard output."""
    if not results_path.is_file():
        raise MotionpredError(f"--render {results_path}: no such file")
    try:
        report = claims.render(read_json(results_path))
    except ValueError as err:
        raise MotionpredError(f"--render {results_path}: {err}") from None
    if out is None:
        sys.stdout.write(report)
    else:
        check_output_file(out, overwrite=True, option="--out")
        if Path(out).is_file() and not _is_report(Path(out)):
            raise MotionpredError(f"--out {out}: exists and is not an accuracy report; not replacing it")
        atomic_write_text(out, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
