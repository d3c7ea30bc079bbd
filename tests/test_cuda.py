"""CUDA: every model computes on the GPU what it computes on the CPU, training and prediction run
there, and a GPU checkpoint loads on a CPU. Skipped where no GPU is present; benchmarks/gpu_check.sh
runs them on a machine with one."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from motionpred import models
from motionpred.config import Config
from motionpred.predict import Predictor
from motionpred.train import train

pytestmark = [pytest.mark.cuda,
              pytest.mark.skipif(not torch.cuda.is_available(),
                                 reason="no CUDA GPU here: benchmarks/gpu_check.sh runs these where one is lent")]

SMALL = {"rnn": {"hidden": 16}, "seq2seq": {"hidden": 16}, "transformer_encoder": {"hidden": 16, "heads": 2},
         "st_attention": {"hidden": 16, "heads": 2, "ff_hidden": 32}, "mlp": {"num_blocks": 2},
         "gcn": {"hidden": 16, "num_blocks": 1}}


@pytest.fixture(autouse=True)
def exact_matmuls():
    """TF32 would make the GPU's float32 products differ from the CPU's by ~1e-3."""
    before = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = False
    yield
    torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = before


@pytest.mark.parametrize("name", sorted(SMALL))
def test_every_model_computes_the_same_on_the_gpu(name):
    torch.manual_seed(0)
    model = models.build(name, 5, 3, 12, 6, **SMALL[name]).eval()
    with torch.no_grad():
        for p in model.parameters():  # zero-initialised output layers would make the check trivial
            if not p.any():
                p.normal_(0.0, 0.1)
    src = torch.randn(4, 12, 15)
    with torch.no_grad():
        on_cpu = model(src)
        on_gpu = model.cuda()(src.cuda()).cpu()
    torch.testing.assert_close(on_gpu, on_cpu, atol=1e-4, rtol=1e-4)
    model.train()
    out = model(src.cuda())
    out.square().mean().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in model.parameters() if p.requires_grad)


@pytest.mark.parametrize("bf16", [False, True])
def test_training_on_the_gpu_and_predicting_on_the_cpu(tiny_prepared, tmp_path, bf16):
    cfg = Config()
    cfg.data.path, cfg.data.train_stride = str(tiny_prepared), 4
    cfg.model.name, cfg.model.params = "st_attention", dict(SMALL["st_attention"])
    cfg.train.epochs, cfg.train.batch_size, cfg.train.tensorboard = 2, 32, False
    cfg.train.device, cfg.train.bf16, cfg.train.workers = "cuda", bf16, 2
    result = train(cfg, tmp_path / "run", progress=False)
    assert result.epochs == 2 and result.stopped == "epochs"
    predictor = Predictor.from_checkpoint(tmp_path / "run" / "best.pt", device="cpu")
    src = torch.from_numpy(np.zeros((2, 20, predictor.num_joints, 3), dtype=np.float32))
    assert torch.isfinite(predictor.predict(src)).all()
    on_gpu = Predictor.from_checkpoint(tmp_path / "run" / "best.pt", device="cuda")
    torch.testing.assert_close(on_gpu.predict(src.cuda()).cpu(), predictor.predict(src), atol=1e-4, rtol=1e-4)
