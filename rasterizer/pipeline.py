"""The draw call: vertex transform → clipping → setup → binning → traversal.

`draw` rasterizes one batch of triangles under an explicit `PipelineState` into a
`Framebuffer` (depth, stencil) and returns a `VisBuffer`; colour is produced by separate
passes over the visibility buffer (`interpolate.py`, `shading.py`) and merged with
`blend`. Within one draw each pixel keeps the last fragment that passed its tests (in
submission order) — with a depth test that is the visible one, as in GL; blending then
applies once per pixel and draw.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from . import clip as _clip
from . import raster as _raster
from .framebuffer import Framebuffer
from .state import STENCIL_MAX, Blend, PipelineState, StencilFace


@dataclass(frozen=True, eq=False)
class VisBuffer:
    """What one draw wrote, per pixel.

    tri:   (H, W) int32 index of the drawn triangle, −1 where the draw wrote nothing.
    bary:  (H, W, 2) float32 perspective-correct barycentrics (b1, b2) of that triangle
           in its original (unclipped) vertices; b0 = 1 − b1 − b2.
    depth: (H, W) float32 window depth of the fragment.
    fragments: number of fragments that passed all tests (also with colour writes off).
    """

    tri: np.ndarray
    bary: np.ndarray
    depth: np.ndarray
    fragments: int

    @property
    def mask(self) -> np.ndarray:
        return self.tri >= 0

    @staticmethod
    def nothing(height: int, width: int) -> "VisBuffer":
        """Read-only, allocation-free buffers of a draw without colour writes."""
        return VisBuffer(
            np.broadcast_to(np.int32(-1), (height, width)),
            np.broadcast_to(np.float32(0), (height, width, 2)),
            np.broadcast_to(np.float32(1), (height, width)),
            0,
        )

    @staticmethod
    def empty(height: int, width: int) -> "VisBuffer":
        return VisBuffer(
            np.full((height, width), -1, np.int32),
            np.zeros((height, width, 2), np.float32),
            np.ones((height, width), np.float32),
            0,
        )


def _no_vis():
    """Tiny stand-ins for the visibility planes of a draw that writes no colour."""
    return np.zeros((1, 1), np.int32), np.zeros((1, 1, 2), np.float32), np.zeros((1, 1), np.float32)


def _face_array(face: StencilFace) -> np.ndarray:
    return np.array(
        [face.func, face.ref & STENCIL_MAX, face.read_mask & STENCIL_MAX,
         face.write_mask & STENCIL_MAX,
         face.sfail, face.dpfail, face.dppass],
        np.int64,
    )


@nb.njit(cache=True, parallel=True)
def _vertex_stage(positions, model, view_proj, planes):
    """World and clip positions and user clip distances of every vertex.

    positions (N, 3|4) float64 object space (w = 1 added to 3-vectors); model, view_proj
    (4, 4); planes (P, 4) world-space planes. Returns clip (N, 4) and dist (N, P).
    (A numba loop rather than numpy's matmul, whose BLAS threads would keep spinning
    and compete with the rasterizer's threads.)"""
    n = positions.shape[0]
    clip = np.empty((n, 4))
    dist = np.empty((n, planes.shape[0]))
    homogeneous = positions.shape[1] == 4
    for v in nb.prange(n):
        p0, p1, p2 = positions[v, 0], positions[v, 1], positions[v, 2]
        p3 = positions[v, 3] if homogeneous else 1.0
        w0 = model[0, 0] * p0 + model[0, 1] * p1 + model[0, 2] * p2 + model[0, 3] * p3
        w1 = model[1, 0] * p0 + model[1, 1] * p1 + model[1, 2] * p2 + model[1, 3] * p3
        w2 = model[2, 0] * p0 + model[2, 1] * p1 + model[2, 2] * p2 + model[2, 3] * p3
        w3 = model[3, 0] * p0 + model[3, 1] * p1 + model[3, 2] * p2 + model[3, 3] * p3
        for r in range(4):
            clip[v, r] = view_proj[r, 0] * w0 + view_proj[r, 1] * w1 + view_proj[r, 2] * w2 + view_proj[r, 3] * w3
        for k in range(planes.shape[0]):
            dist[v, k] = planes[k, 0] * w0 + planes[k, 1] * w1 + planes[k, 2] * w2 + planes[k, 3] * w3
    return clip, dist


def draw(
    fb: Framebuffer,
    positions: np.ndarray,
    triangles: np.ndarray,
    view_proj: np.ndarray,
    state: PipelineState,
    model: np.ndarray | None = None,
    reuse: VisBuffer | None = None,
    work=None,
) -> VisBuffer:
    """Rasterize triangles into fb's depth and stencil; return what was written.

    positions: (N, 3) or homogeneous (N, 4) float, object space (w = 0: points at
               infinity, as shadow volumes use).
    triangles: (M, 3) int vertex indices.
    view_proj: (4, 4) clip-from-world; model: (4, 4) world-from-object (identity if None).
    state:     the pipeline state; clip planes are in world space.
    reuse:     a VisBuffer of fb's size whose planes are cleared and written again
               instead of allocating new ones (a renderer that draws frame after frame).
    work:      a frame.Work the draw's counts are added to (docs/work.md), or None.
    """
    h, w = fb.height, fb.width
    vp = state.viewport
    vp_arr = np.array([0, 0, w, h] if vp is None else [vp.x, vp.y, vp.width, vp.height], np.int64)
    if vp_arr[2] <= 0 or vp_arr[3] <= 0:
        raise ValueError("viewport must have a positive size")

    # Vertex stage: object → world → clip; user clip distances in world space.
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (3, 4):
        raise ValueError(f"positions must be (N, 3) or (N, 4), got {pos.shape}")
    model = np.eye(4) if model is None else np.ascontiguousarray(model, np.float64)
    planes = np.asarray(state.clip_planes, np.float64).reshape(-1, 4)
    clip, dist = _vertex_stage(pos, model, np.ascontiguousarray(view_proj, np.float64), planes)
    tris = np.ascontiguousarray(triangles, dtype=np.int32).reshape(-1, 3)

    # Clipping (near, far, guard band, user planes).
    guard = (1.0 + 2.0 * _raster.GUARD_PIXELS / vp_arr[2], 1.0 + 2.0 * _raster.GUARD_PIXELS / vp_arr[3])
    rsrc, rcl, cpos, cbary = _clip.clip_triangles(clip, tris, dist, guard)

    # Setup for binning, binning, traversal (which sets each triangle up again per tile).
    cull, front_ccw = int(state.cull), bool(state.front_ccw)
    bbox = _raster.bounds(clip, tris, cpos, rsrc, rcl, vp_arr, cull, front_ccw)
    tiles_x = -(-w // _raster.TILE)
    tiles_y = -(-h // _raster.TILE)
    starts, items = _raster.bin_triangles(bbox, tiles_x, tiles_y)
    write_vis = state.writes_color
    if not write_vis:
        vis = VisBuffer.nothing(h, w)
    elif reuse is not None and reuse.tri.shape == (h, w) and reuse.tri.flags.writeable:
        vis = reuse
        vis.tri.fill(-1)
    else:
        vis = VisBuffer.empty(h, w)
    counts = _raster.traverse(
        clip, tris, cpos, rsrc, rcl, cbary, vp_arr, cull, front_ccw,
        float(state.offset.factor), float(state.offset.units),
        starts, items, _raster.tile_order(tiles_x * tiles_y), tiles_x,
        fb.depth, fb.stencil,
        *((vis.tri, vis.bary, vis.depth) if write_vis else _no_vis()),
        bool(state.depth.test), int(state.depth.func), bool(state.depth.write),
        bool(state.stencil.enabled), np.stack([_face_array(state.stencil.front), _face_array(state.stencil.back)]),
        write_vis,
    )
    passed, rasterized, depth_tests, stencil_tests = (int(n) for n in counts)
    if work is not None:
        work.add(triangles=len(tris), draws=1, fragments_rasterized=rasterized, depth_tests=depth_tests,
                 stencil_ops=stencil_tests, fragments_passed=passed)
    return VisBuffer(vis.tri, vis.bary, vis.depth, passed)


@nb.njit(cache=True, parallel=True)
def _blend(color, pixels, src, mode, mask):
    """color (H·W, 4) float32 ← blend(src (K, C≤4), color[pixels]) on the channels of
    mask, mode a Blend."""
    n_src = src.shape[1]
    for p in nb.prange(pixels.shape[0]):
        p = np.uint64(p)  # unsigned indices: no wraparound code
        q = np.uint64(pixels[p])
        a = np.float32(src[p, 3]) if n_src == 4 else np.float32(1.0)
        for c in range(4):
            if not mask[c]:
                continue
            s = np.float32(src[p, c]) if c < n_src else np.float32(1.0)
            d = color[q, c]
            if mode == Blend.OFF:
                color[q, c] = s
            elif mode == Blend.ADD:
                color[q, c] = d + s
            elif mode == Blend.ALPHA:
                color[q, c] = s * a + d * (np.float32(1.0) - a)
            else:  # Blend.MULTIPLY
                color[q, c] = d * s


def blend(fb: Framebuffer, vis: VisBuffer, src: np.ndarray, state: PipelineState, pixels: np.ndarray | None = None) -> None:
    """Merge a draw's shaded colour into fb.color where the draw wrote fragments.

    src: (K, 3|4) float colour of the K covered pixels in row-major order (alpha 1 if
    omitted), or a full (H, W, 3|4) image; pixels: (K,) flat indices of those pixels if
    the caller has them (else they are found from vis)."""
    if src.ndim == 3:
        src = src.reshape(-1, src.shape[-1])[vis.mask.reshape(-1)]
    if pixels is None:
        pixels = np.flatnonzero(vis.tri.reshape(-1) >= 0)
    _blend(fb.color.reshape(-1, 4), pixels, np.ascontiguousarray(src), int(state.blend),
           np.asarray(state.color_mask, np.bool_))
