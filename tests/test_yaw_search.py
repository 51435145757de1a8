"""The photometric yaw search: it recovers a removed yaw, even at a flat depth, and the system applies it."""

from __future__ import annotations

import math

import pytest
import torch
from hydra.utils import instantiate

from mixdepth.config import compose_config
from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.losses.yaw_search import search_yaw, with_yaw_offset

pytestmark = pytest.mark.usefixtures("single_thread")


def test_yaw_offset_is_the_rotation_vector_about_y_and_keeps_the_translation():
    T = pose_vec_to_matrix(torch.tensor([[0.01, 0.02, -0.01]]), torch.tensor([[0.1, 0.0, -0.8]]))
    turned = with_yaw_offset(T, torch.tensor([0.03]))
    by_hand = pose_vec_to_matrix(torch.tensor([[0.0, 0.03, 0.0]]), torch.zeros(1, 3))[:, :3, :3] @ T[:, :3, :3]
    torch.testing.assert_close(turned[:, :3, :3], by_hand)
    torch.testing.assert_close(turned[:, :, 3], T[:, :, 3])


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


def test_search_names_bad_inputs():
    image, K, T = torch.rand(1, 3, 32, 64), torch.eye(3)[None], torch.eye(4)[None]
    with pytest.raises(ValueError, match="one shape"):
        search_yaw(image, torch.rand(1, 3, 32, 32), torch.ones(1, 1, 32, 64), K, T)
    with pytest.raises(ValueError, match="positive"):
        search_yaw(image, image, torch.zeros(1, 1, 32, 64), K, T)


TINY = ["encoder=convnext_atto", "data.height=64", "data.width=96", "data.batch_size=2", "data.train_samples=2"]


def test_system_applies_the_searched_yaw_and_still_trains_the_pose_network(tmp_path):
    cfg = compose_config("train", [*TINY, "mode=M", "system.yaw_search=true"], output_dir=tmp_path)
    system = instantiate(cfg.system)
    datamodule = instantiate(cfg.data.datamodule)
    datamodule.setup("fit")
    batch = next(iter(datamodule.train_dataloader()))
    losses = system.compute_losses(batch)
    assert 0 <= float(losses["stats/yaw_search_offset_deg"]) <= 3.0
    losses["loss"].backward()
    head = system.pose_net.head[-1].weight
    assert head.grad is not None and head.grad.abs().sum() > 0
    system.yaw_search = False
    assert "stats/yaw_search_offset_deg" not in system.compute_losses(batch)
