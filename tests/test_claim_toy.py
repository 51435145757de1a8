"""The paper's claim in miniature: a disparity mixture gives a sharp boundary where a single disparity blurs it.

Toy: a rectified stereo pair (source = right camera, ``T`` translation ``(-b, 0, 0)``, so ``u_src = u - fx b d``)
of two fronto-parallel textured planes: a foreground at disparity ``D_FG`` covering ``u < edge`` in the target and
a background at ``D_BG`` elsewhere. Both images are rendered by supersampling each pixel's footprint (anti-aliasing),
so the pixel that contains the edge has a blended colour. With the source on the right and the foreground on the
left, every target pixel is visible in the source (no occlusion), so the true disparity is the only consistent one.

The per-pixel free parameters are optimised directly with Adam (no network), but at 1/4 of the image resolution and
upsampled bilinearly, exactly like a decoder's coarse output. That representation is the point: with free
parameters at full resolution nothing couples neighbouring disparities except the 3x3 SSIM window, and the baseline
is as sharp as the mixture. A smooth representation cannot hold a step in a single disparity map (it ramps between
two coarse samples), whereas the mixture can keep two smooth components and let ``alpha`` create the step
(paper Section 3, Fig. "Depth distribution along a single row").
"""

from __future__ import annotations

import math

import pytest
import torch

from mixdepth.methods import BaselineMethod, MixtureMethod

HEIGHT, WIDTH = 12, 48
FX, BASELINE = 40.0, 0.1  # image shift in pixels = FX * BASELINE * d = 4 d
D_FG, D_BG = 0.75, 0.25  # shifts of 3 px and 1 px
SUPERSAMPLING = 16
COARSE = 4  # parameters live at 1/4 resolution
STEPS, LEARNING_RATE = 300, 0.1
MIN_DISP, MAX_DISP = 0.01, 10.0  # the methods' defaults: depth in [0.1, 100]
# Columns u < 3 warp outside the source and stay untrained; the coarse samples there drag the first two coarse
# cells, so the checks start at column 8 (the border is not what this test is about).
FIRST_VALID_COLUMN = 8


pytestmark = pytest.mark.usefixtures("single_thread")


def _texture(a: torch.Tensor, v: torch.Tensor, seed: int, base: tuple[float, float, float]) -> torch.Tensor:
    """``(3, ...)`` smooth colour texture on a plane, as a function of the plane coordinate ``a`` and the row ``v``."""
    generator = torch.Generator().manual_seed(seed)
    channels = []
    for c in range(3):
        value = torch.full_like(a, base[c])
        for _ in range(4):
            period, tilt, phase = torch.rand(3, generator=generator, dtype=torch.float64).tolist()
            period, tilt, phase = 5 + 7 * period, 1.2 * (tilt - 0.5), 2 * math.pi * phase
            direction = a * math.cos(tilt) + v * math.sin(tilt)
            value = value + 0.07 * torch.sin(2 * math.pi / period * direction + phase)
        channels.append(value)
    return torch.stack(channels)


def _render(edge: float, view: str) -> torch.Tensor:
    """``(1, 3, H, W)`` float32 anti-aliased image of the two-plane scene seen from ``view`` ("target"/"source")."""
    samples = (torch.arange(WIDTH * SUPERSAMPLING, dtype=torch.float64) + 0.5) / SUPERSAMPLING - 0.5
    x, v = torch.meshgrid(samples, torch.arange(HEIGHT, dtype=torch.float64), indexing="xy")  # (H, W * S)
    if view == "target":
        a_fg, a_bg = x, x
    else:  # a plane point at target column a appears at a - FX * BASELINE * d in the source
        a_fg, a_bg = x + FX * BASELINE * D_FG, x + FX * BASELINE * D_BG
    foreground = a_fg < edge  # the nearer plane wins where both are hit
    fg = _texture(a_fg, v, seed=1, base=(0.75, 0.55, 0.35))
    bg = _texture(a_bg, v, seed=2, base=(0.30, 0.45, 0.60))
    scene = torch.where(foreground, fg, bg)
    return scene.reshape(3, HEIGHT, WIDTH, SUPERSAMPLING).mean(-1)[None].float()


