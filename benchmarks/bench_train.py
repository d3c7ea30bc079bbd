"""Training throughput, FLOP efficiency and prediction latency on the CMU benchmark, in one run.

    python benchmarks/bench_train.py --data PREPARED_DIR [--json out.json] [--quick] [--threads 2]
        [--shape JOINTS,SRC,TGT[,BATCH] ...]

PREPARED_DIR is a folder made by ``motionpred prepare $MOTIONPRED_DATA/cmu-expmap --out DIR``
(38 joints, 120 observed -> 24 predicted frames at 60 fps). Without --data the script prepares
$MOTIONPRED_DATA/cmu-expmap into a temporary folder; with neither it exits with status 2.

Every training measurement reads the same windows: the first ``NUM_WINDOWS`` training windows in
a fixed shuffled order (numpy seed ``WINDOW_SEED``), gathered into memory once, so that data
loading is left out of every timing (fairmotion's and motionpred's alike). Batch k of size B is
windows k*B .. k*B + B - 1 of that list, wrapping around.

What is measured (results on stdout as Markdown tables, progress on stderr, all in --json):

1. matmul: the machine's rate for a 2048 x 2048 @ 2048 x 2048 matmul in float32 and bfloat16
   (warm-up, then the best of several calls), in TFLOP/s at ``torch.set_num_threads(threads)``.
2. seq2seq, hidden 1024, batch 64 (fairmotion's defaults):
   (a) fairmotion 0.0.4's own training step, as in fairmotion/tasks/motion_prediction/training.py:
       the model of ``utils.prepare_model`` (which casts it to float64), ``init_weights()``,
       anomaly detection on, ``utils.prepare_optimizer(model, "sgd", None)`` (SGD, lr 0.1, with
       its gradient clipping after the step), nn.MSELoss, inputs z-normalised by its formula
       ``(x - mean) / (std + eps)`` (mean and std over the benchmark windows' observed frames)
       and in float64 as its Dataset yields them. Teacher forcing as in its first epoch,
       ``clip(1 - 2 * epoch / epochs)`` = 1.0, and once at 0.5. fairmotion 0.0.4's Seq2Seq.forward
       passes the encoder outputs to LSTMDecoder.forward, which has no such parameter (a
       TypeError; later fairmotion added ``encoder_outputs=None`` to the decoder); the benchmark
       wraps the model in `FairmotionSeq2Seq`, which makes the same two calls without that
       argument. site-packages is left as it is.
   (b) motionpred's training step for ``seq2seq`` (hidden 1024, batch 64, float32, Adam as
       motionpred's default config) on the same windows at the same teacher-forcing ratios: the
       calls of motionpred.train.train in its order (forward_features, MotionLoss("mse"), finite
       check, zero_grad, backward, clip_grad_norm_(1.0), optimizer and scheduler step).
   windows/s of both and their ratio.
3. every registered model but zero_velocity at its default config (st_attention: the paper's
   size), batch 128 (64 for the LSTM models seq2seq and rnn), float32 and bf16 autocast:
   windows/s of motionpred's training step (teacher-forcing models at ratio 0.0, the
   free-running decoder that motionpred's schedule reaches halfway through training), training
   FLOPs per window, the achieved TFLOP/s and its share of the matmul rate of that dtype.
   Training FLOPs = 3 x `models.flops_per_window` (forward once, backward about twice the
   forward's work: an estimate, not a count). st_attention also with ``attention_dropout=None``
   (the paper's code: dropout on the attention probabilities too, which keeps the attention off
   PyTorch's fused CPU kernel) and with ``dropout=0.0`` (no dropout anywhere); mlp also through
   its plain module (``fast_path = False``: `MLP.reference_forward`, the same function without
   the (N, B*D) layout). Each ``--shape JOINTS,SRC,TGT[,BATCH]`` adds these rows at another
   shape (e.g. ``25,50,25,256``: the 3D-position benchmarks' 25 joints x 3, 50 -> 25 frames, at
   batch 256), on the same windows cut to it: of each window's SRC + TGT frames (observed then
   predicted) the last SRC + TGT, of its joints the first JOINTS, with the matching entries of
   the normalisation. FLOPs per window are counted by `models.flops_per_window` at every shape
   alike; the values are real axis-angle windows either way (the speed does not depend on
   them). The configurations are timed in turns, one step of each per turn (`time_in_turns`),
   so that the machine's drifting speed meets all of them alike.
4. latency of one window, batch 1, through `Predictor.predict` (eval mode, no_grad) on a
   (1, 120, 38, 3) input, in float32, under bf16 autocast, and with the weights cast to bf16 once
   (`Predictor.inference_copy`): median and 90th percentile over >= 50 calls after warm-up.

bfloat16 is measured only where the CPU multiplies bf16 matrices (`machine.native_bf16`: AVX-512
or AMX on x86): on an AVX2-only CPU torch's fallback bf16 product is hundreds of times slower than
float32's (and has no bf16 LSTM), training runs in float32 there, and the report says so.

Steps: warm-up 2, then at least 5 timed steps and at least 10 s (at most 200). fairmotion's steps
take seconds each: warm-up 1, then 3 to 10 timed steps, until 60 s; at ratio 0.5 (model already
warm) 2 to 3 steps, until 20 s. ``--quick`` takes 1 warm-up and 2 timed steps (fairmotion: one
step, ratio 0.5 left out) and 5 latency calls; it only shows that the script runs, its numbers are
not representative. ``--only`` and ``--models`` run a part of it.

Run it on an otherwise idle machine: when other processes hold the cores, torch's OpenMP threads
wait on each other and the numbers fall far below the machine's (a warning says so when the
load average is high at the start).
"""

