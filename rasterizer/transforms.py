"""4×4 matrices in OpenGL conventions (column vectors, p' = M @ p).

Eye space looks down −z with +y up; clip space is GL's (−w ≤ x, y, z ≤ w); window
space has row 0 at the top (docs/conventions.md), depth in [0, 1].
The matrix functions return (4, 4) float64 arrays; `unit` and `up_for` return (3,)
float64 vectors.
"""
from __future__ import annotations

import math

import numpy as np


#: up_for's default limit: world X instead of world Y only within ~8° of ±Y (the shadow
#: maps' light views).
UP_LIMIT = 0.99


def row_norms(v: np.ndarray, keepdims: bool = False) -> np.ndarray:
    """Euclidean lengths of the 3-vectors v (..., 3) → (...) (or (..., 1) with
    `keepdims`), in v's dtype: √((x² + y²) + z²), np.linalg.norm(v, axis=-1)'s value bit
    for bit (its sum over 3 values runs in that order) without numpy's reduction over a
    3-long last axis, which cost more than the rest of a per-pixel ray set-up."""
    sq = v * v
    n = np.sqrt((sq[..., 0] + sq[..., 1]) + sq[..., 2])
    return n[..., None] if keepdims else n


def unit(v) -> np.ndarray:
    """(3,) float64 v / |v|; ValueError for a zero-length vector."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    if not n > 0:
        raise ValueError("zero-length vector")
    return v / n


def up_for(direction, limit: float = UP_LIMIT) -> np.ndarray:
    """An up vector for look_at along `direction` (3,) unit: world +Y, or world +X where
    |direction_y| > limit (nearly parallel to ±Y).

    The up vector sets how a light's image is rotated about its axis, so each caller's
    limit is part of its results: the shadow maps use 0.99, the shadow texture's
    frustum its own (SHADOW_TEXTURE_UP_LIMIT there); any limit below 1 is valid."""
    return np.array([1.0, 0.0, 0.0]) if abs(direction[1]) > limit else np.array([0.0, 1.0, 0.0])


def look_at(origin, target, up) -> np.ndarray:
    """View matrix (eye from world), as gluLookAt: the camera at `origin` looks at `target`."""
    eye = np.asarray(origin, dtype=np.float64)
    f = unit(np.asarray(target, dtype=np.float64) - eye)
    s = unit(np.cross(f, unit(up)))
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """gluPerspective: vertical field of view in degrees, aspect = width / height."""
    f = 1.0 / math.tan(math.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def perspective_infinite(fov_y_deg: float, aspect: float, near: float, epsilon: float = 0.0) -> np.ndarray:
    """Perspective with the far plane at infinity (shadow volumes extruded to w = 0).

    The limit far → ∞ of `perspective`; `epsilon` > 0 pulls points at infinity slightly
    inside the far plane (Everitt & Kilgard 2002, "Practical and Robust Stenciled
    Shadow Volumes", eq. 4)."""
    f = 1.0 / math.tan(math.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = epsilon - 1.0
    m[2, 3] = (epsilon - 2.0) * near
    m[3, 2] = -1.0
    return m


def ortho(left: float, right: float, bottom: float, top: float, near: float, far: float) -> np.ndarray:
    """glOrtho."""
    m = np.eye(4)
    m[0, 0] = 2.0 / (right - left)
    m[1, 1] = 2.0 / (top - bottom)
    m[2, 2] = -2.0 / (far - near)
    m[0, 3] = -(right + left) / (right - left)
    m[1, 3] = -(top + bottom) / (top - bottom)
    m[2, 3] = -(far + near) / (far - near)
    return m


def viewport(x: float, y: float, width: float, height: float) -> np.ndarray:
    """Window from NDC: x_w = x + (x_n + 1)·w/2, y_w = y + (1 − y_n)·h/2 (row 0 at the top),
    z_w = (z_n + 1)/2."""
    m = np.eye(4)
    m[0, 0], m[0, 3] = width / 2.0, x + width / 2.0
    m[1, 1], m[1, 3] = -height / 2.0, y + height / 2.0
    m[2, 2], m[2, 3] = 0.5, 0.5
    return m


def normal_matrix(m: np.ndarray) -> np.ndarray:
    """(3, 3) inverse-transpose of the upper-left 3×3 block: transforms normals."""
    return np.linalg.inv(np.asarray(m, dtype=np.float64)[:3, :3]).T


def reflection(plane) -> np.ndarray:
    """Reflection about the plane a·x + b·y + c·z + d = 0 (any scale of (a, b, c, d)).

    p' = p − 2 (n·p + d) n for the unit normal n; for y = 0 this is diag(1, −1, 1, 1),
    the lecture's mirror matrix."""
    pl = np.asarray(plane, dtype=np.float64)
    norm = np.linalg.norm(pl[:3])
    if not norm > 0:
        raise ValueError("plane normal is zero")
    n, d = pl[:3] / norm, pl[3] / norm
    m = np.eye(4)
    m[:3, :3] -= 2.0 * np.outer(n, n)
    m[:3, 3] = -2.0 * d * n
    return m


def planar_shadow(plane, light) -> np.ndarray:
    """Blinn's planar projected shadow matrix M = (π·l) I − l πᵀ (Blinn 1988, "Me and
    My (Fake) Shadow").

    plane π = (a, b, c, d); light l homogeneous: (x, y, z, 1) for a point light,
    (dx, dy, dz, 0) towards the light for a directional one. M maps a point p to the
    intersection of the line through l and p with the plane (up to the homogeneous scale).
    """
    pi = np.asarray(plane, dtype=np.float64)
    lt = np.asarray(light, dtype=np.float64)
    return float(pi @ lt) * np.eye(4) - np.outer(lt, pi)
