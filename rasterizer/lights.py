"""Scene lights as the techniques see them: names, kinds, positions and directions.

The one home of the light helpers every technique needs (a light's label in pass names,
whether it is an area light, where it is or which way it shines); the shading model's
view of lights (emitters) is rasterizer.shading's.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.model import DirectionalLight, PointLight, RectLight, SphereLight, SpotLight

from .transforms import unit


def label(light, index: int) -> str:
    """The light's name, or light<i> for an unnamed one (used in pass names)."""
    return light.name or f"light{index}"


def display_name(light) -> str:
    """The light's name, or its type's (used in pass reasons)."""
    return light.name or type(light).__name__


def is_area(light) -> bool:
    """A rect or sphere light: it has emitter geometry of its own."""
    return isinstance(light, (RectLight, SphereLight))


def area_kind(light) -> str:
    """"rect" or "sphere" for an area light (see is_area)."""
    return "rect" if isinstance(light, RectLight) else "sphere"


def position(light) -> np.ndarray:
    """(3,) float64 world position of a point-like light (an area light's centre)."""
    return np.asarray(light.position, np.float64)


def travel_direction(light) -> np.ndarray:
    """(3,) float64 unit direction a directional or spot light shines along."""
    return unit(light.direction)


def homogeneous_position(light) -> tuple[np.ndarray, str]:
    """Homogeneous light position l (4,) float64 — (x, y, z, 1) for point-like lights,
    (unit direction towards the light, 0) for a directional one — and a note ('' when
    exact; area lights are taken at their centre, which makes their shadows hard)."""
    if isinstance(light, (PointLight, SpotLight)):
        return np.append(position(light), 1.0), ""
    if isinstance(light, DirectionalLight):
        return np.append(-travel_direction(light), 0.0), ""
    if is_area(light):
        return (np.append(position(light), 1.0),
                f"{area_kind(light)} area light treated as a point light at its centre (hard shadow)")
    raise TypeError(f"unknown light type {type(light).__name__}")


@dataclass(frozen=True)
class LightPoint:
    """A light as a position (3,) float64 for point-like lights, or the unit travel
    direction (3,) float64 for a directional one (the other is None); a note ('' when
    the light is handled exactly, see homogeneous_position)."""

    position: np.ndarray | None
    direction: np.ndarray | None
    note: str = ""


def light_point(light) -> LightPoint:
    """The light as a position (point-like lights, area lights at their centre) or a
    unit travel direction (directional), from homogeneous_position."""
    l, note = homogeneous_position(light)
    if l[3] == 0.0:
        return LightPoint(None, -l[:3], note)
    return LightPoint(l[:3], None, note)
