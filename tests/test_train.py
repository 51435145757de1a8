"""End-to-end training task: artifacts, TensorBoard images, checkpoint round trip, evaluation, bad input."""

from __future__ import annotations

import json

import pytest
import torch
from hydra.utils import instantiate
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from mixdepth.checkpoint import CheckpointError, load_system
from mixdepth.cli.eval import run_eval
from mixdepth.cli.provenance import code_version
from mixdepth.cli.train import train
from mixdepth.config import compose_config

TINY = ["debug=limit", "encoder=convnext_atto", "data.height=64", "data.width=96", "data.batch_size=2"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cfg = compose_config("train", [*TINY, "mode=MS"], output_dir=out)
    result = train(cfg)
    return out, result


def test_run_writes_checkpoints_metrics_and_config(tiny_run):
    out, result = tiny_run
    assert (out / "checkpoints" / "last.ckpt").is_file()
    assert (out / "checkpoints" / "best.ckpt").is_file()
    assert (out / "config.yaml").is_file()
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("AbsRel", "RMSE", "EdgeEntropy", "Chamfer", "F-Score", "IoU"):
        assert key in metrics and metrics[key] == metrics[key]  # present and not NaN
    assert result["metrics"]["AbsRel"] == pytest.approx(metrics["AbsRel"])
    # what produced the run: one provenance entry, the same in the checkpoint, the package's own git state
    entries = json.loads((out / "provenance.json").read_text())
    assert len(entries) == 1 and entries[0]["code"] == code_version()
    saved = torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert saved["mixdepth"]["provenance"] == entries[0]


def test_tensorboard_has_losses_and_images(tiny_run):
    out, _ = tiny_run
    event_files = list((out / "tensorboard").glob("events.out.tfevents.*"))
    assert event_files, f"no event files under {out / 'tensorboard'}"
    events = EventAccumulator(str(out / "tensorboard"), size_guidance={"images": 0, "scalars": 0})
    events.Reload()
    scalars = set(events.Tags()["scalars"])
    for tag in (
        "train/loss",
        "train/loss/mu",
        "train/loss/sigma",
        "train/loss/alpha",
        "train/loss/smooth",
        "val/AbsRel",
        "val/RMSE",
        "val/EdgeEntropy",
        "val/Delta1",
        # stability diagnostics of the mixture and the reachability of the matches
        "val/AbsRel_component1",
        "val/AbsRel_component2",
        "val/AbsRel_oracle",
        "val/OracleAgreement",
        "val/ComponentSplit",
        "train/stats/out_of_view",
    ):
        assert tag in scalars, f"{tag} missing from {sorted(scalars)}"
    assert any(tag.startswith("lr") for tag in scalars)
    images = set(events.Tags()["images"])
    for panel in ("input", "depth", "alpha", "component_difference"):
        assert f"val_0/{panel}" in images, f"{panel} image missing from {sorted(images)}"
    depth_image = events.Images("val_0/depth")[-1]
    assert depth_image.width == 96 and depth_image.height == 64


def test_checkpoint_round_trip_reproduces_predictions(tiny_run):
    out, _ = tiny_run
    system, config = load_system(out / "checkpoints" / "last.ckpt")
    again, _ = load_system(out / "checkpoints" / "last.ckpt")
    state = torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)["state_dict"]
    for key, value in system.state_dict().items():
        torch.testing.assert_close(value, state[key])
    image = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        torch.testing.assert_close(system(image), again(image))
    assert config["mode"]["name"] == "MS" and system.source_ids == ["-1", "1", "s"]


def test_eval_task_writes_metrics(tiny_run, tmp_path):
    out, _ = tiny_run
    cfg = compose_config(
        "eval",
        [f"ckpt_path={out / 'checkpoints' / 'best.ckpt'}", "data.test_samples=2", "data.num_workers=0"],
        output_dir=tmp_path,
    )
    result = run_eval(cfg)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["num_images"] == 2
    assert metrics["AbsRel"] == pytest.approx(result["metrics"]["AbsRel"])
    assert (tmp_path / "per_image.csv").read_text().count("\n") == 3


