"""The photometric yaw search: it recovers a removed yaw, even at a flat depth (the system-level test is in
``test_pose_diagnostics.py``)."""

from __future__ import annotations

import math

import pytest
import torch

from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.losses.pose_refinement import refine_pose
from mixdepth.losses.yaw_search import search_yaw, with_yaw_offset

pytestmark = pytest.mark.usefixtures("single_thread")


def test_yaw_offset_is_the_rotation_vector_about_y_and_keeps_the_translation():
    T = pose_vec_to_matrix(torch.tensor([[0.01, 0.02, -0.01]]), torch.tensor([[0.1, 0.0, -0.8]]))
    turned = with_yaw_offset(T, torch.tensor([0.03]))
    by_hand = pose_vec_to_matrix(torch.tensor([[0.0, 0.03, 0.0]]), torch.zeros(1, 3))[:, :3, :3] @ T[:, :3, :3]
    torch.testing.assert_close(turned[:, :3, :3], by_hand)
    torch.testing.assert_close(turned[:, :, 3], T[:, :, 3])
    # A quarter turn of the identity, by hand: x goes to -z, z to x.
    quarter = with_yaw_offset(torch.eye(4)[None], torch.tensor([math.pi / 2]))[0, :3, :3]
    torch.testing.assert_close(quarter, torch.tensor([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))


@pytest.mark.parametrize("flat", [False, True])
def test_search_recovers_the_removed_yaw_of_synthetic_frames(flat):
    """The true pose with its yaw taken out: the search gives it back within half a degree, with the true depth and
    with a constant 15 m depth (the start of training, where the rotation has to be found)."""
    dataset = SyntheticDataset("val", 6, 64, 320, frame_ids=["1"], seed=42)
    for index in range(len(dataset)):
        sample = dataset[index]
        T = sample["poses_gt"]["1"][None]
        yaw = math.atan2(float(T[0, 0, 2]), float(T[0, 2, 2]))
        no_yaw = with_yaw_offset(T, torch.tensor([-yaw]))
        depth = torch.full_like(sample["depth_gt"], 15.0) if flat else sample["depth_gt"]
        frames = sample["frames"]
        offset = search_yaw(frames["1"][None], frames["0"][None], depth[None], sample["K"][None], no_yaw)
        assert abs(math.degrees(float(offset)) - math.degrees(yaw)) <= 0.5, (index, yaw, float(offset))


@pytest.mark.parametrize("fit", [search_yaw, refine_pose])
def test_photometric_pose_fits_name_bad_inputs(fit):
    image, K, T = torch.rand(1, 3, 32, 64), torch.eye(3)[None], torch.eye(4)[None]
    with pytest.raises(ValueError, match="one shape"):
        fit(image, torch.rand(1, 3, 32, 32), torch.ones(1, 1, 32, 64), K, T)
    with pytest.raises(ValueError, match="positive"):
        fit(image, image, torch.zeros(1, 1, 32, 64), K, T)
