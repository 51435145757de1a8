"""The colour-guided filter (He, Sun and Tang, ECCV 2010): a map re-drawn as a local linear function of the image.

Inside every ``(2r + 1)^2`` window the output is ``q = a^T I + b``, with ``(a, b)`` the ridge regression of the
input map ``p`` on the guide's colours ``I`` (``eps`` penalises ``|a|^2``); each pixel then averages the
coefficients of the windows that contain it. Where the window's colours do not explain ``p`` the output is the
window mean; where ``p`` changes across a colour edge the output changes *at* that edge. That is what matting uses
it for (a coarse foreground mask snapped to the image's outlines), and what this project offers for alpha
(``model.alpha_guide_radius``): the research log (``docs/results/synthetic.md``, sections 25-27) found alpha's 0.5
crossing a pixel or so off the object outlines while both components hold sharp hypotheses, i.e. a coarse matte;
section 28 measures the filter.

Windows are truncated at the image border and averaged over the pixels they hold (He et al.'s normalised box),
from cumulative sums, so a radius of 8 costs what a radius of 1 does.
"""

from __future__ import annotations

import torch

__all__ = ["box_mean", "guided_filter", "keep_known"]


def box_mean(x: torch.Tensor, radius: int) -> torch.Tensor:
    """Mean over the ``(2 radius + 1)^2`` window around each pixel, truncated at the border.

    Args:
        x: ``(B, C, H, W)``.
        radius: window radius ``>= 1``.

    Returns:
        ``(B, C, H, W)``.
    """
    if x.ndim != 4:
        raise ValueError(f"box_mean needs (B, C, H, W), got {tuple(x.shape)}")
    if isinstance(radius, bool) or not isinstance(radius, int) or radius < 1:
        raise ValueError(f"radius must be an integer >= 1, got {radius!r}")
    return _window_sums(_window_sums(x, radius, -1), radius, -2)


def _window_sums(x: torch.Tensor, radius: int, dim: int) -> torch.Tensor:
    """Mean over ``[i - radius, i + radius]`` along ``dim``, truncated at the ends, from a cumulative sum: the cost
    does not grow with the radius (a pooling kernel's does, with its square)."""
    length = x.shape[dim]
    radius = min(radius, length - 1)  # a wider window holds the whole line wherever it is, as this one does
    cumulative = x.cumsum(dim)
    # padded[k] = (sum of the first clamp(k - radius, 0, length) elements): then every window's sum is
    # padded[i + 2 radius + 1] - padded[i], two slices, whichever end truncates it.
    padded = torch.cat(
        [
            torch.zeros_like(x.narrow(dim, 0, 1)).expand_as(x.narrow(dim, 0, radius + 1)),
            cumulative,
            cumulative.narrow(dim, length - 1, 1).expand_as(x.narrow(dim, 0, radius)),
        ],
        dim,
    )
    sums = padded.narrow(dim, 2 * radius + 1, length) - padded.narrow(dim, 0, length)
    positions = torch.arange(length, device=x.device)
    counts = ((positions + radius + 1).clamp(max=length) - (positions - radius).clamp(min=0)).to(x.dtype)
    shape = [1] * x.ndim
    shape[dim] = length
    return sums / counts.view(shape)


