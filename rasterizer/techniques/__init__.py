"""Technique registry: one module per technique, one registration line each.

A technique module defines `TECHNIQUE = Technique(...)` whose `render(scene, params,
shading)` returns a Frame; `params` has been validated against `Technique.params`
(unknown names and bad values are a TechniqueError). The schema itself is
rasterizer.schema's.
"""
from __future__ import annotations

from ..schema import Param, Technique, TechniqueError

__all__ = ["Param", "Technique", "TechniqueError", "registry", "get"]


def registry() -> dict[str, Technique]:
    """name → Technique for every registered technique."""
    from . import cubemap, equirect, forward, mirror, multi_light, pcss, planar, plateaus, shadow_map, shadow_texture, shadow_volume, spheremap

    modules = (
        cubemap,
        equirect,
        mirror,
        spheremap,
        forward,
        multi_light,
        pcss,
        planar,
        plateaus,
        shadow_map,
        shadow_texture,
        shadow_volume,
    )
    return {m.TECHNIQUE.name: m.TECHNIQUE for m in modules}


def get(name: str) -> Technique:
    techniques = registry()
    if name not in techniques:
        raise TechniqueError(f"unknown technique '{name}' (known: {', '.join(sorted(techniques))})")
    return techniques[name]
