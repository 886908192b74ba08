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

import numpy as np

from . import clip as _clip
from . import raster as _raster
from .framebuffer import Framebuffer
from .state import Blend, PipelineState, StencilFace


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
    def empty(height: int, width: int) -> "VisBuffer":
        return VisBuffer(
            np.full((height, width), -1, np.int32),
            np.zeros((height, width, 2), np.float32),
            np.ones((height, width), np.float32),
            0,
        )


def _face_array(face: StencilFace) -> np.ndarray:
    return np.array(
        [face.func, face.ref & 0xFF, face.read_mask & 0xFF, face.write_mask & 0xFF,
         face.sfail, face.dpfail, face.dppass],
        np.int64,
    )


def _homogeneous(positions: np.ndarray) -> np.ndarray:
    """(N, 3) or (N, 4) → (N, 4) float64 (w = 1 added to 3-vectors)."""
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (3, 4):
        raise ValueError(f"positions must be (N, 3) or (N, 4), got {p.shape}")
    if p.shape[1] == 3:
        p = np.concatenate([p, np.ones((p.shape[0], 1))], axis=1)
    return p


def draw(
    fb: Framebuffer,
    positions: np.ndarray,
    triangles: np.ndarray,
    view_proj: np.ndarray,
    state: PipelineState,
    model: np.ndarray | None = None,
) -> VisBuffer:
    """Rasterize triangles into fb's depth and stencil; return what was written.

    positions: (N, 3) or homogeneous (N, 4) float, object space (w = 0: points at
               infinity, as shadow volumes use).
    triangles: (M, 3) int vertex indices.
    view_proj: (4, 4) clip-from-world; model: (4, 4) world-from-object (identity if None).
    state:     the pipeline state; clip planes are in world space.
    """
    h, w = fb.height, fb.width
    vp = state.viewport
    vp_arr = np.array([0, 0, w, h] if vp is None else [vp.x, vp.y, vp.width, vp.height], np.int64)
    if vp_arr[2] <= 0 or vp_arr[3] <= 0:
        raise ValueError("viewport must have a positive size")

    # Vertex stage: object → world → clip; user clip distances in world space.
    world = _homogeneous(positions)
    if model is not None:
        world = world @ np.asarray(model, np.float64).T
    clip = np.ascontiguousarray(world @ np.asarray(view_proj, np.float64).T)
    planes = np.asarray(state.clip_planes, np.float64).reshape(-1, 4)
    dist = np.ascontiguousarray(world @ planes.T)
    tris = np.ascontiguousarray(triangles, dtype=np.int32).reshape(-1, 3)

    # Clipping (near, far, guard band, user planes).
    guard = (1.0 + 2.0 * _raster.GUARD_PIXELS / vp_arr[2], 1.0 + 2.0 * _raster.GUARD_PIXELS / vp_arr[3])
    rpos, rsrc, rcl, cbary = _clip.clip_triangles(clip, tris, dist, guard)

    # Setup for binning, binning, traversal (which sets each triangle up again per tile).
    cull, front_ccw = int(state.cull), bool(state.front_ccw)
    bbox = _raster.bounds(rpos, vp_arr, cull, front_ccw)
    tiles_x = -(-w // _raster.TILE)
    tiles_y = -(-h // _raster.TILE)
    starts, items = _raster.bin_triangles(bbox, tiles_x, tiles_y)
    write_vis = state.writes_color
    vis = VisBuffer.empty(h, w) if write_vis else VisBuffer.empty(1, 1)
    fragments = _raster.traverse(
        rpos, vp_arr, cull, front_ccw, float(state.offset.factor), float(state.offset.units),
        rsrc, rcl, cbary, starts, items, _raster.tile_order(tiles_x * tiles_y), tiles_x,
        fb.depth, fb.stencil, vis.tri, vis.bary, vis.depth,
        bool(state.depth.test), int(state.depth.func), bool(state.depth.write),
        bool(state.stencil.enabled), _face_array(state.stencil.front), _face_array(state.stencil.back),
        write_vis,
    )
    return VisBuffer(vis.tri, vis.bary, vis.depth, int(fragments))


def blend(fb: Framebuffer, vis: VisBuffer, src: np.ndarray, state: PipelineState) -> None:
    """Merge a draw's shaded colour into fb.color where the draw wrote fragments.

    src: (K, 4) or (K, 3) float colour for the K pixels of `vis.mask` in row-major order
    (alpha 1 if omitted), or a full (H, W, 3|4) image."""
    mask = vis.mask
    if src.ndim == 3:
        src = src[mask]
    if src.shape[-1] == 3:
        src = np.concatenate([src, np.ones((src.shape[0], 1), src.dtype)], axis=1)
    src = src.astype(np.float32, copy=False)
    dst = fb.color[mask]
    if state.blend == Blend.OFF:
        out = src
    elif state.blend == Blend.ADD:
        out = dst + src
    elif state.blend == Blend.ALPHA:
        a = src[:, 3:4]
        out = src * a + dst * (1.0 - a)
    else:
        out = dst * src
    cm = np.asarray(state.color_mask, bool)
    fb.color[mask] = np.where(cm[None, :], out, dst)
