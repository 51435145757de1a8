"""Benchmark inputs and the full training-step benchmark of ``make bench`` (CPU or CUDA, fp32 or bf16 autocast).

The step is what a training run repeats: depth network forward, the pose network for each temporal source (modes
M and MS), the method's loss, backward and an Adam step. It reports seconds per step, images per second, peak GPU
memory and the projected wall time of the paper's run (:data:`PAPER_EPOCHS` x :data:`PAPER_IMAGES`).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from contextlib import nullcontext

import torch

from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.methods import BaselineMethod, MixtureMethod
from mixdepth.networks import DepthNet, PoseNet, TimmEncoder, build_decoder

__all__ = [
    "PAPER_EPOCHS",
    "PAPER_IMAGES",
    "WARMUP_CALLS",
    "timed",
    "timed_alternating",
    "scene",
    "raw_outputs",
    "bench_step",
]

PAPER_EPOCHS = 30
PAPER_IMAGES = 39_810  # KITTI Eigen-Zhou training split
MODE_SOURCES = {"S": ("s",), "M": ("-1", "1"), "MS": ("-1", "1", "s")}
PRECISIONS = ("32", "bf16-mixed")
COMPILE_CHOICES = ("none", "loss", "all")


# Warm-up calls before timing. On CPU the first two calls of the batch-8 mixture loss took 10 and 9 s and every later
# one 6.5-7.5 s (the allocator's heap growing to the loss's working set, measured 2026-12-23); with one warm-up the
# median of three mixed the slow second call in.
WARMUP_CALLS = 2


def timed(fn: Callable[[], object], repeats: int, device: torch.device) -> float:
    """Median seconds of ``repeats`` calls of ``fn`` after :data:`WARMUP_CALLS` warm-up calls (synchronising CUDA)."""
    times = timed_alternating({"fn": fn}, repeats, device)["fn"]
    return sorted(times)[len(times) // 2]


def timed_alternating(fns: dict[str, Callable[[], object]], repeats: int, device: torch.device) -> dict[str, list]:
    """Seconds of ``repeats`` rounds in which every ``fn`` runs once, in turn.

    Interleaving puts both sides of a ratio under the same machine state (its speed drifts by up to 2x between
    minutes). Each ``fn`` is warmed up :data:`WARMUP_CALLS` times first (allocator, kernels, compilation). Returns
    each name's list of times, round by round.
    """
    for fn in fns.values():
        for _ in range(WARMUP_CALLS):
            fn()
    times: dict[str, list] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            if device.type == "cuda":
                torch.cuda.synchronize()
            start = time.perf_counter()
            fn()
            if device.type == "cuda":
                torch.cuda.synchronize()
            times[name].append(time.perf_counter() - start)
    return times


def scene(batch: int, height: int, width: int, sources: int, device: torch.device, seed: int = 0):
    """Random target, ``sources`` source images with small random poses, and KITTI-like intrinsics."""
    generator = torch.Generator().manual_seed(seed)
    target = torch.rand(batch, 3, height, width, generator=generator).to(device)
    images = {str(i + 1): torch.rand(batch, 3, height, width, generator=generator).to(device) for i in range(sources)}
    transforms = {
        key: pose_vec_to_matrix(
            0.01 * torch.randn(batch, 3, generator=generator), 0.2 * torch.randn(batch, 3, generator=generator)
        ).to(device)
        for key in images
    }
    K = torch.tensor([[0.58 * width, 0, width / 2], [0, 1.92 * height, height / 2], [0, 0, 1.0]], device=device)
    return target, images, transforms, K.expand(batch, 3, 3).contiguous()


def raw_outputs(method, batch: int, height: int, width: int, scales: int, device: torch.device) -> list[torch.Tensor]:
    """Random raw decoder outputs, one per scale, that require gradients."""
    return [
        torch.randn(batch, method.out_channels, height >> s, width >> s, device=device, requires_grad=True)
        for s in range(scales)
    ]


def _check_step_options(mode: str, precision: str, compile_mode: str) -> None:
    if mode not in MODE_SOURCES:
        raise ValueError(f"mode must be one of {sorted(MODE_SOURCES)}, got {mode!r}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if compile_mode not in COMPILE_CHOICES:
        raise ValueError(f"compile must be one of {COMPILE_CHOICES}, got {compile_mode!r}")


def _record_step(result: dict, name: str, batch: int, seconds: float) -> None:
    images_per_s = batch / seconds
    result[f"{name}_s"] = seconds
    result[f"{name}_images_per_s"] = images_per_s
    result[f"{name}_paper_run_hours"] = PAPER_EPOCHS * PAPER_IMAGES / images_per_s / 3600


def bench_step(
    encoder_name: str,
    decoder: str,
    batch: int,
    height: int,
    width: int,
    repeats: int,
    device: torch.device,
    mode: str = "S",
    precision: str = "32",
    compile_mode: str = "none",
    recompute: bool = False,
) -> dict:
    """Full training step of the mixture and the baseline with the same networks (see the module docstring).

    Args:
        mode: ``"S"`` (stereo source), ``"M"`` (frames -1, +1 with the pose network) or ``"MS"``.
        precision: ``"32"`` or ``"bf16-mixed"`` (autocast; the sampling grid stays float32 inside the warp).
        compile_mode: ``"none"``, ``"loss"`` (``model.compile=true``) or ``"all"`` (also the networks).
        recompute: the mixture with ``model.recompute_errors=true``.
    """
    _check_step_options(mode, precision, compile_mode)
    source_ids = MODE_SOURCES[mode]
    target, images, _, K = scene(batch, height, width, len(source_ids), device)
    frames = dict(zip(source_ids, images.values(), strict=True))
    stereo = pose_vec_to_matrix(torch.zeros(batch, 3), torch.tensor([[-0.1, 0.0, 0.0]]).expand(batch, 3)).to(device)
    autocast = (
        torch.autocast(device_type=device.type, dtype=torch.bfloat16) if precision == "bf16-mixed" else nullcontext()
    )
    result: dict = {
        "encoder": encoder_name,
        "decoder": decoder,
        "mode": mode,
        "batch": batch,
        "size": [height, width],
        "precision": precision,
        "compile": compile_mode,
        "recompute_errors": recompute,
    }
    steps = {}
    for name, method_class in (("baseline", BaselineMethod), ("mixture", MixtureMethod)):
        torch.manual_seed(0)
        options = {"recompute_errors": True} if recompute and method_class is MixtureMethod else {}
        method = method_class(depth_range=(1.0, 80.0), compile=compile_mode != "none", **options).to(device)
        encoder = TimmEncoder(encoder_name)
        net = DepthNet(encoder, build_decoder(decoder, encoder, method.out_channels)).to(device)
        pose_net = PoseNet(translation_scale=0.05 * method.output_range.init_depth).to(device) if mode != "S" else None
        if compile_mode == "all":
            net.compile()
            if pose_net is not None:
                pose_net.compile()
        parameters = list(net.parameters()) + list(method.parameters())
        parameters += list(pose_net.parameters()) if pose_net is not None else []
        optimizer = torch.optim.Adam(parameters, lr=1e-4)

        def step(net=net, method=method, pose_net=pose_net, optimizer=optimizer) -> None:
            with autocast:
                transforms = {}
                for source, image in frames.items():
                    if source == "s":
                        transforms[source] = stereo
                    else:
                        pair = (image, target) if int(source) < 0 else (target, image)
                        axisangle, translation = pose_net(*pair)
                        invert = int(source) < 0
                        transforms[source] = pose_vec_to_matrix(axisangle.float(), translation.float(), invert=invert)
                outputs = [output.float() for output in net(target)]
                loss = method(outputs, target, frames, transforms, K)["loss"]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()

        if device.type == "cuda":
            # One model at a time on the GPU, so that each peak memory is its own.
            torch.cuda.reset_peak_memory_stats(device)
            _record_step(result, name, batch, timed(step, repeats, device))
            result[f"{name}_peak_memory_gib"] = torch.cuda.max_memory_allocated(device) / 2**30
            del net, method, pose_net, optimizer, step
            torch.cuda.empty_cache()
        else:
            steps[name] = step
    if steps:
        # On CPU the two alternate step by step: the machine's speed drifts by up to 2x between minutes.
        for name, times in timed_alternating(steps, repeats, device).items():
            _record_step(result, name, batch, statistics.median(times))
    result["ratio"] = result["mixture_s"] / result["baseline_s"]
    return result
