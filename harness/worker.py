"""What a worker process does with units of `penumbra run` (harness/plan.py): render
each unit's cases with one `PassMemo` and measure each against the scene's ground truth
(harness.compare), after an untimed warm-up render.

Mitsuba is imported only when a ground truth is missing from the cache
(variant.DeferredMitsuba): a worker of a run whose references and oracles are all
cached never loads it. Units of one scene run in one call (`run_units`) read that
scene's ground truth from the cache once.

The same code runs in this process (one job: `run_units` over all the units), in the
local spawned worker processes (harness/run.py: `unit_task` over one scene's units, and
`truth_task`) and as a Dask task (harness/distributed.py: `execute` of one unit).
"""
from __future__ import annotations

import os

import numpy as np

from .plan import Unit, with_scene_fields


def worker_init(threads: int, preload: bool = False) -> None:
    """A local worker process: glibc keeps freed memory; numba and OpenMP (FLIP, in
    flip-evaluator's loops) get `threads` (runtime.worker_threads: its share of the
    cores). numba is imported after this; with `preload`, here (the rasterizer and the
    metrics: a few seconds of imports a pool started early does while the parent plans)."""
    from .runtime import keep_freed_memory, thread_environment

    keep_freed_memory()
    os.environ.update(thread_environment(threads))
    if preload:
        from . import compare  # noqa: F401 (rasterizer, numba, the metrics, colour-science, FLIP)


def use_variant(choice) -> None:
    """Make `choice` this process's variant (what run() puts in the environment before a
    worker starts, for a worker started before the choice was made)."""
    from .variant import LLVM_ENV, OVERRIDE_ENV

    os.environ[OVERRIDE_ENV] = choice.variant
    if choice.llvm_path:
        os.environ[LLVM_ENV] = choice.llvm_path


def unit_task(units, cache_root: str | None, choice, journal: str | None = None) -> list:
    """A local pool task: `execute_units` with `choice` as the variant. With `journal`
    (the run's DIR/.partial), each unit is journalled here as it finishes
    (harness.journal.save_unit) and its results come back without their images ({}):
    the run's process reads them from the journal when the report needs them, instead
    of unpickling and writing ~2 MB a record itself while the workers render."""
    use_variant(choice)
    if journal is None:
        return execute_units(units, cache_root, choice)
    from pathlib import Path

    from .journal import save_unit

    found = []
    for unit, results in run_units(units, cache_root, choice):
        save_unit(Path(journal), unit, results)
        found.append([(i, record, {}) for i, record, _ in results])
    return found


def truth_task(choice, scene, settings, cache_root: str | None, part: str) -> dict:
    """A local pool task: ground_truth.ensure_ground_truth with `choice` as the variant."""
    from .ground_truth import ensure_ground_truth

    use_variant(choice)
    try:
        return ensure_ground_truth(scene, settings, cache_root, part)
    finally:
        _release_jit_memory()


def _release_jit_memory() -> None:
    """Hand the buffers Dr.Jit keeps for reuse back to the C allocator, where this
    worker's next jobs — the rasterizer's numpy arrays — can use them: without it a
    worker's peak memory was a reference's wavefront plus a technique's frames."""
    import sys

    if "drjit" in sys.modules:
        import drjit

        drjit.flush_malloc_cache()


def execute(unit: Unit, cache_root: str | None = None) -> list[tuple[int, dict, dict]]:
    """Run one unit: [(case index, record, images)] in the unit's case order. One
    PassMemo for all its cases (the reuse shows in each record's passes)."""
    (results,) = execute_units([unit], cache_root)
    return results


def execute_units(units, cache_root: str | None = None, choice=None) -> list[list[tuple[int, dict, dict]]]:
    """`execute` of each unit, in order, in one call (`run_units`)."""
    return [results for _, results in run_units(units, cache_root, choice)]


def run_units(units, cache_root: str | None = None, choice=None):
    """Yield (unit, [(case index, record, images)]) for each unit in turn. choice: the
    VariantChoice (None: `choose_variant()`, which run() made a lookup of
    PENUMBRA_VARIANT, no probe). Mitsuba is activated only if a ground truth must be
    rendered; the ground truth of consecutive units of one scene is read from the cache
    once (the records still say it came from the cache, as each would have)."""
    from .cache import ReferenceCache
    from .variant import DeferredMitsuba, choose_variant

    mi = DeferredMitsuba(choice if choice is not None else choose_variant())
    cache = ReferenceCache(cache_root) if cache_root else ReferenceCache()
    scene_name, truth = None, {}
    for unit in units:
        if unit.scene_name != scene_name:  # one scene's truth at a time (plan: one name, one scene)
            scene_name, truth = unit.scene_name, {}
        yield unit, _unit_results(mi, unit, cache, truth)


