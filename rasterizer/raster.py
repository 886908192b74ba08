"""Triangle setup, tile binning and traversal (numba).

Window coordinates are snapped to 1/256 pixel (8 sub-pixel bits, as GPUs do) and the
edge functions E(P) = A·Px + B·Py + C are evaluated directly at each pixel centre in
float64. All terms are integers below 2^47 (the guard band bounds |x|, |y| to 2^14
pixels), so every E is *exact*: coverage is decided by exact signs, shared edges are
covered exactly once (top-left rule, D3D10 convention with y down: an edge is "left"
when A > 0 and "top" when A = 0, B > 0), and the result does not depend on which tile
or thread evaluates a pixel (Pineda 1988; Olano & Greer 1997).

Triangle setup is done twice, both times by the same function: once for every triangle
to find its facing and pixel bounds for binning, and again in each tile that draws it
(cheap, and it keeps no large per-triangle arrays in memory). Fragments are processed
in submission order per pixel; tiles own disjoint pixels, so the output is
bit-identical for any number of threads.

Per-fragment operations follow GL 4.6 §17.3: stencil test → (sfail) → depth test →
(dpfail | dppass) → depth write (only with the depth test enabled, as in GL) →
visibility-buffer write (only when colour writes are enabled).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from .state import STENCIL_MAX, Cull, Func, StencilOp

SUBPIXEL = 256.0  # 8 sub-pixel bits
HALF = 128.0  # pixel centre offset in sub-pixel units
TILE = 128  # tile size in pixels
GUARD_PIXELS = 16384.0  # window coordinates are kept within ±GUARD_PIXELS of the viewport


@nb.njit(cache=True, inline="always")
def _compare(func, a, b):
    """GL comparison `a func b` (GL 4.6 §17.3.5 / §17.3.6), func a Func."""
    if func == Func.LESS:
        return a < b
    if func == Func.EQUAL:
        return a == b
    if func == Func.LEQUAL:
        return a <= b
    if func == Func.GREATER:
        return a > b
    if func == Func.NOTEQUAL:
        return a != b
    if func == Func.GEQUAL:
        return a >= b
    return func == Func.ALWAYS


@nb.njit(cache=True, inline="always")
def _stencil_op(op, s, ref):
    """StencilOp `op` applied to the stored 8-bit value s (as int) (GL 4.6 §17.3.5)."""
    if op == StencilOp.KEEP:
        return s
    if op == StencilOp.ZERO:
        return 0
    if op == StencilOp.REPLACE:
        return ref
    if op == StencilOp.INCR:
        return s + 1 if s < STENCIL_MAX else STENCIL_MAX
    if op == StencilOp.DECR:
        return s - 1 if s > 0 else 0
    if op == StencilOp.INVERT:
        return (~s) & STENCIL_MAX
    if op == StencilOp.INCR_WRAP:
        return (s + 1) & STENCIL_MAX
    return (s - 1) & STENCIL_MAX  # DECR_WRAP


# Layout of one triangle's setup record (float64), filled by _setup.
R_EDGE = 0  # 9: per vertex i the opposite snapped edge's A, B, C − bias (E ≥ 0 inside)
R_BARY = 9  # 4: b1 = c1x·ux + c1y·uy, b2 = c2x·ux + c2y·uy with u = P − P0 (unsnapped)
R_ORG = 13  # 2: P0, the unsnapped vertex 0 in sub-pixel units
R_Z = 15  # 3: depth plane z0, zx, zy: z(P) = z0 + zx·ux + zy·uy
R_INVW = 18  # 3: 1/w per vertex
R_SWAP = 21  # 1.0 when vertices 1 and 2 were exchanged to make the area positive
R_FRONT = 22  # 1.0 for a front face
R_BBOX = 23  # 4: x0, y0, x1, y1 inclusive pixel bounds (empty when x0 > x1)
R_INVA = 27  # 3: 1/(256·A) per edge (0 for horizontal edges), for the row spans
R_SIZE = 30


@nb.njit(cache=True, inline="always")
def _window(clip, tris, cpos, src, c, v, vx, vy, vw, vh):
    """Vertex v of a raster triangle (original: clip[tris[src]], clipped: cpos[c]) in
    window space: (x, y) in sub-pixel units, depth in [0, 1] units, 1/w."""
    if c < 0:
        idx = tris[src, v]
        x, y, z, w = clip[idx, 0], clip[idx, 1], clip[idx, 2], clip[idx, 3]
    else:
        x, y, z, w = cpos[c, v, 0], cpos[c, v, 1], cpos[c, v, 2], cpos[c, v, 3]
    iw = 1.0 / w if w > 0.0 else 0.0
    xw = (vx + (x * iw + 1.0) * 0.5 * vw) * SUBPIXEL
    yw = (vy + (1.0 - y * iw) * 0.5 * vh) * SUBPIXEL
    return xw, yw, (z * iw + 1.0) * 0.5, iw


@nb.njit(cache=True, inline="always")
def _sane(x, y, z, iw):
    """Positive w and finite, bounded coordinates (the guard band bounds x and y)."""
    return iw > 0.0 and abs(x) < 1e15 and abs(y) < 1e15 and abs(z) < 1e15


@nb.njit(cache=True, inline="always")
def _setup(clip, tris, cpos, rsrc, rcl, t, vp, cull, front_ccw, offset_factor, offset_units, full, rec):
    """Set up raster triangle t into rec (R_SIZE,): bounds and facing, and with `full`
    also edges, barycentric and depth planes. clip (N, 4) / tris (M, 3) hold the
    original triangles, cpos (C, 3, 4) the clipped pieces (see clip.clip_triangles).
    Returns False when it draws nothing (w ≤ 0, zero area, culled, off-viewport).

    Coverage uses the snapped vertices (exact); depth and barycentrics use the unsnapped
    ones, so snapping moves edges by at most 1/512 pixel but never biases depth.
    No array views are made here: numba reference-counts views atomically, which
    serialises threads that share an array."""
    vx, vy, vw, vh = vp[0], vp[1], vp[2], vp[3]
    src, c = rsrc[t], rcl[t]
    # Perspective divide and viewport transform, in sub-pixel units.
    fx0, fy0, z0, iw0 = _window(clip, tris, cpos, src, c, 0, vx, vy, vw, vh)
    fx1, fy1, z1, iw1 = _window(clip, tris, cpos, src, c, 1, vx, vy, vw, vh)
    fx2, fy2, z2, iw2 = _window(clip, tris, cpos, src, c, 2, vx, vy, vw, vh)
    if not (_sane(fx0, fy0, z0, iw0) and _sane(fx1, fy1, z1, iw1) and _sane(fx2, fy2, z2, iw2)):
        return False
    # Snapping to 1/256 pixel: integers, so the edge functions below are exact.
    x0, x1, x2 = math.floor(fx0 + 0.5), math.floor(fx1 + 0.5), math.floor(fx2 + 0.5)
    y0, y1, y2 = math.floor(fy0 + 0.5), math.floor(fy1 + 0.5), math.floor(fy2 + 0.5)
    # Facing (CCW in NDC is clockwise in y-down window space) and culling.
    area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    if area == 0.0:
        return False
    is_front = (area < 0.0) == front_ccw
    if (cull == Cull.BACK and not is_front) or (cull == Cull.FRONT and is_front):
        return False
    rec[R_SWAP] = 0.0
    if area < 0.0:
        x1, x2 = x2, x1
        y1, y2 = y2, y1
        fx1, fx2 = fx2, fx1
        fy1, fy2 = fy2, fy1
        z1, z2 = z2, z1
        iw1, iw2 = iw2, iw1
        area = -area
        rec[R_SWAP] = 1.0
    rec[R_FRONT] = 1.0 if is_front else 0.0
    rec[R_INVW], rec[R_INVW + 1], rec[R_INVW + 2] = iw0, iw1, iw2
    # Pixel bounds: centres (j + ½)·256 inside the snapped bounding box and viewport.
    bx0 = max(vx, int(math.ceil((min(x0, x1, x2) - HALF) / SUBPIXEL)))
    bx1 = min(vx + vw - 1, int(math.floor((max(x0, x1, x2) - HALF) / SUBPIXEL)))
    by0 = max(vy, int(math.ceil((min(y0, y1, y2) - HALF) / SUBPIXEL)))
    by1 = min(vy + vh - 1, int(math.floor((max(y0, y1, y2) - HALF) / SUBPIXEL)))
    if bx0 > bx1 or by0 > by1:
        return False
    rec[R_BBOX], rec[R_BBOX + 1], rec[R_BBOX + 2], rec[R_BBOX + 3] = bx0, by0, bx1, by1
    if not full:
        return True
    # Edge functions (vertex i ↔ edge i+1 → i+2) with the top-left bias.
    _edge(rec, 0, x1, y1, x2, y2)
    _edge(rec, 1, x2, y2, x0, y0)
    _edge(rec, 2, x0, y0, x1, y1)
    for i in range(3):
        ea = rec[R_EDGE + 3 * i]
        rec[R_INVA + i] = 1.0 / (ea * SUBPIXEL) if ea != 0.0 else 0.0
    # Barycentric plane of the unsnapped triangle (the snapped one for slivers whose
    # unsnapped orientation disagrees).
    d1x, d1y, d2x, d2y = fx1 - fx0, fy1 - fy0, fx2 - fx0, fy2 - fy0
    f_area = d1x * d2y - d2x * d1y
    if not f_area > 0.0:
        fx0, fy0 = x0, y0
        d1x, d1y, d2x, d2y = x1 - x0, y1 - y0, x2 - x0, y2 - y0
        f_area = area
    c1x, c1y, c2x, c2y = d2y / f_area, -d2x / f_area, -d1y / f_area, d1x / f_area
    rec[R_BARY], rec[R_BARY + 1], rec[R_BARY + 2], rec[R_BARY + 3] = c1x, c1y, c2x, c2y
    rec[R_ORG], rec[R_ORG + 1] = fx0, fy0
    # Depth plane; polygon offset (GL 4.6 §14.6.5): slope per pixel, r for float depth.
    zx = c1x * (z1 - z0) + c2x * (z2 - z0)
    zy = c1y * (z1 - z0) + c2y * (z2 - z0)
    if offset_factor != 0.0 or offset_units != 0.0:
        slope = max(abs(zx), abs(zy)) * SUBPIXEL
        zmax = max(abs(z0), abs(z1), abs(z2))
        e = math.frexp(zmax)[1] - 1 if zmax > 0.0 else -126
        z0 += offset_factor * slope + offset_units * math.ldexp(1.0, e - 23)
    rec[R_Z], rec[R_Z + 1], rec[R_Z + 2] = z0, zx, zy
    return True


@nb.njit(cache=True, inline="always")
def _edge(rec, i, xa, ya, xb, yb):
    """Edge a → b: E(P) = A·Px + B·Py + C, positive on the inside (area > 0)."""
    ea = ya - yb
    eb = xb - xa
    ec = xa * yb - xb * ya
    top_left = ea > 0.0 or (ea == 0.0 and eb > 0.0)
    bias = 0.0 if top_left else 1.0
    rec[R_EDGE + 3 * i], rec[R_EDGE + 3 * i + 1], rec[R_EDGE + 3 * i + 2] = ea, eb, ec - bias


@nb.njit(cache=True, parallel=True)
def bounds(clip, tris, cpos, rsrc, rcl, vp, cull, front_ccw):
    """(K, 4) int64 pixel bounds x0, y0, x1, y1 of each raster triangle that draws
    something (x0 > x1 for those that do not)."""
    k = rsrc.shape[0]
    bbox = np.empty((k, 4), np.int64)
    chunk = 1024
    for c in nb.prange((k + chunk - 1) // chunk):
        rec = np.empty(R_SIZE)  # one scratch record per chunk, not per triangle
        for t in range(c * chunk, min(k, (c + 1) * chunk)):
            if _setup(clip, tris, cpos, rsrc, rcl, t, vp, cull, front_ccw, 0.0, 0.0, False, rec):
                for q in range(4):
                    bbox[t, q] = int(rec[R_BBOX + q])
            else:
                bbox[t, 0], bbox[t, 1], bbox[t, 2], bbox[t, 3] = 1, 1, 0, 0
    return bbox


@nb.njit(cache=True)
def bin_triangles(bbox, tiles_x, tiles_y):
    """Tile lists in submission order. Returns (starts (T+1,) int64, items (n,) int32)."""
    n_tiles = tiles_x * tiles_y
    counts = np.zeros(n_tiles + 1, np.int64)
    k = bbox.shape[0]
    for t in range(k):
        if bbox[t, 0] > bbox[t, 2]:
            continue
        for ty in range(bbox[t, 1] // TILE, bbox[t, 3] // TILE + 1):
            for tx in range(bbox[t, 0] // TILE, bbox[t, 2] // TILE + 1):
                counts[ty * tiles_x + tx + 1] += 1
    starts = np.cumsum(counts)
    fill = starts[:-1].copy()
    items = np.empty(starts[-1], np.int32)
    for t in range(k):
        if bbox[t, 0] > bbox[t, 2]:
            continue
        for ty in range(bbox[t, 1] // TILE, bbox[t, 3] // TILE + 1):
            for tx in range(bbox[t, 0] // TILE, bbox[t, 2] // TILE + 1):
                tile = ty * tiles_x + tx
                items[fill[tile]] = t
                fill[tile] += 1
    return starts, items


@nb.njit(cache=True, inline="always")
def _row_span(rec, py, j0, j1):
    """Exact column range [lo, hi] of pixels in row centre py (sub-pixel units) inside
    the triangle, clipped to [j0, j1]; lo > hi when empty.

    Per edge E(j) = a·j + k with a = 256·A and k = 128·A + B·py + C, exact integers held
    in float64: E ≥ 0 ⇔ j ≥ −k/a (a > 0) or j ≤ −k/a (a < 0). The quotient (by the
    stored reciprocal) gives a candidate bound, which one exact evaluation of E on each
    side corrects."""
    lo, hi = j0, j1
    for i in range(3):
        ea = rec[R_EDGE + 3 * i]
        kk = ea * HALF + rec[R_EDGE + 3 * i + 1] * py + rec[R_EDGE + 3 * i + 2]
        a = ea * SUBPIXEL
        q = -kk * rec[R_INVA + i]  # ≈ −k/a; off by far less than 1, corrected below
        if a > 0.0:
            c = math.ceil(q)
            if a * (c - 1.0) + kk >= 0.0:
                c -= 1.0
            elif a * c + kk < 0.0:
                c += 1.0
            lo = max(lo, int(c))
        elif a < 0.0:
            c = math.floor(q)
            if a * (c + 1.0) + kk >= 0.0:
                c += 1.0
            elif a * c + kk < 0.0:
                c -= 1.0
            hi = min(hi, int(c))
        elif kk < 0.0:
            return 1, 0
    return lo, hi


@nb.njit(cache=True)
def _depth_span(depth, i, j_lo, j_hi, z_row, zx, ox, or_equal):
    """Depth test LESS (or LEQUAL) and write over pixels j_lo..j_hi (≥ 0) of row i;
    returns the number of fragments that passed. Indices are unsigned so that numba
    drops its negative-index wraparound, which keeps this loop from vectorizing."""
    n = 0
    iu = np.uint64(i)
    if or_equal:
        for j in range(j_lo, j_hi + 1):
            zf = np.float32(min(max(z_row + zx * (j * SUBPIXEL + HALF - ox), 0.0), 1.0))
            ju = np.uint64(j)
            d = depth[iu, ju]
            n += zf <= d
            depth[iu, ju] = zf if zf <= d else d
    else:
        for j in range(j_lo, j_hi + 1):
            zf = np.float32(min(max(z_row + zx * (j * SUBPIXEL + HALF - ox), 0.0), 1.0))
            ju = np.uint64(j)
            d = depth[iu, ju]
            n += zf < d
            depth[iu, ju] = zf if zf < d else d
    return n


@nb.njit(cache=True, inline="always")
def _write_stencil(stencil, i, j, op, s, ref, wmask):
    ns = _stencil_op(op, s, ref)
    stencil[i, j] = np.uint8((s & ~wmask) | (ns & wmask))


@nb.njit(cache=True, parallel=True)
def traverse(
    clip, tris, cpos, rsrc, rcl, cbary, vp, cull, front_ccw, offset_factor, offset_units,
    starts, items, order, tiles_x,
    depth, stencil, vis_tri, vis_bary, vis_depth,
    depth_test, depth_func, depth_write,
    stencil_on, st_faces, write_vis,
):
    """Rasterize the binned triangles into depth/stencil and the visibility buffer.

    clip, tris, cpos, rsrc, rcl, cbary: the raster triangles (see clip.clip_triangles).
    depth (H, W) float32, stencil (H, W) uint8; vis_tri (H, W) int32 original triangle id,
    vis_bary (H, W, 2) float32 perspective-correct barycentrics (b1, b2) of the original
    triangle, vis_depth (H, W) float32 (only written when write_vis).
    st_faces: (2, 7) int64 for front and back faces: func, ref, read_mask, write_mask,
    sfail, dpfail, dppass.
    order: (T,) tile processing order (scrambled to balance threads; any order gives the
    same image). Returns (4,) int64 counts (docs/work.md): fragments that passed all
    tests, fragments rasterized (covered pixel centres), depth tests, stencil tests.
    """
    n_tiles = order.shape[0]
    counts = np.zeros((n_tiles, 4), np.int64)  # per tile: no shared counters between threads
    depth_only_less = (depth_test and depth_write and (depth_func == Func.LESS or depth_func == Func.LEQUAL)
                       and not stencil_on and not write_vis)
    for k in nb.prange(n_tiles):
        tile = order[k]
        tx0 = (tile % tiles_x) * TILE
        ty0 = (tile // tiles_x) * TILE
        rec = np.empty(R_SIZE)
        count = 0
        covered = 0
        depth_tests = 0
        stencil_tests = 0
        for it in range(starts[tile], starts[tile + 1]):
            t = items[it]
            _setup(clip, tris, cpos, rsrc, rcl, t, vp, cull, front_ccw, offset_factor, offset_units, True, rec)
            f = 0 if rec[R_FRONT] > 0.0 else 1
            s_func, s_ref, s_rmask, s_wmask = st_faces[f, 0], st_faces[f, 1], st_faces[f, 2], st_faces[f, 3]
            s_sfail, s_dpfail, s_dppass = st_faces[f, 4], st_faces[f, 5], st_faces[f, 6]
            x_lo = max(int(rec[R_BBOX]), tx0)
            y_lo = max(int(rec[R_BBOX + 1]), ty0)
            x_hi = min(int(rec[R_BBOX + 2]), tx0 + TILE - 1)
            y_hi = min(int(rec[R_BBOX + 3]), ty0 + TILE - 1)
            z0, zx, zy = rec[R_Z], rec[R_Z + 1], rec[R_Z + 2]
            ox, oy = rec[R_ORG], rec[R_ORG + 1]
            for i in range(y_lo, y_hi + 1):
                py = i * SUBPIXEL + HALF
                j_lo, j_hi = _row_span(rec, py, x_lo, x_hi)
                z_row = z0 + zy * (py - oy)  # unsnapped origin: u = P − P0
                covered += max(j_hi - j_lo + 1, 0)
                if depth_only_less:
                    depth_tests += max(j_hi - j_lo + 1, 0)
                    # Depth-only LESS/LEQUAL with writes and no stencil: a branch-free
                    # min() loop the compiler vectorizes; same result as the general path.
                    count += _depth_span(depth, i, j_lo, j_hi, z_row, zx, ox, depth_func == Func.LEQUAL)
                    continue
                for j in range(j_lo, j_hi + 1):
                    # Window depth is affine in screen space: evaluate the plane directly.
                    px = j * SUBPIXEL + HALF
                    iu, ju = np.uint64(i), np.uint64(j)  # unsigned: no wraparound code
                    zf = np.float32(min(max(z_row + zx * (px - ox), 0.0), 1.0))
                    # Stencil test, then depth test (GL 4.6 §17.3.5, §17.3.6).
                    s = 0
                    if stencil_on:
                        stencil_tests += 1
                        s = np.int64(stencil[iu, ju])
                        if not _compare(s_func, s_ref & s_rmask, s & s_rmask):
                            _write_stencil(stencil, iu, ju, s_sfail, s, s_ref, s_wmask)
                            continue
                    depth_tests += depth_test
                    if depth_test and not _compare(depth_func, zf, depth[iu, ju]):
                        if stencil_on:
                            _write_stencil(stencil, iu, ju, s_dpfail, s, s_ref, s_wmask)
                        continue
                    if stencil_on:
                        _write_stencil(stencil, iu, ju, s_dppass, s, s_ref, s_wmask)
                    if depth_test and depth_write:
                        depth[iu, ju] = zf
                    count += 1
                    if write_vis:
                        _write_vis(rec, rsrc[t], rcl[t], cbary, px, py, zf, vis_tri, vis_bary, vis_depth, iu, ju)
        counts[k, 0] = count
        counts[k, 1] = covered
        counts[k, 2] = depth_tests
        counts[k, 3] = stencil_tests
    return counts.sum(axis=0)


@nb.njit(cache=True, inline="always")
def _write_vis(rec, src, c, cbary, px, py, zf, vis_tri, vis_bary, vis_depth, i, j):
    """Store the fragment's original triangle and perspective-correct barycentrics."""
    ux, uy = px - rec[R_ORG], py - rec[R_ORG + 1]
    s1 = rec[R_BARY] * ux + rec[R_BARY + 1] * uy
    s2 = rec[R_BARY + 2] * ux + rec[R_BARY + 3] * uy
    # Perspective correction (Heckbert & Moreton 1991; GL 4.6 eq. 14.9): b_i/w_i renormalised.
    q0 = (1.0 - s1 - s2) * rec[R_INVW]
    q1 = s1 * rec[R_INVW + 1]
    q2 = s2 * rec[R_INVW + 2]
    inv_sum = 1.0 / (q0 + q1 + q2)
    q0, q1, q2 = q0 * inv_sum, q1 * inv_sum, q2 * inv_sum
    if rec[R_SWAP] > 0.0:
        q1, q2 = q2, q1
    if c >= 0:
        # Clipped piece: compose with the piece's original barycentrics.
        o1 = q0 * cbary[c, 0, 1] + q1 * cbary[c, 1, 1] + q2 * cbary[c, 2, 1]
        o2 = q0 * cbary[c, 0, 2] + q1 * cbary[c, 1, 2] + q2 * cbary[c, 2, 2]
        q1, q2 = o1, o2
    vis_tri[i, j] = src
    vis_bary[i, j, 0] = q1
    vis_bary[i, j, 1] = q2
    vis_depth[i, j] = zf


def tile_order(n_tiles: int) -> np.ndarray:
    """A fixed scrambled permutation of the tiles (Knuth multiplicative hash), so that
    numba's contiguous per-thread chunks each get tiles from all over the image."""
    keys = (np.arange(n_tiles, dtype=np.uint64) * np.uint64(2654435761)) % np.uint64(2**32)
    return np.argsort(keys, kind="stable").astype(np.int64)
