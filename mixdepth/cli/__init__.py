"""Every entry point: thin Hydra / argparse commands and the task functions they run. Nothing in the package imports
this layer (docs/architecture.md).

Importing this layer asks PyTorch's CPU allocator for transparent huge pages on large tensors
(``THP_MEM_ALLOC_ENABLE``, read once at torch's first allocation), unless the environment already sets the variable:
the mixture's element-wise chain writes fresh full-resolution maps on every call, and with 4 kB pages each first
touch is a page fault. Measured (docs/benchmarks.md, "Huge pages"): minor page faults sixteen times fewer, the
mixture's training step faster in two A/Bs (1.38-1.39x -> 1.07-1.21x the baseline's), the loss within noise.
``THP_MEM_ALLOC_ENABLE=0`` keeps the 4 kB pages.
"""

import os

os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")
