"""The paper's spatio-temporal self-attention model (`st_attention`).

As the paper's code builds it (/work/shared/paper/NOTES.md), for src (B, S, D):

1. a Linear D -> H embeds every frame, and a learned position embedding over the S frames is
   added: e (B, S, H);
2. "temporal": TransformerEncoderLayer(H, heads, ff_mult * H) layers over the S frames of e;
3. "spatial": the same e transposed to (B, H, S), so the H embedding channels are the tokens
   and the S frames their features, through TransformerEncoderLayer(S, heads, ff_mult * H)
   layers over the H tokens (it attends over embedding channels, not joints; S % heads == 0);
4. the two results are added (the spatial one transposed back), one feed-forward block
   z = LayerNorm(z + Linear(ReLU(Linear(z)))) of width ff_hidden, a Linear H -> D;
5. the prediction is the first T of the S output positions. No mask, no residual.

The encoder layers are motionpred.models.layers.EncoderLayer: nn.TransformerEncoderLayer's function
and parameters with a faster CPU dropout. One default differs from the paper's code: no dropout
on the attention probabilities (``attention_dropout=0.0``; ``None`` drops them at ``dropout``, as
the paper's code does), which keeps training on the fused attention kernel.

With the defaults, D = 72, S = 120, T = 24 it has 2,012,344 parameters (the paper's "about 2.0 M").

Repairs, off by default so the defaults are the paper's model:

- ``residual=True`` adds the last observed frame to the output (the model predicts offsets from
  it), with the output layer zero-initialised so an untrained model is the zero-velocity
  baseline.
- ``spatial="joints"`` replaces the channel stack by attention over the J joints: each joint's
  joint_dim features in each frame are embedded to joint_hidden, a learned joint embedding is
  added (attention is permutation-blind, so joints need an identity), TransformerEncoderLayer(
  joint_hidden, heads, ff_mult * joint_hidden) layers run over the J joint tokens of every frame
  (batch B * S), and a Linear J * joint_hidden -> H brings each frame to width H. That result is
  added to the frame embedding *before* the temporal stack (joints, then time, as in "divided"
  space-time attention), not after it: the joint stack is per frame, so summed after the stacks
  it would reach output position t from observed frame t only (with output_frames="first", the
  oldest frames), while before the temporal stack attention can carry it to every position.
  It needs joint_hidden % heads == 0, not S % heads.
- ``output_frames="last"`` reads the last T output positions instead of the first T (the
  positions nearest the future); it changes no shapes or parameters.

The paper's code does not say how the position embedding is initialised; it starts at
N(0, 0.02^2) here (small next to the frame embedding, so attention starts nearly position-blind).
There is no dropout outside the encoder layers.
"""

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from motionpred.models.base import MotionModel
from motionpred.models.layers import EncoderStack

SPATIAL_MODES = ("channels", "joints")
OUTPUT_MODES = ("first", "last")
POSITION_INIT_STD = 0.02  # initial scale of the learned position (and joint) embeddings


