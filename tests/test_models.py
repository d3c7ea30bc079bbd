"""Models: the contract every registered model keeps (shapes, gradients, batched == single,
determinism), each model's own promises, the registry and the FLOP estimate.

Sizes are small so the file runs in seconds on two CPU cores; one test builds every model at its
default config on the paper's sizes (24 joints x 3, 120 -> 24 frames)."""

from __future__ import annotations

import dataclasses
import inspect
import math

import numpy as np
import pytest
import scipy.fft
import torch
from torch import nn

from motionpred import machine, models
from motionpred.errors import MotionpredError
from motionpred.models import mlp, seq2seq



@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Tiny tensors gain nothing from threads, and on a busy machine OpenMP barriers make them
    slow; restored afterwards so other test modules are unaffected."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# Small hparams per model, so that every test is fast. A model missing here fails loudly.
SMALL = {
    "zero_velocity": {},
    "rnn": {"hidden": 16},
    "seq2seq": {"hidden": 16},
    "transformer_encoder": {"hidden": 16, "heads": 2, "num_layers": 1},
    "st_attention": {"hidden": 16, "heads": 2, "ff_hidden": 32, "temporal_layers": 1,
                     "spatial_layers": 1},
    "mlp": {"num_blocks": 3, "input_frames": 20},
    "gcn": {"hidden": 16, "num_blocks": 1, "input_frames": 8},
}
# Variants of st_attention beyond the paper's configuration, run by the generic tests too.
VARIANTS = {
    "st_attention[joints]": ("st_attention", {**SMALL["st_attention"], "spatial": "joints",
                                              "joint_hidden": 8}),
    "st_attention[residual,last]": ("st_attention", {**SMALL["st_attention"], "residual": True,
                                                     "output_frames": "last",
                                                     "attention_dropout": None}),
    "rnn[2 layers]": ("rnn", {"hidden": 16, "num_layers": 2, "dropout": 0.1}),
    "mlp[time norm]": ("mlp", {"num_blocks": 3, "input_frames": 20, "norm_axis": "time"}),
    "gcn[10 coefficients, no dropout]": ("gcn", {"hidden": 16, "num_blocks": 2, "input_frames": 8,
                                                 "dct_coefficients": 10, "dropout": 0.0}),
}
CASES = {name: (name, SMALL[name]) for name in models.names()} | VARIANTS
WITH_PARAMS = [case for case, (name, _) in CASES.items() if name != "zero_velocity"]
# Models whose output is, by design, an offset from the last observed frame, zero at init.
RESIDUAL_AT_INIT = {
    "rnn": {}, "seq2seq": {}, "transformer_encoder": {}, "mlp": {}, "gcn": {},
    "st_attention": {"residual": True},
}
SHAPES = [(24, 3), (15, 9), (5, 6)]  # (num_joints, joint_dim): axis-angle, rotmat, 6D
LENGTHS = [(120, 24), (50, 10)]  # (src_len, tgt_len)


def build_case(case: str, num_joints: int = 5, joint_dim: int = 3, src_len: int = 12,
               tgt_len: int = 6) -> nn.Module:
    name, hparams = CASES[case]
    torch.manual_seed(0)
    return models.build(name, num_joints, joint_dim, src_len, tgt_len, **hparams)


def randomize_zero_tensors(model: nn.Module) -> None:
    """Give zero-initialised weights (residual output layers) random values, so that every
    parameter upstream of them can receive a nonzero gradient."""
    with torch.no_grad():
        for param in model.parameters():
            if not param.any():
                param.normal_(0.0, 0.1)


def test_every_model_has_a_small_config():
    assert sorted(SMALL) == models.names()


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("num_joints,joint_dim", SHAPES)
@pytest.mark.parametrize("src_len,tgt_len", LENGTHS)
def test_output_shape_and_finite(case, num_joints, joint_dim, src_len, tgt_len):
    model = build_case(case, num_joints, joint_dim, src_len, tgt_len)
    src = torch.randn(2, src_len, num_joints * joint_dim)
    out = model(src)
    assert out.shape == (2, tgt_len, num_joints * joint_dim)
    assert torch.isfinite(out).all()


