"""The colour-guided filter (He, Sun and Tang, ECCV 2010): a map re-drawn as a local linear function of the image.

Inside every ``(2r + 1)^2`` window the output is ``q = a^T I + b``, with ``(a, b)`` the ridge regression of the
input map ``p`` on the guide's colours ``I`` (``eps`` penalises ``|a|^2``); each pixel then averages the
coefficients of the windows that contain it. Where the window's colours do not explain ``p`` the output is the
window mean; where ``p`` changes across a colour edge the output changes *at* that edge. That is what matting uses
it for (a coarse foreground mask snapped to the image's outlines), and what this project offers for alpha
(``model.alpha_guide_radius``): research log section 28 (``docs/results/synthetic.md``) found alpha's 0.5 crossing a
pixel or so off the object outlines while both components hold sharp hypotheses, i.e. a coarse matte.

Windows are truncated at the image border and averaged over the pixels they hold (He et al.'s normalised box).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["box_mean", "guided_filter"]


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
    size = 2 * radius + 1
    return F.avg_pool2d(x, size, stride=1, padding=radius, count_include_pad=False)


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
        raise ValueError(f"need guide (B, C, H, W) and source (B, 1, H, W), got {tuple(guide.shape)}, {tuple(source.shape)}")
    if guide.shape[0] != source.shape[0] or guide.shape[-2:] != source.shape[-2:]:
        raise ValueError(f"guide {tuple(guide.shape)} and source {tuple(source.shape)} differ in batch or size")
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not eps > 0:
        raise ValueError(f"eps must be a number > 0, got {eps!r}")
    channels = guide.shape[1]
    image = guide.double()
    p = source.double()
    mean_i = box_mean(image, radius)
    mean_p = box_mean(p, radius)
    cov_ip = box_mean(image * p, radius) - mean_i * mean_p
    rows, cols = torch.triu_indices(channels, channels)
    products = torch.cat([image[:, r : r + 1] * image[:, c : c + 1] for r, c in zip(rows.tolist(), cols.tolist())], 1)
    moments = box_mean(products, radius)
    batch, _, height, width = image.shape
    sigma = image.new_zeros(batch, height, width, channels, channels)
    for index, (r, c) in enumerate(zip(rows.tolist(), cols.tolist())):
        value = moments[:, index] - mean_i[:, r] * mean_i[:, c]
        sigma[..., r, c] = value
        sigma[..., c, r] = value
    sigma = sigma + eps * torch.eye(channels, dtype=image.dtype, device=image.device)
    a = torch.linalg.solve(sigma, cov_ip.permute(0, 2, 3, 1).unsqueeze(-1)).squeeze(-1).permute(0, 3, 1, 2)
    b = mean_p - (a * mean_i).sum(1, keepdim=True)
    q = (box_mean(a, radius) * image).sum(1, keepdim=True) + box_mean(b, radius)
    return q.to(source.dtype)
