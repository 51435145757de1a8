"""The output parametrisation follows the data's depth range (mixdepth.core.output_range, data configs)."""

from __future__ import annotations

import math

import pytest
import torch

from mixdepth.config import DEFAULT_DEPTH_RANGE, compose_config, resolve_depth_range
from mixdepth.core.output_range import disparity_from_logits, output_range
from mixdepth.data.calibration import CalibrationError, read_folder_calibration
from mixdepth.methods import BaselineMethod, MixtureMethod


def test_output_range_by_hand():
    # [3, 75] m with margin 2: sigmoid over [1.5, 150] m, start at sqrt(3 * 75) = 15 m.
    resolved = output_range([3.0, 75.0], margin=2.0)
    assert (resolved.min_depth, resolved.max_depth, resolved.init_depth) == (1.5, 150.0, 15.0)
    disp = disparity_from_logits(torch.tensor([resolved.logit_offset]), resolved.min_depth, resolved.max_depth)
    assert 1.0 / disp.item() == pytest.approx(15.0, rel=1e-6)
    # Every depth of the data range sits strictly inside the sigmoid: its logit is finite and away from the floor.
    low, high = 1 / 150.0, 1 / 1.5
    for depth in (3.0, 75.0):
        fraction = (1 / depth - low) / (high - low)
        assert 0.005 < fraction < 0.5


def test_output_range_explicit_values_win_and_legacy_default():
    assert output_range(None) == output_range(None, min_depth=0.1, max_depth=100.0, init_depth=10.0)
    legacy = output_range(None)
    assert (legacy.min_depth, legacy.max_depth, legacy.init_depth) == (0.1, 100.0, 10.0)
    explicit = output_range([1.0, 5.0], min_depth=0.2, init_depth=3.0)
    assert (explicit.min_depth, explicit.max_depth, explicit.init_depth) == (0.2, 10.0, 3.0)
    assert output_range([1.0, 5.0], init_depth=None).logit_offset == 0.0
    assert output_range([1.0, 4.0]).init_depth == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"depth_range": [5.0, 1.0]}, "depth_range"),
        ({"depth_range": [0.0, 1.0]}, "depth_range"),
        ({"depth_range": [1.0]}, "depth_range"),
        ({"depth_range": [1.0, 5.0], "margin": 0.5}, "range_margin"),
        ({"depth_range": [1.0, 5.0], "init_depth": 50.0}, "init_depth"),
        ({"depth_range": [1.0, 5.0], "init_depth": "middle"}, "init_depth"),
        ({"min_depth": 10.0, "max_depth": 1.0}, "min_depth"),
    ],
)
def test_output_range_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        output_range(**kwargs)


@pytest.mark.parametrize("method_class", [BaselineMethod, MixtureMethod])
def test_both_methods_start_at_the_range_start(method_class):
    method = method_class(depth_range=[1.0, 5.0])
    raw = torch.zeros(1, method.out_channels, 4, 4)
    depth = method.predict(raw, (4, 4))["depth"]
    torch.testing.assert_close(depth, torch.full_like(depth, math.sqrt(5.0)), rtol=1e-5, atol=0)


@pytest.mark.parametrize(
    ("data", "expected"),
    [("synthetic", [3.0, 75.0]), ("kitti", [1.0, 80.0]), ("nyu", [0.5, 10.0]), ("vkitti2", [1.0, 80.0])],
)
@pytest.mark.parametrize("model", ["baseline", "mixture"])
def test_data_config_range_reaches_both_models(data, expected, model):
    cfg = compose_config("train", [f"data={data}", f"model={model}"])
    assert list(cfg.model.depth_range) == expected
    assert cfg.model.init_depth == "auto" and cfg.model.min_depth is None


def test_command_line_range_and_model_override():
    cfg = compose_config("train", ["model=baseline", "data.depth_range=[1.0,5.0]", "model.init_depth=2.5"])
    assert list(cfg.model.depth_range) == [1.0, 5.0]
    method = BaselineMethod(**{k: v for k, v in cfg.model.items() if k != "_target_"})
    assert method.output_range.init_depth == 2.5 and method.output_range.max_depth == 10.0


