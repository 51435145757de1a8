"""Coloured point clouds from depth maps, and PLY files (ASCII or binary little endian): writer and reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mixdepth.evaluation.metrics import backproject_to_points

__all__ = ["depth_to_pointcloud", "write_ply", "read_ply"]

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def _as_numpy(x: torch.Tensor | np.ndarray, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    if isinstance(x, np.ndarray):
        return x
    raise TypeError(f"{name} must be a torch.Tensor or numpy array, got {type(x).__name__}")


def depth_to_pointcloud(
    depth: torch.Tensor | np.ndarray,
    K: torch.Tensor | np.ndarray,
    image: torch.Tensor | np.ndarray | None = None,
    mask: torch.Tensor | np.ndarray | None = None,
    max_depth: float | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Back-project a depth map into camera-frame points (x right, y down, z forward), coloured by ``image``.

    Args:
        depth: ``(H, W)`` (singleton dims allowed) depth in metres.
        K: ``(3, 3)`` intrinsics at ``(H, W)``, pixel centres at integers.
        image: ``(3, H, W)`` float in ``[0, 1]`` or ``(H, W, 3)`` uint8 RGB; ``None`` for no colours.
        mask: ``(H, W)`` bool; pixels to keep (default: finite positive depth).
        max_depth: also drop points farther than this.

    Returns:
        ``points`` ``(N, 3)`` float32 and ``colors`` ``(N, 3)`` uint8 (or ``None``), in row-major pixel order.
    """
    depth_np = np.squeeze(_as_numpy(depth, "depth")).astype(np.float64)
    if depth_np.ndim != 2:
        raise ValueError(f"depth must be an (H, W) map, got shape {depth_np.shape}")
    keep = np.isfinite(depth_np) & (depth_np > 0)
    if mask is not None:
        mask_np = np.squeeze(_as_numpy(mask, "mask")).astype(bool)
        if mask_np.shape != depth_np.shape:
            raise ValueError(f"mask shape {mask_np.shape} does not match depth shape {depth_np.shape}")
        keep &= mask_np
    if max_depth is not None:
        keep &= depth_np <= max_depth
    points = backproject_to_points(depth_np, _as_numpy(K, "K"), keep).astype(np.float32)
    if image is None:
        return points, None
    rgb = _as_numpy(image, "image")
    if rgb.ndim == 4 and rgb.shape[0] == 1:
        rgb = rgb[0]
    chw, hwc = (3, *depth_np.shape), (*depth_np.shape, 3)
    # A 3 x 3 image fits both layouts: float is taken as (3, H, W) (tensor style), uint8 as (H, W, 3).
    if rgb.shape == chw and (rgb.shape != hwc or rgb.dtype != np.uint8):
        rgb = np.transpose(rgb, (1, 2, 0))
    elif rgb.shape != hwc:
        raise ValueError(f"image must be (3, H, W) or (H, W, 3) matching depth {depth_np.shape}, got {rgb.shape}")
    if rgb.dtype != np.uint8:
        rgb = np.clip(np.round(rgb.astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
    return points, rgb[keep]


def write_ply(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None, binary: bool = True) -> Path:
    """Write ``points`` ``(N, 3)`` (stored as float32) and optional ``colors`` ``(N, 3)`` uint8 RGB as a PLY file.

    Args:
        binary: ``binary_little_endian`` (compact, default) or ``ascii`` (readable).
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got shape {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("points must be finite")
    if colors is not None:
        colors = np.asarray(colors)
        if colors.shape != points.shape:
            raise ValueError(f"colors must be (N, 3) like points {points.shape}, got {colors.shape}")
        if colors.dtype != np.uint8:
            raise TypeError(f"colors must be uint8, got {colors.dtype}")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertices = np.empty(len(points), dtype=fields)
    for axis, name in enumerate("xyz"):
        vertices[name] = points[:, axis]
    if colors is not None:
        for channel, name in enumerate(("red", "green", "blue")):
            vertices[name] = colors[:, channel]
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", "comment written by mixdepth"]
    header.append(f"element vertex {len(points)}")
    header += [f"property float {name}" for name in "xyz"]
    if colors is not None:
        header += [f"property uchar {name}" for name in ("red", "green", "blue")]
    header.append("end_header")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as handle:
        handle.write(("\n".join(header) + "\n").encode("ascii"))
        if binary:
            handle.write(vertices.tobytes())
        else:
            # repr-exact float32 text, so an ASCII round trip loses nothing
            for row in vertices:
                values = [repr(float(np.float32(row[n]))) for n in "xyz"]
                if colors is not None:
                    values += [str(int(row[n])) for n in ("red", "green", "blue")]
                handle.write((" ".join(values) + "\n").encode("ascii"))
    return path


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read the vertices of a PLY file (ASCII or binary little endian).

    Returns:
        ``points`` ``(N, 3)`` float64 and ``colors`` ``(N, 3)`` uint8 (``None`` without red/green/blue).
    """
    path = Path(path)
    data = path.read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError(f"{path} is not a PLY file (no 'ply' magic or no 'end_header')")
    body_start = data.index(b"\n", end) + 1
    header = data[:end].decode("ascii").splitlines()
    fmt, count, fields, in_vertex = None, 0, [], False
    for line in header:
        words = line.split()
        if not words:
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            in_vertex = words[1] == "vertex"
            if in_vertex:
                count = int(words[2])
            elif fields:
                break  # vertices come first in our files; later elements are not read
        elif words[0] == "property" and in_vertex:
            if words[1] == "list":
                raise ValueError(f"{path}: list properties in the vertex element are not supported")
            if words[1] not in _PLY_TYPES:
                raise ValueError(f"{path}: unknown PLY property type {words[1]!r}")
            fields.append((words[2], _PLY_TYPES[words[1]]))
    names = [name for name, _ in fields]
    if not all(axis in names for axis in "xyz"):
        raise ValueError(f"{path}: vertex element lacks x, y, z properties (has {names})")
    if fmt == "binary_little_endian":
        dtype = np.dtype([(name, "<" + code) for name, code in fields])
        if len(data) - body_start < count * dtype.itemsize:
            raise ValueError(f"{path}: truncated, expected {count} vertices of {dtype.itemsize} bytes")
        vertices = np.frombuffer(data, dtype=dtype, count=count, offset=body_start)
        columns = {name: vertices[name] for name in names}
    elif fmt == "ascii":
        lines = data[body_start:].decode("ascii").split("\n")[:count]
        table = np.array([line.split() for line in lines], dtype=np.float64).reshape(count, len(fields))
        columns = {name: table[:, index] for index, name in enumerate(names)}
    else:
        raise ValueError(f"{path}: unsupported PLY format {fmt!r} (ascii or binary_little_endian)")
    points = np.stack([columns[a].astype(np.float64) for a in "xyz"], axis=1)
    if all(c in names for c in ("red", "green", "blue")):
        colors = np.stack([columns[c] for c in ("red", "green", "blue")], axis=1).astype(np.uint8)
        return points, colors
    return points, None
