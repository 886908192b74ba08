"""`soft_shadow_volume`: soft shadows of area lights from penumbra wedges (Assarsson &
Akenine-Möller 2003, "A Geometry-based Soft Shadow Volume Algorithm using Graphics
Hardware", SIGGRAPH; after Akenine-Möller & Assarsson 2002, "Approximate Soft Shadows
on Arbitrary Surfaces using Penumbra Wedges", EGWR).

Two passes per area light:

1. the hard shadow volume from the light's centre c (`shadow_volume`'s stencil pass,
   infinite volumes, z-pass / z-fail as `mode` says): at each visible point p the
   stencil holds w, the number of volumes around p — the winding number of the
   occluders' silhouette, projected from p onto the light, around c;
2. the wedges: every silhouette edge of a caster as seen from c (`shadow_volume.
   light_edges`) corrects the hard term where its projection from p crosses the light.

Why that gives the light's covered area. Let L be the light as seen from p — the
rectangle itself (rect lights), or the disc of the sphere's radius across the direction
p → c (sphere lights, as the paper's spherical lights) — in 2D coordinates of its plane
with c at the origin, and let the silhouette edges, projected from p onto that plane,
be the segments a_e → b_e of closed loops.
The area of L that the loops cover (counted with their winding) is a fan sum from c:

    A = Σ_e σ_e |T_e ∩ L|,   T_e = triangle (c, a_e, b_e),   σ_e = ±1 (orientation).

Where segment e does not meet L, T_e ∩ L is the whole sector of L between the rays
c → a_e and c → b_e (L is convex and holds c); summed around a loop those sectors give
w |L|. So only the edges that cross L — the wedge's pixels — differ from the hard shadow:

    A = w |L| − Σ_{e meets L} ± |F_e|,   F_e = L ∩ sector(a_e, b_e) ∩ {beyond the line a_e b_e}

and the light's visible share is V = clamp(1 − w + Σ ± |F_e| / |L|, 0, 1), with + where
the region beyond the edge (away from c) is outside the occluder there — decided by the
projected third corner of the light-facing triangle that holds the edge, which lies on
the occluder's side. |F_e| is exact here: the rectangle clipped by three half-planes
(Sutherland & Hodgman 1974) for rect lights; for the disc, the sector's r²θ/2 less the
disc's intersection with T_e (the segment split where it meets the circle: triangles
inside, circular sectors outside). The paper looks the same area up in a 4D coverage
texture per wedge pixel; here each (fragment, edge) pair that meets the light is one
texture tap of the work counters.

The approximations are the method's own (and the report measures them):
  * silhouette from the centre: the edges are the silhouette as seen from c, not from
    each point of the light, so an occluder whose silhouette changes across the light
    (round and concave meshes) gets a slightly wrong penumbra;
  * overlap: coverages add. Where two occluders (or two folds of one mesh's silhouette)
    cover the same part of the light, it is counted twice: V is too dark there
    (`mesh_sphere_light`'s blob shows it; a test measures it against the oracle).
  * occluder parts farther from p than the light's plane (a sphere light's: the disc's,
    through its centre), or behind p, are clipped off each edge: they cannot hide the
    light, unless they pass within the sphere's radius of its centre.

Which edges a fragment tries (the wedges' rasterization, here binning): the image is cut
into TILE² pixel tiles; an edge goes into the list of every tile whose fragments' world
bounds meet its wedge's bounds (wedge_boxes: the wedge within the fragments' box). Each
fragment then tests the edges of its tile exactly — does the projected edge meet the
light? (the paper's pixel-shader test of a wedge fragment) — in ascending order, so the
result is the same as trying every edge. Point, spot and directional lights get the
hard volume only (as `shadow_volume`).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..lights import area_kind, is_area, label, light_point
from ..passes import CameraPass, close_frame, open_frame
from ..compose import ShadowSpec
from ..schema import Param, Technique, area_samples
from . import shadow_volume as sv

RECT, DISC = 0, 1
T_MIN = 1e-6  # the clipped edge's least depth fraction towards the light (0 = at p)
CHUNK = 256  # fragments per parallel work item


# ----------------------------------------------------------------------------- area of F_e


@nb.njit(cache=True)
def _clip(buf, src, dst, n, nx, ny, k):
    """Sutherland–Hodgman: the convex polygon in rows (src, src + 1) of buf (x, y)[:n]
    clipped to nx·x + ny·y + k ≥ 0, written to rows (dst, dst + 1); returns its vertex
    count. (Rows of one scratch array, indexed in place: no views in the inner loop.)"""
    m = 0
    j = n - 1
    dj = nx * buf[src, j] + ny * buf[src + 1, j] + k
    for i in range(n):  # the polygon's edges j → i
        di = nx * buf[src, i] + ny * buf[src + 1, i] + k
        if (di >= 0.0) != (dj >= 0.0):
            f = dj / (dj - di)
            buf[dst, m] = buf[src, j] + f * (buf[src, i] - buf[src, j])
            buf[dst + 1, m] = buf[src + 1, j] + f * (buf[src + 1, i] - buf[src + 1, j])
            m += 1
        if di >= 0.0:
            buf[dst, m] = buf[src, i]
            buf[dst + 1, m] = buf[src + 1, i]
            m += 1
        j, dj = i, di
    return m


@nb.njit(cache=True)
def _polygon_area(buf, row, n):
    s = 0.0
    j = n - 1
    for i in range(n):
        s += buf[row, j] * buf[row + 1, i] - buf[row, i] * buf[row + 1, j]
        j = i
    return 0.5 * abs(s)


@nb.njit(cache=True)
def _far_rect(poly, ax, ay, bx, by, scratch):
    """|F| for the convex polygon poly (n, 2) (c at the origin) and the segment a → b with
    a × b > 0 (counter-clockwise about c); scratch (4, n + 3) float64 for the clipped
    polygons (each clip adds at most one vertex)."""
    n = poly.shape[0]
    for i in range(n):
        scratch[0, i], scratch[1, i] = poly[i, 0], poly[i, 1]
    n = _clip(scratch, 0, 2, n, -ay, ax, 0.0)  # a × x ≥ 0: left of the ray c → a
    n = _clip(scratch, 2, 0, n, by, -bx, 0.0)  # x × b ≥ 0: right of the ray c → b
    ex, ey = bx - ax, by - ay
    n = _clip(scratch, 0, 2, n, ey, -ex, -(ey * ax - ex * ay))  # (b − a) × (x − a) ≤ 0: beyond
    return _polygon_area(scratch, 2, n)


@nb.njit(cache=True)
def _disc_piece(px, py, qx, qy, r):
    """Signed area of the disc (radius r, centre c) ∩ triangle (c, p, q) for a piece p → q
    wholly inside or wholly outside the circle (decided at its midpoint)."""
    cross = px * qy - py * qx
    mx, my = 0.5 * (px + qx), 0.5 * (py + qy)
    if mx * mx + my * my <= r * r:
        return 0.5 * cross
    return 0.5 * r * r * math.atan2(cross, px * qx + py * qy)


@nb.njit(cache=True)
def _far_disc(r, ax, ay, bx, by):
    """|F| for the disc of radius r about c and the segment a → b: the sector's area less
    the disc ∩ triangle (c, a, b), the segment split where it meets the circle. The
    crossings come from the line's distance to c (a clipped end may lie 10⁶ radii away,
    where the quadratic's discriminant would cancel)."""
    dx, dy = bx - ax, by - ay
    length = math.sqrt(dx * dx + dy * dy)
    ts = [0.0, 1.0, 1.0, 1.0]
    nt = 1
    if length > 0.0:
        ux, uy = dx / length, dy / length
        h = ax * uy - ay * ux  # c's distance from the line (signed)
        if abs(h) < r:
            half = math.sqrt(r * r - h * h)
            along = -(ax * ux + ay * uy)  # the foot of c on the line, from a
            for s in (along - half, along + half):
                t = s / length
                if 0.0 < t < 1.0:
                    ts[nt] = t
                    nt += 1
    ts[nt] = 1.0
    inside = 0.0
    for i in range(nt):
        t0, t1 = ts[i], ts[i + 1]
        inside += _disc_piece(ax + t0 * dx, ay + t0 * dy, ax + t1 * dx, ay + t1 * dy, r)
    sector = 0.5 * r * r * math.atan2(ax * by - ay * bx, ax * bx + ay * by)
    return abs(sector - inside)


