"""Streaming latency: one push + predict at batch 1, PyTorch eager and ONNX Runtime side by side.

    python benchmarks/bench_latency.py [--calls 2000] [--threads 1] [--json docs/latency.json]

For each model (the mlp at its defaults; st_attention at the paper's size) a checkpoint is built
(random weights, the paper's shape: 24 joints x 3, 120 observed -> 24 predicted at 60 fps,
normalisation of unit std), exported to ONNX and TorchScript with `motionpred export`'s code, and
each backend is measured in a fresh process (``--worker``) so that no backend warms another's
caches: a StreamingPredictor is fed a 60 fps stream of random poses; after ``WARMUP`` calls,
``--calls`` timed calls of push(frame) + predict(), with time.perf_counter around each. Reported:
p50 and p99 in ms, against the targets (mlp <= 2 ms p50 and <= 5 ms p99; st_attention <= 5 and
<= 10) and against the PyTorch eager figure of the same model. Random weights time what trained
ones do: the work does not depend on the values.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from motionpred import models, representations
from motionpred._io import atomic_write_text
from motionpred.machine import cpu_model

JOINTS, SRC_LEN, TGT_LEN, FPS = 24, 120, 24, 60.0  # the paper's AMASS shape
WARMUP = 50
TARGETS_MS = {"mlp": (2.0, 5.0), "st_attention": (5.0, 10.0)}  # (p50, p99)
BACKENDS = ("torch", "torchscript", "onnxruntime")


def write_models(folder: Path) -> dict[str, dict[str, Path]]:
    """A checkpoint, an ONNX and a TorchScript file of each model, in `folder`."""
    from motionpred.checkpoint import save_checkpoint
    from motionpred.deploy import export
    from motionpred.predict import Predictor
    from motionpred.skeleton import Skeleton

    skeleton = Skeleton(names=[f"j{i}" for i in range(JOINTS)], parents=np.arange(-1, JOINTS - 1),
                        offsets=np.zeros((JOINTS, 3)))
    files = {}
    for name in TARGETS_MS:
        torch.manual_seed(0)
        model = models.build(name, JOINTS, 3, SRC_LEN, TGT_LEN).eval()
        normalizer = representations.Normalizer(np.zeros(JOINTS * 3), np.ones(JOINTS * 3))
        predictor = Predictor(model=model, representation="aa", normalizer=normalizer, num_joints=JOINTS,
                              src_len=SRC_LEN, tgt_len=TGT_LEN, fps=FPS, skeleton=skeleton, name=name)
        ckpt = {"model": {"name": name, "params": {}, "num_joints": JOINTS, "joint_dim": 3, "src_len": SRC_LEN,
                          "tgt_len": TGT_LEN, "representation": "aa", "xyz_joints": None},
                "state_dict": model.state_dict(), "normalization": normalizer.state(),
                "data": {"fps": FPS, "skeleton": skeleton.to_dict(), "protocol": None}}
        save_checkpoint(ckpt, folder / f"{name}.pt")
        meta = export.metadata(predictor, None, skeleton.names)
        files[name] = {"torch": folder / f"{name}.pt",
                       "onnxruntime": export.export(predictor, folder / f"{name}.onnx", "onnx", meta),
                       "torchscript": export.export(predictor, folder / f"{name}.ts.pt", "torchscript", meta)}
    return files


def worker(path: str, calls: int, threads: int) -> dict:
    """In this (fresh) process: the push + predict latency of the StreamingPredictor on `path`."""
    import time

    from motionpred.deploy.stream import StreamingPredictor

    torch.set_num_threads(threads)
    stream = StreamingPredictor(path, threads=threads)
    rng = np.random.default_rng(0)
    frames = (0.3 * rng.standard_normal((WARMUP + calls, JOINTS, 3))).astype(np.float32)
    for f in range(stream.src_len):  # a full buffer: the steady state of a running stream
        stream.push(frames[f % len(frames)])
    times = np.empty(calls)
    for i in range(WARMUP + calls):
        start = time.perf_counter()
        stream.push(frames[i])
        stream.predict()
        if i >= WARMUP:
            times[i - WARMUP] = (time.perf_counter() - start) * 1e3
    return {"backend": stream.backend.kind, "calls": calls, "p50_ms": float(np.percentile(times, 50)),
            "p99_ms": float(np.percentile(times, 99)), "mean_ms": float(times.mean())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--threads", type=int, default=1, help="threads of each backend (a real-time loop "
                        "usually leaves the other cores to the rest of the application)")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, args.calls, args.threads)))
        return 0
    if args.calls < 1000:
        print("bench_latency: --calls must be >= 1000 (p99 needs them)", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        files = write_models(Path(tmp))
        for name, paths in files.items():
            for backend in BACKENDS:
                proc = subprocess.run([sys.executable, __file__, "--worker", str(paths[backend]), "--calls",
                                       str(args.calls), "--threads", str(args.threads)],
                                      capture_output=True, text=True, env={**os.environ,
                                                                           "OMP_NUM_THREADS": str(args.threads)})
                if proc.returncode != 0:
                    print(proc.stderr[-2000:], file=sys.stderr)
                    return 1
                row = {"model": name, **json.loads(proc.stdout.strip().splitlines()[-1])}
                print(f"[bench_latency] {name} {backend}: p50 {row['p50_ms']:.3f} ms, p99 {row['p99_ms']:.3f} ms",
                      file=sys.stderr)
                rows.append(row)
    eager = {r["model"]: r for r in rows if r["backend"] == "torch"}
    lines = ["| model | backend | p50 ms | p99 ms | p50 / eager | target p50 / p99 | met |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        p50, p99 = TARGETS_MS[r["model"]]
        r["met"] = r["p50_ms"] <= p50 and r["p99_ms"] <= p99
        lines.append(f"| {r['model']} | {r['backend']} | {r['p50_ms']:.3f} | {r['p99_ms']:.3f} | "
                     f"{r['p50_ms'] / eager[r['model']]['p50_ms']:.2f} | <= {p50:g} / <= {p99:g} | "
                     f"{'yes' if r['met'] else 'no'} |")
    print("\n".join(lines))
    if args.json:
        result = {"machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
                              "torch": torch.__version__}, "threads": args.threads, "calls": args.calls,
                  "shape": {"joints": JOINTS, "src_len": SRC_LEN, "tgt_len": TGT_LEN, "fps": FPS}, "rows": rows}
        atomic_write_text(args.json, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
