"""Models: a registry from name to class, and a FLOP estimate.

Every model is a plain nn.Module built as ``Model(num_joints, joint_dim, src_len, tgt_len,
**hparams)``, whose hparams are the fields of its module's ``Config`` dataclass, and maps
z-normalised observed frames (B, src_len, D) to predicted frames (B, tgt_len, D), with
D = num_joints * joint_dim and joint j's features at j * joint_dim .. j * joint_dim + joint_dim - 1.
Models with ``teacher_forcing = True`` also take ``forward(src, tgt, teacher_forcing_ratio)``.

    model = build("st_attention", 24, 3, 120, 24, hidden=128)
    config_class("st_attention")()  # the defaults, as a dataclass
"""

from __future__ import annotations

import copy
import dataclasses
from math import prod

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from motionpred.errors import MotionpredError
from motionpred.models import gcn, mlp, rnn, seq2seq, st_attention, transformer_encoder, zero_velocity

MODELS: dict[str, type[nn.Module]] = {
    "zero_velocity": zero_velocity.ZeroVelocity,
    "rnn": rnn.RNN,
    "seq2seq": seq2seq.Seq2Seq,
    "transformer_encoder": transformer_encoder.TransformerEncoderLSTM,
    "st_attention": st_attention.STAttention,
    "mlp": mlp.MLP,
    "gcn": gcn.GCN,
}


class UnknownHparamError(MotionpredError, TypeError):
    """A hyperparameter that the model's Config does not have."""


class HparamValueError(MotionpredError, ValueError):
    """A hyperparameter value (or combination, e.g. heads not dividing hidden) the model refuses."""


def names() -> list[str]:
    """The registered model names, sorted."""
    return sorted(MODELS)


def model_class(name: str) -> type[nn.Module]:
    """The class registered under `name`; MotionpredError listing the known names otherwise."""
    try:
        return MODELS[name]
    except KeyError:
        raise MotionpredError(f"unknown model {name!r}; known models: "
                              f"{', '.join(names())}") from None


def config_class(name: str) -> type:
    """The Config dataclass of model `name` (its fields are the model's hparams)."""
    return model_class(name).config_type


def build(name: str, num_joints: int, joint_dim: int, src_len: int, tgt_len: int,
          **hparams) -> nn.Module:
    """Build model `name` for D = num_joints * joint_dim features, src_len observed and tgt_len
    predicted frames. hparams are fields of ``config_class(name)``; unknown ones raise
    UnknownHparamError (a MotionpredError and a TypeError) naming them and the known ones; values
    the model refuses raise HparamValueError (a MotionpredError and a ValueError)."""
    cls = model_class(name)
    known = [field.name for field in dataclasses.fields(cls.config_type)]
    unknown = sorted(set(hparams) - set(known))
    if unknown:
        raise UnknownHparamError(f"model {name!r} has no hparam(s) {', '.join(unknown)}; "
                                 f"known: {', '.join(known) or '(none)'}")
    sizes = {"num_joints": num_joints, "joint_dim": joint_dim, "src_len": src_len,
             "tgt_len": tgt_len}
    for size_name, value in sizes.items():
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"{size_name} must be a positive int, got {value!r}")
    try:
        return cls(num_joints, joint_dim, src_len, tgt_len, **hparams)
    except HparamValueError:
        raise
    except ValueError as err:  # the model's own checks: a user error, reported without traceback
        raise HparamValueError(f"model {name!r}: {err}") from None


# FlopCounterMode (torch 2.13) has no formula for two CPU kernels these models reach: the oneDNN
# LSTM layer and the CPU flash-attention kernel, so they are counted here.

def _lstm_layer_flops(input, weight_ih, weight_hh, *args, out_shape=None, **kwargs) -> int:
    """aten.mkldnn_rnn_layer: one LSTM layer over input (L, B, in) (or batch-first (B, L, in)).
    Per step the gates are x W_ihᵀ + h W_hhᵀ: 2 * (in + hidden) * 4 hidden per example."""
    steps_times_batch = prod(input[:-1])
    gates, input_size = weight_ih
    hidden = weight_hh[1]
    return 2 * steps_times_batch * gates * (input_size + hidden)


def _cpu_attention_flops(query, key, value, *args, out_shape=None, **kwargs) -> int:
    """aten._scaled_dot_product_flash_attention_for_cpu: q (B, h, L, e), k (B, h, S, e),
    v (B, h, S, ev): Q Kᵀ and softmax(.) V."""
    batch_heads = prod(query[:-2])
    length, head_dim = query[-2], query[-1]
    source = key[-2]
    value_dim = value[-1]
    return 2 * batch_heads * length * source * (head_dim + value_dim)


def _extra_flop_formulas() -> dict:
    formulas = {}
    aten = torch.ops.aten
    if hasattr(aten, "mkldnn_rnn_layer"):
        formulas[aten.mkldnn_rnn_layer] = _lstm_layer_flops
    if hasattr(aten, "_scaled_dot_product_flash_attention_for_cpu"):
        formulas[aten._scaled_dot_product_flash_attention_for_cpu] = _cpu_attention_flops
    return formulas


def flops_per_window(model: nn.Module) -> int:
    """Floating-point operations (2 per multiply-add) of one forward pass on one window.

    Counts matmuls, linears, attention and LSTM gates (elementwise work is left out, as is
    usual when comparing with a machine's matmul rate) by running a float32 CPU copy of the
    model once, in eval mode with gradients on, on a (1, src_len, D) input. Gradients stay on so
    that nn.TransformerEncoderLayer takes its plain path, whose ops the counter sees, and not its
    fused inference kernel; eval mode with no target means no teacher forcing. A training step
    costs about 3x this (forward plus a backward of twice the work).
    """
    replica = copy.deepcopy(model).to(device="cpu", dtype=torch.float32).eval()
    replica.requires_grad_(True)
    features = replica.num_joints * replica.joint_dim
    window = torch.zeros(1, replica.src_len, features)
    counter = FlopCounterMode(display=False, custom_mapping=_extra_flop_formulas())
    with counter, torch.enable_grad():
        replica(window)
    return int(counter.get_total_flops())


__all__ = ["MODELS", "HparamValueError", "UnknownHparamError", "build", "config_class", "flops_per_window",
           "model_class", "names"]
