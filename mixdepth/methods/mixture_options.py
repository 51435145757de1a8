"""The mixture method's choice options and the combinations of options it refuses (``conf/model/mixture.yaml``).

Every check runs when :class:`~mixdepth.methods.MixtureMethod` is built, before any data is read, and names the
option at fault and the value it got.
"""

from __future__ import annotations

from mixdepth.losses.reprojection import ERROR_WINDOWS
from mixdepth.methods.common import SELECTION_ERRORS
from mixdepth.methods.options import check_choice, check_threshold

__all__ = ["MIXTURE_CHOICES", "check_error_windows", "check_hint_alpha", "check_loser_pixels", "check_mixture_choices"]

# The values each choice option takes (the docstring of MixtureMethod says what each means).
MIXTURE_CHOICES: dict[str, tuple[str, ...]] = {
    "hint_component": ("gate", "nearest"),
    "loser_pixels": ("all", "occluding"),
    "propagation_target": ("loser", "farther", "both"),
    "sigma_loss": ("paper", "variance_only"),
    "alpha_automasked": ("include", "exclude"),
    "alpha_out_of_view": ("include", "exclude"),
    "alpha_target": ("w", "gate"),
    "alpha_pixel_weight": ("uniform", "choice_cost"),
    "ssim_context": ("component", "selected"),
    "selection_error": SELECTION_ERRORS,
    "error_window": ERROR_WINDOWS,
    "error_variance": ("window", "center"),
    "selection": ("cdf", "posterior"),
    "gate": ("w", "alpha"),
}


def check_mixture_choices(**choices: object) -> None:
    """Refuse any of ``choices`` (option name -> value, names from :data:`MIXTURE_CHOICES`) not among its values."""
    for name, value in choices.items():
        check_choice(name, value, MIXTURE_CHOICES[name])


def check_hint_alpha(hint_alpha: object, decided_w: object) -> tuple[bool, float | None]:
    """``hint_alpha`` (a bool) and ``hint_alpha_decided_w`` (``None`` or a threshold in ``(0, 1)``, only with
    ``hint_alpha``), checked."""
    if not isinstance(hint_alpha, bool):
        raise ValueError(f"hint_alpha must be true or false, got {hint_alpha!r}")
    if decided_w is not None and not hint_alpha:
        raise ValueError(f"hint_alpha_decided_w={decided_w} has no effect without hint_alpha=true")
    return hint_alpha, None if decided_w is None else check_threshold("hint_alpha_decided_w", decided_w)


def check_loser_pixels(loser_pixels: str, loser_weight: float) -> str:
    """``loser_pixels``, refused where it is not ``"all"`` and ``loser_weight`` is 0 (it would select nothing)."""
    if loser_pixels != "all" and loser_weight == 0:
        raise ValueError(f"loser_pixels={loser_pixels!r} has no effect without loser_weight > 0 (paper: 0)")
    return loser_pixels


def check_error_windows(selection_error: str, error_window: str) -> tuple[str, str]:
    """``selection_error`` and ``error_window``, refused where ``selection_error="shiftable"`` would shift an
    ``error_window`` that is shifted already."""
    if selection_error == "shiftable" and error_window != "centred":
        # The selection would shift errors that are already the best window's: a 5x5 reach, not 3x3.
        raise ValueError(
            f"selection_error='shiftable' shifts the loss's error_window={error_window!r} a second time; "
            "use error_window='centred' with it, or selection_error='loss' (the selection then compares the "
            "shifted loss)"
        )
    return selection_error, error_window
