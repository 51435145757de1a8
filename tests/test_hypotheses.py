"""Neighbour-hypothesis propagation (``model.propagation_weight``): the loser's target and its pull."""

from __future__ import annotations

import math

import pytest
import torch
from test_recipe_options import losses_with_one_component_partly_out_of_view

from mixdepth.losses import farther_hypothesis, loser_propagation_map, neighbour_hypothesis
from mixdepth.methods import MixtureMethod

pytestmark = pytest.mark.usefixtures("single_thread")


def _one_hot(first: torch.Tensor) -> torch.Tensor:
    first = first.to(torch.float64)
    return torch.cat([first, 1 - first], dim=1)


def _target_by_loops(
    disparity: torch.Tensor,
    gate: torch.Tensor,
    radius: int,
    weights: torch.Tensor | None = None,
    min_weight=0.0,
    min_support=1,
    tolerance=0.1,
) -> torch.Tensor:
    """Each pixel's in-image neighbour with a winner (row-major, first of equals; with ``weights``, a winner whose
    weight is at least ``min_weight``; a winner that at least ``min_support`` such neighbours agree with within
    ``tolerance`` in log disparity) whose winner differs most in log disparity; a pixel without such a winner is
    only ever its own target."""
    winner = (gate * disparity).sum(1)
    usable = gate.sum(1) > 0
    has_winner = usable if weights is None else usable & ((gate * weights).sum(1) >= min_weight)
    batch, height, width = winner.shape
    target = torch.empty(batch, 1, height, width, dtype=disparity.dtype)
    for b in range(batch):
        for y in range(height):
            for x in range(width):
                own_value = winner[b, y, x] if usable[b, y, x] else torch.ones((), dtype=disparity.dtype)
                own = math.log(own_value)
                best, best_gap = own_value, 0.0
                candidates = [
                    winner[b, y + dy, x + dx]
                    for dy in range(-radius, radius + 1)
                    for dx in range(-radius, radius + 1)
                    if 0 <= y + dy < height and 0 <= x + dx < width and has_winner[b, y + dy, x + dx]
                ]
                for value in candidates:
                    support = sum(abs(math.log(other) - math.log(value)) <= tolerance for other in candidates)
                    gap = abs(math.log(value) - own)
                    if support >= min_support and gap > best_gap:
                        best, best_gap = value, gap
                target[b, 0, y, x] = best
    return target


@pytest.mark.parametrize("radius", [1, 2])
def test_neighbour_hypothesis_is_the_neighbouring_winner_most_unlike_the_pixels_own(radius):
    generator = torch.Generator().manual_seed(3)
    disparity = torch.rand(2, 2, 6, 7, generator=generator, dtype=torch.float64) + 0.05
    gate = _one_hot(torch.rand(2, 1, 6, 7, generator=generator) < 0.5)
    gate[:, :, 2, 3] = 0  # no usable warp at one pixel: never a neighbour's target
    expected = _target_by_loops(disparity, gate, radius)
    torch.testing.assert_close(neighbour_hypothesis(disparity, gate, radius), expected, rtol=1e-12, atol=0)


def test_min_weight_keeps_undecided_winners_from_being_propagated():
    generator = torch.Generator().manual_seed(5)
    disparity = torch.rand(1, 2, 6, 7, generator=generator, dtype=torch.float64) + 0.05
    w1 = torch.rand(1, 1, 6, 7, generator=generator, dtype=torch.float64)
    weights = torch.cat([w1, 1 - w1], dim=1)
    gate = _one_hot(w1 >= 0.5)
    got = neighbour_hypothesis(disparity, gate, 1, weights, min_weight=0.8)
    torch.testing.assert_close(got, _target_by_loops(disparity, gate, 1, weights, 0.8), rtol=1e-12, atol=0)
    # Some targets change: without the restriction undecided winners are taken.
    assert not torch.equal(got, neighbour_hypothesis(disparity, gate, 1))
    # A hand case: the outlier winner (disparity 9) is undecided (w = 0.55), so its neighbours are not pulled to it.
    winner = torch.tensor([1.0, 1.0, 9.0, 1.2, 1.2], dtype=torch.float64).view(1, 1, 1, 5)
    disparity = torch.cat([winner, torch.full_like(winner, 3.0)], dim=1)
    w1 = torch.tensor([0.9, 0.9, 0.55, 0.9, 0.9], dtype=torch.float64).view(1, 1, 1, 5)
    gate, weights = _one_hot(torch.ones_like(w1, dtype=torch.bool)), torch.cat([w1, 1 - w1], dim=1)
    assert neighbour_hypothesis(disparity, gate).flatten().tolist() == pytest.approx([1.0, 9.0, 1.0, 9.0, 1.2])
    restricted = neighbour_hypothesis(disparity, gate, 1, weights, 0.8).flatten().tolist()
    assert restricted == pytest.approx([1.0, 1.0, 1.0, 1.2, 1.2])