@pytest.mark.parametrize("name", models.names())
def test_default_config_on_paper_sizes(name):
    torch.manual_seed(0)
    model = models.build(name, 24, 3, 120, 24).eval()
    with torch.no_grad():
        out = model(torch.randn(2, 120, 72))
    assert out.shape == (2, 24, 72)
    assert torch.isfinite(out).all()


@pytest.mark.parametrize("case", WITH_PARAMS)
def test_every_parameter_gets_a_gradient(case):
    model = build_case(case).train()
    randomize_zero_tensors(model)
    src = torch.randn(3, 12, 15)
    kwargs = {}
    if model.teacher_forcing:  # exercise the teacher-forced path too
        kwargs = {"tgt": torch.randn(3, 6, 15), "teacher_forcing_ratio": 0.5}
    model(src, **kwargs).square().mean().backward()
    for param_name, param in model.named_parameters():
        assert param.grad is not None, f"{case}: {param_name} gets no gradient"
        assert torch.isfinite(param.grad).all(), f"{case}: {param_name} has a non-finite gradient"
        assert param.grad.any(), f"{case}: {param_name} has an all-zero gradient"


@pytest.mark.parametrize("case", CASES)
def test_batched_equals_single(case):
    model = build_case(case).eval()
    randomize_zero_tensors(model)
    src = torch.randn(4, 12, 15)
    with torch.no_grad():
        batched = model(src)
        single = torch.cat([model(src[i:i + 1]) for i in range(len(src))])
    torch.testing.assert_close(batched, single, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("case", CASES)
def test_deterministic_in_eval(case):
    model = build_case(case).eval()
    src = torch.randn(2, 12, 15)
    with torch.no_grad():
        torch.testing.assert_close(model(src), model(src), atol=0.0, rtol=0.0)


@pytest.mark.parametrize("case", CASES)
def test_bf16_autocast_and_float64(case):
    """Training may run under CPU bf16 autocast; fairmotion's protocol runs in float64.

    Only where the CPU has bf16 matrix products (`machine.native_bf16`; training uses autocast
    only there): without them oneDNN has no bf16 LSTM at all ("could not create a primitive
    descriptor"), and the other models' products run hundreds of times slower."""
    model = build_case(case).train()
    src, tgt = torch.randn(2, 12, 15), torch.randn(2, 6, 15)
    kwargs = {"tgt": tgt, "teacher_forcing_ratio": 0.5} if model.teacher_forcing else {}
    if machine.native_bf16(torch.device("cpu")):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = model(src, **kwargs)
        assert torch.isfinite(out.float()).all()
        if out.requires_grad:
            out.float().square().mean().backward()
    model = model.double().eval()
    with torch.no_grad():
        assert model(src.double()).dtype == torch.float64


def test_zero_velocity_repeats_the_last_frame():
    model = models.build("zero_velocity", 5, 3, 12, 6)
    src = torch.randn(2, 12, 15)
    out = model(src)
    assert torch.equal(out, src[:, -1:].expand(2, 6, 15))
    assert list(model.parameters()) == []


@pytest.mark.parametrize("name", sorted(RESIDUAL_AT_INIT))
def test_residual_models_start_at_zero_velocity(name):
    model = models.build(name, 5, 3, 12, 6, **{**SMALL[name], **RESIDUAL_AT_INIT[name]}).eval()
    src = torch.randn(2, 12, 15)
    with torch.no_grad():
        torch.testing.assert_close(model(src), src[:, -1:].expand(2, 6, 15), atol=1e-6, rtol=0.0)


def test_st_attention_paper_model_is_not_residual_at_init():
    model = models.build("st_attention", 5, 3, 12, 6, **SMALL["st_attention"]).eval()
    src = torch.randn(2, 12, 15)
    with torch.no_grad():
        assert not torch.allclose(model(src), src[:, -1:].expand(2, 6, 15), atol=1e-2)


# -- teacher forcing -----------------------------------------------------------------------------

TEACHER_FORCED = [name for name in models.names() if models.model_class(name).teacher_forcing]


def test_teacher_forcing_flags():
    assert set(TEACHER_FORCED) == {"rnn", "seq2seq", "transformer_encoder"}


@pytest.mark.parametrize("name", TEACHER_FORCED)
def test_teacher_forcing_reads_the_target_and_only_the_past(name):
    model = models.build(name, 5, 3, 12, 6, **SMALL[name]).eval()
    randomize_zero_tensors(model)
    src, tgt = torch.randn(2, 12, 15), torch.randn(2, 6, 15)
    with torch.no_grad():
        free = model(src)
        forced = model(src, tgt, teacher_forcing_ratio=1.0)
        assert not torch.allclose(free, forced)
        # ratio 0 ignores the target: the autoregressive prediction
        torch.testing.assert_close(model(src, tgt, teacher_forcing_ratio=0.0), free)
        # frame t may read tgt[:, :t] only: changing tgt[:, k] leaves frames 0..k unchanged
        for k in range(6):
            changed = tgt.clone()
            changed[:, k] += 1.0
            again = model(src, changed, teacher_forcing_ratio=1.0)
            torch.testing.assert_close(again[:, : k + 1], forced[:, : k + 1])
            if k < 5:
                assert not torch.allclose(again[:, k + 1], forced[:, k + 1])


def naive_seq2seq(model: seq2seq.Seq2Seq, src: torch.Tensor, tgt: torch.Tensor,
                  teacher: list[bool]) -> torch.Tensor:
    """A step-by-step reference for seq2seq with residual output."""
    _, state = model.encoder(src)
    step_input = src[:, -1]
    outs = []
    for t in range(tgt.shape[1]):
        if teacher[t]:
            step_input = tgt[:, t - 1]
        hidden, state = model.decoder(step_input.unsqueeze(1), state)
        out = step_input + model.output_layer(hidden[:, 0])
        outs.append(out)
        step_input = out
    return torch.stack(outs, dim=1)


@pytest.mark.parametrize("ratio", [0.0, 0.5, 1.0])
def test_seq2seq_agrees_with_a_step_by_step_loop(ratio):
    model = models.build("seq2seq", 5, 3, 12, 8, hidden=16, num_layers=2).eval()
    randomize_zero_tensors(model)
    src, tgt = torch.randn(2, 12, 15), torch.randn(2, 8, 15)
    torch.manual_seed(3)
    teacher = seq2seq.teacher_forcing_schedule(8, ratio)
    torch.manual_seed(3)
    with torch.no_grad():
        out = model(src, tgt, teacher_forcing_ratio=ratio)
        expected = naive_seq2seq(model, src, tgt, teacher)
    torch.testing.assert_close(out, expected, atol=1e-5, rtol=1e-5)


def test_teacher_forcing_schedule():
    assert seq2seq.teacher_forcing_schedule(4, 0.0) == [False] * 4
    assert seq2seq.teacher_forcing_schedule(4, 1.0) == [False, True, True, True]
    torch.manual_seed(0)
    draws = seq2seq.teacher_forcing_schedule(2000, 0.3)
    assert draws[0] is False
    assert 0.25 < sum(draws) / 2000 < 0.35


def test_teacher_forcing_without_target_raises():
    model = models.build("seq2seq", 5, 3, 12, 6, hidden=16)
    with pytest.raises(ValueError, match="needs tgt"):
        model(torch.randn(2, 12, 15), teacher_forcing_ratio=0.5)
    with pytest.raises(ValueError, match="shape"):
        model(torch.randn(2, 12, 15), torch.randn(2, 5, 15), teacher_forcing_ratio=0.5)


# -- st_attention --------------------------------------------------------------------------------

def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def test_st_attention_paper_parameter_count():
    model = models.build("st_attention", 24, 3, 120, 24)
    count = parameter_count(model)
    assert abs(count - 2.0e6) <= 0.1 * 2.0e6, count


def test_st_attention_validates_heads_against_src_len():
    with pytest.raises(ValueError, match="divide"):
        models.build("st_attention", 24, 3, 122, 24, spatial_heads=4)  # 122 frames, 4 heads
    # by default the channels stack takes the largest divisor of S up to `heads`: 122 -> 2
    assert models.build("st_attention", 24, 3, 122, 24).spatial.layers[0].self_attn.heads == 2
    assert models.build("st_attention", 24, 3, 120, 24).spatial.layers[0].self_attn.heads == 4
    # the joint stack does not attend with src_len as width, so 122 frames are fine there
    models.build("st_attention", 5, 3, 122, 24, **{**SMALL["st_attention"], "spatial": "joints",
                                                   "joint_hidden": 8})
    with pytest.raises(ValueError, match="tgt_len"):
        models.build("st_attention", 5, 3, 12, 13, **SMALL["st_attention"])


def test_st_attention_attention_dropout_option():
    from motionpred.models.layers import SelfAttention

    def attention_dropouts(model: nn.Module) -> set[float]:
        return {m.dropout for m in model.modules() if isinstance(m, SelfAttention)}

    default = models.build("st_attention", 5, 3, 12, 6, **SMALL["st_attention"])
    assert attention_dropouts(default) == {0.0}
    paper = models.build("st_attention", 5, 3, 12, 6, **SMALL["st_attention"],
                         attention_dropout=None)
    assert attention_dropouts(paper) == {0.1}  # the paper's nn.TransformerEncoderLayer behaviour
    assert {m.dropout for m in paper.modules() if hasattr(m, "linear1")} == {0.1}


def reference_st_attention(model: nn.Module, src: torch.Tensor) -> torch.Tensor:
    """The paper's forward computed at all S positions, sliced at the very end."""
    embedded = model.embed(src) + model.position
    z = model.temporal(embedded) + model.spatial(embedded.transpose(1, 2)).transpose(1, 2)
    z = model.ff_norm(z + model.ff_out(torch.relu(model.ff_in(z))))
    return model.output_layer(z)


@pytest.mark.parametrize("output_frames", ["first", "last"])
def test_st_attention_reads_the_chosen_output_positions(output_frames):
    model = models.build("st_attention", 5, 3, 12, 6, **SMALL["st_attention"],
                         output_frames=output_frames).eval()
    src = torch.randn(2, 12, 15)
    with torch.no_grad():
        full = reference_st_attention(model, src)  # (B, S, D)
        out = model(src)
    expected = full[:, :6] if output_frames == "first" else full[:, -6:]
    torch.testing.assert_close(out, expected, atol=1e-5, rtol=1e-5)


def test_st_attention_joint_stack_reaches_every_output_position():
    """With spatial='joints' the joint stack feeds the temporal stack, so one joint of one
    observed frame moves every predicted frame, and the joint stack is what sees it."""
    model = models.build("st_attention", 5, 3, 12, 6, **SMALL["st_attention"], spatial="joints",
                         joint_hidden=8).eval()
    src = torch.randn(1, 12, 15)
    moved = src.clone()
    moved[:, 9, 3:6] += 1.0  # joint 1 of an observed frame outside the first 6 positions
    with torch.no_grad():
        change = (model(src) - model(moved)).abs().amax(dim=-1)  # (1, T)
        assert (change > 1e-4).all(), change
        joint_features = model._spatial_joints(src)  # (1, S, H)
        assert not torch.allclose(joint_features[:, 9], model._spatial_joints(moved)[:, 9])


# -- mlp -----------------------------------------------------------------------------------------

def test_dct_matrix_is_orthonormal_and_matches_scipy():
    n = 17
    dct = mlp.dct_matrix(n).double()
    torch.testing.assert_close(dct @ dct.T, torch.eye(n, dtype=torch.float64), atol=1e-6, rtol=0)
    expected = scipy.fft.dct(np.eye(n), norm="ortho", axis=0)
    np.testing.assert_allclose(dct.numpy(), expected, atol=1e-6)


@pytest.mark.parametrize("name, hparams", [("mlp", {"num_blocks": 2}), ("gcn", {"hidden": 16, "num_blocks": 1})])
def test_dct_models_use_only_the_last_input_frames(name, hparams):
    model = models.build(name, 5, 3, 30, 6, input_frames=10, **hparams).eval()
    randomize_zero_tensors(model)
    src = torch.randn(2, 30, 15)
    early_changed = src.clone()
    early_changed[:, :20] += 1.0
    with torch.no_grad():
        torch.testing.assert_close(model(src), model(early_changed))
        assert not torch.allclose(model(src), src[:, -1:].expand(2, 6, 15))  # it does predict


def test_mlp_default_parameter_count_is_simlpe_sized():
    count = parameter_count(models.build("mlp", 24, 3, 120, 24))
    assert 0.1e6 <= count <= 0.2e6, count


# -- gcn -----------------------------------------------------------------------------------------

def test_gcn_truncated_dct_is_the_low_frequency_projection():
    """With K < N + T coefficients an untrained model (zero output layer) returns the padded
    input's projection onto the K lowest DCT frequencies, computed here with scipy."""
    n, t, k = 8, 6, 5
    model = models.build("gcn", 2, 3, 12, t, hidden=8, num_blocks=1, input_frames=n,
                         dct_coefficients=k).eval()
    src = torch.randn(3, 12, 6, dtype=torch.float64)
    padded = torch.cat([src[:, -n:], src[:, -1:].expand(3, t, 6)], dim=1).numpy()  # (B, N + T, D)
    coefficients = scipy.fft.dct(padded, norm="ortho", axis=1)
    coefficients[:, k:] = 0.0
    expected = scipy.fft.idct(coefficients, norm="ortho", axis=1)[:, n:]
    with torch.no_grad():
        out = model.double()(src)
    np.testing.assert_allclose(out.numpy(), expected, atol=1e-6)  # the DCT basis is float32


def test_gcn_linear_skip_adds_a_linear_map_of_the_observed_frames():
    """With the network's output layer at zero the model is x_N + L (x - x_N): here L is set to
    constant-velocity extrapolation, x_N + (t + 1)(x_N - x_{N-1})."""
    n, t = 6, 4
    model = models.build("gcn", 2, 3, 10, t, hidden=8, num_blocks=1, input_frames=n, linear_skip=True).eval()
    with torch.no_grad():
        model.skip.zero_()
        model.skip[:, n - 2] = -torch.arange(1, t + 1, dtype=torch.float32)
    src = torch.randn(3, 10, 6)
    steps = torch.arange(1, t + 1, dtype=torch.float32).view(1, t, 1)
    expected = src[:, -1:] + steps * (src[:, -1:] - src[:, -2:-1])
    with torch.no_grad():
        torch.testing.assert_close(model(src), expected, atol=1e-5, rtol=1e-5)


def test_gcn_without_skip_loads_into_a_model_with_one_unchanged():
    """Weights trained without `linear_skip` (no `skip` tensor) load into a model with it, e.g. to
    fine-tune, as a zero skip: it predicts exactly what they predicted."""
    old = models.build("gcn", 5, 3, 30, 6, hidden=16, num_blocks=1, linear_skip=False).eval()
    randomize_zero_tensors(old)
    new = models.build("gcn", 5, 3, 30, 6, hidden=16, num_blocks=1, linear_skip=True).eval()
    new.load_state_dict(old.state_dict())
    src = torch.randn(2, 30, 15)
    with torch.no_grad():
        torch.testing.assert_close(new(src), old(src), atol=0, rtol=0)
    assert not new.skip.any()


def test_gcn_residual_path_is_not_rounded_under_bf16_autocast():
    """Untrained, the model is zero-velocity; under bfloat16 autocast its DCT round trip stays in
    float32, so it still returns the last frame to float32 precision (bfloat16 would be off by
    about 1e-2 on values of this size)."""
    model = models.build("gcn", 5, 3, 30, 6, hidden=16, num_blocks=1).eval()
    src = 3 * torch.randn(2, 30, 15)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(src)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, src[:, -1:].expand(2, 6, 15), atol=1e-4, rtol=0)


