"""The mlp's fast path (the (N, B * D) layout and layers.time_mix_stack) computes the plain
module's function: the same outputs and gradients as `MLP.reference_forward`, the same
parameters and state_dict, the same FLOP count."""

import pytest
import torch

from motionpred import models
from motionpred.models import mlp

# (num_joints, src_len, tgt_len): the 3D-position benchmark (D = 75, 50 -> 25) and CMU (D = 114)
SHAPES = [(25, 50, 25), (38, 120, 24)]
BATCH = 3
FLOAT32_RTOL = 1e-5  # relative error (norm-wise) of outputs and gradients in float32
BF16_RTOL = 2e-2  # the same under bf16 autocast (measured <= 9.4e-3: a few units of 2^-8 after 48 blocks)


def build(num_joints: int, src_len: int, tgt_len: int, **hparams) -> mlp.MLP:
    """The default mlp with every parameter random, so that every path carries a signal (the
    output layer starts at zero; LayerNorm at gamma 1, beta 0; the block biases at 0)."""
    torch.manual_seed(0)
    model = models.build("mlp", num_joints, 3, src_len, tgt_len, **hparams)
    with torch.no_grad():
        for name, param in model.named_parameters():
            if name.endswith("norm.weight"):
                param.uniform_(0.5, 1.5)
            elif not param.any():
                param.normal_(0.0, 0.1)
    return model