@pytest.mark.parametrize("min_support", [2, 3])
def test_min_support_offers_only_winners_that_enough_neighbours_agree_with(min_support):
    generator = torch.Generator().manual_seed(7)
    # Few distinct surfaces with small jitter, so that some winners have support and some do not.
    levels = torch.tensor([0.5, 1.0, 2.0, 4.0], dtype=torch.float64)
    picks = torch.randint(0, 4, (2, 2, 6, 7), generator=generator)
    disparity = levels[picks] * (1 + 0.02 * torch.rand(2, 2, 6, 7, generator=generator, dtype=torch.float64))
    gate = _one_hot(torch.rand(2, 1, 6, 7, generator=generator) < 0.5)
    gate[:, :, 2, 3] = 0
    got = neighbour_hypothesis(disparity, gate, 1, min_support=min_support)
    expected = _target_by_loops(disparity, gate, 1, min_support=min_support)
    torch.testing.assert_close(got, expected, rtol=1e-12, atol=0)
    assert not torch.equal(got, neighbour_hypothesis(disparity, gate, 1))


def test_an_isolated_winner_is_not_offered_with_min_support_but_the_other_side_of_an_outline_is():
    # Three rows: background (disparity 1) in columns 0-2, foreground (4) in columns 3-5, and one isolated winner
    # (9, a stereo ambiguity) at row 1, column 1. Without support the 9 is offered to all eight of its neighbours;
    # with min_support=2 it is offered to none, while each outline column still receives the other side (a whole
    # column of neighbours agrees on it).
    winner = torch.tensor([[1.0, 1.0, 1.0, 4.0, 4.0, 4.0]] * 3, dtype=torch.float64)
    winner[1, 1] = 9.0
    winner = winner.view(1, 1, 3, 6)
    disparity = torch.cat([winner, torch.full_like(winner, 2.0)], dim=1)
    gate = _one_hot(torch.ones_like(winner, dtype=torch.bool))
    free = neighbour_hypothesis(disparity, gate)[0, 0]
    supported = neighbour_hypothesis(disparity, gate, min_support=2)[0, 0]
    assert free[:, :3].flatten().tolist() == pytest.approx([9.0, 9.0, 9.0, 9.0, 1.0, 9.0, 9.0, 9.0, 9.0])
    assert supported.flatten().tolist() == pytest.approx([1.0, 1.0, 4.0, 1.0, 4.0, 4.0] * 3)
    with pytest.raises(ValueError, match="min_support"):
        neighbour_hypothesis(disparity, gate, min_support=0)
    with pytest.raises(ValueError, match="support_tolerance"):
        neighbour_hypothesis(disparity, gate, min_support=2, support_tolerance=0.0)


def test_at_an_outline_the_loser_is_given_the_other_sides_surface_and_inside_a_region_its_own_winner():
    # One row: the winner is the foreground (disparity 4) at columns 3-5, the background (1) at 0-2. Next to the
    # outline (columns 2 and 3) the loser's target is the other side; one column further away, with radius 1, it
    # is the pixel's own surface (both components agree where one suffices).
    winner = torch.tensor([1.0, 1.0, 1.0, 4.0, 4.0, 4.0], dtype=torch.float64).view(1, 1, 1, 6)
    disparity = torch.cat([winner, torch.full_like(winner, 2.0)], dim=1)
    gate = _one_hot(torch.ones_like(winner, dtype=torch.bool))
    assert neighbour_hypothesis(disparity, gate).flatten().tolist() == [1.0, 1.0, 4.0, 1.0, 4.0, 4.0]
    assert neighbour_hypothesis(disparity, gate, radius=2).flatten().tolist() == [1.0, 4.0, 4.0, 1.0, 1.0, 4.0]


