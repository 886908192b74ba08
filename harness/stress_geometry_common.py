"""What the geometry, environment-map and mirror stress cases share
(harness/stress_geometry.py, stress_env.py, stress_triangles.py): how a case reports a
result and its numbers, the non-finite count, and the size and reference settings of
the cases that measure against the ground truth."""
from __future__ import annotations

import math

import numpy as np

from .reference import ReferenceSettings
from .stress import StressContext, StressResult

EPS32 = float(np.finfo(np.float32).eps)  # 2⁻²³: one float32 ulp at 1.0


def result(group: str, case: str, bound: str, value: float, limit, holds: bool, **numbers) -> StressResult:
    """A StressResult whose `holds` is False whenever the value is not finite."""
    value = float(value)
    return StressResult(group, case, bound, value, None if limit is None else float(limit),
                        bool(holds) and math.isfinite(value), _clean(numbers))


def _clean(numbers: dict) -> dict:
    """Numbers for the report: bools and integers as int, floats as float, None as
    "n/a", anything else as text."""
    out = {}
    for k, v in numbers.items():
        if isinstance(v, (bool, np.bool_)):
            out[k] = int(v)
        elif isinstance(v, (int, np.integer)):
            out[k] = int(v)
        elif isinstance(v, (float, np.floating)):
            out[k] = float(v)
        elif v is None:
            out[k] = "n/a"
        else:
            out[k] = str(v)
    return out


def at_most(group: str, case: str, what: str, value: float, limit: float, **numbers) -> StressResult:
    """The common bound `what ≤ limit`."""
    return result(group, case, f"{what} ≤ {limit:.3g}", value, limit, value <= limit, **numbers)


def non_finite(*arrays) -> int:
    """Number of NaN/inf entries over all arrays (None skipped)."""
    return int(sum(np.count_nonzero(~np.isfinite(a)) for a in arrays if a is not None))


def settings(ctx: StressContext) -> ReferenceSettings:
    """The reference settings of the cases that compare with the ground truth."""
    return ReferenceSettings(spp=8 if ctx.quick else 16, seeds=2, area_samples=4)


def size(ctx: StressContext) -> int:
    """The image size of the cases that compare with the ground truth (quick: ≤ 64)."""
    return min(ctx.size, 64) if ctx.quick else ctx.size
