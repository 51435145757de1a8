"""Every option of every config group composes and instantiates; bad options fail with clear messages."""

from __future__ import annotations

import json
from pathlib import Path

import lightning as L
import pytest
import torch
from hydra.errors import ConfigCompositionException, InstantiationException, MissingConfigException
from hydra.utils import instantiate
from omegaconf import OmegaConf

from mixdepth.config import CONFIG_DIR, check_config, compose_config
from mixdepth.core.distribution import VarianceModel
from mixdepth.methods import BaselineMethod, MixtureMethod
from mixdepth.system import DepthSystem


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


# Small encoder and input so that building a whole system stays cheap.
SMALL = ["encoder=convnext_atto", "data.height=64", "data.width=96"]


def test_groups_have_the_documented_options():
    assert set(options("model")) == {"mixture", "baseline"}
    assert set(options("decoder")) == {"md2", "hrdepth"}
    assert set(options("mode")) == {"M", "S", "MS"}
    assert set(options("variance")) == {"per_pixel", "const1", "const2", "const_color"}
    assert {"convnext_base", "convnext_tiny", "convnext_atto", "resnet18", "resnet50"} <= set(options("encoder"))
    assert {"cpu", "gpu", "ddp"} <= set(options("trainer"))
    assert {"fdr", "limit", "overfit", "profiler"} <= set(options("debug"))
    assert set(options("recipe")) == {"sharp", "sharp_baseline"}


def test_paper_defaults(tmp_path):
    cfg = compose_config("train", [], output_dir=tmp_path)
    assert cfg.encoder.name == "convnext_base"
    assert (cfg.data.height, cfg.data.width, cfg.data.batch_size) == (192, 640, 8)
    assert cfg.trainer.max_epochs == 30
    assert cfg.optimizer.lr == pytest.approx(1e-4)
    assert (cfg.scheduler.step_size, cfg.scheduler.gamma) == (15, 0.1)
    assert cfg.model.alpha_weight == pytest.approx(0.1) and cfg.model.smoothness_weight == pytest.approx(1e-3)


@pytest.mark.parametrize("name", options("encoder"))
def test_encoder_options_instantiate(name, tmp_path):
    cfg = compose_config("train", [f"encoder={name}"], output_dir=tmp_path)
    encoder = instantiate(cfg.encoder)
    assert len(encoder.channels) in (4, 5) and encoder.reductions[-1] == 32


@pytest.mark.parametrize("variance", options("variance"))
def test_variance_options_instantiate(variance, tmp_path):
    cfg = compose_config("train", [f"variance={variance}"], output_dir=tmp_path)
    method = instantiate(cfg.model)
    assert isinstance(method, MixtureMethod) and isinstance(method.variance, VarianceModel)
    assert method.variance.variant == variance


@pytest.mark.parametrize("model", options("model"))
@pytest.mark.parametrize("mode", options("mode"))
@pytest.mark.parametrize("decoder", options("decoder"))
def test_system_instantiates_for_every_model_mode_decoder(model, mode, decoder, tmp_path):
    cfg = compose_config("train", [*SMALL, f"model={model}", f"mode={mode}", f"decoder={decoder}"], tmp_path)
    system = instantiate(cfg.system)
    assert isinstance(system, DepthSystem)
    assert isinstance(system.method, MixtureMethod if model == "mixture" else BaselineMethod)
    assert (system.pose_net is None) == (mode == "S")
    outputs = system.depth_net(torch.rand(1, 3, 64, 96))
    assert [o.shape[1] for o in outputs] == [system.method.out_channels] * 4


@pytest.mark.parametrize("trainer", options("trainer"))
def test_trainer_options_compose(trainer, tmp_path):
    cfg = compose_config("train", [f"trainer={trainer}"], output_dir=tmp_path)
    assert cfg.trainer._target_ == "lightning.pytorch.Trainer"
    if trainer in ("cpu", "base"):
        instantiated = instantiate(cfg.trainer, logger=False, enable_checkpointing=False)
        assert instantiated.max_epochs == 30
    else:
        # No GPU here: check the trainer instantiates once pointed at the CPU with the same other settings.
        overrides = {"accelerator": "cpu", "devices": 1, "strategy": "auto", "sync_batchnorm": False}
        instantiated = instantiate(cfg.trainer, **overrides, logger=False, enable_checkpointing=False)
        assert cfg.trainer.accelerator == "gpu"
        assert instantiated.max_epochs == 30
    if trainer == "ddp":
        assert cfg.trainer.strategy == "ddp"


@pytest.mark.parametrize("debug", options("debug"))
def test_debug_options_compose(debug, tmp_path):
    cfg = compose_config("train", [f"debug={debug}"], output_dir=tmp_path)
    instantiate(cfg.trainer, logger=False, enable_checkpointing=False)


