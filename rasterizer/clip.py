"""Homogeneous clipping (numba): near, far, guard band and user clip planes.

Triangles are clipped in clip space before the perspective divide (Blinn & Newell 1978,
"Clipping using homogeneous coordinates"; Sutherland–Hodgman against one plane at a
time). Each output piece keeps, per vertex, its barycentric coordinates with respect to
the *original* triangle, so attributes are always interpolated from the original
vertices. Clip-space interpolation is linear, so these weights compose exactly with
the rasterizer's perspective-correct weights.

Watertightness: an edge shared by two triangles is cut at the same point in both,
because the intersection is computed from the edge's endpoints in a canonical order
(lexicographic on the clip coordinates), whichever way the triangle walks the edge.

The guard band (|x|, |y| ≤ g·w) bounds window coordinates so the rasterizer's
fixed-point edge functions stay exact; it only cuts geometry far outside the viewport.
"""
from __future__ import annotations

import numba as nb
import numpy as np

MAX_POLY = 16  # 3 vertices + at most one more per plane (≤ 8 planes)
#: The fixed clip planes, in clipping order; user planes follow (N_FIXED_PLANES + k).
PLANE_NEAR, PLANE_FAR, PLANE_RIGHT, PLANE_LEFT, PLANE_TOP, PLANE_BOTTOM = range(6)
N_FIXED_PLANES = 6  # near, far, ±x guard, ±y guard


@nb.njit(cache=True, inline="always")
def _plane_distance(p, extra, plane, gx, gy):
    """Signed distance of a homogeneous point to clip plane `plane` (≥ 0 is inside).

    p: (4,) clip position; extra: (k,) user clip distances at that point."""
    if plane == PLANE_NEAR:
        return p[2] + p[3]  # z ≥ −w
    if plane == PLANE_FAR:
        return p[3] - p[2]  # z ≤ w
    if plane == PLANE_RIGHT:
        return gx * p[3] - p[0]  # guard band: x ≤ gx·w
    if plane == PLANE_LEFT:
        return gx * p[3] + p[0]
    if plane == PLANE_TOP:
        return gy * p[3] - p[1]
    if plane == PLANE_BOTTOM:
        return gy * p[3] + p[1]
    return extra[plane - N_FIXED_PLANES]


@nb.njit(cache=True, inline="always")
def _before(a, b):
    """Lexicographic order on 4-vectors: True when a comes strictly before b."""
    for k in range(4):
        if a[k] < b[k]:
            return True
        if a[k] > b[k]:
            return False
    return False


@nb.njit(cache=True)
def _clip_polygon(poly, n, plane, gx, gy, n_user, out):
    """Clip the convex polygon poly[:n] against one plane into out; returns the new count.

    poly, out: (MAX_POLY, 4 + 3 + n_user) rows of [clip xyzw | original barycentrics |
    user clip distances]."""
    m = 0
    width = poly.shape[1]
    for i in range(n):
        a = poly[i]
        b = poly[(i + 1) % n]
        da = _plane_distance(a[:4], a[7:], plane, gx, gy)
        db = _plane_distance(b[:4], b[7:], plane, gx, gy)
        if da >= 0.0:
            out[m, :] = a
            m += 1
        if (da >= 0.0) != (db >= 0.0):
            # Intersection from the canonical endpoint, so both triangles sharing this
            # edge produce the bit-identical vertex.
            if _before(b[:4], a[:4]):
                p, q, dp, dq = b, a, db, da
            else:
                p, q, dp, dq = a, b, da, db
            t = dp / (dp - dq)
            for k in range(width):
                out[m, k] = p[k] + t * (q[k] - p[k])
            m += 1
    return m


@nb.njit(cache=True, parallel=True)
def _outcodes(clip, dist, gx, gy):
    """(N,) int64 bit mask per vertex: bit p set when the vertex is outside plane p."""
    n = clip.shape[0]
    n_planes = N_FIXED_PLANES + dist.shape[1]
    codes = np.zeros(n, np.int64)
    for v in nb.prange(n):
        code = 0
        for plane in range(n_planes):
            if _plane_distance(clip[v], dist[v], plane, gx, gy) < 0.0:
                code |= 1 << plane
        codes[v] = code
    return codes


@nb.njit(cache=True)
def _clip_triangle(clip, tri, dist, gx, gy, any_out, n_planes, poly, tmp):
    """Clip one triangle against the planes in `any_out`; the polygon ends in poly.
    Returns its vertex count (0 when nothing is left)."""
    n_user = dist.shape[1]
    poly[:, :] = 0.0
    for v in range(3):
        idx = tri[v]
        poly[v, :4] = clip[idx]
        poly[v, 4 + v] = 1.0
        for k in range(n_user):
            poly[v, 7 + k] = dist[idx, k]
    n = 3
    for plane in range(n_planes):
        if any_out & (1 << plane):
            n = _clip_polygon(poly, n, plane, gx, gy, n_user, tmp)
            poly[:n, :] = tmp[:n, :]
            if n < 3:
                return 0
    return n


