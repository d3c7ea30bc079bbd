"""Training on two processes (torchrun, gloo on CPU): the same weights as one process at the same
global batch, resuming with another number of processes, and a killed rank ending the run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from motionpred import cli

ARGS = ["--model", "mlp", "--batch-size", "32", "--set", "model.num_blocks=2", "--set", "data.train_stride=4",
        "--set", "train.tensorboard=false", "--device", "cpu", "-q"]
WEIGHT_TOLERANCE = 1e-4  # two half-batch gradients averaged by gloo differ from one batch's in the last bits


def what_the_ranks_said(stderr: str) -> str:
    """A failed torchrun's stderr for an assertion: the ranks' own lines come first (an abort's
    reason among them) and torchrun's summary of the failure last, so keep both ends."""
    return stderr if len(stderr) <= 5000 else f"{stderr[:3000]}\n[...]\n{stderr[-2000:]}"


def torchrun(*args: str, processes: int = 2, wait: bool = True, timeout: float = 240):
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc-per-node={processes}",
               "-m", "motionpred", "train", *args]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    if not wait:
        return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc = subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, what_the_ranks_said(proc.stderr)
    return proc


def one_process(*args: str) -> None:
    assert cli.main(["train", *args]) == 0


def weights(run: Path) -> dict[str, torch.Tensor]:
    return torch.load(run / "last.pt", weights_only=True)["state_dict"]


def records(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def assert_same_training(a: Path, b: Path) -> None:
    wa, wb = weights(a), weights(b)
    assert wa.keys() == wb.keys()
    for key in wa:
        torch.testing.assert_close(wa[key], wb[key], atol=WEIGHT_TOLERANCE, rtol=0, msg=key)
    ra, rb = records(a), records(b)
    assert [r["epoch"] for r in ra] == [r["epoch"] for r in rb]
    assert [r["step"] for r in ra] == [r["step"] for r in rb]
    for x, y in zip(ra, rb):
        assert x["train_loss"] == pytest.approx(y["train_loss"], rel=1e-4)
        assert x["windows"] == y["windows"]  # every window of the epoch, counted over the ranks


def test_two_processes_train_as_one_at_the_same_global_batch(tiny_prepared, tmp_path):
    data = ["--data", str(tiny_prepared)]
    one_process(*data, *ARGS, "--epochs", "2", "--out", str(tmp_path / "one"))
    proc = torchrun(*data, *ARGS, "--epochs", "2", "--out", str(tmp_path / "two"))
    assert_same_training(tmp_path / "one", tmp_path / "two")
    assert [r.get("processes") for r in records(tmp_path / "two")] == [2, 2]
    assert proc.stdout.count("run: ") == 1  # rank 0 alone reports
    assert sorted(p.name for p in (tmp_path / "two").iterdir() if not p.name.startswith(".")) == \
        ["best.pt", "config.json", "last.pt", "metrics.jsonl"]


def test_the_gcns_batch_norm_uses_the_global_batch_on_two_processes(tiny_prepared, tmp_path):
    """The gcn normalises each layer over the batch: on two processes its statistics are the
    global batch's (summed over the ranks, forward and backward), so the weights and running
    statistics are one process's; with each rank's own half batch they would not be. Dropout off:
    each rank draws its own masks."""
    gcn = ["--data", str(tiny_prepared), "--model", "gcn", "--batch-size", "32", "--set", "model.hidden=16",
           "--set", "model.num_blocks=1", "--set", "model.dropout=0", "--set", "data.train_stride=4",
           "--set", "train.tensorboard=false", "--device", "cpu", "-q", "--epochs", "2"]
    one_process(*gcn, "--out", str(tmp_path / "one"))
    torchrun(*gcn, "--out", str(tmp_path / "two"))
    assert_same_training(tmp_path / "one", tmp_path / "two")
    assert any(key.endswith("running_var") for key in weights(tmp_path / "two"))


def test_resume_with_another_number_of_processes(tiny_prepared, tmp_path):
    data = ["--data", str(tiny_prepared)]
    one_process(*data, *ARGS, "--epochs", "2", "--out", str(tmp_path / "whole"))
    torchrun(*data, *ARGS, "--epochs", "1", "--out", str(tmp_path / "two-then-one"))
    one_process("--resume", str(tmp_path / "two-then-one"), "--epochs", "2")
    assert_same_training(tmp_path / "whole", tmp_path / "two-then-one")
    one_process(*data, *ARGS, "--epochs", "1", "--out", str(tmp_path / "one-then-two"))
    torchrun("--resume", str(tmp_path / "one-then-two"), "--epochs", "2")
    assert_same_training(tmp_path / "whole", tmp_path / "one-then-two")


def test_a_teacher_forced_model_trains_on_two_processes(tiny_prepared, tmp_path):
    torchrun("--data", str(tiny_prepared), "--model", "seq2seq", "--set", "model.hidden=16", "--batch-size", "16",
             "--epochs", "1", "--set", "data.train_stride=8", "--set", "train.tensorboard=false", "--device", "cpu",
             "-q", "--out", str(tmp_path / "s2s"))
    assert records(tmp_path / "s2s")[0]["processes"] == 2


def test_the_global_batch_must_divide_among_the_processes(tiny_prepared, tmp_path):
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node=2", "-m",
               "motionpred", "train", "--data", str(tiny_prepared), *ARGS[:2], "--batch-size", "33", "--epochs", "1",
               "--device", "cpu", "-q", "--out", str(tmp_path / "odd")]
    proc = subprocess.run(command, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True,
                          timeout=240)
    assert proc.returncode != 0
    assert "train.batch_size: the global batch (33) must divide into the 2 processes' equal shares" in proc.stderr


