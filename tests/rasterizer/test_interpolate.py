"""Attribute interpolation over the visibility buffer (rasterizer/interpolate.py): the
3-vector loop is the general loop's arithmetic, value for value."""
from __future__ import annotations

import numpy as np
import pytest

from rasterizer import interpolate


def fragments(seed: int, k: int = 5000, n: int = 300, m: int = 200):
    rng = np.random.default_rng(seed)
    tri = rng.integers(0, m, k).astype(np.int32)
    bary = (rng.random((k, 2)) * 0.5).astype(np.float32)
    triangles = rng.integers(0, n, (m, 3)).astype(np.int32)
    return tri, bary, triangles, rng.normal(0, 2, (n, 3))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("unit", [False, True])
def test_three_channels_equal_the_general_loop(dtype, unit):
    """The general loop runs on the same vectors with a zero fourth channel (which adds
    exactly 0 to |v|²)."""
    tri, bary, triangles, attr = fragments(3)
    out3 = np.empty((len(tri), 3), dtype)
    interpolate._interpolate(tri, bary, triangles, attr, unit, out3)
    padded = np.concatenate([attr, np.zeros((len(attr), 1))], axis=1)
    out4 = np.empty((len(tri), 4), dtype)
    interpolate._interpolate(tri, bary, triangles, padded, unit, out4)
    np.testing.assert_array_equal(out3, out4[:, :3])
    if unit:
        np.testing.assert_allclose(np.linalg.norm(out3.astype(np.float64), axis=1), 1.0, rtol=1e-6)


def test_interpolation_is_the_barycentric_sum():
    tri, bary, triangles, attr = fragments(4, k=50)
    out = np.empty((50, 3))
    interpolate._interpolate(tri, bary, triangles, attr, False, out)
    b1, b2 = bary[:, :1].astype(np.float64), bary[:, 1:].astype(np.float64)
    v = triangles[tri]
    expected = (1 - b1 - b2) * attr[v[:, 0]] + b1 * attr[v[:, 1]] + b2 * attr[v[:, 2]]
    np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-12)