def run(model: mlp.MLP, src: torch.Tensor, fast: bool, bf16: bool = False,
        seed: int = 1) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Output and gradients (of every parameter and of src) of a loss on the output."""
    model.zero_grad(set_to_none=True)
    src = src.detach().requires_grad_(True)
    torch.manual_seed(seed)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        # training goes through forward (which takes the fast path where it applies); in eval mode
        # forward is the plain module, so the fast path is called directly to compare it
        out = (model(src) if model.training else model.fast_forward(src)) if fast else model.reference_forward(src)
    target = torch.randn(out.shape, generator=torch.Generator().manual_seed(seed))
    (out.float() - target).square().mean().backward()
    grads = {name: p.grad.clone() for name, p in model.named_parameters()}
    grads["src"] = src.grad.clone()
    return out.detach().float(), grads


def rel(got: torch.Tensor, want: torch.Tensor) -> float:
    return ((got.float() - want.float()).norm() / want.float().norm()).item()


def block_bias(name: str) -> bool:
    return name.startswith("blocks.") and name.endswith(".bias") and ".norm." not in name


def assert_same(fast: tuple, reference: tuple, rtol: float, what: str) -> None:
    (out_f, grads_f), (out_r, grads_r) = fast, reference
    assert rel(out_f, out_r) < rtol, f"{what}: output relative error {rel(out_f, out_r):.2e}"
    scale = max(g.norm().item() for g in grads_r.values())
    for name, want in grads_r.items():
        got = grads_f[name]
        if block_bias(name):
            # LayerNorm over features removes a constant per frame, so the true gradient of a
            # block's bias is zero: both paths give rounding noise, far below the others
            assert got.norm() < rtol * scale and want.norm() < rtol * scale, \
                f"{what}: {name} gradient norms {got.norm():.2e}, {want.norm():.2e} (scale {scale:.2e})"
            continue
        assert rel(got, want) < rtol, f"{what}: {name} gradient relative error {rel(got, want):.2e}"


@pytest.mark.parametrize("num_joints,src_len,tgt_len", SHAPES)
@pytest.mark.parametrize("train", [True, False])
def test_fast_path_equals_the_plain_module_float32(num_joints, src_len, tgt_len, train):
    model = build(num_joints, src_len, tgt_len).train(train)
    src = torch.randn(BATCH, src_len, num_joints * 3)
    assert_same(run(model, src, fast=True), run(model, src, fast=False), FLOAT32_RTOL,
                f"D={num_joints * 3} train={train}")


@pytest.mark.parametrize("num_joints,src_len,tgt_len", SHAPES)
@pytest.mark.parametrize("train", [True, False])
def test_fast_path_equals_the_plain_module_under_bf16_autocast(num_joints, src_len, tgt_len, train):
    model = build(num_joints, src_len, tgt_len).train(train)
    src = torch.randn(BATCH, src_len, num_joints * 3)
    fast, plain = run(model, src, fast=True, bf16=True), run(model, src, fast=False, bf16=True)
    assert_same(fast, plain, BF16_RTOL, f"bf16 D={num_joints * 3} train={train}")
    # and as close to the float32 function as autocast's own result is
    exact = run(model, src, fast=False)[0]
    assert rel(fast[0], exact) < 2 * rel(plain[0], exact) + 1e-3, \
        f"bf16 fast {rel(fast[0], exact):.2e} vs plain {rel(plain[0], exact):.2e} from float32"


def test_fast_path_with_bf16_weights_as_inference_copy():
    num_joints, src_len, tgt_len = SHAPES[0]
    model = build(num_joints, src_len, tgt_len).to(torch.bfloat16).eval()
    src = torch.randn(BATCH, src_len, num_joints * 3, dtype=torch.bfloat16)
    with torch.no_grad():
        fast, plain = model.fast_forward(src), model.reference_forward(src)
    assert fast.dtype == torch.bfloat16
    assert rel(fast, plain) < BF16_RTOL


def test_no_grad_equals_the_training_node():
    """Without gradients the stack runs without saving anything: the same numbers."""
    model = build(*SHAPES[0]).eval()
    src = torch.randn(BATCH, SHAPES[0][1], 75)
    with torch.no_grad():
        quiet = model.fast_forward(src)
    assert torch.equal(quiet, model.fast_forward(src).detach())


def test_prediction_runs_the_plain_module():
    """The fast path is a training detail: in eval mode (prediction, export) forward is
    reference_forward, the plain module that exporters trace."""
    model = build(*SHAPES[0]).eval()

    def refuse(src):
        raise AssertionError("the fast path ran in eval mode")

    model.fast_forward = refuse
    src = torch.randn(BATCH, SHAPES[0][1], 75)
    with torch.no_grad():
        assert torch.equal(model(src), model.reference_forward(src))


@pytest.mark.parametrize("hparams", [{"norm_axis": "time"}, {"dropout": 0.2}])
def test_other_configs_train_through_the_plain_module(hparams):
    model = build(5, 12, 6, num_blocks=3, input_frames=10, **hparams).train()
    src = torch.randn(BATCH, 12, 15)
    assert torch.equal(run(model, src, fast=True)[0], run(model, src, fast=False)[0])


def test_state_dict_and_flops_do_not_depend_on_the_path():
    model = build(*SHAPES[0])
    keys = {"feature_in.weight", "feature_in.bias", "feature_out.weight", "feature_out.bias",
            "time_out.weight", "time_out.bias"}
    for k in range(mlp.Config().num_blocks):
        keys |= {f"blocks.{k}.weight", f"blocks.{k}.bias", f"blocks.{k}.norm.weight",
                 f"blocks.{k}.norm.bias"}
    assert set(model.state_dict()) == keys
    twin = models.build("mlp", 25, 3, 50, 25)
    twin.load_state_dict(model.state_dict())  # strict: a checkpoint of either loads into both
    fast_flops = models.flops_per_window(model)
    model.fast_path = False
    assert models.flops_per_window(model) == fast_flops


def test_a_wrong_input_shape_fails_as_in_the_plain_module():
    model = build(5, 12, 6, num_blocks=2, input_frames=10)
    short = torch.randn(BATCH, 8, 15)  # fewer than the 10 frames the model reads
    with pytest.raises(RuntimeError):
        model.reference_forward(short)
    with pytest.raises(RuntimeError):
        model(short)


@pytest.mark.parametrize("threads", [1, 2])
def test_both_layer_norm_backward_forms_agree(monkeypatch, threads):
    """On one CPU thread the stack's backward uses torch's LayerNorm kernel for gamma's and beta's
    gradients too, on several its own column sums: both are the plain module's gradients."""
    monkeypatch.setattr(torch, "get_num_threads", lambda: threads)
    model = build(*SHAPES[0])
    src = torch.randn(BATCH, SHAPES[0][1], 75)
    assert_same(run(model, src, fast=True), run(model, src, fast=False), FLOAT32_RTOL,
                f"{threads} thread(s)")
