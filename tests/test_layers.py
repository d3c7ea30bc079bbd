"""motionpred.models.layers: the encoder layer equals nn.TransformerEncoderLayer; the dropout is
a correct inverted dropout."""

import pytest
import torch
from torch import nn

from motionpred.models import layers
from motionpred.models.layers import EncoderLayer, EncoderStack, dropout, keep_bits, keep_mask

WIDTH, HEADS, FF = 32, 4, 64


def twin_layers(dtype=torch.float32, p: float = 0.1) -> tuple[nn.Module, EncoderLayer]:
    torch.manual_seed(0)
    reference = nn.TransformerEncoderLayer(WIDTH, HEADS, FF, p, batch_first=True).to(dtype)
    ours = EncoderLayer(WIDTH, HEADS, FF, p, attention_dropout=p).to(dtype)
    ours.load_state_dict(reference.state_dict())  # same keys, same shapes
    return reference, ours


def test_state_dict_keys_and_initial_scales_match_torch():
    reference, ours = twin_layers()
    assert set(reference.state_dict()) == set(EncoderLayer(WIDTH, HEADS, FF, 0.1).state_dict())
    fresh = EncoderLayer(WIDTH, HEADS, FF, 0.1)
    # the same initialisation scheme: xavier-uniform in_proj, zero biases
    bound = (6 / (WIDTH + 3 * WIDTH)) ** 0.5
    assert fresh.self_attn.in_proj_weight.abs().max() <= bound
    assert fresh.self_attn.in_proj_weight.std() > bound / 3
    assert torch.count_nonzero(fresh.self_attn.in_proj_bias) == 0
    assert torch.count_nonzero(fresh.self_attn.out_proj.bias) == 0


@pytest.mark.parametrize("train", [False, True])
def test_layer_equals_nn_transformer_encoder_layer(train):
    reference, ours = twin_layers(torch.float64, p=0.0)  # no dropout: deterministic in train mode
    reference.train(train)
    ours.train(train)
    x = torch.randn(3, 10, WIDTH, dtype=torch.float64, requires_grad=True)
    expected = reference(x)
    got = ours(x)
    assert torch.allclose(got, expected, atol=1e-12), (got - expected).abs().max()
    g_ref = torch.autograd.grad(expected.square().sum(), x)[0]
    g_ours = torch.autograd.grad(ours(x).square().sum(), x)[0]
    assert torch.allclose(g_ours, g_ref, atol=1e-10)


def test_training_with_dropout_equals_torchs_layer_with_the_same_masks(monkeypatch):
    """The CPU training path folds each dropout's scale into the linear layer before it and fuses
    ReLU with the feed-forward's mask: it must equal torch's layer with those masks applied."""
    p = 0.3
    reference, _ = twin_layers(torch.float64, p=p)
    ours = EncoderLayer(WIDTH, HEADS, FF, p, attention_dropout=0.0).to(torch.float64)
    ours.load_state_dict(reference.state_dict())
    ours.train()
    reference.eval()  # its modules, called one by one below without their own dropout
    masks = []

    def recording_keep_bits(shape, p, dtype, device):
        bits, scale = keep_bits(shape, p, dtype, device)
        masks.append((bits != 0).view(3, 10, -1))  # the layer masks (B * L, F) outputs
        return bits, scale

    monkeypatch.setattr(layers, "keep_bits", recording_keep_bits)
    x = torch.randn(3, 10, WIDTH, dtype=torch.float64, requires_grad=True)
    torch.manual_seed(5)
    got = ours(x)
    assert len(masks) == 3 and masks[1].shape == (3, 10, FF)
    scale = 1.0 / (1.0 - round(p * 65536) / 65536)
    attended = reference.self_attn(x, x, x, need_weights=False)[0]
    y = reference.norm1(x + attended * masks[0] * scale)
    hidden = torch.relu(reference.linear1(y)) * masks[1] * scale
    expected = reference.norm2(y + reference.linear2(hidden) * masks[2] * scale)
    assert torch.allclose(got, expected, atol=1e-12), (got - expected).abs().max()
    weights = torch.randn_like(got)
    g_ours = torch.autograd.grad((got * weights).sum(), [x, *ours.parameters()])
    g_ref = torch.autograd.grad((expected * weights).sum(), [x, *reference.parameters()])
    for a, b in zip(g_ours, g_ref):
        assert torch.allclose(a, b, atol=1e-10), (a - b).abs().max()


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32, torch.bfloat16])
def test_keep_bits_are_keep_mask_as_all_or_no_bits(dtype):
    torch.manual_seed(2)
    mask, scale = keep_mask(torch.Size([50, 70]), 0.25, torch.device("cpu"))
    torch.manual_seed(2)
    bits, scale_bits = keep_bits(torch.Size([50, 70]), 0.25, dtype, torch.device("cpu"))
    assert bits.dtype.itemsize == dtype.itemsize and not bits.dtype.is_floating_point
    assert torch.equal(bits != 0, mask) and scale_bits == scale  # the same draws
    assert set(bits.unique().tolist()) == {0, -1}  # -1: every bit set
    x = torch.randn(50, 70).to(dtype)
    assert torch.equal(layers._and(x, bits), torch.where(mask, x, 0))


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_relu_mask_in_place_keeps_nan_and_passes_gradient_only_where_kept_and_positive(dtype):
    z = torch.tensor([-1.0, 0.0, 2.0, 3.0, float("nan"), float("nan")], dtype=dtype)
    leaf = z.clone().requires_grad_()
    mask = torch.tensor([True, True, True, False, True, False])
    bits = mask.to(layers.INT_OF_WIDTH[dtype.itemsize]).neg()
    y = layers._ReluMaskedInPlace.apply(leaf * 1, bits)  # on a non-leaf, as on a linear output
    assert torch.equal(y[:4], torch.tensor([0.0, 0.0, 2.0, 0.0], dtype=dtype))
    assert y[4].isnan() and y[5] == 0  # as torch.relu: NaN passes unless dropped
    (grad,) = torch.autograd.grad(y[:4].sum(), leaf)
    assert torch.equal(grad[:4], torch.tensor([0.0, 0.0, 1.0, 0.0], dtype=dtype))