@nb.njit(cache=True)
def _far(kind, poly, radius, ax, ay, bx, by, scratch):
    """|F| of the segment a → b (either turn about c) for the light `kind` (scratch:
    _far_rect's)."""
    if ax * by - ay * bx < 0.0:  # counter-clockwise about c for F's half-planes
        ax, ay, bx, by = bx, by, ax, ay
    return _far_rect(poly, ax, ay, bx, by, scratch) if kind == RECT else _far_disc(radius, ax, ay, bx, by)


def far_area(kind: int, poly: np.ndarray, radius: float, a, b) -> float:
    """|F| = |L ∩ sector(a, b) ∩ beyond the line ab| for light kind RECT (the convex
    polygon poly (n, 2) float64 about c) or DISC (radius), segment a, b (2,) in the light's
    plane with c at the origin."""
    poly = np.ascontiguousarray(poly, np.float64)
    return float(_far(kind, poly, float(radius), float(a[0]), float(a[1]), float(b[0]), float(b[1]),
                      np.empty((4, len(poly) + 3))))


# ----------------------------------------------------------------------------- the wedges


@nb.njit(cache=True)
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@nb.njit(cache=True)
def _lerp(a, b, s):
    """a + s (b − a) of 3-tuples."""
    return (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]), a[2] + s * (b[2] - a[2]))