def _rank_pids(parent: int, rank: str) -> list[int]:
    """Processes below `parent` whose environment says RANK=rank (torchrun's workers)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / "environ").read_bytes().split(b"\0")
            status = (entry / "status").read_text()
        except OSError:
            continue
        ppid = next((int(line.split()[1]) for line in status.splitlines() if line.startswith("PPid:")), None)
        if f"RANK={rank}".encode() in environ and ppid == parent:
            found.append(int(entry.name))
    return found


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="finds the worker through /proc (Linux)")
def test_a_killed_rank_ends_the_run_without_a_hang(tiny_prepared, tmp_path):
    run = tmp_path / "killed"
    proc = torchrun("--data", str(tiny_prepared), *ARGS, "--epochs", "100000", "--out", str(run), wait=False)
    try:
        deadline = time.monotonic() + 120
        while not (run / "last.pt").exists():  # training has started on both ranks
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[1][-2000:]
            time.sleep(0.2)
        victims = _rank_pids(proc.pid, "1")
        assert len(victims) == 1, victims
        os.kill(victims[0], signal.SIGKILL)
        _, stderr = proc.communicate(timeout=120)  # ends instead of waiting on the dead peer
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    assert "motionpred" in stderr and "FAILED" in stderr and "rank" in stderr, stderr[-2000:]
    assert (run / "last.pt").exists()  # the last checkpoint rank 0 wrote is kept


def test_the_scaling_benchmark_runs_on_two_processes(tmp_path):
    """benchmarks/bench_scale.py (what gpu_check.sh runs on GPUs), on 2 CPU processes in small."""
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_scale.py"
    out = tmp_path / "scale.json"
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node=2", str(script),
               "--device", "cpu", "--models", "mlp,gcn", "--dtypes", "float32", "--batch", "4", "--seconds", "0.3",
               "--warmup", "1", "--threads", "1", "--json", str(out)]
    proc = subprocess.run(command, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True,
                          timeout=240)
    assert proc.returncode == 0, what_the_ranks_said(proc.stderr)
    rows = json.loads(out.read_text())["rows"]
    assert [(r["model"], r["processes"]) for r in rows] == [("mlp", 2), ("gcn", 2)]
    assert all(r["windows_per_s"] > 0 and r["steps"] >= 1 for r in rows)