def test_eval_with_dropout_configured_is_deterministic_and_equals_torch():
    reference, ours = twin_layers()
    reference.eval()
    ours.eval()
    x = torch.randn(2, 7, WIDTH)
    with torch.no_grad():
        assert torch.allclose(ours(x), reference(x), atol=1e-5)
        assert torch.equal(ours(x), ours(x))


def test_stack_keep_equals_slicing_the_full_output():
    torch.manual_seed(1)
    stack = EncoderStack(WIDTH, HEADS, FF, 0.0, None, 3).eval()
    x = torch.randn(2, 15, WIDTH)
    for keep in (slice(0, 4), slice(11, 15), slice(3, 9)):
        assert torch.allclose(stack(x, keep), stack(x)[:, keep], atol=1e-6)


@pytest.mark.parametrize("p", [0.1, 0.5, 0.9])
def test_keep_mask_rate_and_scale(p):
    torch.manual_seed(0)
    mask, scale = keep_mask(torch.Size([400, 1000]), p, torch.device("cpu"))
    assert mask.dtype == torch.bool and mask.shape == (400, 1000)
    dropped = 1.0 - mask.float().mean().item()
    rounded = round(p * 65536) / 65536
    assert abs(dropped - rounded) < 4 * (rounded * (1 - rounded) / mask.numel()) ** 0.5 + 1e-9
    assert scale == pytest.approx(1.0 / (1.0 - rounded), rel=1e-12)


def test_keep_mask_slices_are_independent():
    """The four 16-bit slices of each random draw decide four neighbouring elements: they must
    not be correlated (a sign bit that is never set would show here)."""
    torch.manual_seed(0)
    mask, _ = keep_mask(torch.Size([200_000, 4]), 0.5, torch.device("cpu"))
    m = mask.float()
    for i in range(4):
        assert abs(m[:, i].mean().item() - 0.5) < 0.01
        for j in range(i + 1, 4):
            corr = torch.corrcoef(torch.stack([m[:, i], m[:, j]]))[0, 1].item()
            assert abs(corr) < 0.01, (i, j, corr)


def test_dropout_is_inverted_dropout_with_a_consistent_gradient():
    torch.manual_seed(0)
    x = torch.randn(300, 301, requires_grad=True)
    y = dropout(x, 0.2, True)
    kept = y != 0
    scale = 1.0 / (1.0 - round(0.2 * 65536) / 65536)
    assert torch.allclose(y[kept], x[kept] * scale)
    (grad,) = torch.autograd.grad(y.sum(), x)
    assert torch.allclose(grad, kept.to(grad.dtype) * scale)  # the same mask in the backward
    ones = dropout(torch.ones(1000, 1000), 0.2, True)
    assert ones.mean().item() == pytest.approx(1.0, abs=0.01)  # unbiased
    assert dropout(x, 0.2, False) is x and dropout(x, 0.0, True) is x