from __future__ import annotations

import argparse
import datetime
import functools
import importlib.metadata
import inspect
import json
import os
import platform
import random
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from motionpred._io import atomic_write_text
from motionpred import models, representations
from motionpred.config import Config
from motionpred.dataset import PreparedData, WindowDataset, prepare
from motionpred.errors import MotionpredError
from motionpred.losses import MotionLoss, parse_loss
from motionpred.machine import bf16_fallback_reason, cpu_model, native_bf16
from motionpred.predict import Predictor
from motionpred.tables import markdown_table
from motionpred.train import make_optimizer

MATMUL_SIZE = 2048  # n of the n x n @ n x n matmul that sets the machine's rate
WINDOW_SEED = 0  # numpy seed of the shuffled order of training windows
MODEL_SEED = 0  # torch seed before every model is built and trained
NUM_WINDOWS = 1024  # training windows gathered once and shared by every measurement
BATCH = 128  # training batch of section 3
LSTM_BATCH = 64  # training batch of the LSTM models (fairmotion's default --batch-size)
LSTM_MODELS = ("seq2seq", "rnn")
SEQ2SEQ_HIDDEN = 1024  # fairmotion's default --hidden-dim
FAIRMOTION_EPOCHS = 200  # fairmotion's default --epochs: its teacher-forcing ratio depends on it
HALF_RATIO = 0.5  # the second teacher-forcing ratio of section 2
TRAIN_FLOP_FACTOR = 3  # a training step ~ forward + backward (twice the forward's work)
LATENCY_CALLS = 50  # at least this many timed prediction calls per model
LATENCY_MIN_S = 2.0  # ... and at least this long
LATENCY_WARMUP = 5
EXCLUDED = ("zero_velocity",)  # nothing to train
BUSY_LOAD = 0.5  # a 1-minute load average above this at start means the CPUs are shared

# the targets, and which result each is checked against
TARGET_SEQ2SEQ_SPEEDUP = 4.0  # motionpred seq2seq windows/s / fairmotion's, teacher forcing 1.0
TARGET_ST_FLOAT32 = 60.0  # st_attention (paper size) training windows/s, float32
TARGET_ST_BF16 = 150.0  # ... with bf16 autocast
TARGET_ST_LATENCY_MS = 5.0  # st_attention median latency of one window
# the 3D benchmark's models (issue 11): training FLOP/s over the matmul rate of its dtype, every shape
TARGET_MATMUL_SHARE = 0.40
SHARE_MODELS = ("mlp", "gcn")


@functools.cache
def cpu_bf16() -> bool:
    """Whether this CPU has bf16 matrix products (`machine.native_bf16`), asked once: bf16 rows
    only where it has (AVX-512 or AMX); elsewhere torch's fallback is hundreds of times slower
    than float32, has no bf16 LSTM, and training runs in float32."""
    return native_bf16(torch.device("cpu"))


def dtypes() -> list[tuple[str, bool]]:
    """The training rows' dtypes: (name, bf16 autocast)."""
    return [("float32", False)] + ([("bfloat16", True)] if cpu_bf16() else [])


@dataclass
class StepBudget:
    warmup: int  # untimed steps first
    min_steps: int  # timed steps at least
    min_seconds: float  # and timed seconds at least (until max_steps)
    max_steps: int

    @classmethod
    def full(cls) -> "StepBudget":
        return cls(warmup=2, min_steps=5, min_seconds=10.0, max_steps=200)

    @classmethod
    def quick(cls) -> "StepBudget":
        return cls(warmup=1, min_steps=2, min_seconds=0.0, max_steps=2)


@dataclass
class Budgets:
    models: StepBudget  # sections 2b and 3
    fairmotion: StepBudget  # section 2a, teacher forcing 1.0
    fairmotion_half: StepBudget | None  # section 2a at HALF_RATIO; None: not measured
    matmul_warmup: int
    matmul_repeats: int
    latency_calls: int
    latency_min_s: float

    @classmethod
    def choose(cls, quick: bool) -> "Budgets":
        if quick:
            # fairmotion: one untimed-warm-up-free step, which includes its first-call costs
            return cls(StepBudget.quick(), StepBudget(0, 1, 0.0, 1), None, 1, 2, 5, 0.0)
        # a fairmotion step (float64, anomaly detection) takes seconds: up to 10 steps in about a
        # minute, at least 3 however slow; at 0.5 the model is already warm
        return cls(StepBudget.full(), StepBudget(1, 3, 60.0, 10), StepBudget(0, 2, 20.0, 3),
                   2, 5, LATENCY_CALLS, LATENCY_MIN_S)


def progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------------------
# the machine