def _unit_results(mi, unit: Unit, cache, truth: dict) -> list[tuple[int, dict, dict]]:
    from rasterizer import PassMemo

    from .compare import compare, record_images

    memo = PassMemo(unit.scene)
    scene = unit.scene
    warm_up(unit)
    out = []
    for index, case in unit.cases:
        maps: dict = {}
        params, tuned = _tuned_params(mi, unit, case, cache, truth)
        record, frame, ref, orc = compare(mi, scene, unit.scene_name, case.technique, params, case.shading,
                                          unit.settings, cache, memo=memo, maps=maps, truth=truth)
        record = with_scene_fields(record, unit.scene_params)  # a variant's: its file's scene, what was set
        if tuned is not None:  # the record says what the suite asked and what the search chose
            from .tuned import tune_pass

            record = {**record, "params_set": dict(case.params), "tuned": tuned,
                      "passes": [tune_pass(tuned)] + record["passes"]}
        out.append((index, record, record_images(scene, frame, ref, orc, maps)))
    return out


def _tuned_params(mi, unit: Unit, case, cache, truth: dict) -> tuple[dict, dict | None]:
    """(the case's params with any "tuned" bias replaced by the search's choice, the
    record's `tuned` entry or None): harness.tuned, against the scene's oracles."""
    from .tuned import resolve_tuned, tuned_names

    params = dict(case.params)
    if not tuned_names(params):
        return params, None
    from .compare import ground_truth
    from .reference import oracles_key
    from .variant import mitsuba_version

    _, orc, _, _ = ground_truth(mi, unit.scene, unit.settings, cache, truth)
    key = oracles_key(unit.scene, unit.settings, mi.variant(), mitsuba_version(mi))
    return resolve_tuned(unit.scene, case.technique, params, case.shading, orc, key, cache)


#: Size-like parameters the warm-up render sets to their minimum (the kernels numba
#: loads depend on array types, not sizes).
_SIZES = ("resolution", "samples", "blocker_samples", "filter_samples", "area_samples")


#: The warm-up's environment map is at most about this many texels wide.
_WARM_UP_ENV_WIDTH = 16


def warm_up(unit: Unit) -> None:
    """Render the unit's first case once at 16² with its size-like parameters at their
    minimum and the environment map subsampled to ~16 texels across (untimed): numba
    loads (or compiles) the kernels this technique needs, so the first record's times —
    which a sweep's reused passes inherit — are not the process's one-time start-up.
    (Kernels are chosen by array types, not sizes: a float32 (H, W, 3) map of any size
    loads the same ones; the full map's image-based-lighting probe, numpy work that
    loads nothing, was most of a warm-up's time.)"""
    import dataclasses

    from rasterizer import render
    from rasterizer.techniques import TechniqueError, get

    scene = unit.scene
    small = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=16, height=16))
    env = scene.environment
    if env is not None and env.image.shape[1] > _WARM_UP_ENV_WIDTH:
        step = env.image.shape[1] // _WARM_UP_ENV_WIDTH
        image = np.ascontiguousarray(env.image[::step, ::step])
        image.flags.writeable = env.image.flags.writeable  # read-only as the scene's: numba types them apart
        small = dataclasses.replace(small, environment=dataclasses.replace(env, image=image))
    from .tuned import without_tuned

    _, case = unit.cases[0]
    spec = get(case.technique).params
    given = without_tuned(case.params)  # a tuned bias: the warm-up loads the same kernels at the default
    params = dict(given)
    for name in _SIZES:
        if name in spec and spec[name].minimum is not None:
            params[name] = type(spec[name].default)(max(spec[name].minimum, 4 if name == "resolution" else 1))
    try:
        render(small, case.technique, params, case.shading)
    except TechniqueError:  # a size the technique ties to another parameter (multi_light's inner)
        render(small, case.technique, given, case.shading)
