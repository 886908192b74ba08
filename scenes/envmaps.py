"""Equirectangular environment maps in Mitsuba 3's `envmap` mapping.

Mapping (mitsuba3 src/emitters/envmap.cpp), for uv in [0, 1]² and a direction d in the
map's frame (= world; no `to_world` rotation is used):

    θ = π·v,  φ = 2π·u,  d = (sin φ · sin θ,  cos θ,  −cos φ · sin θ)

so v = 0 is straight up (+y), v = 1 straight down, u = 0 / 0.5 look along −z / +z and
u = 0.25 along +x. For an image of W × H texels (row 0 = v = 0), texel (i, j) sits at
u = (j + 0.5)/W (texel centres; Mitsuba shifts u by half a texel) and v = i/(H − 1)
("align corners"); `lookup` interpolates bilinearly exactly as Mitsuba's
`eval_spectrum` does, wrapping in u.

Images are (H, W, 3) float32 linear Rec.709 RGB radiance (EXR files: scenes.files).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np


# --- the mapping -----------------------------------------------------------------


def uv_to_direction(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit directions (..., 3) float64 for texture coordinates u, v (...,)."""
    theta = np.pi * np.asarray(v, dtype=np.float64)
    phi = 2 * np.pi * np.asarray(u, dtype=np.float64)
    st = np.sin(theta)
    return np.stack(np.broadcast_arrays(np.sin(phi) * st, np.cos(theta), -np.cos(phi) * st), axis=-1)


