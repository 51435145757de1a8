"""Tests of the synthetic dataset: determinism, exact ground truth, anti-aliasing, augmentation."""

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from mixdepth.data.augment import (
    ColorJitterParams,
    color_jitter,
    hflip_intrinsics,
    hsv_to_rgb,
    mirror_transform,
    rgb_to_hsv,
    sample_color_jitter_params,
)
from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.data.synthetic_layout import STREET, SceneLayout, scene_layout
from mixdepth.data.synthetic_render import render_view
from mixdepth.data.synthetic_scene import YAW_RATE_DEG, generate_scene, kitti_intrinsics, scene_rng

H, W = 96, 320
ALL_SOURCES = ["-1", "1", "s"]
# The sharp turns of the first releases: a wrongly mirrored yaw is large enough to see in the photometric error.
SHARP_TURN = (0.5, 2.0)


@pytest.fixture(scope="module")
def dataset():
    return SyntheticDataset("train", 8, H, W, ALL_SOURCES, seed=0)


def warp_to_target(source, depth, K, T):
    """Independent inverse warp: back-project target pixels with depth, move by T, project, sample bilinearly.

    source (3, H, W), depth (1, H, W), K (3, 3), T (4, 4) -> warped (3, H, W), inside (H, W) bool.
    """
    height, width = depth.shape[-2:]
    v, u = torch.meshgrid(torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64),
                          indexing="ij")  # fmt: skip
    pixels = torch.stack([u, v, torch.ones_like(u)]).reshape(3, -1)
    K64, T64 = K.double(), T.double()
    points = torch.linalg.inv(K64) @ pixels * depth.double().reshape(1, -1)
    moved = T64[:3, :3] @ points + T64[:3, 3:]
    projected = K64 @ moved
    z = projected[2]
    u_src, v_src = projected[0] / z, projected[1] / z
    inside = (z > 0) & (u_src >= 0) & (u_src <= width - 1) & (v_src >= 0) & (v_src <= height - 1)
    grid = torch.stack([2 * u_src / (width - 1) - 1, 2 * v_src / (height - 1) - 1], -1).reshape(1, height, width, 2)
    warped = F.grid_sample(source[None].double(), grid, mode="bilinear", align_corners=True)[0]
    return warped.float(), inside.reshape(height, width)


def photometric_median(sample, source_id, depth_scale=1.0, T=None):
    if T is None:
        T = sample["T_stereo"] if source_id == "s" else sample["poses_gt"][source_id]
    warped, inside = warp_to_target(sample["frames"][source_id], sample["depth_gt"] * depth_scale, sample["K"], T)
    error = (warped - sample["frames"]["0"]).abs().mean(0)
    assert inside.float().mean() > 0.5
    return error[inside].median().item()


# ---------------------------------------------------------------- determinism and splits


def test_same_arguments_give_identical_samples():
    a = SyntheticDataset("val", 5, 64, 192, ALL_SOURCES, seed=3, cache=False)[4]
    b = SyntheticDataset("val", 5, 64, 192, ALL_SOURCES, seed=3, cache=False)[4]
    for fid in ["0", *ALL_SOURCES]:
        assert torch.equal(a["frames"][fid], b["frames"][fid])
    assert torch.equal(a["depth_gt"], b["depth_gt"])
    assert torch.equal(a["poses_gt"]["1"], b["poses_gt"]["1"])
    assert a["index"] == b["index"] == 4


def test_cached_sample_equals_fresh_render(dataset):
    fresh = SyntheticDataset("train", 8, H, W, ALL_SOURCES, seed=0, cache=False)[2]
    first, second = dataset[2], dataset[2]
    for fid in ["0", *ALL_SOURCES]:
        assert torch.equal(first["frames"][fid], fresh["frames"][fid])
        assert torch.equal(second["frames"][fid], fresh["frames"][fid])


