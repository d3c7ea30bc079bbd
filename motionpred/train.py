"""Training: a model from the registry on a prepared folder, with the configured loss and optimizer.

Writes into the run folder: ``config.json``, ``metrics.jsonl`` (one line per epoch),
``last.pt`` and ``best.pt`` (best validation MAE at the last horizon; see `checkpoint`), and
TensorBoard events under ``tb/`` when tensorboard is installed. ``resume=True`` continues a run
from its ``last.pt`` (model, optimizer, schedule, RNG, epoch, elapsed time).

``optim.ema`` > 0 keeps an exponential moving average of the weights, ``optim.swa`` > 0 the
equal-weight average of the weights after every step of the run's last share (SWA over the end
of the schedule: torch.optim.swa_utils' AveragedModel, updated after every step; BatchNorm
statistics averaged too). Once it holds a step, the average is what is validated, chosen and
saved as the checkpoint's ``state_dict``, so evaluate, predict and export use it unchanged; the
trained weights travel beside it (``trained_state_dict``) for resume, with the steps averaged
(``ema_steps`` or ``swa_steps``).

A run folder is always resumable or clearly restartable, whenever the process is killed:
- one process writes it at a time (`FOLDER/.motionpred.lock`; a second exits naming the holder);
- every file is written to a temporary name and renamed; temporaries a kill left are removed on
  the next start;
- ``last.pt`` is the truth: it carries the per-epoch records, and ``metrics.jsonl`` is rewritten
  from them after each save (and on resume), so it never lists an epoch the checkpoint lacks;
- a folder killed before its first checkpoint holds only ``config.json`` (and ``tb/``): a new
  ``train --out`` into it starts afresh, and ``--resume`` says so.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import re
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from motionpred import distributed, machine, models, representations
from motionpred.augment import Augmenter
from motionpred._io import (LOCK_NAME, TEMPORARY_NAME, atomic_path, atomic_write_text, folder_lock,
                           make_parent_folder, remove_stale_temporaries)
from motionpred.checkpoint import load_checkpoint, save_checkpoint
from motionpred.config import OPTIMIZERS, Config, check_device
from motionpred.dataset import EpochBatches, PreparedData, WindowDataset, action_weights, epoch_order
from motionpred.errors import MotionpredError
from motionpred.evaluate import (default_horizons, mae_summary, mpjpe_summary, run_model, scored_actions,
                                 zero_velocity_predictor)
from motionpred.losses import MotionLoss, loss_spec
from motionpred.predict import Predictor

log = logging.getLogger(__name__)

# Frames used to fit the normaliser of a non-axis-angle representation (a random subset).
NORMALIZER_FRAMES = 200_000
# What a run writes before its first checkpoint: a folder holding only these (and no last.pt) is
# an interrupted start, which a new run into it may clear.
RUN_START_FILES = ("config.json", "metrics.jsonl", "tb")
# A distributed run seeds rank r's dropout stream with seed + r * this (a prime: the streams of
# neighbouring seeds and ranks do not coincide).
RANK_SEED_STRIDE = 1_000_003
TENSORBOARD_FILE = re.compile(r"^events\.out\.tfevents\.")


def choose_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(check_device(name))
    if device.type == "cuda" and not torch.cuda.is_available():
        raise MotionpredError(f"device {name} requested but CUDA is not available")
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        raise MotionpredError(f"device {name} requested but this machine has {torch.cuda.device_count()} CUDA device(s)")
    if device.type == "mps" and not torch.backends.mps.is_available():
        raise MotionpredError(f"device {name} requested but MPS is not available")
    return device


def make_optimizer(cfg: Config, params) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LambdaLR]:
    o = cfg.optim
    if o.name == "adam":
        opt = torch.optim.Adam(params, lr=o.lr, weight_decay=o.weight_decay)
    elif o.name == "adamw":
        opt = torch.optim.AdamW(params, lr=o.lr, weight_decay=o.weight_decay)
    elif o.name == "sgd":
        opt = torch.optim.SGD(params, lr=o.lr, momentum=o.momentum, weight_decay=o.weight_decay)
    elif o.name == "noam":
        # Vaswani et al.'s schedule with Adam(0.9, 0.98, 1e-9), scaled so that lr is its peak
        opt = torch.optim.Adam(params, lr=o.lr, betas=(0.9, 0.98), eps=1e-9, weight_decay=o.weight_decay)
    else:
        raise MotionpredError(f"unknown optimizer {o.name!r}; known: {', '.join(OPTIMIZERS)}")
    if o.name == "noam":
        warmup = max(1, o.warmup)

        def factor(step: int) -> float:
            step = step + 1
            return min(step / warmup, math.sqrt(warmup / step))
    else:
        def factor(step: int) -> float:
            return 1.0
    return opt, torch.optim.lr_scheduler.LambdaLR(opt, factor)


def cosine_lr(lr: float, min_lr: float, share: float) -> float:
    """The cosine schedule's lr after `share` (0..1) of the run."""
    return min_lr + 0.5 * (lr - min_lr) * (1.0 + math.cos(math.pi * min(max(share, 0.0), 1.0)))


