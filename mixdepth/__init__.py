"""mixdepth: self-supervised depth estimation with two-component mixture disparities for sharp boundaries.

The package is layered (``docs/architecture.md``); module paths from before that layout still import, with a
deprecation warning (:mod:`mixdepth._moved`).
"""

from mixdepth import _moved

__version__ = "0.1.0"

_moved.install()
