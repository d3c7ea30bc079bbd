"""Time motionpred's BVH reader against fairmotion's on a real CMU file, in one process.

    .venv/bin/python benchmarks/bench_bvh.py [--path FILE.bvh] [--repeats 5]
                                             [--fairmotion-repeats 1] [--json OUT.json]

The file defaults to $MOTIONPRED_DATA/cmu-bvh/01_01.bvh (2752 frames, 31 joints). motionpred's
reader runs once to warm up (imports, page cache) and then `--repeats` times; fairmotion's runs
`--fairmotion-repeats` times (it takes seconds). The best time of each is reported, with the
speed-up and the largest difference between the two readers' local rotation matrices (a check that
the race was between readers returning the same numbers). Prints a Markdown table; `--json` also
writes the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
import scipy
import torch
from scipy.spatial.transform import Rotation

from motionpred._io import atomic_write_text
from motionpred.formats import bvh

DEFAULT_TRIAL = Path("cmu-bvh") / "01_01.bvh"


def time_runs(fn: Callable[[], object], repeats: int) -> tuple[list[float], object]:
    """Wall-clock seconds of `repeats` calls, and the last call's result."""
    seconds = []
    result = None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        seconds.append(time.perf_counter() - start)
    return seconds, result


def default_path() -> Path | None:
    root = os.environ.get("MOTIONPRED_DATA")
    return Path(root) / DEFAULT_TRIAL if root else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--path", type=Path, default=None,
                        help="BVH file (default: $MOTIONPRED_DATA/cmu-bvh/01_01.bvh)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs of motionpred's reader")
    parser.add_argument("--fairmotion-repeats", type=int, default=1, help="timed runs of fairmotion's")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args(argv)

    path = args.path or default_path()
    if path is None or not path.is_file():
        print(f"no BVH file to time: {'set MOTIONPRED_DATA or pass --path' if path is None else path}",
              file=sys.stderr)
        return 2
    if args.repeats < 1 or args.fairmotion_repeats < 0:
        print("--repeats must be >= 1 and --fairmotion-repeats >= 0", file=sys.stderr)
        return 2

    bvh.read(path)  # warm-up: first-call imports and the OS page cache, which fairmotion also gets
    ours_runs, motion = time_runs(lambda: bvh.read(path), args.repeats)
    ours = min(ours_runs)

    fair = None
    fair_runs: list[float] = []
    max_diff = None
    fairmotion_note = ""
    if args.fairmotion_repeats:
        try:
            from fairmotion.data import bvh as fairmotion_bvh
        except ImportError as err:
            fairmotion_note = f"fairmotion not importable ({err}); timed motionpred only"
        else:
            fair_runs, reference = time_runs(lambda: fairmotion_bvh.load(str(path)), args.fairmotion_repeats)
            fair = min(fair_runs)
            ours_rotmats = Rotation.from_rotvec(motion.rotations.reshape(-1, 3)).as_matrix()
            max_diff = float(np.abs(ours_rotmats.reshape(reference.rotations().shape)
                                    - reference.rotations()).max())

    frames, joints = motion.num_frames, motion.num_joints
    rows = [("motionpred.formats.bvh.read", len(ours_runs), ours)]
    if fair is not None:
        rows.append(("fairmotion.data.bvh.load (0.0.4)", len(fair_runs), fair))
    print(f"Reading {path.name} ({frames} frames, {joints} joints), best of the runs:\n")
    print("| reader | runs | seconds | frames / s |")
    print("|---|---:|---:|---:|")
    for name, runs, seconds in rows:
        print(f"| {name} | {runs} | {seconds:.4f} | {frames / seconds:,.0f} |")
    speedup = None if fair is None else fair / ours
    if speedup is not None:
        print(f"\nSpeed-up: {speedup:.0f}x; largest rotation-matrix difference: {max_diff:.1e}")
    if fairmotion_note:
        print(f"\n{fairmotion_note}")

    if args.json is not None:
        report = {
            "file": str(path), "frames": frames, "joints": joints,
            "motionpred_seconds": ours, "motionpred_runs": ours_runs,
            "fairmotion_seconds": fair, "fairmotion_runs": fair_runs,
            "speedup": speedup, "max_rotmat_difference": max_diff,
            "note": fairmotion_note or None,
            "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "torch": torch.__version__, "cpu_threads": torch.get_num_threads(),
            "machine": platform.machine(), "processor": platform.processor() or None,
        }
        atomic_write_text(args.json, json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
