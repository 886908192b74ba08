"""The oracles' shadow rays (harness/oracle.py): the compiled ray set-up is numpy's
arithmetic, in numpy's order, so the rays Mitsuba traces are the same bit for bit."""
from __future__ import annotations

import numpy as np

from harness import oracle


def numpy_rays(p, n, target):
    """The rays to target points as plain numpy computes them (the formula of
    `oracle._shadow_rays`, written out here)."""
    d = target - p
    side = np.sign(np.einsum("kc,kc->k", n, d))[:, None]
    origins = p + n * side * ((1 + np.abs(p).max(axis=1)) * oracle.RAY_EPSILON)[:, None]
    d = target - origins
    length = np.linalg.norm(d, axis=1)
    return origins, d / np.where(length > 0, length, 1)[:, None], length * (1 - oracle.SHADOW_EPSILON)


def test_rays_to_targets_are_numpys_bit_for_bit():
    rng = np.random.default_rng(11)
    k = 20000
    p = rng.normal(0, 3, (k, 3))
    n = rng.normal(0, 1, (k, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    target = rng.normal(0, 5, (k, 3))
    target[:10] = p[:10]  # zero-length rays: directions are left unnormalised, as numpy does
    got = oracle._shadow_rays(p, n, target=target)
    for a, b in zip(got, numpy_rays(p, n, target)):
        np.testing.assert_array_equal(a, b)


def test_a_given_offset_is_the_points_own():
    rng = np.random.default_rng(12)
    p, n, target = rng.normal(0, 2, (500, 3)), rng.normal(0, 1, (500, 3)), rng.normal(0, 4, (500, 3))
    given = oracle._shadow_rays(p, n, target=target, offset=oracle.ray_offsets(p))
    for a, b in zip(given, oracle._shadow_rays(p, n, target=target)):
        np.testing.assert_array_equal(a, b)
