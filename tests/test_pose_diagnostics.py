"""Monocular diagnostics: pose errors against the ground truth, the oracle pose, the depth-relative pose scale."""

from __future__ import annotations

import math

import pytest
import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate

from mixdepth.config import compose_config
from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.core.pose_comparison import pose_errors, with_true_part
from mixdepth.networks.pose import PoseNet, relative_translation_scale
from mixdepth.system import DepthSystem

pytestmark = pytest.mark.usefixtures("single_thread")


def test_pose_errors_by_hand():
    truth = {"1": pose_vec_to_matrix(torch.tensor([[0.0, 0.0, 0.0]]), torch.tensor([[0.0, 0.0, 1.0]]))}
    # 3 degrees of yaw too many, translation at 45 degrees and twice as long
    yaw = math.radians(3.0)
    predicted = {
        "1": pose_vec_to_matrix(torch.tensor([[0.0, yaw, 0.0]]), torch.tensor([[math.sqrt(2), 0.0, math.sqrt(2)]])),
        "s": torch.eye(4)[None],  # the stereo partner is never compared
    }
    errors = pose_errors(predicted, truth)
    assert errors["stats/pose_rotation_error_deg"].item() == pytest.approx(3.0, abs=1e-3)
    assert errors["stats/pose_translation_angle_deg"].item() == pytest.approx(45.0, abs=1e-3)
    assert errors["stats/pose_translation_ratio"].item() == pytest.approx(2.0, rel=1e-5)
    assert pose_errors({"s": torch.eye(4)[None]}, truth) == {}


TINY = ["encoder=convnext_atto", "data.height=64", "data.width=96", "data.batch_size=2", "data.train_samples=2"]


def _batch(cfg):
    datamodule = instantiate(cfg.data.datamodule)
    datamodule.setup("fit")
    return next(iter(datamodule.train_dataloader()))


def _mode_m_system_and_batch(tmp_path, *overrides: str):
    cfg = compose_config("train", [*TINY, "mode=M", *overrides], output_dir=tmp_path)
    return instantiate(cfg.system), _batch(cfg)


def test_oracle_pose_uses_the_ground_truth_and_the_network_is_compared_with_it(tmp_path):
    system, batch = _mode_m_system_and_batch(tmp_path, "system.oracle_pose=true")
    transforms = system.source_transforms(batch)
    for source in ("-1", "1"):
        torch.testing.assert_close(transforms[source], batch["poses_gt"][source])
    system.oracle_pose = False
    losses = system.compute_losses(batch)
    assert 0 <= losses["stats/pose_rotation_error_deg"] < 180
    assert losses["stats/pose_translation_ratio"] > 0  # a fresh pose net: tiny, but measured
    del batch["poses_gt"]
    system.oracle_pose = True
    with pytest.raises(KeyError, match="oracle_pose"):
        system.source_transforms(batch)


def test_partial_oracles_take_exactly_their_part_from_the_truth():
    predicted = pose_vec_to_matrix(torch.tensor([[0.0, 0.02, 0.0]]), torch.tensor([[0.3, 0.0, 0.4]]))
    truth = pose_vec_to_matrix(torch.tensor([[0.01, -0.03, 0.0]]), torch.tensor([[0.0, 0.0, -1.5]]))
    rotation = with_true_part(predicted, truth, "rotation")
    torch.testing.assert_close(rotation[:, :3, :3], truth[:, :3, :3])
    torch.testing.assert_close(rotation[:, :3, 3], predicted[:, :3, 3])
    translation = with_true_part(predicted, truth, "translation")
    torch.testing.assert_close(translation[:, :3, :3], predicted[:, :3, :3])
    torch.testing.assert_close(translation[:, :3, 3], truth[:, :3, 3])
    # speed: the predicted direction (0.6, 0, 0.8) at the true length 1.5
    speed = with_true_part(predicted, truth, "speed")
    torch.testing.assert_close(speed[:, :3, 3], torch.tensor([[0.9, 0.0, 1.2]]))
    torch.testing.assert_close(speed[:, :3, :3], predicted[:, :3, :3])
    torch.testing.assert_close(speed[:, 3], predicted[:, 3])
    with pytest.raises(ValueError, match="part must be"):
        with_true_part(predicted, truth, "scale")


def test_speed_oracle_trains_the_pose_network_and_bad_choices_are_named(tmp_path):
    system, batch = _mode_m_system_and_batch(tmp_path, "system.oracle_pose=speed")
    transforms = system.source_transforms(batch)
    for source in ("-1", "1"):
        torch.testing.assert_close(
            transforms[source][:, :3, 3].norm(dim=-1), batch["poses_gt"][source][:, :3, 3].norm(dim=-1)
        )
    losses = system.compute_losses(batch)
    assert "stats/pose_rotation_error_deg" in losses  # the network is still measured against the truth
    losses["loss"].backward()
    head = system.pose_net.head[-1].weight
    assert head.grad is not None and head.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="oracle_pose must be one of"):
        DepthSystem(
            system.depth_net.encoder,
            system.depth_net.decoder,
            system.method,
            pose_net=system.pose_net,
            oracle_pose="yaw",
        )


