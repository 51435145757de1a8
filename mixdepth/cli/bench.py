"""``make bench`` / ``python -m mixdepth.cli.bench``: loss, training-step and evaluation throughput.

Prints the results and writes ``bench_results/bench.json``. Targets (checked and reported, never asserted in tests):
the mixture loss at most 2.5x the baseline loss, memory saved for backward proportional to ``B x H x W``, and a
mixture training step at most 1.15x the baseline step for ConvNeXt-Base at 192x640, loading a KITTI-sized batch
faster than one training step, and the metric suite's images per second at KITTI resolution.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path

import torch

from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.methods import BaselineMethod, MixtureMethod
from mixdepth.networks import DepthNet, TimmEncoder, build_decoder

LOSS_RATIO_TARGET = 2.5
STEP_RATIO_TARGET = 1.15
POINTCLOUD_TARGET_S = 0.5


def _timed(fn: Callable[[], None], repeats: int, device: torch.device) -> float:
    fn()  # warm-up (allocator, kernels)
    times = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def _scene(batch: int, height: int, width: int, sources: int, device: torch.device, seed: int = 0):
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


def _raw_outputs(method, batch: int, height: int, width: int, scales: int, device: torch.device):
    return [
        torch.randn(batch, method.out_channels, height >> s, width >> s, device=device, requires_grad=True)
        for s in range(scales)
    ]


def saved_bytes_for_backward(method, batch: int, height: int, width: int, sources: int, scales: int) -> int:
    """Bytes of tensors autograd keeps for the backward pass of one loss evaluation (CPU)."""
    device = torch.device("cpu")
    target, images, transforms, K = _scene(batch, height, width, sources, device)
    outputs = _raw_outputs(method, batch, height, width, scales, device)
    total = 0

    def pack(tensor: torch.Tensor) -> torch.Tensor:
        nonlocal total
        total += tensor.numel() * tensor.element_size()
        return tensor

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        method(outputs, target, images, transforms, K)["loss"]
    return total


def bench_loss(batch: int, height: int, width: int, sources: int, scales: int, repeats: int, device: torch.device):
    """Forward + backward time of the mixture and baseline losses on random inputs."""
    target, images, transforms, K = _scene(batch, height, width, sources, device)
    result = {}
    for name, method in (("baseline", BaselineMethod()), ("mixture", MixtureMethod())):
        method = method.to(device)
        outputs = _raw_outputs(method, batch, height, width, scales, device)

        def run(method=method, outputs=outputs) -> None:
            method(outputs, target, images, transforms, K)["loss"].backward()

        result[f"{name}_s"] = _timed(run, repeats, device)
    result["ratio"] = result["mixture_s"] / result["baseline_s"]
    result["target_ratio"] = LOSS_RATIO_TARGET
    # Memory kept for backward must scale with B x H x W only: doubling B doubles it, as does doubling H x W.
    small = saved_bytes_for_backward(MixtureMethod(), 1, height // 2, width // 2, sources, scales)
    double_batch = saved_bytes_for_backward(MixtureMethod(), 2, height // 2, width // 2, sources, scales)
    result["saved_bytes_per_pixel_batch1"] = small / (height // 2 * width // 2)
    result["saved_bytes_ratio_when_batch_doubles"] = double_batch / small
    return result


def bench_step(encoder_name: str, decoder: str, batch: int, height: int, width: int, repeats: int, device):
    """Full training step (forward, backward, Adam) of mixture vs baseline with the same encoder, stereo source."""
    target, images, transforms, K = _scene(batch, height, width, 1, device)
    result = {"encoder": encoder_name, "decoder": decoder}
    for name, method in (("baseline", BaselineMethod()), ("mixture", MixtureMethod())):
        torch.manual_seed(0)
        encoder = TimmEncoder(encoder_name)
        net = DepthNet(encoder, build_decoder(decoder, encoder, method.out_channels)).to(device)
        method = method.to(device)
        optimizer = torch.optim.Adam(list(net.parameters()) + list(method.parameters()), lr=1e-4)

        def step(net=net, method=method, optimizer=optimizer) -> None:
            loss = method(net(target), target, images, transforms, K)["loss"]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()

        result[f"{name}_s"] = _timed(step, repeats, device)
    result["ratio"] = result["mixture_s"] / result["baseline_s"]
    result["target_ratio"] = STEP_RATIO_TARGET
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
    seconds = _timed(lambda: evaluate(FixedPrediction(), [batch], progress=False), repeats, torch.device("cpu"))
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
        result[f"{name}_s"] = _timed(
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
    }
    if "loss" not in args.skip:
        print(f"loss: batch {args.batch}, {args.height}x{args.width}, {args.sources} sources, {args.scales} scales")
        report["loss"] = bench_loss(
            args.batch, args.height, args.width, args.sources, args.scales, args.repeats, device
        )
        print(json.dumps(report["loss"], indent=2))
    if "stages" not in args.skip:
        from mixdepth.cli.bench_stages import bench_stages

        print("loss stages (forward + backward, per loss call)")
        report["stages"] = bench_stages(
            args.batch, args.height, args.width, args.sources, args.scales, args.repeats, device, _timed
        )
        print(json.dumps(report["stages"], indent=2))
    if "step" not in args.skip:
        batch = args.step_batch or args.batch
        print(f"training step: {args.encoder} + {args.decoder}, batch {batch}, {args.height}x{args.width}, stereo")
        report["step"] = bench_step(args.encoder, args.decoder, batch, args.height, args.width, args.repeats, device)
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