@pytest.mark.parametrize("experiment", options("experiment"))
def test_experiment_options_compose_and_instantiate(experiment, tmp_path):
    cfg = compose_config("train", [f"experiment={experiment}"], output_dir=tmp_path)
    check_config(cfg)
    assert isinstance(instantiate(cfg.model), (MixtureMethod, BaselineMethod))
    if cfg.data.datamodule.train._target_.endswith("SyntheticDataset"):
        # Real datasets need their files on disk; their loaders are tested on generated trees elsewhere.
        datamodule = instantiate(cfg.data.datamodule)
        assert datamodule.batch_size == cfg.data.batch_size


def _tiny_data_root(data: str, root):
    """A tiny on-disk tree in the real format of each dataset config (None for the built-in synthetic data)."""
    import data_trees

    if data == "synthetic":
        return None
    if data in ("kitti", "kitti_benchmark"):
        from mixdepth.data.kitti_benchmark import build_benchmark_list

        tree = data_trees.write_kitti_tree(root, frames=range(4), gt_frames=(1, 2))
        eigen, benchmark = root / "splits/eigen/test_files.txt", root / "splits/eigen_benchmark/test_files.txt"
        build_benchmark_list(eigen, root / "data_depth_annotated", benchmark)
        return tree.root
    if data == "vkitti2":
        data_trees.write_vkitti2_tree(root, scenes=("Scene01", "Scene02", "Scene06", "Scene18", "Scene20"), frames=3)
        return root
    if data == "nyu":
        pytest.importorskip("h5py")
        data_trees.write_nyu_labeled(root, count=3, train=(1,), test=(2, 3))
        data_trees.write_nyu_frames(root / "nyudepthv2")
        return root
    if data == "folder":
        return data_trees.write_folder_tree(root).root
    if data == "folder_nogt":
        return data_trees.write_folder_tree(root, with_depth=False).root
    raise AssertionError(f"no tiny tree for data={data}: add one to this test")


@pytest.mark.parametrize("data", options("data"))
def test_data_options_instantiate(data, tmp_path):
    """Every data config follows the contract the training/eval code relies on and builds on a tiny tree."""
    assert {"synthetic", "kitti", "kitti_benchmark", "vkitti2", "nyu", "folder"} <= set(options("data"))
    root = _tiny_data_root(data, tmp_path / "data")
    overrides = [f"data={data}", *SMALL, "data.num_workers=0"] + ([f"data.root={root}"] if root else [])
    cfg = compose_config("train", overrides, output_dir=tmp_path)
    for key in ("height", "width", "batch_size", "num_workers", "eval_min_depth", "eval_max_depth"):
        assert key in cfg.data, f"data={data} lacks {key}"
    if data != "synthetic":
        assert isinstance(cfg.data.dense_gt, bool)
    node = cfg.data.datamodule
    assert node._target_ == "mixdepth.data.datamodule.DepthDataModule"
    assert node.batch_size == cfg.data.batch_size and node.num_workers == cfg.data.num_workers
    for split in ("train", "val", "test"):
        assert split in node, f"data={data}: datamodule.{split} must be given (null where the split does not exist)"
    if node.train is not None:
        assert list(node.train.frame_ids) == list(cfg.mode.source_ids)
    for split in ("val", "test"):
        if node[split] is not None:
            assert list(node[split].frame_ids) == []
    datamodule = instantiate(node)
    if datamodule.train_set is not None:
        sample = datamodule.train_set[0]
        assert set(sample["frames"]) == {"0", *cfg.mode.source_ids}
        assert sample["frames"]["0"].shape == (3, 64, 96)
    if data == "folder_nogt":  # no ground truth: no validation or test split
        assert datamodule.val_set is None and datamodule.test_set is None
        return
    test_sample = datamodule.test_set[0]
    assert test_sample["inputs"]["0"].shape == (3, 64, 96) and test_sample["K"].shape == (3, 3)
    assert test_sample["depth_gt"].ndim == 3 and test_sample["depth_gt"].shape[0] == 1


def test_callbacks_and_logger_instantiate(tmp_path):
    cfg = compose_config("train", [], output_dir=tmp_path)
    callbacks = [instantiate(node) for node in cfg.callbacks.values()]
    checkpoint = next(c for c in callbacks if type(c).__name__ == "ModelCheckpoint")
    assert checkpoint.monitor == "val/AbsRel" and checkpoint.mode == "min"
    logger = instantiate(cfg.logger.tensorboard)
    assert str(tmp_path) in logger.log_dir and logger.log_dir.rstrip("/").endswith("tensorboard")


def test_unknown_group_option_lists_valid_ones(tmp_path):
    with pytest.raises((MissingConfigException, ConfigCompositionException)) as info:
        compose_config("train", ["decoder=unet9000"], output_dir=tmp_path)
    assert "md2" in str(info.value) and "hrdepth" in str(info.value)


def test_unknown_key_is_rejected(tmp_path):
    with pytest.raises(ConfigCompositionException) as info:
        compose_config("train", ["model.no_such_option=3"], output_dir=tmp_path)
    assert "no_such_option" in str(info.value)


def test_bad_values_name_the_key(tmp_path):
    cfg = compose_config("train", ["data.height=100"], output_dir=tmp_path)
    with pytest.raises(ValueError, match="data.height"):
        check_config(cfg)
    cfg = compose_config("train", ["model.selection=majority"], output_dir=tmp_path)
    with pytest.raises(InstantiationException, match="majority"):
        instantiate(cfg.model)
    cfg = compose_config("train", ["variance.variant=per_image"], output_dir=tmp_path)
    with pytest.raises(InstantiationException, match="per_image"):
        instantiate(cfg.variance)


