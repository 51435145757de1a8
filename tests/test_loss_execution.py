"""How the loss is executed, not what it computes: ``model.compile=true`` (same losses and gradients as eager, one
graph for all scales) and ``model.recompute_errors=true`` (same gradients, less memory kept for backward)."""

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


# Options that change the compiled comparison itself (SSIM window, variance form, the sigma loss's statistics) and
# options that act on its outputs in eager code around it (window choice, propagation, choice_cost), whose
# gradients must still reach the compiled graph's inputs.
MIXTURE_OPTIONS = {
    "defaults": {},
    "inside the graph": {"error_window": "shiftable_ssim", "error_variance": "center", "sigma_loss": "variance_only"},
    "around the graph": {"error_window": "shiftable", "propagation_weight": 0.1, "alpha_pixel_weight": "choice_cost"},
}
CASES = [pytest.param(BaselineMethod, {}, id="baseline")] + [
    pytest.param(MixtureMethod, options, id=f"mixture-{name}") for name, options in MIXTURE_OPTIONS.items()
]


@pytest.mark.parametrize(("method_class", "options"), CASES)
def test_compiled_loss_equals_eager_and_compiles_once(method_class, options):
    torch._dynamo.reset()
    target, sources, transforms, K = _scene()
    eager, compiled = method_class(**options).double(), method_class(compile=True, **options).double()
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
            torch.manual_seed(step)  # the automask's tie-breaking noise
            loss = method(outputs, target, sources, transforms, K)["loss"]
            result[name] = (loss, torch.autograd.grad(loss, raws))
        torch.testing.assert_close(result["compiled"][0], result["eager"][0], rtol=1e-5, atol=1e-9)
        for got, expected in zip(result["compiled"][1], result["eager"][1], strict=True):
            assert expected.abs().max() > 0
            torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5 * float(expected.abs().max()))
    # Three scales and two sources, two steps: one compiled graph (plus none for the eager model).
    assert counters["stats"]["unique_graphs"] - before == 1


def test_recomputed_errors_give_the_same_gradients_and_keep_less_memory():
    from mixdepth.cli.bench import saved_bytes_for_backward

    target, sources, transforms, K = _scene()
    plain, recompute = MixtureMethod().double(), MixtureMethod(recompute_errors=True).double()
    generator = torch.Generator().manual_seed(2)
    raws = [
        torch.randn(1, 5, 32 >> s, 48 >> s, generator=generator, dtype=torch.float64).requires_grad_() for s in range(2)
    ]
    results = []
    for method in (plain, recompute):
        torch.manual_seed(5)  # the automask's tie-breaking noise
        out = method(raws, target, sources, transforms, K)
        results.append((out, torch.autograd.grad(out["loss"], raws)))
    for key in ("loss", "loss/mu", "loss/sigma", "loss/alpha"):
        torch.testing.assert_close(results[1][0][key], results[0][0][key], rtol=0, atol=0)
    for got, expected in zip(results[1][1], results[0][1], strict=True):
        torch.testing.assert_close(got, expected, rtol=1e-12, atol=1e-15)
    kept = saved_bytes_for_backward(MixtureMethod(), 1, 32, 48, 2, 2)
    kept_recomputed = saved_bytes_for_backward(MixtureMethod(recompute_errors=True), 1, 32, 48, 2, 2)
    # The plain path's fused CPU kernels (error moments, warp) keep only their inputs, so it keeps little already
    # (3.0x the checkpointed path here, 2026-12-24; it was more before the fused warp); checkpointing the comparison
    # must still keep well under half.
    assert kept_recomputed < kept / 2