@pytest.mark.parametrize("params", [{}, {"stages": 2, "reencode": True, "linear_skip": True}],
                         ids=["ltd", "reencoding-stages"])
@pytest.mark.parametrize("mode", ["train", "eval"])
def test_gcn_node_major_layers_compute_ltds_function(mode, params):
    """forward (node-major activations, the fused batch norm + tanh) against reference_forward
    (LTD's (B, D, F) layout through nn.BatchNorm1d and torch.tanh), without dropout: the same
    outputs, gradients and running statistics; also with PGBIG's re-encoding stages."""
    import copy

    torch.manual_seed(0)
    model = models.build("gcn", 5, 3, 20, 6, hidden=32, num_blocks=2, input_frames=8, dropout=0.0, **params)
    for layer in (model.layer_out, *model.stage_out):
        for p in layer.parameters():
            nn.init.normal_(p, 0, 0.05)
    if model.skip is not None:
        nn.init.normal_(model.skip, 0, 0.05)
    for _ in range(2):  # running statistics away from their initial values
        model.train()(torch.randn(16, 20, 15))
    reference = copy.deepcopy(model)
    model.train(mode == "train")
    reference.train(mode == "train")
    src = torch.randn(16, 20, 15)
    out, expected = model(src), reference.reference_forward(src)
    torch.testing.assert_close(out, expected, atol=1e-5, rtol=1e-5)
    grad = torch.randn_like(out)
    out.backward(grad)
    expected.backward(grad)
    for (name, p), q in zip(model.named_parameters(), reference.parameters()):
        torch.testing.assert_close(p.grad, q.grad, atol=1e-5 * q.grad.abs().max().item(), rtol=1e-4, msg=name)
    for (name, b), c in zip(model.named_buffers(), reference.buffers()):
        torch.testing.assert_close(b, c, atol=1e-6, rtol=1e-5, msg=name)


