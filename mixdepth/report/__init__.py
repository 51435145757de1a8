"""Results for the paper: tables, figures, training curves, plots and point-cloud export.

Only entry points (``mixdepth.cli``) import this layer; the training path never does (see ``docs/architecture.md``).
"""
