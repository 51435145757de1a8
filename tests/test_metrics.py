"""Tests of mixdepth.evaluation.metrics against hand-worked cases and brute-force computations."""

import math
import statistics

import numpy as np
import pytest
import torch

from mixdepth.evaluation.metrics import (
    backproject_to_points,
    depth_discontinuities,
    depth_edges,
    edge_accuracy_completeness,
    edge_entropy,
    edge_entropy_map,
    flying_points,
    flying_points_counts,
    image_metrics,
    image_metrics_batch,
    local_patch_entropy,
    median_scale,
    pointcloud_metrics,
)


def bernoulli_entropy_bits(p: float) -> float:
    return -sum(q * math.log2(q) for q in (p, 1.0 - p) if q > 0)


def vertical_step(height: int, width: int, column: int, near: float, far: float) -> torch.Tensor:
    depth = torch.full((height, width), near)
    depth[:, column:] = far
    return depth


# ---------------------------------------------------------------------------------------------------------------
# image metrics


def test_image_metrics_hand_worked_2x2():
    pred = torch.tensor([[1.0, 2.0], [3.0, 4.0]])
    gt = torch.tensor([[2.0, 2.0], [2.0, 5.0]])
    metrics = image_metrics(pred, gt)
    # errors -1, 0, 1, -1
    assert metrics["MAE"] == pytest.approx(0.75)
    assert metrics["RMSE"] == pytest.approx(math.sqrt(3 / 4))
    assert metrics["AbsRel"] == pytest.approx(100 * (0.5 + 0 + 0.5 + 0.2) / 4)
    log_errors = [100 * math.log(p / g) for p, g in [(1, 2), (2, 2), (3, 2), (4, 5)]]
    assert metrics["LogSI"] == pytest.approx(statistics.pstdev(log_errors))


def test_image_metrics_valid_mask_and_default_mask():
    pred = torch.tensor([[1.0, 2.0], [3.0, 100.0]])
    gt = torch.tensor([[2.0, 2.0], [2.0, 0.0]])  # 0 = invalid by default
    default = image_metrics(pred, gt)
    assert default["MAE"] == pytest.approx(2 / 3)
    assert default["AbsRel"] == pytest.approx(100 * 1 / 3)
    explicit = image_metrics(pred, gt, valid=torch.tensor([[True, False], [False, False]]))
    assert explicit["MAE"] == pytest.approx(1.0)
    assert explicit["RMSE"] == pytest.approx(1.0)
    assert explicit["LogSI"] == pytest.approx(0.0, abs=1e-9)  # one pixel has no spread


def test_logsi_is_invariant_to_global_scale():
    generator = torch.Generator().manual_seed(0)
    gt = torch.rand(1, 1, 12, 16, generator=generator) * 50 + 1
    pred = gt * torch.exp(0.2 * torch.randn(gt.shape, generator=generator))
    base = image_metrics(pred, gt)["LogSI"]
    assert base > 1.0
    assert image_metrics(pred * 3.7, gt)["LogSI"] == pytest.approx(base, rel=1e-6)
    assert image_metrics(pred * 0.01, gt)["LogSI"] == pytest.approx(base, rel=1e-6)
    # a pure scale error has zero LogSI but a large AbsRel
    scaled = image_metrics(gt * 2.0, gt)
    assert scaled["LogSI"] == pytest.approx(0.0, abs=1e-4)
    assert scaled["AbsRel"] == pytest.approx(100.0, rel=1e-6)


def test_image_metrics_batch_gives_per_image_values():
    pred = torch.tensor([[[[1.0, 2.0], [3.0, 4.0]]], [[[2.0, 2.0], [2.0, 2.0]]]])
    gt = torch.tensor([[[[2.0, 2.0], [2.0, 5.0]]], [[[1.0, 1.0], [1.0, 1.0]]]])
    batch = image_metrics_batch(pred, gt)
    assert batch["MAE"].shape == (2,)
    assert batch["MAE"].tolist() == pytest.approx([0.75, 1.0])
    assert batch["RMSE"].tolist() == pytest.approx([math.sqrt(0.75), 1.0])
    assert batch["AbsRel"].tolist() == pytest.approx([30.0, 100.0])


