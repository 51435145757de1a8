"""The monocular loss can learn the synthetic sequences: with the true pose it prefers the true depth.

This would have caught a stall of mode M at the constant level caused by the data (too little parallax, or
automasking eating the signal): the baseline's own loss, with the ground-truth pose of the previous and next frames
substituted for the pose network, must rank the true depth clearly above a constant depth and above the true depth
scaled by 0.7 or 1.3 (the loss as trained: the minimum over both frames, automasked pixels at their identity error,
so a wrong depth gains nothing where the automask drops it), with nearly every pixel kept for the true geometry.
"""

from __future__ import annotations

import math

import pytest
import torch

from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.methods import BaselineMethod

pytestmark = pytest.mark.usefixtures("single_thread")


def _logits(method: BaselineMethod, depth: torch.Tensor) -> torch.Tensor:
    """Raw outputs that the method decodes to ``depth`` (inverse of its disparity sigmoid and start offset)."""
    low, high = 1.0 / method.max_depth, 1.0 / method.min_depth
    fraction = ((1.0 / depth - low) / (high - low)).clamp(1e-6, 1 - 1e-6)
    return torch.log(fraction / (1 - fraction)) - method.logit_offset


@pytest.fixture(scope="module")
def sequence():
    dataset = SyntheticDataset("val", 3, 64, 320, frame_ids=["-1", "1"])
    return [dataset[i] for i in range(3)]


def _loss(method, sample, depth):
    target = sample["frames"]["0"][None]
    sources = {k: sample["frames"][k][None] for k in ("-1", "1")}
    transforms = {k: sample["poses_gt"][k][None] for k in ("-1", "1")}
    return method([_logits(method, depth)], target, sources, transforms, sample["K"][None])


def test_true_depth_wins_the_monocular_loss(sequence):
    method = BaselineMethod(depth_range=[3.0, 75.0], smoothness_weight=0.0)
    for index, sample in enumerate(sequence):
        truth = sample["depth_gt"][None]
        out = {
            "true": _loss(method, sample, truth),
            "constant": _loss(method, sample, torch.full_like(truth, float(truth.median()))),
            "x0.7": _loss(method, sample, 0.7 * truth),
            "x1.3": _loss(method, sample, 1.3 * truth),
        }
        # The automask keeps nearly every pixel for the true geometry: the frames carry parallax.
        assert out["true"]["stats/automasked"] < 0.1, f"sample {index}: {out['true']['stats/automasked']:.3f}"
        for name in ("constant", "x0.7", "x1.3"):
            ratio = out[name]["loss/photometric"] / out["true"]["loss/photometric"]
            assert ratio > 1.5, f"sample {index}: {name} loss only {ratio:.2f}x the true depth's"
            # the wrong depths are automasked more: the identity error beats their warps where they are wrong
            assert out[name]["stats/automasked"] > out["true"]["stats/automasked"]
        assert math.isfinite(float(out["true"]["loss"]))
