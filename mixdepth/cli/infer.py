"""Inference on one's own images: ``mixdepth-infer ckpt_path=... input=FILE_OR_DIR output=DIR`` (``conf/infer.yaml``).

Per image ``NAME`` the output directory receives ``NAME_depth.png`` (uint16, depth x 256 like KITTI, 0 = none),
``NAME_depth.npy`` (float32 metres), ``NAME_depth_color.png``, for mixture models ``NAME_alpha.png`` (mixture
weight, blue 0 / white 0.5 / red 1) and ``NAME_uncertainty.png`` / ``.npy`` (standard deviation of the whole
mixture, in disparity units 1/m), and with ``ply=true`` a coloured ``NAME.ply`` point cloud. Every image is resized
to the network's input size and the prediction brought back to the image's own size before the component is
selected. Images that fail are reported by name at the end; the others are still processed.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import cv2
import hydra
import numpy as np
import torch
from omegaconf import DictConfig

from mixdepth.checkpoint import CheckpointError, inference_options, load_system
from mixdepth.cli.infer_paths import (
    MIN_IMAGE_SIDE,
    InferPathError,
    check_input_output,
    existing_outputs,
    output_suffixes,
)
from mixdepth.config import CONFIG_DIR, refuse_unused_groups
from mixdepth.report.pointcloud_io import depth_to_pointcloud, write_ply
from mixdepth.viz.colormaps import colorize_alpha, colorize_depth, colorize_map

__all__ = [
    "IMAGE_EXTENSIONS",
    "ImageReadError",
    "list_inputs",
    "load_image",
    "default_intrinsics",
    "image_intrinsics",
    "predict_image",
    "write_outputs",
    "run_infer",
    "main",
]

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")
# KITTI's rectified colour camera (1242 x 375, fx = fy = 721.5377 px): fx/W = 0.581, fy/H = 1.924, principal point
# near the centre. Stored normalised as (fx/W, fy/H, (cx + 0.5)/W, (cy + 0.5)/H).
KITTI_NORMALIZED_INTRINSICS = (721.5377 / 1242, 721.5377 / 375, (609.5593 + 0.5) / 1242, (172.854 + 0.5) / 375)


class ImageReadError(ValueError):
    """An input that is not an image file or cannot be decoded."""


def list_inputs(path: str | Path, recursive: bool = False) -> list[Path]:
    """The files to process: ``path`` itself, or the (non-hidden) files of the folder ``path``, sorted.

    Raises:
        FileNotFoundError: ``path`` does not exist.
    """
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise FileNotFoundError(f"input not found: {path}")
    pattern = "**/*" if recursive else "*"
    return sorted(p for p in path.glob(pattern) if p.is_file() and not p.name.startswith("."))


def load_image(path: str | Path) -> np.ndarray:
    """Read an image file as ``(H, W, 3)`` uint8 RGB (grey images are repeated, alpha dropped, 16 bit reduced).

    Raises:
        ImageReadError: not an image extension, or the file cannot be decoded; the message names the file.
    """
    path = Path(path)
    if path.suffix.lower() not in IMAGE_EXTENSIONS:
        raise ImageReadError(f"{path}: not an image file (extension {path.suffix or 'none'!r}; {IMAGE_EXTENSIONS})")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None or bgr.size == 0:
        raise ImageReadError(f"{path}: cannot read image (corrupt or unsupported file)")
    return bgr[..., ::-1].copy()


def default_intrinsics(height: int, width: int, train_config: dict[str, Any] | None = None) -> np.ndarray:
    """``(3, 3)`` intrinsics for an image of ``height x width`` when none are given.

    The checkpoint's training intrinsics normalised by the training size (``data.normalized_intrinsics`` =
    ``[fx/W, fy/H, (cx+0.5)/W, (cy+0.5)/H]``) when its config has them; otherwise KITTI's camera, which is also the
    built-in synthetic data's: ``fx = 0.581 W``, ``fy = 1.924 H``, principal point near the centre.
    """
    if height <= 0 or width <= 0:
        raise ValueError(f"height and width must be positive, got {height} x {width}")
    normalized = ((train_config or {}).get("data") or {}).get("normalized_intrinsics") or KITTI_NORMALIZED_INTRINSICS
    if len(normalized) != 4:
        raise ValueError(f"data.normalized_intrinsics must hold 4 values, got {normalized}")
    fx, fy, cx, cy = (float(v) for v in normalized)
    return np.array([[fx * width, 0, cx * width - 0.5], [0, fy * height, cy * height - 0.5], [0, 0, 1]])


def image_intrinsics(
    height: int,
    width: int,
    fx: float | None = None,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
    train_config: dict[str, Any] | None = None,
) -> np.ndarray:
    """``(3, 3)`` intrinsics in pixels of the input image: the given values, completed as follows.

    None given: :func:`default_intrinsics`. Otherwise a missing focal length copies the other (square pixels) and
    a missing principal point coordinate is the image centre (``(W - 1) / 2``, ``(H - 1) / 2``).
    """
    if fx is None and fy is None:
        if cx is not None or cy is not None:
            raise ValueError("give fx (and/or fy) together with cx/cy, or none of them for the default intrinsics")
        return default_intrinsics(height, width, train_config)
    fx = float(fx if fx is not None else fy)
    fy = float(fy if fy is not None else fx)
    if fx <= 0 or fy <= 0:
        raise ValueError(f"focal lengths must be positive, got fx={fx}, fy={fy}")
    cx = float(cx) if cx is not None else (width - 1) / 2
    cy = float(cy) if cy is not None else (height - 1) / 2
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)


@torch.no_grad()
def predict_image(
    system: Any, image: np.ndarray, input_size: tuple[int, int], device: torch.device | str = "cpu"
) -> dict[str, np.ndarray]:
    """Predict depth for one ``(H, W, 3)`` uint8 RGB image of any size.

    The image is resized to the network's ``input_size`` ``(h, w)``; mixture parameters are upsampled back to
    ``(H, W)`` before the component is selected (``system.predict_depth(..., size=(H, W))``).

    Returns:
        ``(H, W)`` float32 maps: ``depth`` (metres) and, for mixture models, ``alpha`` and ``uncertainty``
        (disparity std of the mixture); ``mu`` ``(2, H, W)`` for mixture models.
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    height, width = image.shape[:2]
    net_h, net_w = input_size
    shrink = net_h < height or net_w < width
    resized = cv2.resize(image, (net_w, net_h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    tensor = torch.from_numpy(resized).permute(2, 0, 1).float().div(255.0)[None].to(device)
    pred = system.predict_depth(tensor, size=(height, width))
    out = {"depth": pred["depth"][0, 0].float().cpu().numpy()}
    if "alpha" in pred:
        out["alpha"] = pred["alpha"][0, 0].float().cpu().numpy()
        out["uncertainty"] = pred["uncertainty"][0, 0].float().cpu().numpy()
        out["mu"] = pred["mu"][0].float().cpu().numpy()
    return out


def _write_png(path: Path, rgb_or_gray: np.ndarray) -> None:
    image = rgb_or_gray[..., ::-1] if rgb_or_gray.ndim == 3 else rgb_or_gray
    if not cv2.imwrite(str(path), np.ascontiguousarray(image)):
        raise OSError(f"cannot write {path}")


def write_outputs(
    prediction: dict[str, np.ndarray],
    image: np.ndarray,
    output_dir: str | Path,
    name: str,
    K: np.ndarray | None = None,
    ply_binary: bool = True,
    ply_max_depth: float | None = None,
) -> list[Path]:
    """Write the files of one image (see the module docstring); a PLY point cloud when ``K`` ``(3, 3)`` is given.

    Returns:
        the written paths.
    """
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    depth = prediction["depth"].astype(np.float32)
    paths = {
        "depth_png": output_dir / f"{name}_depth.png",
        "depth_npy": output_dir / f"{name}_depth.npy",
        "depth_color": output_dir / f"{name}_depth_color.png",
    }
    _write_png(paths["depth_png"], np.clip(np.round(depth * 256.0), 0, 65535).astype(np.uint16))
    np.save(paths["depth_npy"], depth)
    _write_png(paths["depth_color"], colorize_depth(depth))
    if "alpha" in prediction:
        paths["alpha"] = output_dir / f"{name}_alpha.png"
        _write_png(paths["alpha"], colorize_alpha(prediction["alpha"]))
        paths["uncertainty_png"] = output_dir / f"{name}_uncertainty.png"
        paths["uncertainty_npy"] = output_dir / f"{name}_uncertainty.npy"
        _write_png(paths["uncertainty_png"], colorize_map(prediction["uncertainty"]))
        np.save(paths["uncertainty_npy"], prediction["uncertainty"].astype(np.float32))
    if K is not None:
        points, colors = depth_to_pointcloud(depth, K, image, max_depth=ply_max_depth)
        paths["ply"] = write_ply(output_dir / f"{name}.ply", points, colors, binary=ply_binary)
    return list(paths.values())


def _output_names(files: list[Path], root: Path) -> dict[Path, str]:
    """Output prefix per input: the stem (with sub-folders joined by '_'), plus the extension where stems clash."""
    base = root if root.is_dir() else root.parent
    stems = {f: "_".join(f.relative_to(base).with_suffix("").parts) for f in files}
    counts: dict[str, int] = {}
    for stem in stems.values():
        counts[stem] = counts.get(stem, 0) + 1
    return {f: s if counts[s] == 1 else f"{s}_{f.suffix.lstrip('.').lower()}" for f, s in stems.items()}


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _progress(items: list[Path], enabled: bool):
    if not enabled or len(items) < 2:
        return items
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm comes with lightning; print plain progress otherwise
        return items
    return tqdm(items, desc="mixdepth-infer", unit="image")


def run_infer(cfg: DictConfig | dict[str, Any]) -> dict[str, Any]:
    """Process ``cfg.input`` (file or folder) with the model of ``cfg.ckpt_path`` into ``cfg.output``.

    Returns:
        ``{"outputs": {input: [written paths]}, "failures": {input: message}, "output_dir": str}``.

    Raises:
        mixdepth.checkpoint.CheckpointError: the checkpoint is missing or unusable.
        FileNotFoundError: the input does not exist.
        InferPathError: no input, an output inside the input folder, nothing to process, or outputs that exist
            already (without ``overwrite=true``).
    """
    get = cfg.get
    if get("ckpt_path") is None or not Path(str(get("ckpt_path"))).is_file():
        raise CheckpointError(f"checkpoint not found: {get('ckpt_path')}")
    source, output_dir = check_input_output(get("input"), get("output"))
    files = list_inputs(source, bool(get("recursive", False)))
    if get("skip_non_images", False):
        files = [f for f in files if f.suffix.lower() in IMAGE_EXTENSIONS]
    if not files:
        raise InferPathError(f"input={source} holds no file to process (extensions {', '.join(IMAGE_EXTENSIONS)})")
    names = _output_names(files, source)
    suffixes = output_suffixes(mixture=True, ply=bool(get("ply", False)))
    existing = existing_outputs(output_dir, names.values(), suffixes)
    if existing and not get("overwrite", False):
        shown = ", ".join(str(p) for p in existing[:3])
        shown += f" and {len(existing) - 3} more" if len(existing) > 3 else ""
        raise InferPathError(
            f"output={output_dir} already holds outputs ({shown}): set overwrite=true or choose another output"
        )
    system, train_config = load_system(get("ckpt_path"), inference=inference_options(get("inference")))
    device = _device(get("device", "auto"))
    system.to(device)
    trained = train_config.get("data") or {}
    input_size = (int(get("input_height") or trained["height"]), int(get("input_width") or trained["width"]))
    outputs, failures = {}, {}
    for path in _progress(files, bool(get("progress", True))):
        before = set(existing_outputs(output_dir, [names[path]], suffixes))
        try:
            image = load_image(path)
            if min(image.shape[:2]) < MIN_IMAGE_SIDE:
                raise ImageReadError(
                    f"{path}: image of {image.shape[1]} x {image.shape[0]} px is too small "
                    f"(each side needs at least {MIN_IMAGE_SIDE} px)"
                )
            prediction = predict_image(system, image, input_size, device)
            K = None
            if get("ply", False):
                height, width = image.shape[:2]
                K = image_intrinsics(
                    height, width, get("fx"), get("fy"), get("cx"), get("cy"), train_config=train_config
                )
            outputs[str(path)] = write_outputs(
                prediction, image, output_dir, names[path], K, bool(get("ply_binary", True)), get("ply_max_depth")
            )
        except (ImageReadError, OSError, ValueError) as error:
            # No partial outputs: remove what this image wrote before it failed.
            for partial in set(existing_outputs(output_dir, [names[path]], suffixes)) - before:
                partial.unlink()
            message = str(error)
            failures[str(path)] = message if str(path) in message else f"{path}: {message}"
    return {"outputs": outputs, "failures": failures, "output_dir": str(output_dir)}


def _report(result: dict[str, Any]) -> int:
    print(f"\n{len(result['outputs'])} image(s) written to {result['output_dir']}")
    if result["failures"]:
        print(f"{len(result['failures'])} input(s) failed:", file=sys.stderr)
        for message in result["failures"].values():
            print(f"  {message}", file=sys.stderr)
        return 1
    return 0


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="infer")
def _hydra_main(cfg: DictConfig) -> None:
    try:
        refuse_unused_groups("mixdepth-infer", ())
        result = run_infer(cfg)
    except (CheckpointError, FileNotFoundError, InferPathError) as error:
        print(f"mixdepth-infer: error: {error}", file=sys.stderr)
        sys.exit(2)
    status = _report(result)
    if status:
        sys.exit(status)


def main() -> None:
    """Console entry point (exit status 1 when some inputs failed, 2 for a bad checkpoint or input path)."""
    _hydra_main()


if __name__ == "__main__":
    main()
