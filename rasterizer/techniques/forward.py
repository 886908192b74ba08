"""`forward`: Phong illumination with no shadows — the baseline every shadow technique
is compared with (every light reaches every surface that faces it)."""
from __future__ import annotations

import numpy as np

from ..frame import PassLog
from ..passes import assemble, background, camera_pass, lit, prepare, surface
from . import Param, Technique


def render(scene, params: dict, shading: str, memo=None):
    log = PassLog()
    v = prepare(scene, log, params["area_samples"], memo)
    fb, vis = camera_pass(v, log)
    s = surface(v, vis, shading, log)
    shadow = np.ones((len(s.frags), v.emitters.n_lights), np.float32)
    log.skip("shadow", "forward draws no shadows")
    bg = background(v, log)
    return assemble(v, s, lit(s), bg, fb.depth, shadow, TECHNIQUE.name, params, shading, log)


TECHNIQUE = Technique(
    name="forward",
    summary="Phong illumination, no shadows (baseline)",
    render=render,
    params={
        "area_samples": Param(16, "point samples per rect area light (rounded to a square)", minimum=1, maximum=4096),
    },
)