def test_dropout_follows_the_torch_seed():
    x = torch.ones(64, 64)
    torch.manual_seed(3)
    a = dropout(x, 0.3, True)
    torch.manual_seed(3)
    b = dropout(x, 0.3, True)
    assert torch.equal(a, b)
    assert not torch.equal(a, dropout(x, 0.3, True))


def test_attention_dropout_trains_unfused_and_differs_from_eval():
    _, ours = twin_layers(p=0.5)
    x = torch.randn(2, 9, WIDTH)
    ours.train()
    torch.manual_seed(0)
    y = ours(x)
    y.square().sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in ours.parameters())
    ours.eval()
    with torch.no_grad():
        assert not torch.allclose(y, ours(x))


@pytest.mark.parametrize("length", [12, 200])  # both through the chunked bf16 attention
def test_bf16_autocast_is_close_to_float32(length):
    _, ours = twin_layers(p=0.0)
    ours.eval()
    x = torch.randn(2, length, WIDTH)
    with torch.no_grad():
        expected = ours(x)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            got = ours(x)
    assert got.dtype == torch.float32  # the post-norm output, as torch's layer under autocast
    assert (got - expected).abs().max() < 0.1  # bf16 has 8 bits of mantissa; outputs are O(1)


@pytest.mark.parametrize("length", [12, 200])
def test_bf16_autocast_training_drops_the_same_elements_as_float32(length):
    """keep_bits builds a bf16 mask over its random slices and a float32 one separately; with the
    same seed both must drop the same elements, so the two precisions differ by rounding only."""
    _, ours = twin_layers(p=0.3)
    ours.train()
    x = torch.randn(2, length, WIDTH)
    torch.manual_seed(11)
    expected = ours(x)
    torch.manual_seed(11)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        got = ours(x)
    assert (got - expected).abs().max() < 0.1
    torch.manual_seed(12)
    assert (ours(x) - expected).abs().max() > 0.5  # another seed drops other elements


@pytest.mark.parametrize("queries", [7, 20])
def test_chunked_attention_equals_torchs_attention_over_uneven_chunks(monkeypatch, queries):
    monkeypatch.setattr(layers, "CHUNK_SCORES", 2 * 3 * queries * 20)  # 2 batch elements a chunk
    torch.manual_seed(0)
    q = torch.randn(5, 3, queries, 8, dtype=torch.float64, requires_grad=True)
    k, v = (torch.randn(5, 3, 20, 8, dtype=torch.float64, requires_grad=True) for _ in range(2))
    got = layers._ChunkedAttention.apply(q * 8 ** -0.5, k, v)
    expected = torch.nn.functional.scaled_dot_product_attention(q, k, v)
    assert torch.allclose(got, expected, atol=1e-12)
    weights = torch.randn_like(got)
    g_got = torch.autograd.grad((got * weights).sum(), [q, k, v])
    g_expected = torch.autograd.grad((expected * weights).sum(), [q, k, v])
    for a, b in zip(g_got, g_expected):
        assert torch.allclose(a, b, atol=1e-12), (a - b).abs().max()
    assert torch.autograd.gradcheck(layers._ChunkedAttention.apply, (q * 0.3, k, v))


def test_bf16_training_without_attention_dropout_runs_chunked_and_is_close_to_float32(monkeypatch):
    _, ours = twin_layers(p=0.0)
    ours.train()
    calls = []
    chunked = layers._ChunkedAttention.apply
    monkeypatch.setattr(layers._ChunkedAttention, "apply",
                        lambda *args: calls.append(args[0].dtype) or chunked(*args))
    x = torch.randn(3, 40, WIDTH, requires_grad=True)
    expected = ours(x)
    assert calls == []  # float32 training keeps torch's fused kernel
    with torch.autocast("cpu", dtype=torch.bfloat16):
        got = ours(x)
    assert calls == [torch.bfloat16]
    assert (got - expected).abs().max() < 0.1
    g_expected = torch.autograd.grad(expected.square().sum(), x)[0]
    g_got = torch.autograd.grad(got.float().square().sum(), x)[0]
    assert (g_got - g_expected).abs().max() < 0.05 * g_expected.abs().max()