def test_system_applies_the_searched_yaw_and_still_trains_the_pose_network(tmp_path):
    system, batch = _mode_m_system_and_batch(tmp_path, "system.yaw_search=true")
    losses = system.compute_losses(batch)
    assert 0 <= float(losses["stats/yaw_search_offset_deg"]) <= 3.0
    losses["loss"].backward()
    head = system.pose_net.head[-1].weight
    assert head.grad is not None and head.grad.abs().sum() > 0
    system.yaw_search = False
    assert "stats/yaw_search_offset_deg" not in system.compute_losses(batch)


def test_translation_scale_follows_the_depth_start(tmp_path):
    cfg = compose_config("train", [*TINY, "mode=M", "mode.pose_net.translation_scale=null"], output_dir=tmp_path)
    system = instantiate(cfg.system)
    # synthetic depth range [3, 75]: training starts at 15 m, a unit raw translation is 5 % of it
    assert system.pose_net.translation_scale == pytest.approx(relative_translation_scale(15.0)) == 0.75
    with pytest.raises(RuntimeError, match="translation_scale"):
        PoseNet(translation_scale=None)(torch.rand(1, 3, 64, 64), torch.rand(1, 3, 64, 64))


def test_pose_learning_rate_scale(tmp_path):
    cfg = compose_config("train", [*TINY, "mode=M", "system.pose_lr_scale=10", "optimizer.lr=2e-4"], tmp_path)
    system = instantiate(cfg.system)
    optimizer = system.configure_optimizers()["optimizer"]
    depth_group, pose_group = optimizer.param_groups
    assert depth_group["lr"] == pytest.approx(2e-4) and pose_group["lr"] == pytest.approx(2e-3)
    assert {id(p) for p in pose_group["params"]} == {id(p) for p in system.pose_net.parameters()}
    assert len(depth_group["params"]) + len(pose_group["params"]) == len(list(system.parameters()))


def test_depth_frozen_steps_train_only_the_pose_network(tmp_path):
    import lightning as L

    cfg = compose_config("train", [*TINY, "mode=M", "system.depth_frozen_steps=2"], tmp_path)
    system = instantiate(cfg.system)
    depth_before = [p.detach().clone() for p in system.depth_net.parameters()]
    pose_before = [p.detach().clone() for p in system.pose_net.parameters()]
    datamodule = instantiate(cfg.data.datamodule)
    trainer = L.Trainer(max_steps=2, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        limit_val_batches=0, accelerator="cpu")  # fmt: skip
    trainer.fit(system, datamodule=datamodule)
    assert all(torch.equal(a, b) for a, b in zip(depth_before, system.depth_net.parameters(), strict=True))
    assert any(not torch.equal(a, b) for a, b in zip(pose_before, system.pose_net.parameters(), strict=True))
    # after the frozen steps the depth network trains again
    trainer = L.Trainer(max_steps=3, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        limit_val_batches=0, accelerator="cpu")  # fmt: skip
    system.depth_frozen_steps = 0
    trainer.fit(system, datamodule=datamodule)
    assert any(not torch.equal(a, b) for a, b in zip(depth_before, system.depth_net.parameters(), strict=True))


def test_released_rule_schedule_switches_the_mixture_rule_at_the_step(tmp_path):
    cfg = compose_config("train", [*TINY, "mode=M", "model=mixture", "system.released_rule_steps=3"], tmp_path)
    system = instantiate(cfg.system)
    configured = (system.method.selection, system.method.gate)
    assert configured == ("cdf", "w")  # the paper's rule is the configured one
    for step, expected in ((0, ("posterior", "alpha")), (2, ("posterior", "alpha")), (3, configured), (9, configured)):
        system.apply_schedules(step)
        assert (system.method.selection, system.method.gate) == expected, step
    system.apply_schedules(1)  # a resumed run before the switch goes back to the released rule
    assert (system.method.selection, system.method.gate) == ("posterior", "alpha")
    # the loss follows the rule: at a released-rule step it equals a method configured that way
    batch = _batch(cfg)
    torch.manual_seed(0)
    scheduled = system.compute_losses(batch)["loss"]
    system.released_rule_steps = 0
    system.method.selection, system.method.gate = "posterior", "alpha"
    torch.manual_seed(0)
    assert torch.allclose(system.compute_losses(batch)["loss"], scheduled)
    system.method.selection, system.method.gate = configured
    torch.manual_seed(0)
    assert not torch.allclose(system.compute_losses(batch)["loss"], scheduled)


def test_released_rule_schedule_needs_the_mixture(tmp_path):
    cfg = compose_config("train", [*TINY, "mode=M", "model=baseline", "system.released_rule_steps=3"], tmp_path)
    with pytest.raises(InstantiationException, match="model=mixture"):
        instantiate(cfg.system)


@pytest.mark.parametrize("key", ["depth_frozen_steps", "released_rule_steps"])
@pytest.mark.parametrize("bad", ["true", "-1", "2.5"])
def test_step_counts_refuse_what_is_not_a_count(tmp_path, key, bad):
    """A step count that is a bool (YAML's ``true``), negative or fractional is refused, naming its key."""
    cfg = compose_config("train", [*TINY, "mode=M", "model=mixture", f"system.{key}={bad}"], tmp_path)
    with pytest.raises(InstantiationException, match=f"{key} must be a non-negative integer"):
        instantiate(cfg.system)
