"""Time `prepare` on the real CMU benchmark (96 exp-map files, ~70 MB of text), or measure its time
and peak memory on synthetic AMASS-like folders of a given number of hours.

    python benchmarks/bench_prepare.py [--src $MOTIONPRED_DATA/cmu-expmap] [--repeat 3] [--json out.json]
    python benchmarks/bench_prepare.py --synthetic-hours 1,5,10,40 [--workdir DIR] [--json out.json]

The first form also times numpy's text parser alone over the same files, for scale. The second
writes SMPL-H `.npz` clips (poses (T, 156), trans (T, 3), mocap_framerate of 60, 100 or 120 fps,
5 to 60 s each; the 100 fps ones are slerp-resampled, the others decimated) into a temporary
folder, once for the largest number of hours (smaller folders hard-link a prefix of the same
clips), runs `prepare` on each folder in a fresh process and reports its wall time and peak
resident memory (the process's own ru_maxrss, imports included). Both print a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from motionpred._io import atomic_write_text
from motionpred.dataset import prepare

SMPLH_POSE_COLUMNS = 156  # 52 joints x 3 axis-angle, as AMASS's SMPL-H files hold them
SYNTHETIC_RATES = (60.0, 100.0, 120.0)  # AMASS's mocap rates: 60 and 120 decimate to 60 fps, 100 slerps
CLIP_SECONDS = (5.0, 60.0)  # uniform clip lengths
CLIPS_PER_SUBJECT = 20  # folder layout CMU/<subject>/<subject>_<clip>_poses.npz
TARGET = {"hours": 40, "peak_rss_gb": 2.0, "minutes": 15.0}  # issue 13's target for 40 hours


def synthetic_clip(index: int, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Clip `index`: poses (T, 156) rad, trans (T, 3) m and its fps; smooth sines, different per clip."""
    rng = np.random.default_rng([seed, index])
    fps = float(rng.choice(SYNTHETIC_RATES))
    frames = int(rng.uniform(*CLIP_SECONDS) * fps)
    t = np.arange(frames)[:, None] / fps  # (T, 1) s
    freq = rng.uniform(0.3, 1.5, size=(1, SMPLH_POSE_COLUMNS))  # Hz
    phase = rng.uniform(0, 2 * np.pi, size=(1, SMPLH_POSE_COLUMNS))
    amplitude = rng.uniform(0.1, 0.6, size=(1, SMPLH_POSE_COLUMNS))  # rad
    poses = amplitude * np.sin(2 * np.pi * freq * t + phase)  # (T, 156)
    trans = np.concatenate([0.5 * t * rng.uniform(-1, 1, size=(1, 2)),  # walking in x, y
                            0.9 + 0.05 * np.sin(2 * np.pi * t)], axis=1)  # (T, 3) m, z up
    return poses, trans, fps


def write_pool(folder: Path, hours: float, seed: int) -> list[tuple[Path, float, int]]:
    """Clips until they last `hours`; returns (relative path, seconds, source frames) of each."""
    clips, seconds, index = [], 0.0, 0
    while seconds < hours * 3600:
        poses, trans, fps = synthetic_clip(index, seed)
        subject = index // CLIPS_PER_SUBJECT
        rel = Path("CMU") / f"{subject:04d}" / f"{subject:04d}_{index % CLIPS_PER_SUBJECT:02d}_poses.npz"
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        np.savez(folder / rel, poses=poses, trans=trans, mocap_framerate=np.float64(fps),
                 betas=np.zeros(16), gender=np.array("neutral"))
        clips.append((rel, len(poses) / fps, len(poses)))
        seconds += len(poses) / fps
        index += 1
    return clips


def link_prefix(pool: Path, clips: list[tuple[Path, float, int]], hours: float, folder: Path) -> list:
    """`folder` holding the first clips of the pool that last `hours` (hard links where possible)."""
    taken, seconds = [], 0.0
    for rel, duration, frames in clips:
        if seconds >= hours * 3600:
            break
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(pool / rel, folder / rel)
        except OSError:
            shutil.copyfile(pool / rel, folder / rel)
        taken.append((rel, duration, frames))
        seconds += duration
    return taken


def worker(src: Path, out: Path) -> int:
    """Run in a fresh process: prepare src -> out; print seconds and peak RSS as JSON."""
    import_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.perf_counter()
    prepare([src], out, progress=False)
    seconds = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    frames = int(np.load(out / "rotations.npy", mmap_mode="r").shape[0])
    print(json.dumps({"seconds": seconds, "peak_rss_kib": peak, "import_rss_kib": import_rss, "frames": frames}))
    return 0


