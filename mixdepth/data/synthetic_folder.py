"""Export the built-in synthetic scenes as a folder dataset (``data=folder`` layout), optionally at another scale.

    mixdepth-data synth-folder --output DIR [--samples 32] [--height 64 --width 320] [--scene street|near]
                               [--world-scale 0.2] [--baseline 0.54]

Scaling the whole world by ``s`` leaves every image unchanged and multiplies every depth and the stereo baseline by
``s``. With ``s = 0.2`` the street scenes (3-72 m) become a near-range scene (0.6-14 m, median about 2.5 m), but one
whose depths still span a factor of 25. ``--scene near`` draws narrow short streets (background wall at 16-20 m)
and scales them by a quarter: about 1-5 m, median about 2.1 m, the span an indoor or close-range stereo rig sees.
Everything is rendered by the project's own renderer with exact ground truth. The tree is stereo only: one sequence
whose frames are the target views of successive scenes, each with ``right/`` and ``depth/``; ``calib.yaml``
declares the camera, the baseline and the scene's ``depth_range``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.data.synthetic_layout import NEAR, NEAREST_OBJECT_Z, STREET
from mixdepth.data.synthetic_scene import STEREO_BASELINE, kitti_intrinsics

__all__ = ["SCENES", "write_synthetic_folder", "main"]

# Per scene: (layout, default world scale, declared depth range before scaling: nearest object, far background).
SCENES = {
    "street": (STREET, 1.0, (NEAREST_OBJECT_Z, 75.0)),
    "near": (NEAR, 0.25, (NEAR.object_z[0], NEAR.background_z[1])),
}


def write_synthetic_folder(
    root: str | Path,
    samples: int = 32,
    height: int = 64,
    width: int = 320,
    world_scale: float | None = None,
    seed: int = 0,
    sequence: str = "synthetic",
    declare_range: bool = True,
    baseline: float | None = None,
    scene: str = "street",
) -> Path:
    """Write ``samples`` synthetic stereo frames with depth under ``root`` (folder layout, see the module docstring).

    Args:
        root: output folder; refused if it already holds a ``calib.yaml`` (nothing is overwritten).
        world_scale: factor applied to depths and the baseline (``> 0``; ``None``: the scene's own, 1 for
            ``"street"`` and 0.25 for ``"near"``).
        declare_range: write the scaled ``depth_range`` into ``calib.yaml``.
        baseline: stereo baseline of the written tree in metres (``None``: the scaled 0.54 m, i.e. the same images
            as the street scenes). A near scene with a wide baseline has large disparities, as close-range rigs do.
        scene: ``"street"`` (the synthetic dataset's scenes) or ``"near"`` (see the module docstring).

    Returns:
        ``root``.
    """
    root = Path(root)
    if scene not in SCENES:
        raise ValueError(f"scene must be one of {sorted(SCENES)}, got {scene!r}")
    layout, default_scale, scene_range = SCENES[scene]
    world_scale = default_scale if world_scale is None else world_scale
    if not world_scale > 0:
        raise ValueError(f"world_scale must be positive, got {world_scale!r}")
    if (root / "calib.yaml").exists():
        raise FileExistsError(f"{root / 'calib.yaml'} exists: choose an empty output folder")
    baseline = STEREO_BASELINE * world_scale if baseline is None else float(baseline)
    if not baseline > 0:
        raise ValueError(f"baseline must be positive metres, got {baseline!r}")
    # Rendered in the unscaled world, where the right camera sits baseline / world_scale away.
    render_baseline = baseline / world_scale
    dataset = SyntheticDataset(
        "train",
        samples,
        height,
        width,
        frame_ids=["s"],
        seed=seed,
        stereo_baseline=render_baseline,
        layout=layout,
    )
    K = kitti_intrinsics(height, width)  # the camera the dataset renders with
    lines = [
        f"# {samples} synthetic {scene} scenes at {height}x{width}, world scaled by {world_scale} "
        "(mixdepth-data synth-folder)",
        f"fx: {K[0, 0]:.6f}",
        f"fy: {K[1, 1]:.6f}",
        f"cx: {K[0, 2]:.6f}",
        f"cy: {K[1, 2]:.6f}",
        f"baseline: {baseline:.6f}",
    ]
    if declare_range:
        low, high = (world_scale * d for d in scene_range)
        lines.append(f"depth_range: [{low:.6g}, {high:.6g}]")
    for folder in ("left", "right", "depth"):
        (root / sequence / folder).mkdir(parents=True, exist_ok=True)
    for index in range(samples):
        sample = dataset[index]
        name = f"{index:06d}"
        for folder, key in (("left", "0"), ("right", "s")):
            rgb = (sample["frames"][key].permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)
            cv2.imwrite(str(root / sequence / folder / f"{name}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        np.save(root / sequence / "depth" / f"{name}.npy", sample["depth_gt"][0].numpy() * world_scale)
    (root / "calib.yaml").write_text("\n".join(lines) + "\n")
    return root


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mixdepth-data synth-folder", description=__doc__.splitlines()[0])
    parser.add_argument("--output", required=True, help="new folder to write")
    parser.add_argument("--samples", type=int, default=32)
    parser.add_argument("--height", type=int, default=64)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--scene", choices=sorted(SCENES), default="street", help="street (3-75 m) or near (1-5 m)")
    parser.add_argument(
        "--world-scale", type=float, default=None, help="depth and baseline factor (default: 1 street, 0.25 near)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-range", action="store_true", help="do not declare depth_range in calib.yaml")
    parser.add_argument("--baseline", type=float, default=None, help="stereo baseline (m); default: scaled 0.54")
    args = parser.parse_args(argv)
    root = write_synthetic_folder(
        args.output,
        args.samples,
        args.height,
        args.width,
        args.world_scale,
        args.seed,
        declare_range=not args.no_range,
        baseline=args.baseline,
        scene=args.scene,
    )
    print(f"wrote {args.samples} stereo frames with depth to {root}")
    return 0
