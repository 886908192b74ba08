"""Texture sampling kernels: albedo textures per fragment, behind rasterizer.textures'
notes (OpenGL's nearest, bilinear and trilinear filters; the level of detail from the
exact window derivatives of the texture coordinates), and the equirect environment
lookup (`sample_equirect`, in the scene model's own mapping and filter)."""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from scenes import envmaps

from .textures import TextureSet


@nb.njit(cache=True, inline="always")
def _wrap(i, n, wrap):
    """Texel index i (any integer) mapped into [0, n) by wrap code (WRAP_CODES)."""
    if 0 <= i < n:
        return i  # inside: every mode agrees (and no integer division is paid)
    if wrap == 0:
        return i % n
    if wrap == 1:
        return min(max(i, 0), n - 1)
    m = i % (2 * n)
    return m if m < n else 2 * n - 1 - m


@nb.njit(cache=True, inline="always")
def _texel_add(texels, lv, level, i, j, wrap, weight, out):
    off, w, h = level[lv, 0], level[lv, 1], level[lv, 2]
    k = off + _wrap(i, h, wrap) * w + _wrap(j, w, wrap)
    for c in range(3):
        out[c] += weight * texels[k, c]


# Not inlined (numba's inline="always"): _sample_albedo calls it in four places, and
# inlined every one took numba a minute to compile (5 s now); LLVM still inlines what pays.
@nb.njit(cache=True)
def _lookup_level(texels, level, lv, u, v, filt, wrap, weight, out):
    """Add weight × the (nearest or bilinear) texel value of level lv at (u, v) to out (3,)."""
    w, h = level[lv, 1], level[lv, 2]
    s = u * w
    t = (1.0 - v) * h
    if filt == 0:
        _texel_add(texels, lv, level, np.int64(math.floor(t)), np.int64(math.floor(s)), wrap, weight, out)
        return
    s -= 0.5
    t -= 0.5
    j0, i0 = math.floor(s), math.floor(t)
    fs, ft = s - j0, t - i0
    j0, i0 = np.int64(j0), np.int64(i0)
    _texel_add(texels, lv, level, i0, j0, wrap, weight * (1.0 - fs) * (1.0 - ft), out)
    _texel_add(texels, lv, level, i0, j0 + 1, wrap, weight * fs * (1.0 - ft), out)
    _texel_add(texels, lv, level, i0 + 1, j0, wrap, weight * (1.0 - fs) * ft, out)
    _texel_add(texels, lv, level, i0 + 1, j0 + 1, wrap, weight * fs * ft, out)


@nb.njit(cache=True, inline="always")
def _uv_rate(clip, i0, i1, i2, b0, b1, b2, u0, u1, u2, v0, v1, v2, xn, yn, sx, sy):
    """The window derivatives of one fragment's texture coordinates: (∂u/∂x, ∂v/∂x,
    ∂u/∂y, ∂v/∂y) per pixel, x across and y down the rows (sx = 2/W, sy = 2/H: NDC
    units per pixel), from the clip-space vertices
    (module notes: q = adj(M)·p)."""
    ax, ay, aw = clip[i0, 0], clip[i0, 1], clip[i0, 3]
    bx, by, bw = clip[i1, 0], clip[i1, 1], clip[i1, 3]
    cx, cy, cw = clip[i2, 0], clip[i2, 1], clip[i2, 3]
    # adj(M) for M = [[ax, bx, cx], [ay, by, cy], [aw, bw, cw]] (columns: vertices).
    r00, r01, r02 = by * cw - cy * bw, cx * bw - bx * cw, bx * cy - cx * by
    r10, r11, r12 = cy * aw - ay * cw, ax * cw - cx * aw, cx * ay - ax * cy
    r20, r21, r22 = ay * bw - by * aw, bx * aw - ax * bw, ax * by - bx * ay
    q = (r00 + r10 + r20) * xn + (r01 + r11 + r21) * yn + (r02 + r12 + r22)
    if q == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    sum_x, sum_y = r00 + r10 + r20, r01 + r11 + r21
    d0x, d1x, d2x = (r00 - b0 * sum_x) / q, (r10 - b1 * sum_x) / q, (r20 - b2 * sum_x) / q
    d0y, d1y, d2y = (r01 - b0 * sum_y) / q, (r11 - b1 * sum_y) / q, (r21 - b2 * sum_y) / q
    dudx = (d0x * u0 + d1x * u1 + d2x * u2) * sx
    dvdx = (d0x * v0 + d1x * v1 + d2x * v2) * sx
    dudy = -(d0y * u0 + d1y * u1 + d2y * u2) * sy  # rows run down, NDC y up
    dvdy = -(d0y * v0 + d1y * v1 + d2y * v2) * sy
    return dudx, dvdx, dudy, dvdy


