"""Attribute interpolation: a vectorized pass over the visibility buffer.

The visibility buffer's barycentrics are already perspective-correct, so any vertex
attribute is interpolated as Σ b_i·a_i over the pixel's triangle.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .pipeline import VisBuffer


@nb.njit(cache=True, parallel=True)
def _interpolate(tri, bary, triangles, attr, unit, out):
    """out[p] = Σ b_i·attr[v_i] over fragment p's triangle; renormalised when `unit`."""
    k = tri.shape[0]
    c = attr.shape[1]
    for p in nb.prange(k):
        p = np.uint64(p)  # unsigned indices: numba then emits no wraparound code
        t = np.uint64(tri[p])
        b1 = np.float64(bary[p, 0])
        b2 = np.float64(bary[p, 1])
        b0 = 1.0 - b1 - b2
        i0, i1, i2 = np.uint64(triangles[t, 0]), np.uint64(triangles[t, 1]), np.uint64(triangles[t, 2])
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
def _compact(tri_img, bary_img, pixels, tri, bary):
    """Gather the covered pixels' triangle ids and barycentrics (flat arrays)."""
    for p in nb.prange(pixels.shape[0]):
        p = np.uint64(p)
        q = np.uint64(pixels[p])
        tri[p] = tri_img[q]
        bary[p, 0] = bary_img[q, 0]
        bary[p, 1] = bary_img[q, 1]


@nb.njit(cache=True, parallel=True)
def _gather(tri, per_triangle, out):
    for p in nb.prange(tri.shape[0]):
        t = np.uint64(tri[p])
        for c in range(out.shape[1]):
            out[p, c] = per_triangle[t, c]


class Fragments:
    """The covered pixels of a visibility buffer, compacted in row-major order.

    pixels: (K,) int64 flat pixel indices; tri: (K,) int32; bary: (K, 2) float32."""

    def __init__(self, vis: VisBuffer):
        self.shape = vis.tri.shape
        flat_tri = vis.tri.reshape(-1)
        self.pixels = np.flatnonzero(flat_tri >= 0)
        self.tri = np.empty(len(self.pixels), np.int32)
        self.bary = np.empty((len(self.pixels), 2), np.float32)
        _compact(flat_tri, vis.bary.reshape(-1, 2), self.pixels, self.tri, self.bary)

    def __len__(self) -> int:
        return int(self.pixels.shape[0])

    def interpolate(self, triangles: np.ndarray, attr: np.ndarray, dtype=np.float32, unit: bool = False) -> np.ndarray:
        """attr: (N, C...) per-vertex values → (K, C...) interpolated values of `dtype`;
        `unit` renormalises each interpolated vector (normals)."""
        attr2 = np.ascontiguousarray(attr.reshape(attr.shape[0], -1))
        out = np.empty((len(self), attr2.shape[1]), dtype)
        _interpolate(self.tri, self.bary, np.ascontiguousarray(triangles, np.int32), attr2, unit, out)
        return out.reshape((len(self),) + attr.shape[1:])

    def per_triangle(self, values: np.ndarray) -> np.ndarray:
        """values: (M, C) per-triangle values → (K, C) (flat attributes)."""
        v2 = np.ascontiguousarray(values.reshape(values.shape[0], -1))
        out = np.empty((len(self), v2.shape[1]), v2.dtype)
        _gather(self.tri, v2, out)
        return out.reshape((len(self),) + values.shape[1:])

    def scatter(self, values: np.ndarray, fill=0.0) -> np.ndarray:
        """(K, C...) fragment values → (H, W, C...) image, `fill` elsewhere."""
        h, w = self.shape
        img = np.full((h * w,) + values.shape[1:], fill, values.dtype)
        img[self.pixels] = values
        return img.reshape((h, w) + values.shape[1:])
