"""Vectorised CPU ray caster for :mod:`mixdepth.data.synthetic_scene` scenes.

Each pixel is covered by ``s x s`` sub-pixel rays at offsets ``(i + 0.5) / s - 0.5`` around the pixel centre; their
colours are box-filtered, so pixels on an object boundary mix foreground and background colours as a real sensor
does. Depth is cast separately through the pixel centre ``K^-1 [u, v, 1]``, so it is always a true surface depth.
Rays are cast against the analytic planes on the whole grid and against each box only inside the screen-space
bounding rectangle of its corners, which keeps the cost close to one plane pass per view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mixdepth.data.synthetic_scene import Materials, SyntheticScene

# View-independent Lambertian shading: a fixed factor per face orientation (normal along x, y, z).
SHADE_BY_AXIS = np.array([0.78, 1.0, 0.9], dtype=np.float32)
# Texture level of detail: frequencies are faded where one pixel of a 640-pixel-wide KITTI-like camera at the
# world origin covers more than a fraction of their period. The fade depends on the 3-D point only, so every view
# still sees the same colour at the same point.
REFERENCE_FOCAL = 372.0
MIN_GRAZING_COS = 0.1


@dataclass(frozen=True)
class RenderedView:
    """Output of :func:`render_view`.

    Attributes:
        image: (H, W, 3) float32 colours in [0, 1], box-filtered over the sub-pixel rays.
        depth: (H, W) float32 z-depth in metres of the pixel-centre rays, or None.
        material: (H, W) int64 material ids hit by the pixel-centre rays, or None.
    """

    image: np.ndarray | None
    depth: np.ndarray | None
    material: np.ndarray | None


def _ray_directions(K: np.ndarray, rotation: np.ndarray, u_grid: np.ndarray, v_grid: np.ndarray):
    # Camera-frame direction K^-1 [u, v, 1] has z = 1, so the ray parameter t equals the camera z-depth.
    a = ((u_grid - K[0, 2]) / K[0, 0]).astype(np.float32)[None, :]
    b = ((v_grid - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None]
    rot = rotation.astype(np.float32)
    return [rot[i, 0] * a + rot[i, 1] * b + rot[i, 2] for i in range(3)]


def _cast(scene: SyntheticScene, K: np.ndarray, cam_to_world: np.ndarray, u_grid: np.ndarray, v_grid: np.ndarray):
    """Nearest hit of the rays through grid points (v, u): t, material id, face axis, each (len(v), len(u))."""
    rotation, origin = cam_to_world[:3, :3], cam_to_world[:3, 3]
    d = _ray_directions(K, rotation, u_grid, v_grid)
    if not (d[2] > 0).all():
        raise ValueError("camera looks too far sideways: some rays never reach the background plane")
    o = origin.astype(np.float32)
    shape = d[0].shape

    # Far background plane: every forward ray hits it, so it initialises the nearest hit.
    t = (np.float32(scene.background_z) - o[2]) / d[2]
    material = np.full(shape, scene.background_material, dtype=np.int64)
    axis = np.full(shape, 2, dtype=np.int64)

    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[1] > 1e-9, (np.float32(scene.ground_y) - o[1]) / d[1], np.inf).astype(np.float32)
    closer = t_ground < t
    t = np.where(closer, t_ground, t)
    material[closer] = scene.ground_material
    axis[closer] = 1

    for side, sign in ((0, -1.0), (1, 1.0)):
        plane_x = np.float32(sign * scene.facade_x[side])
        facing = d[0] * sign > 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            t_side = np.where(facing, (plane_x - o[0]) / d[0], np.inf).astype(np.float32)
        with np.errstate(invalid="ignore"):
            y_hit = o[1] + t_side * d[1]
            z_hit = o[2] + t_side * d[2]
        edges = scene.facade_edges[side]
        building = np.clip(np.searchsorted(edges, z_hit) - 1, 0, len(edges) - 2)
        below_roof = y_hit >= scene.facade_top[side][building]
        closer = facing & below_roof & (t_side > 0) & (t_side < t)
        t = np.where(closer, t_side, t)
        material = np.where(closer, scene.facade_material[side][building], material)
        axis[closer] = 0

    inv_d = [1.0 / np.where(np.abs(di) < 1e-12, np.float32(1e-12), di) for di in d]
    world_to_cam_rot = rotation.T
    for lo, hi, box_material in zip(scene.box_min, scene.box_max, scene.box_material, strict=True):
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        cam = (corners - origin) @ world_to_cam_rot.T
        rows, cols = slice(0, shape[0]), slice(0, shape[1])
        if (cam[:, 2] > 1e-3).all():
            # A convex box projects inside the bounding rectangle of its corners' projections.
            u = K[0, 0] * cam[:, 0] / cam[:, 2] + K[0, 2]
            v = K[1, 1] * cam[:, 1] / cam[:, 2] + K[1, 2]
            c0, c1 = np.searchsorted(u_grid, [u.min(), u.max()])
            r0, r1 = np.searchsorted(v_grid, [v.min(), v.max()])
            cols, rows = slice(max(c0 - 1, 0), min(c1 + 1, shape[1])), slice(max(r0 - 1, 0), min(r1 + 1, shape[0]))
            if cols.start >= cols.stop or rows.start >= rows.stop:
                continue
        near_by_axis = []
        far = None
        for i in range(3):
            t1 = (np.float32(lo[i]) - o[i]) * inv_d[i][rows, cols]
            t2 = (np.float32(hi[i]) - o[i]) * inv_d[i][rows, cols]
            near_by_axis.append(np.minimum(t1, t2))
            far = np.maximum(t1, t2) if far is None else np.minimum(far, np.maximum(t1, t2))
        near = np.maximum(np.maximum(near_by_axis[0], near_by_axis[1]), near_by_axis[2])
        t_box = t[rows, cols]
        hit = (near <= far) & (near > 0) & (near < t_box)
        if not hit.any():
            continue
        face_axis = np.where(
            near_by_axis[0] >= np.maximum(near_by_axis[1], near_by_axis[2]),
            0,
            np.where(near_by_axis[1] >= near_by_axis[2], 1, 2),
        )
        t[rows, cols] = np.where(hit, near, t_box)
        material[rows, cols][hit] = box_material
        axis[rows, cols][hit] = face_axis[hit]
    points = [o[i] + t * d[i] for i in range(3)]
    return t, material, axis, points


def shade(materials: Materials, points: np.ndarray, material: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Colours of surface points: base colour x face shading x (1 + sum of faded 3-D sinusoids).

    Args:
        materials: the scene's material table.
        points: (N, 3) world surface points.
        material: (N,) material ids.
        axis: (N,) face normal axis (0, 1, 2) of each point.

    Returns:
        (N, 3) float32 colours clipped to [0, 1].
    """
    points = points.astype(np.float32)
    # Sorting by material turns the per-material parameter lookup into a few contiguous slices.
    order = np.argsort(material, kind="stable")
    sorted_material = material[order]
    bounds = np.flatnonzero(np.diff(sorted_material)) + 1
    starts = np.concatenate([[0], bounds])
    stops = np.concatenate([bounds, [len(order)]])
    colour = np.empty((len(order), 3), dtype=np.float32)
    radius = np.sqrt((points**2).sum(axis=1))
    normal_coord = np.abs(np.take_along_axis(points, axis[:, None], axis=1)[:, 0])
    cos_incidence = np.maximum(normal_coord / np.maximum(radius, 1e-6), MIN_GRAZING_COS)
    footprint = radius / (REFERENCE_FOCAL * cos_incidence)
    for start, stop in zip(starts, stops, strict=True):
        idx = order[start:stop]
        m = sorted_material[start]
        freq = materials.freq[m]  # (T, 3)
        phase = 2.0 * np.pi * (points[idx] @ freq.T) + materials.phase[m]
        fade = np.exp(-np.square(2.0 * np.linalg.norm(freq, axis=1)[None, :] * footprint[idx, None]))
        modulation = (np.sin(phase) * fade) @ materials.amp[m]
        colour[idx] = materials.base[m] * (1.0 + modulation)
    colour *= SHADE_BY_AXIS[axis][:, None]
    return np.clip(colour, 0.0, 1.0)


