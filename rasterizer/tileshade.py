"""The default shading path fused with traversal: one kernel per frame, tile by tile.

`draw_shaded` is `pipeline.draw` followed by the forward shading of passes.py
(interpolate → ambient + emission + Σ direct, shading.direct_point → blend OFF) — but
each 128² tile is shaded right after it is rasterized, while its visibility-buffer rows
are still in cache, instead of in separate passes over the whole buffer (compaction,
interpolation, shading, blending: ~60–100 bytes of memory traffic per pixel). The
visibility buffer is still written (it stays the interface to the techniques); the
colour equals, value for value, what the separate passes compute: the same float64
interpolation of float32 barycentrics and the same float32 sums in light order.

Tiles own disjoint pixels and each pixel is shaded once, after every triangle of its
tile, so the image is bit-identical for any number of threads.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from . import raster as _raster
from .framebuffer import Framebuffer
from .pipeline import VisBuffer, count, fragment_state, setup, target
from .shading import Emitters, direct_point
from .state import Blend, PipelineState


@dataclass(frozen=True, eq=False)
class Shader:
    """The forward illumination of a draw's triangles (world space, model = identity).

    triangles (M, 3) int32; positions, normals (N, 3) float64 per vertex (unit normals);
    face_normals (M, 3) float64; tri_object (M,) int32 material row per triangle;
    albedo, specular, emission (O, 3) and exponent (O,) float64 material tables;
    ambient (3,) scene ambient radiance; eye (3,) camera origin; emitters: the lights."""

    triangles: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    face_normals: np.ndarray
    tri_object: np.ndarray
    albedo: np.ndarray
    specular: np.ndarray
    exponent: np.ndarray
    emission: np.ndarray
    ambient: np.ndarray
    eye: np.ndarray
    emitters: Emitters

    @staticmethod
    def create(triangles, positions, normals, face_normals, tri_object, albedo, specular, exponent, emission,
               ambient, eye, emitters: Emitters) -> "Shader":
        f64 = lambda a, *shape: np.ascontiguousarray(a, np.float64).reshape(*shape)  # noqa: E731
        return Shader(np.ascontiguousarray(triangles, np.int32), f64(positions, -1, 3), f64(normals, -1, 3),
                      f64(face_normals, -1, 3), np.ascontiguousarray(tri_object, np.int32), f64(albedo, -1, 3),
                      f64(specular, -1, 3), f64(exponent, -1), f64(emission, -1, 3), f64(ambient, 3), f64(eye, 3),
                      emitters)


@nb.njit(cache=True)
def _shade_tile(tile, tiles_x, vis_tri, vis_bary, triangles, positions, normals, face_normals, tri_object,
                albedo, spec, expo, emission, ambient, eye, e_light, e_kind, e_pos, e_power, e_axis, e_cone,
                n_lights, color):
    """Shade the covered pixels of `tile` into color (H, W, 4) float32 (alpha 1);
    returns how many it shaded."""
    h, w = vis_tri.shape
    y0, x0 = (tile // tiles_x) * _raster.TILE, (tile % tiles_x) * _raster.TILE
    direct = np.zeros((1, n_lights, 3), np.float32)
    shaded = 0
    for i in range(y0, min(y0 + _raster.TILE, h)):
        iu = np.uint64(i)
        for j in range(x0, min(x0 + _raster.TILE, w)):
            ju = np.uint64(j)
            t = vis_tri[iu, ju]
            if t < 0:
                continue
            tu = np.uint64(t)
            # Interpolation (as interpolate._attributes): b0 = 1 − b1 − b2 in float64.
            b1 = np.float64(vis_bary[iu, ju, 0])
            b2 = np.float64(vis_bary[iu, ju, 1])
            b0 = 1.0 - b1 - b2
            i0, i1, i2 = np.uint64(triangles[tu, 0]), np.uint64(triangles[tu, 1]), np.uint64(triangles[tu, 2])
            px = b0 * positions[i0, 0] + b1 * positions[i1, 0] + b2 * positions[i2, 0]
            py = b0 * positions[i0, 1] + b1 * positions[i1, 1] + b2 * positions[i2, 1]
            pz = b0 * positions[i0, 2] + b1 * positions[i1, 2] + b2 * positions[i2, 2]
            nx = b0 * normals[i0, 0] + b1 * normals[i1, 0] + b2 * normals[i2, 0]
            ny = b0 * normals[i0, 1] + b1 * normals[i1, 1] + b2 * normals[i2, 1]
            nz = b0 * normals[i0, 2] + b1 * normals[i1, 2] + b2 * normals[i2, 2]
            norm2 = nx * nx + ny * ny + nz * nz
            if norm2 > 0.0:
                inv = 1.0 / np.sqrt(norm2)
                nx, ny, nz = nx * inv, ny * inv, nz * inv
            m = np.uint64(tri_object[tu])
            # Unshadowed terms (as shading._terms) and their float32 sum (shading._combine).
            facing = (face_normals[tu, 0] * (eye[0] - px) + face_normals[tu, 1] * (eye[1] - py)
                      + face_normals[tu, 2] * (eye[2] - pz)) > 0.0
            for li in range(n_lights):
                for c in range(3):
                    direct[0, li, c] = 0.0
            direct_point(px, py, pz, nx, ny, nz, eye, m, albedo, spec, expo, e_light, e_kind, e_pos, e_power,
                         e_axis, e_cone, direct, 0)
            for c in range(3):
                acc = np.float32(0.0)
                for li in range(n_lights):
                    acc += direct[0, li, c]
                amb = np.float32(ambient[c] * albedo[m, c])
                emi = np.float32(emission[m, c]) if facing else np.float32(0.0)
                color[iu, ju, c] = (amb + emi) + acc
            color[iu, ju, 3] = np.float32(1.0)
            shaded += 1
    return shaded


@nb.njit(cache=True, parallel=True)
def _traverse_shade(clip, tris, cpos, rsrc, rcl, cbary, vp, cull, front_ccw, offset_factor, offset_units,
                    starts, items, order, tiles_x, depth, stencil, vis_tri, vis_bary, vis_depth,
                    depth_test, depth_func, depth_write, stencil_on, st_faces,
                    triangles, positions, normals, face_normals, tri_object, albedo, spec, expo, emission, ambient,
                    eye, e_light, e_kind, e_pos, e_power, e_axis, e_cone, n_lights, color):
    """raster.traverse (with the visibility buffer written) and `_shade_tile` per tile;
    returns (5,) int64: traverse's four counts and the fragments shaded."""
    n_tiles = order.shape[0]
    counts = np.zeros((n_tiles, 5), np.int64)
    for k in nb.prange(n_tiles):
        tile = order[k]
        _raster.raster_tile(tile, clip, tris, cpos, rsrc, rcl, cbary, vp, cull, front_ccw, offset_factor,
                            offset_units, starts, items, tiles_x, depth, stencil, vis_tri, vis_bary, vis_depth,
                            depth_test, depth_func, depth_write, stencil_on, st_faces, True, False, counts, k)
        counts[k, 4] = _shade_tile(tile, tiles_x, vis_tri, vis_bary, triangles, positions, normals, face_normals,
                                   tri_object, albedo, spec, expo, emission, ambient, eye, e_light, e_kind, e_pos,
                                   e_power, e_axis, e_cone, n_lights, color)
    return counts.sum(axis=0)


