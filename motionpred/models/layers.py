"""Building blocks shared by the attention models: a CPU-fast dropout and a post-norm encoder layer.

Why not nn.TransformerEncoderLayer: profiling the paper's st_attention training step on a 2-core
CPU (torch 2.13) put ~35 % of the time in dropout (`bernoulli_` draws one mt19937 number per
element and the mask is kept as float32) and, with dropout on the attention probabilities,
PyTorch leaves its fused CPU attention kernel for the unfused "math" path. The layer here has
the same parameters, names and initialisation as nn.TransformerEncoderLayer (post-norm, ReLU,
batch-first), so its state dict is interchangeable with one, and it computes the same function:

- `dropout` draws one 64-bit random number per four elements and compares 16-bit slices of it
  with a threshold, so the drop probability is p rounded to a multiple of 1/65536 (0.1 ->
  0.100006), and the inputs are scaled by 1 / (1 - that rounded p), so the expectation is
  exact. The random words come from numpy's SFC64 generator seeded by torch's default
  generator (`random_words`), so torch.manual_seed reproduces runs. On other devices it is
  F.dropout. The mask is applied as a bitwise and with an integer tensor of the input's width
  (all bits or none; for bf16 written over the random slices themselves): torch's CPU `where`,
  `masked_fill` and a multiply by a bool mask are element-by-element loops, the bitwise and is
  vectorised.
- In the encoder layer every dropout follows a linear layer, so its scale is folded into that
  layer's weight and bias (through the ReLU: relu(s z) = s relu(z) for s > 0), and the mask is
  applied in place on the linear layer's output, which no backward reads; the feed-forward's
  ReLU and mask are one in-place step whose output serves as ReLU's saved result.
- attention runs through F.scaled_dot_product_attention (torch's fused kernel) in the input's
  dtype, except on CPU:
  - bf16 (autocast or bf16 weights) runs `_ChunkedAttention`: softmax(q k^T) v over chunks of
    the batch of about CHUNK_SCORES scores each, keeping the probabilities for its backward; on
    this CPU torch's fused kernel is slow in bf16 and recomputes the scores in its backward.
  - with dropout on the attention probabilities during training (the paper's
    nn.TransformerEncoderLayer default) it is computed unfused: softmax(q k^T / sqrt(d)), then
    dropout, then times v.
- `forward(x, keep=...)` computes the layer's output only at the positions in `keep`: each output
  position depends on its own query and on the keys/values of all positions, so positions that
  are never read need no query, attention output or feed-forward.

Also here, for the mlp: `time_mix_stack`, its residual time-mixing blocks
(c + LayerNorm_D(W c + b)) on activations laid out (N frames, B windows x D features), so that a
block's time mixing is one 2-D matmul instead of a batch of B small ones, with the whole stack
one autograd node (`_TimeMixStack`). The mlp's plain TimeMLPBlock modules stay the reference
(MLP.reference_forward); the stack computes their function with their parameters.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

MASK_BITS = 16  # a drop decision compares a 16-bit random slice with a threshold
MASK_LEVELS = 1 << MASK_BITS
SLICES_PER_DRAW = 64 // MASK_BITS  # 16-bit slices in one 64-bit random number
LAYER_NORM_EPS = 1e-5  # nn.TransformerEncoderLayer's default
# bf16 attention on CPU runs over chunks of the batch with about this many scores each: chunks
# that fit the caches beat both one unfused product over the whole batch and torch's fused
# float32 kernel, in training and in prediction; in float32 the fused kernel stays, the chunks
# being slower there (timings: docs/benchmarks.md, "Why the layers are written as they are").
CHUNK_SCORES = 1 << 20


INT_OF_WIDTH = {1: torch.int8, 2: torch.int16, 4: torch.int32, 8: torch.int64}  # bytes -> dtype


def dropout_scale(p: float) -> float:
    """1 / (1 - p rounded to a multiple of 1/65536): the scale of the kept elements."""
    return MASK_LEVELS / (MASK_LEVELS - round(p * MASK_LEVELS))


def random_words(count: int, device: torch.device) -> torch.Tensor:
    """`count` uniformly random 64-bit words, int64 (count,).

    On CPU they come from numpy's SFC64 generator, seeded by two draws of torch's default
    generator, so torch.manual_seed still reproduces them: torch.randint over the whole int64
    range reduces every draw to the range and runs several times slower, a noticeable share of a
    bf16 st_attention training step (docs/benchmarks.md, "Why the layers are written as they are")."""
    if device.type != "cpu":
        return torch.randint(-(1 << 63), (1 << 63) - 1, (count,), dtype=torch.int64, device=device)
    seed = torch.randint(0, 1 << 62, (2,), dtype=torch.int64).tolist()
    words = np.random.Generator(np.random.SFC64(seed)).bit_generator.random_raw(count)
    return torch.from_numpy(words.view(np.int64))


def _draw(count: int, p: float, device: torch.device,
          width: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    """Random words with room for `count` values of `width` bytes (at least 2), their first
    `count` 16-bit slices, and the bool keep decision made from each slice."""
    drop_levels = round(p * MASK_LEVELS)
    words = random_words(-(-count * max(width, 2) // 8), device)
    slices = words.view(torch.int16)[:count]
    # a uniform int16 u in [-32768, 32767] is below the threshold with probability drop/65536
    return words, slices >= drop_levels - MASK_LEVELS // 2


def keep_mask(shape: torch.Size, p: float, device: torch.device) -> tuple[torch.Tensor, float]:
    """A bool mask of `shape` that is False with probability p rounded to 1/65536, and the
    matching scale 1 / (1 - rounded p)."""
    _, keep = _draw(math.prod(shape), p, device)
    return keep.view(shape), dropout_scale(p)


def keep_bits(shape: torch.Size, p: float, dtype: torch.dtype,
              device: torch.device) -> tuple[torch.Tensor, float]:
    """keep_mask as integers of dtype's width: all bits set where kept, none where dropped, so
    that applying it is a bitwise and (vectorised, and in place where the input is owned; torch's
    CPU `where` and `masked_fill` are element-by-element loops). The same random slices decide
    as in keep_mask (the words are drawn in the same order): the same seed keeps the same
    elements. The integers are written over the random words, drawn with room for them, which
    spares a large allocation."""
    count = math.prod(shape)
    words, keep = _draw(count, p, device, dtype.itemsize)
    bits = words.view(INT_OF_WIDTH[dtype.itemsize])[:count].copy_(keep).neg_()
    return bits.view(shape), dropout_scale(p)


def _and(x: torch.Tensor, bits: torch.Tensor) -> torch.Tensor:
    """x with the bits of `bits` only (zero where bits is 0), as a new tensor of x's dtype."""
    return (x.view(bits.dtype) & bits).view(x.dtype)