@nb.njit(cache=True, parallel=True)
def _sample_albedo(pixels, tri, bary, triangles, uvs, clip, width, height, tex_of_tri,
                   texels, level, first, mode, out, taps):
    """out[p] (K, 3) float64 = fragment p's texture albedo where tex_of_tri[tri[p]] ≥ 0
    (others untouched); taps[p] = 1 there. pixels (K,) flat pixel indices of the
    (height, width) window; bary (K, 2) float32; uvs (N, 2) float64; clip (N, 4)
    float64 clip-space vertices of the draw that made the fragments."""
    sx, sy = 2.0 / width, 2.0 / height
    for p in nb.prange(tri.shape[0]):
        p = np.uint64(p)
        t = np.uint64(tri[p])
        x = tex_of_tri[t]
        if x < 0:
            continue
        i0, i1, i2 = np.uint64(triangles[t, 0]), np.uint64(triangles[t, 1]), np.uint64(triangles[t, 2])
        b1, b2 = np.float64(bary[p, 0]), np.float64(bary[p, 1])
        b0 = 1.0 - b1 - b2
        u0, u1, u2 = uvs[i0, 0], uvs[i1, 0], uvs[i2, 0]
        v0, v1, v2 = uvs[i0, 1], uvs[i1, 1], uvs[i2, 1]
        u = b0 * u0 + b1 * u1 + b2 * u2
        v = b0 * v0 + b1 * v1 + b2 * v2
        filt, wrap = mode[x, 0], mode[x, 1]
        lv0 = first[x]
        for c in range(3):
            out[p, c] = 0.0
        taps[p] = 1
        if filt != 2:
            _lookup_level(texels, level, lv0, u, v, filt, wrap, 1.0, out[p])
            continue
        # Level of detail (OpenGL eq. 8.7-8.9) from the exact window derivatives.
        q = np.int64(pixels[p])
        xn = ((q % width) + 0.5) * sx - 1.0
        yn = 1.0 - ((q // width) + 0.5) * sy
        dudx, dvdx, dudy, dvdy = _uv_rate(clip, i0, i1, i2, b0, b1, b2, u0, u1, u2, v0, v1, v2, xn, yn, sx, sy)
        w0, h0 = level[lv0, 1], level[lv0, 2]
        rho2 = max((dudx * w0) ** 2 + (dvdx * h0) ** 2, (dudy * w0) ** 2 + (dvdy * h0) ** 2)
        lam = 0.5 * math.log2(rho2) if rho2 > 0.0 else 0.0
        last = first[x + 1] - lv0 - 1
        if lam <= 0.0 or last == 0:
            _lookup_level(texels, level, lv0, u, v, 1, wrap, 1.0, out[p])
        elif lam >= last:
            _lookup_level(texels, level, lv0 + last, u, v, 1, wrap, 1.0, out[p])
        else:
            d1 = np.int64(math.floor(lam))
            f = lam - d1
            _lookup_level(texels, level, lv0 + d1, u, v, 1, wrap, 1.0 - f, out[p])
            _lookup_level(texels, level, lv0 + d1 + 1, u, v, 1, wrap, f, out[p])


def _clip_vertices(positions, clip_from_world) -> np.ndarray:
    """(N, 4) float64 clip-space vertices of world positions (N, 3) under the draw's matrix."""
    pos4 = np.concatenate([np.asarray(positions, np.float64), np.ones((len(positions), 1))], axis=1)
    return np.ascontiguousarray(pos4 @ np.asarray(clip_from_world, np.float64).T)


def sample_albedo(textures: TextureSet, tex_of_tri: np.ndarray, pixels: np.ndarray, tri: np.ndarray,
                  bary: np.ndarray, shape: tuple, triangles: np.ndarray, uvs: np.ndarray, positions: np.ndarray,
                  clip_from_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Texture albedo of K fragments of one draw: (K, 3) float64 (zeros where the
    fragment's triangle has no texture, tex_of_tri (M,) int < 0) and taps (K,) bool.

    pixels (K,) flat indices into the (H, W) window `shape`; tri (K,) int32 and bary
    (K, 2) float32 as the visibility buffer has them; triangles (M, 3); uvs (N, 2) and
    positions (N, 3) world-space vertices; clip_from_world (4, 4): the draw's matrix."""
    k = len(tri)
    out = np.zeros((k, 3), np.float64)
    taps = np.zeros(k, np.uint8)
    if k:
        clip = _clip_vertices(positions, clip_from_world)
        h, w = shape
        _sample_albedo(np.ascontiguousarray(pixels, np.int64), np.ascontiguousarray(tri, np.int32),
                       np.ascontiguousarray(bary, np.float32), np.ascontiguousarray(triangles, np.int32),
                       np.ascontiguousarray(uvs, np.float64), clip, int(w), int(h),
                       np.ascontiguousarray(tex_of_tri, np.int64), textures.texels, textures.level,
                       textures.first, textures.mode, out, taps)
    return out, taps.astype(bool)


@nb.njit(cache=True, parallel=True)
def _uv_rates(pixels, tri, bary, triangles, uvs, clip, width, height, out):
    sx, sy = 2.0 / width, 2.0 / height
    for p in nb.prange(tri.shape[0]):
        t = np.uint64(tri[p])
        i0, i1, i2 = np.uint64(triangles[t, 0]), np.uint64(triangles[t, 1]), np.uint64(triangles[t, 2])
        b1, b2 = np.float64(bary[p, 0]), np.float64(bary[p, 1])
        q = np.int64(pixels[p])
        xn = ((q % width) + 0.5) * sx - 1.0
        yn = 1.0 - ((q // width) + 0.5) * sy
        r = _uv_rate(clip, i0, i1, i2, 1.0 - b1 - b2, b1, b2, uvs[i0, 0], uvs[i1, 0], uvs[i2, 0],
                     uvs[i0, 1], uvs[i1, 1], uvs[i2, 1], xn, yn, sx, sy)
        for c in range(4):
            out[p, c] = r[c]


def uv_derivatives(pixels, tri, bary, shape, triangles, uvs, positions, clip_from_world) -> np.ndarray:
    """(K, 4) float64 (∂u/∂x, ∂v/∂x, ∂u/∂y, ∂v/∂y) per window pixel of K fragments of one
    draw (arguments as `sample_albedo`; x across, y down the rows): the derivatives the
    trilinear filter's level of detail is computed from."""
    out = np.zeros((len(tri), 4))
    if len(tri):
        clip = _clip_vertices(positions, clip_from_world)
        _uv_rates(np.ascontiguousarray(pixels, np.int64), np.ascontiguousarray(tri, np.int32),
                  np.ascontiguousarray(bary, np.float32), np.ascontiguousarray(triangles, np.int32),
                  np.ascontiguousarray(uvs, np.float64), clip, int(shape[1]), int(shape[0]), out)
    return out


# ----------------------------------------------------------------------------- environment maps


@nb.njit(cache=True, parallel=True)
def _equirect(texels, height, width, d, out):
    """out (N, 3) float32 ← the bilinear radiance of an equirect map (texels (H·W, 3)
    float32, row-major) along finite directions d (N, 3) float64: scenes.envmaps.lookup's
    arithmetic operation for operation (Mitsuba's `envmap` mapping: u wraps on texel
    centres, v is align-corners), one direction at a time."""
    for k in nb.prange(d.shape[0]):
        # Direction → (u, v): envmaps.direction_to_uv (|d| as np.linalg.norm sums it).
        dx, dy, dz = d[k, 0], d[k, 1], d[k, 2]
        length = math.sqrt((dx * dx + dy * dy) + dz * dz)
        safe = length if length > 0 else 1.0
        x, y, z = dx / safe, dy / safe, dz / safe
        u = math.atan2(x, -z) / (2 * np.pi)
        u = u - math.floor(u)
        if u >= 1.0:  # −tiny + 1 rounds to 1.0
            u = 0.0
        v = math.acos(min(max(y, -1.0), 1.0)) / np.pi
        # (u, v) → the 2 × 2 texels around it and their weights.
        xt = (u * width - 0.5) % width  # texel j's centre at x = j
        yt = v * (height - 1)
        fx = math.floor(xt)
        x0 = np.int64(fx) % width
        y0 = min(np.int64(math.floor(yt)), height - 2)
        wx, wy = xt - fx, yt - y0
        x1 = (x0 + 1) % width
        ax = 1 - wx
        r0, r1 = y0 * width, (y0 + 1) * width
        for c in range(3):
            top = np.float64(texels[r0 + x0, c]) * ax + np.float64(texels[r0 + x1, c]) * wx
            bottom = np.float64(texels[r1 + x0, c]) * ax + np.float64(texels[r1 + x1, c]) * wx
            out[k, c] = np.float32(top * (1 - wy) + bottom * wy)


def sample_equirect(image: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Radiance of a distant environment along world directions, in the scene model's
    own mapping and bilinear filter (scenes.envmaps.lookup, Mitsuba's `envmap`
    convention), so one EXR is the same sky in both renderers: a parallel kernel
    (`_equirect`) with envmaps.lookup's arithmetic; directions that are not finite, and
    maps of another shape, go through envmaps.lookup itself (NaN where it gives NaN).

    image: (H, W, 3) float32 equirect map (H ≥ 2); directions: (..., 3) (need not be
    unit) → (..., 3) float32."""
    d = np.asarray(directions)
    flat = np.ascontiguousarray(d.reshape(-1, 3), np.float64)
    img = np.asarray(image, np.float32)
    if img.ndim != 3 or img.shape[0] < 2 or img.shape[2] != 3 or not np.isfinite(flat).all():
        return envmaps.lookup(image, directions)
    out = np.empty((len(flat), 3), np.float32)
    if len(flat):
        h, w = img.shape[:2]
        _equirect(np.ascontiguousarray(img).reshape(h * w, 3), h, w, flat, out)
    return out.reshape(d.shape[:-1] + (3,))