def cpu_flags() -> list[str]:
    """The bf16-related CPU flags (they decide whether bf16 matmuls are fast)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return sorted(f for f in line.split(":", 1)[1].split() if "bf16" in f or f.startswith("amx"))
    except OSError:
        pass
    return []


def package_version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def machine_info(threads: int) -> dict:
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "bf16_flags": cpu_flags(),
            "bf16": "native" if cpu_bf16() else bf16_fallback_reason(torch.device("cpu")),
            "threads": threads, "torch": torch.__version__, "numpy": np.__version__,
            "fairmotion": package_version("fairmotion"), "python": platform.python_version(),
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "load_average_at_start": list(os.getloadavg())}


def matmul_tflops(dtype: torch.dtype, warmup: int, repeats: int) -> float:
    """Best-of-`repeats` rate of one MATMUL_SIZE^3 matmul (2 n^3 FLOPs), TFLOP/s."""
    n = MATMUL_SIZE
    generator = torch.Generator().manual_seed(0)
    a = torch.randn(n, n, generator=generator).to(dtype)
    b = torch.randn(n, n, generator=generator).to(dtype)
    for _ in range(warmup):
        torch.mm(a, b)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        torch.mm(a, b)
        best = min(best, time.perf_counter() - start)
    return 2 * n ** 3 / best / 1e12


# ------------------------------------------------------------------------------------------------
# data

@dataclass
class Windows:
    """The benchmark's training windows, raw axis-angle radians, float32."""

    src: torch.Tensor  # (N, S, J*3)
    tgt: torch.Tensor  # (N, T, J*3)
    train_total: int  # training windows in the prepared folder (stride 1)

    def positions(self, step: int, batch: int) -> torch.Tensor:
        """Indices of batch `step` of size `batch`, wrapping around the N windows."""
        return (step * batch + torch.arange(batch)) % len(self.src)


@dataclass(frozen=True)
class Shape:
    """A model shape of section 3: joints (x 3 axis-angle values), observed and predicted frames."""

    num_joints: int
    src_len: int
    tgt_len: int
    batch: int | None = None  # section 3's batch (LSTM models too); None: BATCH / LSTM_BATCH

    @classmethod
    def of(cls, data: PreparedData) -> "Shape":
        return cls(data.num_joints, data.src_len, data.tgt_len)

    def suffix(self) -> str:
        return f" [{self.num_joints} joints, {self.src_len} -> {self.tgt_len}]"

    def as_dict(self) -> dict:
        return {"num_joints": self.num_joints, "src_len": self.src_len, "tgt_len": self.tgt_len,
                "features": 3 * self.num_joints}


def parse_shape(text: str) -> Shape:
    """'JOINTS,SRC,TGT' or 'JOINTS,SRC,TGT,BATCH' -> Shape; argparse.ArgumentTypeError otherwise."""
    parts = text.split(",")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        values = []
    if len(values) not in (3, 4) or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected JOINTS,SRC,TGT[,BATCH] as positive integers, got {text!r}")
    return Shape(*values)


def cut_windows(windows: Windows, shape: Shape) -> Windows:
    """The windows cut to `shape`: of each window's S + T frames the last src_len + tgt_len, of
    its joints the first num_joints (see the module docstring)."""
    frames = torch.cat([windows.src, windows.tgt], dim=1)  # (N, S + T, J*3)
    length = shape.src_len + shape.tgt_len
    width = 3 * shape.num_joints
    if length > frames.shape[1] or width > frames.shape[2]:
        raise MotionpredError(f"--shape {shape.num_joints},{shape.src_len},{shape.tgt_len}: the windows "
                              f"have {frames.shape[2] // 3} joints and {frames.shape[1]} frames, "
                              f"need {shape.num_joints} and {length}")
    frames = frames[:, -length:, :width]  # (N, S' + T', J'*3)
    return Windows(src=frames[:, :shape.src_len].contiguous(), tgt=frames[:, shape.src_len:].contiguous(),
                   train_total=windows.train_total)


def load_windows(data: PreparedData, count: int) -> Windows:
    train_set = WindowDataset(data, "train")
    if len(train_set) == 0:
        raise MotionpredError(f"{data.root}: no training windows")
    order = np.random.default_rng(WINDOW_SEED).permutation(len(train_set))[:count]
    src, tgt = train_set.batch(order)
    return Windows(src=src.contiguous(), tgt=tgt.contiguous(), train_total=len(train_set))


def resolve_data(arg: Path | None, tmp: Path) -> Path | None:
    """The prepared folder: --data, else $MOTIONPRED_DATA/cmu-expmap prepared into `tmp`."""
    if arg is not None:
        return arg
    root = os.environ.get("MOTIONPRED_DATA")
    source = Path(root) / "cmu-expmap" if root else None
    if source is None or not (source / "train").is_dir():
        return None
    progress(f"preparing {source} into {tmp / 'cmu'}")
    prepare([source], tmp / "cmu", progress=False)
    return tmp / "cmu"


# ------------------------------------------------------------------------------------------------
# timing

@dataclass
class Timing:
    steps: int
    seconds: float
    batch: int

    @property
    def windows_per_s(self) -> float:
        return self.steps * self.batch / self.seconds


def time_steps(step: Callable[[int], None], budget: StepBudget, batch: int, label: str) -> Timing:
    """Run `step(k)` budget.warmup times untimed, then time at least min_steps and min_seconds."""
    return time_in_turns([(label, step, batch)], budget)[0]


