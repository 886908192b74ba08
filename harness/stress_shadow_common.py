"""What the shadow stress cases share (harness/stress_shadows.py, harness/stress_depth.py):
the oracle settings, the band and slack of their bounds, and how a case measures a
frame and reports a result."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from scenes import shapes
from scenes.model import Object, Scene

from .compare import hard_metrics
from .reference import ReferenceSettings, oracles
from .stress import StressContext, StressResult

#: Oracle settings: hard visibility needs no light samples (area_samples is for area lights).
SETTINGS = ReferenceSettings(area_samples=4)
BAND_PX = 2.0
#: Slack on the "no acne / no leak" bounds: pixels where a 1-px silhouette of the
#: rasterizer and the oracle disagree without being an id edge.
SLACK = 0.01


def shadow_result(group: str, case: str, bound: str, value: float, limit, holds: bool, numbers: dict) -> StressResult:
    """A StressResult whose non-finite numbers are None (no pixel counted), so the
    record is valid JSON (as harness.metrics.summarize does for records)."""
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in numbers.items()}
    return StressResult(group, case, bound, float(value), None if limit is None else float(limit), bool(holds), clean)


def worst_of(*values: float) -> float:
    """The largest of some rates; NaN when any is NaN (a rate over no pixel proves nothing)."""
    return float(np.max(np.asarray(values, np.float64)))


def stress_oracles(ctx: StressContext, scene: Scene):
    """The scene's oracles (hard visibility: SETTINGS) from the context's cache."""
    return oracles(ctx.mi, scene, SETTINGS, ctx.cache)


def count_nonfinite(frame) -> int:
    """Number of NaN/Inf values in the frame's colour, depth, shadow and position."""
    return int(sum((~np.isfinite(a)).sum() for a in (frame.color, frame.depth, frame.shadow, frame.position)))


def hard_numbers(scene: Scene, frame, orc) -> dict:
    """acne_rate, leak_rate, edge_error (floats, NaN when no pixel counts) and the
    number of pixels each is over."""
    found = hard_metrics(scene, frame, orc, BAND_PX)
    out = {name: float(x.value) for name, x in found.items()}
    out.update({f"{name}_pixels": int(x.count) for name, x in found.items()})
    return out


def with_camera(scene: Scene, **changes) -> Scene:
    """The scene with its camera's fields changed."""
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, **changes))


def place(name: str, mesh, material: str, translate=(0.0, 0.0, 0.0)) -> Object:
    """A mesh object, translated (world-space mesh)."""
    matrix = shapes.compose_transform(translate, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    return Object(name, "mesh", {}, matrix, material, shapes.transform_mesh(mesh, matrix))
