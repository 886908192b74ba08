"""`equirect`: environment mapping by a direct latitude-longitude lookup along R.

The mirror fragments look up the scene's equirectangular environment along the
world-space reflection vector R = I − 2N(N·I) (rasterizer.reflect) with Mitsuba's
`envmap` mapping and bilinear filter (rasterizer.texture_sampling.sample_equirect), so the
result differs from the exact-direction oracle only by R's evaluation (`per = pixel`:
per fragment; `per = vertex`: per vertex, interpolated) and float rounding — the
baseline the parameterized maps (sphere map, cube map) are measured against.

`render_reflections` is the shared skeleton of this module and `spheremap`: ambient +
emission + Phong light (unshadowed), plus mirror reflectance × the environment radiance
that an `env_along` callback returns for the mirror fragments' reflection vectors.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from ..compose import Shadows, camera_shadows
from ..frame import PassLog
from ..passes import CameraPass, View, background, close_frame, open_frame
from ..reflect import PER_CHOICES, mirror_fragments, reflection_vectors, with_reflection
from ..texture_sampling import sample_equirect
from ..schema import Param, Technique, area_samples

# env_along(v, r_world (M, 3) float64 unit world directions, log) -> (M, 3) radiance
EnvAlong = Callable[[View, np.ndarray, PassLog], np.ndarray]


def reflections(c: CameraPass, per: str, env_along: EnvAlong) -> tuple[np.ndarray, np.ndarray]:
    """The reflection provider: env (K, 3) float32 radiance `env_along` returns for the
    mirror fragments' reflection vectors (per pixel or vertex), and their mask (K,) bool."""
    v, s, log = c.view, c.surface, c.log
    env = np.zeros((len(s.frags), 3), np.float32)
    mask = mirror_fragments(v, s)
    if v.scene.environment is None:
        log.skip("reflect", "scene has no environment: mirrors reflect nothing")
    elif not mask.any():
        log.skip("reflect", "no mirror surface faces the camera")
    else:
        with log.run("reflect"):
            r = reflection_vectors(v, s, per)[mask]
        env[mask] = env_along(v, r, log)
    return env, mask


def render_reflections(scene, params: dict, shading: str, technique: str, env_along: EnvAlong, memo=None,
                       shadows: Optional[Shadows] = None):
    """Frame of `scene` with mirror reflections from `env_along` (see module doc).
    Passes: setup, raster, interpolate, shade, [shadow skipped], background, reflect,
    then whatever `env_along` logs; its `reflected` buffer holds the looked-up radiance
    on mirror pixels (0 elsewhere)."""
    c = open_frame(scene, shading, params["area_samples"], memo, None if shadows is None else shadows.adapt)
    shadow, depth = camera_shadows(c, shadows, "environment mapping draws no shadows (every light reaches every "
                                               "surface facing it)")
    bg = background(c.view, c.log)
    radiance, reflected = with_reflection(c, shadow, *reflections(c, params["per"], env_along))
    return close_frame(c, technique, params, shading, shadow, radiance, reflected=reflected, bg=bg, depth=depth)


def _env_along(v: View, r: np.ndarray, log: PassLog) -> np.ndarray:
    with log.run("envmap"):
        log.work.add(texture_taps=len(r))
        return sample_equirect(v.scene.environment.image, r)


def render(scene, params: dict, shading: str, memo=None, shadows: Optional[Shadows] = None):
    return render_reflections(scene, params, shading, TECHNIQUE.name, _env_along, memo, shadows)


TECHNIQUE = Technique("equirect", "environment map: direct lat-long (equirect) lookup along R (baseline)", render, {
    "per": Param("pixel", "evaluate R per pixel, or per vertex and interpolate it", choices=PER_CHOICES),
    "area_samples": area_samples(),
}, reflection=render)
