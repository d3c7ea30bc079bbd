"""Fault tests for training: kill -9 at chosen and at random points, then resume or start afresh.

After every kill the run folder must be consistent (what `train`'s docstring promises), and the
run finished from it must end with exactly the weights and metrics of an uninterrupted run.
`MOTIONPRED_FAULT_CASES=N` adds N kills at random times (default 3).
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from motionpred import cli
from motionpred._io import LOCK_NAME, TEMPORARY_NAME
from motionpred.checkpoint import load_checkpoint

EPOCHS = 3
MODEL = "mlp"
RANDOM_KILLS = int(os.environ.get("MOTIONPRED_FAULT_CASES", "3"))
KILLS_PER_RUN = 4  # random kills before a run is left to finish
# per-epoch fields that measure time, not the computation
TIMING = ("seconds", "windows_per_s", "elapsed_s")


@pytest.fixture(scope="module")
def context():
    """Processes forked from a server that imported torch once: a start costs milliseconds."""
    import multiprocessing

    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["torch", "motionpred.train", "fault_worker"])
    return ctx


class Worker:
    def __init__(self, ctx, data: Path, run: Path, *, resume: bool = False, kill: str | None = None,
                 pause: str | None = None, model: str = MODEL):
        import fault_worker

        self.paused = ctx.Event()
        self.process = ctx.Process(target=fault_worker.job, args=(str(data), str(run), EPOCHS, model, resume,
                                                                   kill, pause, self.paused))
        self.process.start()
        self.pid = self.process.pid

    def wait(self, timeout: float | None = 300) -> int | None:
        self.process.join(timeout)
        return self.process.exitcode

    def kill(self) -> None:
        self.process.kill()
        self.process.join()


def worker(ctx, data: Path, run: Path, **kw) -> int:
    """Run a worker to its end; its exit code (-9: it killed itself)."""
    return Worker(ctx, data, run, **kw).wait()


def metrics(run: Path) -> list[dict]:
    path = run / "metrics.jsonl"
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines()]


def computed(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in records]


def check_consistent(run: Path) -> str:
    """The promises after a kill; returns how to go on: "resume" or "fresh"."""
    if not (run / "last.pt").exists():
        # stopped before its first checkpoint: no metrics claim an epoch, and --resume says so
        assert not metrics(run), "metrics.jsonl lists epochs but there is no checkpoint"
        assert cli.main(["train", "--resume", str(run), "-q"]) == 2
        return "fresh"
    ckpt = load_checkpoint(run / "last.pt")  # complete: atomic writes
    history = ckpt["train_state"]["history"]
    assert [r["epoch"] for r in history] == list(range(1, ckpt["train_state"]["epoch"] + 1))
    written = metrics(run)
    # metrics.jsonl is rewritten right after the checkpoint: it is the checkpoint's history, or
    # (killed between the two) that history less its last epoch; never an epoch the checkpoint lacks
    assert written == history[:len(written)] and len(written) >= len(history) - 1
    if (run / "best.pt").exists():
        best = load_checkpoint(run / "best.pt")
        assert best["train_state"]["epoch"] <= ckpt["train_state"]["epoch"]
    return "resume"


def finish(ctx, data: Path, run: Path, how: str) -> None:
    assert worker(ctx, data, run, resume=how == "resume") == 0
    leftovers = [p.name for p in run.iterdir() if TEMPORARY_NAME.match(p.name) or p.name == LOCK_NAME]
    assert not leftovers, f"left behind: {leftovers}"


def same_run(run: Path, reference: Path) -> None:
    a, b = load_checkpoint(run / "last.pt"), load_checkpoint(reference / "last.pt")
    assert a["train_state"]["epoch"] == b["train_state"]["epoch"] == EPOCHS
    for key, value in b["state_dict"].items():
        assert torch.equal(a["state_dict"][key], value), f"{key} differs from the uninterrupted run"
    assert computed(metrics(run)) == computed(metrics(reference))
    best_a, best_b = load_checkpoint(run / "best.pt"), load_checkpoint(reference / "best.pt")
    assert best_a["train_state"]["epoch"] == best_b["train_state"]["epoch"]
    for key, value in best_b["state_dict"].items():
        assert torch.equal(best_a["state_dict"][key], value)


@pytest.fixture(scope="module")
def reference(context, tiny_prepared, tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("reference") / "run"
    assert worker(context, tiny_prepared, run) == 0
    return run


def batches_per_epoch(data: Path) -> int:
    from motionpred.dataset import PreparedData, WindowDataset

    return -(-len(WindowDataset(PreparedData(data), "train", stride=4)) // 32)


# (kill point, what the folder holds after it)
POINTS = [
    "batch:1",             # before anything was saved
    "save:last:1:mid",     # during the first checkpoint write
    "save:last:1:after",   # first checkpoint saved, best.pt and metrics not yet
    "save:best:1:mid",
    "metrics:1",           # both checkpoints saved, metrics.jsonl not yet
    "save:last:2:mid",     # a later save
    "MID_EPOCH_2",         # in the middle of the second epoch
]


@pytest.mark.parametrize("point", POINTS)
def test_kill_then_resume_or_restart_equals_an_uninterrupted_run(context, tiny_prepared, tmp_path, reference,
                                                                  point):
    if point == "MID_EPOCH_2":
        point = f"batch:{batches_per_epoch(tiny_prepared) + batches_per_epoch(tiny_prepared) // 2 + 1}"
    run = tmp_path / "run"
    assert worker(context, tiny_prepared, run, kill=point) == -signal.SIGKILL
    how = check_consistent(run)
    finish(context, tiny_prepared, run, how)
    same_run(run, reference)


def _started_training(run: Path, since: float, proc: Worker) -> None:
    """Wait until the worker has written its config.json (its data read, its model built)."""
    config = run / "config.json"
    while proc.process.is_alive() and not (config.exists() and config.stat().st_mtime >= since):
        time.sleep(0.005)


def test_kills_at_random_times(context, tiny_prepared, tmp_path, reference):
    """Kill runs at random moments of their training, again and again, resuming each time."""
    rng = np.random.default_rng(2026)
    timing = tmp_path / "timing"
    proc = Worker(context, tiny_prepared, timing)
    _started_training(timing, 0.0, proc)
    started = time.perf_counter()
    assert proc.wait() == 0
    training_s = time.perf_counter() - started  # from config.json to the end: epochs and saves
    kills = {"before the first checkpoint": 0, "after it": 0}
    for case in range(RANDOM_KILLS):
        run = tmp_path / f"run{case}"
        for attempt in range(KILLS_PER_RUN + 1):
            how = check_consistent(run) if run.exists() else "fresh"
            since = time.time() - 1.0  # st_mtime's resolution may be coarse
            proc = Worker(context, tiny_prepared, run, resume=how == "resume")
            if attempt == KILLS_PER_RUN:  # the last attempt runs to its end
                assert proc.wait() == 0
                break
            _started_training(run, since, proc)
            if proc.wait(timeout=float(rng.uniform(0.0, 1.0)) * training_s) is None:
                proc.kill()
                kills["after it" if (run / "last.pt").exists() else "before the first checkpoint"] += 1
                continue
            assert proc.process.exitcode == 0
            break
        same_run(run, reference)
    print(f"{RANDOM_KILLS} runs; kills at random times: {kills}")
    assert sum(kills.values()) >= RANDOM_KILLS  # the test kills, or it tests nothing


def test_a_second_run_into_the_same_folder_is_refused_naming_the_holder(context, tiny_prepared, tmp_path,
                                                                        capfd):
    run = tmp_path / "run"
    holder = Worker(context, tiny_prepared, run, pause="batch:2")
    try:
        assert holder.paused.wait(timeout=120)
        code = cli.main(["train", "--data", str(tiny_prepared), "--model", "mlp", "--out", str(run), "-q"])
        err = capfd.readouterr().err.strip()
        assert code == 2 and f"pid {holder.pid}" in err and len(err.splitlines()) == 1, err
        assert cli.main(["train", "--resume", str(run), "-q"]) == 2  # not while it runs either
    finally:
        holder.kill()
    # the dead holder's lock is stale: a new run takes over and starts afresh (no checkpoint yet)
    assert (run / LOCK_NAME).exists()
    finish(context, tiny_prepared, run, "fresh")
    assert [r["epoch"] for r in metrics(run)] == list(range(1, EPOCHS + 1))