def model_joints(data: PreparedData, representation: str) -> int:
    """Joints the model sees: the skeleton's, or the protocol's predicted joints for "xyz"."""
    return len(data.xyz_joints) if representation == representations.POSITIONS else data.num_joints


def window_source(representation: str) -> str:
    return "positions" if representation == representations.POSITIONS else "rotations"


def fit_normalizer(data: PreparedData, representation: str, seed: int) -> representations.Normalizer:
    """z-score statistics of the training split in the model's representation."""
    if representation == "aa":
        return representations.Normalizer(data.mean, data.std)
    if representation == representations.POSITIONS:
        dims = [3 * j + k for j in data.xyz_joints for k in range(3)]
        norm = data.meta["position_normalization"]
        return representations.Normalizer(np.asarray(norm["mean"])[dims], np.asarray(norm["std"])[dims])
    frames = np.concatenate([np.asarray(data.clip_array(i)) for i, c in enumerate(data.clips)
                             if c["split"] == "train"])  # (F, J, 3)
    if len(frames) > NORMALIZER_FRAMES:
        frames = frames[np.sort(np.random.default_rng(seed).choice(len(frames), NORMALIZER_FRAMES, replace=False))]
    feats = representations.encode(torch.from_numpy(frames).double(), representation)  # (F, J*jd)
    return representations.Normalizer.fit(feats)


@dataclass
class TrainResult:
    run: Path
    epochs: int
    best_mae: dict | None
    stopped: str  # "epochs" | "time" | "early_stopping" | "nan"
    windows_per_s: float
    baseline_mae: dict | None = None  # zero-velocity's validation MAE on the same windows
    metric: str = "MAE"  # what best_mae and baseline_mae hold: "MAE" (rad) or "MPJPE" (mm, xyz models)
    score_key: str = ""  # the entry of best_mae that chose the checkpoint
    actions: Sequence[str] = ()  # the validation actions an angle model's best_mae and baseline_mae average


def _rng_state() -> dict:
    state = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


class _Events:
    """TensorBoard events when tensorboard is installed; nothing otherwise."""

    def __init__(self, folder: Path, enabled: bool):
        self.writer = None
        if enabled:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:
                log.debug("tensorboard not installed: no event files")
            else:
                self.writer = SummaryWriter(str(folder))

    def scalars(self, record: dict, step: int) -> None:
        if self.writer is None:
            return
        for key, value in record.items():
            if isinstance(value, (int, float)) and key != "epoch":
                self.writer.add_scalar(key, value, step)
            elif isinstance(value, dict):
                for k, v in value.items():
                    self.writer.add_scalar(f"{key}/{k}", v, step)
        self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _trim_metrics(path: Path, last_epoch: int) -> list[dict]:
    """The metrics.jsonl records up to `last_epoch`, for checkpoints written before they carried
    their history: a run killed between an epoch's line and its last.pt repeats that epoch."""
    if not path.exists():
        return []
    records = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            record = json.loads(line) if line.strip() else None
        except json.JSONDecodeError:
            continue  # a line cut short by a kill
        if isinstance(record, dict) and record.get("epoch", 0) <= last_epoch:
            records.append(record)
    return records


