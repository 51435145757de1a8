"""Neighbour-hypothesis propagation for the component that loses a pixel (PatchMatch-style; not in the paper).

Winner-take-all ``L_mu`` trains only the component the gate picks, so at an outline whose foreground has been
carried over onto the background, neither component holds the background and no selection can cut the edge
(``docs/results/synthetic.md``, sections 15-16). PatchMatch stereo (Bleyer et al., 2011) fills that gap by trying
each neighbour's hypothesis at a pixel. Here the losing component is pulled towards the neighbouring winner most
unlike the pixel's own winner: next to an outline that is the other side's surface, inside a smooth region it is the
winner itself (both components agree where one suffices). The photometric selection then decides whether it wins.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["SUPPORT_TOLERANCE", "check_count", "farther_hypothesis", "loser_propagation_map", "neighbour_hypothesis"]

# Two winners "agree" (support each other) within 10 % in disparity: a surface's neighbouring pixels at the
# comparison resolution differ by far less, the two sides of an outline worth a second hypothesis by far more.
SUPPORT_TOLERANCE = 0.1


def check_count(name: str, value: object) -> int:
    """``value`` as an integer ``>= 1`` (a radius, a number of pixels); ``methods.common`` re-exports it."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return value


def _check_pair(disparity: torch.Tensor, gate: torch.Tensor) -> None:
    if disparity.ndim != 4 or disparity.shape[1] != 2:
        raise ValueError(f"disparity must be (B, 2, H, W), got {tuple(disparity.shape)}")
    if gate.shape != disparity.shape:
        raise ValueError(f"gate must be {tuple(disparity.shape)}, got {tuple(gate.shape)}")


def neighbour_hypothesis(
    disparity: torch.Tensor,
    gate: torch.Tensor,
    radius: int = 1,
    weights: torch.Tensor | None = None,
    min_weight: float = 0.0,
    min_support: int = 1,
    support_tolerance: float = SUPPORT_TOLERANCE,
) -> torch.Tensor:
    """The winning disparity within ``radius`` pixels that differs most, in log disparity, from the pixel's own.

    Pixels beyond the image border, pixels where the gate picks neither component (no usable warp), with
    ``weights`` pixels whose winner's selection weight is below ``min_weight``, and with ``min_support > 1``
    winners that fewer than ``min_support`` candidates of the same neighbourhood (itself included) agree with, within
    ``support_tolerance`` in log disparity, count as the pixel's own winner: never chosen over a candidate that
    differs. (An isolated winner is often a stereo ambiguity; being most unlike its neighbours, it would otherwise
    be every neighbour's target. A surface beside an outline is the winner of a whole row or column of neighbours.)
    Ties go to the first neighbour in row-major order. No gradient.

    Args:
        disparity: ``(B, 2, H, W)`` positive disparity means of the two components.
        gate: ``(B, 2, H, W)`` one-hot gate (the winner at each pixel), or zero at both where neither is usable.
        radius: the neighbourhood is ``(2 radius + 1)^2`` pixels, ``radius >= 1``.
        weights: ``(B, 2, H, W)`` selection weights, needed for ``min_weight > 0``.
        min_weight: a neighbour's winner is a candidate only where its weight is at least this (``0 <= min_weight
            < 1``; 0: every winner).
        min_support: a neighbour's winner is a candidate only where at least this many candidates of the pixel's
            neighbourhood, itself included, agree with it (``>= 1``; 1: no support needed).
        support_tolerance: agreement is ``|log d_i - log d_j| <= support_tolerance`` (``> 0``).

    Returns:
        ``(B, 1, H, W)`` target disparity for the loser.
    """
    with torch.no_grad():
        own, neighbours = _neighbour_winners(
            disparity, gate, radius, weights, min_weight, min_support, support_tolerance
        )
        chosen = (neighbours - own).abs().argmax(1, keepdim=True)
        return neighbours.gather(1, chosen).exp()


