"""Procedural street-like scenes for the synthetic dataset: geometry, materials and camera poses.

A scene is a pure function of a numpy ``Generator``; the dataset seeds that generator from
``(seed, split offset + sample index)`` so every sample is reproducible bit for bit and nothing is downloaded.

World frame = the target camera frame ("0"): x right, y down, z forward (OpenCV), metres. The scene holds

- a ground plane ``y = ground_y`` (the camera is ``CAMERA_HEIGHT`` above it),
- two facade planes ``x = -facade_x[0]`` and ``x = +facade_x[1]``, cut along z into buildings of random height,
- a far background plane ``z = background_z`` that closes the scene, so every ray hits something,
- axis-aligned boxes (cars with a cabin, poles, signs on poles, pedestrian-like blocks) whose near face lies at
  3-40 m in front of the target camera; one occluder is always placed on the line of sight to a car.

Every surface has a material: a base colour and a sum of 3-D sinusoids evaluated at the world surface point, so
all views see the same texture at the same 3-D point (brightness constancy holds exactly up to anti-aliasing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mixdepth.data.synthetic_layout import FARTHEST_OBJECT_Z, NEAREST_OBJECT_Z, STREET, SceneLayout

SPLIT_OFFSETS: dict[str, int] = {"train": 0, "val": 1_000_000, "test": 2_000_000}
MAX_SAMPLES_PER_SPLIT = 1_000_000

# KITTI P_rect_02 at 1242x375 (pixel centres at integer coordinates).
KITTI_SIZE = (375, 1242)
KITTI_FOCAL = (721.5377, 721.5377)
KITTI_PRINCIPAL = (609.5593, 172.854)

CAMERA_HEIGHT = 1.65
STEREO_BASELINE = 0.54
# Heading change per frame (degrees): a car on a curve, 5-20 degrees per second at 10 Hz. Gentler curves (0.1-0.5)
# were tried for mode M and did not help a from-scratch pose network (docs/results/synthetic.md), so the sequences
# stay as they were; SyntheticDataset(yaw_rate_deg=...) chooses another range.
YAW_RATE_DEG = (0.5, 2.0)
TEXTURE_TERMS = 6

FRAME_OFFSETS = {"-1": -1, "1": 1}


@dataclass(frozen=True)
class Materials:
    """Procedural materials, one row per material id.

    Attributes:
        base: (M, 3) base RGB colour in [0, 1].
        freq: (M, T, 3) spatial frequency vectors of the texture terms, cycles per metre.
        phase: (M, T) phases in radians.
        amp: (M, T, 3) per-channel amplitudes (relative modulation of the base colour).
    """

    base: np.ndarray
    freq: np.ndarray
    phase: np.ndarray
    amp: np.ndarray


@dataclass(frozen=True)
class SyntheticScene:
    """Geometry, materials and camera poses of one synthetic sample (see the module docstring).

    Attributes:
        ground_y: y of the ground plane.
        facade_x: (left, right) distances of the facade planes from the target camera, both positive.
        facade_edges: per side (left, right) an (S+1,) increasing array of z boundaries of the buildings.
        facade_top: per side an (S,) array: y of each building's roof (negative: above the camera).
        facade_material: per side an (S,) int array of material ids.
        background_z: z of the far background plane.
        background_material: material id of the background plane.
        ground_material: material id of the ground plane.
        box_min, box_max: (N, 3) corners of the axis-aligned boxes.
        box_material: (N,) material ids of the boxes.
        box_kind: N labels among "car", "cabin", "pole", "sign", "pedestrian".
        materials: the material table.
        cam_to_world: "0", "-1", "1", "s" -> (4, 4) float64 camera-to-world transforms.
    """

    ground_y: float
    facade_x: tuple[float, float]
    facade_edges: tuple[np.ndarray, np.ndarray]
    facade_top: tuple[np.ndarray, np.ndarray]
    facade_material: tuple[np.ndarray, np.ndarray]
    background_z: float
    background_material: int
    ground_material: int
    box_min: np.ndarray
    box_max: np.ndarray
    box_material: np.ndarray
    box_kind: tuple[str, ...]
    materials: Materials
    cam_to_world: dict[str, np.ndarray]

    def T_src_from_tgt(self, frame_id: str) -> np.ndarray:
        """(4, 4) float64 transform mapping target-camera points into camera ``frame_id``: X_src = T @ X_tgt."""
        if frame_id not in self.cam_to_world:
            raise ValueError(f"frame_id must be one of {sorted(self.cam_to_world)}, got {frame_id!r}")
        return np.linalg.inv(self.cam_to_world[frame_id]) @ self.cam_to_world["0"]


def kitti_intrinsics(height: int, width: int) -> np.ndarray:
    """KITTI-like (3, 3) float64 intrinsics scaled to (height, width) with fx' = fx W/W0, cx' = (cx+0.5) W/W0 - 0.5."""
    if height <= 0 or width <= 0:
        raise ValueError(f"height and width must be positive, got {height}x{width}")
    sy, sx = height / KITTI_SIZE[0], width / KITTI_SIZE[1]
    return np.array(
        [
            [KITTI_FOCAL[0] * sx, 0.0, (KITTI_PRINCIPAL[0] + 0.5) * sx - 0.5],
            [0.0, KITTI_FOCAL[1] * sy, (KITTI_PRINCIPAL[1] + 0.5) * sy - 0.5],
            [0.0, 0.0, 1.0],
        ]
    )


def scene_rng(seed: int, split: str, index: int) -> np.random.Generator:
    """The generator that defines sample ``index`` of ``split``; splits use disjoint seed ranges."""
    if split not in SPLIT_OFFSETS:
        raise ValueError(f"split must be one of {sorted(SPLIT_OFFSETS)}, got {split!r}")
    if not 0 <= index < MAX_SAMPLES_PER_SPLIT:
        raise ValueError(f"index must be in [0, {MAX_SAMPLES_PER_SPLIT}), got {index}")
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    return np.random.default_rng([seed, SPLIT_OFFSETS[split] + index])


def _rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_x = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    rot_z = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return rot_y @ rot_x @ rot_z


def _camera_poses(rng: np.random.Generator, yaw_rate_deg: tuple[float, float]) -> dict[str, np.ndarray]:
    # A car driving on a gentle arc: frame k has heading k*yaw and sits along the chord of the arc. The yaw is
    # kept away from zero so that a wrongly mirrored pose (flip augmentation) cannot go unnoticed.
    yaw_rate = rng.choice([-1.0, 1.0]) * np.deg2rad(rng.uniform(*yaw_rate_deg))
    poses = {"0": np.eye(4)}
    for frame_id, k in FRAME_OFFSETS.items():
        yaw = k * yaw_rate * rng.uniform(0.8, 1.2)
        step = rng.uniform(0.5, 1.0)
        pose = np.eye(4)
        pose[:3, :3] = _rotation(yaw, np.deg2rad(rng.uniform(-0.3, 0.3)), np.deg2rad(rng.uniform(-0.3, 0.3)))
        pose[:3, 3] = k * step * np.array([np.sin(yaw / 2), 0.0, np.cos(yaw / 2)])
        pose[1, 3] += rng.uniform(-0.02, 0.02)
        poses[frame_id] = pose
    stereo = np.eye(4)
    stereo[0, 3] = STEREO_BASELINE
    poses["s"] = stereo
    return poses


def _hsv_to_rgb(h: float, s: float, v: float) -> np.ndarray:
    k = (np.array([5.0, 3.0, 1.0]) + 6.0 * h) % 6.0
    return v - v * s * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)


class _MaterialTable:
    """Collects materials while the scene is built; texture bands depend on the kind of surface."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def add(
        self, base: np.ndarray, freq_range: tuple[float, float], strength: float = 0.45, falloff: float = 0.0
    ) -> int:
        rng = self.rng
        direction = rng.normal(size=(TEXTURE_TERMS, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        magnitude = np.exp(rng.uniform(np.log(freq_range[0]), np.log(freq_range[1]), size=TEXTURE_TERMS))
        freq = direction * magnitude[:, None]
        phase = rng.uniform(0.0, 2.0 * np.pi, size=TEXTURE_TERMS)
        weight = rng.uniform(0.5, 1.0, size=TEXTURE_TERMS)
        if falloff:
            weight *= (magnitude / magnitude.min()) ** -falloff
        weight *= strength / weight.sum()
        # Mostly luminance modulation with some per-term chroma, so texture gradients exist in every channel.
        tint = 1.0 + 0.5 * rng.uniform(-1.0, 1.0, size=(TEXTURE_TERMS, 3))
        self.rows.append((np.clip(base, 0.0, 1.0), freq, phase, weight[:, None] * tint))
        return len(self.rows) - 1

    def table(self) -> Materials:
        base, freq, phase, amp = (np.stack(column).astype(np.float32) for column in zip(*self.rows, strict=True))
        return Materials(base=base, freq=freq, phase=phase, amp=amp)


def _distinct_colour(rng: np.random.Generator, avoid: list[np.ndarray], saturation: tuple[float, float]) -> np.ndarray:
    # Object colours differ from the surroundings so that object boundaries are visible colour edges.
    colour = _hsv_to_rgb(rng.uniform(), rng.uniform(*saturation), rng.uniform(0.45, 0.95))
    for _ in range(20):
        if all(np.abs(colour - other).sum() > 0.35 for other in avoid):
            break
        colour = _hsv_to_rgb(rng.uniform(), rng.uniform(*saturation), rng.uniform(0.45, 0.95))
    return colour


def _facades(rng: np.random.Generator, materials: _MaterialTable, background_z: float):
    edges, tops, mats = [], [], []
    for _side in range(2):
        side_edges = [-30.0]
        while side_edges[-1] < background_z + 5.0:
            side_edges.append(side_edges[-1] + rng.uniform(6.0, 15.0))
        count = len(side_edges) - 1
        side_tops = CAMERA_HEIGHT - rng.uniform(5.0, 20.0, size=count)
        side_mats = [
            materials.add(_hsv_to_rgb(rng.uniform(), rng.uniform(0.1, 0.45), rng.uniform(0.35, 0.8)), (0.15, 3.0))
            for _ in range(count)
        ]
        edges.append(np.array(side_edges))
        tops.append(side_tops)
        mats.append(np.array(side_mats, dtype=np.int64))
    return tuple(edges), tuple(tops), tuple(mats)


class _BoxPlacer:
    """Places boxes on the ground without 3-D overlap and inside the street and the target field of view."""

    def __init__(
        self,
        rng: np.random.Generator,
        facade_x: tuple[float, float],
        half_fov_tan: float,
        object_z: tuple[float, float] = (NEAREST_OBJECT_Z, FARTHEST_OBJECT_Z),
    ):
        self.rng = rng
        self.object_z = object_z
        self.x_range = (-facade_x[0] + 0.3, facade_x[1] - 0.3)
        self.half_fov_tan = half_fov_tan
        self.footprints: list[tuple[float, float, float, float]] = []

    def _free(self, x0: float, x1: float, z0: float, z1: float) -> bool:
        margin = 0.3
        return all(
            x1 + margin <= a0 or b1 + margin <= x0 or z1 + margin <= c0 or d1 + margin <= z0
            for a0, b1, c0, d1 in self.footprints
        )

    def place(
        self, width: float, length: float, centre_x: float | None = None, near_z: float | None = None
    ) -> tuple[float, float] | None:
        """Returns (x_min, z_min) of a free footprint, or None; optional fixed centre x / near z are jittered."""
        rng = self.rng
        for _ in range(40):
            z0 = rng.uniform(*self.object_z) if near_z is None else near_z
            # Keep the object at least partly inside the target view: |x| < tan(half fov) * z.
            reach = self.half_fov_tan * z0
            lo, hi = max(self.x_range[0], -reach), min(self.x_range[1], reach)
            if centre_x is None:
                x0 = rng.uniform(lo - width / 2, hi - width / 2) if hi - lo > width else None
            else:
                x0 = centre_x - width / 2 + rng.uniform(-0.3, 0.3)
            if x0 is None or x0 < self.x_range[0] or x0 + width > self.x_range[1]:
                near_z = None if near_z is None else near_z + 0.5
                continue
            if self._free(x0, x0 + width, z0, z0 + length):
                self.footprints.append((x0, x0 + width, z0, z0 + length))
                return x0, z0
            if near_z is not None:
                near_z += 0.5
        return None


def generate_scene(
    rng: np.random.Generator, yaw_rate_deg: tuple[float, float] = YAW_RATE_DEG, layout: SceneLayout = STREET
) -> SyntheticScene:
    """Draws one street-like scene (geometry, materials, camera poses) from ``rng``; see the module docstring.

    ``yaw_rate_deg``: range of the heading change per frame in degrees (its sign is random). The same ``rng`` gives
    the same scene whatever the range: only the temporal frames' poses change with it. ``layout``: the ranges the
    geometry is drawn from (the same draws in the same order, so :data:`STREET` gives the original scenes).
    """
    materials = _MaterialTable(rng)
    ground_y = CAMERA_HEIGHT
    facade_x = (float(rng.uniform(*layout.facade_x)), float(rng.uniform(*layout.facade_x)))
    background_z = float(rng.uniform(*layout.background_z))

    ground_colour = _hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 0.2), rng.uniform(0.3, 0.5))
    ground_material = materials.add(ground_colour, (0.3, 4.0))
    sky_colour = _hsv_to_rgb(rng.uniform(0.5, 0.7), rng.uniform(0.1, 0.5), rng.uniform(0.6, 0.95))
    background_material = materials.add(sky_colour, (0.03, 0.6))
    facade_edges, facade_top, facade_material = _facades(rng, materials, background_z)
    avoid = [ground_colour, sky_colour] + [materials.rows[m][0] for side in facade_material for m in side]

    half_fov_tan = KITTI_PRINCIPAL[0] / KITTI_FOCAL[0]
    placer = _BoxPlacer(rng, facade_x, half_fov_tan, layout.object_z)
    boxes: list[tuple[list[float], list[float], int, str]] = []

    def add_box(x0, y0, z0, x1, y1, z1, material, kind):
        boxes.append(([x0, y0, z0], [x1, y1, z1], material, kind))

    def object_material(saturation: tuple[float, float], finest: float) -> int:
        """A box material: a colour distinct from the surroundings, textured at 0.5-``finest`` cycles per metre
        under the layout's texture scale and falloff."""
        colour = _distinct_colour(rng, avoid, saturation)
        return materials.add(colour, layout.object_texture(0.5, finest), falloff=layout.object_texture_falloff)

    def add_car(x0: float, z0: float, width: float, length: float) -> None:
        material = object_material((0.4, 0.9), 5.0)
        body_top = ground_y - rng.uniform(0.9, 1.1)
        add_box(x0, body_top, z0, x0 + width, ground_y, z0 + length, material, "car")
        cabin_len = length * rng.uniform(0.45, 0.6)
        cabin_z = z0 + rng.uniform(0.15, 0.35) * length
        cabin_material = object_material((0.0, 0.4), 5.0)
        inset = 0.08
        add_box(x0 + inset, body_top - rng.uniform(0.4, 0.6), cabin_z, x0 + width - inset, body_top,
                min(cabin_z + cabin_len, z0 + length), cabin_material, "cabin")  # fmt: skip

    def add_pole(x0: float, z0: float, thickness: float) -> None:
        material = object_material((0.0, 0.6), 6.0)
        top = ground_y - rng.uniform(3.0, 6.0)
        add_box(x0, top, z0, x0 + thickness, ground_y, z0 + thickness, material, "pole")
        if rng.uniform() < 0.6:
            sign_w, sign_h = rng.uniform(0.5, 1.0), rng.uniform(0.4, 0.8)
            side = rng.choice([-1.0, 1.0])
            sx0 = x0 + thickness / 2 + (0.0 if side > 0 else -sign_w)
            sign_material = object_material((0.5, 1.0), 6.0)
            # A thin plate through the pole's centre, sticking out to one side.
            zc = z0 + thickness / 2
            add_box(sx0, top, zc - 0.025, sx0 + sign_w, top + sign_h, zc + 0.025, sign_material, "sign")

    def add_pedestrian(x0: float, z0: float, width: float, depth: float) -> None:
        material = object_material((0.3, 0.9), 6.0)
        add_box(x0, ground_y - rng.uniform(1.5, 1.9), z0, x0 + width, ground_y, z0 + depth, material, "pedestrian")

    cars = []
    for _ in range(int(rng.integers(2, 5))):
        width, length = rng.uniform(1.6, 1.9), rng.uniform(3.6, 4.6)
        spot = placer.place(width, length)
        if spot is not None:
            add_car(spot[0], spot[1], width, length)
            cars.append((spot[0] + width / 2, spot[1]))
    # Guaranteed occlusion: a pole or pedestrian on the line of sight from the target camera to a car.
    if cars:
        car_x, car_z = cars[int(rng.integers(len(cars)))]
        near_z = max(layout.object_z[0], car_z * rng.uniform(0.35, 0.7))
        if rng.uniform() < 0.5:
            thickness = rng.uniform(0.12, 0.25)
            spot = placer.place(thickness, thickness, centre_x=car_x * near_z / car_z, near_z=near_z)
            if spot is not None:
                add_pole(spot[0], spot[1], thickness)
        else:
            width, depth = rng.uniform(0.45, 0.6), rng.uniform(0.3, 0.45)
            spot = placer.place(width, depth, centre_x=car_x * near_z / car_z, near_z=near_z)
            if spot is not None:
                add_pedestrian(spot[0], spot[1], width, depth)
    for _ in range(int(rng.integers(2, 5))):
        thickness = rng.uniform(0.12, 0.25)
        spot = placer.place(thickness, thickness)
        if spot is not None:
            add_pole(spot[0], spot[1], thickness)
    for _ in range(int(rng.integers(0, 3))):
        width, depth = rng.uniform(0.45, 0.6), rng.uniform(0.3, 0.45)
        spot = placer.place(width, depth)
        if spot is not None:
            add_pedestrian(spot[0], spot[1], width, depth)

    box_min = np.array([b[0] for b in boxes], dtype=np.float64).reshape(-1, 3)
    box_max = np.array([b[1] for b in boxes], dtype=np.float64).reshape(-1, 3)
    return SyntheticScene(
        ground_y=ground_y,
        facade_x=facade_x,
        facade_edges=facade_edges,
        facade_top=facade_top,
        facade_material=facade_material,
        background_z=background_z,
        background_material=background_material,
        ground_material=ground_material,
        box_min=box_min,
        box_max=box_max,
        box_material=np.array([b[2] for b in boxes], dtype=np.int64),
        box_kind=tuple(b[3] for b in boxes),
        materials=materials.table(),
        cam_to_world=_camera_poses(rng, yaw_rate_deg),
    )
