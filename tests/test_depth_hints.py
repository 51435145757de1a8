"""Stereo depth hints: the sweep finds a known disparity, its streaming bookkeeping equals a brute-force argmin, the
loss map is hand-checked, and both methods train only what the option says."""

from __future__ import annotations

import math

import pytest
import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate

from mixdepth.config import compose_config
from mixdepth.core.photometric import photometric_error
from mixdepth.core.propagation import warp
from mixdepth.losses.depth_hints import (
    StereoHint,
    hint_alpha_targets,
    hint_loss_map,
    left_right_consistent,
    nearest_to_hint,
    stereo_hint,
)
from mixdepth.losses.reprojection import INVALID_ERROR
from mixdepth.methods import BaselineMethod, MixtureMethod

HEIGHT, WIDTH, FOCAL, BASELINE = 24, 64, 50.0, 0.5
SHIFT_PER_DISP = FOCAL * BASELINE  # pixels of shift per unit of metric disparity
LIMITS = (1.5, 50.0)


def _texture(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """A smooth colour texture ``(3, H, W)`` that can be evaluated at any real ``x``."""
    channels = []
    for phase in (0.0, 1.3, 2.9):
        channels.append(
            0.5
            + 0.15 * torch.sin(0.9 * x + 0.3 * y + phase)
            + 0.15 * torch.sin(0.37 * x - 0.8 * y + 1.0 + phase)
            + 0.1 * torch.sin(1.1 * x + 0.2 * y - phase)
        )
    return torch.stack(channels)


def _stereo_pair(disparity_px: torch.Tensor) -> dict[str, torch.Tensor]:
    """Left target and right source of a rectified pair with the given per-pixel disparity ``(H, W)`` in pixels,
    built analytically: ``left(x) = right(x - d)`` (no interpolation involved)."""
    y, x = torch.meshgrid(
        torch.arange(HEIGHT, dtype=torch.float64), torch.arange(WIDTH, dtype=torch.float64), indexing="ij"
    )
    right = _texture(x, y)
    left = _texture(x - disparity_px.double(), y)
    K = torch.tensor([[FOCAL, 0.0, WIDTH / 2], [0.0, FOCAL, HEIGHT / 2], [0.0, 0.0, 1.0]])
    T = torch.eye(4)
    T[0, 3] = -BASELINE
    return {"target": left[None].float(), "source": right[None].float(), "K": K[None], "T": T[None]}


def _two_regions() -> torch.Tensor:
    disparity = torch.full((HEIGHT, WIDTH), 5.3)
    disparity[:, WIDTH // 2 :] = 9.6
    return disparity


def _interior() -> torch.Tensor:
    """Pixels away from the left border (no match) and from the step between the two regions."""
    x = torch.arange(WIDTH)[None, :].expand(HEIGHT, WIDTH)
    y = torch.arange(HEIGHT)[:, None].expand(HEIGHT, WIDTH)
    return (x >= 14) & ((x - WIDTH // 2).abs() > 3) & (y >= 1) & (y < HEIGHT - 1)


def test_the_sweep_finds_a_known_disparity_to_a_fraction_of_its_step():
    """Both regions' disparities are found to well under the 1 px step: the parabola refinement is doing work (an
    unrefined sweep is off by a median 0.41 px here, the refined one by 0.05 px)."""
    disparity = _two_regions()
    pair = _stereo_pair(disparity)
    hint = stereo_hint(pair["source"], pair["target"], pair["K"], pair["T"], LIMITS)
    found_px = hint.disp[0, 0] * SHIFT_PER_DISP
    error = (found_px - disparity)[_interior()].abs()
    assert error.median() < 0.12
    assert (error < 0.3).float().mean() > 0.9
    # No candidate can match in the first column, where even the smallest swept shift (0.5 px) leaves the right
    # image; the next column has a valid candidate.
    assert (hint.error[0, 0, :, 0] == INVALID_ERROR).all()
    assert (hint.error[0, 0, :, 1] < INVALID_ERROR).all()


def test_the_streamed_winner_and_its_refinement_equal_a_brute_force_sweep():
    """Two samples with different focal lengths and baselines: one disparity grid, fine enough for the wider one."""
    torch.manual_seed(0)
    target, source = torch.rand(2, 2, 3, 10, 24).unbind(0)
    K = torch.tensor([[20.0, 0.0, 12.0], [0.0, 20.0, 5.0], [0.0, 0.0, 1.0]]).repeat(2, 1, 1)
    K[1, 0, 0] = 26.0
    T = torch.eye(4).repeat(2, 1, 1)
    T[0, 0, 3], T[1, 0, 3] = -0.4, 0.5
    limits = (1.0, 20.0)
    hint = stereo_hint(source, target, K, T, limits)
    # Brute force: every candidate's cost kept, argmin, then the textbook parabola vertex through the neighbours.
    span_px = 26.0 * 0.5 * (1 / 1.0 - 1 / 20.0)  # the second sample's, the wider
    count = math.ceil(span_px) + 1
    disps = torch.linspace(1 / 20.0, 1 / 1.0, count)
    costs = []
    for d in disps:
        warped, valid = warp(source, torch.full((2, 1, 10, 24), float(d)), K, T)
        cost = photometric_error(warped, target)
        costs.append(torch.where(valid, cost, torch.full_like(cost, INVALID_ERROR)))
    costs = torch.cat(costs, dim=1)  # (B, D, H, W)
    best, index = costs.min(1)
    step = float(disps[1] - disps[0])
    coarse = disps[index]
    assert (hint.error[:, 0] <= best + 1e-6).all()
    # The hint lies within half a step of the brute-force winner.
    assert ((hint.disp[:, 0] - coarse).abs() <= 0.5 * step + 1e-6).all()
    # Where the refinement moved it, the move is the parabola's vertex through the brute-force neighbours.
    moved = (hint.disp[:, 0] - coarse).abs() > 1e-6
    assert moved[0].any() and moved[1].any()
    for b, r, c in moved.nonzero().tolist():
        k = int(index[b, r, c])
        left, centre, right = (float(costs[b, k + j, r, c]) for j in (-1, 0, 1))
        vertex = 0.5 * (left - right) / (left - 2 * centre + right)
        assert float(hint.disp[b, 0, r, c]) == pytest.approx(float(coarse[b, r, c]) + vertex * step, abs=1e-6)


def _occlusion_pair(d_bg: float, d_fg: float, start: int, stop: int) -> dict[str, torch.Tensor]:
    """A rectified pair of a textured band (columns ``[start, stop)`` of the left view, disparity ``d_fg`` px) in
    front of a textured background (``d_bg`` px), rendered by depth order: the right view shows the band where it
    lands and the background elsewhere, so the ``d_fg - d_bg`` background columns left of the band are hidden from
    it (a half-occlusion). Returns the pair as :func:`_stereo_pair` does, plus the true disparity and that strip."""
    y, x = torch.meshgrid(
        torch.arange(HEIGHT, dtype=torch.float64), torch.arange(WIDTH, dtype=torch.float64), indexing="ij"
    )

    def band(u: torch.Tensor) -> torch.Tensor:
        return 0.3 + 0.6 * _texture(2.1 * u + 7.0, y)

    left = torch.where((x >= start) & (x < stop), band(x), _texture(x, y))
    lands = x + d_fg
    right = torch.where((lands >= start) & (lands < stop), band(lands), _texture(x + d_bg, y))
    pair = _stereo_pair(torch.zeros(HEIGHT, WIDTH))
    truth = torch.full((HEIGHT, WIDTH), d_bg)
    truth[:, start:stop] = d_fg
    hidden = torch.zeros(WIDTH, dtype=torch.bool)
    hidden[math.ceil(start - (d_fg - d_bg)) : start] = True
    return {**pair, "target": left[None].float(), "source": right[None].float(), "truth": truth, "hidden": hidden}


BAND = (4.2, 11.5, 34, 50)  # background and band disparities (px), the band's first and last-but-one columns
ROWS = slice(1, HEIGHT - 1)  # away from the reflect-padded top and bottom rows


def test_a_shiftable_window_keeps_both_sides_of_an_edge_where_the_centred_one_smears_them():
    """At the band's outline (its two outer columns and the background's two next to them) the centred window mixes
    both surfaces; the best window containing each pixel lies on its own side."""
    pair = _occlusion_pair(*BAND)
    start, stop = BAND[2], BAND[3]
    edges = [start, start + 1, stop - 1, stop]
    inner = [*range(14, 26), *range(start + 3, stop - 3), *range(stop + 3, WIDTH - 2)]
    right_share = {}
    for window in ("centred", "shiftable"):
        hint = stereo_hint(pair["source"], pair["target"], pair["K"], pair["T"], LIMITS, window=window)
        right = ((hint.disp[0, 0] * SHIFT_PER_DISP - pair["truth"]).abs() < 0.5)[ROWS]
        right_share[window] = float(right[:, edges].float().mean())
        assert right[:, inner].float().mean() > 0.95  # away from the edges both find the truth
    # The shiftable hint's error is the training loss of the hint map itself (what "the hint wins" compares), not
    # its lower sweep cost.
    warped, valid = warp(pair["source"], hint.disp, pair["K"], pair["T"])
    loss_error = photometric_error(warped, pair["target"])
    torch.testing.assert_close(hint.error[valid], loss_error[valid], rtol=1e-5, atol=1e-6)
    assert right_share["centred"] < 0.6
    assert right_share["shiftable"] > 0.85


@pytest.mark.parametrize("window", ["centred", "shiftable"])
def test_the_left_right_check_drops_the_half_occlusion_and_keeps_the_rest(window):
    pair = _occlusion_pair(*BAND)
    inner = torch.zeros(WIDTH, dtype=torch.bool)
    inner[[*range(14, 26), *range(BAND[2] + 2, BAND[3] - 2), *range(BAND[3] + 2, WIDTH - 2)]] = True
    inputs = (pair["source"], pair["target"], pair["K"], pair["T"], LIMITS)
    unchecked = stereo_hint(*inputs, window=window)
    checked = stereo_hint(*inputs, window=window, lr_check_px=1.0)
    assert (unchecked.error[0, 0][ROWS][:, pair["hidden"]] < INVALID_ERROR).all()  # the sweep matches something
    kept = (checked.error[0, 0] < INVALID_ERROR)[ROWS]
    assert (~kept[:, pair["hidden"]]).float().mean() > 0.6
    assert kept[:, inner].float().mean() > 0.97
    # The check only drops: where it keeps the hint, the hint is the unchecked one.
    assert torch.equal(checked.disp, unchecked.disp)
    assert torch.equal(checked.error[0, 0][ROWS][kept], unchecked.error[0, 0][ROWS][kept])


def test_left_right_consistency_by_hand():
    """One row, a shift of 2 px per unit disparity: pixel x lands on x - 2 d in the partner."""
    K = torch.tensor([[2.0, 0.0, 3.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]])[None]
    T = torch.eye(4)[None].clone()
    T[0, 0, 3] = -1.0  # as in _stereo_pair: x_partner = x - fx * 1 * d
    disp = torch.tensor([0.01, 0.01, 1.0, 1.0, 1.0, 0.5]).view(1, 1, 1, 6)
    partner = torch.tensor([1.0, 1.0, 1.0, 3.0, 0.5, 0.5]).view(1, 1, 1, 6)
    agree = left_right_consistent(disp, partner, K, T, max_px=0.5)[0, 0, 0]
    # x=0 lands at -0.02 (out of view); x=1 at 0.98 (partner 1.0 against 0.01: 1.98 px off); x=2 on 0, x=3 on 1,
    # x=4 on 2 (partner 1.0: agree); x=5 on 4 (0.5: agrees). Column 3's 3.0 is read by nobody.
    assert agree.tolist() == [False, False, True, True, True, True]
    partner[0, 0, 0, 2] = 0.6  # x=4 now reads 0.6 against 1.0: 0.8 px apart
    assert left_right_consistent(disp, partner, K, T, max_px=0.5)[0, 0, 0].tolist()[4] is False
    assert left_right_consistent(disp, partner, K, T, max_px=1.0)[0, 0, 0].tolist()[4] is True


def test_the_methods_hint_follows_the_sweep_options():
    """With the left-right check the mixture's hint term leaves the half-occluded strip alone; without it, it pulls
    there as everywhere else (the methods pass ``hint_window`` and ``hint_lr_check_px`` on to the sweep)."""
    pair = _occlusion_pair(*BAND)
    raw = torch.zeros(1, 5, HEIGHT, WIDTH, requires_grad=True)
    inputs = (raw, pair["target"], {"s": pair["source"]}, {"s": pair["T"]}, pair["K"])
    options = {"depth_range": LIMITS, "automask": False, "hint_component": "nearest"}
    off = MixtureMethod(**options)
    pulled = {}
    for lr_check_px in (0.0, 1.0):
        on = MixtureMethod(**options, hint_weight=1.0, hint_window="shiftable", hint_lr_check_px=lr_check_px)
        assert on.hint_sweep.window == "shiftable" and on.hint_sweep.lr_check_px == lr_check_px
        grad = _hint_gradient(off, on, *inputs)
        pulled[lr_check_px] = (grad[0, :2] != 0).any(0)[ROWS]
    hidden = pair["hidden"]
    assert pulled[0.0][:, hidden].float().mean() > 0.9
    assert pulled[1.0][:, hidden].float().mean() < 0.4
    assert (pulled[1.0] <= pulled[0.0]).all()


@pytest.mark.parametrize(
    ("option", "value", "match"),
    [("hint_window", "wide", "hint_window"), ("hint_lr_check_px", -1.0, "hint_lr_check_px")],
)
def test_hint_sweep_options_are_checked(option, value, match):
    with pytest.raises(ValueError, match=match):
        MixtureMethod(depth_range=LIMITS, **{option: value})
    with pytest.raises(ValueError, match=match):
        BaselineMethod(depth_range=LIMITS, **{option: value})


def test_the_sweep_refuses_an_unrectified_pair_and_an_unbounded_range():
    pair = _stereo_pair(_two_regions())
    tilted = pair["T"].clone()
    tilted[0, 1, 3] = 0.1
    with pytest.raises(ValueError, match="rectified"):
        stereo_hint(pair["source"], pair["target"], pair["K"], tilted, LIMITS)
    with pytest.raises(ValueError, match="depth_range"):
        stereo_hint(pair["source"], pair["target"], pair["K"], pair["T"], (0.01, 100.0))  # 2500 px of disparity


def test_the_loss_map_counts_only_pixels_where_the_hint_wins():
    disp = torch.tensor([0.5, 0.5, 0.5, 0.2]).view(1, 1, 2, 2)
    hint = StereoHint(
        torch.tensor([0.25, 0.25, 0.25, 0.4]).view(1, 1, 2, 2),
        torch.tensor([0.1, 0.3, INVALID_ERROR, 0.1]).view(1, 1, 2, 2),
    )
    error = torch.full((1, 1, 2, 2), 0.2)
    expected = torch.tensor([math.log(2.0), 0.0, 0.0, math.log(2.0)]).view(1, 1, 2, 2)
    assert torch.allclose(hint_loss_map(disp, hint, error), expected)
    with pytest.raises(ValueError, match="disp and error"):
        hint_loss_map(disp, hint, error[..., :1])


@pytest.mark.parametrize("bad", [(0.0, 10.0), (5.0, 2.0)])
def test_the_sweep_names_bad_limits(bad):
    pair = _stereo_pair(_two_regions())
    with pytest.raises(ValueError, match="depth_limits"):
        stereo_hint(pair["source"], pair["target"], pair["K"], pair["T"], bad)


def _loss_inputs(channels: int, raw_value: float) -> tuple:
    pair = _stereo_pair(_two_regions())
    raw = torch.full((1, channels, HEIGHT, WIDTH), raw_value, requires_grad=True)
    return raw, pair["target"], {"s": pair["source"]}, {"s": pair["T"]}, pair["K"]


def _hint_gradient(method_off, method_on, raw, target, sources, transforms, K) -> torch.Tensor:
    """Gradient of the hint's part of the loss (the loss with hints minus the loss without) on the raw output."""
    extra = (
        method_on([raw], target, sources, transforms, K)["loss"]
        - method_off([raw], target, sources, transforms, K)["loss"]
    )
    (grad,) = torch.autograd.grad(extra, raw)
    return grad


def test_the_baseline_hint_pulls_the_disparity_towards_the_hint_where_it_wins():
    options = {"depth_range": LIMITS, "automask": False}
    off, on = BaselineMethod(**options), BaselineMethod(**options, hint_weight=1.0)
    raw, target, sources, transforms, K = _loss_inputs(1, 0.0)
    grad = _hint_gradient(off, on, raw, target, sources, transforms, K)
    disp = on.decode(raw.detach())
    hint = stereo_hint(sources["s"], target, K, transforms["s"], on.hint_sweep.depths)
    pulled = grad[0, 0] != 0
    assert pulled[_interior()].float().mean() > 0.9  # the flat start is photometrically worse nearly everywhere
    # A gradient step (raw - lr * grad) moves log disp towards log disp_hint: grad has the sign of the gap.
    gap = (disp.log() - hint.disp.log())[0, 0]
    assert (torch.sign(grad[0, 0][pulled]) == torch.sign(gap[pulled])).all()
    assert on([raw], target, sources, transforms, K)["stats/hint_used"] > 0.9


@pytest.mark.parametrize("rule", ["gate", "nearest"])
def test_the_mixture_hint_trains_one_component_per_pixel(rule):
    options = {"depth_range": LIMITS, "automask": False}
    off, on = MixtureMethod(**options), MixtureMethod(**options, hint_weight=1.0, hint_component=rule)
    raw, target, sources, transforms, K = _loss_inputs(5, 0.0)
    with torch.no_grad():
        raw[:, 1] = 1.5  # the two means apart, so the gate prefers one of them at each pixel
        raw[:, 1, :, WIDTH // 2 :] = -1.5  # and on the right half the other one is nearer the (nearer) truth
    grad = _hint_gradient(off, on, raw, target, sources, transforms, K)
    pulled = grad[0, :2] != 0  # the two mean channels
    assert pulled.any(dim=0)[_interior()].float().mean() > 0.3
    assert not (pulled[0] & pulled[1]).any()
    # Which component is pulled varies pixel by pixel, not a fixed channel.
    assert pulled[0].any() and pulled[1].any()
    if rule == "nearest":
        mu = on.decode(raw.detach()).mu[0]
        hint = stereo_hint(sources["s"], target, K, transforms["s"], on.hint_sweep.depths).disp[0, 0]
        second_nearer = (mu[1] / hint).log().abs() < (mu[0] / hint).log().abs()
        assert torch.equal(pulled[1], pulled[1] & second_nearer)
        assert torch.equal(pulled[0], pulled[0] & ~second_nearer)


def test_hint_alpha_teaches_alpha_the_component_nearer_the_hint():
    options = {"depth_range": LIMITS, "automask": False}
    off, on = MixtureMethod(**options), MixtureMethod(**options, hint_alpha=True)
    assert on.hint_weight == 0  # the selection's target alone, no hint term in L_mu
    raw, target, sources, transforms, K = _loss_inputs(5, 0.0)
    with torch.no_grad():
        raw[:, 1] = 1.5  # component 2 nearer the camera than component 1 everywhere
    grad = _hint_gradient(off, on, raw, target, sources, transforms, K)[0, 4]  # the alpha channel
    mu = on.decode(raw.detach()).mu[0]
    hint = stereo_hint(sources["s"], target, K, transforms["s"], on.hint_sweep.depths)
    second_nearer = (mu[1] / hint.disp[0, 0]).log().abs() < (mu[0] / hint.disp[0, 0]).log().abs()
    matched = hint.error[0, 0] < INVALID_ERROR
    assert second_nearer[matched].any() and (~second_nearer)[matched].any()
    # Descending the loss raises alpha (selects component 2) where component 2 is nearer the hint, compared with
    # the plain target (unchanged where w already is that one-hot choice); zero where the sweep found no match.
    changed = grad != 0
    assert (changed & second_nearer).any() and (changed & ~second_nearer).any()
    assert (grad[changed & second_nearer] < 0).all()
    assert (grad[changed & ~second_nearer] > 0).all()
    assert not changed[~matched].any()


def test_hint_alpha_targets_defer_to_a_decided_w_by_hand():
    """Four pixels: matched with w undecided (the hint's choice), matched with w decided against the hint (w's
    choice), unmatched with w undecided (the given targets), unmatched with w decided (w's choice)."""
    mu = torch.tensor([[0.1, 0.1, 0.1, 0.1], [0.5, 0.5, 0.5, 0.5]]).view(1, 2, 1, 4)
    matched, unmatched = 0.0, INVALID_ERROR
    hint = StereoHint(
        torch.full((1, 1, 1, 4), 0.45), torch.tensor([matched, matched, unmatched, unmatched]).view(1, 1, 1, 4)
    )
    w2 = torch.tensor([0.7, 0.1, 0.6, 0.85])  # |w_2 - w_1| = 0.4, 0.8, 0.2, 0.7
    weights = torch.stack([1 - w2, w2]).view(1, 2, 1, 4)
    given = torch.full((1, 2, 1, 4), 0.5)
    second = torch.tensor([1.0, 1.0, 0.5, 0.5])  # the hint (nearer component 2) where matched, given elsewhere
    torch.testing.assert_close(hint_alpha_targets(mu, hint, given)[0, 1, 0], second)
    deferred = hint_alpha_targets(mu, hint, given, weights, decided=0.6)
    torch.testing.assert_close(deferred[0, 1, 0], torch.tensor([1.0, 0.0, 0.5, 1.0]))
    torch.testing.assert_close(deferred.sum(1), torch.ones(1, 1, 4))
    assert torch.equal(hint_alpha_targets(mu, hint, given, weights, decided=0.9), hint_alpha_targets(mu, hint, given))
    with pytest.raises(ValueError, match="hint_alpha_decided_w"):
        MixtureMethod(depth_range=LIMITS, hint_alpha_decided_w=0.6)  # without hint_alpha


def test_hint_alpha_decided_w_changes_alpha_only_where_w_is_decided_against_the_hint(captured_weights):
    options = {"depth_range": LIMITS, "automask": False, "hint_alpha": True}
    plain, deferring = MixtureMethod(**options), MixtureMethod(**options, hint_alpha_decided_w=0.3)
    raw, target, sources, transforms, K = _loss_inputs(5, 0.0)
    with torch.no_grad():
        raw[:, 1] = 1.5  # the two means apart, so that w is decided at textured pixels
    grad = _hint_gradient(plain, deferring, raw, target, sources, transforms, K)[0, 4]  # the alpha channel
    weights = captured_weights[0][0]
    mu = plain.decode(raw.detach()).mu[0]
    hint = stereo_hint(sources["s"], target, K, transforms["s"], plain.hint_sweep.depths)
    hint_second = (mu[1] / hint.disp[0, 0]).log().abs() < (mu[0] / hint.disp[0, 0]).log().abs()
    matched = hint.error[0, 0] < INVALID_ERROR
    sure = (weights[1] - weights[0]).abs() >= 0.3
    overruled = sure & matched & ((weights[1] >= weights[0]) != hint_second)
    changed = grad != 0
    assert overruled.any() and changed.any()
    assert not changed[~overruled].any()  # same target wherever w is undecided or agrees with the hint
    # Descending the loss now moves alpha towards w's choice where it overrules the hint.
    w_second = weights[1] >= weights[0]
    assert (grad[changed & w_second] < 0).all() and (grad[changed & ~w_second] > 0).all()


def test_nearest_to_hint_by_hand():
    mu = torch.tensor([[0.1, 0.4], [0.5, 0.3]]).view(1, 2, 1, 2)  # pixel 1: (0.1, 0.5), pixel 2: (0.4, 0.3)
    hint = StereoHint(torch.tensor([0.3, 0.2]).view(1, 1, 1, 2), torch.zeros(1, 1, 1, 2))
    # pixel 1: |log 0.1/0.3| = 1.10 > |log 0.5/0.3| = 0.51 -> component 2; pixel 2: log 2 > log 1.5 -> component 2
    expected = torch.tensor([[0.0, 0.0], [1.0, 1.0]]).view(1, 2, 1, 2)
    assert torch.equal(nearest_to_hint(mu, hint), expected)
    hint = StereoHint(torch.tensor([0.12, 0.5]).view(1, 1, 1, 2), torch.zeros(1, 1, 1, 2))
    assert torch.equal(nearest_to_hint(mu, hint), torch.tensor([[1.0, 1.0], [0.0, 0.0]]).view(1, 2, 1, 2))


def test_hints_without_a_stereo_partner_are_refused():
    method = BaselineMethod(depth_range=LIMITS, hint_weight=1.0)
    raw, target, _, _, K = _loss_inputs(1, 0.0)
    frame = {"-1": target.clone()}
    with pytest.raises(ValueError, match="hint_weight"):
        method([raw], target, frame, {"-1": torch.eye(4)[None]}, K)
    with pytest.raises(ValueError, match="hint_weight"):
        BaselineMethod(hint_weight=-1.0)


TINY = ["encoder=convnext_atto", "data.height=64", "data.width=96", "data.batch_size=2", "data.train_samples=2"]


@pytest.mark.parametrize(
    ("model", "option"),
    [("baseline", "model.hint_weight=1.0"), ("mixture", "model.hint_weight=1.0"), ("mixture", "model.hint_alpha=true")],
)
def test_a_monocular_run_with_hints_is_refused_before_training(tmp_path, model, option):
    cfg = compose_config("train", [*TINY, "mode=M", f"model={model}", option], tmp_path)
    with pytest.raises(InstantiationException, match="mode S or MS"):
        instantiate(cfg.system)


@pytest.mark.parametrize("sweep", [[], ["model.hint_window=shiftable", "model.hint_lr_check_px=1.0"]])
def test_a_stereo_run_with_hints_logs_the_hint_term(tmp_path, sweep):
    cfg = compose_config("train", [*TINY, "mode=S", "model=mixture", "model.hint_weight=1.0", *sweep], tmp_path)
    system = instantiate(cfg.system)
    if sweep:
        assert system.method.hint_sweep.window == "shiftable" and system.method.hint_sweep.lr_check_px == 1.0
    datamodule = instantiate(cfg.data.datamodule)
    datamodule.setup("fit")
    losses = system.compute_losses(next(iter(datamodule.train_dataloader())))
    assert losses["loss/hint"] > 0 and 0 < losses["stats/hint_used"] <= 1