def _calib(root, extra: str = "") -> None:
    root.mkdir(parents=True, exist_ok=True)
    (root / "calib.yaml").write_text(f"fx: 100\nfy: 100\ncx: 50\ncy: 40\nbaseline: 0.1\n{extra}")


def test_folder_range_from_calib_yaml(tmp_path, capsys):
    _calib(tmp_path, "depth_range: [1.0, 5.0]\n")
    cfg = compose_config("train", ["data=folder", f"data.root={tmp_path}"])
    assert cfg.data.depth_range is None
    assert resolve_depth_range(cfg) == (1.0, 5.0)
    assert list(cfg.model.depth_range) == [1.0, 5.0]
    assert "calib.yaml" in capsys.readouterr().out


def test_folder_range_default_says_so(tmp_path, capsys):
    _calib(tmp_path)
    cfg = compose_config("train", ["data=folder", f"data.root={tmp_path}"])
    assert resolve_depth_range(cfg) == DEFAULT_DEPTH_RANGE
    out = capsys.readouterr().out
    assert "data.depth_range" in out and "calib.yaml" in out


def test_bad_range_on_the_command_line_names_the_key():
    cfg = compose_config("train", ["data.depth_range=[5.0,1.0]"])
    with pytest.raises(ValueError, match="data.depth_range"):
        resolve_depth_range(cfg)


@pytest.mark.parametrize("value", ["[1.0]", "[5.0, 1.0]", "[a, 2]", "3.0"])
def test_calib_yaml_bad_depth_range_names_file_and_line(tmp_path, value):
    _calib(tmp_path, f"depth_range: {value}\n")
    with pytest.raises(CalibrationError, match=r"calib.yaml:6: depth_range"):
        read_folder_calibration(tmp_path / "calib.yaml")


def test_init_spread_starts_the_components_apart_by_hand():
    # [3, 75] m: start sqrt(3 * 75) = 15 m; spread 25^(1/4) = sqrt(5) puts component 1 at 15 / sqrt(5) = sqrt(45) m
    # and component 2 at 15 * sqrt(5) = sqrt(1125) m, the log-middles of [3, 15] and [15, 75].
    spread = math.sqrt(5.0)
    method = MixtureMethod(depth_range=[3.0, 75.0], init_spread=spread)
    params = method.decode(torch.zeros(2, 5, 3, 4))
    depth = 1.0 / params.mu
    torch.testing.assert_close(depth[:, 0], torch.full((2, 3, 4), math.sqrt(3.0 * 15.0)), rtol=1e-5, atol=0)
    torch.testing.assert_close(depth[:, 1], torch.full((2, 3, 4), math.sqrt(15.0 * 75.0)), rtol=1e-5, atol=0)
    # The variances and alpha do not move with it.
    shared = MixtureMethod(depth_range=[3.0, 75.0]).decode(torch.zeros(2, 5, 3, 4))
    assert torch.equal(params.var, shared.var) and torch.equal(params.alpha, shared.alpha)


def test_init_spread_one_is_the_shared_start_bit_for_bit():
    raw = torch.randn(2, 5, 3, 4)
    method = MixtureMethod(depth_range=[3.0, 75.0], init_spread=1.0)
    reference = disparity_from_logits(raw[:, 0:2] + method.logit_offset, method.min_depth, method.max_depth)
    assert torch.equal(method.decode(raw).mu, reference)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"init_spread": 0.5}, "init_spread must be a number >= 1"),
        ({"init_spread": True}, "init_spread must be a number >= 1"),
        ({"init_spread": 20.0}, r"init_spread=20.0 starts the components at 0.75 m and 300 m"),
        ({"init_spread": 2.0, "init_depth": None}, "init_spread > 1 needs a starting depth"),
    ],
)
def test_init_spread_bad_values_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MixtureMethod(depth_range=[3.0, 75.0], **kwargs)
