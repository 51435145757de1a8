"""Every entry point: thin Hydra / argparse commands and the task functions they run. Nothing in the package imports
this layer (docs/architecture.md).

Importing this layer asks glibc to keep freed memory for reuse (:func:`keep_freed_memory`) before torch allocates
anything: by default every allocation above glibc's mmap threshold (at most 32 MB) is a fresh mapping, returned to
the system when freed, so each of its pages faults on first touch, and the mixture loss writes dozens of such maps
per call. Measured (docs/benchmarks.md, "Freed memory kept for reuse"): the loss 10-25 % faster for both models,
the mixture more, peak RSS a few per cent higher. ``MIXDEPTH_HEAP_REUSE=0`` keeps glibc's default. (It replaces the
huge pages the layer asked torch for before, ``THP_MEM_ALLOC_ENABLE=1``, which were slower with it; a user's own
setting of that variable still reaches torch.)
"""

import ctypes
import ctypes.util
import os
import sys

# Allocations up to this size come from (and return to) the process's heap instead of fresh mappings.
HEAP_REUSE_BYTES = 1 << 30
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)


def keep_freed_memory(limit: int = HEAP_REUSE_BYTES) -> bool:
    """Ask glibc to serve allocations up to ``limit`` bytes from its heap and to keep freed memory there for the
    next allocation (``mallopt`` of ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD``), so that a training loop that
    frees and reallocates the same large maps every step stops paying a page fault per page. Returns whether glibc
    took the setting (False elsewhere than on Linux with glibc, or where glibc refuses it)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, limit)) and bool(mallopt(_M_TRIM_THRESHOLD, limit))


if os.environ.get("MIXDEPTH_HEAP_REUSE", "1") != "0":
    keep_freed_memory()
