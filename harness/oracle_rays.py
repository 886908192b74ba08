"""The oracles' shadow-ray set-up as one compiled pass (harness.oracle): a module of its
own so that importing the oracles (every `penumbra` command that might trace rays) does
not load numba; only tracing does."""
from __future__ import annotations

import math

import numba as nb


@nb.njit(cache=True)
def rays_to_targets(p, n, target, side, offset, shorten, origins, dirs, maxt):
    """One pass of numpy's steps for rays to target points (harness.oracle's
    `_shadow_rays`), in its order of operations, so that the rays are the same bit for
    bit: origin = p + (n·side)·offset; d = target − origin; length = √((d₀² + d₁²) + d₂²)
    (numpy's reduction order over 3 values); unit d (d itself where the length is 0);
    maxt = length·shorten. p, n, target, origins, dirs (K, 3) and side, offset, maxt (K,)
    float64; shorten: 1 − harness.oracle.SHADOW_EPSILON."""
    for i in range(p.shape[0]):
        o0 = p[i, 0] + n[i, 0] * side[i] * offset[i]
        o1 = p[i, 1] + n[i, 1] * side[i] * offset[i]
        o2 = p[i, 2] + n[i, 2] * side[i] * offset[i]
        d0, d1, d2 = target[i, 0] - o0, target[i, 1] - o1, target[i, 2] - o2
        length = math.sqrt((d0 * d0 + d1 * d1) + d2 * d2)
        scale = length if length > 0 else 1.0
        origins[i, 0], origins[i, 1], origins[i, 2] = o0, o1, o2
        dirs[i, 0], dirs[i, 1], dirs[i, 2] = d0 / scale, d1 / scale, d2 / scale
        maxt[i] = length * shorten