def _problem(edge: float):
    target, source = _render(edge, "target"), _render(edge, "source")
    K = torch.tensor([[[FX, 0.0, (WIDTH - 1) / 2], [0.0, FX, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]]])
    T = torch.eye(4)[None].clone()
    T[0, 0, 3] = -BASELINE
    return target, {"s": source}, {"s": T}, K


def _logit(disparity: float) -> float:
    fraction = (disparity - MIN_DISP) / (MAX_DISP - MIN_DISP)
    return math.log(fraction / (1 - fraction))


def _fit(method: torch.nn.Module, raw: torch.Tensor, edge: float) -> dict[str, torch.Tensor]:
    target, sources, transforms, K = _problem(edge)
    raw = raw.clone().requires_grad_()
    optimiser = torch.optim.Adam([raw], lr=LEARNING_RATE)
    for _ in range(STEPS):
        optimiser.zero_grad()
        method([raw], target, sources, transforms, K)["loss"].backward()
        optimiser.step()
    with torch.no_grad():
        return method.predict(raw, (HEIGHT, WIDTH))


def _fit_mixture(edge: float, ssim_weight: float, ssim_context: str = "component") -> dict[str, torch.Tensor]:
    # Both components start at the same plausible depth, a little apart (+-10 %) so that they can specialise.
    middle = 0.5 * (D_FG + D_BG)
    raw = torch.zeros(1, 5, HEIGHT // COARSE, WIDTH // COARSE)
    raw[:, 0], raw[:, 1] = _logit(1.1 * middle), _logit(0.9 * middle)
    method = MixtureMethod(init_depth=None, automask=False, ssim_weight=ssim_weight, ssim_context=ssim_context)
    return _fit(method, raw, edge)


def _fit_baseline(edge: float, ssim_weight: float) -> dict[str, torch.Tensor]:
    raw = torch.full((1, 1, HEIGHT // COARSE, WIDTH // COARSE), _logit(0.5 * (D_FG + D_BG)))
    method = BaselineMethod(init_depth=None, automask=False, ssim_weight=ssim_weight)
    return _fit(method, raw, edge)


def _truth(edge: float) -> torch.Tensor:
    return torch.where(torch.arange(WIDTH) < edge, D_FG, D_BG).float()


def _intermediate(disp: torch.Tensor) -> torch.Tensor:
    """Pixels more than 10 % of the gap away from both true disparities."""
    gap = D_FG - D_BG
    return (disp - D_BG > 0.1 * gap) & (D_FG - disp > 0.1 * gap)


def _assert_sharp_and_correct(mixture: dict[str, torch.Tensor], edge: float) -> None:
    truth = _truth(edge)
    columns = torch.arange(WIDTH)
    valid = (columns >= FIRST_VALID_COLUMN) & (columns < WIDTH - 1)
    edge_column = int(math.floor(edge + 0.5))  # the pixel whose footprint the edge crosses (majority side = truth)
    selected = mixture["disp"][0, 0]
    relative = ((selected - truth) / truth).abs()
    # Sharp: no intermediate disparity anywhere, the blended edge pixel included.
    assert not _intermediate(selected[:, valid]).any(), f"mixture has intermediate disparities:\n{selected}"
    # Correct on both sides within 5 %, including the full pixels adjacent to the edge; the blended edge pixel
    # within 10 % of its majority side.
    others = valid & (columns != edge_column)
    assert relative[:, others].max() < 0.05, f"max relative error {relative[:, others].max():.3f}\n{selected}"
    assert relative[:, edge_column].max() < 0.10, f"edge pixel: {selected[:, edge_column]}"
    # The two components split onto the two depths on both sides of the edge (medians over rows): the selected one
    # is trained there, the other is only carried across by the shared coarse samples, so it may lag more.
    mu = mixture["mu"][0].median(dim=1).values  # (2, W)
    for column in (int(math.floor(edge)), int(math.floor(edge)) + 1):
        high, low = mu[:, column].max(), mu[:, column].min()
        assert abs(high - D_FG) < 0.1 * D_FG, f"column {column}: components {mu[:, column].tolist()}"
        assert abs(low - D_BG) < 0.25 * D_BG, f"column {column}: components {mu[:, column].tolist()}"
    # alpha picks the foreground component left of the edge pixel and the background one right of it (checked
    # near the edge: far from it both components may sit on the same depth and alpha is then irrelevant).
    fg_component = int(mu[:, int(math.floor(edge))].argmax())
    alpha = mixture["alpha"][0, 0]
    picks_fg = (alpha < 0.5) if fg_component == 0 else (alpha >= 0.5)
    near = (columns - edge).abs() < 4
    assert picks_fg[:, near & (columns < edge_column)].all()
    assert not picks_fg[:, near & (columns > edge_column)].any()


def _assert_baseline_blurs(baseline: dict[str, torch.Tensor], edge: float) -> None:
    disp = baseline["disp"][0, 0]
    band = slice(int(math.floor(edge)) - 3, int(math.floor(edge)) + 4)
    intermediate = _intermediate(disp[:, band])
    # Every row has intermediate disparities at the edge: the coarse single-disparity map can only ramp.
    assert intermediate.any(dim=1).all(), f"baseline is sharp here:\n{disp[:, band]}"
    # Two coarse cells away from the edge it is as accurate as the mixture: the blur is not a failure to fit.
    truth = _truth(edge)
    far = (torch.arange(WIDTH) - edge).abs() > 2 * COARSE
    far[:FIRST_VALID_COLUMN] = False
    assert (((disp - truth) / truth).abs()[:, far]).max() < 0.05


@pytest.mark.parametrize("edge", [21.6, 23.4])  # on a coarse sample (21.5) and between two (21.5, 25.5)
def test_mixture_separates_where_baseline_blurs_l1(edge):
    # Photometric error without SSIM (ssim_weight = 0, pure L1) for both methods: see the SSIM test below.
    _assert_sharp_and_correct(_fit_mixture(edge, ssim_weight=0.0), edge)
    _assert_baseline_blurs(_fit_baseline(edge, ssim_weight=0.0), edge)


@pytest.mark.xfail(
    reason=(
        "With the default SSIM term (3x3 window) each component's error at a pixel next to the edge depends on the "
        "same component's disparity across the edge: training the selected component there also drags the other "
        "side of that component towards the neighbour's depth, and L_sigma inflates the error variance of these "
        "straddling windows, which softens w and alpha. In this toy the mixture then keeps some intermediate "
        "disparities at the edge (about half as many as the baseline), even from an oracle initialisation."
    ),
    strict=False,
)
def test_mixture_separates_where_baseline_blurs_default_loss():
    edge = 23.4
    _assert_baseline_blurs(_fit_baseline(edge, ssim_weight=0.85), edge)
    _assert_sharp_and_correct(_fit_mixture(edge, ssim_weight=0.85), edge)


@pytest.mark.parametrize("edge", [21.6, 23.4])
def test_selected_ssim_context_keeps_the_edge_sharp_with_the_default_loss(edge):
    # The SSIM coupling of the test above, removed by filling each component's window from the selected image
    # (model.ssim_context=selected): no intermediate disparity is left, where the paper's form keeps some.
    columns = torch.arange(WIDTH)
    valid = (columns >= FIRST_VALID_COLUMN) & (columns < WIDTH - 1)
    selected = _fit_mixture(edge, ssim_weight=0.85, ssim_context="selected")["disp"][0, 0]
    paper = _fit_mixture(edge, ssim_weight=0.85)["disp"][0, 0]
    assert _intermediate(paper[:, valid]).any(), "the paper's form is sharp here: the mechanism is not shown"
    assert not _intermediate(selected[:, valid]).any(), f"intermediate disparities left:\n{selected}"
    # Correct on both sides: within 5 % away from the edge and from the border (SSIM's window reaches 2-3 px
    # further into the untrained border columns than L1), within 15 % on the blended edge pixel and beside it.
    relative = ((selected - _truth(edge)) / _truth(edge)).abs()
    near_edge = (columns - edge).abs() <= 2
    away = (columns >= FIRST_VALID_COLUMN + 4) & (columns < WIDTH - 1) & ~near_edge
    assert relative[:, away].max() < 0.05, f"max relative error {relative[:, away].max():.3f}"
    assert relative[:, near_edge].max() < 0.15, f"edge pixels: {selected[:, near_edge]}"
