"""The framebuffer: colour, depth and stencil planes of one render target."""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np


@nb.njit(cache=True, parallel=True)
def _fill_rgba(color, value):
    """color (H, W, 4) float32 ← value (4,) float32 (numpy's broadcast over a trailing
    axis of 4 is several times slower)."""
    for i in nb.prange(color.shape[0]):
        for j in range(color.shape[1]):
            for c in range(4):
                color[i, j, c] = value[c]


@dataclass(eq=False)
class Framebuffer:
    """color: (H, W, 4) float32 linear RGBA; depth: (H, W) float32 window depth in [0, 1];
    stencil: (H, W) uint8. Row 0 is the top of the image.

    The buffers are the one mutable thing in the pipeline: draws write into them."""

    color: np.ndarray
    depth: np.ndarray
    stencil: np.ndarray

    @staticmethod
    def create(width: int, height: int, color: bool = True) -> "Framebuffer":
        """A cleared framebuffer (colour 0, depth 1, stencil 0). color=False: a depth and
        stencil target (a shadow map's, a coverage pass's): its colour plane is a
        read-only stand-in of zeros, neither allocated nor cleared (16 MB at 1024²),
        which no blend can write into."""
        if width <= 0 or height <= 0:
            raise ValueError(f"framebuffer size must be positive, got {width}×{height}")
        return Framebuffer(
            color=(np.zeros((height, width, 4), np.float32) if color
                   else np.broadcast_to(np.float32(0.0), (height, width, 4))),
            depth=np.ones((height, width), np.float32),
            stencil=np.zeros((height, width), np.uint8),
        )

    @property
    def width(self) -> int:
        return int(self.depth.shape[1])

    @property
    def height(self) -> int:
        return int(self.depth.shape[0])

    def clear(self, color=None, depth: float | None = None, stencil: int | None = None) -> None:
        """glClear with the given values; a plane whose value is None is left alone."""
        if color is not None:
            _fill_rgba(self.color, np.broadcast_to(np.asarray(color, np.float32), (4,)).copy())
        if depth is not None:
            self.depth.fill(np.float32(depth))
        if stencil is not None:
            self.stencil.fill(np.uint8(stencil))

    @property
    def rgb(self) -> np.ndarray:
        """(H, W, 3) float32 view of the colour plane."""
        return self.color[..., :3]
