"""The output parametrisation of disparity: a sigmoid mapped to ``[1/max_depth, 1/min_depth]`` (Monodepth2's
scaled disparity), the range it spans chosen from the data's depth range, and the logit offset at which a raw
output of 0 means the starting depth (issue 11's third difference: the data's depths should span most of the
sigmoid). Shared by both methods; metric depth stays at every interface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

__all__ = [
    "LEGACY_RANGE",
    "OutputRange",
    "component_logit_offsets",
    "disparity_from_logits",
    "disparity_logit_offset",
    "output_range",
    "parse_depth_range",
]


def disparity_from_logits(logits: torch.Tensor, min_depth: float, max_depth: float) -> torch.Tensor:
    """Map raw logits to disparity in ``[1/max_depth, 1/min_depth]`` through a sigmoid.

    Args:
        logits: ``(B, K, H, W)`` raw network output.
        min_depth, max_depth: depth range, ``0 < min_depth < max_depth``.

    Returns:
        ``(B, K, H, W)`` disparity.
    """
    if not 0 < min_depth < max_depth:
        raise ValueError(f"need 0 < min_depth < max_depth, got min_depth={min_depth}, max_depth={max_depth}")
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    return min_disp + (max_disp - min_disp) * torch.sigmoid(logits)


def disparity_logit_offset(init_depth: float | None, min_depth: float, max_depth: float) -> float:
    """Logit added to the raw disparity output so that a raw 0 means ``init_depth``.

    With a metric stereo baseline, the sigmoid's mid-range disparity (depth ~0.2 m for ``[0.1, 100]`` m) moves every
    pixel out of the partner image, leaving no photometric signal at the start of training; starting at a plausible
    depth avoids that. ``None`` keeps the plain sigmoid (offset 0).
    """
    if init_depth is None:
        return 0.0
    if not min_depth < init_depth < max_depth:
        raise ValueError(f"init_depth must lie in ({min_depth}, {max_depth}), got {init_depth}")
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    fraction = (1.0 / init_depth - min_disp) / (max_disp - min_disp)
    return math.log(fraction / (1.0 - fraction))


@dataclass(frozen=True)
class OutputRange:
    """Resolved output parametrisation: the disparity sigmoid spans ``[1/max_depth, 1/min_depth]`` and a raw output of
    0 means ``init_depth`` (``None``: the sigmoid's mid-range)."""

    min_depth: float
    max_depth: float
    init_depth: float | None

    @property
    def logit_offset(self) -> float:
        """See :func:`disparity_logit_offset`."""
        return disparity_logit_offset(self.init_depth, self.min_depth, self.max_depth)


# Without a data depth range the output keeps the fixed defaults of the first releases (and of Monodepth2's metric
# range): a [0.1, 100] m sigmoid starting at 10 m.
LEGACY_RANGE = OutputRange(0.1, 100.0, 10.0)


def parse_depth_range(value: object, name: str = "depth_range") -> tuple[float, float]:
    """``value`` as a depth range ``(min, max)`` in metres with ``0 < min < max``.

    Raises:
        ValueError: naming ``name`` (a config key, a file's key) when ``value`` is not two such numbers.
    """
    message = f"{name} must be [min, max] with 0 < min < max (metres), got {value!r}"
    try:
        low, high = (float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError) as error:
        raise ValueError(message) from error
    if not 0 < low < high:
        raise ValueError(message)
    return low, high


def output_range(
    depth_range: tuple[float, float] | list[float] | None = None,
    margin: float = 2.0,
    min_depth: float | None = None,
    max_depth: float | None = None,
    init_depth: float | str | None = "auto",
) -> OutputRange:
    """The output parametrisation that follows the data's expected depth range.

    With a data range ``[d_min, d_max]`` (metres) the sigmoid covers ``[d_min / margin, d_max * margin]``, so that
    every plausible depth sits inside its useful part and the far floor lies well behind the farthest surface (where
    the gradient of ``log disparity`` with respect to the logit vanishes), and training starts at the geometric mean
    ``sqrt(d_min d_max)``, the middle of the range on a log scale. Explicit ``min_depth``, ``max_depth`` or a
    numeric ``init_depth`` win over the derived values.

    Args:
        depth_range: ``[d_min, d_max]`` with ``0 < d_min < d_max``, or ``None`` for the legacy ``[0.1, 100]`` m from
            10 m.
        margin: factor ``> 1`` between the data range and the sigmoid's range.
        min_depth, max_depth: explicit sigmoid range (``None``: derived).
        init_depth: ``"auto"`` (derived), ``None`` (sigmoid mid-range) or a depth in metres.

    Raises:
        ValueError: naming the offending argument.
    """
    if depth_range is None:
        derived = LEGACY_RANGE
    else:
        low, high = parse_depth_range(depth_range)
        if not margin >= 1.0:
            raise ValueError(f"range_margin must be >= 1, got {margin!r}")
        derived = OutputRange(low / margin, high * margin, math.sqrt(low * high))
    low = derived.min_depth if min_depth is None else float(min_depth)
    high = derived.max_depth if max_depth is None else float(max_depth)
    if not 0 < low < high:
        raise ValueError(f"need 0 < min_depth < max_depth, got min_depth={low}, max_depth={high}")
    if init_depth == "auto":
        start = derived.init_depth
        if start is not None and not low < start < high:
            start = math.sqrt(low * high)
    elif init_depth is None or isinstance(init_depth, (int, float)):
        start = None if init_depth is None else float(init_depth)
    else:
        raise ValueError(f"init_depth must be 'auto', null or a depth in metres, got {init_depth!r}")
    disparity_logit_offset(start, low, high)  # raises now, naming init_depth, if it lies outside the range
    return OutputRange(low, high, start)


def component_logit_offsets(start: OutputRange, spread: float = 1.0) -> tuple[float, float]:
    """Mean-logit offsets of the two components when they start ``spread`` apart (``model.init_spread``).

    Component 1 starts nearer, at ``init_depth / spread``, component 2 farther, at ``init_depth * spread``; with
    ``spread = 1`` both start at ``init_depth`` (the paper). A near and a far starting hypothesis put near objects
    inside one component's photometric basin from the first step, where a shared start lies several pixels of
    disparity away from them (``docs/results/synthetic.md``, sections 6 and 9). ``spread = (d_max / d_min)^(1/4)``
    starts each component at the middle, on a log scale, of its half of the data's range.

    Raises:
        ValueError: naming ``init_spread`` when it is below 1, the output has no starting depth, or a start falls
            outside the sigmoid's range.
    """
    if isinstance(spread, bool) or not isinstance(spread, (int, float)) or not spread >= 1.0:
        raise ValueError(f"init_spread must be a number >= 1 (1: both components start at init_depth), got {spread!r}")
    if spread == 1.0:
        offset = start.logit_offset
        return offset, offset
    if start.init_depth is None:
        raise ValueError("init_spread > 1 needs a starting depth: set model.init_depth to auto or a depth in metres")
    near, far = start.init_depth / spread, start.init_depth * spread
    if not (start.min_depth < near and far < start.max_depth):
        raise ValueError(
            f"init_spread={spread} starts the components at {near:.3g} m and {far:.3g} m, outside the output range "
            f"({start.min_depth:.3g}, {start.max_depth:.3g}) m: choose a smaller spread"
        )
    return (
        disparity_logit_offset(near, start.min_depth, start.max_depth),
        disparity_logit_offset(far, start.min_depth, start.max_depth),
    )
