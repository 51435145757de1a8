"""Evaluation: the protocol (:mod:`mixdepth.evaluation.protocol`, whose public names this package re-exports) and
the metrics it applies (:mod:`mixdepth.evaluation.metrics`)."""

from mixdepth.evaluation.protocol import *  # noqa: F403 (exactly the protocol's __all__)
from mixdepth.evaluation.protocol import __all__  # noqa: F401