def test_median_scale_per_image():
    gt = torch.tensor([[[1.0, 2.0], [3.0, 4.0]], [[10.0, 10.0], [20.0, 0.0]]])
    pred = torch.tensor([[[1.0, 1.0], [1.0, 1.0]], [[1.0, 2.0], [3.0, 50.0]]])
    scaled = median_scale(pred, gt)
    assert scaled.shape == pred.shape
    # image 0: median gt 2.5 (even count, numpy convention), median pred 1
    assert scaled[0].flatten().tolist() == pytest.approx([2.5] * 4)
    # image 1: valid pixels gt (10, 10, 20) median 10, pred (1, 2, 3) median 2 -> scale 5
    assert scaled[1].flatten().tolist() == pytest.approx([5.0, 10.0, 15.0, 250.0])


def test_image_metrics_accept_numpy():
    metrics = image_metrics(np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([[2.0, 2.0], [2.0, 5.0]]))
    assert metrics["MAE"] == pytest.approx(0.75)


# ---------------------------------------------------------------------------------------------------------------
# point-cloud metrics


def brute_force_pointcloud(pred, gt, K, mask, threshold=0.1):
    rows, cols = np.nonzero(mask)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]

    def cloud(depth):
        z = depth[rows, cols]
        return np.stack([(cols - cx) * z / fx, (rows - cy) * z / fy, z], axis=1)

    p, g = cloud(pred), cloud(gt)
    distances = np.linalg.norm(p[:, None, :] - g[None, :, :], axis=2)
    pred_to_gt, gt_to_pred = distances.min(axis=1), distances.min(axis=0)
    precision, recall = (pred_to_gt < threshold).mean(), (gt_to_pred < threshold).mean()
    f = 100 * 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    iou = 100 * precision * recall / (precision + recall - precision * recall) if precision + recall else 0.0
    return pred_to_gt.mean() + gt_to_pred.mean(), f, iou


def test_pointcloud_matches_brute_force():
    rng = np.random.default_rng(1)
    gt = rng.uniform(2.0, 6.0, size=(18, 24))
    pred = gt + rng.normal(0.0, 0.08, size=gt.shape)
    mask = rng.random(gt.shape) < 0.6
    K = np.array([[30.0, 0.0, 11.5], [0.0, 28.0, 8.5], [0.0, 0.0, 1.0]])
    metrics = pointcloud_metrics(torch.from_numpy(pred), torch.from_numpy(gt), torch.from_numpy(K), mask)
    chamfer, f_score, iou = brute_force_pointcloud(pred, gt, K, mask)
    assert 0 < f_score < 100  # a non-trivial case
    assert metrics["Chamfer"] == pytest.approx(chamfer, rel=1e-9)
    assert metrics["F-Score"] == pytest.approx(f_score, rel=1e-9)
    assert metrics["IoU"] == pytest.approx(iou, rel=1e-9)


def test_pointcloud_of_a_far_prediction_matches_brute_force():
    # A prediction far from the truth (every point beyond the threshold but some): the bounded F-Score queries and
    # the Chamfer queries must still agree with the all-pairs computation.
    rng = np.random.default_rng(3)
    gt = rng.uniform(2.0, 6.0, size=(20, 26))
    pred = np.where(rng.random(gt.shape) < 0.3, gt + rng.normal(0.0, 0.03, size=gt.shape), 9.0)
    mask = rng.random(gt.shape) < 0.8
    K = np.array([[30.0, 0.0, 12.5], [0.0, 28.0, 9.5], [0.0, 0.0, 1.0]])
    metrics = pointcloud_metrics(torch.from_numpy(pred), torch.from_numpy(gt), torch.from_numpy(K), mask)
    chamfer, f_score, iou = brute_force_pointcloud(pred, gt, K, mask)
    assert 0 < f_score < 50
    assert metrics["Chamfer"] == pytest.approx(chamfer, rel=1e-9)
    assert metrics["F-Score"] == pytest.approx(f_score, rel=1e-9)
    assert metrics["IoU"] == pytest.approx(iou, rel=1e-9)


