"""The rasterizer's front door: render a scene with a named technique."""
from __future__ import annotations

from typing import Any, Mapping, Optional

from scenes.model import Scene

from .frame import Frame
from .passes import SHADING_MODES
from .techniques import TechniqueError, get


def render(scene: Scene, technique: str = "forward", params: Optional[Mapping[str, Any]] = None,
           shading: str = "phong") -> Frame:
    """Render `scene` with `technique`; params are checked against the technique's list
    (TechniqueError for unknown names or bad values)."""
    if shading not in SHADING_MODES:
        raise TechniqueError(f"unknown shading '{shading}' (known: {', '.join(SHADING_MODES)})")
    tech = get(technique)
    return tech.render(scene, tech.resolve(params), shading)
