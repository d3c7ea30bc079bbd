"""A graph convolutional network on DCT trajectories, in the style of LTD (Mao et al. 2019).

Every feature (one coordinate of one joint, D of them) is a node of a graph whose adjacency is
learnt, and a node's signal is its trajectory in DCT coefficients. For the last N observed
frames x (B, N, D):

    p = [x, x_N, ..., x_N]                        N + T frames: the last frame repeated T times
    c = DCT_K · p                                 (B, K, D): K lowest coefficients per feature
    h = tanh(BN(A_0 cᵀ W_0))                      cᵀ (B, D, K); A (D, D) learnt, W mixes coefficients
    h = h + tanh(BN(A_2b h W_2b)) ... (b = 1..num_blocks, two graph convolutions per block)
    c' = cᵀ + A_out h W_out                       residual in the DCT domain
    out = (IDCT_K · c')[N:] + L (x - x_N)         the T frames after the observed ones, plus a
                                                  learnt linear map L (T, N) of the observed ones
                                                  ((IDCT_K · c')[:N]: their reconstruction)

LTD's choices kept: the padded input (the residual's starting point is then "stand still": the
padded sequence is the zero-velocity prediction), a fully learnt adjacency
(initialised uniform in +-1/sqrt(F_out), like the weights), BatchNorm over node x feature,
tanh, dropout after every graph convolution, 12 residual blocks of two graph convolutions, 256
hidden features. LTD observes 10 frames; ``input_frames`` picks that here too, and the model
reports it as `observed_frames`, so it trains on windows of input_frames + T frames as LTD and
PGBIG do, and a protocol scores it on that length's windows (PGBIG's "all" rule). LTD and PGBIG
also fit the network's reconstruction of the observed frames (the first N of the N + T it
outputs): ``forward(src, full=True)`` returns the whole N + T frame trajectory, for the loss's
``observed`` weight (off by default: the losses then see what the metrics score).

PGBIG (Ma et al. 2022) predicts in stages, each a better guess than the one before, and fits the
early stages to smoothed targets (the true future averaged cumulatively from the first predicted
frame: three times over for the first of its four stages, then twice, once, not at all).
``stages`` = S splits the blocks into S equal groups and gives each group but the last an output
layer of its own (c + A h W of that group's h); ``forward(src, full=True)`` then returns the S
trajectories, the model's last, for the loss's ``stages`` weight. Unlike PGBIG's stages, which
each re-encode the previous stage's output, these share one hidden state: the early outputs
supervise the network's depth, for S - 1 output layers more in training and nothing at inference.
With ``reencode``, each stage after the first reads, as PGBIG's do, the DCT of the previous stage's
whole N + T frame output through an input layer of its own (S - 1 input layers more), and adds
its output to that trajectory's coefficients: every stage then runs at inference, and the linear
skip is added once, to the first stage's output, which carries it on.

Inside, activations are node-major (D, B, F) rather than LTD's (B, D, F), so that every graph
convolution is two plain matrix products (`GraphConv`), and each layer's batch norm and tanh are
one autograd node (`_NodeNormTanh`); the function and the parameters' names are LTD's, less the
graph convolutions' biases before a batch norm, which it cancels (`GraphLayer`; LTD-layout state
dicts still load). `GCN.reference_forward` computes the function in LTD's layout with
nn.BatchNorm1d and torch.tanh; a test holds the two together. Timings: docs/benchmarks.md, "The
GCN's training step".

With D = 75 (25 joints x 3), N = 10, T = 25 and the defaults it has 2.70 M parameters (LTD's
layout: 3.18 M, 0.48 M of them those biases; the skip adds T x N = 250).
"""

import math
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from motionpred.models.base import MotionModel
from motionpred.models.layers import dropout
from motionpred.models.mlp import dct_matrix


