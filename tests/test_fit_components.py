"""experiments/fit_components.py: each component alone, the oracle and the wrong-hypothesis pixels, by hand."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


@pytest.fixture
def fit_components(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))  # fit_components imports overfit_fit
    spec = importlib.util.spec_from_file_location("fit_components", EXPERIMENTS / "fit_components.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _four_pixels():
    # Truth 10 m at four pixels. Pixel 0: component 1 right, selected. Pixel 1: component 2 right, but component 1
    # (50 % off) selected: a wrong selection. Pixel 2: both 40 % off, component 2 selected: wrong hypotheses.
    # Pixel 3: both right.
    gt = torch.full((1, 1, 1, 4), 10.0)
    components = torch.tensor([[[[10.0, 15.0, 14.0, 10.5]], [[20.0, 10.2, 6.0, 9.9]]]])
    selected = torch.tensor([[[0, 0, 1, 0]]])
    w2 = torch.tensor([[[0.1, 0.4, 0.55, 0.3]]])
    return gt, components, selected, w2


def test_wrong_hypotheses_counts_by_hand(fit_components):
    gt, components, selected, w2 = _four_pixels()
    wrong = fit_components.wrong_hypotheses(components, selected, w2, gt)
    # Pixels 1 and 2 are more than 25 % off (2 of 4); at pixel 1 the other component is within 10 % (1 of 2); the
    # selected component's weights there are 0.6 and 0.55 (median: the lower of two, torch's convention); their
    # share of the summed selected error (0 + 0.5 + 0.4 + 0.05) is 0.9 / 0.95.
    assert wrong["bad"] == pytest.approx(50.0)
    assert wrong["other right"] == pytest.approx(50.0)
    assert wrong["median w"] == pytest.approx(0.55)
    assert wrong["error share"] == pytest.approx(100 * 0.9 / 0.95)


def test_the_oracle_takes_the_component_nearer_the_truth(fit_components, monkeypatch):
    gt, components, selected, _ = _four_pixels()
    seen = []
    monkeypatch.setattr(fit_components, "score", lambda depth, truth: seen.append(depth.clone()) or (0.0, 0.0))
    depth = torch.gather(components, 1, selected[:, None])
    fit_components.component_scores(components, depth, gt)
    oracle = seen[-1].flatten().tolist()
    assert oracle == pytest.approx([10.0, 10.2, 14.0, 9.9])
    torch.testing.assert_close(seen[1], components[:, 0:1])
    torch.testing.assert_close(seen[2], components[:, 1:2])


def test_figure_shows_the_fitted_training_scenes_and_is_never_overwritten(fit_components, monkeypatch, tmp_path):
    import cv2

    from mixdepth.config import compose_config

    overrides = ["experiment=synthetic_repro", "model=mixture", "mode=S"]
    images = fit_components.fit_batch(compose_config("train", overrides), 2, "self")["inputs"]["0"]
    gt = torch.linspace(3.0, 60.0, 2 * 64 * 320).view(2, 1, 64, 320)
    components = torch.cat([gt, 2 * gt], dim=1)
    state = {"overrides": overrides, "depth": gt, "depth_gt": gt, "components": components}
    state.update(selected=torch.zeros(2, 64, 320, dtype=torch.long), w2=torch.full((2, 64, 320), 0.2))
    path, figure = tmp_path / "fit.pt", tmp_path / "fit.png"
    torch.save(state, path)
    monkeypatch.setattr("sys.argv", ["fit_components.py", str(path), "--figure", str(figure)])
    fit_components.main()
    picture = cv2.imread(str(figure))[:, :, ::-1]
    # Two rows (one per fitted image) of input, truth and fit, each tile 64x320 drawn at zoom 2; the first tile is
    # the fitted scene itself.
    assert picture.shape == (2 * 2 * 64, 3 * 2 * 320, 3)
    first = torch.from_numpy(picture[: 2 * 64 : 2, : 2 * 320 : 2].copy()).permute(2, 0, 1).float() / 255
    assert (first - images[0]).abs().max() < 1.5 / 255
    before = figure.read_bytes()
    with pytest.raises(SystemExit):
        fit_components.main()
    assert figure.read_bytes() == before
