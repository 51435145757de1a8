"""Direct image alignment of a pose: it recovers a perturbed true pose at the true depth, keeps the true pose, and the
system applies it to the temporal transforms the loss warps with."""

from __future__ import annotations

import math

import pytest
import torch

from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.core.pose_comparison import pose_errors
from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.losses import pose_refinement
from mixdepth.losses.pose_refinement import refine_pose, with_pose_correction

pytestmark = pytest.mark.usefixtures("single_thread")


def _perturbation(T: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """``(1, 6)``: about what a trained pose network gets wrong after the yaw search (section 32): 0.15 deg of pitch
    and roll, 0.09 deg of yaw, 4 % of the translation's length in each axis."""
    signs = torch.randint(0, 2, (3,), generator=generator).float() * 2 - 1
    rotation = torch.deg2rad(torch.tensor([0.15, 0.09, 0.15])) * signs
    translation = 0.04 * T[0, :3, 3].norm() * torch.randn(3, generator=generator)
    return torch.cat([rotation, translation])[None]


def test_correction_is_the_left_multiplied_rigid_transform_by_hand():
    T = pose_vec_to_matrix(torch.tensor([[0.01, -0.02, 0.005]]), torch.tensor([[0.1, 0.0, -0.7]]))
    shifted = with_pose_correction(T, torch.tensor([[0.0, 0.0, 0.0, 0.05, -0.02, 0.3]]))
    torch.testing.assert_close(shifted[:, :3, :3], T[:, :3, :3])
    torch.testing.assert_close(shifted[0, :3, 3], T[0, :3, 3] + torch.tensor([0.05, -0.02, 0.3]))
    # A quarter turn about y, by hand: x goes to -z, z to x, for the rotation and the translation alike.
    turned = with_pose_correction(T, torch.tensor([[0.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0]]))
    quarter = torch.tensor([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    torch.testing.assert_close(turned[0, :3, :3], quarter @ T[0, :3, :3])
    torch.testing.assert_close(turned[0, :3, 3], quarter @ T[0, :3, 3])


def _recovered(depth_of, iterations: int = 5):
    """Mean pose errors before and after refining a perturbed true pose, over six synthetic frames and both
    neighbours, at the depth ``depth_of(sample)``."""
    generator = torch.Generator().manual_seed(0)
    dataset = SyntheticDataset("val", 3, 64, 320, frame_ids=["-1", "1"], seed=42)
    before, after = [], []
    for index in range(len(dataset)):
        sample = dataset[index]
        for fid in ("-1", "1"):
            T = sample["poses_gt"][fid][None].float()
            noisy = with_pose_correction(T, _perturbation(T, generator))
            frames = sample["frames"]
            correction = refine_pose(
                frames[fid][None], frames["0"][None], depth_of(sample)[None], sample["K"][None], noisy, iterations
            )
            before.append(pose_errors({fid: noisy}, {fid: T}))
            after.append(pose_errors({fid: with_pose_correction(noisy, correction)}, {fid: T}))

    def mean(rows, key):
        values = [row[key] if key != "length" else (row["stats/pose_translation_ratio"] - 1).abs() for row in rows]
        return float(torch.stack(values).mean())

    keys = ("stats/pose_rotation_error_deg", "stats/pose_translation_angle_deg", "length")
    return {key: (mean(before, key), mean(after, key)) for key in keys}


def test_refinement_recovers_a_perturbed_true_pose_at_the_true_depth():
    errors = _recovered(lambda sample: sample["depth_gt"])
    rotation, direction, length = (errors[key] for key in errors)
    assert rotation[0] > 0.15 and rotation[1] < 0.4 * rotation[0], rotation
    assert direction[1] < 0.5 * direction[0], direction
    assert length[1] < 0.5 * length[0], length


def test_refinement_keeps_the_true_pose():
    dataset = SyntheticDataset("val", 2, 64, 320, frame_ids=["1"], seed=42)
    for index in range(len(dataset)):
        sample = dataset[index]
        frames = sample["frames"]
        T = sample["poses_gt"]["1"][None].float()
        correction = refine_pose(frames["1"][None], frames["0"][None], sample["depth_gt"][None], sample["K"][None], T)
        assert math.degrees(float(correction[0, :3].norm())) < 0.03, correction
        assert float(correction[0, 3:].norm()) < 0.01 * float(T[0, :3, 3].norm()), correction


def test_a_correction_past_the_bound_is_refused(monkeypatch):
    sample = SyntheticDataset("val", 1, 64, 320, frame_ids=["1"], seed=42)[0]
    frames = sample["frames"]
    T = sample["poses_gt"]["1"][None].float()
    noisy = with_pose_correction(T, _perturbation(T, torch.Generator().manual_seed(1)))
    args = (frames["1"][None], frames["0"][None], sample["depth_gt"][None], sample["K"][None], noisy)
    assert float(refine_pose(*args).abs().sum()) > 0
    monkeypatch.setattr(pose_refinement, "MAX_ROTATION_DEG", 1e-6)
    assert float(refine_pose(*args).abs().sum()) == 0


def test_refinement_names_bad_inputs():
    """(The image and depth checks it shares with the yaw search are tested in ``test_yaw_search.py``.)"""
    image, K, T = torch.rand(1, 3, 32, 64), torch.eye(3)[None], torch.eye(4)[None]
    with pytest.raises(ValueError, match="iterations"):
        refine_pose(image, image, torch.ones(1, 1, 32, 64), K, T, iterations=0)
    with pytest.raises(ValueError, match=r"correction must be \(B, 6\)"):
        with_pose_correction(T, torch.zeros(1, 3))


def test_the_system_refines_the_temporal_transforms_the_loss_warps_with(monkeypatch):
    """Mode MS with the depth set to the truth and the pose network's transforms replaced by perturbed true ones:
    ``loss_transforms`` brings them closer to the truth, leaves the stereo extrinsics alone and logs what it did."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate
    from torch.utils.data import default_collate

    from mixdepth.config import compose_config

    overrides = ["experiment=synthetic_repro", "model=mixture", "mode=MS", "system.pose_refinement=5"]
    system = instantiate(compose_config("train", overrides).system)
    with pytest.raises(InstantiationException, match="pose_refinement must be a non-negative integer"):
        instantiate(compose_config("train", [*overrides[:-1], "system.pose_refinement=-1"]).system)
    sample = SyntheticDataset("val", 1, 64, 320, frame_ids=["-1", "1", "s"], seed=42)[0]
    batch = default_collate([sample])
    generator = torch.Generator().manual_seed(2)
    truth = {fid: batch["poses_gt"][fid].float() for fid in ("-1", "1")}
    perturbed = {fid: with_pose_correction(T, _perturbation(T, generator)) for fid, T in truth.items()}
    monkeypatch.setattr(system, "source_transforms", lambda _: {**perturbed, "s": batch["T_stereo"]})
    monkeypatch.setattr(system.method, "predict", lambda *args, **kwargs: {"depth": batch["depth_gt"]})
    outputs = system.depth_net(batch["inputs"]["0"])
    transforms, stats = system.loss_transforms(batch, outputs)
    assert transforms["s"] is batch["T_stereo"]
    before = pose_errors(perturbed, truth)["stats/pose_rotation_error_deg"]
    after = pose_errors({fid: transforms[fid] for fid in truth}, truth)["stats/pose_rotation_error_deg"]
    assert after < 0.5 * before, (before, after)
    assert float(stats["stats/pose_refinement_deg"]) > 0.05 and "stats/yaw_search_offset_deg" not in stats
