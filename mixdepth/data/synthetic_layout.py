"""The street geometry of the synthetic scenes: the ranges a scene's facades, background and boxes are drawn from
(:class:`SceneLayout`), the KITTI-like street and the close-range layout, and ``data.layout`` overrides.

Metres, before any world scaling (``mixdepth-data synth-folder --world-scale``);
:func:`mixdepth.data.synthetic_scene.generate_scene` draws a scene from a layout.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

__all__ = ["FARTHEST_OBJECT_Z", "NEAR", "NEAREST_OBJECT_Z", "STREET", "SceneLayout", "scene_layout"]

NEAREST_OBJECT_Z = 3.0
FARTHEST_OBJECT_Z = 40.0


@dataclass(frozen=True)
class SceneLayout:
    """Ranges (metres, before any world scaling) from which a scene's street geometry is drawn.

    Attributes:
        facade_x: range of each facade's distance from the camera axis.
        background_z: range of the far background plane's depth.
        object_z: range of the boxes' near faces.
        object_texture_scale: factor on the spatial frequencies (cycles per metre) of the boxes' textures; below 1
            the objects carry coarser, car-paint-like patterns. The draws are the same whatever the factor.
        object_texture_falloff: exponent ``p`` of the boxes' amplitude spectrum: each texture term's weight is
            multiplied by ``(f / f_min) ** -p`` (``f`` its frequency, ``f_min`` the material's lowest) before the
            weights are normalised to the same total strength. 0 keeps the flat spectrum; 1 is the ``1/f`` falloff of
            natural images, whose coarse terms dominate the stereo cost away from its minimum and so widen the
            basin from which a photometric loss can reach the true depth. The draws are the same whatever ``p``.
    """

    facade_x: tuple[float, float] = (6.0, 10.0)
    background_z: tuple[float, float] = (60.0, 72.0)
    object_z: tuple[float, float] = (NEAREST_OBJECT_Z, FARTHEST_OBJECT_Z)
    object_texture_scale: float = 1.0
    object_texture_falloff: float = 0.0

    def __post_init__(self) -> None:
        for name in ("facade_x", "background_z", "object_z"):
            low, high = getattr(self, name)
            if not 0 < low <= high:
                raise ValueError(f"SceneLayout.{name} must be an increasing pair of positive metres, got {(low, high)}")
        if not self.object_texture_scale > 0:
            raise ValueError(f"SceneLayout.object_texture_scale must be positive, got {self.object_texture_scale}")
        if not 0 <= self.object_texture_falloff <= 4:
            raise ValueError(
                f"SceneLayout.object_texture_falloff must lie in [0, 4], got {self.object_texture_falloff}"
            )

    def object_texture(self, low: float, high: float) -> tuple[float, float]:
        """A box texture's frequency range (cycles per metre) under :attr:`object_texture_scale`."""
        return (low * self.object_texture_scale, high * self.object_texture_scale)


# The fields that take one number; the others take a (low, high) pair.
_SCALAR_LAYOUT_FIELDS = frozenset(field.name for field in fields(SceneLayout) if field.type == "float")

# The street scenes of the synthetic dataset (KITTI-like, 3-72 m).
STREET = SceneLayout()


def scene_layout(layout: SceneLayout | Mapping[str, Any] | None) -> SceneLayout:
    """``layout`` itself, or the street layout with the fields a mapping names (lists become pairs); ``None``: the
    street."""
    if layout is None:
        return STREET
    if isinstance(layout, SceneLayout):
        return layout
    if not isinstance(layout, Mapping):
        raise TypeError(f"layout must be a SceneLayout or a mapping of its fields, got {type(layout).__name__}")
    known = {field.name for field in fields(SceneLayout)}
    unknown = sorted(set(layout) - known)
    if unknown:
        raise ValueError(f"unknown scene layout key(s) {unknown}; valid keys: {sorted(known)}")
    values = {key: float(value) if key in _SCALAR_LAYOUT_FIELDS else tuple(float(v) for v in value)
              for key, value in layout.items()}  # fmt: skip
    return replace(STREET, **values)


# A narrow, short street with the background wall at 16-20 m: scaled by a quarter (synth-folder --scene near) it is a
# close-range scene of about 1-5 m, the depth span of an indoor stereo rig (NYU: 0.5-10 m, most of it 1-5 m).
NEAR = SceneLayout(facade_x=(5.0, 7.0), background_z=(16.0, 20.0), object_z=(4.0, 12.0))