def guided_filter(guide: torch.Tensor, source: torch.Tensor, radius: int, eps: float) -> torch.Tensor:
    """``source`` filtered under the colour ``guide`` (He et al. 2010, their eqs. 5-8 with a colour guide).

    Per window ``k``: ``a_k = (Sigma_k + eps U)^{-1} cov_k(I, p)``, ``b_k = mean_k(p) - a_k^T mean_k(I)``; per pixel
    ``q_i = mean_{k ∋ i}(a_k)^T I_i + mean_{k ∋ i}(b_k)``. Computed in float64 (the 3x3 solve of a nearly flat
    window is ill-conditioned at small ``eps``) and returned in ``source``'s dtype.

    Args:
        guide: ``(B, C, H, W)`` image, ``C`` colour channels (1 or 3 as a rule), values of order 1 (``[0, 1]``).
        source: ``(B, 1, H, W)`` map to filter.
        radius: window radius ``>= 1``.
        eps: ridge penalty ``> 0`` in the guide's squared units: colour variations well below ``sqrt(eps)`` are
            treated as flat.

    Returns:
        ``(B, 1, H, W)`` filtered map.
    """
    if guide.ndim != 4 or source.ndim != 4 or source.shape[1] != 1:
        shapes = f"{tuple(guide.shape)}, {tuple(source.shape)}"
        raise ValueError(f"need guide (B, C, H, W) and source (B, 1, H, W), got {shapes}")
    if guide.shape[0] != source.shape[0] or guide.shape[-2:] != source.shape[-2:]:
        raise ValueError(f"guide {tuple(guide.shape)} and source {tuple(source.shape)} differ in batch or size")
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not eps > 0:
        raise ValueError(f"eps must be a number > 0, got {eps!r}")
    channels = guide.shape[1]
    image = guide.double()
    p = source.double()
    pairs = [(r, c) for r in range(channels) for c in range(r, channels)]
    products = [image[:, r : r + 1] * image[:, c : c + 1] for r, c in pairs]
    # One box pass over every moment the windows need: mean I, mean p, mean I p, mean I I^T (upper triangle).
    means = box_mean(torch.cat([image, p, image * p, *products], 1), radius)
    mean_i, mean_p = means[:, :channels], means[:, channels : channels + 1]
    cov_ip = means[:, channels + 1 : 2 * channels + 1] - mean_i * mean_p
    sigma = {
        (r, c): means[:, 2 * channels + 1 + index] - mean_i[:, r] * mean_i[:, c] + (eps if r == c else 0.0)
        for index, (r, c) in enumerate(pairs)
    }
    a = _solve_symmetric(sigma, cov_ip)
    b = mean_p - (a * mean_i).sum(1, keepdim=True)
    smoothed = box_mean(torch.cat([a, b], 1), radius)
    q = (smoothed[:, :channels] * image).sum(1, keepdim=True) + smoothed[:, channels:]
    return q.to(source.dtype)


def _solve_symmetric(sigma: dict[tuple[int, int], torch.Tensor], rhs: torch.Tensor) -> torch.Tensor:
    """Per pixel ``x = Sigma^{-1} rhs`` for a symmetric positive definite ``Sigma`` given by its upper triangle
    ``sigma[(r, c)]`` ``(B, H, W)`` (``r <= c``) and ``rhs`` ``(B, C, H, W)``: closed form for one and three
    channels (the adjugate, element-wise: several times faster than a batched LAPACK solve of 3x3 systems),
    ``torch.linalg.solve`` otherwise."""
    channels = rhs.shape[1]
    if channels == 1:
        return rhs / sigma[(0, 0)].unsqueeze(1)
    if channels == 3:
        a, b, c, d, e, f = (sigma[key] for key in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)))
        cof_aa, cof_ab, cof_ac = d * f - e * e, c * e - b * f, b * e - c * d
        cof_bb, cof_bc, cof_cc = a * f - c * c, b * c - a * e, a * d - b * b
        det = a * cof_aa + b * cof_ab + c * cof_ac
        x, y, z = rhs.unbind(1)
        return torch.stack(
            [
                cof_aa * x + cof_ab * y + cof_ac * z,
                cof_ab * x + cof_bb * y + cof_bc * z,
                cof_ac * x + cof_bc * y + cof_cc * z,
            ],
            1,
        ) / det.unsqueeze(1)
    rows = [torch.stack([sigma[min(r, c), max(r, c)] for c in range(channels)], -1) for r in range(channels)]
    matrix = torch.stack(rows, -2)
    return torch.linalg.solve(matrix, rhs.permute(0, 2, 3, 1).unsqueeze(-1)).squeeze(-1).permute(0, 3, 1, 2)


def keep_known(matte: torch.Tensor, filtered: torch.Tensor, known: float) -> torch.Tensor:
    """A matting trimap drawn from a soft matte's own confidence: where ``|2 matte - 1| >= known`` (the trimap's
    known region) a pixel keeps ``matte``; elsewhere (the unknown band) it takes ``filtered``.

    Matting runs its filter only on the unknown band of a trimap; here the band is where the matte itself is
    undecided, so a decisive choice is not smeared across an outline by a window that reaches over it.

    Args:
        matte: ``(B, 1, H, W)`` in ``[0, 1]``.
        filtered: ``(B, 1, H, W)``, e.g. ``matte`` through :func:`guided_filter`.
        known: confidence ``> 0`` from which a pixel is known (above 1: none is, ``filtered`` everywhere).

    Returns:
        ``(B, 1, H, W)``.
    """
    if matte.shape != filtered.shape:
        raise ValueError(f"matte {tuple(matte.shape)} and filtered {tuple(filtered.shape)} differ")
    if isinstance(known, bool) or not isinstance(known, (int, float)) or known <= 0:
        raise ValueError(f"known must be a number above 0, got {known!r}")
    return torch.where((2 * matte - 1).abs() >= known, matte, filtered)