def test_gcn_reencoding_stages_start_at_zero_velocity_and_add_the_skip_once():
    """With ``reencode`` each stage reads the DCT of the previous stage's whole output. Untrained
    (zero output layers) the model is still zero-velocity, and with the skip set to constant
    velocity it is x_N + (t + 1)(x_N - x_{N-1}): the skip goes in once, however many stages carry
    it. In training every parameter gets a gradient, the stages' input layers included; without
    stages to re-encode the option is refused."""
    n, t = 6, 4
    model = models.build("gcn", 2, 3, 10, t, hidden=8, num_blocks=3, input_frames=n, stages=3,
                         reencode=True, linear_skip=True).eval()
    assert len(model.stage_in) == 2
    src = torch.randn(3, 10, 6)
    with torch.no_grad():
        torch.testing.assert_close(model(src), src[:, -1:].expand(3, t, 6), atol=1e-5, rtol=0)
        model.skip[:, n - 2] = -torch.arange(1, t + 1, dtype=torch.float32)
        steps = torch.arange(1, t + 1, dtype=torch.float32).view(1, t, 1)
        expected = src[:, -1:] + steps * (src[:, -1:] - src[:, -2:-1])
        torch.testing.assert_close(model(src), expected, atol=1e-5, rtol=1e-5)
        wholes = model(src, full=True)
        assert [w.shape for w in wholes] == [(3, n + t, 6)] * 3
        torch.testing.assert_close(wholes[-1][:, n:], model(src), atol=0, rtol=0)
    for layer in (model.layer_out, *model.stage_out):
        nn.init.normal_(layer.weight, 0.0, 0.1)
    model.train()
    sum(w.square().mean() for w in model(src, full=True)).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())
    with pytest.raises(ValueError, match="reencode needs stages >= 2"):
        models.build("gcn", 2, 3, 10, t, reencode=True)


