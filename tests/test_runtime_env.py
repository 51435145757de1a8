"""The entry-point layer asks glibc to keep freed memory for reuse before torch allocates anything (mixdepth.cli)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

# Twenty "steps" that each write five fresh maps of 23-71 MB and free them, as a loss call does, with 4 kB pages;
# prints the median page faults of a step after a first one. The median, because glibc's heap may still grow in a few
# of the early steps (fragmentation; measured 0-17,000 faults in 0-4 of them, varying across machines and runs).
STEP_FAULTS = """
import resource
import mixdepth.cli
import torch
x = torch.ones(16, 9, 192, 640)
def step():
    maps = [x * 2.0, x[:8] * 2.0, x[:, :3] * 2.0, x * 3.0, x[:8, :3] + 1.0]
    return sum(float(m[0, 0, 0, 0]) for m in maps)
step()
faults = []
for _ in range(20):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    step()
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(sorted(faults)[10])
"""


def _python(code: str, **env: str) -> str:
    settings = ("THP_MEM_ALLOC_ENABLE", "MIXDEPTH_HEAP_REUSE")
    environ = {key: value for key, value in os.environ.items() if key not in settings} | env
    return subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True, text=True,
                          check=True).stdout.strip()  # fmt: skip


def test_entry_layer_does_not_import_torch():
    # The setting must precede torch's first large allocations; importing torch here would allocate first.
    assert _python("import sys, mixdepth.cli; print('torch' in sys.modules)") == "False"


def test_the_layer_no_longer_asks_for_huge_pages_but_keeps_a_users_setting():
    code = "import os, mixdepth.cli; print(os.environ.get('THP_MEM_ALLOC_ENABLE'))"
    assert _python(code) == "None"
    assert _python(code, THP_MEM_ALLOC_ENABLE="1") == "1"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mallopt is glibc's")
def test_freed_memory_is_reused_instead_of_faulted_in_again():
    # 4 kB pages on both sides: glibc's default maps each map afresh (35,000-48,000 faults a step), the entry layer's
    # setting serves most steps entirely from the memory the last one freed.
    settings = {"THP_MEM_ALLOC_ENABLE": "0"}
    reused = int(_python(STEP_FAULTS, **settings))
    fresh = int(_python(STEP_FAULTS, MIXDEPTH_HEAP_REUSE="0", **settings))
    assert fresh > 20_000
    assert reused < fresh / 10  # measured: a median of 0 faults
    assert _python("import mixdepth.cli as c; print(c.keep_freed_memory())") == "True"
