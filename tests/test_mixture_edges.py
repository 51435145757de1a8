"""ComponentSplit / OracleFlyingPoints: hand-worked steps, and their pooling and scaling inside ``evaluate``."""

import pytest
import torch
from torch import nn

from mixdepth.evaluation import evaluate, protocol_depth
from mixdepth.evaluation.metrics import component_edge_counts


def step(height: int, width: int, column: int, near: float, far: float) -> torch.Tensor:
    """``(H, W)`` depth: ``near`` left of ``column``, ``far`` from it on."""
    gt = torch.full((height, width), far)
    gt[:, :column] = near
    return gt


def test_components_on_both_sides_split_and_never_fly():
    gt = step(6, 10, 5, 10.0, 20.0)
    components = torch.stack([torch.full_like(gt, 10.0), torch.full_like(gt, 20.0)])
    counts = component_edge_counts(components, gt)
    # columns 4 and 5 see both depths; rows 0 and 5 are the excluded border
    assert counts == {"discontinuities": 8, "split": 8, "oracle_flying": 0}


def test_components_both_in_the_middle_fly_without_splitting():
    gt = step(6, 10, 5, 10.0, 20.0)
    components = torch.full((2, 6, 10), 15.0)
    assert component_edge_counts(components, gt) == {"discontinuities": 8, "split": 0, "oracle_flying": 8}


def test_the_oracle_takes_the_component_nearer_the_ground_truth():
    gt = step(6, 10, 5, 10.0, 20.0)
    # foreground component exact, the other one at the midpoint 15 m: no split (15 is not beyond the midpoint);
    # on the foreground side (GT 10) the oracle takes 10 m, on the background side (GT 20) 15 m, which flies
    components = torch.stack([torch.full_like(gt, 10.0), torch.full_like(gt, 15.0)])
    assert component_edge_counts(components, gt) == {"discontinuities": 8, "split": 0, "oracle_flying": 4}
    # component order must not matter
    assert component_edge_counts(components.flip(0), gt) == {"discontinuities": 8, "split": 0, "oracle_flying": 4}


def test_bad_component_shapes_and_values_raise():
    gt = step(6, 10, 5, 10.0, 20.0)
    with pytest.raises(ValueError, match="component_depth must be"):
        component_edge_counts(torch.ones(6, 10), gt)
    with pytest.raises(ValueError, match="component_depth must be"):
        component_edge_counts(torch.ones(2, 5, 10), gt)
    with pytest.raises(ValueError, match=r"component_depth\[1\]"):
        component_edge_counts(torch.stack([torch.ones(6, 10), torch.zeros(6, 10)]), gt)


def test_protocol_scales_components_with_the_factor_of_the_selected_depth():
    gt = step(4, 6, 3, 10.0, 20.0)
    pred = gt / 4.0
    components = torch.stack([gt / 4.0, torch.full_like(gt, 100.0)])
    scored, valid, scored_components = protocol_depth(pred, gt, 1e-3, 80.0, True, components)
    assert torch.allclose(scored, gt)
    assert torch.allclose(scored_components[0], gt)
    assert torch.all(scored_components[1] == 80.0)  # scaled by 4, then clamped to the range
    assert bool(valid.all())
    _, _, unscaled = protocol_depth(pred, gt, 1e-3, 80.0, False, components)
    assert torch.allclose(unscaled[0], gt / 4.0)


class TwoDepthMixture(nn.Module):
    """A stand-in model whose components are the scene's two depths, at a quarter of the true scale."""

    def __init__(self, near: float, far: float) -> None:
        super().__init__()
        self.near, self.far = near, far

    def predict_depth(self, image: torch.Tensor, size: tuple[int, int]) -> dict[str, torch.Tensor]:
        self.grad_enabled = torch.is_grad_enabled()
        batch = image.shape[0]
        mu = torch.stack([torch.full((batch, *size), 4.0 / self.near), torch.full((batch, *size), 4.0 / self.far)], 1)
        # selects the near component everywhere
        return {"depth": 1.0 / mu[:, 0:1], "mu": mu}


def test_evaluate_pools_the_component_diagnostics_for_mixture_models():
    # mostly near: the GT median is the near depth, so median scaling multiplies by exactly 4
    gt = torch.stack([step(6, 10, 7, 10.0, 20.0), step(6, 10, 6, 10.0, 20.0)])[:, None]
    batch = {
        "depth_gt": gt,
        "inputs": {"0": torch.rand(2, 3, 6, 10)},
        "K": torch.eye(3).expand(2, 3, 3).clone(),
        "index": torch.tensor([0, 1]),
    }
    system = TwoDepthMixture(10.0, 20.0)
    summary, _ = evaluate(system, [batch], median_scaling=True, dense_gt=True, pointcloud=False, progress=False)
    assert not system.grad_enabled, "evaluation must not build autograd graphs"
    # median scaling must carry the components back to 10 m and 20 m: both straddle every edge, the oracle is exact
    assert summary["ComponentSplit"] == pytest.approx(100.0)
    assert summary["OracleFlyingPoints"] == pytest.approx(0.0)
    summary, _ = evaluate(system, [batch], median_scaling=False, dense_gt=True, pointcloud=False, progress=False)
    # unscaled, both components (2.5 m, 5 m) lie in front of the foreground: no split
    assert summary["ComponentSplit"] == pytest.approx(0.0)
    summary, _ = evaluate(system, [batch], median_scaling=True, dense_gt=False, pointcloud=False, progress=False)
    assert "ComponentSplit" not in summary and "FlyingPoints" not in summary
