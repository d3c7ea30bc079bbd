"""Training throughput on one device, or on several processes with DDP (under torchrun).

    python benchmarks/bench_scale.py --device cuda --json gpu.json          # one GPU
    torchrun --nproc-per-node 8 benchmarks/bench_scale.py --device cuda      # DDP on 8 GPUs
    torchrun --nproc-per-node 2 benchmarks/bench_scale.py --device cpu --threads 1 --batch 128
    python benchmarks/bench_scale.py --device cpu --threads 1 --batch 128    # ... and its 1-process baseline

What is timed: motionpred's training step (the model from the registry at its default config,
bf16 autocast or float32, the mse loss, backward, gradient clipping at 1, Adam's step) on random
z-scored windows of the paper's shape (24 joints x 3, 120 observed -> 24 predicted; ``--shape``)
kept on the device, so that data loading is left out. Per configuration: ``--warmup`` steps, then
steps until ``--seconds`` have passed (CUDA synchronised before each clock reading). Under torchrun
every process takes ``--batch`` windows a step (the per-process batch) and rank 0 reports the
windows/s of all processes together. Prints a Markdown table; ``--json`` writes it (rank 0).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import torch

from motionpred import distributed, machine, models
from motionpred._io import atomic_write_text
from motionpred.config import Config
from motionpred.train import make_optimizer

DEFAULT_MODELS = ("st_attention", "mlp", "gcn")
DTYPES = ("float32", "bf16")


def parse_shape(text: str) -> tuple[int, int, int]:
    joints, src, tgt = (int(v) for v in text.split(","))
    return joints, src, tgt


def measure(name: str, dtype: str, shape: tuple[int, int, int], batch: int, device: torch.device,
            world: distributed.World, warmup: int, seconds: float) -> dict:
    joints, src_len, tgt_len = shape
    torch.manual_seed(0)
    model = models.build(name, joints, 3, src_len, tgt_len).to(device).train()
    trainer = distributed.wrap(model, world, device)
    optimizer, _ = make_optimizer(Config(), [p for p in model.parameters() if p.requires_grad])
    src = torch.randn(batch, src_len, joints * 3, device=device)
    tgt = torch.randn(batch, tgt_len, joints * 3, device=device)
    bf16 = dtype == "bf16"

    def step() -> None:
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            pred = trainer(src)
        loss = torch.nn.functional.mse_loss(pred.float(), tgt)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()

    def sync() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    for _ in range(warmup):
        step()
    sync()
    steps, start = 0, time.perf_counter()
    while True:
        step()
        steps += 1
        sync()
        elapsed = time.perf_counter() - start
        # every rank runs the same number of steps (rank 0's clock decides), or DDP would wait forever
        done, = distributed.from_main([1.0 if elapsed >= seconds else 0.0], world, device)
        if done:
            break
    return {"model": name, "dtype": dtype, "shape": list(shape), "batch_per_process": batch,
            "processes": world.size, "steps": steps, "seconds": elapsed,
            "windows_per_s": steps * batch * world.size / elapsed,
            "parameters": sum(p.numel() for p in model.parameters())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cuda", help="cuda or cpu")
    parser.add_argument("--models", default=",".join(DEFAULT_MODELS))
    parser.add_argument("--dtypes", default=",".join(DTYPES), help="float32, bf16 or both")
    parser.add_argument("--shape", type=parse_shape, default=(24, 120, 24), help="JOINTS,SRC,TGT")
    parser.add_argument("--batch", type=int, default=1024, help="windows a step, per process")
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=20.0, help="timed seconds per configuration")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads per process (0: default)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    names = [m.strip() for m in args.models.split(",") if m.strip()]
    unknown = sorted(set(names) - set(models.names()))
    dtypes = [d.strip() for d in args.dtypes.split(",") if d.strip()]
    if unknown or set(dtypes) - set(DTYPES) or args.batch < 1:
        print(f"bench_scale: bad --models/--dtypes/--batch ({', '.join(unknown) or args.dtypes})", file=sys.stderr)
        return 2
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("bench_scale: --device cuda but no CUDA GPU is present", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.device.startswith("cuda"):
        torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = True  # as a user would train
    world = distributed.world_from_env()
    device = distributed.start(world, torch.device(args.device))
    if "bf16" in dtypes and not machine.native_bf16(device):
        dtypes = [d for d in dtypes if d != "bf16"]
        if world.main:
            print(f"[bench_scale] bf16 left out: {machine.bf16_fallback_reason(device)}", file=sys.stderr)
    rows = []
    try:
        for name in names:
            for dtype in dtypes:
                rows.append(measure(name, dtype, args.shape, args.batch, device, world, args.warmup, args.seconds))
                if world.main:
                    r = rows[-1]
                    print(f"[bench_scale] {name} {dtype}: {r['windows_per_s']:.0f} windows/s", file=sys.stderr)
    finally:
        distributed.stop(world, failed=sys.exc_info()[1] is not None)
    if not world.main:
        return 0
    gpu = torch.cuda.get_device_name(device) if device.type == "cuda" else None
    result = {"device": gpu or platform.processor() or platform.machine(), "torch": torch.__version__,
              "threads": torch.get_num_threads(), "rows": rows}
    print("| model | dtype | processes | batch per process | windows/s | steps |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['model']} | {r['dtype']} | {r['processes']} | {r['batch_per_process']} | "
              f"{r['windows_per_s']:.0f} | {r['steps']} |")
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
