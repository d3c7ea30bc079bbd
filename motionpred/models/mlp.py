"""An all-MLP predictor in the style of siMLPe (Guo et al. 2023).

For the last N observed frames x (B, N, D), N = min(input_frames, src_len):

    c = Linear_D(DCT_N · x)                      DCT over time, then features mixed
    c = c + LayerNorm(W_b c + b_b)  (b = 1..num_blocks)   W_b: N x N, mixes time
    y = IDCT_N · Linear_D(c)                     features mixed, back to frames
    out = Linear_{N->T}(y) + x[:, -1]            T frames, offsets from the last observed frame

siMLPe's choices kept: an orthonormal DCT-II over time (a fixed buffer, its inverse the
transpose), blocks that are a Linear over the time axis with LayerNorm over the feature axis
(siMLPe's default "spatial" norm; ``norm_axis="time"`` normalises over the N time coefficients
instead) and a residual, feature-wise Linears in and out, width = D, no dropout, the residual to
the last observed frame, and an output layer initialised to (almost) zero so an untrained model
is the zero-velocity baseline.

siMLPe returns the first T of its N output frames, so it needs T <= N. Here a Linear over time
N -> T ends the model instead, initialised to pick the first min(N, T) frames (frames past N, if
T > N, start at zero offset): at initialisation it is siMLPe's read-out, and any T works.

With D = 72 and the defaults (N = 50, 48 blocks) it has 141,048 parameters (siMLPe: ~0.14 M).

Speed, a training detail: `forward` runs the same function with the activations laid out
(N, B * D), frames as rows, so that each block's time mixing is one (N, N) @ (N, B * D) matmul
rather than a batch of B (N, N) @ (N, D) ones, and the block stack is one autograd node
(motionpred.models.layers.time_mix_stack). `reference_forward` is the plain module's computation,
on (B, N, D) through the TimeMLPBlock modules; the fast path is taken in training, for the
LayerNorm over features without dropout, `reference_forward` otherwise, in eval mode (prediction
and export trace the plain module) or with ``fast_path = False``. Both use the same parameters,
so checkpoints do not depend on it.
"""

import math
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from motionpred.models.base import MotionModel
from motionpred.models.layers import time_mix_stack

NORM_AXES = ("features", "time")


@dataclass
class Config:
    input_frames: int = 50  # N: use the last N observed frames (at most src_len); siMLPe: 50
    num_blocks: int = 48  # MLP blocks over the time axis (siMLPe: 48)
    norm_axis: str = "features"  # LayerNorm over "features" (siMLPe's default) or "time"
    dropout: float = 0.0  # after each block's time Linear (siMLPe: none)

    def __post_init__(self) -> None:
        for name in ("input_frames", "num_blocks"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.norm_axis not in NORM_AXES:
            raise ValueError(f"norm_axis must be one of {NORM_AXES}, got {self.norm_axis!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")


def dct_matrix(n: int) -> torch.Tensor:
    """(n, n) orthonormal DCT-II: row k is the k-th cosine basis sampled at t + 1/2.

    C[k, t] = s_k cos(pi (t + 1/2) k / n), s_0 = sqrt(1/n), s_k = sqrt(2/n); C Cᵀ = I, so the
    inverse (DCT-III) is Cᵀ. Equals scipy.fft.dct(np.eye(n), norm="ortho", axis=0).
    """
    k = torch.arange(n, dtype=torch.float64).unsqueeze(1)  # (n, 1)
    t = torch.arange(n, dtype=torch.float64).unsqueeze(0)  # (1, n)
    basis = torch.cos(math.pi * (t + 0.5) * k / n)  # (n, n)
    scale = torch.full((n, 1), math.sqrt(2.0 / n), dtype=torch.float64)
    scale[0] = math.sqrt(1.0 / n)
    return (scale * basis).float()


class TimeMLPBlock(nn.Module):
    """c + LayerNorm(Dropout(W c + b)) with W (N, N) mixing the time axis of c (B, N, D)."""

    def __init__(self, frames: int, features: int, norm_axis: str, dropout: float):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(frames, frames))
        self.bias = nn.Parameter(torch.zeros(frames, 1))
        # nn.Linear's default (Kaiming-uniform, a = sqrt(5)) for an N -> N map
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        self.norm_over_time = norm_axis == "time"
        self.norm = nn.LayerNorm(frames if self.norm_over_time else features)
        self.dropout = nn.Dropout(dropout)

    def forward(self, c: torch.Tensor) -> torch.Tensor:
        """c (B, N, D) -> (B, N, D)."""
        mixed = self.dropout(torch.matmul(self.weight, c) + self.bias)  # (B, N, D)
        if self.norm_over_time:
            mixed = self.norm(mixed.transpose(1, 2)).transpose(1, 2)  # (B, D, N) -> (B, N, D)
        else:
            mixed = self.norm(mixed)  # (B, N, D)
        return c + mixed


