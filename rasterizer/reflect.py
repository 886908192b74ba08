"""Reflection vectors and mirror shading shared by the environment-map techniques.

R = I − 2N(N·I) with I the unit view direction (eye → surface) and N the unit shading
normal (docs/conventions.md). `per = "pixel"` evaluates it per fragment (Phong-style); `per =
"vertex"` evaluates it at the vertices and interpolates it (Gouraud-style), which shows
the lecture's non-linearity problem on coarse meshes.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from . import transforms
from .passes import CameraPass, Surface, View, lit

PER_CHOICES = ("pixel", "vertex")


def _reflect(i: np.ndarray, n: np.ndarray) -> np.ndarray:
    """R = I − 2N(N·I) for unit I, N (..., 3)."""
    return i - 2.0 * n * np.einsum("...c,...c->...", n, i)[..., None]


def _unit(v: np.ndarray) -> np.ndarray:
    length = transforms.row_norms(v, keepdims=True)
    return np.divide(v, length, out=np.zeros_like(v), where=length > 0)


def reflection_vectors(v: View, s: Surface, per: str = "pixel") -> np.ndarray:
    """(K, 3) float64 unit world-space reflection directions of the camera fragments."""
    if per not in PER_CHOICES:
        raise ValueError(f"per must be one of {PER_CHOICES}, got {per!r}")
    if per == "pixel":
        return _reflect(_unit(s.position - v.eye), s.normal)
    g = v.geo
    at_vertex = _reflect(_unit(g.positions - v.eye), g.normals)
    return _unit(s.frags.interpolate(g.triangles, at_vertex, np.float64))


@nb.njit(cache=True, parallel=True)
def _mirror_mask(obj, mirror, nrm, pos, eye, out):
    """out (K,) bool: mirror[obj] (O, 3) has a positive channel and the shading normal
    nrm (K, 3) faces the eye from pos (K, 3)."""
    for p in nb.prange(obj.shape[0]):
        p = np.uint64(p)
        m = np.uint64(obj[p])
        reflective = mirror[m, 0] > 0.0 or mirror[m, 1] > 0.0 or mirror[m, 2] > 0.0
        facing = (nrm[p, 0] * (eye[0] - pos[p, 0]) + nrm[p, 1] * (eye[1] - pos[p, 1])
                  + nrm[p, 2] * (eye[2] - pos[p, 2])) > 0.0
        out[p] = reflective and facing


@nb.njit(cache=True, parallel=True)
def _add_reflection(out, obj, mirror, env, mask):
    """out (K, 3) float32 += float32(mirror[obj] × env) where mask (K,) bool."""
    for p in nb.prange(out.shape[0]):
        p = np.uint64(p)
        if mask[p]:
            m = np.uint64(obj[p])
            for c in range(3):
                out[p, c] += np.float32(mirror[m, c] * env[p, c])


def mirror_fragments(v: View, s: Surface) -> np.ndarray:
    """(K,) bool: the fragment's material is a mirror (mirror reflectance > 0) and the
    surface faces the camera (mirrors are one-sided, as Mitsuba's conductor)."""
    out = np.empty(len(s.frags), np.bool_)
    if len(out):
        _mirror_mask(np.ascontiguousarray(s.object, np.int32), np.ascontiguousarray(v.geo.mirror, np.float64),
                     np.ascontiguousarray(s.normal, np.float64), np.ascontiguousarray(s.position, np.float64),
                     np.asarray(v.eye, np.float64), out)
    return out


def shade_with_reflection(v: View, s: Surface, shadow, env: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(K, 3) float32 radiance: the Phong terms plus, on mirror fragments (`mask`), the
    mirror reflectance times `env` ((K, 3) radiance arriving along R)."""
    out = lit(s, shadow)
    if mask.any():
        _add_reflection(out, np.ascontiguousarray(s.object, np.int32), np.ascontiguousarray(v.geo.mirror, np.float64),
                        np.ascontiguousarray(env), np.ascontiguousarray(mask))
    return out


def reflected_image(s: Surface, env: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 radiance along R on mirror pixels (0 elsewhere): the Frame's
    `reflected` buffer, compared with the oracle's exact-direction environment radiance."""
    h, w = s.frags.shape
    image = np.zeros((h * w, 3), np.float32)
    picked = np.flatnonzero(mask)
    image[s.frags.pixels[picked]] = env[picked]
    return image.reshape(h, w, 3)


def with_reflection(c: CameraPass, shadow: np.ndarray, env: np.ndarray, mask: np.ndarray):
    """What a reflection provider's env (K, 3) radiance along R on the mirror fragments
    `mask` (K,) bool gives the frame: the radiance (K, 3) float32 (shade_with_reflection,
    with shadow (K, L)) and the Frame's reflected (H, W, 3) float32 (reflected_image)."""
    return (shade_with_reflection(c.view, c.surface, shadow, env, mask),
            reflected_image(c.surface, env, mask))