def draw_shaded(fb: Framebuffer, shader: Shader, view_proj: np.ndarray, state: PipelineState,
                reuse: VisBuffer | None = None, work=None) -> VisBuffer:
    """Draw shader.triangles (its positions) like pipeline.draw, and write their forward
    radiance (alpha 1) into fb.color where they are visible, in one fused kernel.

    state must write colour with blending off over the whole framebuffer (no viewport,
    all channels); reuse and work as pipeline.draw (work also counts the fragments shaded)."""
    if state.blend != Blend.OFF or not all(state.color_mask) or state.viewport is not None:
        raise ValueError("draw_shaded: needs colour writes on every channel, blending off and no viewport")
    s = setup(fb, shader.positions, shader.triangles, view_proj, state)
    vis = target(fb, state, reuse)
    e = shader.emitters
    counts = _traverse_shade(
        *s.raster, fb.depth, fb.stencil, vis.tri, vis.bary, vis.depth, *fragment_state(state),
        shader.triangles, shader.positions, shader.normals, shader.face_normals, shader.tri_object,
        shader.albedo, shader.specular, shader.exponent, shader.emission, shader.ambient, shader.eye,
        e.light, e.kind, e.pos, e.power, e.axis, e.cone, int(e.n_lights), fb.color,
    )
    passed = count(work, s, counts[:4])
    if work is not None:
        work.add(fragments_shaded=int(counts[4]))
    return VisBuffer(vis.tri, vis.bary, vis.depth, passed)
