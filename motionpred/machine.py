"""What machine this is: for the headers of benchmark and experiment reports, and whether its
hardware runs bfloat16 matrix products (which decides whether bf16 autocast is used)."""

from __future__ import annotations

import platform
from pathlib import Path

import torch


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, else what platform knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def native_bf16(device: torch.device) -> bool:
    """Whether `device` multiplies bfloat16 matrices in hardware, so that bf16 autocast speeds
    training up: a CUDA GPU of compute capability 8.0 or later, or a CPU on which torch's oneDNN
    backend has bf16 kernels (x86 with AVX-512 or AMX, Arm with bf16 instructions). Elsewhere (an
    x86 CPU with AVX2 only, say) torch falls back to a scalar bf16 product hundreds of times
    slower than float32's (docs/benchmarks.md, "bf16 on a CPU without AVX-512")."""
    if device.type == "cuda":  # bf16 tensor cores from compute capability 8.0 (Ampere); older GPUs emulate
        return torch.cuda.is_available() and torch.cuda.get_device_capability(device) >= (8, 0)
    if device.type == "cpu":
        try:
            return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
        except (AttributeError, RuntimeError):  # a torch built without oneDNN
            return False
    return False


def bf16_fallback_reason(device: torch.device) -> str:
    """Why `native_bf16(device)` is false, for the warning of a run that asked for bf16."""
    if device.type == "cpu":
        return (f"this CPU ({cpu_model()}, torch's kernels: {torch.backends.cpu.get_cpu_capability()}) has no "
                "bfloat16 matrix products (AVX-512 or AMX), so bf16 would run them hundreds of times slower")
    return f"{device} has no native bfloat16 matrix products"
