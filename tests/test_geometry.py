"""Tests for mixdepth.core.geometry: hand-worked poses, round trips and the analytic position derivative."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from mixdepth.core.geometry import (
    backproject,
    invert_transform,
    pixel_derivative_wrt_disparity,
    pose_vec_to_matrix,
    project,
    project_disparity,
    reprojection_terms,
)

HEIGHT, WIDTH = 6, 8


pytestmark = pytest.mark.usefixtures("single_thread")


def _intrinsics(batch: int = 1, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    K = torch.tensor([[30.0, 0.0, 3.7], [0.0, 28.0, 2.4], [0.0, 0.0, 1.0]], dtype=dtype)
    return K.expand(batch, 3, 3).clone()


def _pixel_grid(height: int, width: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    v, u = torch.meshgrid(torch.arange(height, dtype=dtype), torch.arange(width, dtype=dtype), indexing="ij")
    return torch.stack([u, v])[None]  # (1, 2, H, W)


def _random_pose(batch: int, seed: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    axisangle = 0.1 * torch.randn(batch, 3, generator=generator, dtype=dtype)
    translation = 0.3 * torch.randn(batch, 3, generator=generator, dtype=dtype)
    return pose_vec_to_matrix(axisangle, translation)


def test_pose_vec_to_matrix_matches_scipy_rotation():
    generator = torch.Generator().manual_seed(0)
    axisangle = torch.randn(4, 3, generator=generator, dtype=torch.float64)
    translation = torch.randn(4, 3, generator=generator, dtype=torch.float64)
    T = pose_vec_to_matrix(axisangle, translation)
    assert T.shape == (4, 4, 4)
    expected_rotation = Rotation.from_rotvec(axisangle.numpy()).as_matrix()
    np.testing.assert_allclose(T[:, :3, :3].numpy(), expected_rotation, atol=1e-12)
    np.testing.assert_allclose(T[:, :3, 3].numpy(), translation.numpy(), atol=0)
    np.testing.assert_array_equal(T[:, 3].numpy(), np.tile([0.0, 0.0, 0.0, 1.0], (4, 1)))


def test_pose_vec_to_matrix_quarter_turn_by_hand():
    # A quarter turn about +y maps +x to -z and +z to +x (right-handed rotation).
    T = pose_vec_to_matrix(torch.tensor([[0.0, np.pi / 2, 0.0]]), torch.tensor([[1.0, 2.0, 3.0]]))
    point = torch.tensor([1.0, 0.0, 0.0, 1.0])
    torch.testing.assert_close(T[0] @ point, torch.tensor([1.0, 2.0, 2.0, 1.0]), atol=1e-6, rtol=0)


def test_pose_vec_to_matrix_invert_is_inverse():
    generator = torch.Generator().manual_seed(1)
    axisangle = 0.5 * torch.randn(3, 3, generator=generator, dtype=torch.float64)
    translation = torch.randn(3, 3, generator=generator, dtype=torch.float64)
    T = pose_vec_to_matrix(axisangle, translation)
    T_inv = pose_vec_to_matrix(axisangle, translation, invert=True)
    eye = torch.eye(4, dtype=torch.float64).expand(3, 4, 4)
    torch.testing.assert_close(T @ T_inv, eye, atol=1e-12, rtol=0)
    torch.testing.assert_close(T_inv, torch.linalg.inv(T), atol=1e-12, rtol=0)
    torch.testing.assert_close(invert_transform(T), torch.linalg.inv(T), atol=1e-12, rtol=0)


def test_pose_vec_to_matrix_rejects_bad_shapes():
    with pytest.raises(ValueError, match="axisangle"):
        pose_vec_to_matrix(torch.zeros(3), torch.zeros(3))
    with pytest.raises(ValueError, match="translation"):
        pose_vec_to_matrix(torch.zeros(2, 3), torch.zeros(1, 3))


def test_backproject_project_round_trip():
    generator = torch.Generator().manual_seed(2)
    depth = 1.0 + 9.0 * torch.rand(2, 1, HEIGHT, WIDTH, generator=generator, dtype=torch.float64)
    K = _intrinsics(2)
    points = backproject(depth, K)
    torch.testing.assert_close(points[:, 2:3], depth, atol=1e-12, rtol=0)
    # Hand value for one pixel: X = depth * (u - cx) / fx.
    u, v = 5, 3
    expected_x = depth[0, 0, v, u] * (u - 3.7) / 30.0
    torch.testing.assert_close(points[0, 0, v, u], expected_x, atol=1e-12, rtol=0)
    uv, z = project(points, K)
    torch.testing.assert_close(uv, _pixel_grid(HEIGHT, WIDTH).expand(2, -1, -1, -1), atol=1e-10, rtol=0)
    torch.testing.assert_close(z, depth, atol=1e-12, rtol=0)


def test_identity_pose_reproduces_pixel_positions():
    K = _intrinsics(1)
    T = torch.eye(4, dtype=torch.float64)[None]
    r, t_prime = reprojection_terms(K, K, T, HEIGHT, WIDTH)
    torch.testing.assert_close(t_prime, torch.zeros(1, 3, 1, 1, dtype=torch.float64))
    disparity = torch.rand(1, 1, HEIGHT, WIDTH, dtype=torch.float64) + 0.1
    uv, q = project_disparity(disparity, r, t_prime)
    torch.testing.assert_close(uv, _pixel_grid(HEIGHT, WIDTH), atol=1e-12, rtol=0)
    torch.testing.assert_close(q[:, 2:3], torch.ones_like(disparity), atol=1e-12, rtol=0)


def test_stereo_translation_shifts_by_focal_times_baseline_times_disparity():
    baseline = 0.54
    K = _intrinsics(1)
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, 0, 3] = -baseline  # source camera sits at +baseline along x (the right camera)
    r, t_prime = reprojection_terms(K, K, T, HEIGHT, WIDTH)
    disparity = torch.rand(1, 1, HEIGHT, WIDTH, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    uv, _ = project_disparity(disparity, r, t_prime)
    grid = _pixel_grid(HEIGHT, WIDTH)
    torch.testing.assert_close(uv[:, 0:1], grid[:, 0:1] - 30.0 * baseline * disparity, atol=1e-12, rtol=0)
    torch.testing.assert_close(uv[:, 1:2], grid[:, 1:2], atol=1e-12, rtol=0)
    # The derivative is then constant: du/dd = -fx b, dv/dd = 0.
    _, q = project_disparity(disparity, r, t_prime)
    derivative = pixel_derivative_wrt_disparity(q, t_prime)
    torch.testing.assert_close(derivative[:, 0], torch.full_like(derivative[:, 0], -30.0 * baseline))
    torch.testing.assert_close(derivative[:, 1], torch.zeros_like(derivative[:, 1]))


def test_project_disparity_matches_backproject_transform_project():
    # Independent route: lift with depth = 1/d, move into the source frame, project.
    batch = 3
    K = _intrinsics(batch)
    T = _random_pose(batch, seed=4)
    generator = torch.Generator().manual_seed(5)
    disparity = 0.1 + 0.4 * torch.rand(batch, 1, HEIGHT, WIDTH, generator=generator, dtype=torch.float64)
    points = backproject(1.0 / disparity, K).flatten(2)
    moved = (T[:, :3, :3] @ points + T[:, :3, 3:]).view(batch, 3, HEIGHT, WIDTH)
    expected_uv, expected_z = project(moved, K)
    r, t_prime = reprojection_terms(K, K, T, HEIGHT, WIDTH)
    uv, q = project_disparity(disparity, r, t_prime)
    assert (expected_z > 0).all()
    torch.testing.assert_close(uv, expected_uv, atol=1e-10, rtol=0)
    # q is the source-frame point scaled by the disparity, so q_z = d * z_src.
    torch.testing.assert_close(q[:, 2:3], disparity * expected_z, atol=1e-12, rtol=0)


def test_reprojection_terms_with_different_intrinsics():
    # A pure rotation with different source intrinsics, compared with K_s R K_t^-1 p done by hand in numpy.
    K_t = _intrinsics(1)
    K_s = torch.tensor([[[25.0, 0.0, 4.1], [0.0, 26.0, 2.9], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    T = pose_vec_to_matrix(torch.tensor([[0.05, -0.02, 0.03]], dtype=torch.float64), torch.zeros(1, 3).double())
    r, t_prime = reprojection_terms(K_t, K_s, T, HEIGHT, WIDTH)
    u, v = 6.0, 2.0
    expected = K_s[0].numpy() @ T[0, :3, :3].numpy() @ np.linalg.inv(K_t[0].numpy()) @ np.array([u, v, 1.0])
    np.testing.assert_allclose(r[0, :, 2, 6].numpy(), expected, atol=1e-12)
    np.testing.assert_allclose(t_prime.flatten().numpy(), 0.0)


@pytest.mark.parametrize("seed", [6, 7])
def test_pixel_derivative_matches_central_differences(seed):
    batch = 2
    K = _intrinsics(batch)
    generator = torch.Generator().manual_seed(seed)
    axisangle = 0.1 * torch.randn(batch, 3, generator=generator, dtype=torch.float64)
    translation = torch.randn(batch, 3, generator=generator, dtype=torch.float64)  # strong t_z: nonlinear in d
    T = pose_vec_to_matrix(axisangle, translation)
    r, t_prime = reprojection_terms(K, K, T, HEIGHT, WIDTH)
    disparity = 0.05 + 0.2 * torch.rand(batch, 1, HEIGHT, WIDTH, generator=generator, dtype=torch.float64)
    _, q = project_disparity(disparity, r, t_prime)
    assert (q[:, 2] > 0.1).all(), "test setup: points must stay in front of the source camera"
    step = 1e-6
    uv_plus, _ = project_disparity(disparity + step, r, t_prime)
    uv_minus, _ = project_disparity(disparity - step, r, t_prime)
    numeric = (uv_plus - uv_minus) / (2 * step)
    analytic = pixel_derivative_wrt_disparity(q, t_prime)
    torch.testing.assert_close(analytic, numeric, atol=1e-6, rtol=1e-6)


def test_project_disparity_behind_camera_gives_finite_positions():
    K = _intrinsics(1)
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, 2, 3] = -5.0  # source camera 5 m in front of the target: near points end up behind it
    r, t_prime = reprojection_terms(K, K, T, HEIGHT, WIDTH)
    disparity = torch.full((1, 1, HEIGHT, WIDTH), 1.0, dtype=torch.float64)
    uv, q = project_disparity(disparity, r, t_prime)
    assert (q[:, 2] < 0).all()
    assert torch.isfinite(uv).all()
    assert torch.isfinite(pixel_derivative_wrt_disparity(q, t_prime)).all()


def test_geometry_rejects_bad_shapes():
    K = _intrinsics(1)
    with pytest.raises(ValueError, match="depth"):
        backproject(torch.ones(1, 2, HEIGHT, WIDTH, dtype=torch.float64), K)
    with pytest.raises(ValueError, match="K"):
        backproject(torch.ones(1, 1, HEIGHT, WIDTH, dtype=torch.float64), K[0])
    with pytest.raises(ValueError, match="points"):
        project(torch.ones(1, 2, HEIGHT, WIDTH, dtype=torch.float64), K)
    with pytest.raises(ValueError, match="T_src_from_tgt"):
        reprojection_terms(K, K, torch.eye(3, dtype=torch.float64)[None], HEIGHT, WIDTH)
    with pytest.raises(ValueError, match="K"):
        reprojection_terms(K.expand(2, 3, 3), K, torch.eye(4, dtype=torch.float64)[None], HEIGHT, WIDTH)