@nb.njit(cache=True)
def _frame(kind, p, c, normal, e1, e2):
    """The light's plane as seen from p (3-tuples): unit m towards the light, the
    distance D of its plane from p along m, and its in-plane axes — fixed for a rect
    light, across p → c for a disc (Duff et al. 2017, "Building an Orthonormal Basis,
    Revisited")."""
    if kind == RECT:
        m = (-normal[0], -normal[1], -normal[2])
        return m, _dot((c[0] - p[0], c[1] - p[1], c[2] - p[2]), m), e1, e2
    d = (c[0] - p[0], c[1] - p[1], c[2] - p[2])
    dist = math.sqrt(_dot(d, d))
    inv = 1.0 / max(dist, 1e-300)
    m = (d[0] * inv, d[1] * inv, d[2] * inv)
    sign = math.copysign(1.0, m[2])
    a = -1.0 / (sign + m[2])
    b = m[0] * m[1] * a
    return (m, dist, (1.0 + sign * m[0] * m[0] * a, sign * b, -sign * m[0]),
            (b, sign + m[1] * m[1] * a, -m[1]))


@nb.njit(cache=True)
def _depth(q, p, m, dist):
    """Point q's depth fraction from p towards the light's plane (0 at p, 1 on the plane)."""
    return _dot((q[0] - p[0], q[1] - p[1], q[2] - p[2]), m) / dist


@nb.njit(cache=True)
def _onto(q, t, p, c, e1, e2):
    """2D coordinates on the light's plane (c at the origin) of q, at depth fraction
    t > 0, projected from p."""
    k = 1.0 / t
    x = (p[0] + (q[0] - p[0]) * k - c[0], p[1] + (q[1] - p[1]) * k - c[1], p[2] + (q[2] - p[2]) * k - c[2])
    return _dot(x, e1), _dot(x, e2)


@nb.njit(cache=True)
def _meets(kind, poly, radius, ax, ay, bx, by):
    """Whether the segment a → b meets the light: the disc (its distance from c), or the
    convex polygon poly (n, 2), counter-clockwise (Cyrus & Beck 1978: the segment's
    parameter range clipped by each edge's half-plane)."""
    dx, dy = bx - ax, by - ay
    if kind == DISC:
        q = dx * dx + dy * dy
        t = 0.0 if q == 0.0 else min(max(-(ax * dx + ay * dy) / q, 0.0), 1.0)
        x, y = ax + t * dx, ay + t * dy
        return x * x + y * y <= radius * radius
    t0, t1 = 0.0, 1.0
    n = poly.shape[0]
    for i in range(n):
        px, py = poly[i, 0], poly[i, 1]
        ex, ey = poly[(i + 1) % n, 0] - px, poly[(i + 1) % n, 1] - py
        f0 = ex * (ay - py) - ey * (ax - px)  # (edge) × (a − corner) ≥ 0: inside
        df = ex * dy - ey * dx
        if df == 0.0:
            if f0 < 0.0:
                return False
        elif df > 0.0:
            t0 = max(t0, -f0 / df)
        else:
            t1 = min(t1, -f0 / df)
        if t0 > t1:
            return False
    return True


