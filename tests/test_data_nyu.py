"""NYU-Depth v2 loaders: the labeled .mat (HDF5, MATLAB axis order) with splits.mat, the per-frame h5 layout, the
Eigen evaluation mask, crop intrinsics, the missing-h5py message, errors, training and evaluation."""

from __future__ import annotations

import json
import sys

import cv2
import numpy as np
import pytest
import torch
from data_trees import texture, write_nyu_frames, write_nyu_labeled
from hydra.utils import instantiate

from mixdepth.config import compose_config
from mixdepth.data.images import DatasetError
from mixdepth.data.nyu import NyuFramesDataset, NyuLabeledDataset, require_h5py
from mixdepth.evaluation import evaluate, write_results

pytest.importorskip("h5py")

FX, FY, CX, CY = 518.8579, 519.4696, 325.5824, 253.7362


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("nyu")
    write_nyu_labeled(root)
    write_nyu_frames(root / "nyudepthv2")
    write_nyu_frames(root / "nyudepthv2", {"official": 2}, split="val")
    return root


def labeled(root, split="test", height=96, width=128, **kwargs):
    return NyuLabeledDataset(root / "nyu_depth_v2_labeled.mat", root / "splits.mat", split, height, width, **kwargs)


def test_labeled_split_orientation_and_intrinsics(root):
    ds = labeled(root)
    assert len(ds) == 3  # testNdxs 3, 5, 6 (1-based)
    sample = ds[1]  # image 5 (1-based): texture seed 4, depth 5 m
    expected = cv2.resize(texture(480, 640, seed=4), (128, 96), interpolation=cv2.INTER_AREA)
    torch.testing.assert_close(sample["frames"]["0"], torch.from_numpy(expected.transpose(2, 0, 1) / 255.0).float())
    K = [[FX * 0.2, 0, (CX + 0.5) * 0.2 - 0.5], [0, FY * 0.2, (CY + 0.5) * 0.2 - 0.5], [0, 0, 1]]
    torch.testing.assert_close(sample["K"], torch.tensor(K))
    depth = sample["depth_gt"]
    assert depth.shape == (1, 480, 640)
    # Eigen mask: rows 45..470, columns 41..600 keep the ground truth, the rest is invalid.
    assert depth[0, 45, 41].item() == 5.0 and depth[0, 470, 600].item() == 5.0
    assert depth[0, 44, 300].item() == 0 and depth[0, 300, 601].item() == 0
    assert len(labeled(root, "train")) == 3
    assert labeled(root, eval_mask=None)[0]["depth_gt"][0, 0, 0].item() == 3.0


def test_crop_shifts_the_principal_point(root):
    ds = labeled(root, height=426, width=560, crop=[45, 471, 41, 601], eval_mask=None)
    sample = ds[0]
    torch.testing.assert_close(sample["K"], torch.tensor([[FX, 0, CX - 41], [0, FY, CY - 45], [0, 0, 1]]))
    assert sample["depth_gt"].shape == (1, 426, 560) and sample["frames"]["0"].shape == (3, 426, 560)
    stored = texture(480, 640, seed=2)[45:471, 41:601]
    torch.testing.assert_close(sample["frames"]["0"], torch.from_numpy(stored.transpose(2, 0, 1) / 255.0).float())


def test_per_frame_layout_gives_video_neighbours(root):
    ds = NyuFramesDataset(root / "nyudepthv2", "train", 96, 128, ["-1", "1"], ground_truth=False)
    assert len(ds) == 2  # two scenes of three frames: only the middle frame has both neighbours
    sample = ds[0]
    assert set(sample["frames"]) == {"0", "-1", "1"} and "depth_gt" not in sample
    expected = cv2.resize(texture(480, 640, seed=2), (128, 96), interpolation=cv2.INTER_AREA)
    torch.testing.assert_close(sample["frames"]["1"], torch.from_numpy(expected.transpose(2, 0, 1) / 255.0).float())
    val = NyuFramesDataset(root / "nyudepthv2", "val", 96, 128, [])
    assert len(val) == 2 and val[1]["depth_gt"][0, 100, 100].item() == 3.0
    with pytest.raises(ValueError, match="no stereo"):
        NyuFramesDataset(root / "nyudepthv2", "train", 96, 128, ["s"])
    with pytest.raises(ValueError, match="neither video neighbours nor stereo"):
        labeled(root, frame_ids=["-1", "1"])


def test_missing_h5py_is_explained(monkeypatch):
    monkeypatch.setitem(sys.modules, "h5py", None)
    with pytest.raises(ImportError, match=r"pip install 'mixdepth\[nyu\]'"):
        require_h5py()


def test_errors_name_the_file(root, tmp_path):
    with pytest.raises(FileNotFoundError, match="nyu_depth_v2_labeled.mat"):
        NyuLabeledDataset(tmp_path / "nyu_depth_v2_labeled.mat", root / "splits.mat", "test", 96, 128)
    with pytest.raises(FileNotFoundError, match="NYU split file not found"):
        NyuLabeledDataset(root / "nyu_depth_v2_labeled.mat", tmp_path / "splits.mat", "test", 96, 128)
    bad = tmp_path / "bad.mat"
    bad.write_bytes(b"MATLAB 5.0 garbage" * 20)
    with pytest.raises(DatasetError, match="bad.mat"):
        NyuLabeledDataset(bad, root / "splits.mat", "test", 96, 128)
    write_nyu_frames(tmp_path, {"scene": 2})
    (tmp_path / "train" / "scene" / "00001.h5").write_bytes(b"not hdf5")
    ds = NyuFramesDataset(tmp_path, "train", 96, 128, [])
    with pytest.raises(DatasetError, match=r"cannot read NYU frame .*scene/00001.h5"):
        ds[1]
    skipping = NyuFramesDataset(tmp_path, "train", 96, 128, [], skip_unreadable=True)
    with pytest.warns(UserWarning, match="1 skipped"):
        assert skipping[1]["index"] == 0
    assert skipping.skipped == 1


def test_a_few_training_steps_and_evaluation(root, tmp_path):
    overrides = ["data=nyu", f"data.root={root}", "mode=M", "encoder=convnext_atto", "data.height=96",
                 "data.width=128", "data.batch_size=2", "data.num_workers=0"]  # fmt: skip
    cfg = compose_config("train", overrides, output_dir=tmp_path)
    torch.manual_seed(0)
    datamodule = instantiate(cfg.data.datamodule)
    system = instantiate(cfg.system)
    optimizer = torch.optim.Adam(system.parameters(), lr=1e-4)
    batch = next(iter(datamodule.train_dataloader()))
    for _ in range(2):
        loss = system.compute_losses(batch)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    summary, rows = evaluate(system, datamodule.test_dataloader(), cfg.data.eval_min_depth, cfg.data.eval_max_depth,
                             median_scaling=True, dense_gt=cfg.data.dense_gt, progress=False)  # fmt: skip
    write_results(tmp_path, summary, rows)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["num_images"] == 3 and np.isfinite(metrics["AbsRel"]) and np.isfinite(metrics["EdgeComp"])


@pytest.mark.slow
def test_trains_and_evaluates_on_nyu(root, tmp_path):
    from mixdepth.cli.train import train

    overrides = ["data=nyu", f"data.root={root}", "mode=M", "debug=limit", "encoder=convnext_atto",
                 "data.height=96", "data.width=128", "data.batch_size=2", "data.val_stride=1"]  # fmt: skip
    train(compose_config("train", overrides, output_dir=tmp_path))
    assert json.loads((tmp_path / "metrics.json").read_text())["num_images"] == 3