class MLP(MotionModel):
    """siMLPe-style DCT + time-mixing MLP; see the module docstring.

    forward(src (B, S, D)) -> (B, T, D).
    """

    config_type: ClassVar[type] = Config
    teacher_forcing: ClassVar[bool] = False
    fast_path: bool = True  # forward through the (N, B * D) layout where it applies; not saved

    def __init__(self, num_joints: int, joint_dim: int, src_len: int, tgt_len: int, **hparams):
        super().__init__(num_joints, joint_dim, src_len, tgt_len, **hparams)
        cfg = self.config
        self.frames = frames = min(cfg.input_frames, src_len)
        features = self.features
        # a constant of the config, rebuilt on load: not part of the state_dict
        self.register_buffer("dct", dct_matrix(frames), persistent=False)
        self.feature_in = nn.Linear(features, features)
        self.blocks = nn.Sequential(*(TimeMLPBlock(frames, features, cfg.norm_axis, cfg.dropout)
                                      for _ in range(cfg.num_blocks)))
        self.feature_out = nn.Linear(features, features)
        # zero output: the untrained model is the zero-velocity baseline (siMLPe uses a
        # Xavier init with gain 1e-8, which is the same thing in practice)
        nn.init.zeros_(self.feature_out.weight)
        nn.init.zeros_(self.feature_out.bias)
        self.time_out = nn.Linear(frames, tgt_len)
        with torch.no_grad():
            # start as siMLPe's read-out: output frame t is IDCT frame t
            self.time_out.weight.zero_()
            self.time_out.bias.zero_()
            picked = min(frames, tgt_len)
            self.time_out.weight[:picked, :picked] = torch.eye(picked)

    def forward(self, src: torch.Tensor) -> torch.Tensor:
        """src (B, S, D) -> (B, T, D)."""
        cfg = self.config
        fits = src.dim() == 3 and src.shape[1] >= self.frames and src.shape[2] == self.features
        if self.fast_path and self.training and fits and cfg.norm_axis == "features" and cfg.dropout == 0.0:
            return self.fast_forward(src)
        # prediction and export (eval mode) run the plain module; also other shapes: its errors
        return self.reference_forward(src)

    def fast_forward(self, src: torch.Tensor) -> torch.Tensor:
        """reference_forward with the activations laid out (N, B * D): c[n, b * D + d].

        src (B, S, D) -> (B, T, D). Only for the LayerNorm over features and no dropout."""
        batch, _, features = src.shape
        frames = self.frames
        x = src[:, -frames:].transpose(0, 1).reshape(frames, -1)  # (N, B * D)
        c = torch.mm(self.dct, x)  # (N, B * D): DCT over time
        c = self.feature_in(c.view(-1, features)).view(frames, -1)  # (N * B, D) -> (N, B * D)
        blocks = list(self.blocks)
        c = time_mix_stack(c, features, blocks[0].norm.eps, [b.weight for b in blocks],
                           [b.bias for b in blocks], [b.norm.weight for b in blocks],
                           [b.norm.bias for b in blocks])  # (N, B * D)
        y = self.feature_out(c.view(-1, features)).view(frames, -1)  # (N, B * D)
        y = torch.mm(self.dct.T, y)  # (N, B * D): inverse DCT
        out = torch.addmm(self.time_out.bias.unsqueeze(1), self.time_out.weight, y)  # (T, B * D)
        out = out.view(-1, batch, features).transpose(0, 1)  # (B, T, D)
        return out + src[:, -1:]

    def reference_forward(self, src: torch.Tensor) -> torch.Tensor:
        """src (B, S, D) -> (B, T, D): the plain module, through the TimeMLPBlock modules."""
        x = src[:, -self.frames:]  # (B, N, D)
        # DCT first, as siMLPe: the Linears' biases then act on every time coefficient
        c = self.feature_in(torch.matmul(self.dct, x))  # (B, N, D): DCT coefficients over time
        c = self.blocks(c)  # (B, N, D)
        y = torch.matmul(self.dct.T, self.feature_out(c))  # (B, N, D): inverse DCT
        out = self.time_out(y.transpose(1, 2))  # (B, D, N) -> (B, D, T)
        out = out.transpose(1, 2)  # (B, T, D)
        return out + src[:, -1:]