@nb.njit(cache=True)
def _edge_term(p, a, b, o, c, m, dist, e1, e2, kind, poly, radius, scratch):
    """± |F_e| of one edge a → b (third corner o; 3-tuples) seen from p, and whether its
    projection met the light (p is in the edge's wedge): 0 where it did not."""
    ta = _depth(a, p, m, dist)
    tb = _depth(b, p, m, dist)
    # Clip to the part between p and the light's plane (T_MIN ≤ t ≤ 1).
    s0, s1 = 0.0, 1.0
    if ta == tb:
        if ta < T_MIN or ta > 1.0:
            return 0.0, False
    else:
        s_lo = (T_MIN - ta) / (tb - ta)
        s_hi = (1.0 - ta) / (tb - ta)
        if tb > ta:
            s0, s1 = max(s0, s_lo), min(s1, s_hi)
        else:
            s0, s1 = max(s0, s_hi), min(s1, s_lo)
        if s0 >= s1:
            return 0.0, False
    t0, t1 = ta + s0 * (tb - ta), ta + s1 * (tb - ta)
    qa, qb = _lerp(a, b, s0), _lerp(a, b, s1)
    ax, ay = _onto(qa, t0, p, c, e1, e2)
    bx, by = _onto(qb, t1, p, c, e1, e2)
    # The wedge test: does the projected segment meet the light?
    if not _meets(kind, poly, radius, ax, ay, bx, by):
        return 0.0, False
    around = ax * by - ay * bx  # a × b: the segment's turn about c
    if around == 0.0:
        return 0.0, True  # through c: F has no area
    # The occluder's side: a point of the light-facing triangle just inside the edge.
    mid = _lerp(qa, qb, 0.5)
    tm = 0.5 * (t0 + t1)
    to = _depth(o, p, m, dist)
    lam = 0.01 if to >= tm else min(0.01, 0.5 * tm / (tm - to))
    ix, iy = _onto(_lerp(mid, o, lam), tm + lam * (to - tm), p, c, e1, e2)
    side = (bx - ax) * (iy - ay) - (by - ay) * (ix - ax)  # (b − a) × (inner − a)
    if side == 0.0:
        return 0.0, True
    far = _far(kind, poly, radius, ax, ay, bx, by, scratch)
    # c lies on the side sign(around) of a → b: + where the occluder lies there too.
    return (far if (side > 0.0) == (around > 0.0) else -far), True


@nb.njit(cache=True)
def _row(x, i):
    return (x[i, 0], x[i, 1], x[i, 2])


@nb.njit(parallel=True, cache=True)
def _visibility(pos, tile, start, ids, winding, ea, eb, eo, kind, c, normal, e1, e2, poly, radius, area, out, taps):
    """out (K,) float32 ← V of fragments pos (K, 3) float64 world, from winding (K,) int32
    (the hard volume count at c) and edges ea, eb, eo (E, 3) float64 world (a → b, third
    corner); fragment k tries the edges ids[start[t]:start[t + 1]] of its tile t = tile[k],
    in ascending order (every edge whose wedge can reach the tile: the others add 0).
    taps (K,) int64 ← the edges whose projection met the light. c, normal, e1, e2: 3-tuples
    (light_shape)."""
    n_k = pos.shape[0]
    n_chunks = (n_k + CHUNK - 1) // CHUNK
    for chunk in nb.prange(n_chunks):
        scratch = np.empty((4, poly.shape[0] + 3))  # one per chunk of fragments, not per edge
        for k in range(chunk * CHUNK, min(n_k, (chunk + 1) * CHUNK)):
            p = _row(pos, k)
            m, dist, u, v = _frame(kind, p, c, normal, e1, e2)
            total = 0.0
            n = 0
            if dist > 0.0:  # in front of a one-sided rect light (a disc always faces p)
                t = tile[k]
                for j in range(start[t], start[t + 1]):
                    e = ids[j]
                    term, met = _edge_term(p, _row(ea, e), _row(eb, e), _row(eo, e), c, m, dist, u, v, kind, poly,
                                           radius, scratch)
                    total += term
                    n += met
            out[k] = min(max(1.0 - winding[k] + total / area, 0.0), 1.0)
            taps[k] = n