def render_view(
    scene: SyntheticScene,
    K: np.ndarray,
    cam_to_world: np.ndarray,
    height: int,
    width: int,
    supersample: int = 2,
    with_image: bool = True,
    with_depth: bool = False,
) -> RenderedView:
    """Renders one view of ``scene``.

    Args:
        scene: the scene.
        K: (3, 3) intrinsics at (height, width), pixel centres at integer coordinates.
        cam_to_world: (4, 4) camera-to-world transform of the view.
        height, width: image size in pixels.
        supersample: s, the number of sub-pixel rays per pixel along each axis.
        with_image: render the (H, W, 3) anti-aliased image.
        with_depth: also cast the pixel-centre rays for the (H, W) depth and material maps.

    Returns:
        RenderedView with the requested fields set.
    """
    if supersample < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    if height <= 0 or width <= 0:
        raise ValueError(f"height and width must be positive, got {height}x{width}")
    image = depth = material = None
    if with_image:
        s = supersample
        u_grid = (np.arange(width * s) + 0.5) / s - 0.5
        v_grid = (np.arange(height * s) + 0.5) / s - 0.5
        _, hit_material, hit_axis, points = _cast(scene, K, cam_to_world, u_grid, v_grid)
        flat_points = np.stack([p.reshape(-1) for p in points], axis=1)
        colour = shade(scene.materials, flat_points, hit_material.reshape(-1), hit_axis.reshape(-1))
        image = colour.reshape(height, s, width, s, 3).mean(axis=(1, 3), dtype=np.float32)
    if with_depth:
        t, material, _, _ = _cast(scene, K, cam_to_world, np.arange(width, dtype=np.float64),
                                  np.arange(height, dtype=np.float64))  # fmt: skip
        depth = t.astype(np.float32)
    return RenderedView(image=image, depth=depth, material=material)
