"""The entry-point layer asks torch's CPU allocator for huge pages before torch allocates anything (mixdepth.cli)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

THP_SETTING = Path("/sys/kernel/mm/transparent_hugepage/enabled")

# Writes a fresh 35 MB map ten times, as the mixture's element-wise chain does, and counts the page faults it costs.
FAULTS = """
import resource, sys
import mixdepth.cli
import torch
x = torch.ones(8, 9, 192, 640)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    y = x * 2.0
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _python(code: str, **env: str) -> str:
    environ = {key: value for key, value in os.environ.items() if key != "THP_MEM_ALLOC_ENABLE"} | env
    return subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True, text=True,
                          check=True).stdout.strip()  # fmt: skip


def test_entry_layer_sets_the_switch_before_torch_is_imported():
    # torch reads the variable once, at its first allocation: importing torch from the package root would make the
    # setting silently useless.
    code = "import sys, os, mixdepth.cli; print('torch' in sys.modules, os.environ['THP_MEM_ALLOC_ENABLE'])"
    assert _python(code) == "False 1"


def test_a_users_own_setting_is_kept():
    assert _python("import os, mixdepth.cli; print(os.environ['THP_MEM_ALLOC_ENABLE'])",
                   THP_MEM_ALLOC_ENABLE="0") == "0"  # fmt: skip


@pytest.mark.skipif(not THP_SETTING.exists() or "[never]" in THP_SETTING.read_text(),
                    reason="the kernel offers no transparent huge pages")  # fmt: skip
def test_huge_pages_cut_the_page_faults_of_fresh_maps():
    with_pages = int(_python(FAULTS))
    without = int(_python(FAULTS, THP_MEM_ALLOC_ENABLE="0"))
    # 4 kB pages: about 86,000 faults for ten 35 MB maps; 2 MB pages: a few thousand at most.
    assert without > 50_000
    assert with_pages < without / 5
