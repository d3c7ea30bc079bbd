"""Training on several processes, devices or machines with PyTorch's own engine (torch.distributed).

Started by torchrun, which sets RANK, LOCAL_RANK, WORLD_SIZE and the rendezvous address:

    torchrun --nproc-per-node 4 -m motionpred train --data DIR --model mlp --out RUN
    torchrun --nnodes 2 --node-rank 0 --nproc-per-node 8 --rdzv-backend c10d \\
        --rdzv-endpoint HOST:29500 -m motionpred train ...         # and --node-rank 1 on the other

`train` then runs DistributedDataParallel (NCCL on CUDA, one device per process; gloo on CPU):

- ``train.batch_size`` is the global batch; each of the W processes takes ``batch_size / W``
  windows of it (it must divide; dataset.EpochBatches: every W-th window from its rank). Every
  process draws the same epoch order from (seed, epoch) and takes its share of each global
  batch, so the windows seen, the steps and the learning rate do not depend on W: W processes compute what one computes at the same global batch (to float
  tolerance; a short last batch is weighted by its share, so the mean is over the global batch).
  The gcn's batch norms normalise over the global batch too (models/gcn.py: its statistics and
  their gradients are summed over the processes, as nn.SyncBatchNorm's); dropout masks differ.
- Rank 0 alone writes the run folder (lock, config, checkpoints, metrics.jsonl, events) and
  chooses the checkpoint on its validation; its decisions (time budget spent, a non-finite loss,
  early stopping) reach every rank through one small collective per step, so all ranks stop at
  the same step and none waits on a peer that has left.
- ``--resume`` works with another W: the checkpoint holds the plain module's weights, the
  optimizer and the epoch, and the data order depends only on (seed, epoch). The RNG state
  restored is rank 0's, so models with dropout draw other masks on the other ranks than the
  uninterrupted run did; models without randomness resume exactly.
- A rank that dies ends the run: torchrun stops the others and names the failed rank.
"""

from __future__ import annotations

import datetime
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

# How long a collective waits for a peer before the process group gives up (a peer that died is
# usually noticed at once through its closed connection; this bounds the rest).
TIMEOUT = datetime.timedelta(minutes=10)


@dataclass(frozen=True)
class World:
    """This process's place: rank (0 = the writer), size, and rank on its machine."""
    rank: int = 0
    size: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.size > 1


def world_from_env() -> World:
    """The World torchrun describes in the environment (one process when it set nothing)."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    return World(rank=int(os.environ.get("RANK", "0")), size=size,
                 local_rank=int(os.environ.get("LOCAL_RANK", "0")))


def start(world: World, device: torch.device) -> torch.device:
    """Join the process group of a distributed world; returns the device this rank trains on
    (its own GPU, cuda:LOCAL_RANK, when training on CUDA)."""
    if not world.distributed:
        return device
    if device.type == "cuda":
        device = torch.device("cuda", world.local_rank)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo", timeout=TIMEOUT)
    return device


def stop(world: World, failed: bool = False) -> None:
    """Leave the process group. After a normal end every rank first waits for the others
    (a barrier), so that none closes its connections while a peer is still taking in the last
    collective (gloo aborts a process whose peer hangs up mid-message); after a failure
    (``failed``) it leaves at once, since a peer may be gone and would never arrive."""
    if world.distributed and dist.is_initialized():
        if not failed:
            dist.barrier()
        dist.destroy_process_group()


def from_main(values: list[float], world: World, device: torch.device) -> list[float]:
    """Rank 0's values on every rank (the others' arguments are ignored)."""
    if not world.distributed:
        return values
    tensor = torch.tensor(values if world.main else [0.0] * len(values), dtype=torch.float64, device=device)
    dist.broadcast(tensor, src=0)
    return tensor.tolist()


def sync_step(elapsed: float, bad: bool, world: World, device: torch.device) -> tuple[float, bool]:
    """One collective per training step: rank 0's elapsed seconds (the time budget and the cosine
    learning rate follow its clock, so every rank sets the same lr and stops at the same step) and
    whether any rank's loss was not finite."""
    if not world.distributed:
        return elapsed, bad
    tensor = torch.tensor([elapsed if world.main else 0.0, 1.0 if bad else 0.0], dtype=torch.float64,
                          device=device)
    dist.all_reduce(tensor)
    return float(tensor[0]), bool(tensor[1] > 0)


def sum_over_ranks(values: list[float], world: World, device: torch.device) -> list[float]:
    """Element-wise sums over the ranks (an epoch's loss sums and window counts)."""
    if not world.distributed:
        return values
    tensor = torch.tensor(values, dtype=torch.float64, device=device)
    dist.all_reduce(tensor)
    return tensor.tolist()


def wrap(model: torch.nn.Module, world: World, device: torch.device) -> torch.nn.Module:
    """The module that training calls: DistributedDataParallel around `model` in a distributed
    world (gradients averaged over the ranks in backward), `model` itself otherwise. Every
    registered model uses all its parameters in every step (tests/test_models.py checks that each
    receives a gradient), so DDP need not search the graph for unused ones."""
    if not world.distributed or not any(p.requires_grad for p in model.parameters()):
        return model
    from torch.nn.parallel import DistributedDataParallel

    return DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None,
                                   find_unused_parameters=False)