def test_pointcloud_chamfer_subsample_is_seeded_and_close_to_exact():
    # 120x160 = 19,200 points, above the default Chamfer sample of 8192: F-Score and IoU stay exact, Chamfer is a
    # seeded estimate (identical on every call) within 2 % of the exact mean.
    rng = np.random.default_rng(4)
    gt = torch.from_numpy(rng.uniform(3.0, 40.0, size=(120, 160)))
    pred = gt * torch.from_numpy(np.exp(rng.normal(0.0, 0.2, size=gt.shape)))
    K = torch.tensor([[150.0, 0.0, 79.5], [0.0, 150.0, 59.5], [0.0, 0.0, 1.0]], dtype=torch.float64)
    mask = torch.ones(gt.shape, dtype=torch.bool)
    exact = pointcloud_metrics(pred, gt, K, mask, chamfer_samples=None)
    first = pointcloud_metrics(pred, gt, K, mask)
    assert first == pointcloud_metrics(pred, gt, K, mask)
    assert first["F-Score"] == exact["F-Score"] and first["IoU"] == exact["IoU"]
    assert first["Chamfer"] != exact["Chamfer"]  # really a subsample
    assert first["Chamfer"] == pytest.approx(exact["Chamfer"], rel=0.02)
    whole = pointcloud_metrics(pred, gt, K, mask, chamfer_samples=gt.numel())
    assert whole["Chamfer"] == pytest.approx(exact["Chamfer"], rel=1e-12)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "many"])
