"""The colour-guided filter (mixdepth.core.guided_filter) and the inference options built on it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mixdepth.core.guided_filter import box_mean, guided_filter, keep_known
from mixdepth.methods import BaselineMethod, MixtureMethod

LIMITS = (3.0, 75.0)


def _ridge_by_hand(guide: np.ndarray, source: np.ndarray, radius: int, eps: float) -> np.ndarray:
    """He et al.'s definition written out: per window (truncated at the border) the least-squares fit of
    ``p ~ a^T I + b`` with ``eps |a|^2`` added to the window's *mean* squared residual, by ``np.linalg.lstsq``; per
    pixel the coefficients of every window holding it averaged, applied to its own colour."""
    channels, height, width = guide.shape
    a = np.zeros((channels, height, width))
    b = np.zeros((height, width))
    for y in range(height):
        for x in range(width):
            rows = slice(max(y - radius, 0), y + radius + 1)
            cols = slice(max(x - radius, 0), x + radius + 1)
            colours = guide[:, rows, cols].reshape(channels, -1).T
            values = source[rows, cols].reshape(-1)
            n = len(values)
            design = np.hstack([colours, np.ones((n, 1))]) / np.sqrt(n)
            penalty = np.hstack([np.sqrt(eps) * np.eye(channels), np.zeros((channels, 1))])
            solution = np.linalg.lstsq(
                np.vstack([design, penalty]), np.concatenate([values / np.sqrt(n), np.zeros(channels)]), rcond=None
            )[0]
            a[:, y, x], b[y, x] = solution[:channels], solution[channels]
    out = np.zeros((height, width))
    for y in range(height):
        for x in range(width):
            rows = slice(max(y - radius, 0), y + radius + 1)
            cols = slice(max(x - radius, 0), x + radius + 1)
            mean_a = a[:, rows, cols].reshape(channels, -1).mean(1)
            out[y, x] = mean_a @ guide[:, y, x] + b[rows, cols].mean()
    return out


@pytest.mark.parametrize(("channels", "radius", "eps"), [(3, 1, 1e-3), (3, 2, 1e-2), (1, 2, 1e-4), (2, 1, 1e-3)])
def test_guided_filter_equals_the_windowed_ridge_regression(channels, radius, eps):
    generator = torch.Generator().manual_seed(3)
    guide = torch.rand(2, channels, 7, 9, generator=generator, dtype=torch.float64)
    source = torch.rand(2, 1, 7, 9, generator=generator, dtype=torch.float64)
    out = guided_filter(guide, source, radius, eps)
    assert out.shape == source.shape
    for image in range(2):
        expected = _ridge_by_hand(guide[image].numpy(), source[image, 0].numpy(), radius, eps)
        np.testing.assert_allclose(out[image, 0].numpy(), expected, rtol=0, atol=1e-10)


def test_box_mean_averages_the_pixels_each_truncated_window_holds():
    x = torch.arange(12.0).view(1, 1, 3, 4)
    out = box_mean(x, 1)
    assert out[0, 0, 0, 0] == (0 + 1 + 4 + 5) / 4  # the corner's window holds four pixels
    assert out[0, 0, 1, 1] == sum([0, 1, 2, 4, 5, 6, 8, 9, 10]) / 9
    torch.testing.assert_close(box_mean(x, 1), torch.nn.functional.avg_pool2d(x, 3, 1, 1, count_include_pad=False))
    torch.testing.assert_close(box_mean(x, 7), torch.full_like(x, 5.5))  # wider than the image: the global mean
    wide = torch.rand(2, 3, 9, 40, dtype=torch.float64)
    pooled = torch.nn.functional.avg_pool2d(wide, 9, 1, 4, count_include_pad=False)
    torch.testing.assert_close(box_mean(wide, 4), pooled, rtol=0, atol=1e-12)


@pytest.mark.parametrize("offset", [-2.0, -1.0, 1.0, 2.0])
def test_guided_filter_moves_a_coarse_crossing_onto_the_colour_edge(offset):
    # A matte whose 0.5 crossing lies `offset` pixels beside the image's edge at column 10: under a window wider
    # than the offset, the filtered matte crosses 0.5 at the edge itself (what alpha_guide_radius is for).
    columns = torch.arange(20, dtype=torch.float64)
    edge = columns >= 10
    guide = (0.2 + 0.6 * edge.double()).expand(1, 3, 6, 20).clone()
    matte = torch.sigmoid(columns - 9.5 - offset).expand(1, 1, 6, 20).clone()
    assert not torch.equal(matte[0, 0, 3] >= 0.5, edge)
    filtered = guided_filter(guide, matte, 4, 1e-4)
    assert torch.equal(filtered[0, 0, 3] >= 0.5, edge)


def test_guided_filter_of_a_flat_guide_is_a_double_box_mean():
    generator = torch.Generator().manual_seed(1)
    source = torch.rand(1, 1, 8, 8, generator=generator, dtype=torch.float64)
    out = guided_filter(torch.full((1, 3, 8, 8), 0.4, dtype=torch.float64), source, 2, 1e-3)
    torch.testing.assert_close(out, box_mean(box_mean(source, 2), 2), rtol=0, atol=1e-12)


def test_guided_filter_gradients():
    generator = torch.Generator().manual_seed(2)
    guide = torch.rand(1, 3, 5, 6, generator=generator, dtype=torch.float64, requires_grad=True)
    source = torch.rand(1, 1, 5, 6, generator=generator, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda g, s: guided_filter(g, s, 1, 1e-2), (guide, source))


def test_guided_filter_checks_its_inputs():
    image, matte = torch.rand(1, 3, 4, 4), torch.rand(1, 1, 4, 4)
    with pytest.raises(ValueError, match="source"):
        guided_filter(image, torch.rand(1, 2, 4, 4), 1, 1e-3)
    with pytest.raises(ValueError, match="differ"):
        guided_filter(image, torch.rand(1, 1, 4, 5), 1, 1e-3)
    with pytest.raises(ValueError, match="eps"):
        guided_filter(image, matte, 1, 0.0)
    with pytest.raises(ValueError, match="radius"):
        guided_filter(image, matte, 0, 1e-3)


def _step_scene() -> tuple[torch.Tensor, torch.Tensor]:
    """An image with a colour edge at column 8 of 16 and a mixture output whose alpha crosses 0.5 two columns to
    the right of it; component 2 is the nearer everywhere."""
    columns = torch.arange(16.0)
    image = (0.2 + 0.6 * (columns >= 8).float()).expand(1, 3, 8, 16).clone()
    raw = torch.zeros(1, 5, 8, 16)
    raw[:, 1] = 2.0
    raw[:, 4] = 2.0 * (columns - 9.5)  # alpha's logit
    return image, raw


def test_alpha_guide_moves_the_selection_onto_the_image_edge():
    image, raw = _step_scene()
    plain = MixtureMethod(depth_range=LIMITS).predict(raw, (8, 16), image)
    guided = MixtureMethod(depth_range=LIMITS, alpha_guide_radius=4, alpha_guide_eps=1e-4).predict(raw, (8, 16), image)
    edge = torch.arange(16) >= 8
    assert not torch.equal(plain["second"][0, 0, 4], edge)
    assert torch.equal(guided["second"][0, 0, 4], edge)
    # Only the choice moves: the components are untouched and the selected disparity is one of them everywhere.
    torch.testing.assert_close(guided["mu"], plain["mu"])
    assert ((guided["disp"] == guided["mu"][:, :1]) | (guided["disp"] == guided["mu"][:, 1:])).all()
    assert ((guided["alpha"] >= 0) & (guided["alpha"] <= 1)).all()


def test_keep_known_keeps_the_decisive_pixels_of_the_matte():
    matte = torch.tensor([0.02, 0.2, 0.5, 0.85, 0.99]).view(1, 1, 1, 5)
    filtered = torch.full_like(matte, 0.7)
    # |2 matte - 1| = 0.96, 0.6, 0, 0.7, 0.98: known from 0.7 on.
    expected = torch.tensor([0.02, 0.7, 0.7, 0.85, 0.99]).view(1, 1, 1, 5)
    torch.testing.assert_close(keep_known(matte, filtered, 0.7), expected)
    torch.testing.assert_close(keep_known(matte, filtered, 1.5), filtered)
    # Each pixel's gradient goes to the one it took: the matte where known, the filter's output elsewhere.
    matte.requires_grad_(True), filtered.requires_grad_(True)
    keep_known(matte, filtered, 0.7).sum().backward()
    known = torch.tensor([1.0, 0.0, 0.0, 1.0, 1.0]).view(1, 1, 1, 5)
    torch.testing.assert_close(matte.grad, known)
    torch.testing.assert_close(filtered.grad, 1 - known)
    with pytest.raises(ValueError, match="known must be a number above 0"):
        keep_known(matte, filtered, 0.0)
    with pytest.raises(ValueError, match="differ"):
        keep_known(matte, filtered[..., :4], 0.5)


def test_alpha_guide_known_filters_only_where_alpha_is_undecided():
    image, raw = _step_scene()
    options = {"depth_range": LIMITS, "alpha_guide_radius": 4, "alpha_guide_eps": 1e-4}
    everywhere = MixtureMethod(**options).predict(raw, (8, 16), image)
    # Alpha's logit is 2 (column - 9.5): |2 alpha - 1| = tanh(|column - 9.5|), 0.905 at column 8 and 0.462 at 9.
    loose = MixtureMethod(**options, alpha_guide_known=0.95).predict(raw, (8, 16), image)
    tight = MixtureMethod(**options, alpha_guide_known=0.5).predict(raw, (8, 16), image)
    columns = torch.arange(16)
    torch.testing.assert_close(loose["second"], everywhere["second"])
    assert torch.equal(everywhere["second"][0, 0, 4], columns >= 8)
    # Column 8 is decisive at 0.5 and keeps eq. 14's first component; column 9 is not and takes the filter's.
    assert torch.equal(tight["second"][0, 0, 4], columns >= 9)
    decided = (2 * torch.sigmoid(raw[:, 4:5]) - 1).abs() >= 0.5
    torch.testing.assert_close(tight["alpha"][decided], torch.sigmoid(raw[:, 4:5])[decided])
    with pytest.raises(ValueError, match="alpha_guide_known=0.5 needs alpha_guide_radius"):
        MixtureMethod(depth_range=LIMITS, alpha_guide_known=0.5)
    with pytest.raises(ValueError, match="alpha_guide_known must be a number above 0"):
        MixtureMethod(**options, alpha_guide_known=-0.1)


def test_disp_guide_filters_the_baseline_within_its_output_range():
    image, raw = _step_scene()
    method = BaselineMethod(depth_range=LIMITS, disp_guide_radius=2, disp_guide_eps=1e-4)
    ramp = (torch.arange(16.0) - 8).expand(1, 1, 8, 16) * 4.0  # saturates the sigmoid at both ends
    plain = BaselineMethod(depth_range=LIMITS).predict(ramp, (8, 16))
    guided = method.predict(ramp, (8, 16), image)
    assert not torch.allclose(guided["disp"], plain["disp"])
    assert (guided["disp"] >= 1.0 / method.max_depth).all() and (guided["disp"] <= 1.0 / method.min_depth).all()
    torch.testing.assert_close(guided["depth"], 1.0 / guided["disp"])


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"alpha_guide_radius": -1}, "alpha_guide_radius"),
        ({"alpha_guide_radius": 1.5}, "alpha_guide_radius"),
        ({"alpha_guide_radius": 2, "alpha_guide_eps": 0}, "alpha_guide_eps"),
    ],
)
def test_alpha_guide_options_are_checked(options, match):
    with pytest.raises(ValueError, match=match):
        MixtureMethod(depth_range=LIMITS, **options)


def test_guides_need_the_image():
    _, raw = _step_scene()
    with pytest.raises(ValueError, match="alpha_guide_radius=2"):
        MixtureMethod(depth_range=LIMITS, alpha_guide_radius=2).predict(raw, (8, 16))
    with pytest.raises(ValueError, match="disp_guide_radius=1"):
        BaselineMethod(depth_range=LIMITS, disp_guide_radius=1).predict(raw[:, :1], (8, 16))
    with pytest.raises(ValueError, match="disp_guide_eps"):
        BaselineMethod(depth_range=LIMITS, disp_guide_eps=-1.0)


def _loss_inputs(channels: int) -> tuple:
    """One full-resolution scale of a random output and a random stereo pair (the values do not matter: the tests
    compare two ways of computing the same loss)."""
    generator = torch.Generator().manual_seed(5)
    raw = torch.randn(1, channels, 16, 24, generator=generator)
    target, source = torch.rand(2, 1, 3, 16, 24, generator=generator)
    transform = torch.eye(4).unsqueeze(0)
    transform[0, 0, 3] = -0.5
    K = torch.tensor([[[20.0, 0.0, 12.0], [0.0, 20.0, 8.0], [0.0, 0.0, 1.0]]])
    return raw, target, {"s": source}, {"s": transform}, K


def test_alpha_guide_training_trains_through_the_filter_of_alpha_logit_under_the_target():
    raw, target, sources, transforms, K = _loss_inputs(5)
    options = {"depth_range": LIMITS, "automask": False}
    on = MixtureMethod(**options, alpha_guide_radius=2, alpha_guide_eps=1e-2, alpha_guide_training=True)
    off = MixtureMethod(**options)
    filtered = raw.clone()
    filtered[:, 4:] = guided_filter(target, raw[:, 4:], 2, 1e-2)  # alpha = sigmoid(raw): its logit is raw
    trained = on([raw], target, sources, transforms, K)
    expected = off([filtered], target, sources, transforms, K)
    for key in ("loss", "loss/mu", "loss/alpha"):
        torch.testing.assert_close(trained[key], expected[key], rtol=1e-5, atol=1e-6)
    assert not torch.allclose(trained["loss/alpha"], off([raw], target, sources, transforms, K)["loss/alpha"])


def test_disp_guide_training_trains_the_baseline_through_the_filter_under_the_target():
    raw, target, sources, transforms, K = _loss_inputs(1)
    options = {"depth_range": LIMITS, "automask": False}
    on = BaselineMethod(**options, disp_guide_radius=2, disp_guide_eps=1e-2, disp_guide_training=True)
    off = BaselineMethod(**options)
    plain_decode = off.decode
    off.decode = lambda output: on._guided(plain_decode(output), target)  # noqa: SLF001 - the same filter by hand
    torch.testing.assert_close(
        on([raw], target, sources, transforms, K)["loss/photometric"],
        off([raw], target, sources, transforms, K)["loss/photometric"],
    )
    with pytest.raises(ValueError, match="disp_guide_training=true needs disp_guide_radius"):
        BaselineMethod(**options, disp_guide_training=True)
    with pytest.raises(ValueError, match="alpha_guide_training must be true or false"):
        MixtureMethod(**options, alpha_guide_radius=1, alpha_guide_training="yes")
