"""``make bench`` / ``python -m mixdepth.cli.bench``: loss, training-step and evaluation throughput.

Prints the results and writes ``bench_results/bench.json``. Targets (checked and reported, never asserted in tests):
the mixture loss at most 2.5x the baseline loss, memory saved for backward proportional to ``B x H x W``, a
mixture training step at most 1.5x (CPU) or 1.15x (GPU) the baseline step for ConvNeXt-Base at 192x640, loading a
KITTI-sized batch faster than one training step, at least 10 images/s for the metric suite at KITTI resolution, and
at most 0.5 s for the point-cloud metrics of a dense image whatever the prediction. ``--device cuda --precision
bf16-mixed --mode MS`` is the paper's GPU setting (``experiments/gpu_check.sh``).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
from pathlib import Path

import torch

from mixdepth.cli.bench_step import (
    COMPILE_CHOICES,
    MODE_SOURCES,
    PRECISIONS,
    bench_step,
    raw_outputs,
    scene,
    timed,
    timed_alternating,
)
from mixdepth.core.window_variance import fused_kernel_available
from mixdepth.methods import BaselineMethod, MixtureMethod

LOSS_RATIO_TARGET = 2.5
# The step target: 1.5x on CPU, 1.15x on a GPU (where the encoder dominates and the loss fuses).
STEP_RATIO_TARGET = {"cpu": 1.5, "cuda": 1.15}
POINTCLOUD_TARGET_S = 0.5


def saved_bytes_for_backward(method, batch: int, height: int, width: int, sources: int, scales: int) -> int:
    """Bytes of tensors autograd keeps for the backward pass of one loss evaluation (CPU)."""
    device = torch.device("cpu")
    target, images, transforms, K = scene(batch, height, width, sources, device)
    outputs = raw_outputs(method, batch, height, width, scales, device)
    total = 0

    def pack(tensor: torch.Tensor) -> torch.Tensor:
        nonlocal total
        total += tensor.numel() * tensor.element_size()
        return tensor

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        method(outputs, target, images, transforms, K)["loss"]
    return total


def bench_loss(
    batch: int,
    height: int,
    width: int,
    sources: int,
    scales: int,
    repeats: int,
    device: torch.device,
    compile_loss: bool = False,
):
    """Forward + backward time of the mixture and baseline losses on random inputs (``compile_loss``: through
    ``torch.compile``, reporting how many graphs were compiled over the timed calls)."""
    from torch._dynamo.utils import counters

    target, images, transforms, K = scene(batch, height, width, sources, device)
    result: dict = {"compile": compile_loss}
    variants = {
        "baseline": BaselineMethod(compile=compile_loss),
        "mixture": MixtureMethod(compile=compile_loss),
        # the same maths, intermediates recomputed in the backward pass (model.recompute_errors=true)
        "mixture_recompute": MixtureMethod(compile=compile_loss, recompute_errors=True),
        # the released code's centre-pixel error variance instead of the exact window (model.error_variance=center)
        "mixture_center": MixtureMethod(compile=compile_loss, error_variance="center"),
        # each scale compared at its own resolution (model.loss_resolution=scale), both methods
        "baseline_scale": BaselineMethod(compile=compile_loss, loss_resolution="scale"),
        "mixture_scale": MixtureMethod(compile=compile_loss, loss_resolution="scale"),
    }
    runs = {}
    for name, method in variants.items():
        method = method.to(device)
        outputs = raw_outputs(method, batch, height, width, scales, device)

        def run(method=method, outputs=outputs) -> None:
            method(outputs, target, images, transforms, K)["loss"].backward()

        runs[name] = run
    # The headline pair alternates, round by round (the ratio of the target); the variants run one by one.
    graphs = counters["stats"]["unique_graphs"]
    paired = timed_alternating({name: runs[name] for name in ("baseline", "mixture")}, repeats, device)
    for name, times in paired.items():
        result[f"{name}_s"] = statistics.median(times)
    result["mixture_ratio_per_round"] = [m / b for b, m in zip(paired["baseline"], paired["mixture"], strict=True)]
    if compile_loss:
        result["baseline_and_mixture_compiled_graphs"] = counters["stats"]["unique_graphs"] - graphs
    for name, run in runs.items():
        if name not in paired:
            graphs = counters["stats"]["unique_graphs"]
            result[f"{name}_s"] = timed(run, repeats, device)
            if compile_loss:
                result[f"{name}_compiled_graphs"] = counters["stats"]["unique_graphs"] - graphs
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
            run()
            result[f"{name}_peak_memory_gib"] = torch.cuda.max_memory_allocated(device) / 2**30
    for name in variants:
        if name != "baseline":
            result[f"{name}_ratio"] = result[f"{name}_s"] / result["baseline_s"]
    result["mixture_scale_ratio_vs_baseline_scale"] = result["mixture_scale_s"] / result["baseline_scale_s"]
    result["ratio"] = result["mixture_ratio"]
    result["target_ratio"] = LOSS_RATIO_TARGET
    if device.type == "cuda":
        for name in variants:
            result[f"{name}_peak_memory_ratio"] = result[f"{name}_peak_memory_gib"] / result["baseline_peak_memory_gib"]
    # Memory kept for backward (CPU, at half the size): it must scale with B x H x W only, so doubling B doubles it.
    args = (height // 2, width // 2, sources, scales)
    baseline_kept = saved_bytes_for_backward(BaselineMethod(), 1, *args)
    kept = {
        "mixture": saved_bytes_for_backward(MixtureMethod(), 1, *args),
        "mixture_recompute": saved_bytes_for_backward(MixtureMethod(recompute_errors=True), 1, *args),
    }
    for name, count in kept.items():
        result[f"{name}_saved_bytes_per_pixel"] = count / (height // 2 * width // 2)
        result[f"{name}_saved_bytes_vs_baseline"] = count / baseline_kept
    result["saved_bytes_ratio_when_batch_doubles"] = (
        saved_bytes_for_backward(MixtureMethod(), 2, *args) / kept["mixture"]
    )
    return result


def bench_eval(images: int, points: int, repeats: int) -> dict:
    """Full metric suite throughput at KITTI resolution 1242x375 with about ``points`` valid GT pixels per image."""
    from mixdepth.evaluation import evaluate

    height, width = 375, 1242
    generator = torch.Generator().manual_seed(0)
    gt = 5 + 40 * torch.rand(images, 1, height, width, generator=generator)
    keep = torch.rand(images, 1, height, width, generator=generator) < points / (height * width)
    gt = torch.where(keep, gt, torch.zeros_like(gt))

    class FixedPrediction(torch.nn.Module):
        def predict_depth(self, image, size):
            return {"depth": (gt[: image.shape[0]] + 1.0).clamp(min=1.0)[..., : size[0], : size[1]]}

    K = torch.tensor([[721.5, 0, 609.6], [0, 721.5, 172.9], [0, 0, 1.0]])
    batch = {
        "depth_gt": gt,
        "inputs": {"0": torch.rand(images, 3, height, width)},
        "K": K.expand(images, 3, 3),
        "index": torch.arange(images),
    }
    seconds = timed(lambda: evaluate(FixedPrediction(), [batch], progress=False), repeats, torch.device("cpu"))
    return {"images": images, "valid_points_per_image": points, "images_per_s": images / seconds}


def bench_pointcloud(repeats: int) -> dict:
    """Seconds per dense 192x640 synthetic test image of :func:`pointcloud_metrics`, for a prediction near the truth
    and for constant 10 m and 30 m ones (the degenerate outputs of an early checkpoint); target at most 0.5 s each."""
    from mixdepth.data.synthetic import SyntheticDataset
    from mixdepth.evaluation.metrics import pointcloud_metrics

    sample = SyntheticDataset("test", 1, 192, 640, ["0"], cache=False)[0]
    gt, K = sample["depth_gt"][0].double(), sample["K"]
    mask = gt > 0
    predictions = {
        "near": gt * 1.05,
        "constant_10m": torch.full_like(gt, 10.0),
        "constant_30m": torch.full_like(gt, 30.0),
    }
    result: dict = {"points": int(mask.sum()), "target_s": POINTCLOUD_TARGET_S}
    for name, pred in predictions.items():
        result[f"{name}_s"] = timed(
            lambda pred=pred: pointcloud_metrics(pred, gt, K, mask), repeats, torch.device("cpu")
        )
    result["met"] = all(result[f"{name}_s"] <= POINTCLOUD_TARGET_S for name in predictions)
    return result


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="auto", help="cpu, cuda or auto")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--height", type=int, default=192)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--sources", type=int, default=2)
    parser.add_argument("--scales", type=int, default=4)
    parser.add_argument("--encoder", default="convnext_base")
    parser.add_argument("--decoder", default="md2", choices=["md2", "hrdepth"])
    parser.add_argument("--step-batch", type=int, default=None, help="batch of the training-step benchmark")
    parser.add_argument("--mode", default="S", choices=sorted(MODE_SOURCES), help="sources of the training step")
    parser.add_argument("--precision", default="32", choices=PRECISIONS, help="training-step precision")
    parser.add_argument("--compile", default="none", choices=COMPILE_CHOICES, help="torch.compile the loss / all")
    parser.add_argument("--recompute", action="store_true", help="training step: mixture with recompute_errors")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2, help="DataLoader workers of the data benchmark")
    parser.add_argument(
        "--skip", nargs="*", default=[], choices=["loss", "stages", "step", "eval", "pointcloud", "data"]
    )
    parser.add_argument("--output", default="bench_results/bench.json")
    args = parser.parse_args(argv)
    device = torch.device(
        "cuda"
        if args.device == "auto" and torch.cuda.is_available()
        else ("cpu" if args.device == "auto" else args.device)
    )
    report: dict = {
        "device": str(device),
        "machine": platform.processor() or platform.machine(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        # Whether the CPU error moments ran in the fused kernels (MIXDEPTH_FUSED_KERNEL=0 or no compiler: eager).
        "fused_cpu_kernels": device.type == "cpu" and fused_kernel_available(),
    }
    if "loss" not in args.skip:
        print(f"loss: batch {args.batch}, {args.height}x{args.width}, {args.sources} sources, {args.scales} scales")
        report["loss"] = bench_loss(
            args.batch, args.height, args.width, args.sources, args.scales, args.repeats, device, args.compile != "none"
        )
        print(json.dumps(report["loss"], indent=2))
    if "stages" not in args.skip:
        from mixdepth.cli.bench_stages import bench_stages

        print("loss stages (forward + backward, per loss call)")
        report["stages"] = bench_stages(
            args.batch, args.height, args.width, args.sources, args.scales, args.repeats, device
        )
        print(json.dumps(report["stages"], indent=2))
    if "step" not in args.skip:
        batch = args.step_batch or args.batch
        print(
            f"training step: {args.encoder} + {args.decoder}, batch {batch}, {args.height}x{args.width}, mode "
            f"{args.mode}, precision {args.precision}, compile {args.compile}"
        )
        report["step"] = bench_step(
            args.encoder,
            args.decoder,
            batch,
            args.height,
            args.width,
            args.repeats,
            device,
            args.mode,
            args.precision,
            args.compile,
            args.recompute,
        )
        report["step"]["target_ratio"] = STEP_RATIO_TARGET.get(device.type, STEP_RATIO_TARGET["cuda"])
        print(json.dumps(report["step"], indent=2))
    if "eval" not in args.skip:
        print("evaluation: full metric suite at 1242x375, ~20k valid points per image")
        report["eval"] = bench_eval(images=4, points=20000, repeats=args.repeats)
        print(json.dumps(report["eval"], indent=2))
    if "pointcloud" not in args.skip:
        print("point-cloud metrics: one dense 192x640 synthetic image, near and constant predictions")
        report["pointcloud"] = bench_pointcloud(args.repeats)
        print(json.dumps(report["pointcloud"], indent=2))
    if "data" not in args.skip:
        from mixdepth.cli.bench_data import bench_data_loading

        print(f"data: KITTI-sized batch of 8 (1242x375 PNG -> 640x192, augmented), {args.workers} workers")
        report["data"] = bench_data_loading(num_workers=args.workers, batch_size=8)
        # Target: loading beats one CPU training step of the smallest encoder (the cheapest, baseline, step).
        smallest = bench_step("convnext_atto", "md2", 8, 192, 640, 2, torch.device("cpu"))
        report["data"]["smallest_encoder_cpu_step_s"] = smallest["baseline_s"]
        report["data"]["faster_than_training_step"] = report["data"]["seconds_per_batch"] < smallest["baseline_s"]
        print(json.dumps(report["data"], indent=2))
    output = Path(args.output)
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(report, indent=2))
    print(f"written {output}")
    return report


if __name__ == "__main__":
    main()