def test_gcn_tanh_is_torchs():
    from motionpred.models.gcn import _Tanh

    x = torch.linspace(-12, 12, 10001, dtype=torch.float64, requires_grad=True)
    torch.testing.assert_close(_Tanh.apply(x.float()), torch.tanh(x.float()), atol=3e-7, rtol=0)
    assert torch.autograd.gradcheck(_Tanh.apply, (x[::50].detach().requires_grad_(),))


def test_gcn_refuses_more_coefficients_than_frames():
    with pytest.raises(ValueError, match="dct_coefficients must be at most input_frames \\+ tgt_len = 16"):
        models.build("gcn", 5, 3, 30, 6, input_frames=10, dct_coefficients=17)


def test_gcn_default_parameter_count_is_ltd_sized():
    """LTD's CMU 3D sizes (25 joints x 3, 10 + 25 frames, 12 blocks of 256): LTD's 3.18 M
    parameters less the 25 x 75 x 256 of the biases its batch norms cancel, nearly all in the
    25 graph convolutions' 256 x 256 weights and 75 x 75 adjacencies."""
    count = parameter_count(models.build("gcn", 25, 3, 50, 25))
    assert count == 3_179_659 - 25 * 75 * 256, count  # LTD: 3,179,659; the input layer and 24 in blocks