class _Masked(torch.autograd.Function):
    """y = (x & bits) * scale, out of place; the backward applies the same to the gradient."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, bits: torch.Tensor, scale: float) -> torch.Tensor:
        ctx.save_for_backward(bits)
        ctx.scale = scale
        y = _and(x, bits)
        return y if scale == 1.0 else y.mul_(scale)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (bits,) = ctx.saved_tensors
        g = _and(grad, bits)
        return (g if ctx.scale == 1.0 else g.mul_(ctx.scale)), None, None


class _MaskedInPlace(torch.autograd.Function):
    """x &= bits, in place, for a tensor that no backward reads (a linear layer's output)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, bits: torch.Tensor) -> torch.Tensor:
        ctx.mark_dirty(x)
        ctx.save_for_backward(bits)
        x.view(bits.dtype).bitwise_and_(bits)
        return x

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (bits,) = ctx.saved_tensors
        return _and(grad, bits), None


class _ReluMaskedInPlace(torch.autograd.Function):
    """z = relu(z) & bits, in place (ReLU and a dropout mask without its scale).

    The output is saved for the backward, as ReLU's own: it is positive exactly where z was
    positive and kept. As torch.relu, NaN passes (where kept)."""

    @staticmethod
    def forward(ctx, z: torch.Tensor, bits: torch.Tensor) -> torch.Tensor:
        ctx.mark_dirty(z)
        z.relu_().view(bits.dtype).bitwise_and_(bits)
        ctx.save_for_backward(z)
        return z

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (out,) = ctx.saved_tensors
        return torch.ops.aten.threshold_backward(grad, out, 0), None


def dropout(x: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """Inverted dropout, as F.dropout, with a cheaper mask on CPU (see the module docstring)."""
    if not training or p == 0.0:
        return x
    if x.device.type != "cpu":
        return F.dropout(x, p, True)
    bits, scale = keep_bits(x.shape, p, x.dtype, x.device)
    return _Masked.apply(x, bits, scale)


class _ChunkedAttention(torch.autograd.Function):
    """softmax(qs k^T) v over chunks of the batch, keeping the probabilities for the backward.

    qs (B, h, L', d) is q times the softmax scale, k and v (B, h, L, d) -> (B, h, L', d). Each
    chunk holds about CHUNK_SCORES scores, so its scores stay in the core caches between the
    matrix product, the softmax and the second product; the backward reuses the probabilities
    (torch's fused CPU kernel recomputes them) and runs softmax's own backward kernel on them."""

    @staticmethod
    def forward(ctx, qs: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        batch, heads, queries, _ = qs.shape
        chunk = max(1, CHUNK_SCORES // (heads * queries * k.shape[2]))  # batch elements
        outs, probs = [], []
        for i in range(0, batch, chunk):
            scores = torch.matmul(qs[i:i + chunk], k[i:i + chunk].transpose(-2, -1))  # (c, h, L', L)
            probs.append(torch.softmax(scores, -1))  # in float32 internally for bf16
            outs.append(torch.matmul(probs[-1], v[i:i + chunk]))  # (c, h, L', d)
        ctx.save_for_backward(qs, k, v, *probs)
        ctx.chunk = chunk
        return torch.cat(outs)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        qs, k, v, *probs = ctx.saved_tensors
        grads_q, grads_k, grads_v = [], [], []
        for j, p in enumerate(probs):
            rows = slice(j * ctx.chunk, (j + 1) * ctx.chunk)
            g = grad[rows]  # (c, h, L', d)
            grads_v.append(torch.matmul(p.transpose(-2, -1), g))
            grad_p = torch.matmul(g, v[rows].transpose(-2, -1))  # (c, h, L', L)
            grad_s = torch._softmax_backward_data(grad_p, p, -1, p.dtype)
            grads_q.append(torch.matmul(grad_s, k[rows]))
            grads_k.append(torch.matmul(grad_s.transpose(-2, -1), qs[rows]))
        return torch.cat(grads_q), torch.cat(grads_k), torch.cat(grads_v)


class SelfAttention(nn.Module):
    """Multi-head self-attention with nn.MultiheadAttention's parameters (packed in_proj)."""

    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        if width % heads:
            raise ValueError(f"heads ({heads}) must divide the width ({width})")
        self.heads = heads
        self.dropout = dropout  # on the attention probabilities
        self.in_proj_weight = nn.Parameter(torch.empty(3 * width, width))
        self.in_proj_bias = nn.Parameter(torch.zeros(3 * width))
        self.out_proj = nn.Linear(width, width)
        nn.init.xavier_uniform_(self.in_proj_weight)  # as nn.MultiheadAttention
        nn.init.zeros_(self.out_proj.bias)

    def _split_heads(self, x: torch.Tensor) -> torch.Tensor:
        batch, length, width = x.shape
        return x.view(batch, length, self.heads, width // self.heads).transpose(1, 2)  # (B, h, L, d)

    def forward(self, x: torch.Tensor, keep: slice | None = None, out_scale: float = 1.0,
                flat: bool = False) -> torch.Tensor:
        """x (B, L, W) -> (B, L', W): attention of the positions in `keep` (all: L' = L) over all,
        times `out_scale` (folded into the output projection's weight and bias); with `flat`,
        (B * L', W), a tensor of its own rather than a view, so it can be changed in place."""
        width = x.shape[-1]
        weight, bias = self.in_proj_weight, self.in_proj_bias
        if keep is None:
            q, k, v = F.linear(x, weight, bias).split(width, dim=-1)  # 3 x (B, L, W)
        else:
            q = F.linear(x[:, keep], weight[:width], bias[:width])  # (B, L', W)
            k, v = F.linear(x, weight[width:], bias[width:]).split(width, dim=-1)  # 2 x (B, L, W)
        device = x.device.type
        autocast = torch.is_autocast_enabled(device)
        dtype = torch.get_autocast_dtype(device) if autocast else x.dtype
        drop = self.training and self.dropout > 0.0
        if q.is_cpu:
            if dtype == torch.bfloat16 and not drop:
                mode = "chunked"  # see _ChunkedAttention and CHUNK_SCORES
            elif drop:
                mode = "unfused"
            else:
                mode = "fused"
                if autocast:
                    dtype = torch.float32  # e.g. float16 autocast: the fused float32 kernel
        else:
            mode = "unfused" if drop else "fused"
        q, k, v = (self._split_heads(t.to(dtype)) for t in (q, k, v))  # (B, h, L, d)
        scale = q.shape[-1] ** -0.5
        with torch.autocast(device, enabled=False):
            if mode == "chunked":
                attended = _ChunkedAttention.apply(q * scale, k, v)  # (B, h, L', d)
            elif mode == "unfused":
                scores = torch.matmul(q, k.transpose(-2, -1)) * scale  # (B, h, L', L)
                weights = scores.float().softmax(-1).to(dtype)  # softmax in float32
                attended = torch.matmul(dropout(weights, self.dropout, self.training), v)
            else:
                attended = F.scaled_dot_product_attention(q, k, v)  # (B, h, L', d)
        if flat:
            attended = attended.transpose(1, 2).reshape(-1, width)  # (B * L', W)
        else:
            attended = attended.transpose(1, 2).flatten(2)  # (B, L', W)
        if out_scale == 1.0:
            return self.out_proj(attended)
        return F.linear(attended, self.out_proj.weight * out_scale, self.out_proj.bias * out_scale)


class EncoderLayer(nn.Module):
    """Post-norm transformer encoder layer: nn.TransformerEncoderLayer(width, heads, ff_width,
    dropout, activation="relu", batch_first=True) with the faster dropout and attention above;
    `attention_dropout` (None = `dropout`) applies to the attention probabilities."""

    def __init__(self, width: int, heads: int, ff_width: int, dropout: float,
                 attention_dropout: float | None = None):
        super().__init__()
        self.self_attn = SelfAttention(width, heads,
                                       dropout if attention_dropout is None else attention_dropout)
        self.linear1 = nn.Linear(width, ff_width)
        self.linear2 = nn.Linear(ff_width, width)
        self.norm1 = nn.LayerNorm(width, eps=LAYER_NORM_EPS)
        self.norm2 = nn.LayerNorm(width, eps=LAYER_NORM_EPS)
        self.dropout = dropout

    def forward(self, x: torch.Tensor, keep: slice | None = None) -> torch.Tensor:
        """x (B, L, W) -> (B, L', W), the outputs at the positions in `keep` (all by default)."""
        residual = x if keep is None else x[:, keep]  # (B, L', W)
        p = self.dropout if self.training else 0.0
        if p == 0.0 or not x.is_cpu:
            attended = self.self_attn(x, keep)
            y = self.norm1(residual + dropout(attended, p, self.training))
            hidden = dropout(torch.relu(self.linear1(y)), p, self.training)
            return self.norm2(y + dropout(self.linear2(hidden), p, self.training))
        # CPU training: the same function with each dropout's scale folded into the linear layer
        # before it (relu(s z) = s relu(z) for s > 0), so a dropout is one masked pass, and the
        # feed-forward's ReLU and dropout one pass together. The masks go in place on the linear
        # layers' 2-D outputs: a 3-D F.linear output is a view of one, and changing a view in
        # place makes autograd copy its gradient.
        scale = dropout_scale(p)
        width = x.shape[-1]
        attended = self.self_attn(x, keep, out_scale=scale, flat=True)  # s * attention (B*L', W)
        attended = _MaskedInPlace.apply(attended, self._bits(attended, p))
        y = self.norm1(residual + attended.view(residual.shape))  # (B, L', W)
        z = self.linear1(y.reshape(-1, width))  # (B*L', F)
        hidden = _ReluMaskedInPlace.apply(z, self._bits(z, p))  # dropout(relu(z)) / s
        out = F.linear(hidden, self.linear2.weight * scale ** 2, self.linear2.bias * scale)
        out = _MaskedInPlace.apply(out, self._bits(out, p))  # (B*L', W)
        return self.norm2(y + out.view(y.shape))

    @staticmethod
    def _bits(x: torch.Tensor, p: float) -> torch.Tensor:
        return keep_bits(x.shape, p, x.dtype, x.device)[0]


class EncoderStack(nn.Module):
    """`layers` EncoderLayers; forward(x, keep) computes the last layer only at `keep`.

    x (B, L, W) -> (B, L', W). Its state dict has nn.TransformerEncoder's keys (layers.N....)."""

    def __init__(self, width: int, heads: int, ff_width: int, dropout: float,
                 attention_dropout: float | None, layers: int):
        super().__init__()
        self.layers = nn.ModuleList(
            EncoderLayer(width, heads, ff_width, dropout, attention_dropout) for _ in range(layers))

    def forward(self, x: torch.Tensor, keep: slice | None = None) -> torch.Tensor:
        for layer in self.layers[:-1]:
            x = layer(x)
        return self.layers[-1](x, keep)


# ------------------------------------------------------------------------------------------------
# the MLP's time-mixing blocks, one autograd node for the whole stack

class _TimeMixStack(torch.autograd.Function):
    """c_{k+1} = c_k + LayerNorm_D(W_k c_k + b_k), k = 1..K, on c laid out (N, M), M = B * D.

    With the frames as rows, each block's time mixing is one (N, N) @ (N, M) matmul, and the
    LayerNorm over the D features of every (frame, window) is over rows of the (N * B, D) view.
    `time_mix_stack` describes the numerics; this is its training form: the forward keeps, per
    block, the matmul's input and output (in the matmul dtype) and the LayerNorm's row
    statistics, and the backward is one pass over the blocks: torch's LayerNorm backward kernel
    for the input, gamma's and beta's gradients as column sums (matrix-vector products), the
    bias's as a row sum, and two matmuls, the one for the residual stream accumulated in place
    (addmm_) where the dtypes allow."""

    @staticmethod
    def forward(ctx, c: torch.Tensor, features: int, eps: float, matmul_dtype: torch.dtype,
                *params: torch.Tensor) -> torch.Tensor:
        saved = []
        c = _time_mix_blocks(c, features, eps, matmul_dtype, params, saved)
        ctx.save_for_backward(*saved, *params)
        ctx.features, ctx.matmul_dtype, ctx.blocks = features, matmul_dtype, len(params) // 4
        return c

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor):
        features, matmul_dtype, blocks = ctx.features, ctx.matmul_dtype, ctx.blocks
        tensors = ctx.saved_tensors
        saved, params = tensors[:4 * blocks], tensors[4 * blocks:]
        grads: list[torch.Tensor | None] = [None] * len(params)
        g = grad.contiguous()  # (N, M): the gradient of the residual stream, updated in place below
        owned = False
        # torch's LayerNorm backward kernel computes gamma's and beta's gradients in a loop that
        # is slower on 2 threads than on one (12800 x 75 rows: 1.6 ms with them, 0.28 without on
        # 2 threads; 0.72 and 1.35 on one): with several threads they are column sums here, as
        # matrix-vector products (training steps 0-11 % shorter on 2 threads, 10-22 % longer on one)
        split_norm_grads = g.device.type == "cpu" and torch.get_num_threads() > 1
        ones = None
        for k in reversed(range(blocks)):
            c_in, product, mean, rstd = saved[4 * k:4 * k + 4]  # (N, M) x 2, (N * B, 1) x 2
            weight, _, gamma, beta = params[4 * k:4 * k + 4]
            mixed = product.to(g.dtype)  # the LayerNorm's input, as in the forward
            rows = g.view(-1, features)  # (N * B, D)
            if split_norm_grads:
                grad_mixed = torch.ops.aten.native_layer_norm_backward(
                    rows, mixed.view(-1, features), [features], mean, rstd, gamma, None,
                    [True, False, False])[0]
                if ones is None:
                    ones = rows.new_ones(rows.shape[0])
                normalized = torch.sub(mixed.view(-1, features), mean).mul_(rstd)  # x_hat (N * B, D)
                grad_gamma = torch.mv(normalized.mul_(rows).T, ones)  # column sums of g * x_hat
                grad_beta = torch.mv(rows.T, ones)  # column sums of g
            else:
                grad_mixed, grad_gamma, grad_beta = torch.ops.aten.native_layer_norm_backward(
                    rows, mixed.view(-1, features), [features], mean, rstd, gamma, beta,
                    [True, True, True])
            grad_mixed = grad_mixed.view(g.shape)  # (N, M)
            grad_bias = grad_mixed.sum(1, keepdim=True)  # (N, 1)
            w = weight.to(matmul_dtype)
            gm = grad_mixed.to(matmul_dtype)
            grad_weight = torch.mm(gm, c_in.T).to(weight.dtype)  # (N, N)
            if w.dtype == g.dtype:
                g = g.addmm_(w.T, gm) if owned else torch.addmm(g, w.T, gm)  # g + Wᵀ grad_mixed
            else:
                back = torch.mm(w.T, gm)  # (N, M) in the matmul dtype
                g = g.add_(back) if owned else g + back
            owned = True
            grads[4 * k:4 * k + 4] = [grad_weight, grad_bias, grad_gamma, grad_beta]
        return (g, None, None, None, *grads)


def _time_mix_blocks(c: torch.Tensor, features: int, eps: float, matmul_dtype: torch.dtype,
                     params: tuple[torch.Tensor, ...], saved: list | None) -> torch.Tensor:
    """The forward of `time_mix_stack`; appends (matmul input, matmul output, LayerNorm mean,
    rstd) of every block to `saved` unless it is None."""
    for k in range(0, len(params), 4):
        weight, _, gamma, beta = params[k:k + 4]
        c_in = c.to(matmul_dtype)  # (N, M); c itself where the dtypes agree
        # The bias b_k (N, 1) is constant over each row of D features that the LayerNorm then
        # centres, so LayerNorm_D(W c + b) = LayerNorm_D(W c): it is left out of the forward (its
        # gradient, which is zero up to rounding, is still computed in the backward).
        product = torch.mm(weight.to(matmul_dtype), c_in)  # (N, M)
        mixed = product.to(c.dtype)  # float32 under autocast, for the LayerNorm
        y, mean, rstd = torch.native_layer_norm(mixed.view(-1, features), [features], gamma, beta, eps)
        if saved is not None:
            saved += [c_in, product, mean, rstd]  # in bf16, the product takes half the memory
        c = y.view(c.shape).add_(c)  # (N, M): the residual
    return c


def time_mix_stack(c: torch.Tensor, features: int, eps: float, weights: list[torch.Tensor],
                   biases: list[torch.Tensor], gammas: list[torch.Tensor],
                   betas: list[torch.Tensor]) -> torch.Tensor:
    """K residual time-mixing blocks, c + LayerNorm_D(W_k c + b_k), on c (N, B * D) -> (N, B * D).

    c holds B windows of N frames x D features with the frames as rows: c[n, b * D + d]. W_k is
    (N, N), b_k (N, 1), the LayerNorm's gamma_k and beta_k (D,) with epsilon `eps`. The same
    function as the MLP's TimeMLPBlock stack on (B, N, D) (LayerNorm over features, no dropout),
    whose batch of B (N, N) @ (N, D) matmuls becomes one (N, N) @ (N, B * D) matmul here.

    Dtypes: under autocast (c's device) the matmuls take the autocast dtype and everything else,
    the residual stream included, stays in float32, as the plain blocks do under autocast
    (a float32 bias is added to each matmul's output there); otherwise everything runs in c's
    dtype. With gradients needed the stack is one autograd node (_TimeMixStack)."""
    device = c.device.type
    if torch.is_autocast_enabled(device):
        matmul_dtype = torch.get_autocast_dtype(device)
        c = c.float()
    else:
        matmul_dtype = c.dtype
    params = tuple(t for block in zip(weights, biases, gammas, betas) for t in block)
    with torch.autocast(device, enabled=False):
        if torch.is_grad_enabled() and (c.requires_grad or any(p.requires_grad for p in params)):
            return _TimeMixStack.apply(c.contiguous(), features, eps, matmul_dtype, *params)
        return _time_mix_blocks(c.contiguous(), features, eps, matmul_dtype, params, None)