def _write_metrics(path: Path, history: list[dict]) -> None:
    atomic_write_text(path, "".join(json.dumps(r, sort_keys=True) + "\n" for r in history))


def _interrupted_start(run: Path) -> list[Path]:
    """What an earlier run left in `run` before its first checkpoint (to clear), or a
    MotionpredError when the folder holds a run to resume or anything train did not write."""
    if not (run.exists() or run.is_symlink()):
        return []
    if not run.is_dir():
        raise MotionpredError(f"--out {run}: is a file; a run is a folder")
    entries = [e for e in run.iterdir() if e.name != LOCK_NAME and not TEMPORARY_NAME.match(e.name)]
    names = {e.name for e in entries}
    if "last.pt" in names:
        raise MotionpredError(f"{run} already holds a run; use --resume to continue it or choose another --out")
    foreign = sorted(names - set(RUN_START_FILES))
    tb = run / "tb"
    if tb.exists() and (not tb.is_dir() or any(not TENSORBOARD_FILE.match(e.name) for e in tb.iterdir())):
        foreign.append("tb/")
    if foreign:
        raise MotionpredError(f"--out {run}: holds files train did not write ({', '.join(foreign[:3])}"
                              f"{', ...' if len(foreign) > 3 else ''}); choose another --out")
    return entries


def clear_run(run: str | Path, also: Sequence[str] = ()) -> None:
    """Delete a run folder that holds nothing but what train (and the names in `also`) wrote;
    a MotionpredError, deleting nothing, if it holds anything else."""
    run = Path(run)
    if not run.exists():
        return
    own = set(RUN_START_FILES) | {"last.pt", "best.pt", LOCK_NAME, *also}
    foreign = sorted(e.name for e in run.iterdir() if e.name not in own and not TEMPORARY_NAME.match(e.name))
    tb = run / "tb"
    if tb.is_dir() and any(not TENSORBOARD_FILE.match(e.name) for e in tb.iterdir()):
        foreign.append("tb/")
    if foreign:
        raise MotionpredError(f"{run}: holds files a run did not write ({', '.join(foreign[:3])}); "
                              "not deleting it: move them away or choose another output folder")
    with folder_lock(run):
        _clear([e for e in run.iterdir() if e.name != LOCK_NAME])
    run.rmdir()


def _clear(entries: list[Path]) -> None:
    for entry in entries:
        if entry.is_dir():
            shutil.rmtree(entry)
        else:
            entry.unlink(missing_ok=True)


@contextlib.contextmanager
def _resumable(run: Path) -> Iterator[None]:
    """Hold the run's lock, if it is a run that can be resumed: a folder with a last.pt."""
    if not run.is_dir():
        raise MotionpredError(f"--resume {run}: no such run folder")
    with folder_lock(run):
        if not (run / "last.pt").exists():
            raise MotionpredError(f"--resume {run}: no last.pt, the run was stopped before its first "
                                  f"checkpoint; start it afresh with `train --out {run}`")
        yield


def check_resumable(run: str | Path) -> None:
    """MotionpredError unless `run` can be resumed now (a run folder with a last.pt that no other
    process is writing), before its checkpoint is read for the configuration. Rank 0 checks for a
    distributed run (the other ranks never take the lock)."""
    if not distributed.world_from_env().main:
        return
    with _resumable(Path(run)):
        pass


