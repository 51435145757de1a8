"""The paper's maths in plain torch and Kornia: camera geometry, view synthesis with propagated variance, the
photometric error and its moments, window variance, and the disparity mixture (distribution and inference).

Nothing here imports Lightning, Hydra or any other mixdepth layer (see ``docs/architecture.md``).
"""
