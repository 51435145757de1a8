"""Stage breakdown of the mixture and baseline losses (the ``stages`` entry of ``make bench``).

Each stage is timed forward + backward on its own, with fresh leaf inputs, and multiplied by how often one loss
call runs it (scales x sources), so the entries add up to about the whole loss.

The mixture's floor is the work it cannot avoid relative to the baseline: two components' warps and SSIM (2x the
baseline's), the bilinear derivative sampling, and the first-order variance terms.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from mixdepth.cli.bench_step import scene, timed
from mixdepth.core.distribution import upsample
from mixdepth.core.photometric import error_moments, photometric_error, target_window_stats
from mixdepth.core.propagation import warp, warp_with_sensitivity
from mixdepth.losses.reprojection import min_over_sources
from mixdepth.losses.selection import component_gate, mixture_loss_maps, selection_weights
from mixdepth.losses.smoothness import edge_aware_smoothness
from mixdepth.methods import BaselineMethod, MixtureMethod
from mixdepth.methods.common import automask_errors

__all__ = ["bench_stages"]


def _backward_all(outputs) -> None:
    tensors = [t for t in (outputs if isinstance(outputs, (tuple, list)) else [outputs]) if t.requires_grad]
    torch.autograd.backward(tensors, [torch.ones_like(t) for t in tensors])


def _leaf(shape, device, low=0.0, high=1.0, seed=0) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return (low + (high - low) * torch.rand(shape, generator=generator)).to(device).requires_grad_()


def bench_stages(batch, height, width, sources, scales, repeats, device) -> dict:
    """Seconds per loss call of each stage, forward + backward, for both methods (see the module docstring)."""
    target, images, transforms, K = scene(batch, height, width, sources, device)
    source, transform = next(iter(images.values())), next(iter(transforms.values()))
    calls = scales * sources
    mixture, baseline = MixtureMethod().to(device), BaselineMethod().to(device)
    double = 2 * batch
    targets = target.repeat(2, 1, 1, 1)
    stats2 = target_window_stats(targets)
    disp2 = _leaf((double, 1, height, width), device, 0.02, 0.2)
    var2 = _leaf((double, 1, height, width), device, 1e-6, 1e-4, seed=1)
    color2 = _leaf((double, 3, height, width), device, seed=2)
    sens2 = _leaf((double, 3, height, width), device, -1.0, 1.0, seed=3)
    mean_pair = [_leaf((batch, 2, height, width), device, seed=4 + i) for i in range(sources)]
    var_pair = [_leaf((batch, 2, height, width), device, 0.0, 1e-3, seed=8 + i) for i in range(sources)]
    valid_pair = [torch.ones(batch, 2, height, width, dtype=torch.bool, device=device)] * sources
    alpha = _leaf((batch, 1, height, width), device, seed=12)
    identity = automask_errors(target, images, include_stereo=True)

    def raw_stage(channels: int, decode) -> Callable[[], None]:
        raws = [_leaf((batch, channels, height >> s, width >> s), device, -1, 1, seed=20 + s) for s in range(scales)]

        def run() -> None:
            outs = []
            for raw in raws:
                decoded = decode(raw)
                outs += [upsample(x, (height, width)) for x in decoded]
            _backward_all(outs)

        return run

    def mixture_decode(raw):
        params = mixture.decode(raw)
        return params.mu, params.var, params.alpha

    def selection() -> None:
        mean, var, _, _ = min_over_sources(mean_pair, var_pair, valid_pair, identity)
        weights = selection_weights(mean, var, alpha)
        maps = mixture_loss_maps(mean, var, alpha, weights, component_gate(weights, alpha))
        _backward_all(list(maps.values()))

    def smoothness(channels: int) -> Callable[[], None]:
        disps = [_leaf((batch, 1, height >> s, width >> s), device, 0.02, 0.2, seed=30 + s) for s in range(scales)]
        images_at = [torch.nn.functional.interpolate(target, size=d.shape[-2:], mode="area") for d in disps]
        return lambda: _backward_all(
            [
                edge_aware_smoothness(d, image)
                for d, image in zip(disps, images_at, strict=True)
                for _ in range(channels)
            ]
        )

    once = {
        "mixture/decode+upsample": raw_stage(5, mixture_decode),
        "mixture/smoothness": smoothness(2),
        "mixture/automask+target stats": lambda: (automask_errors(target, images), target_window_stats(targets)),
        "baseline/decode+upsample": raw_stage(1, lambda raw: [baseline.decode(raw)]),
        "baseline/smoothness": smoothness(1),
        "baseline/automask+target stats": lambda: (automask_errors(target, images), target_window_stats(target)),
    }
    twice = (2, 1, 1, 1)
    per_call = {
        "mixture/warp+derivative sampling": lambda: _backward_all(
            warp_with_sensitivity(source.repeat(twice), disp2, K.repeat(2, 1, 1), transform.repeat(2, 1, 1))[:2]
        ),
        "mixture/SSIM+error mean": lambda: _backward_all(photometric_error(color2, targets, target_stats=stats2)),
        "mixture/error mean+window variance": lambda: _backward_all(
            error_moments(color2, sens2, var2, targets, target_stats=stats2)
        ),
        "mixture/selection+losses (per scale)": selection,
        "baseline/warp": lambda: _backward_all(warp(source, disp2[:batch], K, transform)[0]),
        "baseline/SSIM+error": lambda: _backward_all(
            photometric_error(color2[:batch], target, target_stats=target_window_stats(target))
        ),
    }
    result: dict = {}
    for name, fn in once.items():
        result[name] = timed(fn, repeats, device)
    for name, fn in per_call.items():
        count = scales if "per scale" in name else calls
        result[name] = timed(fn, repeats, device) * count
    # The variance's own share: the moments minus the error mean they also compute.
    result["mixture/window variance only"] = (
        result["mixture/error mean+window variance"] - result["mixture/SSIM+error mean"]
    )
    for method in ("mixture", "baseline"):
        keys = [k for k in result if k.startswith(method) and k not in ("mixture/window variance only",)]
        if method == "mixture":
            keys.remove("mixture/SSIM+error mean")  # contained in "error mean+window variance"
        result[f"{method}/sum"] = sum(result[k] for k in keys)
    return {"batch": batch, "height": height, "width": width, "sources": sources, "scales": scales, "seconds": result}
