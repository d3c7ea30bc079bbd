#!/usr/bin/env bash
# Where a GPU is lent: the CUDA tests, then training throughput on one GPU and DDP on all of them.
#   bash benchmarks/gpu_check.sh            # results under $OUT (default ./gpu-check)
# Needs the project installed (make venv, or pip install -e .) and, for the tests' data,
# MOTIONPRED_DATA (they skip without it). Takes about 5 minutes on one H100.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python}
OUT=${OUT:-gpu-check}
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total --format=csv | tee "$OUT/gpus.txt"
"$PY" -m pytest -q -m cuda tests/test_cuda.py 2>&1 | tee "$OUT/cuda-tests.txt"
# one GPU: st_attention at the paper's size, mlp and gcn, float32 and bf16 autocast
"$PY" benchmarks/bench_scale.py --device cuda --batch 1024 --seconds 20 --json "$OUT/one-gpu.json" \
    | tee "$OUT/one-gpu.md"
gpus=$("$PY" -c "import torch; print(torch.cuda.device_count())")
if [ "$gpus" -gt 1 ]; then
    "$PY" -m torch.distributed.run --standalone --nproc-per-node "$gpus" benchmarks/bench_scale.py --device cuda \
        --models st_attention,mlp --batch 1024 --seconds 20 --json "$OUT/ddp.json" | tee "$OUT/ddp.md"
fi