def test_indices_splits_and_seeds_differ():
    def target(split, index, seed=0):
        return SyntheticDataset(split, 4, 64, 192, [], seed=seed, cache=False)[index]["frames"]["0"]

    reference = target("train", 1)
    for other in [target("train", 2), target("val", 1), target("test", 1), target("train", 1, seed=1)]:
        assert (other - reference).abs().mean() > 0.02


def test_only_requested_frames_are_provided():
    sample = SyntheticDataset("test", 2, 64, 192, ["s"], cache=False)[0]
    assert set(sample["frames"]) == set(sample["inputs"]) == {"0", "s"}
    assert "poses_gt" not in sample and "T_stereo" in sample
    sample = SyntheticDataset("test", 2, 64, 192, ["-1", "1"], cache=False)[0]
    assert set(sample["frames"]) == {"0", "-1", "1"}
    assert set(sample["poses_gt"]) == {"-1", "1"} and "T_stereo" not in sample


# ---------------------------------------------------------------- geometry and ground truth


def test_sample_format(dataset):
    sample = dataset[0]
    for fid in ["0", *ALL_SOURCES]:
        image = sample["frames"][fid]
        assert image.shape == (3, H, W) and image.dtype == torch.float32
        assert image.min() >= 0 and image.max() <= 1
        assert sample["inputs"][fid] is image  # no augmentation: inputs are the frames
    assert sample["K"].shape == (3, 3) and sample["K"].dtype == torch.float32
    assert sample["depth_gt"].shape == (1, H, W) and sample["depth_gt"].dtype == torch.float32
    for T in [sample["T_stereo"], *sample["poses_gt"].values()]:
        assert T.shape == (4, 4) and T.dtype == torch.float32
        rotation = T[:3, :3].double()
        assert torch.allclose(rotation @ rotation.T, torch.eye(3, dtype=torch.float64), atol=1e-6)
        assert torch.det(rotation) > 0


def test_kitti_like_intrinsics():
    K = kitti_intrinsics(375, 1242)
    assert K[0, 0] == pytest.approx(721.5377) and K[0, 2] == pytest.approx(609.5593)
    K = SyntheticDataset("train", 1, 192, 640, []).K
    # fx' = fx W1/W0, cx' = (cx + 0.5) W1/W0 - 0.5
    assert K[0, 0].item() == pytest.approx(721.5377 * 640 / 1242, rel=1e-6)
    assert K[1, 1].item() == pytest.approx(721.5377 * 192 / 375, rel=1e-6)
    assert K[0, 2].item() == pytest.approx(610.0593 * 640 / 1242 - 0.5, rel=1e-6)
    assert K[1, 2].item() == pytest.approx(173.354 * 192 / 375 - 0.5, rel=1e-6)
    assert 0.55 < K[0, 0] / 640 < 0.6 and 1.85 < K[1, 1] / 192 < 1.95


def test_stereo_and_motion_poses(dataset):
    sample = dataset[1]
    expected_stereo = torch.eye(4)
    expected_stereo[0, 3] = -0.54  # the right camera sits at +0.54 m: X_right = X_left - (0.54, 0, 0)
    assert torch.allclose(sample["T_stereo"], expected_stereo)
    for fid, sign in [("-1", -1.0), ("1", 1.0)]:
        T = sample["poses_gt"][fid]
        camera_centre = -T[:3, :3].T @ T[:3, 3]  # source centre in the target frame
        assert 0.5 - 1e-4 <= camera_centre.norm() <= 1.0 + 1e-4
        assert sign * camera_centre[2] > 0.45  # moving forward
        yaw = math.degrees(math.atan2(T[0, 2].item(), T[0, 0].item()))
        low, high = YAW_RATE_DEG
        assert 0.8 * low - 1e-6 < abs(yaw) < 1.2 * high + 1e-6  # per-frame jitter of 0.8-1.2


