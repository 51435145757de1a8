"""Loss building blocks: selection weights and mixture losses, minimum reprojection, smoothness."""

from mixdepth.losses.reprojection import identity_errors, min_over_sources
from mixdepth.losses.selection import component_gate, mixture_loss_maps, occluding_loser, selection_weights
from mixdepth.losses.smoothness import edge_aware_smoothness

__all__ = [
    "component_gate",
    "edge_aware_smoothness",
    "identity_errors",
    "min_over_sources",
    "mixture_loss_maps",
    "occluding_loser",
    "selection_weights",
]
