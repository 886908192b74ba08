"""What a worker process does with a unit of `penumbra run` (harness/plan.py): activate
Mitsuba once, render the unit's cases with one `PassMemo` and measure each against the
scene's ground truth (harness.compare), after an untimed warm-up render.

The same `execute` runs in this process (one job), in the local spawned worker
processes (harness/run.py) and as a Dask task (harness/distributed.py).
"""
from __future__ import annotations

import os

import numpy as np

from .plan import Unit


def worker_init(threads: int) -> None:
    """A local worker process: glibc keeps freed memory; numba and OpenMP (FLIP, in
    flip-evaluator's loops) get `threads` (runtime.worker_threads: its share of the
    cores). numba is imported after this."""
    from .runtime import keep_freed_memory, thread_environment

    keep_freed_memory()
    os.environ.update(thread_environment(threads))


def execute(unit: Unit, cache_root: str | None = None) -> list[tuple[int, dict, dict]]:
    """Run one unit: [(case index, record, images)] in the unit's case order. One
    PassMemo for all its cases (the reuse shows in each record's passes)."""
    from rasterizer import PassMemo

    from .cache import ReferenceCache
    from .compare import compare, valid_pixels
    from .variant import activate, choose_variant

    mi = activate(choose_variant())  # once per process: later calls reuse the import
    cache = ReferenceCache(cache_root) if cache_root else ReferenceCache()
    memo = PassMemo(unit.scene)
    truth: dict = {}  # the unit's reference and oracles, read once
    scene = unit.scene
    _warm_up(unit)
    out = []
    for index, case in unit.cases:
        maps: dict = {}
        record, frame, ref, orc = compare(mi, scene, unit.scene_name, case.technique, dict(case.params), case.shading,
                                          unit.settings, cache, memo=memo, maps=maps, truth=truth)
        images = {"reference": ref.mean, "image": frame.color, "flip": maps["flip"]}
        if scene.lights:
            light = 0
            hard = orc.hard[light]
            images["shadow"] = frame.shadow[light]
            images["visibility"] = np.nan_to_num(orc.area[light] if np.isnan(hard).all() else hard).astype(np.float32)
            images["valid"] = valid_pixels(frame, orc, light, maps["shows"])
        out.append((index, record, images))
    return out


#: Size-like parameters the warm-up render sets to their minimum (the kernels numba
#: loads depend on array types, not sizes).
_SIZES = ("resolution", "samples", "blocker_samples", "filter_samples", "area_samples")


def _warm_up(unit: Unit) -> None:
    """Render the unit's first case once at 16² with its size-like parameters at their
    minimum (untimed): numba loads (or compiles) the kernels this technique needs, so the
    first record's times — which a sweep's reused passes inherit — are not the process's
    one-time start-up."""
    import dataclasses

    from rasterizer import render
    from rasterizer.techniques import TechniqueError, get

    scene = unit.scene
    small = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=16, height=16))
    _, case = unit.cases[0]
    spec = get(case.technique).params
    params = dict(case.params)
    for name in _SIZES:
        if name in spec and spec[name].minimum is not None:
            params[name] = type(spec[name].default)(max(spec[name].minimum, 4 if name == "resolution" else 1))
    try:
        render(small, case.technique, params, case.shading)
    except TechniqueError:  # a size the technique ties to another parameter (multi_light's inner)
        render(small, case.technique, dict(case.params), case.shading)
