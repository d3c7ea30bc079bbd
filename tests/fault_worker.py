"""A training process for the fault tests, which kills itself (SIGKILL) at a chosen point.

`job(...)` is the process's body (the tests start it from a forkserver that has torch imported,
so a process costs a fork, not an import of torch); from a shell:

    python fault_worker.py DATA RUN EPOCHS MODEL [--resume] [--kill POINT] [--pause POINT]

POINT is where the process dies (--kill) or stops to wait for the test (--pause, it sleeps until
killed):
- ``batch:K``         before the K-th training batch of this process (1-based, across epochs);
- ``save:NAME:N:mid`` during the N-th save of NAME (last or best), with half the bytes written to
                      the temporary file;
- ``save:NAME:N:after`` right after the N-th save of NAME completed;
- ``metrics:N``       before the N-th rewrite of metrics.jsonl.

The configuration is the same for every process of a test (seeded, one thread), so an
uninterrupted run is the reference the interrupted ones must reproduce.
"""

from __future__ import annotations

import argparse
import io
import os
import signal
import sys
import time
from pathlib import Path

import torch

SMALL = {"mlp": {"num_blocks": 2}, "st_attention": {"hidden": 16, "heads": 2, "ff_hidden": 32}}


def die() -> None:
    sys.stdout.flush()
    os.kill(os.getpid(), signal.SIGKILL)


def config(data: str, model: str, epochs: int):
    from motionpred.config import Config

    cfg = Config()
    cfg.data.path = data
    cfg.data.train_stride = 4
    cfg.model.name = model
    cfg.model.params = dict(SMALL[model])
    cfg.train.epochs = epochs
    cfg.train.batch_size = 32
    cfg.train.threads = 1
    cfg.train.tensorboard = False
    cfg.train.patience = 1000  # the epochs decide, never the early stopping
    return cfg


def install(point: str, action) -> None:
    """Make `action` run at `point` (see the module's docstring)."""
    from motionpred import checkpoint, train

    kind, *rest = point.split(":")
    if kind == "batch":
        target, calls = int(rest[0]), [0]
        original = train.WindowDataset.batch

        def batch(self, index):
            if self.split == "train":
                calls[0] += 1
                if calls[0] == target:
                    action()
            return original(self, index)

        train.WindowDataset.batch = batch
    elif kind == "save":
        name, target, when = rest[0], int(rest[1]), rest[2]
        calls = [0]
        original_save = train.save_checkpoint
        original_torch_save = torch.save

        def save(state, path):
            mine = Path(path).stem == name
            if mine:
                calls[0] += 1
            if mine and calls[0] == target and when == "mid":
                def half_save(payload, tmp):
                    buffer = io.BytesIO()
                    original_torch_save(payload, buffer)
                    data = buffer.getvalue()
                    with open(tmp, "wb") as f:
                        f.write(data[:len(data) // 2])
                        f.flush()
                        os.fsync(f.fileno())
                    action()

                checkpoint.torch.save = half_save
            original_save(state, path)
            if mine and calls[0] == target and when == "after":
                action()

        train.save_checkpoint = save
    elif kind == "metrics":
        target, calls = int(rest[0]), [0]
        original = train._write_metrics

        def write(path, history):
            calls[0] += 1
            if calls[0] == target:
                action()
            original(path, history)

        train._write_metrics = write
    else:
        raise SystemExit(f"unknown point {point!r}")


def job(data: str, run: str, epochs: int, model: str, resume: bool = False, kill: str | None = None,
        pause: str | None = None, paused=None) -> None:
    """Train; die at `kill`, or at `pause` set the event `paused` (or print "paused") and sleep."""
    torch.set_num_threads(1)
    from motionpred.train import train

    def wait() -> None:
        if paused is not None:
            paused.set()
        else:
            print("paused", flush=True)
        while True:
            time.sleep(1)

    if kill:
        install(kill, die)
    if pause:
        install(pause, wait)
    train(config(data, model, epochs), run, resume=resume, progress=False)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("data")
    parser.add_argument("run")
    parser.add_argument("epochs", type=int)
    parser.add_argument("model")
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--kill")
    parser.add_argument("--pause")
    args = parser.parse_args()
    job(args.data, args.run, args.epochs, args.model, args.resume, args.kill, args.pause)
    print("finished", flush=True)


if __name__ == "__main__":
    main()
