"""Loss building blocks: selection weights and mixture losses, minimum reprojection, smoothness, stereo depth hints,
neighbour-hypothesis propagation."""

from mixdepth.losses.depth_hints import StereoHint, hint_loss_map, nearest_to_hint, stereo_hint
from mixdepth.losses.hypotheses import farther_hypothesis, loser_propagation_map, neighbour_hypothesis
from mixdepth.losses.reprojection import best_ssim_window_errors, best_window_errors, identity_errors, min_over_sources
from mixdepth.losses.selection import (
    choice_cost,
    component_gate,
    mixture_loss_maps,
    occluding_loser,
    selection_weights,
    weighted_mean,
)
from mixdepth.losses.smoothness import edge_aware_smoothness

__all__ = [
    "StereoHint",
    "best_ssim_window_errors",
    "best_window_errors",
    "choice_cost",
    "component_gate",
    "edge_aware_smoothness",
    "farther_hypothesis",
    "hint_loss_map",
    "identity_errors",
    "loser_propagation_map",
    "min_over_sources",
    "mixture_loss_maps",
    "nearest_to_hint",
    "neighbour_hypothesis",
    "occluding_loser",
    "selection_weights",
    "stereo_hint",
    "weighted_mean",
]