@dataclass
class Config:
    input_frames: int = 10  # N: use the last N observed frames (at most src_len); LTD: 10
    dct_coefficients: int = 0  # K: DCT coefficients kept per feature; 0 = all N + T (LTD CMU: 35)
    hidden: int = 256  # features per node inside the network (LTD: 256)
    num_blocks: int = 12  # residual blocks of two graph convolutions (LTD: 12)
    dropout: float = 0.5  # after every graph convolution (LTD: 0.5)
    # a learnt linear map from the observed frames (as offsets from the last) to the predicted
    # ones, one weight per (predicted, observed) frame pair shared by every feature, added to the
    # network's output; zero at the start. Not in LTD. Off by default: on cmu-li it lowers the
    # first horizons' error (by 17 % at 80 ms in 5 epochs) but not the later ones' or the
    # validation error that chooses recipes (docs/benchmarks.md, "The GCN on cmu-li")
    linear_skip: bool = False
    # S: the blocks in S equal groups, each but the last ending in an output of its own that the
    # loss's `stages` weight fits to PGBIG's smoothed targets (PGBIG: 4 stages); 1: LTD's network
    stages: int = 1
    # each stage after the first re-encodes the previous stage's output trajectory (PGBIG's
    # stages) instead of continuing the first stage's hidden state; needs stages >= 2
    reencode: bool = False

    def __post_init__(self) -> None:
        for name in ("input_frames", "hidden", "num_blocks", "stages"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.num_blocks % self.stages:
            raise ValueError(f"stages must divide num_blocks = {self.num_blocks}, got {self.stages}")
        if self.reencode and self.stages < 2:
            raise ValueError(f"reencode needs stages >= 2 (it re-encodes each stage's output for the next), "
                             f"got stages = {self.stages}")
        if self.dct_coefficients < 0:
            raise ValueError(f"dct_coefficients must be >= 0 (0 = all), got {self.dct_coefficients}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")


class _Tanh(torch.autograd.Function):
    """tanh(x) as 2 sigmoid(2x) - 1, saving its output for the backward (1 - y^2).

    The same function to float32 rounding (|difference| < 3e-7), but torch's CPU tanh kernel is
    an order of magnitude slower than its sigmoid (measured in docs/benchmarks.md, "The GCN's
    training step"), and the GCN applies it 25 times to every window's (nodes x hidden)
    activations."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        y = torch.sigmoid(x * 2.0).mul_(2.0).sub_(1.0)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        (y,) = ctx.saved_tensors
        return grad * (1.0 - y * y)


def tanh(x: torch.Tensor) -> torch.Tensor:
    if not x.is_cpu:
        return torch.tanh(x)
    if x.requires_grad and not torch.jit.is_tracing():
        return _Tanh.apply(x)
    return torch.sigmoid(x * 2.0) * 2.0 - 1.0  # without a gradient, or traced (ONNX, TorchScript)


class GraphConv(nn.Module):
    """A (h W) + b on node-major activations: h (D, B, F_in) -> (D, B, F_out); A (D, D) and
    b (D, F_out) learnt per node (bias=False: no b).

    Node-major, so that both products are single 2-D matrix products without copies:
    (D B, F_in) @ (F_in, F_out), then (D, D) @ (D, B F_out). On LTD's window-major layout
    (B, D, F) the second one needs the activations transposed to (D, B F) and back, twice per
    layer in the forward and again in the backward."""

    def __init__(self, nodes: int, in_features: int, out_features: int, bias: bool = True):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(in_features, out_features))
        self.adjacency = nn.Parameter(torch.empty(nodes, nodes))
        self.bias = nn.Parameter(torch.empty(nodes, out_features)) if bias else None
        bound = 1.0 / math.sqrt(out_features)  # LTD's initialisation of all three
        for p in (self.weight, self.adjacency, self.bias):
            if p is not None:
                nn.init.uniform_(p, -bound, bound)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        nodes, batch, _ = h.shape
        y = torch.matmul(h.reshape(nodes * batch, -1), self.weight).view(nodes, -1)  # (D, B F_out)
        y = torch.matmul(self.adjacency, y).view(nodes, batch, -1)  # (D, B, F_out)
        return y if self.bias is None else y + self.bias[:, None]

    def reference_forward(self, h: torch.Tensor) -> torch.Tensor:
        """LTD's layout and order: h (B, D, F_in) -> A (h W) + b, (B, D, F_out)."""
        y = torch.matmul(self.adjacency, torch.matmul(h, self.weight))
        return y if self.bias is None else y + self.bias


class _NodeNormTanh(torch.autograd.Function):
    """tanh(BatchNorm(y)) with the batch's statistics, on node-major y (D, B, F): the statistics
    per (node, feature) over the B windows, as nn.BatchNorm1d(D * F) of LTD's (B, D * F) in
    training, and tanh as 2 sigmoid(2z) - 1 (see `_Tanh`). One node, so that its backward is a few
    passes over the activations instead of autograd's dozen (the GCN's training step is mostly
    such passes between its matrix products). Returns the output and the batch's mean and
    unbiased variance (D, 1, F), for the running statistics.

    With a process group (several training processes, DDP), the statistics are those of the
    global batch, as nn.SyncBatchNorm's: each process's sums are added over the group, once in the
    forward (sum, sum of squares and count: one collective) and once in the backward."""

    @staticmethod
    def forward(ctx, y: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, eps: float, group):
        y = y.float()  # a bfloat16 product (under autocast) is normalised in float32; no copy otherwise
        if group is None:
            n = y.shape[1]
            correction = n / max(n - 1, 1)  # to the unbiased variance, for the running statistics
            mean = y.mean(1, keepdim=True)  # (D, 1, F); not torch.var_mean, far slower over this dimension
            centered = y - mean
            var = (centered * centered).mean(1, keepdim=True)
        else:
            # the global batch's mean and variance from each process's sums, E[y^2] - E[y]^2 (the
            # sums added and the difference taken in float64, against the one-pass formula's cancellation)
            sums = torch.cat([y.sum(1, keepdim=True), (y * y).sum(1, keepdim=True)], dim=1).double()  # (D, 2, F)
            count = torch.full((1,), float(y.shape[1]), dtype=torch.float64, device=y.device)
            packed = torch.cat([sums.reshape(-1), count])
            torch.distributed.all_reduce(packed, group=group)
            n = packed[-1]  # a 0-d tensor: no wait on the device for its value
            sums = packed[:-1].view_as(sums) / n
            n = n.float()
            correction = n / (n - 1.0).clamp_min(1.0)
            mean = sums[:, :1].float()
            var = (sums[:, 1:] - sums[:, :1] ** 2).clamp_min_(0.0).float()
            centered = y - mean
        invstd = torch.rsqrt(var + eps)
        scale = invstd * weight  # (D, 1, F)
        out = torch.addcmul(bias, centered, scale).mul_(2.0).sigmoid_().mul_(2.0).sub_(1.0)  # tanh
        ctx.save_for_backward(centered, invstd, weight, out)
        ctx.count, ctx.group = n, group
        unbiased = var * correction
        ctx.mark_non_differentiable(mean, unbiased)
        return out, mean, unbiased

    @staticmethod
    def backward(ctx, grad: torch.Tensor, _mean, _var):
        centered, invstd, weight, out = ctx.saved_tensors
        n = ctx.count  # windows in the (global) batch
        gz = torch.addcmul(grad, grad, out * out, value=-1.0)  # through tanh: grad (1 - out^2)
        g_bias = gz.sum(1, keepdim=True)  # (D, 1, F)
        g_centered = (gz * centered).sum(1, keepdim=True)
        # the weight's and bias's gradients are this process's shares: DDP adds them up
        g_weight, g_bias_local = g_centered * invstd, g_bias
        if ctx.group is not None:  # y's gradient needs the sums over the global batch
            packed = torch.cat([g_bias, g_centered], dim=1)  # (D, 2, F)
            torch.distributed.all_reduce(packed, group=ctx.group)
            g_bias, g_centered = packed[:, :1], packed[:, 1:]
        # through the normalisation: invstd w (gz - mean(gz) - xhat mean(gz xhat)), xhat = centered invstd
        g_y = torch.addcmul(gz - g_bias / n, centered, g_centered * (invstd * invstd / n), value=-1.0)
        g_y.mul_(invstd * weight)
        return g_y, g_weight, g_bias_local, None, None


def _process_group(module: nn.Module):
    """The default process group while several processes train (DDP), else None."""
    if not module.training or not torch.distributed.is_available() or not torch.distributed.is_initialized():
        return None
    return torch.distributed.group.WORLD if torch.distributed.get_world_size() > 1 else None


def node_norm_tanh(y: torch.Tensor, norm: nn.BatchNorm1d) -> torch.Tensor:
    """tanh(nn.BatchNorm1d(D * F)) of LTD's (B, D * F) activations, on node-major y (D, B, F);
    in training the running statistics are updated as the module does (momentum, the unbiased
    variance), over the global batch when several processes train."""
    nodes, _, features = y.shape
    weight, bias = norm.weight.view(nodes, 1, features), norm.bias.view(nodes, 1, features)
    if not norm.training:
        centered = y.float() - norm.running_mean.view(nodes, 1, features)
        scale = torch.rsqrt(norm.running_var.view(nodes, 1, features) + norm.eps) * weight
        return tanh(torch.addcmul(bias, centered, scale))
    out, mean, var = _NodeNormTanh.apply(y, weight, bias, norm.eps, _process_group(norm))
    with torch.no_grad():
        m = norm.momentum
        norm.running_mean.mul_(1.0 - m).add_(mean.reshape(-1).to(norm.running_mean.dtype), alpha=m)
        norm.running_var.mul_(1.0 - m).add_(var.reshape(-1).to(norm.running_var.dtype), alpha=m)
        norm.num_batches_tracked += 1
    return out


class GraphLayer(nn.Module):
    """GraphConv, BatchNorm over node x feature, tanh, dropout: (D, B, F_in) -> (D, B, F_out).

    The graph convolution has no bias, unlike LTD's: a bias per (node, feature) before a batch
    norm over the batch per (node, feature) is cancelled by the mean subtraction in training
    (gradient exactly zero; it only shifts the running mean), so it is dead weight and a pass over
    the activations. A state dict that has one (an earlier checkpoint, LTD's layout) is loaded by
    moving it into the running mean, which leaves the function unchanged in eval too."""

    def __init__(self, nodes: int, in_features: int, out_features: int, dropout: float):
        super().__init__()
        self.conv = GraphConv(nodes, in_features, out_features, bias=False)
        self.norm = nn.BatchNorm1d(nodes * out_features)
        self.p = dropout

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        bias = state_dict.pop(prefix + "conv.bias", None)
        mean = state_dict.get(prefix + "norm.running_mean")
        if bias is not None and mean is not None:
            state_dict[prefix + "norm.running_mean"] = mean - bias.reshape(-1).to(mean.dtype)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        y = node_norm_tanh(self.conv(h), self.norm)  # statistics per (node, feature), as LTD
        # layers.dropout: on CPU a quarter of the random draws of nn.Dropout's (see layers.py)
        return dropout(y, self.p, self.training)

    def reference_forward(self, h: torch.Tensor) -> torch.Tensor:
        """LTD's layout: (B, D, F_in) -> (B, D, F_out), through the modules as LTD calls them
        (no dropout: its random stream is laid out differently)."""
        y = self.conv.reference_forward(h)
        return torch.tanh(self.norm(y.flatten(1)).view_as(y))


class GraphBlock(nn.Module):
    """h + GraphLayer(GraphLayer(h)): (D, B, F) -> (D, B, F)."""

    def __init__(self, nodes: int, features: int, dropout: float):
        super().__init__()
        self.first = GraphLayer(nodes, features, features, dropout)
        self.second = GraphLayer(nodes, features, features, dropout)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return h + self.second(self.first(h))

    def reference_forward(self, h: torch.Tensor) -> torch.Tensor:
        return h + self.second.reference_forward(self.first.reference_forward(h))


class GCN(MotionModel):
    """LTD-style DCT + graph convolution predictor; see the module docstring.

    forward(src (B, S, D)) -> (B, T, D).
    """

    config_type: ClassVar[type] = Config
    reconstructs_observed: ClassVar[bool] = True

    def __init__(self, num_joints: int, joint_dim: int, src_len: int, tgt_len: int, **hparams):
        super().__init__(num_joints, joint_dim, src_len, tgt_len, **hparams)
        cfg = self.config
        self.frames = min(cfg.input_frames, src_len)
        length = self.frames + tgt_len  # N + T
        if cfg.dct_coefficients > length:
            raise ValueError(f"dct_coefficients must be at most input_frames + tgt_len = {length}, "
                             f"got {cfg.dct_coefficients}")
        self.coefficients = cfg.dct_coefficients or length  # K
        dct = dct_matrix(length)  # (N + T, N + T)
        # constants of the config, rebuilt on load: not part of the state_dict
        self.register_buffer("dct", dct[:self.coefficients], persistent=False)  # (K, N + T)
        self.register_buffer("idct", dct[:self.coefficients].T.contiguous(),
                             persistent=False)  # (N + T, K): the inverse
        nodes = self.features
        self.layer_in = GraphLayer(nodes, self.coefficients, cfg.hidden, cfg.dropout)
        self.blocks = nn.Sequential(*(GraphBlock(nodes, cfg.hidden, cfg.dropout) for _ in range(cfg.num_blocks)))
        self.layer_out = GraphConv(nodes, cfg.hidden, self.coefficients)
        # the output layers of the stages before the last (none by default: LTD's layout)
        self.stage_out = nn.ModuleList(GraphConv(nodes, cfg.hidden, self.coefficients)
                                       for _ in range(cfg.stages - 1))
        # with reencode: the input layers of the stages after the first
        self.stage_in = nn.ModuleList(GraphLayer(nodes, self.coefficients, cfg.hidden, cfg.dropout)
                                      for _ in range(cfg.stages - 1)) if cfg.reencode else None
        # zero output weight and bias: the untrained model is the zero-velocity baseline (with all
        # N + T coefficients the padded input's DCT round trip is exact; with reencode, every
        # stage's too), as for the mlp; LTD initialises them like the others
        for layer in (self.layer_out, *self.stage_out):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)
        self.skip = nn.Parameter(torch.zeros(tgt_len, self.frames)) if cfg.linear_skip else None  # (T, N)

    @property
    def observed_frames(self) -> int:
        return self.frames  # forward reads src[:, -N:] only

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # weights trained without the skip have none: a zero one is exactly that model
        if self.skip is not None:
            state_dict.setdefault(prefix + "skip", torch.zeros_like(self.skip))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def reference_forward(self, src: torch.Tensor) -> torch.Tensor:
        """The same function in LTD's window-major layout and calls (nn.BatchNorm1d, torch.tanh),
        without dropout: what `forward` is tested against. src (B, S, D) -> (B, T, D)."""
        x = src[:, -self.frames:]
        padded = torch.cat([x, x[:, -1:].expand(-1, self.tgt_len, -1)], dim=1)
        c = torch.matmul(self.dct, padded).transpose(1, 2)  # (B, D, K)
        h = self.layer_in.reference_forward(c)
        if self.stage_in is not None:  # each stage re-encodes the previous one's trajectory
            per_stage = len(self.blocks) // self.stages
            for stage, layer in enumerate((*self.stage_out, self.layer_out)):
                if stage:
                    c = torch.matmul(self.dct, whole).transpose(1, 2)
                    h = self.stage_in[stage - 1].reference_forward(c)
                for block in self.blocks[stage * per_stage:(stage + 1) * per_stage]:
                    h = block.reference_forward(h)
                whole = torch.matmul(self.idct, (c + layer.reference_forward(h)).transpose(1, 2))
                if stage == 0 and self.skip is not None:
                    whole = whole + torch.cat([torch.zeros_like(x), torch.matmul(self.skip, x - x[:, -1:])], 1)
            return whole[:, self.frames:]
        for block in self.blocks:
            h = block.reference_forward(h)
        out = torch.matmul(self.idct[self.frames:], (c + self.layer_out.reference_forward(h)).transpose(1, 2))
        if self.skip is not None:
            out = out + torch.matmul(self.skip, x - x[:, -1:])
        return out

    @property
    def stages(self) -> int:
        return len(self.stage_out) + 1

    def forward(self, src: torch.Tensor, full: bool = False):
        """src (B, S, D) -> the prediction (B, T, D); with full, the list of every stage's whole
        N + T frame trajectory (B, N + T, D), the model's last: its first N frames are the
        network's reconstruction of the N observed frames it reads, its last T the prediction."""
        x = src[:, -self.frames:]  # (B, N, D)
        padded = torch.cat([x, x[:, -1:].expand(-1, self.tgt_len, -1)], dim=1)  # (B, N + T, D)
        # the residual path (DCT, the sums, IDCT) stays in the input's precision under autocast:
        # in bfloat16 its rounding alone moves a prediction by about a millimetre
        with torch.autocast(src.device.type, enabled=False):
            c = torch.matmul(self.dct, padded).permute(2, 0, 1)  # (D, B, K): node-major
        h = self.layer_in(c.contiguous())  # (D, B, hidden)
        if self.stage_in is not None:
            return self._reencoding_stages(x, c, h, full)
        if full:
            per_stage = len(self.blocks) // self.stages
            deltas = []  # each stage's (D, B, K)
            for stage, layer in enumerate((*self.stage_out, self.layer_out)):
                h = self.blocks[stage * per_stage:(stage + 1) * per_stage](h)
                deltas.append(layer(h))
        else:  # the prediction alone: the early stages' outputs are not needed
            deltas = [self.layer_out(self.blocks(h))]
        with torch.autocast(src.device.type, enabled=False):
            idct = self.idct if full else self.idct[self.frames:]
            # (N + T or T, K) @ (B, K, D) -> (B, N + T or T, D)
            outs = [torch.matmul(idct, (c + delta.to(c.dtype)).permute(1, 2, 0)) for delta in deltas]
            if self.skip is not None:
                linear = torch.matmul(self.skip, x - x[:, -1:])  # (T, N) @ (B, N, D)
                if full:  # on the predicted frames only
                    linear = torch.cat([linear.new_zeros(linear.shape[0], self.frames, linear.shape[2]), linear], 1)
                outs = [out + linear for out in outs]
            return outs if full else outs[0]

    def _reencoding_stages(self, x: torch.Tensor, c: torch.Tensor, h: torch.Tensor, full: bool):
        """forward with ``reencode``: x (B, N, D) the observed frames read, c (D, B, K) their
        padded trajectory's coefficients, h (D, B, hidden) the first stage's input layer's output."""
        per_stage = len(self.blocks) // self.stages
        wholes = []  # each stage's (B, N + T, D)
        for stage, layer in enumerate((*self.stage_out, self.layer_out)):
            if stage:
                with torch.autocast(x.device.type, enabled=False):
                    c = torch.matmul(self.dct, wholes[-1]).permute(2, 0, 1)  # (D, B, K)
                h = self.stage_in[stage - 1](c.contiguous())
            delta = layer(self.blocks[stage * per_stage:(stage + 1) * per_stage](h))
            with torch.autocast(x.device.type, enabled=False):
                whole = torch.matmul(self.idct, (c + delta.to(c.dtype)).permute(1, 2, 0))
                if stage == 0 and self.skip is not None:  # once: the later stages carry it on
                    linear = torch.matmul(self.skip, x - x[:, -1:])  # (T, N) @ (B, N, D)
                    whole = whole + torch.cat([torch.zeros_like(x), linear], 1)
            wholes.append(whole)
        return wholes if full else wholes[-1][:, self.frames:]
