"""mixdepth: self-supervised depth estimation with two-component mixture disparities for sharp boundaries."""

__version__ = "0.1.0"
