"""Attribute interpolation: a vectorized pass over the visibility buffer.

The visibility buffer's barycentrics are already perspective-correct, so any vertex
attribute is interpolated as Σ b_i·a_i over the pixel's triangle.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .pipeline import VisBuffer


@nb.njit(cache=True, inline="always")
def _corners(tri, bary, triangles, p):
    """Fragment p's triangle t, barycentrics b0, b1, b2 (b0 = 1 − b1 − b2 in float64) and
    corner vertices i0, i1, i2 (unsigned indices: numba then emits no wraparound code)."""
    t = np.uint64(tri[p])
    b1 = np.float64(bary[p, 0])
    b2 = np.float64(bary[p, 1])
    b0 = 1.0 - b1 - b2
    return t, b0, b1, b2, np.uint64(triangles[t, 0]), np.uint64(triangles[t, 1]), np.uint64(triangles[t, 2])


@nb.njit(cache=True, inline="always")
def _lerp3(attr, i0, i1, i2, b0, b1, b2):
    """Σ b_i·attr[v_i] of a 3-vector attribute, into locals."""
    return (b0 * attr[i0, 0] + b1 * attr[i1, 0] + b2 * attr[i2, 0],
            b0 * attr[i0, 1] + b1 * attr[i1, 1] + b2 * attr[i2, 1],
            b0 * attr[i0, 2] + b1 * attr[i1, 2] + b2 * attr[i2, 2])


@nb.njit(cache=True, parallel=True)
def _interpolate(tri, bary, triangles, attr, unit, out):
    """out[p] = Σ b_i·attr[v_i] over fragment p's triangle; renormalised when `unit`."""
    k = tri.shape[0]
    c = attr.shape[1]
    if c == 3:
        _interpolate3(tri, bary, triangles, attr, unit, out)
        return
    for p in nb.prange(k):
        p = np.uint64(p)  # unsigned indices: numba then emits no wraparound code
        _, b0, b1, b2, i0, i1, i2 = _corners(tri, bary, triangles, p)
        norm2 = 0.0
        for ch in range(c):
            v = b0 * attr[i0, ch] + b1 * attr[i1, ch] + b2 * attr[i2, ch]
            out[p, ch] = v
            norm2 += v * v
        if unit and norm2 > 0.0:
            inv = 1.0 / np.sqrt(norm2)
            for ch in range(c):
                out[p, ch] *= inv


@nb.njit(cache=True, parallel=True)
def _interpolate3(tri, bary, triangles, attr, unit, out):
    """`_interpolate` of 3-vectors (normals, positions, colours), the same arithmetic
    with every value in locals before the stores: the interpolated value is rounded to
    out's dtype, as the general loop stores it, before it is scaled by 1/|v| (|v| of the
    unrounded value)."""
    for p in nb.prange(tri.shape[0]):
        p = np.uint64(p)
        _, b0, b1, b2, i0, i1, i2 = _corners(tri, bary, triangles, p)
        v0, v1, v2 = _lerp3(attr, i0, i1, i2, b0, b1, b2)
        norm2 = v0 * v0 + v1 * v1 + v2 * v2
        out[p, 0], out[p, 1], out[p, 2] = v0, v1, v2
        if unit and norm2 > 0.0:
            inv = 1.0 / np.sqrt(norm2)
            r0, r1, r2 = out[p, 0], out[p, 1], out[p, 2]  # the stored (rounded) values
            out[p, 0], out[p, 1], out[p, 2] = r0 * inv, r1 * inv, r2 * inv


@nb.njit(cache=True, parallel=True)
def _compact(tri_img, bary_img):
    """Covered pixels of a visibility buffer in row-major order: two parallel passes over
    the rows (count, then fill at the prefix-summed offsets).

    tri_img (H, W) int32, bary_img (H, W, 2) float32 → pixels (K,) int64 flat indices,
    tri (K,) int32, bary (K, 2) float32, offsets (H + 1,) int64: row i's fragments are
    offsets[i]:offsets[i + 1]."""
    h, w = tri_img.shape
    counts = np.zeros(h + 1, np.int64)
    for i in nb.prange(h):
        n = 0
        for j in range(w):
            n += tri_img[np.uint64(i), np.uint64(j)] >= 0
        counts[i + 1] = n
    offsets = np.cumsum(counts)
    k = offsets[h]
    pixels = np.empty(k, np.int64)
    tri = np.empty(k, np.int32)
    bary = np.empty((k, 2), np.float32)
    for i in nb.prange(h):
        o = np.uint64(offsets[i])
        iu = np.uint64(i)
        for j in range(w):
            ju = np.uint64(j)
            t = tri_img[iu, ju]
            if t >= 0:
                pixels[o] = i * w + j
                tri[o] = t
                bary[o, 0] = bary_img[iu, ju, 0]
                bary[o, 1] = bary_img[iu, ju, 1]
                o += np.uint64(1)
    return pixels, tri, bary, offsets


