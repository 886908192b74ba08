"""Reflection vectors and mirror shading shared by the environment-map techniques.

R = I − 2N(N·I) with I the unit view direction (eye → surface) and N the unit shading
normal (docs/conventions.md). `per = "pixel"` evaluates it per fragment (Phong-style); `per =
"vertex"` evaluates it at the vertices and interpolates it (Gouraud-style), which shows
the lecture's non-linearity problem on coarse meshes.
"""
from __future__ import annotations

import numpy as np

from .passes import CameraPass, Surface, View, lit

PER_CHOICES = ("pixel", "vertex")


def _reflect(i: np.ndarray, n: np.ndarray) -> np.ndarray:
    """R = I − 2N(N·I) for unit I, N (..., 3)."""
    return i - 2.0 * n * np.einsum("...c,...c->...", n, i)[..., None]


def _unit(v: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(v, axis=-1, keepdims=True)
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


def mirror_fragments(v: View, s: Surface) -> np.ndarray:
    """(K,) bool: the fragment's material is a mirror (mirror reflectance > 0) and the
    surface faces the camera (mirrors are one-sided, as Mitsuba's conductor)."""
    reflective = v.geo.mirror[s.object].max(axis=1) > 0
    facing = np.einsum("kc,kc->k", s.normal, v.eye - s.position) > 0
    return reflective & facing


def shade_with_reflection(v: View, s: Surface, shadow, env: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(K, 3) float32 radiance: the Phong terms plus, on mirror fragments (`mask`), the
    mirror reflectance times `env` ((K, 3) radiance arriving along R)."""
    out = lit(s, shadow)
    out[mask] += (v.geo.mirror[s.object[mask]] * env[mask]).astype(np.float32)
    return out


def reflected_image(s: Surface, env: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 radiance along R on mirror pixels (0 elsewhere): the Frame's
    `reflected` buffer, compared with the oracle's exact-direction environment radiance."""
    values = np.where(mask[:, None], env, 0.0).astype(np.float32)
    return s.frags.scatter(values)


def with_reflection(c: CameraPass, shadow: np.ndarray, env: np.ndarray, mask: np.ndarray):
    """What a reflection provider's env (K, 3) radiance along R on the mirror fragments
    `mask` (K,) bool gives the frame: the radiance (K, 3) float32 (shade_with_reflection,
    with shadow (K, L)) and the Frame's reflected (H, W, 3) float32 (reflected_image)."""
    return (shade_with_reflection(c.view, c.surface, shadow, env, mask),
            reflected_image(c.surface, env, mask))