def train(cfg: Config, run: str | Path, resume: bool = False, progress: bool = True) -> TrainResult:
    """Train as configured; returns when the epochs, the time budget or the patience are spent.

    The run folder is locked for the whole call (see the module's docstring)."""
    run = Path(run)
    cfg.validate()  # built by load_config it is valid already; a Config made in Python may not be
    world = distributed.world_from_env()
    if not world.main:  # rank 0 holds the lock and writes; the others only read (distributed.py)
        return _train(cfg, run, resume, progress=False, world=world)
    if resume:
        with _resumable(run):
            return _train(cfg, run, resume, progress)
    _interrupted_start(run)  # refuse early, before reading any data
    created = not run.exists()
    make_parent_folder(run)
    run.mkdir(exist_ok=True)
    try:
        with folder_lock(run):
            return _train(cfg, run, resume, progress)
    except MotionpredError:
        if created and not any(e.name != LOCK_NAME for e in run.iterdir()):
            run.rmdir()  # a bad configuration or data leaves nothing behind
        raise


def _train(cfg: Config, run: Path, resume: bool, progress: bool,
           world: distributed.World | None = None) -> TrainResult:
    world = world or distributed.world_from_env()
    if world.main:
        remove_stale_temporaries(run)
    ckpt = None
    if resume:
        ckpt = load_checkpoint(run / "last.pt")
        saved = Config.from_dict(ckpt["config"])
        # a resumed run keeps its configuration; only the budget may be extended
        saved.train.epochs, saved.train.max_minutes = cfg.train.epochs, cfg.train.max_minutes
        cfg = saved
        aborted: list[Path] = []
    else:
        aborted = _interrupted_start(run) if world.main else []  # again, now that we hold the lock
    if not cfg.data.path:
        raise MotionpredError("no prepared data: pass --data DIR (a folder made by `motionpred prepare`)")
    data = PreparedData(cfg.data.path)
    t = cfg.train
    if t.threads:
        torch.set_num_threads(t.threads)
    if t.batch_size % world.size:
        raise MotionpredError(f"train.batch_size: the global batch ({t.batch_size}) must divide into the "
                              f"{world.size} processes' equal shares")
    device = distributed.start(world, choose_device(t.device))
    # bf16 autocast only where the hardware multiplies bf16 matrices: elsewhere it would be far
    # slower than float32, so the run trains in float32 and says so
    bf16 = t.bf16 and machine.native_bf16(device)
    if t.bf16 and not bf16 and world.main:
        log.warning("train.bf16: %s; training in float32", machine.bf16_fallback_reason(device))
    torch.manual_seed(t.seed)
    np_rng = np.random.default_rng(t.seed)

    rep = cfg.data.representation
    jd = representations.joint_dim(rep)
    num_joints = model_joints(data, rep)
    positions = rep == representations.POSITIONS
    model = models.build(cfg.model.name, num_joints, jd, data.src_len, data.tgt_len, **cfg.model.params)
    normalizer = fit_normalizer(data, rep, t.seed) if ckpt is None else representations.Normalizer(
        ckpt["normalization"]["mean"], ckpt["normalization"]["std"])
    predictor = Predictor(model=model, representation=rep, normalizer=normalizer, num_joints=num_joints,
                          src_len=data.src_len, tgt_len=data.tgt_len, fps=data.fps, skeleton=data.skeleton,
                          name=cfg.model.name).to(device)
    kinematic_stats = data.position_kinematics() if positions else data.meta["kinematics"]
    loss_fn = MotionLoss(cfg.loss, kinematic_stats, rep, num_joints,
                         constant=None if positions else data.constant_channels,
                         scale=normalizer.std.cpu().numpy()).to(device)
    source = window_source(rep)

    # a model that reads only its last frames (the gcn's input_frames) trains on the windows of
    # that length, as LTD and PGBIG do: more of them, from every clip's first frames too
    observed = predictor.observed_frames
    train_set = WindowDataset(data, "train", source=source,
                              windows=data.windows("train", cfg.data.train_stride, observed))
    if cfg.data.train_fraction < 1.0:
        keep = np_rng.choice(len(train_set), int(len(train_set) * cfg.data.train_fraction), replace=False)
        train_set.index = train_set.index[np.sort(keep)]
    if len(train_set) == 0:
        raise MotionpredError(f"{data.root}: no training windows of {observed + data.tgt_len} frames")
    window_actions = train_set.actions()
    weights = action_weights(window_actions, cfg.data.balance)  # None: every window once an epoch
    val_set = WindowDataset(data, "validation", source=source)
    # a position model's joints by name: mirroring finds the left-right twins by them
    joint_names = [data.skeleton.names[j] for j in data.xyz_joints] if positions else None
    augmenter = Augmenter(cfg.data.augment_kinds(), positions, names=joint_names,
                          mean_positions=normalizer.mean.reshape(-1, 3).cpu().numpy() if positions else None,
                          observed=observed if observed < data.src_len else None, speed_max=cfg.data.speed_max)
    if len(val_set) == 0:
        log.warning("no validation windows: best.pt follows the training loss")

    # the loss fits more than the prediction (Config.validate checked that the model gives it)
    fit_whole = cfg.loss.observed > 0 or cfg.loss.stages > 0
    trainable = [p for p in model.parameters() if p.requires_grad]
    optimizer, scheduler = (None, None) if not trainable else make_optimizer(cfg, trainable)
    average, steps_key = None, None  # an average of the weights: exponential (optim.ema) or SWA's (optim.swa)
    if cfg.optim.ema > 0 and trainable:
        average, steps_key = torch.optim.swa_utils.AveragedModel(
            model, multi_avg_fn=torch.optim.swa_utils.get_ema_multi_avg_fn(cfg.optim.ema), use_buffers=True), "ema_steps"
    elif cfg.optim.swa > 0 and trainable:
        average, steps_key = torch.optim.swa_utils.AveragedModel(model, use_buffers=True), "swa_steps"

    def kept_model() -> torch.nn.Module:
        """What is validated and saved: the average once it holds a step, else the trained weights."""
        return average.module if average is not None and int(average.n_averaged) > 0 else model

    def val_predictor() -> Predictor:
        kept = kept_model()
        p = predictor if kept is model else dataclasses.replace(predictor, model=kept)
        # as `evaluate --mirror-average` will score it
        return p.mirror_averaged(joint_names) if cfg.train.validate_mirror_averaged else p
    horizons = default_horizons(data.tgt_len)
    # the checkpoint is chosen on the error averaged over the validation actions the test tables
    # score (evaluate.scored_actions: the windows are spread unevenly over actions), where the
    # folder names any: an angle model's MAE at the last horizon ("val_mae_scored"; "val_mae" is
    # over all windows), a position model's MPJPE over all frames (in a protocol folder)
    scored = bool(len(val_set)) and bool(scored_actions(val_set, data))
    val_key, score_key = ("val_mpjpe", "mean") if positions else \
        ("val_mae_scored" if scored else "val_mae", str(horizons[-1]))
    if positions and data.protocol and scored:
        score_key = "scored_mean"
    # history: the metrics.jsonl records, kept in the checkpoint so the two always agree
    state = {"epoch": 0, "step": 0, "elapsed_s": 0.0, "best": None, "bad_epochs": 0, "history": []}
    if ckpt is not None:
        model.load_state_dict(ckpt.get("trained_state_dict", ckpt["state_dict"]))
        if average is not None and ckpt.get(steps_key, 0) > 0:
            average.module.load_state_dict(ckpt["state_dict"])
            average.n_averaged.fill_(ckpt[steps_key])
        if optimizer is not None:
            optimizer.load_state_dict(ckpt["optimizer"])
            scheduler.load_state_dict(ckpt["scheduler"])
        state.update(ckpt["train_state"])
        _set_rng_state(ckpt["rng"])
        log.info("resuming %s at epoch %d", run, state["epoch"] + 1)

    if ckpt is not None and "history" not in state:  # a checkpoint from before they carried it
        state["history"] = _trim_metrics(run / "metrics.jsonl", state["epoch"])
    if world.main:
        if ckpt is not None:
            _write_metrics(run / "metrics.jsonl", state["history"])
            if state["best"] is not None and state["best"]["epoch"] == state["epoch"]:
                # killed between saving last.pt and its copy best.pt: they are the same state
                with atomic_path(run / "best.pt") as tmp:
                    shutil.copyfile(run / "last.pt", tmp)
        elif aborted:
            log.warning("%s: the previous run here stopped before its first checkpoint; starting afresh", run)
            _clear(aborted)
        atomic_write_text(run / "config.json", json.dumps(cfg.to_dict(), indent=1, sort_keys=True) + "\n")
    events = _Events(run / "tb", t.tensorboard and world.main)
    if world.distributed:
        # each rank its own dropout stream (the weights are rank 0's: DDP broadcasts them)
        torch.manual_seed((t.seed + world.rank * RANK_SEED_STRIDE) % 2 ** 64)
    trainer = distributed.wrap(model, world, device)  # DDP around the model in a distributed world
    train_predictor = predictor if trainer is model else dataclasses.replace(predictor, model=trainer)
    num_batches = math.ceil(len(train_set) / t.batch_size)
    if world.distributed and 0 < len(train_set) % t.batch_size < world.size:
        num_batches -= 1  # a last global batch too small to give every rank a window is left out
    total_steps = max(1, t.epochs * num_batches)
    budget_s = None if t.max_minutes is None else t.max_minutes * 60.0

    def run_share(clock_s: float) -> float:
        """The share of the run done at this step, by steps or by the time budget, whichever ends it
        first: what the cosine lr, teacher forcing and SWA follow."""
        share = state["step"] / total_steps
        return max(share, clock_s / budget_s) if budget_s else share
    log.info("%s: %d parameters, %d training windows (%d batches), %d validation windows, loss %s, on %s, %s",
             cfg.model.name, sum(p.numel() for p in model.parameters()), len(train_set), num_batches,
             len(val_set), loss_spec(cfg.loss), device, "bf16 autocast" if bf16 else "float32")
    if weights is not None:
        log.info("each epoch draws %d windows with replacement, balance %g over %d actions",
                 len(train_set), cfg.data.balance, len(set(map(str, window_actions))))

    def checkpoint_state() -> dict:
        return {"config": cfg.to_dict(),
                "model": {"name": cfg.model.name, "params": dict(cfg.model.params), "num_joints": num_joints,
                          "joint_dim": jd, "src_len": data.src_len, "tgt_len": data.tgt_len, "representation": rep,
                          "xyz_joints": data.xyz_joints if positions else None},
                "state_dict": {k: v.detach().cpu() for k, v in kept_model().state_dict().items()},
                **({} if average is None else
                   {"trained_state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
                    steps_key: int(average.n_averaged)}),
                "normalization": normalizer.state(),
                "kinematics": data.meta["kinematics"],
                "data": {"path": str(data.root), "fps": data.fps, "skeleton": data.skeleton.to_dict(),
                         "src_len": data.src_len, "tgt_len": data.tgt_len,
                         "protocol": (data.protocol or {}).get("name")},
                "optimizer": optimizer.state_dict() if optimizer else {},
                "scheduler": scheduler.state_dict() if scheduler else {},
                "rng": _rng_state(),
                "train_state": {**state, "history": list(state["history"])}}

    stopped = "epochs"
    throughput = 0.0
    start_time = time.perf_counter() - state["elapsed_s"]
    clock = state["elapsed_s"]  # seconds into the run by rank 0's clock (distributed: as of the last step)
    try:
        while state["epoch"] < t.epochs:
            epoch = state["epoch"] + 1
            model.train()
            order = epoch_order(len(train_set), t.seed, epoch, weights)
            augment_rng = np.random.default_rng([t.seed, epoch, 1])  # likewise the augmentation draws
            sums, count, seen = {}, 0, 0
            epoch_start = time.perf_counter()
            bar = tqdm(range(num_batches), desc=f"epoch {epoch}/{t.epochs}", unit="batch",
                       disable=not progress, leave=False)
            batches = iter(torch.utils.data.DataLoader(
                EpochBatches(train_set, order, t.batch_size, num_batches, world.rank, world.size),
                batch_size=None, num_workers=t.workers, pin_memory=device.type == "cuda"))
            out_of_time = False
            for b in bar:
                if not world.distributed:
                    clock = time.perf_counter() - start_time
                src, tgt, global_count = next(batches)  # this rank's share of the global batch b
                src = src.to(device, non_blocking=True).reshape(src.shape[0], src.shape[1], num_joints, 3)
                tgt = tgt.to(device, non_blocking=True).reshape(tgt.shape[0], tgt.shape[1], num_joints, 3)
                src, tgt = augmenter(src, tgt, augment_rng)
                ratio = 0.0
                if getattr(model, "teacher_forcing", False) and t.teacher_forcing_until > 0:
                    ratio = max(0.0, 1.0 - run_share(clock) / t.teacher_forcing_until)
                recon = early = None
                if fit_whole:
                    *early, whole = train_predictor.forward_features(src, autocast_bf16=bf16, full=True)
                    pred = whole[:, observed:]
                    recon = whole[:, :observed] if cfg.loss.observed > 0 else None
                else:
                    pred = train_predictor.forward_features(src, tgt, ratio, autocast_bf16=bf16)
                loss, parts = loss_fn(pred, representations.encode(tgt, rep), representations.encode(src, rep),
                                      recon, early or None)
                # rank 0's clock and any rank's non-finite loss, on every rank (one collective)
                clock, bad = distributed.sync_step(time.perf_counter() - start_time, not bool(torch.isfinite(loss)),
                                                   world, device)
                if bad:
                    stopped = "nan"
                    log.error("epoch %d batch %d: the loss is %s; stopping and keeping the last good "
                              "checkpoint", epoch, b, loss.item() if world.main else "not finite on a rank")
                    break
                if optimizer is not None:
                    if cfg.optim.schedule == "cosine":
                        lr = cosine_lr(cfg.optim.lr, cfg.optim.min_lr, run_share(clock))
                        for group in optimizer.param_groups:
                            group["lr"] = lr
                    optimizer.zero_grad(set_to_none=True)
                    if world.distributed:  # DDP averages over ranks: weight by this rank's share of the batch
                        (loss * (src.shape[0] * world.size / global_count)).backward()
                    else:
                        loss.backward()
                    if cfg.optim.grad_clip > 0:
                        torch.nn.utils.clip_grad_norm_(trainable, cfg.optim.grad_clip)  # before the step
                    optimizer.step()
                    if cfg.optim.schedule != "cosine":  # the cosine lr is set before each step (above)
                        scheduler.step()
                    if steps_key == "ema_steps":
                        average.update_parameters(model)
                    elif steps_key == "swa_steps" and run_share(clock) >= 1.0 - cfg.optim.swa:
                        average.update_parameters(model)
                state["step"] += 1
                for k, v in parts.items():  # kept on the device: no synchronisation per batch
                    sums[k] = sums.get(k, 0.0) + v.detach() * src.shape[0]
                count += src.shape[0]
                seen += src.shape[0]
                bar.set_postfix(loss=f"{float(loss.detach()):.4g}")
                if budget_s is not None and clock >= budget_s:
                    out_of_time = True
                    break
            bar.close()
            del batches  # its workers, if any, end here
            if stopped == "nan":
                break
            names = sorted(sums)
            totals = distributed.sum_over_ranks([float(sums[k]) for k in names] + [count, seen], world, device)
            sums, count, seen = dict(zip(names, totals[:-2])), int(totals[-2]), int(totals[-1])
            train_s = time.perf_counter() - epoch_start
            throughput = seen / max(train_s, 1e-9)  # all ranks' windows
            record = {"epoch": epoch, "step": state["step"], "lr": optimizer.param_groups[0]["lr"] if optimizer else 0.0,
                      "train_loss": sum(sums.values()) / max(count, 1),
                      "train_parts": {k: v / max(count, 1) for k, v in sums.items()},
                      "seconds": train_s, "windows_per_s": throughput, "windows": seen,
                      "precision": "bf16 autocast" if bf16 else "float32"}
            if world.distributed:
                record["processes"] = world.size
            if not world.main:  # rank 0 validates, decides and writes; the others follow its decision
                state["epoch"] = epoch
                stop, = distributed.from_main([0.0], world, device)
                if out_of_time or stop:
                    stopped = "time" if out_of_time else "early_stopping"
                    break
                continue
            if len(val_set):
                record.update(_validation_metrics(val_predictor(), val_set, data, t.eval_batch_size, bf16, loss_fn))
                if steps_key == "swa_steps":
                    record["swa_steps"] = int(average.n_averaged)
                score_now = record[val_key][score_key]
            else:
                score_now = record["train_loss"]
            state["epoch"] = epoch
            state["elapsed_s"] = time.perf_counter() - start_time
            record["elapsed_s"] = state["elapsed_s"]
            improved = state["best"] is None or score_now < state["best"]["score"]
            if improved:
                state["best"] = {"score": score_now, "epoch": epoch, "val_mae": record.get(val_key)}
                state["bad_epochs"] = 0
            else:
                state["bad_epochs"] += 1
            state["history"].append(record)
            payload = checkpoint_state()
            save_checkpoint(payload, run / "last.pt")
            if improved:
                save_checkpoint(payload, run / "best.pt")
            _write_metrics(run / "metrics.jsonl", state["history"])
            events.scalars(record, epoch)
            log.info("epoch %d: train %.4g, val %s, %s@%s %s, %.0f windows/s", epoch, record["train_loss"],
                     f"{record['val_loss']:.4g}" if "val_loss" in record else "-", val_key, score_key,
                     f"{record[val_key][score_key]:.4f}" if val_key in record else "-", throughput)
            patience_spent = state["bad_epochs"] >= t.patience
            distributed.from_main([1.0 if patience_spent else 0.0], world, device)
            if out_of_time:
                stopped = "time"
                break
            if patience_spent:
                stopped = "early_stopping"
                break
    finally:
        events.close()
        distributed.stop(world, failed=sys.exc_info()[1] is not None)
    best = state["best"]
    # doing nothing (repeating the last observed frame) on the same windows: the bar a model must clear
    baseline = _validation_metrics(zero_velocity_predictor(data, rep), val_set, data, t.eval_batch_size)[val_key] \
        if len(val_set) and world.main else None
    return TrainResult(run=run, epochs=state["epoch"], best_mae=best["val_mae"] if best else None,
                       stopped=stopped, windows_per_s=throughput, baseline_mae=baseline,
                       metric="MPJPE" if positions else "MAE", score_key=score_key,
                       actions=scored_actions(val_set, data) if val_key == "val_mae_scored" else [])


def _validation_metrics(predictor: Predictor, dset: WindowDataset, data: PreparedData, batch_size: int,
                        bf16: bool = False, loss_fn: MotionLoss | None = None) -> dict:
    """An epoch's validation entries of metrics.jsonl: "val_mpjpe" for a position model; "val_mae"
    (all windows) and, where the folder names scored actions, "val_mae_scored" for an angle model;
    with `loss_fn`, "val_loss", from the same forward pass over the windows."""
    p = run_model(predictor, dset, batch_size, bf16=bf16, loss_fn=loss_fn)
    out = {} if loss_fn is None else {"val_loss": p.loss}
    if predictor.representation == representations.POSITIONS:
        return {**out, "val_mpjpe": mpjpe_summary(p, dset, data)}
    overall, scored = mae_summary(p, dset, data)
    return {**out, "val_mae": overall, **({"val_mae_scored": scored} if scored is not None else {})}