def time_in_turns(steps: list[tuple[str, Callable[[int], None], int]],
                  budget: StepBudget) -> list[Timing]:
    """Time several (label, step, batch) in turns: each warmed up first, then one step of each per
    turn, until each has budget.min_steps timed steps and budget.min_seconds of timed time (or
    budget.max_steps). This machine's speed drifts by up to about 25 % within minutes; in turns
    every configuration meets the same drift, so the rows compare with each other."""
    for _, step, _ in steps:
        for k in range(budget.warmup):
            step(k)
    done = [0] * len(steps)
    seconds = [0.0] * len(steps)

    def finished(i: int) -> bool:
        return done[i] >= budget.min_steps and (seconds[i] >= budget.min_seconds
                                                or done[i] >= budget.max_steps)

    while not all(finished(i) for i in range(len(steps))):
        for i, (_, step, _) in enumerate(steps):
            if finished(i):
                continue
            start = time.perf_counter()
            step(budget.warmup + done[i])
            seconds[i] += time.perf_counter() - start
            done[i] += 1
    timings = []
    for (label, _, batch), count, total in zip(steps, done, seconds):
        timings.append(Timing(count, total, batch))
        progress(f"  {label}: {count} steps of {batch} in {total:.1f} s, "
                 f"{timings[-1].windows_per_s:.1f} windows/s")
    return timings


# ------------------------------------------------------------------------------------------------
# motionpred

def make_predictor(data: PreparedData, name: str, hparams: dict, shape: Shape | None = None,
                   attributes: dict | None = None) -> Predictor:
    """The model at `shape` (default: the data's), with `attributes` set on it (e.g. mlp's
    fast_path), and the data's normalisation of the joints it sees."""
    shape = shape or Shape.of(data)
    torch.manual_seed(MODEL_SEED)
    model = models.build(name, shape.num_joints, representations.joint_dim("aa"), shape.src_len,
                         shape.tgt_len, **hparams)
    for key, value in (attributes or {}).items():
        setattr(model, key, value)
    width = 3 * shape.num_joints
    normalizer = representations.Normalizer(data.mean[:width], data.std[:width])
    # the skeleton is the data's whole one: the training step and forward_features never read it
    return Predictor(model=model, representation="aa", normalizer=normalizer,
                     num_joints=shape.num_joints, src_len=shape.src_len, tgt_len=shape.tgt_len,
                     fps=data.fps, skeleton=data.skeleton, name=name)


def motionpred_step_fn(data: PreparedData, predictor: Predictor, windows: Windows, batch: int,
                       ratio: float, bf16: bool) -> Callable[[int], None]:
    """One training step of motionpred.train.train, on batch k of the benchmark windows."""
    cfg = Config()  # motionpred's defaults: Adam, lr 1e-3, grad_clip 1.0, loss mse
    model = predictor.model
    model.train()
    trainable = [p for p in model.parameters() if p.requires_grad]
    optimizer, scheduler = make_optimizer(cfg, trainable)
    joints = predictor.num_joints
    loss_fn = MotionLoss(parse_loss("mse"), data.meta["kinematics"], "aa", joints)

    def step(k: int) -> None:
        idx = windows.positions(k, batch)
        src = windows.src[idx].reshape(batch, -1, joints, 3)  # (B, S, J, 3)
        tgt = windows.tgt[idx].reshape(batch, -1, joints, 3)  # (B, T, J, 3)
        pred = predictor.forward_features(src, tgt, ratio, autocast_bf16=bf16)  # (B, T, D)
        loss, _ = loss_fn(pred, representations.encode(tgt, "aa"), representations.encode(src, "aa"))
        if not torch.isfinite(loss):
            raise RuntimeError(f"{predictor.name}: the loss is {loss.item()} at step {k}")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(trainable, cfg.optim.grad_clip)
        optimizer.step()
        scheduler.step()

    return step


# ------------------------------------------------------------------------------------------------
# fairmotion

class FairmotionSeq2Seq(nn.Module):
    """fairmotion 0.0.4's Seq2Seq with the call that its decoder accepts.

    Its Seq2Seq.forward calls ``decoder(tgt, hidden, cell, encoder_outputs, max_len, ratio)``, but
    its LSTMDecoder.forward is ``(tgt, hidden, cell, max_len, teacher_forcing_ratio)`` (TypeError:
    7 positional arguments for 6). The LSTM decoder never reads the encoder outputs, so they are
    left out; everything else runs fairmotion's own encoder and decoder modules.
    """

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, src: torch.Tensor, tgt: torch.Tensor, max_len: int | None = None,
                teacher_forcing_ratio: float = 0.5) -> torch.Tensor:
        hidden, cell, _ = self.model.encoder(src)  # (1, B, H) each
        return self.model.decoder(tgt, hidden, cell, max_len=max_len,
                                  teacher_forcing_ratio=teacher_forcing_ratio)  # (B, T, D)


def fairmotion_needs_fix() -> bool:
    """True when fairmotion's LSTMDecoder.forward has no encoder_outputs parameter (0.0.4)."""
    from fairmotion.models import decoders

    return "encoder_outputs" not in inspect.signature(decoders.LSTMDecoder.forward).parameters