@nb.njit(cache=True, parallel=True)
def _count_pieces(clip, tris, dist, codes, gx, gy):
    """Per triangle: 0 (rejected), 1 (inside, kept as is) or the number of clipped pieces,
    and whether it was clipped. counts: (M,) int64; clipped: (M,) bool."""
    m = tris.shape[0]
    n_planes = N_FIXED_PLANES + dist.shape[1]
    counts = np.zeros(m, np.int64)
    clipped = np.zeros(m, np.bool_)
    for t in nb.prange(m):
        c0, c1, c2 = codes[tris[t, 0]], codes[tris[t, 1]], codes[tris[t, 2]]
        any_out, all_out = c0 | c1 | c2, c0 & c1 & c2
        if all_out != 0:
            continue
        if any_out == 0:
            counts[t] = 1
            continue
        poly = np.empty((MAX_POLY, 7 + dist.shape[1]))
        tmp = np.empty((MAX_POLY, 7 + dist.shape[1]))
        n = _clip_triangle(clip, tris[t], dist, gx, gy, any_out, n_planes, poly, tmp)
        counts[t] = max(n - 2, 0)
        clipped[t] = True
    return counts, clipped


@nb.njit(cache=True, parallel=True)
def _emit_pieces(clip, tris, dist, codes, gx, gy, counts, clipped, offsets, clip_offsets, rsrc, rcl, cpos, cbary):
    """Write the raster triangles in the original order (fan triangulation of clipped
    polygons). rsrc: (K,) original triangle; rcl: (K,) row of cpos/cbary for a clipped
    piece, −1 for a triangle drawn as it is; cpos: (C, 3, 4) the pieces' clip coords;
    cbary: (C, 3, 3) original barycentrics of the pieces' vertices."""
    m = tris.shape[0]
    n_planes = N_FIXED_PLANES + dist.shape[1]
    for t in nb.prange(m):
        if counts[t] == 0:
            continue
        o = offsets[t]
        if not clipped[t]:
            rsrc[o] = t
            rcl[o] = -1
            continue
        any_out = codes[tris[t, 0]] | codes[tris[t, 1]] | codes[tris[t, 2]]
        poly = np.empty((MAX_POLY, 7 + dist.shape[1]))
        tmp = np.empty((MAX_POLY, 7 + dist.shape[1]))
        n = _clip_triangle(clip, tris[t], dist, gx, gy, any_out, n_planes, poly, tmp)
        c = clip_offsets[t]
        for k in range(n - 2):
            for v in range(3):
                src = 0 if v == 0 else k + v
                cpos[c + k, v, :] = poly[src, :4]
                cbary[c + k, v, :] = poly[src, 4:7]
            rsrc[o + k] = t
            rcl[o + k] = c + k


def clip_triangles(clip: np.ndarray, tris: np.ndarray, dist: np.ndarray, guard: tuple[float, float]):
    """Clip triangles against near/far, the guard band and user planes.

    clip:  (N, 4) float64 clip-space positions.
    tris:  (M, 3) int32 vertex indices.
    dist:  (N, P) float64 user clip distances (P ≤ 2; kept where ≥ 0).
    guard: (gx, gy) guard-band extents in NDC units.
    Returns the K raster triangles in submission order as rsrc (K,) int32 (original
    triangle) and rcl (K,) int32 (−1: drawn as it is, else a row of the clipped pieces'
    cpos (C, 3, 4) float64 clip coords and cbary (C, 3, 3) float64 original barycentrics).
    """
    gx, gy = float(guard[0]), float(guard[1])
    codes = _outcodes(clip, dist, gx, gy)
    counts, clipped = _count_pieces(clip, tris, dist, codes, gx, gy)
    if not clipped.any() and counts.all():  # nothing to clip or reject: the common case
        return (np.arange(len(tris), dtype=np.int32), np.full(len(tris), -1, np.int32),
                np.empty((0, 3, 4)), np.empty((0, 3, 3)))
    offsets = np.zeros(len(counts) + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    clip_counts = np.where(clipped, counts, 0)
    clip_offsets = np.zeros(len(counts) + 1, np.int64)
    np.cumsum(clip_counts, out=clip_offsets[1:])
    k, c = int(offsets[-1]), int(clip_offsets[-1])
    rsrc = np.empty(k, np.int32)
    rcl = np.empty(k, np.int32)
    cpos = np.empty((c, 3, 4), np.float64)
    cbary = np.empty((c, 3, 3), np.float64)
    _emit_pieces(clip, tris, dist, codes, gx, gy, counts, clipped, offsets, clip_offsets, rsrc, rcl, cpos, cbary)
    return rsrc, rcl, cpos, cbary