def hours_list(text: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected hours like 1,5,10, got {text!r}") from None
    if not values or any(v <= 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive hours, got {text!r}")
    return values


def synthetic(hours: list[float], workdir: Path | None, seed: int, keep: bool) -> dict:
    work = Path(tempfile.mkdtemp(prefix="bench_prepare.", dir=workdir))
    rows = []
    try:
        start = time.perf_counter()
        pool_clips = write_pool(work / "pool", max(hours), seed)
        os.sync()  # the pool's writeback would otherwise slow the first prepares down
        print(f"wrote {len(pool_clips)} clips ({max(hours):g} h) in {time.perf_counter() - start:.0f} s",
              file=sys.stderr)
        for h in hours:
            src, out = work / f"src_{h:g}h", work / f"out_{h:g}h"
            taken = link_prefix(work / "pool", pool_clips, h, src)
            start = time.perf_counter()
            proc = subprocess.run([sys.executable, __file__, "--worker", str(src), str(out)], capture_output=True,
                                  text=True, check=False)
            process_s = time.perf_counter() - start
            if proc.returncode != 0:
                raise SystemExit(f"prepare of {h:g} h failed:\n{proc.stderr[-3000:]}")
            result = json.loads(proc.stdout.strip().splitlines()[-1])
            rows.append({"hours": h, "motion_hours": sum(t[1] for t in taken) / 3600, "files": len(taken),
                         "source_frames": sum(t[2] for t in taken),
                         "source_gb": sum((src / t[0]).stat().st_size for t in taken) / 1e9,
                         "frames": result["frames"], "seconds": result["seconds"], "process_seconds": process_s,
                         "peak_rss_mb": result["peak_rss_kib"] * 1024 / 1e6,
                         "import_rss_mb": result["import_rss_kib"] * 1024 / 1e6})
            print(f"{h:g} h: {rows[-1]['seconds']:.0f} s, {rows[-1]['peak_rss_mb']:.0f} MB", file=sys.stderr)
            shutil.rmtree(out, ignore_errors=True)
            shutil.rmtree(src, ignore_errors=True)
    finally:
        if keep:
            print(f"kept {work}", file=sys.stderr)
        else:
            shutil.rmtree(work, ignore_errors=True)
    print("| hours | files | frames (60 fps) | seconds | s / hour | peak RSS (MB) |\n|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['motion_hours']:.2f} | {r['files']} | {r['frames']:,} | {r['seconds']:.0f} | "
              f"{r['seconds'] / r['motion_hours']:.1f} | {r['peak_rss_mb']:.0f} |")
    return {"synthetic": rows, "seed": seed, "target": TARGET, "rates": SYNTHETIC_RATES,
            "clip_seconds": CLIP_SECONDS, "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}


def cmu(src: Path, repeat: int) -> dict | None:
    if not (src / "train").is_dir():
        print(f"no CMU benchmark at {src}: set MOTIONPRED_DATA or pass --src", file=sys.stderr)
        return None
    files = sorted(src.rglob("*.txt"))
    megabytes = sum(f.stat().st_size for f in files) / 1e6

    start = time.perf_counter()
    for f in files:
        np.loadtxt(f, delimiter=",")
    parse_s = time.perf_counter() - start

    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            start = time.perf_counter()
            prepare([src], Path(tmp) / f"out{i}", progress=False)
            times.append(time.perf_counter() - start)
    result = {"files": len(files), "megabytes": round(megabytes, 1), "numpy_loadtxt_s": parse_s,
              "prepare_s_best": min(times), "prepare_s_all": times, "target_s": 5.0}
    print("| what | seconds |\n|---|---|")
    print(f"| numpy loadtxt of {len(files)} files ({megabytes:.1f} MB) | {parse_s:.2f} |")
    print(f"| motionpred prepare, best of {repeat} | {min(times):.2f} |")
    print(f"| target | {result['target_s']:.1f} |")
    return result


def main() -> int:
    if len(sys.argv) == 4 and sys.argv[1] == "--worker":
        return worker(Path(sys.argv[2]), Path(sys.argv[3]))
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(os.environ.get("MOTIONPRED_DATA", "")) / "cmu-expmap"
    parser.add_argument("--src", type=Path, default=default)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--synthetic-hours", type=hours_list, action="append",
                        help="hours of synthetic AMASS-like data, a list (1,5,10) or repeated")
    parser.add_argument("--workdir", type=Path, help="where the synthetic folders go (default: the temp folder)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep-data", action="store_true", help="leave the synthetic clips in place")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    if args.synthetic_hours:
        hours = sorted({h for group in args.synthetic_hours for h in group})
        result = synthetic(hours, args.workdir, args.seed, args.keep_data)
    else:
        result = cmu(args.src, args.repeat)
        if result is None:
            return 2
    result.update({"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
                   "python": platform.python_version(), "numpy": np.__version__})
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