def test_gcn_loads_a_state_dict_with_the_cancelled_biases_to_the_same_function():
    """An LTD-layout state dict (every graph convolution with a bias, as checkpoints saved before
    the biases were dropped) loads strictly, and the model computes what that model computed
    (LTD's layout and modules, the bias added before every batch norm) in eval, with the
    running statistics."""
    import copy

    torch.manual_seed(0)
    model = models.build("gcn", 5, 3, 20, 6, hidden=16, num_blocks=2, input_frames=8, dropout=0.0)
    for _ in range(2):  # running statistics away from their initial values
        model.train()(torch.randn(16, 20, 15))
    for p in model.layer_out.parameters():
        nn.init.normal_(p, 0, 0.05)
    ltd = copy.deepcopy(model)
    layers = [m for m in ltd.modules() if hasattr(m, "norm")]
    assert len(layers) == 5
    with torch.no_grad():
        for layer in layers:  # a trained LTD layer: a bias, and a running mean that tracked y + b
            layer.conv.bias = nn.Parameter(torch.randn(5 * 3, 16))
            layer.norm.running_mean += layer.conv.bias.reshape(-1)
    src = torch.randn(4, 20, 15)
    loaded = models.build("gcn", 5, 3, 20, 6, hidden=16, num_blocks=2, input_frames=8, dropout=0.0)
    loaded.load_state_dict(ltd.state_dict())  # strict
    with torch.no_grad():
        torch.testing.assert_close(loaded.eval()(src), ltd.eval().reference_forward(src), atol=1e-5, rtol=1e-5)