@nb.njit(cache=True, parallel=True)
def _attributes(tri, bary, triangles, positions, normals, face_normals, tri_object, flat, pos, nrm, obj):
    """The G-buffer of K fragments in one pass: pos (K, 3) float64 world position,
    nrm (K, 3) float64 unit shading normal (the face's when `flat`, else the
    renormalised interpolated vertex normal), obj (K,) int32 material row. Same
    arithmetic as `_interpolate` (b0 = 1 − b1 − b2 in float64). Every value is computed
    into locals before the stores, so the compiler need not reload the inputs after
    each store (it cannot prove the arrays distinct)."""
    for p in nb.prange(tri.shape[0]):
        p = np.uint64(p)
        t, b0, b1, b2, i0, i1, i2 = _corners(tri, bary, triangles, p)
        x, y, z = _lerp3(positions, i0, i1, i2, b0, b1, b2)
        if flat:
            nx, ny, nz = face_normals[t, 0], face_normals[t, 1], face_normals[t, 2]
        else:
            nx, ny, nz = _lerp3(normals, i0, i1, i2, b0, b1, b2)
            norm2 = nx * nx + ny * ny + nz * nz
            if norm2 > 0.0:
                inv = 1.0 / np.sqrt(norm2)
                nx, ny, nz = nx * inv, ny * inv, nz * inv
        m = tri_object[t]
        pos[p, 0], pos[p, 1], pos[p, 2] = x, y, z
        nrm[p, 0], nrm[p, 1], nrm[p, 2] = nx, ny, nz
        obj[p] = m


@nb.njit(cache=True, parallel=True)
def _frame_planes(pixels, offsets, width, radiance, bg, obj, pos, nrm, shadow, color, obj_img, pos_img, nrm_img,
                  shadow_img):
    """Every pixel of the frame's planes written once, row by row: a covered pixel from
    its fragment (radiance (K, 3) float32, obj (K,), pos, nrm (K, 3), shadow (K, L)),
    the others from bg (H·W, 3) float32, −1, 0, 0 and 1 (lit). Outputs are (H·W, C)
    float32 (obj_img int32; shadow_img (L, H·W))."""
    for i in nb.prange(offsets.shape[0] - 1):
        o = offsets[i]
        end = offsets[i + 1]
        for j in range(width):
            flat = i * width + j
            q = np.uint64(flat)
            if o < end and pixels[o] == flat:
                ou = np.uint64(o)
                for c in range(3):
                    color[q, c] = radiance[ou, c]
                    pos_img[q, c] = pos[ou, c]
                    nrm_img[q, c] = nrm[ou, c]
                obj_img[q] = obj[ou]
                for li in range(shadow_img.shape[0]):
                    shadow_img[li, q] = shadow[ou, li]
                o += 1
            else:
                for c in range(3):
                    color[q, c] = bg[q, c]
                    pos_img[q, c] = 0.0
                    nrm_img[q, c] = 0.0
                obj_img[q] = -1
                for li in range(shadow_img.shape[0]):
                    shadow_img[li, q] = 1.0


@nb.njit(cache=True, parallel=True)
def _gather_pixels(pixels, image, out):
    """out[p] = image[pixels[p], :C] for the (H·W, ≥C) image and (K, C) out (cast)."""
    for p in nb.prange(pixels.shape[0]):
        q = np.uint64(pixels[np.uint64(p)])
        for c in range(out.shape[1]):
            out[np.uint64(p), c] = image[q, c]


@nb.njit(cache=True, parallel=True)
def _gather(tri, per_triangle, out):
    for p in nb.prange(tri.shape[0]):
        t = np.uint64(tri[p])
        for c in range(out.shape[1]):
            out[p, c] = per_triangle[t, c]