def test_the_pull_moves_only_the_loser_with_the_derivative_of_its_log_distance():
    disparity = torch.tensor([[[[0.5, 2.0]], [[1.5, 0.25]]]], dtype=torch.float64, requires_grad=True)
    gate = _one_hot(torch.tensor([[[[True, False]]]]))  # winner: component 1 at pixel 0, component 2 at pixel 1
    target = torch.tensor([[[[1.0, 1.0]]]], dtype=torch.float64, requires_grad=True)
    loss = loser_propagation_map(disparity, gate, target)
    # By hand: pixel 0's loser is component 2 (1.5), pixel 1's is component 1 (2.0); both above the target 1.
    torch.testing.assert_close(loss.flatten(), torch.tensor([math.log(1.5), math.log(2.0)], dtype=torch.float64))
    (grad,) = torch.autograd.grad(loss.sum(), disparity)
    expected = torch.tensor([[[[0.0, 1 / 2.0]], [[1 / 1.5, 0.0]]]], dtype=torch.float64)
    torch.testing.assert_close(grad, expected)
    # A finite difference of the loser's entry agrees with that derivative.
    step = 1e-6
    shifted = disparity.detach().clone()
    shifted[0, 1, 0, 0] += step
    difference = (loser_propagation_map(shifted, gate, target) - loss).sum() / step
    assert difference.item() == pytest.approx(1 / 1.5, rel=1e-5)


def test_the_method_offers_the_loser_only_supported_hypotheses_with_propagation_min_support():
    out, params, _, _, gate, both = losses_with_one_component_partly_out_of_view(
        "propagation_min_support", (1, 4), propagation_weight=0.3
    )
    for support in (1, 4):
        target = _target_by_loops(params.mu, gate, 1, min_support=support)
        expected = loser_propagation_map(params.mu, gate, target)[both].mean()
        torch.testing.assert_close(out[support]["loss/propagation"], expected)
    assert not torch.equal(out[1]["loss/propagation"], out[4]["loss/propagation"])


def test_bad_shapes_and_radius_are_refused_by_name():
    disparity = torch.ones(1, 2, 3, 3)
    gate = _one_hot(torch.ones(1, 1, 3, 3, dtype=torch.bool)).float()
    with pytest.raises(ValueError, match="radius"):
        neighbour_hypothesis(disparity, gate, radius=0)
    with pytest.raises(ValueError, match="gate"):
        neighbour_hypothesis(disparity, gate[:, :, :2])
    with pytest.raises(ValueError, match="target"):
        loser_propagation_map(disparity, gate, torch.ones(1, 2, 3, 3))
    for bad in (-0.1, True, float("inf")):
        with pytest.raises(ValueError, match="propagation_weight"):
            MixtureMethod(propagation_weight=bad)
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="propagation_radius"):
            MixtureMethod(propagation_weight=0.1, propagation_radius=bad)
    for bad in (-0.1, 1.0, True):
        with pytest.raises(ValueError, match="propagation_min_weight"):
            MixtureMethod(propagation_weight=0.1, propagation_min_weight=bad)
        with pytest.raises(ValueError, match="propagation_min_support"):
            MixtureMethod(propagation_weight=0.1, propagation_min_support=bad)
    with pytest.raises(ValueError, match="selection weights"):
        neighbour_hypothesis(disparity, gate, 1, None, min_weight=0.8)


def test_propagation_weight_adds_the_loser_pull_where_both_warps_are_valid_and_nothing_else():
    out, params, _, _, gate, both = losses_with_one_component_partly_out_of_view("propagation_weight", (0.0, 0.3))
    pull = loser_propagation_map(params.mu, gate, _target_by_loops(params.mu, gate, 1))
    expected = pull[both].mean()
    assert expected > 0
    torch.testing.assert_close(out[0.3]["loss/propagation"], expected)
    torch.testing.assert_close(out[0.3]["loss"], out[0.0]["loss"] + 0.3 * expected)
    assert "loss/propagation" not in out[0.0]
    for key in ("loss/mu", "loss/sigma", "loss/alpha"):
        torch.testing.assert_close(out[0.0][key], out[0.3][key])