def _neighbour_winners(
    disparity: torch.Tensor,
    gate: torch.Tensor,
    radius: int,
    weights: torch.Tensor | None,
    min_weight: float,
    min_support: int,
    support_tolerance: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(B, 1, H, W)`` log winner of each pixel and ``(B, (2 radius + 1)^2, H, W)`` log winners of its
    neighbourhood, those that are no candidate (see :func:`neighbour_hypothesis`) replaced by the pixel's own."""
    _check_pair(disparity, gate)
    check_count("radius", radius)
    check_count("min_support", min_support)
    if not 0 <= min_weight < 1:
        raise ValueError(f"min_weight must be in [0, 1), got {min_weight!r}")
    if not support_tolerance > 0:
        raise ValueError(f"support_tolerance must be > 0, got {support_tolerance!r}")
    if min_weight > 0 and (weights is None or weights.shape != gate.shape):
        shape = None if weights is None else tuple(weights.shape)
        raise ValueError(f"min_weight > 0 needs the selection weights {tuple(gate.shape)}, got {shape}")
    has_winner = gate.sum(1, keepdim=True) > 0
    # Where neither component is usable the pixel is not trained: any positive placeholder serves.
    own = torch.where(has_winner, (gate * disparity).sum(1, keepdim=True), 1.0).clamp(min=1e-12).log()
    if min_weight > 0:
        has_winner = has_winner & ((gate * weights).sum(1, keepdim=True) >= min_weight)
    height, width = own.shape[-2:]
    side = 2 * radius + 1
    neighbours = F.unfold(F.pad(own, (radius,) * 4), side).view(own.shape[0], side * side, height, width)
    candidates = F.pad(has_winner.to(own.dtype), (radius,) * 4)
    inside = F.unfold(candidates, side).view_as(neighbours) > 0
    neighbours = torch.where(inside, neighbours, own)
    if min_support > 1:
        # agree[:, i, j]: candidate j agrees with neighbour i; support counts the candidates among them.
        agree = (neighbours.unsqueeze(2) - neighbours.unsqueeze(1)).abs() <= support_tolerance
        support = (agree & inside.unsqueeze(1)).sum(2)
        inside = inside & (support >= min_support)
        neighbours = torch.where(inside, neighbours, own)
    return own, neighbours


def farther_hypothesis(
    disparity: torch.Tensor,
    gate: torch.Tensor,
    radius: int = 1,
    weights: torch.Tensor | None = None,
    min_weight: float = 0.0,
    min_support: int = 1,
    support_tolerance: float = SUPPORT_TOLERANCE,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The farthest winning disparity within ``radius`` pixels, where it lies more than ``support_tolerance`` (in
    log disparity) beyond the pixel's *farther* component; and which component that is.

    At the far side of an outline the farther component often holds an in-between depth, not the background
    (``docs/results/synthetic.md``, section 34), and wins the pixel there, so :func:`neighbour_hypothesis`, which
    pulls the loser, never moves it. This target pulls the farther component instead, towards the background its
    neighbours won; inside a surface no winner lies that far beyond it, and the target is its own value (no pull).
    Candidates as in :func:`neighbour_hypothesis`. No gradient.

    Args:
        disparity, gate, radius, weights, min_weight, min_support, support_tolerance: as in
            :func:`neighbour_hypothesis`.

    Returns:
        ``(B, 1, H, W)`` target disparity, and ``(B, 2, H, W)``: the one-hot of the farther component (the smaller
        disparity; component 1 at a tie) where a winner lies beyond it, zero where none does (nothing to pull).
    """
    with torch.no_grad():
        _, neighbours = _neighbour_winners(disparity, gate, radius, weights, min_weight, min_support, support_tolerance)
        second = (disparity[:, 1:2] < disparity[:, 0:1]).to(disparity.dtype)
        farther = torch.cat([1 - second, second], dim=1)
        own_far = disparity.amin(1, keepdim=True).clamp(min=1e-12).log()
        # A non-candidate holds the pixel's winner, never beyond its farther component: it never counts.
        is_beyond = neighbours < own_far - support_tolerance
        beyond = torch.where(is_beyond, neighbours, own_far)
        return beyond.min(1, keepdim=True).values.exp(), farther * is_beyond.any(1, keepdim=True)


def loser_propagation_map(disparity: torch.Tensor, gate: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``sum_k (1 - g_k) |log d_k - log target|``: the loser's distance to its propagated hypothesis.

    Args:
        disparity: ``(B, 2, H, W)`` positive disparity means (gradient flows into the loser's only).
        gate: ``(B, 2, H, W)`` one-hot gate.
        target: ``(B, 1, H, W)`` from :func:`neighbour_hypothesis` (treated as a constant).

    Returns:
        ``(B, 1, H, W)`` per-pixel loss.
    """
    _check_pair(disparity, gate)
    if target.shape != (disparity.shape[0], 1, *disparity.shape[-2:]):
        raise ValueError(f"target must be (B, 1, H, W) matching {tuple(disparity.shape)}, got {tuple(target.shape)}")
    distance = (disparity.clamp(min=1e-12).log() - target.detach().log()).abs()
    return ((1 - gate.detach()) * distance).sum(1, keepdim=True)
