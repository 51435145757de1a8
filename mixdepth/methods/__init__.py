"""Methods: how raw decoder outputs become a loss and a prediction (mixture of the paper, or the baseline)."""

from mixdepth.methods.baseline import BaselineMethod
from mixdepth.methods.mixture import MixtureMethod

__all__ = ["BaselineMethod", "MixtureMethod"]