def fairmotion_first_epoch_ratio() -> float:
    """fairmotion's teacher-forcing ratio at epoch 0: clip(1 - 2 * epoch / epochs, 0, 1)."""
    epoch = 0
    return float(np.clip(1 - 2 * epoch / FAIRMOTION_EPOCHS, a_min=0, a_max=1))


def measure_fairmotion(windows: Windows, ratios: list[tuple[float, StepBudget]]
                       ) -> tuple[list[dict], str]:
    """fairmotion's training step (training.py's inner loop) at each (ratio, budget)."""
    from fairmotion.tasks.motion_prediction import utils as fm_utils
    from fairmotion.utils import constants as fm_constants

    features = windows.src.shape[-1]
    # its Dataset: mean and std of the training src windows over (windows, frames); each item
    # (x - mean) / (std + eps), through torch.Tensor (float32) and then .double()
    src64 = windows.src.double().numpy()
    mean, std = src64.mean(axis=(0, 1)), src64.std(axis=(0, 1))
    src_all = torch.Tensor((src64 - mean) / (std + fm_constants.EPSILON)).double()  # (N, S, D)
    tgt_all = torch.Tensor((windows.tgt.double().numpy() - mean)
                           / (std + fm_constants.EPSILON)).double()  # (N, T, D)

    torch.manual_seed(MODEL_SEED)
    random.seed(MODEL_SEED)  # its decoder draws teacher forcing from Python's random
    inner = fm_utils.prepare_model(input_dim=features, hidden_dim=SEQ2SEQ_HIDDEN, device="cpu",
                                   num_layers=1, architecture="seq2seq")  # .double() inside
    fixed = fairmotion_needs_fix()
    model = FairmotionSeq2Seq(inner) if fixed else inner
    fix_note = ("Seq2Seq.forward wrapped: fairmotion's decoder is called without the encoder "
                "outputs it does not accept" if fixed else "none needed")
    criterion = nn.MSELoss()
    inner.init_weights()
    results = []
    torch.autograd.set_detect_anomaly(True)
    try:
        opt = fm_utils.prepare_optimizer(inner, "sgd", None)  # training.py: --lr default None
        model.train()
        for ratio, budget in ratios:
            def step(k: int, ratio: float = ratio) -> None:
                idx = windows.positions(k, LSTM_BATCH)
                src_seqs, tgt_seqs = src_all[idx], tgt_all[idx]
                opt.optimizer.zero_grad()
                outputs = model(src_seqs, tgt_seqs, teacher_forcing_ratio=ratio)
                outputs = outputs.double()
                loss = criterion(outputs, fm_utils.prepare_tgt_seqs("seq2seq", src_seqs, tgt_seqs))
                loss.backward()
                opt.step()
                loss.item()  # its loop accumulates epoch_loss += loss.item()

            timing = time_steps(step, budget, LSTM_BATCH, f"fairmotion seq2seq, ratio {ratio:g}")
            results.append({"implementation": "fairmotion 0.0.4", "teacher_forcing_ratio": ratio,
                            "dtype": str(next(inner.parameters()).dtype).replace("torch.", ""),
                            "anomaly_detection": True, "optimizer": "SGD lr 0.1",
                            **asdict(timing), "windows_per_s": timing.windows_per_s})
    finally:
        torch.autograd.set_detect_anomaly(False)
    return results, fix_note


# ------------------------------------------------------------------------------------------------
# the sections

def section_seq2seq(data: PreparedData, windows: Windows, budgets: Budgets) -> dict:
    ratio = fairmotion_first_epoch_ratio()
    fm_ratios = [(ratio, budgets.fairmotion)]
    if budgets.fairmotion_half is not None:
        fm_ratios.append((HALF_RATIO, budgets.fairmotion_half))
    result: dict = {"hidden": SEQ2SEQ_HIDDEN, "batch": LSTM_BATCH, "fairmotion": [],
                    "motionpred": [], "speedup": {}}
    if package_version("fairmotion") is None:
        progress("fairmotion is not installed: section 2a left out")
        result["fairmotion_fix"] = "fairmotion not installed"
    else:
        progress("seq2seq: fairmotion's training step (float64, anomaly detection on)")
        result["fairmotion"], result["fairmotion_fix"] = measure_fairmotion(windows, fm_ratios)
    progress("seq2seq: motionpred's training step (float32, Adam)")
    for r, _ in fm_ratios:
        predictor = make_predictor(data, "seq2seq", {"hidden": SEQ2SEQ_HIDDEN})
        step = motionpred_step_fn(data, predictor, windows, LSTM_BATCH, r, bf16=False)
        timing = time_steps(step, budgets.models, LSTM_BATCH, f"motionpred seq2seq, ratio {r:g}")
        result["motionpred"].append({"implementation": "motionpred", "teacher_forcing_ratio": r,
                                     "dtype": "float32", "anomaly_detection": False,
                                     "optimizer": "Adam lr 1e-3", **asdict(timing),
                                     "windows_per_s": timing.windows_per_s})
    for fm in result["fairmotion"]:
        for mp in result["motionpred"]:
            if mp["teacher_forcing_ratio"] == fm["teacher_forcing_ratio"]:
                result["speedup"][f"{fm['teacher_forcing_ratio']:g}"] = (
                    mp["windows_per_s"] / fm["windows_per_s"])
    return result


