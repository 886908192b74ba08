"""`forward`: Phong illumination with no shadows — the baseline every shadow technique
is compared with (every light reaches every surface that faces it)."""
from __future__ import annotations

from ..passes import close_frame, lit, no_shadows, open_frame
from ..schema import Technique, area_samples


def render(scene, params: dict, shading: str, memo=None):
    c = open_frame(scene, shading, params["area_samples"], memo)
    shadow = no_shadows(c, "forward draws no shadows")
    return close_frame(c, TECHNIQUE.name, params, shading, shadow, lit(c.surface))


TECHNIQUE = Technique("forward", "Phong illumination, no shadows (baseline)", render, {
    "area_samples": area_samples(),
})
