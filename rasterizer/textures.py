"""Albedo textures: the notes below, their mip pyramids and the packed TextureSet.

Their per-fragment sampling kernels, and the equirect environment lookup
(`sample_equirect`), are rasterizer.texture_sampling's (this module stays free of
numba: the geometry imports it).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# ----------------------------------------------------------------------------- albedo textures
#
# A scene's bitmap textures (scenes.model.Texture), sampled per fragment as OpenGL
# samples a 2D texture (OpenGL 4.6 core, §8.14 "Texture minification", §8.15
# "Texture magnification"):
#
# - Texel space: s = u·w − ½ across, t = (1 − v)·h − ½ down the image rows (the model's
#   v points up the picture, the rows run down it); texel (i, j)'s centre is (j, i).
# - Bilinear (LINEAR): the four texels around (s, t), weights from the fractions; the
#   wrap mode maps each index into the image. Nearest: the texel containing (s, t).
# - The level of detail λ = log2 ρ, ρ = max(|∂(u·w, v·h)/∂x|, |∂(u·w, v·h)/∂y|) over
#   window x and y (eq. 8.7–8.9, the exact derivatives, not a 2×2 quad's differences).
#   λ ≤ 0 magnifies: level 0. Trilinear (LINEAR_MIPMAP_LINEAR) blends the bilinear
#   lookups in levels ⌊λ⌋ and ⌊λ⌋ + 1 by λ's fraction (clamped to the last level).
# - Derivatives: a triangle's perspective-correct barycentrics at normalized device
#   point p = (x, y, 1) are b = q / Σq with q = adj(M)·p, M the 3×3 of the vertices'
#   clip (x, y, w) as columns (homogeneous rasterization: Olano & Greer 1997); so
#   ∂b/∂x = (adj(M)[:, 0] − b·Σ adj(M)[:, 0]) / Σq, and likewise for y. No clipping or
#   division by w is involved, so it holds for triangles crossing the eye plane.
# - Mip levels: each half the previous size (⌊·/2⌋, at least 1), each texel the
#   area-weighted mean of the texels it covers (a box filter, also for odd sizes),
#   computed in linear RGB.

FILTER_CODES = {"nearest": 0, "bilinear": 1, "trilinear": 2}
WRAP_CODES = {"repeat": 0, "clamp": 1, "mirror": 2}


@dataclass(frozen=True, eq=False)
class TextureSet:
    """A scene's albedo textures, every mip level packed into one array for the kernel.

    texels (T, 3) float32 linear RGB, levels row-major one after another; level (V, 3)
    int64: first texel, width, height of each level; first (X + 1,) int64: texture x's
    levels are first[x]:first[x + 1]; mode (X, 2) int64: filter and wrap codes
    (FILTER_CODES, WRAP_CODES)."""

    texels: np.ndarray
    level: np.ndarray
    first: np.ndarray
    mode: np.ndarray


def _box_weights(n_src: int, n_dst: int) -> np.ndarray:
    """(n_dst, n_src) float64 weights: destination texel k averages the source interval
    [k·n_src/n_dst, (k + 1)·n_src/n_dst), each source texel by its overlap."""
    edges = np.arange(n_dst + 1) * (n_src / n_dst)
    lo, hi = edges[:-1, None], edges[1:, None]
    src = np.arange(n_src)[None, :]
    overlap = np.clip(np.minimum(hi, src + 1) - np.maximum(lo, src), 0.0, None)
    return overlap / overlap.sum(axis=1, keepdims=True)


def mip_levels(image: np.ndarray, mipmapped: bool = True) -> list[np.ndarray]:
    """The (h, w, 3) float32 mip pyramid of `image` (H, W, 3), level 0 first, down to
    1 × 1 (only level 0 without `mipmapped`)."""
    levels = [np.ascontiguousarray(image, np.float32)]
    while mipmapped and max(levels[-1].shape[:2]) > 1:
        levels.append(_halve(levels[-1]))
    return levels


def _halve(image: np.ndarray) -> np.ndarray:
    """The next mip level of (h, w, 3) float32 `image`, accumulated in float64: 2 × 2
    means where a side is even, the overlap weights of `_box_weights` (a matrix
    product per axis) where it is odd."""
    h, w = image.shape[:2]
    nh, nw = max(1, h // 2), max(1, w // 2)
    img = image.astype(np.float64)
    if h % 2 == 0:
        img = 0.5 * (img[0::2] + img[1::2])
    else:
        img = np.tensordot(_box_weights(h, nh), img, axes=(1, 0))
    if w % 2 == 0:
        img = 0.5 * (img[:, 0::2] + img[:, 1::2])
    else:
        img = np.moveaxis(np.tensordot(_box_weights(w, nw), img, axes=(1, 1)), 0, 1)
    return np.ascontiguousarray(img, np.float32)


def texture_set(textures) -> TextureSet:
    """Pack `textures` (scenes.model.Texture, in texture-index order) with their mip
    pyramids (trilinear only; the others sample level 0)."""
    texels, level, first, mode = [], [], [0], []
    offset = 0
    for tex in textures:
        for img in mip_levels(tex.image, tex.filter == "trilinear"):
            h, w = img.shape[:2]
            level.append((offset, w, h))
            texels.append(img.reshape(-1, 3))
            offset += w * h
        first.append(len(level))
        mode.append((FILTER_CODES[tex.filter], WRAP_CODES[tex.wrap]))
    return TextureSet(
        texels=np.concatenate(texels) if texels else np.zeros((0, 3), np.float32),
        level=np.array(level, np.int64).reshape(-1, 3), first=np.array(first, np.int64),
        mode=np.array(mode, np.int64).reshape(-1, 2))
