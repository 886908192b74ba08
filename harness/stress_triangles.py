"""The degenerate-triangle stress cases (`penumbra stress`, issue 8; harness/stress_geometry.py
runs them with the others), group "degenerate triangles":

- "degenerate triangles": rasterizer.pipeline.draw with zero-area, 1e-7-wide, duplicate
  vertex, behind-the-eye, near-crossing and 1e6-unit triangles: no NaN, and tiled
  meshes still cover each pixel exactly once.

The case function takes the draw it stresses as an argument, so tests can feed a
deliberately broken one and see the bound break.
"""
from __future__ import annotations

import math

import numpy as np

from rasterizer.framebuffer import Framebuffer
from rasterizer.pipeline import draw
from rasterizer.state import Cull, DepthState, Func, PipelineState, StencilFace, StencilOp, StencilState

from .stress import StressContext, StressResult
from .stress_geometry_common import EPS32, at_most, non_finite, result

COUNT = StencilState.both(StencilFace(Func.ALWAYS, 0, dppass=StencilOp.INCR))
NO_DEPTH = DepthState(test=False, write=False)
DEG_SIZE = 96
DEG_FOV = 50.0
DEG_NEAR, DEG_FAR = 0.5, 100.0


def _deg_camera():
    """view_proj (4, 4) of an eye at the origin looking down −z, and its tan(fov/2)."""
    from rasterizer import transforms

    return transforms.perspective(DEG_FOV, 1.0, DEG_NEAR, DEG_FAR), math.tan(math.radians(DEG_FOV) / 2)


def _pixel_rays(tan_half: float, n: int = DEG_SIZE) -> np.ndarray:
    """(n, n, 3) eye-space ray directions (z = −1) through the pixel centres."""
    c = ((np.arange(n) + 0.5) / n * 2 - 1) * tan_half
    x, y = np.meshgrid(c, -c)
    return np.stack([x, y, -np.ones_like(x)], axis=-1)


def tiled_wall(z: float, inner: float, outer: float = 1e6) -> tuple[np.ndarray, np.ndarray]:
    """A wall at eye z, tiled by a 5×5 vertex grid whose inner 3×3 vertices lie within
    ±inner and whose border vertices are ±outer away (the ring of 1e6-unit triangles),
    with the inner quads cut into slivers: each inner quad ABCD is fanned around a point
    E 1e-7 inside its edge AB (triangle ABE is 1e-7 wide), plus zero-area (A, B, mid AB)
    and duplicate-vertex (A, A, C) triangles. Returns positions (N, 3), triangles (M, 3)
    int32, all counter-clockwise seen from the eye."""
    ticks = np.array([-outer, -inner, 0.0, inner, outer])
    gx, gy = np.meshgrid(ticks, ticks)
    pos = [np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1)]
    nv = gx.size
    tris = []
    for i in range(4):
        for j in range(4):
            a, b, c, d = i * 5 + j, i * 5 + j + 1, (i + 1) * 5 + j + 1, (i + 1) * 5 + j  # CCW (x right, y up)
            if 1 <= i <= 2 and 1 <= j <= 2:
                pa, pb = pos[0][a], pos[0][b]
                e = (pa + pb) / 2 + np.array([0.0, 1e-7, 0.0])  # AB runs along +x: E is 1e-7 above it
                mid = (pa + pb) / 2
                pos.append(np.array([e, mid]))
                ei, mi_ = nv, nv + 1
                nv += 2
                tris += [(a, b, ei), (b, c, ei), (c, d, ei), (d, a, ei), (a, mi_, b), (a, a, c)]
            else:
                tris += [(a, b, c), (a, c, d)]
    return np.concatenate(pos), np.array(tris, np.int32)


