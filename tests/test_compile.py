"""The compiled loss path (``model.compile=true``): same losses and gradients as eager, one graph for all scales."""

from __future__ import annotations

import pytest
import torch
from torch._dynamo.utils import counters

from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.methods import BaselineMethod, MixtureMethod

pytestmark = pytest.mark.usefixtures("single_thread")


def _scene(height: int = 32, width: int = 48):
    generator = torch.Generator().manual_seed(0)
    dtype = torch.float64
    target = torch.rand(1, 3, height, width, generator=generator, dtype=dtype)
    sources = {key: torch.rand(1, 3, height, width, generator=generator, dtype=dtype) for key in ("-1", "1")}
    transforms = {
        key: pose_vec_to_matrix(0.01 * torch.randn(1, 3, dtype=dtype), 0.3 * torch.randn(1, 3, dtype=dtype))
        for key in sources
    }
    K = torch.tensor([[[0.6 * width, 0, width / 2], [0, 1.9 * height, height / 2], [0, 0, 1.0]]], dtype=dtype)
    return target, sources, transforms, K


@pytest.mark.parametrize("method_class", [BaselineMethod, MixtureMethod])
def test_compiled_loss_equals_eager_and_compiles_once(method_class):
    torch._dynamo.reset()
    target, sources, transforms, K = _scene()
    eager, compiled = method_class().double(), method_class(compile=True).double()
    assert compiled.compile_errors and not eager.compile_errors
    generator = torch.Generator().manual_seed(1)
    raws = [
        torch.randn(1, eager.out_channels, 32 >> s, 48 >> s, generator=generator, dtype=torch.float64)
        .mul_(0.5)
        .requires_grad_()
        for s in range(3)
    ]
    before = counters["stats"]["unique_graphs"]
    for step in range(2):  # a second step must reuse the graph
        result = {}
        for name, method in (("eager", eager), ("compiled", compiled)):
            outputs = [raw * (1 + 0.1 * step) for raw in raws]
            loss = method(outputs, target, sources, transforms, K)["loss"]
            result[name] = (loss, torch.autograd.grad(loss, raws))
        torch.testing.assert_close(result["compiled"][0], result["eager"][0], rtol=1e-5, atol=1e-9)
        for got, expected in zip(result["compiled"][1], result["eager"][1], strict=True):
            assert expected.abs().max() > 0
            torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5 * float(expected.abs().max()))
    # Three scales and two sources, two steps: one compiled graph (plus none for the eager model).
    assert counters["stats"]["unique_graphs"] - before == 1