# -- registry ------------------------------------------------------------------------------------

def test_names_and_configs():
    assert models.names() == sorted(["zero_velocity", "rnn", "seq2seq", "transformer_encoder",
                                     "st_attention", "mlp", "gcn"])
    for name in models.names():
        config = models.config_class(name)
        assert dataclasses.is_dataclass(config)
        model = models.build(name, 5, 3, 12, 6, **dataclasses.asdict(config(**SMALL[name])))
        assert isinstance(model, nn.Module)


@pytest.mark.parametrize("name", models.names())
def test_every_config_field_has_a_comment(name):
    source = inspect.getsource(models.config_class(name))
    for field in dataclasses.fields(models.config_class(name)):
        lines = [line for line in source.splitlines() if line.strip().startswith(f"{field.name}:")]
        assert len(lines) == 1, f"{name}.Config.{field.name}: declaration not found"
        index = source.splitlines().index(lines[0])
        above = source.splitlines()[index - 1].strip()
        assert "#" in lines[0] or above.startswith("#"), \
            f"{name}.Config.{field.name} has no comment"


def test_unknown_model_lists_the_known_ones():
    with pytest.raises(MotionpredError) as info:
        models.build("lstm", 5, 3, 12, 6)
    for name in models.names():
        assert name in str(info.value)
    with pytest.raises(MotionpredError):
        models.config_class("lstm")


def test_unknown_hparam_is_named():
    with pytest.raises(TypeError, match="hiden"):
        models.build("seq2seq", 5, 3, 12, 6, hiden=16)
    with pytest.raises(MotionpredError, match="hiden"):
        models.build("seq2seq", 5, 3, 12, 6, hiden=16)
    # the model classes themselves reject it too
    with pytest.raises(TypeError, match="hiden"):
        models.MODELS["seq2seq"](5, 3, 12, 6, hiden=16)
    with pytest.raises(TypeError, match="hidden"):
        models.build("zero_velocity", 5, 3, 12, 6, hidden=16)