# ----------------------------------------------------------------------------- binning


@nb.njit(cache=True)
def _tile_boxes(pos, tile, n_tiles):
    """(n_tiles, 6) float64 world bounds (min xyz, max xyz) of each tile's fragments (an
    empty tile's are +inf, −inf)."""
    box = np.empty((n_tiles, 6))
    box[:, :3] = np.inf
    box[:, 3:] = -np.inf
    for k in range(pos.shape[0]):
        t = tile[k]
        for i in range(3):
            box[t, i] = min(box[t, i], pos[k, i])
            box[t, 3 + i] = max(box[t, 3 + i], pos[k, i])
    return box


@nb.njit(cache=True)
def _bin(tile_box, wedge_box):
    """CSR lists of the edges whose wedge bounds (E, 6) overlap each tile's (T, 6): start
    (T + 1,) int64, ids (M,) int32, each tile's edges ascending."""
    n_t, n_e = tile_box.shape[0], wedge_box.shape[0]
    start = np.zeros(n_t + 1, np.int64)
    for pass_ in range(2):  # count, then fill
        ids = np.empty(start[n_t], np.int32)
        for t in range(n_t):
            j = start[t] if pass_ == 1 else 0
            for e in range(n_e):
                if (wedge_box[e, 0] <= tile_box[t, 3] and tile_box[t, 0] <= wedge_box[e, 3]
                        and wedge_box[e, 1] <= tile_box[t, 4] and tile_box[t, 1] <= wedge_box[e, 4]
                        and wedge_box[e, 2] <= tile_box[t, 5] and tile_box[t, 2] <= wedge_box[e, 5]):
                    if pass_ == 1:
                        ids[j] = e
                    j += 1
            if pass_ == 0:
                start[t + 1] = j
        if pass_ == 0:
            start = np.cumsum(start)
    return start, ids