def test_pointcloud_rejects_bad_chamfer_samples(bad):
    gt = torch.full((4, 5), 3.0)
    K = torch.tensor([[5.0, 0.0, 2.0], [0.0, 5.0, 1.5], [0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="chamfer_samples"):
        pointcloud_metrics(gt, gt, K, gt > 0, chamfer_samples=bad)


def test_backprojection_uses_integer_pixel_centres():
    depth = torch.full((3, 4), 2.0)
    K = torch.tensor([[10.0, 0.0, 1.0], [0.0, 20.0, 2.0], [0.0, 0.0, 1.0]])
    mask = torch.zeros(3, 4, dtype=torch.bool)
    mask[0, 3] = True
    points = backproject_to_points(depth, K, mask)
    np.testing.assert_allclose(points, [[(3 - 1) * 2 / 10, (0 - 2) * 2 / 20, 2.0]])


def test_identical_clouds_are_perfect():
    gt = torch.rand(20, 30) * 10 + 1
    K = torch.tensor([[50.0, 0.0, 15.0], [0.0, 50.0, 10.0], [0.0, 0.0, 1.0]])
    metrics = pointcloud_metrics(gt.clone(), gt, K, gt > 0)
    assert metrics == {"Chamfer": 0.0, "F-Score": 100.0, "IoU": 100.0}


@pytest.mark.parametrize("shift", [0.05, 0.2])
def test_plane_shifted_along_the_viewing_direction(shift):
    # A fronto-parallel plane at z = 5 m seen by f = 1000 px: samples every s = 5 mm. Shifting the depth by
    # `shift` moves every point to the plane z + shift, so each nearest-neighbour distance is at least `shift`
    # (the distance between the planes) and at most sqrt(shift^2 + l^2), where l, the lateral offset to the
    # nearest sample, is below s / sqrt(2) = 3.6 mm inside the cloud and below the border overhang
    # 50 px * s * shift / 5 m = 10 mm (shift 0.2) at its edge. Hence Chamfer in [2 shift, 2 sqrt(shift^2 + 1e-4)].
    size, z, focal = 101, 5.0, 1000.0
    K = torch.tensor([[focal, 0.0, 50.0], [0.0, focal, 50.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    gt = torch.full((size, size), z, dtype=torch.float64)
    mask = torch.ones(size, size, dtype=torch.bool)
    metrics = pointcloud_metrics(gt + shift, gt, K, mask)
    assert 2 * shift - 1e-9 <= metrics["Chamfer"] <= 2 * math.sqrt(shift**2 + 1e-4)
    expected = 100.0 if shift < 0.1 else 0.0
    assert metrics["F-Score"] == expected
    assert metrics["IoU"] == expected


def test_pointcloud_f_score_and_iou_from_precision_and_recall():
    # Three GT points (-1, 0, 4), (0, 0, 4), (1, 0, 4); the prediction puts the third pixel 0.5 m farther, at
    # (1.125, 0, 4.5), whose nearest neighbour either way is (1, 0, 4) at sqrt(0.125^2 + 0.5^2) = 0.515 m > 0.1 m:
    # P = R = 2/3, and Chamfer = 0.515 / 3 + 0.515 / 3.
    gt = torch.tensor([[4.0, 4.0, 4.0]])
    pred = torch.tensor([[4.0, 4.0, 4.5]])
    K = torch.tensor([[4.0, 0.0, 1.0], [0.0, 4.0, 0.0], [0.0, 0.0, 1.0]])
    metrics = pointcloud_metrics(pred, gt, K, torch.ones(1, 3, dtype=torch.bool))
    p = r = 2 / 3
    assert metrics["F-Score"] == pytest.approx(100 * 2 * p * r / (p + r))
    assert metrics["IoU"] == pytest.approx(100 * p * r / (p + r - p * r))
    nearest = math.sqrt(0.125**2 + 0.5**2)
    assert metrics["Chamfer"] == pytest.approx(2 * nearest / 3)


# ---------------------------------------------------------------------------------------------------------------
# edge entropy


def test_edge_entropy_of_a_perfect_step_is_zero():
    depth = vertical_step(16, 24, 12, 5.0, 20.0)
    entropy, edges = edge_entropy_map(depth)
    assert int(edges.sum()) == 16  # one edge column
    assert edge_entropy(depth) == 0.0
    assert edge_entropy(depth[None, None]) == 0.0


def test_edge_entropy_of_a_linear_ramp():
    # Flat at 2 m for x <= 8, linear 2 + (x - 8) up to 12 m at x = 18, flat after. Every 3x3 patch centred in the
    # ramp interior (9 <= x <= 17) holds three columns d - 1, d, d + 1, normalised to 0, 0.5, 1: entropy
    # (0 + 1 + 0) / 3 = 1/3 per row, so the measure is exactly 1/3 if Canny fires only inside the ramp.
    height, width = 16, 32
    x = torch.arange(width, dtype=torch.float32)
    depth = (2.0 + (x - 8).clamp(0, 10)).expand(height, width).clone()
    _, edges = edge_entropy_map(depth)
    columns = torch.nonzero(edges[0, 0])[:, 1]
    assert len(columns) > 0
    assert bool(((columns >= 9) & (columns <= 17)).all())
    assert edge_entropy(depth) == pytest.approx(1 / 3, abs=1e-6)


def test_edge_entropy_of_a_one_pixel_blurred_step():
    # Columns: 2 m up to x = 10, 2.5 m at x = 11, 4 m from x = 12. The patches around x = 10 and 12 hold two
    # distinct values (entropy 0); the patch around x = 11 normalises to 0, 0.25, 1 -> H(0.25) / 3.
    height, width = 12, 24
    depth = torch.full((height, width), 2.0)
    depth[:, 11] = 2.5
    depth[:, 12:] = 4.0
    expected_by_column = {10: 0.0, 11: bernoulli_entropy_bits(0.25) / 3, 12: 0.0}
    _, edges = edge_entropy_map(depth)
    columns = torch.nonzero(edges[0, 0])[:, 1].tolist()
    assert columns and set(columns) <= set(expected_by_column)
    expected = sum(expected_by_column[c] for c in columns) / len(columns)
    assert expected > 0.2  # Canny keeps the middle column
    assert edge_entropy(depth) == pytest.approx(expected, abs=1e-6)


def test_edge_entropy_averages_over_all_edge_pixels_of_the_batch():
    height, width = 16, 32
    two_steps = torch.full((height, width), 3.0)
    two_steps[:, 10:] = 9.0
    two_steps[:, 22:] = 30.0
    x = torch.arange(width, dtype=torch.float32)
    ramp = (2.0 + (x - 8).clamp(0, 10)).expand(height, width)
    batch = torch.stack([two_steps, ramp])[:, None]
    # two steps: 2 edge columns of entropy 0; ramp: 1 edge column of entropy 1/3 (tests above)
    assert edge_entropy(batch) == pytest.approx((1 / 3) * height / (3 * height), abs=1e-6)


def test_edge_entropy_without_edges_is_zero():
    assert edge_entropy(torch.full((1, 1, 10, 10), 7.0)) == 0.0


def test_local_patch_entropy_matches_brute_force():
    rng = np.random.default_rng(3)
    depth = rng.uniform(1.0, 10.0, size=(7, 9))
    depth[0:3, 0:3] = 4.0  # a flat patch
    padded = np.pad(depth, 1, mode="edge")
    expected = np.zeros_like(depth)
    for row in range(depth.shape[0]):
        for col in range(depth.shape[1]):
            patch = padded[row : row + 3, col : col + 3].ravel()
            low, high = patch.min(), patch.max()
            p = (patch - low) / (high - low) if high > low else np.zeros(9)
            expected[row, col] = np.mean([bernoulli_entropy_bits(v) for v in p])
    result = local_patch_entropy(torch.from_numpy(depth))[0, 0].numpy()
    np.testing.assert_allclose(result, expected, atol=1e-12)
    assert result[1, 1] == 0.0


def test_edge_entropy_map_scores_edge_pixels_like_the_full_patch_entropy():
    # The map is computed only at edge pixels (including the image border and flat patches); it must equal the
    # full-image local patch entropy there and be zero elsewhere.
    rng = np.random.default_rng(5)
    depth = np.where(rng.random((2, 1, 24, 30)) < 0.5, 3.0, 12.0) * rng.uniform(0.95, 1.05, size=(2, 1, 24, 30))
    depth[0, 0, :6, :6] = 5.0
    depth_t = torch.from_numpy(depth)
    entropy, edges = edge_entropy_map(depth_t)
    assert edges.sum() > 50 and bool(edges[..., 0, :].any() or edges[..., :, 0].any())
    full = local_patch_entropy(depth_t)
    torch.testing.assert_close(entropy, torch.where(edges, full, 0.0), rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------------------------
# edge accuracy and completeness


def test_edge_shifted_by_two_pixels():
    gt = vertical_step(20, 30, 15, 5.0, 20.0)
    pred = vertical_step(20, 30, 17, 5.0, 20.0)
    result = edge_accuracy_completeness(pred, gt)
    assert result["EdgeAcc"] == pytest.approx(2.0)
    assert result["EdgeComp"] == pytest.approx(2.0)


def test_edge_far_away_is_truncated_for_accuracy_only():
    gt = vertical_step(20, 40, 10, 5.0, 20.0)
    pred = vertical_step(20, 40, 25, 5.0, 20.0)
    result = edge_accuracy_completeness(pred, gt)
    assert result["EdgeAcc"] == 10.0  # no predicted edge within 10 px
    assert result["EdgeComp"] == pytest.approx(15.0)


def test_no_predicted_edges_gives_ten():
    gt = vertical_step(20, 30, 15, 5.0, 20.0)
    result = edge_accuracy_completeness(torch.full((20, 30), 8.0), gt)
    assert result == {"EdgeAcc": 10.0, "EdgeComp": 10.0}


def test_edge_distances_match_brute_force():
    gt = torch.full((40, 50), 20.0)
    gt[10:25, 12:30] = 5.0
    pred = torch.full((40, 50), 20.0)
    pred[11:26, 14:32] = 5.0
    gt_edges = np.argwhere(depth_edges(gt)[0, 0].numpy())
    pred_edges = np.argwhere(depth_edges(pred)[0, 0].numpy())
    distances = np.linalg.norm(pred_edges[:, None, :] - gt_edges[None, :, :], axis=2)
    to_gt, to_pred = distances.min(axis=1), distances.min(axis=0)
    result = edge_accuracy_completeness(pred, gt)
    assert result["EdgeAcc"] == pytest.approx(to_gt[to_gt < 10].mean())
    assert result["EdgeComp"] == pytest.approx(to_pred.mean())
    assert 0.5 < result["EdgeComp"] < 2.5


def test_invalid_holes_do_not_create_edges():
    gt = vertical_step(30, 40, 20, 5.0, 20.0)
    holed = gt.clone()
    holed[5:12, 25:35] = 0.0
    valid = holed > 0
    assert torch.equal(depth_edges(holed, valid), depth_edges(gt) & valid)
    assert not bool(depth_edges(torch.where(valid, 9.0, 0.0), valid).any())


# ---------------------------------------------------------------------------------------------------------------
# flying points


def test_flying_points_of_a_perfect_step_is_zero():
    gt = vertical_step(10, 24, 12, 5.0, 20.0)
    flying, total = flying_points_counts(gt.clone(), gt)
    assert total == 2 * 8  # columns 11 and 12 see both depths; the top and bottom border rows are excluded
    assert flying == 0
    assert flying_points(gt.clone(), gt) == 0.0


def test_flying_points_of_a_ramp_across_the_step_is_hundred():
    gt = vertical_step(10, 24, 12, 5.0, 20.0)
    # band: fg + 0.1 gap = 6.5 < pred < bg - 0.1 gap = 18.5; the ramp puts 10 m at x = 11 and 15 m at x = 12
    x = torch.arange(24, dtype=torch.float32)
    pred = (5.0 + 5.0 * (x - 10)).clamp(5.0, 20.0).expand(10, 24)
    assert flying_points(pred, gt) == 100.0
    # only the foreground side blurred: half the discontinuity pixels fly
    half = gt.clone()
    half[:, 11] = 10.0
    assert flying_points(half, gt) == pytest.approx(50.0)


def test_flying_points_margin_is_strict():
    gt = vertical_step(4, 6, 3, 10.0, 20.0)
    pred = gt.clone()
    pred[:, 2] = 11.0  # exactly fg + 0.1 gap: not flying
    pred[:, 3] = 18.9  # inside the band
    assert flying_points_counts(pred, gt) == (2, 4)  # interior rows 1 and 2


def test_slanted_surfaces_and_small_gaps_are_not_discontinuities():
    x = torch.arange(20, dtype=torch.float32)
    slanted = (10.0 + 5.0 * x).expand(8, 20)  # 3x3 range up to 2x, but every interior centre lies mid-way
    assert not bool(depth_discontinuities(slanted)[0].any())
    small_step = vertical_step(8, 20, 10, 10.0, 11.5)  # 15 % gap, below min_rel_gap = 0.2
    assert not bool(depth_discontinuities(small_step)[0].any())
    assert flying_points(torch.full((8, 20), 10.7), small_step) == 0.0


def test_flying_points_ignore_invalid_neighbours():
    gt = vertical_step(5, 8, 4, 10.0, 20.0)
    gt[:, 4] = 0.0  # the background column next to the step is invalid
    mask, _, _ = depth_discontinuities(gt)
    # column 3 sees 10 m and an invalid column, column 5 an invalid column and 20 m: no gap anywhere
    assert not bool(mask.any())


def test_flying_points_on_sparse_ground_truth():
    gt = vertical_step(9, 24, 12, 5.0, 20.0)
    valid = torch.zeros(9, 24, dtype=torch.bool)
    valid[0::2] = True  # LiDAR-like: every other row
    pred = torch.full((9, 24), 12.0)  # in the band everywhere
    # valid centres of columns 11 and 12 on the 3 even interior rows still see both sides through the valid rows
    assert flying_points_counts(pred, torch.where(valid, gt, 0.0)) == (6, 6)
    assert flying_points_counts(pred, gt, valid) == (6, 6)


# ---------------------------------------------------------------------------------------------------------------
# bad inputs


def test_bad_inputs_raise():
    good = torch.ones(4, 5)
    K = torch.eye(3)
    with pytest.raises(ValueError, match="pred"):
        image_metrics(torch.ones(4, 6), good)
    with pytest.raises(TypeError, match="pred"):
        image_metrics(torch.ones(4, 5, dtype=torch.int64), good)
    with pytest.raises(TypeError, match="gt"):
        image_metrics(good, [[1.0]])
    with pytest.raises(ValueError, match="pred"):
        image_metrics(-good, good)
    with pytest.raises(TypeError, match="valid"):
        image_metrics(good, good, valid=torch.ones(4, 5))
    with pytest.raises(ValueError, match="valid"):
        image_metrics(good, good, valid=torch.zeros(4, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="pred"):
        image_metrics(torch.ones(2, 1, 4, 5), torch.ones(2, 1, 4, 5))  # a batch in the single-image function
    with pytest.raises(ValueError, match="K"):
        pointcloud_metrics(good, good, torch.eye(4), good > 0)
    with pytest.raises(ValueError, match="mask"):
        pointcloud_metrics(good, good, K, torch.zeros(4, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="mask"):
        pointcloud_metrics(good, good, K, torch.ones(5, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="depth"):
        edge_entropy(torch.zeros(1, 1, 8, 8))
    with pytest.raises(ValueError, match="depth"):
        edge_entropy(torch.ones(1, 3, 8, 8))
    with pytest.raises(ValueError, match="rel_margin"):
        flying_points(good, good, rel_margin=0.6)
    with pytest.raises(ValueError, match="gt"):
        edge_accuracy_completeness(good, torch.ones(5, 5))


def test_monodepth2_metrics_hand_worked():
    # gt 1 everywhere; ratios max(p/g, g/p) = 1.2, 1.5, 1.9, 2.0 -> below 1.25: 1, below 1.5625: 2, below 1.953: 3
    pred = torch.tensor([[1.2, 1.5], [1.9, 0.5]])
    gt = torch.ones(2, 2)
    metrics = image_metrics(pred, gt)
    assert metrics["Delta1"] == pytest.approx(0.25)
    assert metrics["Delta2"] == pytest.approx(0.50)
    assert metrics["Delta3"] == pytest.approx(0.75)
    assert metrics["SqRel"] == pytest.approx((0.2**2 + 0.5**2 + 0.9**2 + 0.5**2) / 4)
    logs = [math.log(1.2), math.log(1.5), math.log(1.9), math.log(0.5)]
    assert metrics["RMSElog"] == pytest.approx(math.sqrt(sum(v * v for v in logs) / 4))


def _monodepth2_compute_errors(gt: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    """Monodepth2's compute_errors written out from its definitions, in numpy (the independent reference)."""
    thresh = np.maximum(gt / pred, pred / gt)
    return {
        "AbsRel": 100.0 * np.mean(np.abs(gt - pred) / gt),
        "SqRel": np.mean((gt - pred) ** 2 / gt),
        "RMSE": np.sqrt(np.mean((gt - pred) ** 2)),
        "RMSElog": np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2)),
        "Delta1": np.mean(thresh < 1.25),
        "Delta2": np.mean(thresh < 1.25**2),
        "Delta3": np.mean(thresh < 1.25**3),
    }


def test_monodepth2_metrics_match_its_definitions_on_masked_random_depths():
    generator = np.random.default_rng(3)
    gt = generator.uniform(1.0, 80.0, size=(24, 40))
    pred = gt * np.exp(generator.normal(0.0, 0.3, size=gt.shape))
    valid = generator.random(gt.shape) > 0.3
    ours = image_metrics(torch.from_numpy(pred), torch.from_numpy(gt), torch.from_numpy(valid))
    reference = _monodepth2_compute_errors(gt[valid], pred[valid])
    for key, value in reference.items():
        assert ours[key] == pytest.approx(value, rel=1e-9), key
    # not degenerate: the accuracies lie strictly between 0 and 1 and increase with the threshold
    assert 0.0 < ours["Delta1"] < ours["Delta2"] < ours["Delta3"] < 1.0