def _farther_pull_by_loops(disparity: torch.Tensor, gate: torch.Tensor, radius: int, tolerance=0.1) -> torch.Tensor:
    """``(B, 1, H, W)``: each pixel's farther component (smaller disparity, the first at a tie) against the farthest
    in-image neighbouring winner more than ``tolerance`` beyond it in log disparity, ``|log d_far - log d_n|``;
    0 where no winner lies that far."""
    winner = (gate * disparity).sum(1)
    has_winner = gate.sum(1) > 0
    batch, _, height, width = disparity.shape
    pull = torch.zeros(batch, 1, height, width, dtype=disparity.dtype)
    for b in range(batch):
        for y in range(height):
            for x in range(width):
                far = min(disparity[b, 0, y, x].item(), disparity[b, 1, y, x].item())
                beyond = [
                    winner[b, y + dy, x + dx].item()
                    for dy in range(-radius, radius + 1)
                    for dx in range(-radius, radius + 1)
                    if 0 <= y + dy < height
                    and 0 <= x + dx < width
                    and has_winner[b, y + dy, x + dx]
                    and math.log(winner[b, y + dy, x + dx].item()) < math.log(far) - tolerance
                ]
                if beyond:
                    pull[b, 0, y, x] = math.log(far) - math.log(min(beyond))
    return pull


def test_at_the_far_side_of_an_outline_the_farther_component_is_pulled_to_the_background_even_where_it_wins():
    # One row: component 1 holds the foreground (4) everywhere; component 2 the background (1) at columns 0-1 and
    # an in-between depth (2) from column 2 on. Component 2 wins columns 0-2 (column 2: the in-between depth, a
    # flying point), component 1 columns 3-5. With radius 1 only column 2 has a winner more than 10 % beyond its
    # farther component (column 1's background): it alone is pulled, although it is that pixel's winner, which the
    # loser rule never moves. With radius 2 column 3's farther component (its loser, 2) is pulled too.
    first = torch.full((1, 1, 1, 6), 4.0, dtype=torch.float64)
    second = torch.tensor([1.0, 1.0, 2.0, 2.0, 2.0, 2.0], dtype=torch.float64).view(1, 1, 1, 6)
    disparity = torch.cat([first, second], dim=1)
    gate = _one_hot(torch.tensor([False, False, False, True, True, True]).view(1, 1, 1, 6))
    target, pulled = farther_hypothesis(disparity, gate)
    assert target.flatten().tolist() == [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
    assert pulled[:, 1].flatten().tolist() == [0.0, 0.0, 1.0, 0.0, 0.0, 0.0] and not pulled[:, 0].any()
    target, pulled = farther_hypothesis(disparity, gate, radius=2)
    assert target.flatten().tolist() == [1.0, 1.0, 1.0, 1.0, 2.0, 2.0]
    assert pulled[:, 1].flatten().tolist() == [0.0, 0.0, 1.0, 1.0, 0.0, 0.0] and not pulled[:, 0].any()
    # The pull's gradient moves only the pulled component, by the derivative of its log distance.
    disparity.requires_grad_(True)
    loss = loser_propagation_map(disparity, 1 - pulled, target).sum()
    (grad,) = torch.autograd.grad(loss, disparity)
    assert grad[:, 0].abs().sum() == 0
    torch.testing.assert_close(grad[0, 1, 0], torch.tensor([0.0, 0.0, 0.5, 0.5, 0.0, 0.0], dtype=torch.float64))


def test_the_method_pulls_the_farther_component_with_propagation_target_farther():
    out, params, _, _, gate, both = losses_with_one_component_partly_out_of_view(
        "propagation_target", ("loser", "farther"), propagation_weight=0.3
    )
    expected = _farther_pull_by_loops(params.mu, gate, 1)[both].mean()
    assert expected > 0
    torch.testing.assert_close(out["farther"]["loss/propagation"], expected)
    assert not torch.equal(out["farther"]["loss/propagation"], out["loser"]["loss/propagation"])
    for key in ("loss/mu", "loss/sigma", "loss/alpha"):
        torch.testing.assert_close(out["loser"][key], out["farther"][key])
    with pytest.raises(ValueError, match="propagation_target"):
        MixtureMethod(propagation_weight=0.1, propagation_target="nearer")


def test_propagation_target_both_adds_the_loser_pull_and_the_farther_pull():
    out, params, _, _, gate, both = losses_with_one_component_partly_out_of_view(
        "propagation_target", ("loser", "both"), propagation_weight=0.3
    )
    loser = loser_propagation_map(params.mu, gate, _target_by_loops(params.mu, gate, 1))
    farther = _farther_pull_by_loops(params.mu, gate, 1)
    assert loser[both].mean() > 0 and farther[both].mean() > 0
    torch.testing.assert_close(out["both"]["loss/propagation"], (loser + farther)[both].mean())
    torch.testing.assert_close(out["both"]["loss"], out["loser"]["loss"] + 0.3 * farther[both].mean())
    for key in ("loss/mu", "loss/sigma", "loss/alpha"):
        torch.testing.assert_close(out["loser"][key], out["both"][key])