@pytest.mark.parametrize("index", [0, 1, 2])
@pytest.mark.parametrize("source_id", ALL_SOURCES)
def test_ground_truth_depth_and_pose_explain_source_frames(dataset, index, source_id):
    sample = dataset[index]
    correct = photometric_median(sample, source_id)
    wrong_depth = photometric_median(sample, source_id, depth_scale=1.3)
    # 8-bit quantisation and bilinear resampling alone leave about 0.002.
    assert correct < 0.008, (correct, wrong_depth)
    assert wrong_depth > 4 * correct, (correct, wrong_depth)


def test_yaw_range_changes_only_the_motion_poses():
    gentle = SyntheticDataset("val", 1, 64, 192, ALL_SOURCES, cache=False, yaw_rate_deg=(0.1, 0.5))[0]
    sharp = SyntheticDataset("val", 1, 64, 192, ALL_SOURCES, cache=False, yaw_rate_deg=SHARP_TURN)[0]
    for fid in ("0", "s"):
        assert torch.equal(gentle["frames"][fid], sharp["frames"][fid])
    torch.testing.assert_close(gentle["depth_gt"], sharp["depth_gt"])
    yaw = {name: math.degrees(math.atan2(s["poses_gt"]["1"][0, 2], s["poses_gt"]["1"][0, 0])) for name, s in
           (("gentle", gentle), ("sharp", sharp))}  # fmt: skip
    assert abs(yaw["sharp"]) > abs(yaw["gentle"]) and math.copysign(1, yaw["sharp"]) == math.copysign(1, yaw["gentle"])
    with pytest.raises(ValueError, match="yaw_rate_deg"):
        SyntheticDataset("val", 1, 64, 192, [], yaw_rate_deg=(2.0, 1.0))


def test_wrong_pose_is_detected():
    # Sharp turns, so that a yaw of the wrong sign (an unmirrored pose after a flip) is large enough to see.
    sample = SyntheticDataset("train", 1, H, W, ALL_SOURCES, seed=0, yaw_rate_deg=SHARP_TURN)[0]
    T = sample["T_stereo"].clone()
    T[0, 3] *= -1  # the baseline sign is what a flip bug would break
    assert photometric_median(sample, "s", T=T) > 3 * photometric_median(sample, "s")
    T = sample["poses_gt"]["1"].clone()
    T[:3, :3] = T[:3, :3].T  # yaw of the wrong sign, as an unmirrored pose after a flip would have
    assert photometric_median(sample, "1", T=T) > 2 * photometric_median(sample, "1")


def _brute_force_depth(scene, ray):
    """Nearest hit of one target-camera ray (direction with z = 1), primitive by primitive."""
    hits = [scene.background_z / ray[2]]
    if ray[1] > 0:
        hits.append(scene.ground_y / ray[1])
    for side, sign in ((0, -1.0), (1, 1.0)):
        if ray[0] * sign > 0:
            t = sign * scene.facade_x[side] / ray[0]
            y, z = t * ray[1], t * ray[2]
            edges = scene.facade_edges[side]
            for k in range(len(edges) - 1):
                if edges[k] <= z < edges[k + 1] and y >= scene.facade_top[side][k]:
                    hits.append(t)
    for lo, hi in zip(scene.box_min, scene.box_max, strict=True):
        t_near, t_far = -np.inf, np.inf
        for axis in range(3):
            if abs(ray[axis]) < 1e-12:
                if not lo[axis] <= 0 <= hi[axis]:
                    t_near = np.inf
                continue
            t1, t2 = sorted([lo[axis] / ray[axis], hi[axis] / ray[axis]])
            t_near, t_far = max(t_near, t1), min(t_far, t2)
        if t_near <= t_far and t_near > 0:
            hits.append(t_near)
    return min(hits)


