"""In-process A/B of a loss-speed lever: the mixture loss (forward + backward) with a module attribute toggled.

Timing the same code in two processes on this project's CPU machines differs by up to 25 % (docs/benchmarks.md), so
a lever is measured inside one process: each round runs the loss once with every variant, in turn, after warm-up,
and the per-round ratios are reported. A variant is a set of ``module:attribute=value`` patches, each value a
Python expression (a literal, or ``lambda *args: False`` to switch a path off); the base variant has none. The
baseline loss runs in the same rounds, so the mixture / baseline ratio of each variant comes out of the same
machine state.

    python experiments/loss_ab.py --variant eager_sensitivity \
        "mixdepth.core.propagation:_fused_warp_takes=lambda *args: False" --rounds 4

``--profile NAME`` instead runs the torch profiler over two calls of that variant and prints its top operators.
"""

from __future__ import annotations

import argparse
import importlib
import statistics
from collections.abc import Callable
from contextlib import contextmanager

import torch

from mixdepth.cli.bench_step import raw_outputs, scene, timed_alternating  # the entry layer: its memory setting
from mixdepth.methods import BaselineMethod, MixtureMethod


def parse_patch(text: str) -> tuple[object, str, object]:
    """``module:attribute=expression`` -> (module, attribute, value); the attribute must exist."""
    target, sep, literal = text.partition("=")
    module_name, colon, attribute = target.partition(":")
    if not sep or not colon or not attribute:
        raise SystemExit(f"a patch is module:attribute=value, got {text!r}")
    module = importlib.import_module(module_name)
    if not hasattr(module, attribute):
        raise SystemExit(f"{module_name} has no attribute {attribute!r} (patch {text!r})")
    try:
        value = eval(literal, {})  # noqa: S307 - a developer's own command line
    except Exception as error:
        raise SystemExit(f"the value of patch {text!r} does not evaluate: {error}") from None
    return module, attribute, value


@contextmanager
def patched(patches: list[tuple[object, str, object]]):
    saved = [(module, attribute, getattr(module, attribute)) for module, attribute, _ in patches]
    try:
        for module, attribute, value in patches:
            setattr(module, attribute, value)
        yield
    finally:
        for module, attribute, value in saved:
            setattr(module, attribute, value)


def loss_call(method, args, outputs) -> Callable[[], None]:
    def run() -> None:
        method(outputs, *args)["loss"].backward()

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--variant", nargs="+", action="append", default=[], metavar=("NAME", "PATCH"), help="a name, then patches"
    )
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--height", type=int, default=192)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--sources", type=int, default=2)
    parser.add_argument("--scales", type=int, default=4)
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--profile", default=None, help="profile this variant instead of timing")
    args = parser.parse_args()

    variants = {"base": []}
    for name, *patches in args.variant:
        if name in variants:
            raise SystemExit(f"variant {name!r} given twice")
        variants[name] = [parse_patch(p) for p in patches]
    device = torch.device("cpu")
    inputs = scene(args.batch, args.height, args.width, args.sources, device)
    baseline, mixture = BaselineMethod(), MixtureMethod()
    size = (args.batch, args.height, args.width, args.scales, device)
    base_run = loss_call(baseline, inputs, raw_outputs(baseline, *size))
    mix_outputs = raw_outputs(mixture, *size)

    def variant_run(patches) -> Callable[[], None]:
        run = loss_call(mixture, inputs, mix_outputs)

        def call() -> None:
            with patched(patches):
                run()

        return call

    runs = {"baseline": base_run, **{name: variant_run(p) for name, p in variants.items()}}
    if args.profile is not None:
        if args.profile not in runs:
            raise SystemExit(f"--profile {args.profile!r}: no such variant (have {', '.join(runs)})")
        runs[args.profile]()
        with torch.profiler.profile() as profile:
            for _ in range(2):
                runs[args.profile]()
        print(profile.key_averages().table(sort_by="self_cpu_time_total", row_limit=25))
        return
    times = timed_alternating(runs, args.rounds, device)
    print(f"threads {torch.get_num_threads()}, batch {args.batch}, {args.height}x{args.width}, {args.rounds} rounds")
    for name, seconds in times.items():
        ratios = [s / b for s, b in zip(seconds, times["baseline"], strict=True)]
        rounds = " ".join(f"{s:.3f}" for s in seconds)
        line = f"{name:>24}: median {statistics.median(seconds):6.3f} s  rounds {rounds}"
        if name != "baseline":
            line += f"  / baseline median {statistics.median(ratios):.2f}x"
        print(line)


if __name__ == "__main__":
    main()
