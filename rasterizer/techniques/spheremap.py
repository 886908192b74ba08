"""`spheremap`: OpenGL sphere mapping (GL_SPHERE_MAP) of the scene's environment.

Generation (per frame: a sphere map belongs to one view direction). The map is a
`resolution`² image of a perfect mirror ball seen orthographically along eye −z. Texel
(s, t) (texel centres at (j + ½)/res, (i + ½)/res; row i = t, so row 0 is t ≈ 0 as in
a GL texture) inside the disc of radius ½ around (½, ½) sees the ball's eye-space normal

    n = (x, y, √(1 − x² − y²)),  x = 2s − 1,  y = 2t − 1,

which reflects the view vector I = (0, 0, −1) into R = I − 2n(n·I)
= (2 n_z x, 2 n_z y, 2 n_z² − 1); the texel holds the environment along R rotated to world
space by the camera's view matrix (R_world = Vᵀ R_eye, V's rotation is orthonormal),
from the equirect image with Mitsuba's mapping (rasterizer.texture_sampling.sample_equirect).
The whole rim (|(x, y)| → 1) converges to the single direction R = (0, 0, −1); texels
outside the disc are filled with that *rim value* (the environment along eye −z), so
bilinear taps that straddle the rim blend towards the limit the rim approaches.

Lookup: OpenGL 2.1 §2.11.4 (sphere map texgen), in eye space with R the unit eye-space
reflection vector (world R from rasterizer.reflect rotated by V):

    m = 2·√(Rx² + Ry² + (Rz + 1)²),  s = Rx/m + ½,  t = Ry/m + ½,

then bilinear with clamp-to-edge. m = 0 at the singular direction R = (0, 0, −1): m is
clamped to EPS before dividing and every direction with m < EPS takes the rim value, so
no lookup is ever NaN (near the singular direction s, t lie on the rim circle, whose
taps blend the last ring of texels with the rim value — continuous there).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import transforms
from ..frame import PassLog
from ..passes import View
from ..reflect import PER_CHOICES
from ..texture_sampling import sample_equirect
from ..schema import Param, Technique, area_samples
from .equirect import render_reflections

EPS = 1e-9  # m below this is the singular direction (m ≈ 2·angle to eye −z for small angles)


@dataclass(frozen=True, eq=False)
class SphereMap:
    """image: (res, res, 3) float32 radiance, row i ↔ t = (i + ½)/res, column j ↔
    s = (j + ½)/res; rim: (3,) float32 radiance along the singular direction (eye −z),
    also the fill of the texels outside the disc."""

    image: np.ndarray
    rim: np.ndarray


def texel_reflections(resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Eye-space unit reflection directions of the texel centres, (res, res, 3) float64,
    and the (res, res) bool mask of texels inside the disc (outside: R = (0, 0, −1))."""
    c = (np.arange(resolution) + 0.5) / resolution
    x, y = np.meshgrid(2 * c - 1, 2 * c - 1)  # x varies along columns (s), y along rows (t)
    r2 = x * x + y * y
    inside = r2 < 1.0
    nz = np.sqrt(np.clip(1.0 - r2, 0.0, None))
    r = np.stack([2 * nz * x, 2 * nz * y, 2 * nz * nz - 1], axis=-1)
    r[~inside] = (0.0, 0.0, -1.0)
    return r / transforms.row_norms(r, keepdims=True), inside


def eye_to_world(view: np.ndarray, d: np.ndarray) -> np.ndarray:
    """World directions (..., 3) of eye-space directions d (..., 3): Vᵀ d."""
    return d @ np.asarray(view, np.float64)[:3, :3]


def world_to_eye(view: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Eye-space directions (..., 3) of world directions d (..., 3): V d."""
    return d @ np.asarray(view, np.float64)[:3, :3].T


def generate(env_image: np.ndarray, view: np.ndarray, resolution: int) -> SphereMap:
    """The sphere map of the equirect environment `env_image` (H, W, 3) for the camera
    whose world→eye matrix is `view` (4, 4)."""
    r, _ = texel_reflections(resolution)
    image = sample_equirect(env_image, eye_to_world(view, r))
    rim = sample_equirect(env_image, eye_to_world(view, np.array([0.0, 0.0, -1.0])))
    return SphereMap(np.ascontiguousarray(image, np.float32), np.asarray(rim, np.float32))


def sphere_coords(r_eye: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GL_SPHERE_MAP texture coordinates (s, t) (...,) float64 of eye-space directions
    r_eye (..., 3) (normalized here), and the (...,) bool mask of singular directions
    (m < EPS, where s, t are meaningless and the rim value is used)."""
    r = np.asarray(r_eye, np.float64)
    length = transforms.row_norms(r, keepdims=True)
    r = np.divide(r, length, out=np.zeros_like(r), where=length > 0)
    r[(length[..., 0] == 0)] = (0.0, 0.0, -1.0)  # no direction: treat as singular
    m = 2.0 * np.sqrt(r[..., 0] ** 2 + r[..., 1] ** 2 + (r[..., 2] + 1.0) ** 2)
    singular = m < EPS
    m = np.maximum(m, EPS)
    return r[..., 0] / m + 0.5, r[..., 1] / m + 0.5, singular


def bilinear(image: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Bilinear clamp-to-edge filter of `image` (h, w, 3) at (s, t) (...,) in [0, 1]
    (texel centres at (j + ½)/w, (i + ½)/h) → (..., 3) float32."""
    h, w = image.shape[:2]
    x = np.clip(np.asarray(s, np.float64) * w - 0.5, 0.0, w - 1.0)
    y = np.clip(np.asarray(t, np.float64) * h - 0.5, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.int64), w - 2)
    y0 = np.minimum(np.floor(y).astype(np.int64), h - 2)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    top = image[y0, x0] * (1 - fx) + image[y0, x0 + 1] * fx
    bottom = image[y0 + 1, x0] * (1 - fx) + image[y0 + 1, x0 + 1] * fx
    return (top * (1 - fy) + bottom * fy).astype(np.float32)


def lookup(smap: SphereMap, r_eye: np.ndarray) -> np.ndarray:
    """(..., 3) float32 radiance of the sphere map along eye-space directions (..., 3)."""
    s, t, singular = sphere_coords(r_eye)
    out = bilinear(smap.image, s, t)
    out[singular] = smap.rim
    return out


def _env_along(resolution: int):
    def along(v: View, r: np.ndarray, log: PassLog) -> np.ndarray:
        with log.run("spheremap"):
            smap = generate(v.scene.environment.image, v.view, resolution)
            log.work.add(texture_taps=smap.image.shape[0] * smap.image.shape[1] + 1)  # its texels and the rim
        with log.run("envmap"):
            log.work.add(texture_taps=len(r))
            return lookup(smap, world_to_eye(v.view, r))
    return along


def render(scene, params: dict, shading: str, memo=None, shadows=None):
    return render_reflections(scene, params, shading, TECHNIQUE.name, _env_along(params["resolution"]), memo,
                              shadows)


TECHNIQUE = Technique("spheremap", "environment map: OpenGL sphere map (GL_SPHERE_MAP) generated for the "
                      "view", render, {
    "resolution": Param(256, "side of the sphere map in texels", minimum=4, maximum=8192),
    "per": Param("pixel", "evaluate R per pixel, or per vertex and interpolate it", choices=PER_CHOICES),
    "area_samples": area_samples(),
}, reflection=render)