def behind_eye(z: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Triangles wholly behind the eye (eye z > 0), facing it and not."""
    pos = np.array([[-5.0, -5, z], [5, -5, z], [0, 5, z], [-1e6, -1e6, z * 10], [1e6, -1e6, z * 10], [0, 1e6, z * 10]])
    return pos, np.array([[0, 1, 2], [0, 2, 1], [3, 4, 5]], np.int32)


def near_crossing_plane(n_tiles: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """A tilted plane through the near plane and behind the eye, tiled into n² quads
    (shared edges cut by the near plane). Returns positions, triangles, its unit normal
    (3,) and offset d (n·p = d)."""
    normal = np.array([0.0, 0.8, 0.6])
    p0 = np.array([0.03, 0.0, -0.5])  # n·p0 = −0.3: the near plane (z = −0.5) cuts it at y = 0
    u = np.cross(normal, [1.0, 0.0, 0.0])
    v = np.cross(normal, u)
    ticks = np.linspace(-4.0, 4.0, n_tiles + 1)  # 1-unit tiles; the view sees hits up to ~1.4 away
    su, sv = np.meshgrid(ticks, ticks)
    pos = p0 + su.reshape(-1, 1) * u + sv.reshape(-1, 1) * v
    k = n_tiles + 1
    tris = []
    for i in range(n_tiles):
        for j in range(n_tiles):
            a, b, c, d = i * k + j, i * k + j + 1, (i + 1) * k + j + 1, (i + 1) * k + j
            tris += [(a, b, c), (a, c, d)]
    return pos, np.array(tris, np.int32), normal, float(normal @ p0)


def count_coverage(positions, triangles, view_proj, drawer=draw):
    """Draw with stencil INCR and no depth test: (stencil (H, W) coverage count, VisBuffer)."""
    fb = Framebuffer.create(DEG_SIZE, DEG_SIZE)
    vis = drawer(fb, positions, triangles, view_proj, PipelineState(depth=NO_DEPTH, cull=Cull.NONE, stencil=COUNT))
    return fb.stencil.astype(np.int64), vis


def _vis_non_finite(vis) -> int:
    covered = vis.tri >= 0
    return non_finite(vis.bary[covered], vis.depth[covered])


def degenerate_cases(ctx: StressContext, drawer=draw) -> list[StressResult]:
    g = "degenerate triangles"
    proj, tan_half = _deg_camera()
    rays = _pixel_rays(tan_half)
    out = []
    # 1. The wall: every pixel exactly once; slivers/zero-area/duplicates add nothing.
    z = -5.0
    wall_p, wall_t = tiled_wall(z, inner=1.5)
    bp, bt = behind_eye()
    pos = np.concatenate([wall_p, bp])
    tris = np.concatenate([wall_t, bt + len(wall_p)])
    try:
        count, vis = count_coverage(pos, tris, proj, drawer)
        err = ""
    except Exception as exc:  # a crash is a broken bound, reported
        count, vis, err = None, None, f"{type(exc).__name__}: {exc}"
    if count is None:
        out.append(result(g, "tiled wall with slivers, zero-area, duplicates, 1e6-unit and behind-eye triangles",
                          "pixels not covered exactly once = 0 (no crash)", math.nan, 0, False, error=err))
    else:
        wrong = int(np.count_nonzero(count != 1))
        nan = _vis_non_finite(vis)
        hit = rays * (z / -1.0)  # eye-space hit points of the wall (z = −5)
        interp = _interpolate(pos, tris, vis)
        diff = np.abs(interp - hit)
        pos_err = float(np.nanmax(diff)) if np.isfinite(diff).any() else math.nan  # over drawn pixels
        # VisBuffer barycentrics are float32: Σ bᵢ·Pᵢ with |Pᵢ| ≤ 1e6 errs by ≤ 3·1e6·ulp32(1).
        pos_tol = 3 * 1e6 * EPS32
        sliver_drawn = int(np.isin(vis.tri, np.flatnonzero(_areas(pos, tris) < 1e-6)).sum())
        out.append(result(g, "tiled wall with slivers, zero-area, duplicates, 1e6-unit and behind-eye triangles",
                          "pixels not covered exactly once = 0, non-finite bary/depth = 0", wrong + nan, 0,
                          wrong == 0 and nan == 0, twice_or_more=int(np.count_nonzero(count > 1)),
                          holes=int(np.count_nonzero(count == 0)), non_finite=nan, triangles=len(tris),
                          sliver_or_degenerate_pixels=sliver_drawn, fragments=vis.fragments))
        out.append(at_most(g, "1e6-unit triangles: interpolated position error (float32 barycentrics)",
                           "max |Σ bᵢPᵢ − ray hit|", pos_err, pos_tol,
                           pixel_footprint=float(2 * tan_half * 5.0 / DEG_SIZE)))
    # 2. The near-crossing plane: covered exactly where the ray hits it in [near, far].
    np_pos, np_tris, normal, d = near_crossing_plane()
    count, vis = count_coverage(np_pos, np_tris, proj, drawer)
    t = d / (rays @ normal)  # ray parameter; eye z of the hit = −t
    inside = (t > 0) & (t >= DEG_NEAR) & (t <= DEG_FAR)
    ambiguous = np.abs(t - DEG_NEAR) < 1e-9 * DEG_NEAR
    wrong = int(np.count_nonzero((count != inside.astype(np.int64)) & ~ambiguous))
    nan = _vis_non_finite(vis)
    out.append(result(g, "tiled plane crossing the near plane and passing behind the eye",
                      "pixels whose count ≠ [ray hit in near..far] = 0, non-finite = 0", wrong + nan, 0,
                      wrong == 0 and nan == 0, covered=int(inside.sum()), ambiguous=int(ambiguous.sum()),
                      twice_or_more=int(np.count_nonzero(count > 1)), non_finite=nan))
    # 3. Behind the eye alone: nothing drawn.
    count, vis = count_coverage(bp, bt, proj, drawer)
    out.append(result(g, "triangles wholly behind the eye (incl. 1e6-unit)", "fragments = 0", vis.fragments, 0,
                      vis.fragments == 0 and not count.any()))
    return out


def _areas(pos, tris) -> np.ndarray:
    p = pos[tris]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def _interpolate(pos, tris, vis) -> np.ndarray:
    """(H, W, 3) float64 Σ bᵢPᵢ of each pixel's triangle (NaN where nothing was drawn)."""
    b1, b2 = vis.bary[..., 0].astype(np.float64), vis.bary[..., 1].astype(np.float64)
    known = (vis.tri >= 0) & (vis.tri < len(tris))  # a broken draw may report any id
    tri = tris[np.where(known, vis.tri, 0)]
    p = ((1 - b1 - b2)[..., None] * pos[tri[..., 0]] + b1[..., None] * pos[tri[..., 1]]
         + b2[..., None] * pos[tri[..., 2]])
    p[~known] = np.nan
    return p