def test_bad_hparam_values_raise():
    with pytest.raises(ValueError, match="spatial"):
        models.build("st_attention", 5, 3, 12, 6, spatial="bones")
    with pytest.raises(ValueError, match="heads"):
        models.build("transformer_encoder", 5, 3, 12, 6, hidden=10, heads=4)
    with pytest.raises(ValueError, match="src_len"):
        models.build("mlp", 5, 3, 0, 6)


# -- FLOPs ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", models.names())
def test_flops_per_window_is_positive(name):
    model = build_case(name)
    flops = models.flops_per_window(model)
    assert (flops == 0) if name == "zero_velocity" else (flops > 0)


def test_lstm_flops_are_counted():
    """FlopCounterMode misses the CPU LSTM kernel; flops_per_window adds it analytically."""
    features, hidden, src_len, tgt_len = 15, 16, 12, 6
    model = models.build("seq2seq", 5, 3, src_len, tgt_len, hidden=hidden)
    gates = 2 * 4 * (features + hidden) * hidden  # per step
    expected = gates * (src_len + tgt_len) + tgt_len * 2 * hidden * features
    assert models.flops_per_window(model) == expected


def test_st_attention_flops_match_an_analytic_estimate():
    S, T, D, H, ff, post, heads = 120, 24, 72, 256, 512, 1024, 4
    model = models.build("st_attention", 24, 3, S, T)

    def encoder_layer(tokens: int, width: int, queries: int | None = None) -> int:  # multiply-adds
        queries = tokens if queries is None else queries
        keys_values = tokens * 2 * width * width
        per_query = queries * (2 * width * width + 2 * width * ff)  # Q, output projection, feed-forward
        attention = 2 * queries * tokens * width
        return keys_values + per_query + attention

    # the last temporal layer runs its queries only for the T kept positions
    macs = (S * D * H + encoder_layer(S, H) + encoder_layer(S, H, queries=T) + 2 * encoder_layer(H, S)
            + T * (2 * H * post + H * D))
    estimate = 2 * macs
    flops = models.flops_per_window(model)
    assert estimate / 2 <= flops <= estimate * 2, (flops, estimate)
    assert math.isclose(flops, estimate, rel_tol=0.05), (flops, estimate)


@pytest.mark.parametrize("keep", [slice(0, 24), slice(96, 120), slice(5, 29)])
def test_st_attention_last_layer_on_kept_positions_equals_the_full_stack(keep):
    torch.manual_seed(0)
    model = models.build("st_attention", 24, 3, 120, 24, hidden=32, heads=4, ff_hidden=64, dropout=0.0)
    x = torch.randn(3, 120, 32)
    full = model.temporal(x)[:, keep]
    assert torch.allclose(model.temporal(x, keep), full, atol=1e-6)

def _protocol_sizes() -> list[tuple[str, int, int, int]]:
    """(protocol, joints, observed, predicted) for every registered protocol at its default lengths;
    the joints of the protocols' own skeletons (cmu60 uses the CMU benchmark's 38 too)."""
    from motionpred import protocols
    from motionpred.protocols import skeletons

    joints = {"h36m": len(skeletons.h36m_skeleton()), "cmu-li": len(skeletons.cmu_skeleton()),
              "cmu60": len(skeletons.cmu_skeleton()), "amass": len(skeletons.amass_skeleton())}
    return [(name, joints[name], protocols.get(name).src_len, protocols.get(name).tgt_len)
            for name in protocols.names()]


@pytest.mark.parametrize("name", models.names())
@pytest.mark.parametrize("protocol, joints, src_len, tgt_len", _protocol_sizes())
def test_every_model_trains_at_its_defaults_with_every_protocols_lengths(name, protocol, joints, src_len,
                                                                          tgt_len):
    torch.manual_seed(0)
    model = models.build(name, joints, 3, src_len, tgt_len).train()
    src = torch.randn(2, src_len, joints * 3)
    out = model(src)  # (B, T, J*3)
    assert out.shape == (2, tgt_len, joints * 3) and torch.isfinite(out).all()
    if any(p.requires_grad for p in model.parameters()):
        out.square().mean().backward()