def test_depth_matches_brute_force_ray_casting(dataset):
    rng = np.random.default_rng(0)
    K = dataset.K.double().numpy()
    for index in [0, 3]:
        depth = dataset[index]["depth_gt"][0].numpy()
        scene = dataset.scene(index)
        material = render_view(scene, kitti_intrinsics(H, W), scene.cam_to_world["0"], H, W, with_image=False,
                               with_depth=True).material  # fmt: skip
        # Random pixels anywhere plus random pixels on boxes (where the screen-space culling could go wrong).
        object_v, object_u = np.nonzero(np.isin(material, scene.box_material))
        pick = rng.choice(len(object_v), 200)
        rows = np.concatenate([rng.integers(0, H, 200), object_v[pick]])
        cols = np.concatenate([rng.integers(0, W, 200), object_u[pick]])
        for v, u in zip(rows, cols, strict=True):
            ray = np.linalg.solve(K, np.array([u, v, 1.0]))
            assert depth[v, u] == pytest.approx(_brute_force_depth(scene, ray), rel=1e-4, abs=1e-4)


def test_depth_range_objects_and_occlusions():
    dataset = SyntheticDataset("val", 6, H, W, [], cache=False)
    occluding_samples = 0
    for index in range(len(dataset)):
        depth = dataset[index]["depth_gt"][0]
        assert torch.isfinite(depth).all() and depth.min() > 0 and depth.max() <= 80
        scene = dataset.scene(index)
        assert (scene.box_min[:, 2] >= 3.0 - 1e-9).all() and (scene.box_min[:, 2] <= 40.0).all()
        view = render_view(scene, kitti_intrinsics(H, W), scene.cam_to_world["0"], H, W, with_image=False,
                           with_depth=True)  # fmt: skip
        assert np.array_equal(view.depth, depth.numpy())
        on_object = np.isin(view.material, scene.box_material)
        visible_objects = np.unique(view.material[on_object])
        assert on_object.mean() > 0.01 and len(visible_objects) >= 3
        assert 3.0 - 1e-4 <= view.depth[on_object].min() and view.depth[on_object].max() <= 46.0
        # Occlusion: two different objects side by side in the image at clearly different depths.
        left, right = view.material[:, :-1], view.material[:, 1:]
        both_objects = on_object[:, :-1] & on_object[:, 1:] & (left != right)
        gap = np.abs(view.depth[:, :-1] - view.depth[:, 1:])
        occluding_samples += bool((both_objects & (gap > 1.0)).any())
    assert occluding_samples >= len(dataset) // 2


# ---------------------------------------------------------------- anti-aliasing


def test_supersampling_mixes_colours_across_object_edges():
    s, height, width = 3, 64, 192
    scene = SyntheticDataset("train", 1, height, width, []).scene(0)
    K = kitti_intrinsics(height, width)
    pose = scene.cam_to_world["0"]
    # The sub-pixel rays of the supersampled render are exactly the pixels of a 3x larger render.
    K_fine = K.copy()
    K_fine[:2, :2] *= s
    K_fine[:2, 2] = (K[:2, 2] + 0.5) * s - 0.5
    fine = render_view(scene, K_fine, pose, height * s, width * s, supersample=1, with_depth=True)
    blocks = fine.image.reshape(height, s, width, s, 3).transpose(0, 2, 1, 3, 4).reshape(height, width, s * s, 3)
    block_depth = fine.depth.reshape(height, s, width, s).transpose(0, 2, 1, 3).reshape(height, width, s * s)
    antialiased = render_view(scene, K, pose, height, width, supersample=s).image
    aliased = render_view(scene, K, pose, height, width, supersample=1).image
    np.testing.assert_allclose(antialiased, blocks.mean(axis=2), atol=1e-5)

    # Pixels straddling a depth edge with a visible colour difference between the two sides.
    near_far_split = np.sqrt(block_depth.min(axis=2) * block_depth.max(axis=2))
    is_near = block_depth < near_far_split[..., None]
    straddling = block_depth.max(axis=2) > 1.3 * block_depth.min(axis=2)
    count_near = np.maximum(is_near.sum(axis=2), 1)[..., None]
    count_far = np.maximum((~is_near).sum(axis=2), 1)[..., None]
    colour_near = (blocks * is_near[..., None]).sum(axis=2) / count_near
    colour_far = (blocks * ~is_near[..., None]).sum(axis=2) / count_far
    contrast = np.abs(colour_near - colour_far).sum(axis=-1)
    edge = straddling & (contrast > 0.15)
    assert edge.sum() > 50

    def between_fraction(image):
        to_near = np.abs(image - colour_near).sum(axis=-1)
        to_far = np.abs(image - colour_far).sum(axis=-1)
        return (np.minimum(to_near, to_far) > 0.25 * contrast)[edge].mean()

    assert between_fraction(antialiased) > 0.5
    assert between_fraction(aliased) < 0.1