def training_configs(selected: list[str] | None) -> list[tuple[str, str, dict, dict]]:
    """(row label, model name, hparams, attributes set on the model) of section 3."""
    rows = []
    for name in models.names():
        if name in EXCLUDED or (selected is not None and name not in selected):
            continue
        rows.append((name, name, {}, {}))
        if name == "st_attention":
            rows.append(("st_attention (attention_dropout=None, the paper's code)", name,
                         {"attention_dropout": None}, {}))
            rows.append(("st_attention (dropout=0.0)", name, {"dropout": 0.0}, {}))
        if name == "mlp":
            rows.append(("mlp (fast_path=False, the plain module)", name, {}, {"fast_path": False}))
    return rows


def section_training(data: PreparedData, shapes: list[tuple[Shape, Windows]], budgets: Budgets,
                     matmul: dict, selected: list[str] | None) -> list[dict]:
    """Every configuration in both dtypes at every shape (the data's first), timed in turns
    (time_in_turns)."""
    configs = []  # (row, step); the row is completed with the timing
    for index, (shape, windows) in enumerate(shapes):
        for label, name, hparams, attributes in training_configs(selected):
            if index > 0:  # the data's own shape keeps the plain labels
                label += shape.suffix()
            batch = shape.batch or (LSTM_BATCH if name in LSTM_MODELS else BATCH)
            flops = models.flops_per_window(make_predictor(data, name, hparams, shape, attributes).model)
            for dtype, bf16 in dtypes():
                predictor = make_predictor(data, name, hparams, shape, attributes)
                if not any(p.requires_grad for p in predictor.model.parameters()):
                    progress(f"  {label}: no trainable parameters, left out")
                    break
                step = motionpred_step_fn(data, predictor, windows, batch, 0.0, bf16)
                configs.append(({"model": label, "name": name, "hparams": hparams,
                                 "attributes": attributes, "shape": shape.as_dict(), "dtype": dtype,
                                 "forward_flops_per_window": flops,
                                 "train_flops_per_window": TRAIN_FLOP_FACTOR * flops},
                                (f"{label}, {dtype}", step, batch)))
    timings = time_in_turns([timed for _, timed in configs], budgets.models)
    rows = []
    for (row, _), timing in zip(configs, timings):
        achieved = row["train_flops_per_window"] * timing.windows_per_s / 1e12
        peak = matmul.get(f"{row['dtype']}_tflops")
        rows.append({**row, **asdict(timing), "windows_per_s": timing.windows_per_s,
                     "achieved_tflops": achieved,
                     "share_of_matmul": achieved / peak if peak else None})
    return rows


