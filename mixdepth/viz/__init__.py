"""Tensors to pictures: colour maps for depth, mixture weight and component difference (the panels of the paper's
Figure 3), used by the training logs, inference outputs and the report."""
