"""Time `prepare` on the real CMU benchmark (96 exp-map files, ~70 MB of text).

    python benchmarks/bench_prepare.py [--src $MOTIONPRED_DATA/cmu-expmap] [--repeat 3] [--json out.json]

Also times numpy's text parser alone over the same files, for scale. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from motionpred._io import atomic_write_text
from motionpred.dataset import prepare


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(os.environ.get("MOTIONPRED_DATA", "")) / "cmu-expmap"
    parser.add_argument("--src", type=Path, default=default)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    if not (args.src / "train").is_dir():
        print(f"no CMU benchmark at {args.src}: set MOTIONPRED_DATA or pass --src", file=sys.stderr)
        return 2
    files = sorted(args.src.rglob("*.txt"))
    megabytes = sum(f.stat().st_size for f in files) / 1e6

    start = time.perf_counter()
    for f in files:
        np.loadtxt(f, delimiter=",")
    parse_s = time.perf_counter() - start

    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            start = time.perf_counter()
            prepare([args.src], Path(tmp) / f"out{i}", progress=False)
            times.append(time.perf_counter() - start)
    result = {"files": len(files), "megabytes": round(megabytes, 1), "numpy_loadtxt_s": parse_s,
              "prepare_s_best": min(times), "prepare_s_all": times, "target_s": 5.0,
              "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
              "python": platform.python_version(), "numpy": np.__version__}
    print("| what | seconds |\n|---|---|")
    print(f"| numpy loadtxt of {len(files)} files ({megabytes:.1f} MB) | {parse_s:.2f} |")
    print(f"| motionpred prepare, best of {args.repeat} | {min(times):.2f} |")
    print(f"| target | {result['target_s']:.1f} |")
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
