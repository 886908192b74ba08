"""The rasterizer's front door: render a scene with a named technique."""
from __future__ import annotations

from typing import Any, Mapping, Optional

from scenes.model import Scene

from .frame import Frame, PassMemo
from .passes import SHADING_MODES
from .schema import TechniqueError
from .techniques import get


def render(scene: Scene, technique: str = "forward", params: Optional[Mapping[str, Any]] = None,
           shading: str = "phong", memo: Optional[PassMemo] = None) -> Frame:
    """Render `scene` with `technique`; params are checked against the technique's list
    (TechniqueError for unknown names or bad values). memo: a PassMemo of this scene
    shared by the renders of a sweep (passes with the same inputs run once; the reuse is
    in the frame's `passes`)."""
    if shading not in SHADING_MODES:
        raise TechniqueError(f"unknown shading '{shading}' (known: {', '.join(SHADING_MODES)})")
    tech = get(technique)
    params = tech.resolve(params)
    return tech.render(scene, params, shading) if memo is None else tech.render(scene, params, shading, memo)
