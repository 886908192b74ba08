"""Scene lights as the hard-shadow techniques see them: a homogeneous position."""
from __future__ import annotations

import numpy as np

from scenes.model import DirectionalLight, PointLight, RectLight, SphereLight, SpotLight


def label(light, index: int) -> str:
    """The light's name, or light<i> for an unnamed one (used in pass names)."""
    return light.name or f"light{index}"


def homogeneous_position(light) -> tuple[np.ndarray, str]:
    """Homogeneous light position l (4,) float64 — (x, y, z, 1) for point-like lights,
    (unit direction towards the light, 0) for a directional one — and a note ('' when
    exact; area lights are taken at their centre, which makes their shadows hard)."""
    if isinstance(light, (PointLight, SpotLight)):
        return np.append(np.asarray(light.position, np.float64), 1.0), ""
    if isinstance(light, DirectionalLight):
        d = -np.asarray(light.direction, np.float64)
        return np.append(d / np.linalg.norm(d), 0.0), ""
    if isinstance(light, (RectLight, SphereLight)):
        kind = "rect" if isinstance(light, RectLight) else "sphere"
        return (np.append(np.asarray(light.position, np.float64), 1.0),
                f"{kind} area light treated as a point light at its centre (hard shadow)")
    raise TypeError(f"unknown light type {type(light).__name__}")