def section_latency(data: PreparedData, windows: Windows, budgets: Budgets,
                    selected: list[str] | None) -> list[dict]:
    src = windows.src[:1].reshape(1, data.src_len, data.num_joints, 3)  # (1, S, J, 3)
    rows = []
    for name in models.names():
        if selected is not None and name not in selected:
            continue
        predictor = make_predictor(data, name, {})
        has_weights = any(True for _ in predictor.model.parameters())
        modes = [("float32", predictor, False)] + ([("bfloat16", predictor, True)] if cpu_bf16() else [])
        if has_weights and cpu_bf16():  # Predictor.inference_copy: weights cast to bf16 once, no autocast
            modes.append(("bfloat16 weights", predictor.inference_copy(torch.bfloat16), False))
        for dtype, runner, bf16 in modes:
            try:
                for _ in range(LATENCY_WARMUP):
                    runner.predict(src, autocast_bf16=bf16)
            except RuntimeError as err:  # a kernel without a bf16 CPU implementation
                progress(f"  {name} {dtype}: not available ({str(err).splitlines()[0]})")
                continue
            times = []
            start = time.perf_counter()
            while len(times) < budgets.latency_calls or time.perf_counter() - start < budgets.latency_min_s:
                t0 = time.perf_counter()
                runner.predict(src, autocast_bf16=bf16)
                times.append(time.perf_counter() - t0)
            ms = np.asarray(times) * 1e3
            rows.append({"model": name, "dtype": dtype, "calls": len(times),
                         "median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90))})
            progress(f"  {name} {rows[-1]['dtype']}: median {rows[-1]['median_ms']:.2f} ms over {len(times)} calls")
    return rows


def targets(seq2seq: dict | None, training: list[dict] | None, latency: list[dict] | None) -> list[dict]:
    """The targets beside the measurements; met is None where the measurement was not taken."""
    def row(what: str, target: str, value: float | None, met: Callable[[float], bool], unit: str) -> dict:
        return {"target": what, "wanted": target, "measured": value, "unit": unit,
                "met": None if value is None else bool(met(value))}

    def train_rate(dtype: str) -> float | None:
        for r in training or []:
            if r["model"] == "st_attention" and r["dtype"] == dtype:
                return r["windows_per_s"]
        return None

    def matmul_shares() -> list[dict]:
        return [row(f"{r['model']} training, {r['dtype']}: share of its dtype's matmul rate",
                    f">= {100 * TARGET_MATMUL_SHARE:g}%",
                    None if r["share_of_matmul"] is None else 100 * r["share_of_matmul"],
                    lambda v: v >= 100 * TARGET_MATMUL_SHARE, "%")
                for r in training or [] if r["name"] in SHARE_MODELS and not r.get("attributes")]

    speedup = (seq2seq or {}).get("speedup", {}).get(f"{fairmotion_first_epoch_ratio():g}")
    def st_latency(dtype: str) -> float | None:
        return next((r["median_ms"] for r in latency or []
                     if r["model"] == "st_attention" and r["dtype"] == dtype), None)

    return [
        row("seq2seq training: motionpred / fairmotion (teacher forcing 1.0)",
            f">= {TARGET_SEQ2SEQ_SPEEDUP:g}x", speedup, lambda v: v >= TARGET_SEQ2SEQ_SPEEDUP, "x"),
        row("st_attention (paper size) training, float32", f">= {TARGET_ST_FLOAT32:g} windows/s",
            train_rate("float32"), lambda v: v >= TARGET_ST_FLOAT32, "windows/s"),
        row("st_attention (paper size) training, bf16 autocast", f">= {TARGET_ST_BF16:g} windows/s",
            train_rate("bfloat16"), lambda v: v >= TARGET_ST_BF16, "windows/s"),
        row("st_attention latency, one window (median), float32", f"<= {TARGET_ST_LATENCY_MS:g} ms",
            st_latency("float32"), lambda v: v <= TARGET_ST_LATENCY_MS, "ms"),
        row("st_attention latency, one window (median), bf16 autocast", f"<= {TARGET_ST_LATENCY_MS:g} ms",
            st_latency("bfloat16"), lambda v: v <= TARGET_ST_LATENCY_MS, "ms"),
        row("st_attention latency, one window (median), bf16 weights (Predictor.inference_copy)",
            f"<= {TARGET_ST_LATENCY_MS:g} ms", st_latency("bfloat16 weights"),
            lambda v: v <= TARGET_ST_LATENCY_MS, "ms"),
        *matmul_shares(),
    ]


# ------------------------------------------------------------------------------------------------
# Markdown

def report(result: dict) -> str:
    m, d = result["machine"], result["data"]
    out = [f"# Training benchmark{' (--quick: not representative)' if result['settings']['quick'] else ''}",
           "",
           f"{m['cpu']}, {m['cores']} cores, {m['threads']} threads, torch {m['torch']}, "
           f"fairmotion {m['fairmotion']}, {m['date']}; load average at start "
           f"{', '.join(f'{x:.2f}' for x in m['load_average_at_start'])}",
           f"data: {d['path']} ({d['num_joints']} joints, {d['src_len']} -> {d['tgt_len']} frames at "
           f"{d['fps']:g} fps); {d['windows']} of {d['train_windows']} training windows "
           f"(shuffled with seed {WINDOW_SEED})", ""]
    if "matmul" in result:
        mm = result["matmul"]
        out += [f"## Matmul rate ({MATMUL_SIZE}x{MATMUL_SIZE} @ {MATMUL_SIZE}x{MATMUL_SIZE}, "
                f"best of {result['settings']['matmul_repeats']})", "",
                markdown_table(["dtype", "TFLOP/s"], [[k, f"{mm[f'{k}_tflops']:.3f}"] for k in ("float32", "bfloat16")
                                                      if f"{k}_tflops" in mm]), ""]
        if not mm.get("bfloat16_tflops"):
            out += [f"bfloat16 left out everywhere: {m.get('bf16', 'this CPU has no bf16 matrix products')}.", ""]
    if "seq2seq" in result:
        s = result["seq2seq"]
        rows = [[r["implementation"], f"{r['teacher_forcing_ratio']:g}", r["dtype"],
                 "on" if r["anomaly_detection"] else "off", r["optimizer"], str(r["steps"]),
                 f"{r['seconds']:.1f}", f"{r['windows_per_s']:.1f}"]
                for r in s["fairmotion"] + s["motionpred"]]
        out += [f"## seq2seq training (hidden {s['hidden']}, batch {s['batch']})", "",
                markdown_table(["implementation", "teacher forcing", "dtype", "anomaly detection", "optimizer",
                       "timed steps", "seconds", "windows/s"], rows), "",
                f"fairmotion signature fix: {s['fairmotion_fix']}", ""]
        for ratio, value in s["speedup"].items():
            out.append(f"- motionpred / fairmotion at teacher forcing {ratio}: {value:.2f}x")
        out.append("")
    if "training" in result:
        rows = [[r["model"], r["dtype"], str(r["batch"]), str(r["steps"]), f"{r['windows_per_s']:.1f}",
                 f"{r['train_flops_per_window'] / 1e9:.3f}", f"{r['achieved_tflops']:.4f}",
                 "-" if r["share_of_matmul"] is None else f"{100 * r['share_of_matmul']:.1f}%"]
                for r in result["training"]]
        out += ["## Training throughput (default configs; teacher-forcing models at ratio 0)", "",
                markdown_table(["model", "dtype", "batch", "timed steps", "windows/s",
                       "train GFLOP/window (3x forward)", "TFLOP/s", "of matmul rate"], rows), "",
                "Training FLOPs are 3x the counted forward FLOPs (backward ~ 2x forward), an estimate; "
                "elementwise work is not counted. The share compares with the matmul rate of the same dtype.",
                ""]
    if "latency" in result:
        rows = [[r["model"], r["dtype"], str(r["calls"]), f"{r['median_ms']:.2f}", f"{r['p90_ms']:.2f}"]
                for r in result["latency"]]
        out += ["## Prediction latency (one window, batch 1, eval, no_grad)", "",
                markdown_table(["model", "dtype", "calls", "median ms", "p90 ms"], rows), ""]
    rows = [[t["target"], t["wanted"], "-" if t["measured"] is None
             else f"{t['measured']:.2f}{t['unit'] if t['unit'] in ('x', '%') else ' ' + t['unit']}",
             {True: "yes", False: "no", None: "n/a"}[t["met"]]] for t in result["targets"]]
    out += ["## Targets", "", markdown_table(["target", "wanted", "measured", "met"], rows)]
    return "\n".join(out)


# ------------------------------------------------------------------------------------------------

SECTIONS = ("matmul", "seq2seq", "training", "latency")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="a prepared CMU folder (default: prepare "
                        "$MOTIONPRED_DATA/cmu-expmap into a temporary folder)")
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--quick", action="store_true",
                        help="1 warm-up + 2 steps everywhere: checks that it runs, numbers not representative")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    parser.add_argument("--shape", type=parse_shape, action="append", default=[],
                        metavar="JOINTS,SRC,TGT[,BATCH]",
                        help="also train at this shape (repeatable), on the windows cut to it; "
                        "e.g. 25,50,25,256 (see the module docstring)")
    parser.add_argument("--only", default=",".join(SECTIONS),
                        help=f"comma-separated sections to run (of {', '.join(SECTIONS)})")
    parser.add_argument("--models", help="comma-separated models for the training and latency "
                        "sections (default: all registered)")
    args = parser.parse_args()
    sections = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        parser.error(f"unknown section(s) {', '.join(unknown)}; known: {', '.join(SECTIONS)}")
    selected = None if args.models is None else [m.strip() for m in args.models.split(",") if m.strip()]
    if selected is not None:
        bad = sorted(set(selected) - set(models.names()))
        if bad:
            parser.error(f"unknown model(s) {', '.join(bad)}; known: {', '.join(models.names())}")
    if args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")

    torch.set_num_threads(args.threads)
    budgets = Budgets.choose(args.quick)
    with tempfile.TemporaryDirectory() as tmp:
        folder = resolve_data(args.data, Path(tmp))
        if folder is None:
            print("no data: pass --data PREPARED_DIR (made by `motionpred prepare "
                  "$MOTIONPRED_DATA/cmu-expmap --out DIR`) or set MOTIONPRED_DATA to a folder that "
                  "holds cmu-expmap/", file=sys.stderr)
            return 2
        try:
            data = PreparedData(folder)
            windows = load_windows(data, NUM_WINDOWS)
            shapes = [(Shape.of(data), windows)] + [(s, cut_windows(windows, s)) for s in args.shape]
        except MotionpredError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        load = os.getloadavg()[0]
        if load > BUSY_LOAD:
            progress(f"warning: load average {load:.2f} at start: other processes share the CPUs, "
                     "and OpenMP threads that wait on each other make every number too low")
        if (data.num_joints, data.src_len, data.tgt_len) != (38, 120, 24):
            progress(f"warning: {folder} has {data.num_joints} joints, {data.src_len} -> "
                     f"{data.tgt_len} frames; the CMU benchmark has 38, 120 -> 24")
        result: dict = {
            "machine": machine_info(args.threads),
            "data": {"path": str(args.data or "$MOTIONPRED_DATA/cmu-expmap (prepared)"),
                     "num_joints": data.num_joints, "src_len": data.src_len, "tgt_len": data.tgt_len,
                     "fps": data.fps, "train_windows": windows.train_total, "windows": len(windows.src),
                     "window_seed": WINDOW_SEED},
            "settings": {"quick": args.quick, "sections": sections, "models": selected,
                         "extra_shapes": [{**s.as_dict(), "batch": s.batch} for s in args.shape],
                         "model_steps": asdict(budgets.models),
                         "fairmotion_steps": asdict(budgets.fairmotion),
                         "fairmotion_half_steps": (None if budgets.fairmotion_half is None
                                                   else asdict(budgets.fairmotion_half)),
                         "matmul_repeats": budgets.matmul_repeats,
                         "latency_calls_min": budgets.latency_calls,
                         "latency_seconds_min": budgets.latency_min_s},
        }
        matmul: dict = {}
        if "matmul" in sections:
            progress("matmul rate")
            matmul = {f"{name}_tflops": matmul_tflops(dtype, budgets.matmul_warmup, budgets.matmul_repeats)
                      for name, dtype in (("float32", torch.float32), ("bfloat16", torch.bfloat16))
                      if dtype == torch.float32 or cpu_bf16()}
            matmul["size"] = MATMUL_SIZE
            result["matmul"] = matmul
        if "seq2seq" in sections:
            result["seq2seq"] = section_seq2seq(data, windows, budgets)
        if "training" in sections:
            progress("training throughput")
            result["training"] = section_training(data, shapes, budgets, matmul, selected)
        if "latency" in sections:
            progress("prediction latency")
            result["latency"] = section_latency(data, windows, budgets, selected)
    result["targets"] = targets(result.get("seq2seq"), result.get("training"), result.get("latency"))
    print(report(result))
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