def direction_to_uv(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Texture coordinates (u in [0, 1), v in [0, 1]), each (...,) float64, of directions
    d (..., 3) (any length). Finite everywhere: at the poles u = 0.5 (atan2(0, −0)), and
    the zero vector maps to (0.5, 0.5)."""
    d = np.asarray(d, dtype=np.float64)
    length = np.linalg.norm(d, axis=-1)
    safe = np.where(length > 0, length, 1.0)
    x, y, z = (d[..., k] / safe for k in range(3))
    u = np.arctan2(x, -z) / (2 * np.pi)
    u = u - np.floor(u)
    u = np.where(u >= 1.0, 0.0, u)  # −tiny + 1 rounds to 1.0
    v = np.arccos(np.clip(y, -1.0, 1.0)) / np.pi
    return u, v


def texel_uv(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) of every texel centre, each (H, W) float64 (u on centres, v align-corners)."""
    u = (np.arange(width) + 0.5) / width
    v = np.arange(height) / (height - 1)
    return np.broadcast_to(u[None, :], (height, width)), np.broadcast_to(v[:, None], (height, width))


def texel_directions(height: int, width: int) -> np.ndarray:
    """(H, W, 3) float64 unit direction of every texel (needs H >= 2)."""
    return uv_to_direction(*texel_uv(height, width))


#: Directions looked up at once: a lookup's temporaries (~150 bytes a direction) stay a
#: few MB whatever the count (a 512² cube map's 1.6 M texels took 250 MB at once).
LOOKUP_BLOCK = 1 << 16


def lookup(image: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Bilinear radiance (..., 3) float32 of `image` (H, W, 3) towards directions d (..., 3),
    as Mitsuba's envmap evaluates it (u wraps around, v clamps). Elementwise: evaluated
    in blocks of LOOKUP_BLOCK directions, with the same values as all at once."""
    d = np.asarray(d)
    if d.ndim < 2 or d.size <= 3 * LOOKUP_BLOCK:
        return _lookup(image, d)
    flat = d.reshape(-1, d.shape[-1])
    out = np.empty((len(flat), 3), np.float32)
    for start in range(0, len(flat), LOOKUP_BLOCK):
        out[start:start + LOOKUP_BLOCK] = _lookup(image, flat[start:start + LOOKUP_BLOCK])
    return out.reshape(d.shape[:-1] + (3,))


def _lookup(image: np.ndarray, d: np.ndarray) -> np.ndarray:
    """`lookup` of one block."""
    img = np.asarray(image, dtype=np.float32)
    h, w = img.shape[:2]
    u, v = direction_to_uv(d)
    x = (u * w - 0.5) % w  # texel j's centre at x = j
    y = v * (h - 1)
    fx = np.floor(x)
    x0 = fx.astype(np.int64) % w
    y0 = np.minimum(np.floor(y).astype(np.int64), h - 2)
    wx, wy = (x - fx)[..., None], (y - y0)[..., None]
    x1 = (x0 + 1) % w
    if y0.size and y0.min() < 0:  # only from non-finite directions: two-index lookups raise as before
        top = img[y0, x0] * (1 - wx) + img[y0, x1] * wx
        bottom = img[y0 + 1, x0] * (1 - wx) + img[y0 + 1, x1] * wx
        return (top * (1 - wy) + bottom * wy).astype(np.float32)
    # the same arithmetic, in place, on rows of the flattened image (one gather a corner)
    texels = img.reshape(h * w, -1)
    row = y0 * w
    ax = 1 - wx
    top = texels.take(row + x0, axis=0) * ax
    top += texels.take(row + x1, axis=0) * wx
    row += w
    bottom = texels.take(row + x0, axis=0) * ax
    bottom += texels.take(row + x1, axis=0) * wx
    top *= 1 - wy
    bottom *= wy
    top += bottom
    return top.astype(np.float32)


# --- procedural maps -------------------------------------------------------------


def sky(
    width: int = 256,
    height: int = 128,
    sun_direction: Sequence[float] = (0.5, 0.6, -0.3),
    sun_radiance: Sequence[float] = (60.0, 55.0, 45.0),
    sun_angular_radius_deg: float = 3.0,
    zenith: Sequence[float] = (0.15, 0.3, 0.8),
    horizon: Sequence[float] = (0.8, 0.85, 0.95),
    ground: Sequence[float] = (0.25, 0.22, 0.2),
) -> np.ndarray:
    """(H, W, 3) float32 gradient sky with a sun disc.

    Above the horizon the colour goes from `horizon` to `zenith` with sqrt(elevation
    sine); below, it fades from `horizon` to `ground` within ~6° of the horizon. The sun
    (centred on `sun_direction`, the direction *towards* the sun) adds `sun_radiance`
    inside `sun_angular_radius_deg`, with a smooth rim 20 % of the radius wide.
    """
    d = texel_directions(height, width)
    y = d[..., 1:2]
    up = np.sqrt(np.clip(y, 0.0, 1.0))
    down = np.clip(-y / np.sin(np.radians(6.0)), 0.0, 1.0)
    horizon, zenith, ground = (np.asarray(c, dtype=np.float64) for c in (horizon, zenith, ground))
    base = np.where(y >= 0, horizon + (zenith - horizon) * up, horizon + (ground - horizon) * down)
    sun = np.asarray(sun_direction, dtype=np.float64)
    angle = np.degrees(np.arccos(np.clip(d @ (sun / np.linalg.norm(sun)), -1.0, 1.0)))
    edge = 0.2 * sun_angular_radius_deg
    disc = np.clip((sun_angular_radius_deg + edge / 2 - angle) / edge, 0.0, 1.0)[..., None]
    disc = disc * disc * (3 - 2 * disc)  # smoothstep
    return (base + disc * np.asarray(sun_radiance, dtype=np.float64)).astype(np.float32)


def checker(
    width: int = 256,
    height: int = 128,
    squares_u: int = 16,
    squares_v: int = 8,
    color_a: Sequence[float] = (1.0, 1.0, 1.0),
    color_b: Sequence[float] = (0.05, 0.05, 0.05),
) -> np.ndarray:
    """(H, W, 3) float32 checkerboard with squares_u × squares_v cells over (u, v) at the
    texel positions; cell (0, 0) (top-left) is `color_a`. The last row (v = 1) belongs
    to the last cell row."""
    u, v = texel_uv(height, width)
    cu = np.floor(u * squares_u).astype(np.int64)
    cv = np.minimum(np.floor(v * squares_v).astype(np.int64), squares_v - 1)
    a = ((cu + cv) % 2 == 0)[..., None]
    return np.where(a, np.asarray(color_a, np.float32), np.asarray(color_b, np.float32)).astype(np.float32)