def wedge_boxes(a: np.ndarray, b: np.ndarray, shape: tuple, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(E, 6) float64 world bounds of each edge's wedge within the box [lo, hi] (3,) that
    holds the fragments, for the light of `shape` (light_shape's tuple); ±inf where no
    bound is found (an edge level with the light).

    A point p is in the wedge of edge a → b when a point q of the edge hides a light point
    x from it: p = x + s (q − x) with s = |p − x| / |q − x| ≥ 1. For every s ≤ S those
    points lie in the convex hull of the edge's ends and of l + S (q − l) over the ends q
    and the corners l of a solid around the light (light_shape), so that hull's bounds
    bound the wedge once S bounds s over the box: for a rect light from the heights below
    its plane (s = h_p / h_q), for a sphere from the distances (|p − x| ≤ |p − c| + r,
    |q − x| ≥ the edge's distance from c − r)."""
    kind, c, normal, _, _, _, r, _, corners = shape
    box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    if kind == RECT:
        height = lambda x: (c - x) @ -normal  # noqa: E731 (below the plane along −normal)
        near, far = np.minimum(height(a), height(b)), height(box).max()
    else:
        ab = b - a
        t = np.clip(np.einsum("ei,ei->e", c - a, ab) / np.maximum(np.einsum("ei,ei->e", ab, ab), 1e-300), 0.0, 1.0)
        near = np.linalg.norm(a + t[:, None] * ab - c, axis=1) - r
        far = np.linalg.norm(box - c, axis=1).max() + r
    bounded = near > 0.0
    scale = np.maximum(1.0, far / np.where(bounded, near, 1.0))[:, None, None]
    ends = np.stack([a, b], axis=1)  # (E, 2, 3)
    reach = corners[None, None] + scale[..., None] * (ends[:, :, None] - corners[None, None])  # (E, 2, n, 3)
    pts = np.concatenate([ends, reach.reshape(len(a), -1, 3)], axis=1)
    pad = 1e-9 * (1.0 + np.abs(pts).max(axis=1))
    out = np.concatenate([pts.min(axis=1) - pad, pts.max(axis=1) + pad], axis=1)
    out[~bounded] = (-np.inf,) * 3 + (np.inf,) * 3
    return out


TILE = 16  # pixels per side of a binning tile


def bin_edges(position: np.ndarray, pixels: np.ndarray, width: int, height: int, edges, shape: tuple):
    """Each fragment's tile (K,) int32 (TILE² pixels) and the tiles' edge lists (start,
    ids; _bin) for fragments at world points position (K, 3) float64 in pixels (K,) of a
    width × height image, the light's `shape` (light_shape's tuple)."""
    n_tx = -(-width // TILE)
    tile = ((pixels // width) // TILE * n_tx + (pixels % width) // TILE).astype(np.int32)
    n_tiles = n_tx * -(-height // TILE)
    boxes = _tile_boxes(position, tile, n_tiles)
    if len(position) == 0 or len(edges[0]) == 0:
        return tile, np.zeros(n_tiles + 1, np.int64), np.zeros(0, np.int32)
    wedges = wedge_boxes(edges[0], edges[1], shape, position.min(axis=0), position.max(axis=0))
    start, ids = _bin(boxes, wedges)
    return tile, start, ids


# ----------------------------------------------------------------------------- the light


def light_shape(light) -> tuple:
    """An area light as the wedges see it: (kind RECT or DISC, centre (3,), emitting unit
    normal (3,) and in-plane unit axes e1, e2 (3,) (rect; zeros for a disc), the rect's
    corners (4, 2) in (e1, e2) about the centre, counter-clockwise, the disc's radius, the
    light's area |L|, and corners (n, 3) of a convex solid holding every light point: the
    rect's four, or the cube around the sphere). float64 throughout."""
    c = np.asarray(light.position, np.float64)
    if area_kind(light) == "sphere":
        r = float(light.radius)
        zero = np.zeros(3)
        cube = c + r * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
        return DISC, c, zero, zero, zero, np.zeros((4, 2)), r, math.pi * r * r, cube
    u, v = np.asarray(light.u, np.float64), np.asarray(light.v, np.float64)
    normal = np.cross(u, v)
    area = float(np.linalg.norm(normal))
    normal /= area
    e1 = u / np.linalg.norm(u)
    e2 = np.cross(normal, e1)  # v · e2 > 0: the corners below run counter-clockwise
    corners = np.array([-u - v, u - v, u + v, v - u]) / 2.0
    poly = np.stack([corners @ e1, corners @ e2], axis=1)
    return RECT, c, normal, e1, e2, poly, 0.0, area, c + corners


def wedge_edges(cs: list, positions: np.ndarray, light, index: int, n_objects: int):
    """(a, b, o) (E, 3) float64 world: the silhouette edges (a → b, the light-facing
    triangle's third corner o) from the light's centre of every caster but the light's own
    emitter, and per caster the kind of edges used."""
    lp = light_point(light)
    parts, kinds = [], []
    for c in cs:
        if c.obj == n_objects + index:
            continue
        u, w, o, kind = sv.light_edges(c, lp)
        parts.append(np.stack([u, w, o], axis=1))
        kinds.append(f"{c.name}: {len(u)} {kind} edges")
    ids = np.concatenate(parts) if parts else np.zeros((0, 3), np.int32)
    return (np.ascontiguousarray(positions[ids[:, 0]]), np.ascontiguousarray(positions[ids[:, 1]]),
            np.ascontiguousarray(positions[ids[:, 2]]), kinds)


def soft_visibility(position: np.ndarray, pixels: np.ndarray, size: tuple[int, int], winding: np.ndarray, edges,
                    light) -> tuple[np.ndarray, int, int]:
    """(K,) float32 visible share of area light `light` at world points position (K, 3)
    float64 seen in pixels (K,) of an image of size (width, height), from the hard
    volume's winding (K,) int32 at its centre and the edges (wedge_edges' a, b, o); the
    wedge fragments (edge evaluations that met the light) and the (fragment, edge) pairs
    the tiles' lists made it try."""
    position = np.ascontiguousarray(position, np.float64)
    shape = light_shape(light)
    kind, c, normal, e1, e2, poly, radius, area, _ = shape
    tile, start, ids = bin_edges(position, pixels, size[0], size[1], edges, shape)
    out = np.empty(len(position), np.float32)
    taps = np.zeros(len(position), np.int64)
    a, b, o = edges[:3]
    _visibility(position, tile, start, ids, np.ascontiguousarray(winding, np.int32), a, b, o, kind, tuple(c),
                tuple(normal), tuple(e1), tuple(e2), poly, radius, area, out, taps)
    tried = int(np.diff(start)[tile].sum()) if len(position) else 0
    return out, int(taps.sum()), tried


# ----------------------------------------------------------------------------- the technique


def shadow_factors(c: CameraPass, params: dict) -> np.ndarray:
    """The shadow provider: (K, L) float32 factors — per light the hard volume's 0/1,
    and for an area light the wedges' soft share on top (c drawn with view_for(·, 0))."""
    cs = sv.caster_pass(c, params["casters"])
    pixels = c.surface.frags.pixels
    shadow = c.unshadowed()
    g, log = c.view.geo, c.log
    for index, light in enumerate(c.view.scene.lights):
        with log.run(f"stencil:{label(light, index)}"):
            reason = sv.stencil_pass(c.view, c.fb, cs, index, params["mode"], "silhouette", 0.0, work=log.work)
            # uint8 counts modulo 256, read as the signed winding number (z-pass and z-fail
            # both count each closed volume around a point once).
            winding = c.fb.stencil.reshape(-1)[pixels].view(np.int8).astype(np.int32)
        log.note(reason)
        if not is_area(light):
            shadow[:, index] = winding == 0
            continue
        with log.run(f"wedges:{label(light, index)}"):
            edges = wedge_edges(cs, g.positions, light, index, g.n_objects)
            shadow[:, index], taps, tried = soft_visibility(c.surface.position, pixels, (c.fb.width, c.fb.height),
                                                            winding, edges, light)
            log.work.add(texture_taps=taps)
        log.note(f"{len(edges[0])} wedges ({'; '.join(edges[3]) or 'no casters'}); {taps} wedge fragments of "
                 f"{tried} (fragment, edge) pairs in the wedges' {TILE}² tiles")
    return shadow


def render(scene, params: dict, shading: str, memo=None):
    c = open_frame(scene, shading, params["area_samples"], memo, adapt=lambda v: sv.view_for(v, 0.0))
    c.log.note("camera depth with the far plane at infinity", name="raster")
    shadow = shadow_factors(c, params)
    return close_frame(c, TECHNIQUE.name, params, shading, shadow, depth=sv.frame_depth(c, 0.0),
                       lighting="ambient + emission, plus each light's diffuse + specular times its visible share "
                                "(hard volume from the centre, corrected by the penumbra wedges)")


TECHNIQUE = Technique("soft_shadow_volume", "Soft shadow volumes: the hard volume from an area light's centre plus "
                      "one penumbra wedge per silhouette edge, the light's covered area computed exactly per pixel",
                      render, {
    "mode": Param("auto", "stencil counting of the hard volume: zpass, zfail, or auto (as shadow_volume's)",
                  choices=("auto", "zpass", "zfail")),
    "casters": Param("all", "which objects cast: all, or roles (every object whose role is not \"receiver\")",
                     choices=("all", "roles")),
    "area_samples": area_samples("point samples per rect area light for the unshadowed direct light (rounded "
                                 "to a square)"),
}, shadow=ShadowSpec(
    shadow_factors, adapt=lambda v, p: sv.view_for(v, 0.0), depth=lambda c, p: sv.frame_depth(c, 0.0),
    reflected_params=lambda p: {**p, "mode": "zfail"}))