# ---------------------------------------------------------------- augmentation


def _augmented_sample(predicate, index=0):
    """First augmented draw (over torch seeds) satisfying predicate(augmented, plain)."""
    plain = SyntheticDataset("train", 4, H, W, ALL_SOURCES, yaw_rate_deg=SHARP_TURN)[index]
    augmented_set = SyntheticDataset("train", 4, H, W, ALL_SOURCES, augment=True, yaw_rate_deg=SHARP_TURN)
    for torch_seed in range(50):
        torch.manual_seed(torch_seed)
        sample = augmented_set[index]
        if predicate(sample, plain):
            return sample, plain
    raise AssertionError("no augmented draw satisfied the predicate")


def _is_flipped(sample, plain):
    return not torch.equal(sample["K"], plain["K"])


def _is_jittered(sample, plain):
    return not torch.equal(sample["inputs"]["0"], sample["frames"]["0"])


def test_flip_keeps_ground_truth_consistent():
    sample, plain = _augmented_sample(_is_flipped)
    assert sample["K"][0, 2].item() == pytest.approx(W - 1 - plain["K"][0, 2].item(), abs=1e-4)
    assert sample["K"][0, 0] == plain["K"][0, 0] and sample["K"][1, 2] == plain["K"][1, 2]
    assert sample["T_stereo"][0, 3].item() == pytest.approx(0.54, abs=1e-6)
    for fid in ["0", *ALL_SOURCES]:
        assert torch.equal(sample["frames"][fid], plain["frames"][fid].flip(-1))
    assert torch.equal(sample["depth_gt"], plain["depth_gt"].flip(-1))
    for source_id in ALL_SOURCES:
        assert photometric_median(sample, source_id) < 0.02
    # The unmirrored motion pose no longer explains the flipped frames.
    assert photometric_median(sample, "1", T=plain["poses_gt"]["1"]) > 2 * photometric_median(sample, "1")


def test_jitter_changes_inputs_only_and_is_shared_by_all_frames():
    sample, plain = _augmented_sample(lambda s, p: _is_jittered(s, p) and not _is_flipped(s, p))
    means_in, means_frames = {}, {}
    for fid in ["0", *ALL_SOURCES]:
        assert torch.equal(sample["frames"][fid], plain["frames"][fid])
        assert not torch.equal(sample["inputs"][fid], sample["frames"][fid])
        means_in[fid] = sample["inputs"][fid].mean(dim=(1, 2))
        means_frames[fid] = sample["frames"][fid].mean(dim=(1, 2))
    # The frames show nearly the same scene, so one shared jitter moves their mean colours alike.
    for fid in ALL_SOURCES:
        shift = (means_in[fid] - means_in["0"]) - (means_frames[fid] - means_frames["0"])
        assert shift.abs().max() < 0.01