@dataclass
class Config:
    hidden: int = 256  # H: frame embedding width (the paper's best run)
    heads: int = 4  # attention heads in every stack (the paper's --num-layers was passed here)
    temporal_layers: int = 2  # TransformerEncoderLayers over the S frames
    spatial_layers: int = 2  # TransformerEncoderLayers of the spatial stack
    # feed-forward width of each encoder layer = ff_mult * hidden (joint stack: * joint_hidden)
    ff_mult: int = 2
    ff_hidden: int = 1024  # width of the feed-forward block after the sum
    dropout: float = 0.1  # inside the encoder layers (residual branches, feed-forward)
    # on the attention probabilities. 0.0 by default, unlike the paper's code, whose
    # nn.TransformerEncoderLayer drops them at `dropout` too (None restores that; on the command
    # line --set model.attention_dropout=null): dropping them needs the unfused attention, and
    # training on CPU at the paper's size then runs at ~34 instead of ~63 windows/s
    # (benchmarks/bench_train.py, docs/benchmarks.md)
    attention_dropout: float | None = 0.0
    residual: bool = False  # add the last observed frame to the output (the paper: no)
    spatial: str = "channels"  # "channels": the paper's transposed stack; "joints": over joints
    # heads of the "channels" stack, whose token width is S: None takes `heads` where it divides S
    # (the paper: 4 heads, S = 120), else the largest divisor of S below it (S = 50 -> 2, so the
    # benchmarks' 50 observed frames work at the defaults)
    spatial_heads: int | None = None
    joint_hidden: int = 64  # per-joint token width, used only with spatial="joints"
    output_frames: str = "first"  # which T of the S output positions: "first" (paper) or "last"

    def __post_init__(self) -> None:
        for name in ("hidden", "heads", "temporal_layers", "spatial_layers", "ff_mult",
                     "ff_hidden", "joint_hidden"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.attention_dropout is not None and not 0.0 <= self.attention_dropout < 1.0:
            raise ValueError(f"attention_dropout must be None or in [0, 1), "
                             f"got {self.attention_dropout}")
        if self.spatial not in SPATIAL_MODES:
            raise ValueError(f"spatial must be one of {SPATIAL_MODES}, got {self.spatial!r}")
        if self.output_frames not in OUTPUT_MODES:
            raise ValueError(f"output_frames must be one of {OUTPUT_MODES}, "
                             f"got {self.output_frames!r}")
        if self.spatial_heads is not None and self.spatial_heads < 1:
            raise ValueError(f"spatial_heads must be None or >= 1, got {self.spatial_heads}")
        if self.hidden % self.heads:
            raise ValueError(f"heads ({self.heads}) must divide hidden ({self.hidden})")
        if self.spatial == "joints" and self.joint_hidden % self.heads:
            raise ValueError(f"heads ({self.heads}) must divide joint_hidden "
                             f"({self.joint_hidden}) with spatial='joints'")


class STAttention(MotionModel):
    """Temporal attention over frames plus "spatial" attention, summed; see the module docstring.

    forward(src (B, S, D)) -> (B, T, D).
    """

    config_type: ClassVar[type] = Config
    teacher_forcing: ClassVar[bool] = False

    def __init__(self, num_joints: int, joint_dim: int, src_len: int, tgt_len: int, **hparams):
        super().__init__(num_joints, joint_dim, src_len, tgt_len, **hparams)
        cfg = self.config
        if tgt_len > src_len:
            raise ValueError(f"st_attention reads its T predicted frames from its S output "
                             f"positions: tgt_len ({tgt_len}) must be <= src_len ({src_len})")
        spatial_heads = cfg.spatial_heads
        if spatial_heads is None:
            spatial_heads = max(h for h in range(1, cfg.heads + 1) if src_len % h == 0)
        if cfg.spatial == "channels" and src_len % spatial_heads:
            raise ValueError(f"spatial='channels' attends with src_len ({src_len}) as the token "
                             f"width, so spatial_heads ({spatial_heads}) must divide it")
        features = self.features
        hidden = cfg.hidden

        self.embed = nn.Linear(features, hidden)
        self.position = nn.Parameter(torch.randn(src_len, hidden) * POSITION_INIT_STD)
        self.temporal = EncoderStack(hidden, cfg.heads, cfg.ff_mult * hidden, cfg.dropout,
                                      cfg.attention_dropout, cfg.temporal_layers)
        if cfg.spatial == "channels":
            # tokens are the H channels, each of width S; the paper keeps the ff width at 2H
            self.spatial = EncoderStack(src_len, spatial_heads, cfg.ff_mult * hidden, cfg.dropout,
                                         cfg.attention_dropout, cfg.spatial_layers)
        else:
            self.joint_embed = nn.Linear(joint_dim, cfg.joint_hidden)
            self.joint_position = nn.Parameter(
                torch.randn(num_joints, cfg.joint_hidden) * POSITION_INIT_STD)
            self.spatial = EncoderStack(cfg.joint_hidden, cfg.heads,
                                         cfg.ff_mult * cfg.joint_hidden, cfg.dropout,
                                         cfg.attention_dropout, cfg.spatial_layers)
            self.joint_project = nn.Linear(num_joints * cfg.joint_hidden, hidden)
        self.ff_in = nn.Linear(hidden, cfg.ff_hidden)
        self.ff_out = nn.Linear(cfg.ff_hidden, hidden)
        self.ff_norm = nn.LayerNorm(hidden)
        self.output_layer = nn.Linear(hidden, features)
        if cfg.residual:
            # offsets from the last observed frame start at zero: the zero-velocity baseline
            nn.init.zeros_(self.output_layer.weight)
            nn.init.zeros_(self.output_layer.bias)

    def _spatial_joints(self, src: torch.Tensor) -> torch.Tensor:
        """src (B, S, D) -> (B, S, H): attention over the J joints of each frame."""
        batch, frames, _ = src.shape
        joints = src.reshape(batch * frames, self.num_joints, self.joint_dim)  # (B*S, J, jd)
        tokens = self.joint_embed(joints) + self.joint_position  # (B*S, J, Hj)
        tokens = self.spatial(tokens)  # (B*S, J, Hj)
        return self.joint_project(tokens.reshape(batch, frames, -1))  # (B, S, H)

    def forward(self, src: torch.Tensor) -> torch.Tensor:
        """src (B, S, D) -> (B, T, D)."""
        if src.shape[1] != self.src_len:
            raise ValueError(f"src must have {self.src_len} frames, got {src.shape[1]}")
        # Everything after the stacks is per position, so only the T positions that become the
        # prediction are computed past them: the same numbers as computing all S and slicing at
        # the end, for less work.
        if self.config.output_frames == "first":
            keep = slice(0, self.tgt_len)
        else:
            keep = slice(self.src_len - self.tgt_len, self.src_len)
        embedded = self.embed(src) + self.position  # (B, S, H)
        if self.config.spatial == "channels":
            temporal = self.temporal(embedded, keep)  # (B, T, H)
            channels = self.spatial(embedded.transpose(1, 2))  # (B, H, S): H tokens of width S
            z = temporal + channels.transpose(1, 2)[:, keep]  # (B, T, H)
        else:
            z = self.temporal(embedded + self._spatial_joints(src), keep)  # (B, T, H)
        z = self.ff_norm(z + self.ff_out(torch.relu(self.ff_in(z))))  # (B, T, H)
        out = self.output_layer(z)  # (B, T, D)
        if self.config.residual:
            out = out + src[:, -1:]
        return out