class Fragments:
    """The covered pixels of a visibility buffer, compacted in row-major order.

    pixels: (K,) int64 flat pixel indices; tri: (K,) int32; bary: (K, 2) float32;
    row_offsets: (H + 1,) int64, row i's fragments are row_offsets[i]:row_offsets[i + 1]."""

    def __init__(self, vis: VisBuffer):
        self.shape = vis.tri.shape
        self.pixels, self.tri, self.bary, self.row_offsets = _compact(np.ascontiguousarray(vis.tri),
                                                                      np.ascontiguousarray(vis.bary))

    def __len__(self) -> int:
        return int(self.pixels.shape[0])

    def interpolate(self, triangles: np.ndarray, attr: np.ndarray, dtype=np.float32, unit: bool = False) -> np.ndarray:
        """attr: (N, C...) per-vertex values → (K, C...) interpolated values of `dtype`;
        `unit` renormalises each interpolated vector (normals)."""
        attr2 = np.ascontiguousarray(attr.reshape(attr.shape[0], int(np.prod(attr.shape[1:]))))  # also for N = 0
        out = np.empty((len(self), attr2.shape[1]), dtype)
        _interpolate(self.tri, self.bary, np.ascontiguousarray(triangles, np.int32), attr2, unit, out)
        return out.reshape((len(self),) + attr.shape[1:])

    def per_triangle(self, values: np.ndarray) -> np.ndarray:
        """values: (M, C) per-triangle values → (K, C) (flat attributes)."""
        v2 = np.ascontiguousarray(values.reshape(values.shape[0], int(np.prod(values.shape[1:]))))
        out = np.empty((len(self), v2.shape[1]), v2.dtype)
        _gather(self.tri, v2, out)
        return out.reshape((len(self),) + values.shape[1:])

    def attributes(self, triangles, positions, normals, face_normals, tri_object, flat: bool):
        """World position (K, 3) float64, unit shading normal (K, 3) float64 and
        material row (K,) int32 of the fragments, in one pass (`_attributes`).

        triangles (M, 3) int; positions, normals (N, 3) float64 world per vertex;
        face_normals (M, 3) float64; tri_object (M,) int material row per triangle."""
        k = len(self)
        pos, nrm, obj = np.empty((k, 3)), np.empty((k, 3)), np.empty(k, np.int32)
        _attributes(self.tri, self.bary, np.ascontiguousarray(triangles, np.int32),
                    np.ascontiguousarray(positions, np.float64), np.ascontiguousarray(normals, np.float64),
                    np.ascontiguousarray(face_normals, np.float64), np.ascontiguousarray(tri_object, np.int32),
                    bool(flat), pos, nrm, obj)
        return pos, nrm, obj

    def frame_planes(self, radiance, bg, obj, pos, nrm, shadow):
        """The per-pixel planes of a frame in one pass (`_frame_planes`): colour (H, W, 3)
        float32 (radiance (K, 3) on the fragments, bg (H, W, 3) elsewhere), object id
        (H, W) int32 (−1 elsewhere), position and normal (H, W, 3) float32 (0), shadow
        (L, H, W) float32 (1) of the fragments' obj (K,), pos, nrm (K, 3), shadow (K, L)."""
        h, w = self.shape
        n_lights = shadow.shape[1]
        color, pos_img, nrm_img = (np.empty((h, w, 3), np.float32) for _ in range(3))
        obj_img = np.empty((h, w), np.int32)
        shadow_img = np.empty((n_lights, h, w), np.float32)
        _frame_planes(self.pixels, self.row_offsets, w, np.ascontiguousarray(radiance, np.float32),
                      np.ascontiguousarray(bg, np.float32).reshape(h * w, 3), np.ascontiguousarray(obj, np.int32),
                      np.ascontiguousarray(pos), np.ascontiguousarray(nrm), np.ascontiguousarray(shadow, np.float32),
                      color.reshape(h * w, 3), obj_img.reshape(h * w), pos_img.reshape(h * w, 3),
                      nrm_img.reshape(h * w, 3), shadow_img.reshape(n_lights, h * w))
        return color, obj_img, pos_img, nrm_img, shadow_img

    def gather(self, image: np.ndarray, channels: int, dtype=np.float64) -> np.ndarray:
        """(K, channels) values of `dtype` at the fragments' pixels of a contiguous
        (H, W, ≥channels) image (its first `channels` channels)."""
        h, w = self.shape
        flat = image.reshape(h * w, -1)
        if not image.flags.c_contiguous or flat.shape[1] < channels:
            raise ValueError(f"gather: needs a contiguous ({h}, {w}, ≥{channels}) image")
        out = np.empty((len(self), channels), dtype)
        _gather_pixels(self.pixels, flat, out)
        return out
