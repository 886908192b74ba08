"""`equirect`: environment mapping by a direct latitude-longitude lookup along R.

The mirror fragments look up the scene's equirectangular environment along the
world-space reflection vector R = I − 2N(N·I) (rasterizer.reflect) with Mitsuba's
`envmap` mapping and bilinear filter (rasterizer.textures.sample_equirect), so the
result differs from the exact-direction oracle only by R's evaluation (`per = pixel`:
per fragment; `per = vertex`: per vertex, interpolated) and float rounding — the
baseline the parameterized maps (sphere map, cube map) are measured against.

`render_reflections` is the shared skeleton of this module and `spheremap`: ambient +
emission + Phong light (unshadowed), plus mirror reflectance × the environment radiance
that an `env_along` callback returns for the mirror fragments' reflection vectors.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from ..frame import PassLog
from ..passes import View, assemble, background, camera_pass, prepare, surface
from ..reflect import PER_CHOICES, mirror_fragments, reflected_image, reflection_vectors, shade_with_reflection
from ..textures import sample_equirect
from . import Param, Technique

# env_along(v, r_world (M, 3) float64 unit world directions, log) -> (M, 3) radiance
EnvAlong = Callable[[View, np.ndarray, PassLog], np.ndarray]


def render_reflections(scene, params: dict, shading: str, technique: str, env_along: EnvAlong, memo=None):
    """Frame of `scene` with mirror reflections from `env_along` (see module doc).
    Passes: setup, raster, interpolate, shade, [shadow skipped], background, reflect,
    then whatever `env_along` logs; its `reflected` buffer holds the looked-up radiance
    on mirror pixels (0 elsewhere)."""
    log = PassLog()
    v = prepare(scene, log, params["area_samples"], memo)
    fb, vis = camera_pass(v, log)
    s = surface(v, vis, shading, log)
    shadow = np.ones((len(s.frags), v.emitters.n_lights), np.float32)
    log.skip("shadow", "environment mapping draws no shadows (every light reaches every surface facing it)")
    bg = background(v, log)
    env = np.zeros((len(s.frags), 3), np.float32)
    mask = mirror_fragments(v, s)
    if scene.environment is None:
        log.skip("reflect", "scene has no environment: mirrors reflect nothing")
    elif not mask.any():
        log.skip("reflect", "no mirror surface faces the camera")
    else:
        with log.run("reflect"):
            r = reflection_vectors(v, s, params["per"])[mask]
        env[mask] = env_along(v, r, log)
    radiance = shade_with_reflection(v, s, shadow, env, mask)
    return assemble(v, s, radiance, bg, fb.depth, shadow, technique, params, shading, log,
                    reflected=reflected_image(s, env, mask))


def _env_along(v: View, r: np.ndarray, log: PassLog) -> np.ndarray:
    with log.run("envmap"):
        return sample_equirect(v.scene.environment.image, r)


def render(scene, params: dict, shading: str, memo=None):
    return render_reflections(scene, params, shading, TECHNIQUE.name, _env_along, memo)


TECHNIQUE = Technique(
    name="equirect",
    summary="environment map: direct lat-long (equirect) lookup along R (baseline)",
    render=render,
    params={
        "per": Param("pixel", "evaluate R per pixel, or per vertex and interpolate it", choices=PER_CHOICES),
        "area_samples": Param(16, "point samples per rect area light (rounded to a square)", minimum=1, maximum=4096),
    },
)