def test_color_jitter_hand_cases():
    identity = ColorJitterParams(1.0, 1.0, 1.0, 0.0)
    image = torch.rand(3, 8, 8)
    torch.testing.assert_close(color_jitter(image, identity), image)
    torch.testing.assert_close(color_jitter(image * 0.5, ColorJitterParams(1.5, 1.0, 1.0, 0.0)), image * 0.75)
    grey = color_jitter(image, ColorJitterParams(1.0, 1.0, 0.0, 0.0))
    expected_grey = 0.299 * image[0] + 0.587 * image[1] + 0.114 * image[2]
    for channel in range(3):
        torch.testing.assert_close(grey[channel], expected_grey)
    flat = color_jitter(image, ColorJitterParams(1.0, 0.0, 1.0, 0.0))
    torch.testing.assert_close(flat, torch.full_like(image, expected_grey.mean().item()))
    primaries = torch.eye(3).view(3, 3, 1)  # red, green, blue pixels in a 3x1 image
    shifted = color_jitter(primaries, ColorJitterParams(1.0, 1.0, 1.0, 1.0 / 3.0))
    torch.testing.assert_close(shifted, primaries.roll(1, dims=0), atol=1e-6, rtol=0)  # red->green->blue->red
    # The same parameters give the same result on every frame.
    params = ColorJitterParams(1.1, 0.9, 1.2, -0.07)
    torch.testing.assert_close(color_jitter(image, params), color_jitter(image.clone(), params))
    batch = torch.stack([image, image.flip(-1)])
    torch.testing.assert_close(color_jitter(batch, params)[1], color_jitter(image.flip(-1), params))


def test_hsv_round_trip_and_reference_values():
    image = torch.rand(3, 16, 16, dtype=torch.float64)
    torch.testing.assert_close(hsv_to_rgb(rgb_to_hsv(image)), image)
    orange = torch.tensor([1.0, 0.5, 0.0]).view(3, 1, 1)
    torch.testing.assert_close(rgb_to_hsv(orange).flatten(), torch.tensor([30.0 / 360.0, 1.0, 1.0]))


def test_sample_color_jitter_params_ranges():
    generator = torch.Generator().manual_seed(0)
    for _ in range(50):
        p = sample_color_jitter_params(generator=generator)
        assert 0.8 <= p.brightness <= 1.2 and 0.8 <= p.contrast <= 1.2 and 0.8 <= p.saturation <= 1.2
        assert -0.1 <= p.hue <= 0.1
    with pytest.raises(ValueError, match="hue"):
        sample_color_jitter_params(hue=0.7)


def test_mirror_transform_and_flipped_intrinsics_by_hand():
    angle = 0.1
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = torch.tensor([[math.cos(angle), 0, math.sin(angle)], [0, 1, 0], [-math.sin(angle), 0, math.cos(angle)]])
    T[:3, 3] = torch.tensor([0.3, -0.1, 0.8])
    mirrored = mirror_transform(T)
    expected = torch.eye(4, dtype=torch.float64)
    expected[:3, :3] = torch.tensor(
        [[math.cos(angle), 0, -math.sin(angle)], [0, 1, 0], [math.sin(angle), 0, math.cos(angle)]]
    )
    expected[:3, 3] = torch.tensor([-0.3, -0.1, 0.8])
    torch.testing.assert_close(mirrored, expected)
    # Mirroring a point, transforming, mirroring back equals the mirrored transform.
    point = torch.tensor([1.0, 2.0, 3.0, 1.0], dtype=torch.float64)
    mirror = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=torch.float64))
    torch.testing.assert_close(mirrored @ point, mirror @ (T @ (mirror @ point)))
    K = torch.tensor([[100.0, 0.0, 30.0], [0.0, 90.0, 20.0], [0.0, 0.0, 1.0]])
    assert hflip_intrinsics(K, 64)[0, 2].item() == pytest.approx(33.0)


# ---------------------------------------------------------------- argument checks


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"split": "training"}, "training"),
        ({"frame_ids": ["-1", "2"]}, "'2'"),
        ({"height": 100}, "100"),
        ({"width": 330}, "330"),
        ({"num_samples": 0}, "num_samples"),
    ],
)
def test_invalid_arguments_raise(kwargs, message):
    arguments = {"split": "train", "num_samples": 2, "height": 64, "width": 192, "frame_ids": ["s"]} | kwargs
    with pytest.raises(ValueError, match=message):
        SyntheticDataset(**arguments)


