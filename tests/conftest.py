"""Shared fixtures."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(scope="module")
def single_thread():
    """Run a module's tests with one intra-op thread.

    Their tensors are tiny: extra threads only add spin-wait overhead, badly so on a shared CPU.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture
def captured_weights(monkeypatch) -> list[torch.Tensor]:
    """Every ``(B, 2, H, W)`` selection weight the mixture's loss computes during the test, appended in order."""
    import mixdepth.methods.mixture as mixture_module

    captured = []
    original = mixture_module.selection_weights

    def capture(*args, **kwargs):
        captured.append(original(*args, **kwargs))
        return captured[-1]

    monkeypatch.setattr(mixture_module, "selection_weights", capture)
    return captured