def test_wrong_checkpoints_are_rejected(tmp_path, tiny_run):
    with pytest.raises(CheckpointError, match="not found"):
        load_system(tmp_path / "missing.ckpt")
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {"weight": torch.zeros(1)}}, foreign)
    with pytest.raises(CheckpointError, match="not written by mixdepth"):
        load_system(foreign)
    garbage = tmp_path / "garbage.ckpt"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read"):
        load_system(garbage)
    out, _ = tiny_run
    with pytest.raises(CheckpointError, match="MixtureMethod model, expected BaselineMethod"):
        load_system(out / "checkpoints" / "last.ckpt", expected_method="BaselineMethod")
    # A checkpoint whose weights belong to another model than its config describes.
    tampered = torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    tampered["mixdepth"]["config"]["system"]["method"] = {"_target_": "mixdepth.methods.BaselineMethod"}
    path = tmp_path / "tampered.ckpt"
    torch.save(tampered, path)
    with pytest.raises(CheckpointError, match="does not match"):
        load_system(path)


def _batch(datamodule) -> dict:
    return next(iter(datamodule.train_dataloader()))


@pytest.mark.parametrize(
    "mode,decoder", [("M", "md2"), ("S", "md2"), ("MS", "md2"), ("M", "hrdepth"), ("S", "hrdepth"), ("MS", "hrdepth")]
)
def test_optimisation_steps_reduce_the_loss(mode, decoder, tmp_path):
    torch.manual_seed(0)
    cfg = compose_config("train", [*TINY, f"mode={mode}", f"decoder={decoder}", "data.train_samples=2"], tmp_path)
    system = instantiate(cfg.system)
    batch = _batch(instantiate(cfg.data.datamodule))
    optimizer = torch.optim.Adam(system.parameters(), lr=5e-4)
    losses = []
    for _ in range(8):
        loss = system.compute_losses(batch)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    assert min(losses[-3:]) < losses[0], losses


def test_nan_loss_stops_with_step_and_term(tmp_path):
    cfg = compose_config("train", [*TINY, "mode=S", "data.train_samples=2"], tmp_path)
    system = instantiate(cfg.system)
    batch = _batch(instantiate(cfg.data.datamodule))
    original = system.method.forward

    def poisoned(*args, **kwargs):
        terms = original(*args, **kwargs)
        terms["loss/sigma"] = torch.tensor(float("nan"))
        terms["loss"] = terms["loss"] + terms["loss/sigma"]
        return terms

    system.method.forward = poisoned
    with pytest.raises(FloatingPointError, match=r"step 0.*loss/sigma"):
        system.training_step(batch, 0)


def test_synthetic_ground_truth_warp_reproduces_target(tmp_path):
    """Renderer and geometry agree: warping a source with true depth and pose rebuilds the target."""
    from mixdepth.core.photometric import photometric_error
    from mixdepth.core.propagation import warp
    from mixdepth.data.synthetic import SyntheticDataset

    dataset = SyntheticDataset("val", 2, 96, 320, frame_ids=["1", "s"])
    for index in range(2):
        sample = dataset[index]
        target = sample["frames"]["0"][None]
        disp = 1.0 / sample["depth_gt"][None]
        K = sample["K"][None]
        for source, T in (("1", sample["poses_gt"]["1"]), ("s", sample["T_stereo"])):
            warped, valid = warp(sample["frames"][source][None], disp, K, T[None])
            error = photometric_error(warped, target)
            wrong, _ = warp(sample["frames"][source][None], disp * 0.7, K, T[None])
            wrong_error = photometric_error(wrong, target)
            median = error[valid].median()
            assert median < 0.03, f"sample {index} source {source}: median error {median:.4f}"
            assert wrong_error[valid].median() > 2 * median
