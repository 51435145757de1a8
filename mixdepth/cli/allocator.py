"""CPU memory allocator settings for the training, evaluation and benchmark commands.

glibc serves every allocation above its mmap threshold (128 KiB at start, growing only on free) with a fresh
``mmap`` and returns it with ``munmap``, so each full-resolution loss tensor is page-faulted and zeroed again on
every step. The mixture loss allocates many such tensors: on two CPU cores at batch 8, 192x640 its forward and
backward took 17-24 s with the defaults and 9.0 s after raising the threshold to its maximum (32 MiB) and keeping
freed memory in the process (the baseline loss, with far fewer large tensors, is unchanged at 1.6 s). Set
``MIXDEPTH_MALLOC_TUNING=0`` to keep the C library's defaults.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

__all__ = ["tune_cpu_allocator"]

# mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_TOP_PAD = -2
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  # glibc's ceiling on 64-bit systems
_TRIM_THRESHOLD = 8 * 1024**3
_TOP_PAD = 256 * 1024**2


def tune_cpu_allocator() -> bool:
    """Raise glibc's mmap and trim thresholds (see the module docstring); ``True`` when they were set.

    Does nothing off Linux, without glibc, or with ``MIXDEPTH_MALLOC_TUNING=0``.
    """
    if not sys.platform.startswith("linux") or os.environ.get("MIXDEPTH_MALLOC_TUNING", "1") == "0":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    settings = ((_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX), (_M_TRIM_THRESHOLD, _TRIM_THRESHOLD), (_M_TOP_PAD, _TOP_PAD))
    return all(mallopt(parameter, value) == 1 for parameter, value in settings)
