"""Checks of the methods' options (``model.*``): each names the option at fault and the value it got."""

from __future__ import annotations

from mixdepth.core.output_range import OutputRange, parse_depth_range
from mixdepth.losses.depth_hints import HINT_WINDOWS, HintSweep
from mixdepth.losses.hypotheses import check_count

LOSS_RESOLUTIONS = ("full", "scale")

__all__ = [
    "LOSS_RESOLUTIONS",
    "check_choice",
    "check_count",
    "check_fraction",
    "check_guide",
    "check_guide_known",
    "check_loss_resolution",
    "check_threshold",
    "check_weight",
    "checked_hint_sweep",
]


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of ``choices``, else a ``ValueError`` naming the option ``name``."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value


def check_fraction(name: str, value: object, note: str = "") -> float:
    """``value`` as a number in ``[0, 1)``; ``note`` follows the range in the error (e.g. the paper's value)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < 1:
        raise ValueError(f"{name} must be a number in [0, 1){note}, got {value!r}")
    return float(value)


def check_threshold(name: str, value: object, note: str = "") -> float:
    """``value`` as an inference threshold: a number above 0 (above 1: never met); ``note`` follows the range in
    the error (e.g. the paper's value)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
        raise ValueError(f"{name} must be a number above 0{note}, got {value!r}")
    return float(value)


def check_weight(name: str, value: object) -> float:
    """``value`` as the weight of a loss term the paper does not have (a finite number ``>= 0``; 0 = off)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < float("inf"):
        raise ValueError(f"{name} must be a number >= 0 (0: off, the paper), got {value!r}")
    return float(value)


def checked_hint_sweep(depth_range: object, output: OutputRange, window: str, lr_check_px: object) -> HintSweep:
    """How a method sweeps its stereo hint: over the data's expected ``depth_range`` when given, else the output's
    range, with the SSIM ``window`` (``model.hint_window``) and the left-right check's tolerance
    (``model.hint_lr_check_px``), both checked here."""
    check_choice("hint_window", window, HINT_WINDOWS)
    if isinstance(lr_check_px, bool) or not isinstance(lr_check_px, (int, float)) or not 0 <= lr_check_px < 1e3:
        raise ValueError(f"hint_lr_check_px must be a number >= 0 (0: no left-right check), got {lr_check_px!r}")
    if depth_range is not None:
        depths = parse_depth_range(depth_range, "model.depth_range")
    else:
        depths = (output.min_depth, output.max_depth)
    return HintSweep(depths, window, float(lr_check_px))


def check_loss_resolution(value: str) -> str:
    """``value`` if it names a loss resolution (``"full"``: Monodepth2, ``"scale"``: Monodepth / SfMLearner)."""
    return check_choice("loss_resolution", value, LOSS_RESOLUTIONS)


def check_guide(name: str, radius: object, eps: object, training: object = False) -> tuple[int, float, bool]:
    """``(radius, eps, training)`` of a guided filter under the input image (``{name}_radius``, ``{name}_eps``,
    ``{name}_training``): an integer radius ``>= 0`` (0: off, the paper), a number ``eps > 0`` and whether the loss
    trains through the filter too (which needs a radius)."""
    if isinstance(radius, bool) or not isinstance(radius, int) or radius < 0:
        raise ValueError(f"{name}_radius must be an integer >= 0 (0: off, the paper), got {radius!r}")
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not 0 < eps < float("inf"):
        raise ValueError(f"{name}_eps must be a number > 0, got {eps!r}")
    if not isinstance(training, bool):
        raise ValueError(f"{name}_training must be true or false, got {training!r}")
    if training and radius == 0:
        raise ValueError(f"{name}_training=true needs {name}_radius >= 1 (the filter it trains through)")
    return radius, float(eps), training


def check_guide_known(name: str, known: object, radius: int) -> float | None:
    """``{name}_known``: ``None`` (the filtered value everywhere) or the confidence from which a pixel keeps its
    own value (a threshold above 0, see :func:`check_threshold`); it needs the filter on (``radius >= 1``)."""
    if known is None:
        return None
    if not radius:
        raise ValueError(f"{name}_known={known!r} needs {name}_radius >= 1 (its filter)")
    return check_threshold(f"{name}_known", known, " or null")