def test_frame_ids_as_plain_string_and_bad_index_raise():
    with pytest.raises(TypeError, match="frame_ids"):
        SyntheticDataset("train", 2, 64, 192, "s")
    dataset = SyntheticDataset("train", 2, 64, 192, ["s"])
    with pytest.raises(IndexError, match="5"):
        dataset[5]


def test_object_texture_scale_changes_only_the_boxes_texture_frequencies():
    plain = generate_scene(scene_rng(0, "train", 3), layout=STREET)
    coarse = generate_scene(scene_rng(0, "train", 3), layout=SceneLayout(object_texture_scale=0.3))
    boxes = np.isin(np.arange(len(plain.materials.freq)), plain.box_material)
    assert boxes.any() and (~boxes).any()
    np.testing.assert_allclose(coarse.materials.freq[boxes], 0.3 * plain.materials.freq[boxes], rtol=1e-6)
    np.testing.assert_array_equal(coarse.materials.freq[~boxes], plain.materials.freq[~boxes])
    for field in ("base", "phase", "amp"):
        np.testing.assert_array_equal(getattr(coarse.materials, field), getattr(plain.materials, field))
    np.testing.assert_array_equal(coarse.box_min, plain.box_min)
    np.testing.assert_array_equal(coarse.cam_to_world["-1"], plain.cam_to_world["-1"])
    with pytest.raises(ValueError, match="object_texture_scale"):
        SceneLayout(object_texture_scale=0.0)
    with pytest.raises(ValueError, match="object_z"):
        SceneLayout(object_z=(12.0, 4.0))


def test_object_texture_falloff_tilts_only_the_boxes_amplitude_spectrum():
    plain = generate_scene(scene_rng(0, "train", 3), layout=STREET)
    pink = generate_scene(scene_rng(0, "train", 3), layout=SceneLayout(object_texture_falloff=1.0))
    boxes = np.isin(np.arange(len(plain.materials.freq)), plain.box_material)
    np.testing.assert_array_equal(pink.materials.amp[~boxes], plain.materials.amp[~boxes])
    for field in ("base", "phase", "freq"):
        np.testing.assert_array_equal(getattr(pink.materials, field), getattr(plain.materials, field))
    np.testing.assert_array_equal(pink.box_min, plain.box_min)
    for m in np.flatnonzero(boxes):
        magnitude = np.linalg.norm(plain.materials.freq[m], axis=1)
        gain = pink.materials.amp[m] / plain.materials.amp[m]  # (T, 3): the same gain in every channel
        np.testing.assert_allclose(gain, gain[:, :1].repeat(3, axis=1), rtol=1e-5)
        lowest = magnitude.argmin()
        # Relative to the coarsest term, a term twice as fine keeps half its amplitude (1/f).
        np.testing.assert_allclose(gain[:, 0] / gain[lowest, 0], magnitude[lowest] / magnitude, rtol=1e-4)
        # The total strength is kept, so the coarsest term gains and the finest loses.
        assert gain[lowest, 0] > 1.0 > gain[magnitude.argmax(), 0]
    with pytest.raises(ValueError, match="object_texture_falloff"):
        SceneLayout(object_texture_falloff=-1.0)
    assert scene_layout({"object_texture_falloff": 1}).object_texture_falloff == 1.0


def test_layout_mapping_from_the_config_overrides_only_the_named_fields():
    dataset = SyntheticDataset("test", 4, 64, 320, frame_ids=[], layout={"object_z": [10, 40]})
    assert dataset.layout == SceneLayout(object_z=(10.0, 40.0))
    near_faces = np.concatenate([dataset.scene(i).box_min[:, 2] for i in range(4)])
    assert near_faces.size and near_faces.min() >= 10.0 - 0.05  # signs sit 2.5 cm in front of their pole's centre
    assert SyntheticDataset("test", 1, 64, 320, frame_ids=[], layout=None).layout == STREET
    with pytest.raises(ValueError, match="object_depth"):
        SyntheticDataset("test", 1, 64, 320, frame_ids=[], layout={"object_depth": [10, 40]})
