"""Texture sampling.

Equirectangular environment lookups use the scene model's own mapping and bilinear
filter (scenes.envmaps.lookup, Mitsuba's `envmap` convention: u wraps on texel centres,
v is align-corners), so one EXR is the same sky in both renderers.
"""
from __future__ import annotations

import numpy as np

from scenes.envmaps import lookup


def sample_equirect(image: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Radiance of a distant environment along world directions.

    image: (H, W, 3) float32 equirect map; directions: (..., 3) (need not be unit)
    → (..., 3) float32."""
    return lookup(image, directions)