class _WorseEveryEpoch(L.LightningModule):
    """A one-parameter model whose validation AbsRel grows every epoch."""

    def __init__(self) -> None:
        super().__init__()
        self.weight = torch.nn.Parameter(torch.zeros(1))

    def training_step(self, batch, batch_idx):
        return (self.weight - batch[0]).square().mean()

    def validation_step(self, batch, batch_idx):
        self.log("val/AbsRel", float(self.current_epoch + 1))

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def test_last_checkpoint_is_the_last_epoch_and_best_the_best(tmp_path):
    cfg = compose_config("train", [], output_dir=tmp_path)
    callbacks = [instantiate(node) for node in cfg.callbacks.values() if "ModelCheckpoint" in node._target_]
    data = torch.utils.data.DataLoader(torch.utils.data.TensorDataset(torch.ones(4, 1)), batch_size=2)
    trainer = L.Trainer(max_epochs=3, callbacks=callbacks, logger=False, enable_progress_bar=False, accelerator="cpu")
    trainer.fit(_WorseEveryEpoch(), data, data)
    files = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert files == ["best.ckpt", "last.ckpt"]
    epoch = {name: torch.load(tmp_path / "checkpoints" / name, weights_only=False)["epoch"] for name in files}
    assert epoch == {"best.ckpt": 0, "last.ckpt": 2}
    assert trainer.checkpoint_callback.best_model_path.endswith("best.ckpt")


def test_per_epoch_callbacks_keep_every_epoch_beside_best_and_last(tmp_path):
    cfg = compose_config("train", ["callbacks=per_epoch"], output_dir=tmp_path)
    assert set(compose_config("train", [], output_dir=tmp_path).callbacks) < set(cfg.callbacks)
    callbacks = [instantiate(node) for node in cfg.callbacks.values() if "ModelCheckpoint" in node._target_]
    data = torch.utils.data.DataLoader(torch.utils.data.TensorDataset(torch.ones(4, 1)), batch_size=2)
    trainer = L.Trainer(max_epochs=3, callbacks=callbacks, logger=False, enable_progress_bar=False, accelerator="cpu")
    trainer.fit(_WorseEveryEpoch(), data, data)
    files = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert files == ["best.ckpt", "epoch0.ckpt", "epoch1.ckpt", "epoch2.ckpt", "last.ckpt"]
    epoch = {name: torch.load(tmp_path / "checkpoints" / name, weights_only=False)["epoch"] for name in files}
    assert epoch == {"best.ckpt": 0, "epoch0.ckpt": 0, "epoch1.ckpt": 1, "epoch2.ckpt": 2, "last.ckpt": 2}


RUNS = Path(__file__).resolve().parents[1] / "docs" / "results" / "synthetic" / "runs"
METHOD_KEYS = ("model", "system.")


@pytest.mark.parametrize(
    "recipe, model, run",
    [
        ("sharp", "mixture", "sec36_long3_farther_alphadecoder_hprop_cost_mixture_S_seed43"),
        ("sharp_baseline", "baseline", "sec29_long3_h_baseline_S_seed43"),
    ],
)
def test_recipe_composes_the_method_of_its_archived_run(recipe, model, run, tmp_path):
    """A recipe stands for the method overrides of the run the results page reports: that run's archived command,
    with those overrides replaced by ``recipe=...``, composes the same model and system; the paper's don't."""
    overrides = json.loads((RUNS / f"{run}.json").read_text())["overrides"].split()
    rest = [o for o in overrides if not o.startswith(METHOD_KEYS)]
    assert f"model={model}" in overrides and len(rest) < len(overrides) - 1
    archived = compose_config("train", overrides, output_dir=tmp_path)
    with_recipe = compose_config("train", [*rest, f"recipe={recipe}"], output_dir=tmp_path)
    paper = compose_config("train", [*rest, f"model={model}"], output_dir=tmp_path)
    for key in ("model", "system"):
        assert OmegaConf.to_container(with_recipe[key]) == OmegaConf.to_container(archived[key]), key
    assert OmegaConf.to_container(paper.model) != OmegaConf.to_container(archived.model)


def test_recipe_needs_a_stereo_partner(tmp_path):
    cfg = compose_config("train", [*SMALL, "mode=M", "recipe=sharp"], output_dir=tmp_path)
    with pytest.raises(InstantiationException, match="sweep the stereo partner"):
        instantiate(cfg.system)


def test_recipe_refuses_another_model(tmp_path):
    check_config(compose_config("train", ["mode=S", "recipe=sharp"], output_dir=tmp_path))
    cfg = compose_config("train", ["mode=S", "model=baseline", "recipe=sharp"], output_dir=tmp_path)
    with pytest.raises(ValueError, match="recipe .* is for mixdepth.methods.MixtureMethod, but model is .*Baseline"):
        check_config(cfg)
