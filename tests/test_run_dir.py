"""Run directories are never overwritten; ckpt_path=last; resumes with other settings refused; step checkpoints."""

from __future__ import annotations

import pytest
import torch

from mixdepth.cli.run_dir import RunDirError, changed_keys, find_last_checkpoint
from mixdepth.cli.train import train
from mixdepth.config import compose_config

TINY = ["debug=limit", "encoder=convnext_atto", "data.height=64", "data.width=96", "data.batch_size=2", "mode=S"]
TINY += ["trainer.max_epochs=1", "trainer.limit_train_batches=2", "data.val_samples=2", "test_after_fit=false"]


def _train(out, *extra, log_dir=None):
    overrides = [*TINY, *extra] + ([f"paths.log_dir={log_dir}"] if log_dir else [])
    return train(compose_config("train", overrides, output_dir=out))


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    out = root / "train" / "runs" / "first"
    _train(out, log_dir=root)
    return root, out


def test_a_second_run_into_the_same_directory_is_refused(first_run):
    root, out = first_run
    before = (out / "checkpoints" / "last.ckpt").stat().st_mtime_ns
    with pytest.raises(RunDirError, match=f"{out}.*already holds checkpoints.*overwrite=true"):
        _train(out, log_dir=root)
    assert (out / "checkpoints" / "last.ckpt").stat().st_mtime_ns == before


def test_overwrite_true_replaces_the_run_without_versioned_leftovers(tmp_path):
    _train(tmp_path)
    _train(tmp_path, "overwrite=true")
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["best.ckpt", "last.ckpt"]


def test_ckpt_path_last_continues_the_newest_run_in_its_directory(first_run, tmp_path, capsys):
    root, out = first_run
    assert find_last_checkpoint(tmp_path / "fresh", root / "train") == out / "checkpoints" / "last.ckpt"
    result = _train(tmp_path / "fresh", "ckpt_path=last", "trainer.max_epochs=2", log_dir=root)
    printed = capsys.readouterr().out
    assert f"resuming from {out / 'checkpoints' / 'last.ckpt'}" in printed
    assert result["output_dir"] == str(out)
    assert torch.load(out / "checkpoints" / "last.ckpt", weights_only=False)["epoch"] == 1
    assert not (tmp_path / "fresh" / "checkpoints").exists()


def test_ckpt_path_last_without_any_run_is_an_error(tmp_path):
    with pytest.raises(RunDirError, match="no checkpoints/last.ckpt"):
        _train(tmp_path / "new", "ckpt_path=last", log_dir=tmp_path / "empty")


def test_a_resume_with_changed_hyper_parameters_is_refused_naming_them(first_run, tmp_path):
    _, out = first_run
    last = out / "checkpoints" / "last.ckpt"
    with pytest.raises(RunDirError, match=r"optimizer.lr: 0.0001 -> 0.5"):
        _train(tmp_path, f"ckpt_path={last}", "optimizer.lr=0.5", "trainer.max_epochs=3")


def test_changed_keys_ignores_paths_and_training_length():
    old = {"paths": {"output_dir": "a"}, "trainer": {"max_epochs": 1}, "optimizer": {"lr": 1}, "seed": 1}
    new = {"paths": {"output_dir": "b"}, "trainer": {"max_epochs": 5}, "optimizer": {"lr": 1.0}, "seed": 2}
    assert changed_keys(old, new) == ["seed: 1 -> 2"]


def test_step_checkpoints_are_written_within_an_epoch(tmp_path):
    _train(tmp_path, "callbacks.step_checkpoint.every_n_train_steps=1", "callbacks.last_checkpoint=null")
    checkpoint = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=False)
    assert checkpoint["global_step"] == 2
    # The loader position travels with it, for an exact mid-epoch resume.
    assert checkpoint["loops"]["fit_loop"]["state_dict"]["combined_loader"] == [{"epoch": 0, "batches": 2}]


def test_settings_newer_than_the_checkpoint_are_refused_unless_accepted(first_run, tmp_path, capsys):
    # A checkpoint written before a setting existed: drop one key from its stored config.
    _, out = first_run
    stored = torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    del stored["mixdepth"]["config"]["model"]["alpha_weight"]
    old = tmp_path / "old" / "checkpoints" / "last.ckpt"
    old.parent.mkdir(parents=True)
    torch.save(stored, old)
    with pytest.raises(RunDirError, match=r"model.alpha_weight: '<absent>' -> 0.1.*resume_accept_new_keys=true"):
        _train(tmp_path / "old", f"ckpt_path={old}", "trainer.max_epochs=2")
    # Accepting new keys does not accept a changed old one.
    with pytest.raises(RunDirError, match=r"optimizer.lr: 0.0001 -> 0.5"):
        _train(tmp_path / "old", f"ckpt_path={old}", "trainer.max_epochs=2", "resume_accept_new_keys=true",
               "optimizer.lr=0.5")  # fmt: skip
    _train(tmp_path / "old", f"ckpt_path={old}", "trainer.max_epochs=2", "resume_accept_new_keys=true")
    assert "model.alpha_weight: '<absent>' -> 0.1" in capsys.readouterr().out
