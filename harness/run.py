"""`penumbra run`: a suite of records → results.json + the HTML report.

A suite is a list of cases (scene × technique × parameter set) plus reference
settings. The built-in default suite covers every library scene with every technique
that applies to it, and the sweeps the report plots (shadow-map bias, multi_light
samples, cube/sphere-map resolution, mirror depth). A technique that does not apply to
a scene is recorded as skipped with the reason; references are rendered once per scene
(the cache), with the depth the scene needs.

Cases run in `jobs` worker processes (each activates Mitsuba once); records come back in
case order, so the results do not depend on the number of workers.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np

#: Which scene features a technique needs (any of them); None: every scene.
NEEDS = {
    "forward": None,
    "planar": ("planar_receiver",),
    "shadow_texture": ("point_light", "spot_light", "directional_light", "area_light"),
    "shadow_volume": ("point_light", "spot_light", "directional_light", "area_light"),
    "shadow_map": ("point_light", "spot_light", "directional_light", "area_light"),
    "multi_light": ("area_light",),
    "plateaus": ("area_light",),
    "pcss": ("area_light",),
    "mirror": ("mirror",),
    "cubemap": ("reflective_curved",),
    "spheremap": ("reflective_curved",),
    "equirect": ("reflective_curved",),
}

#: The sweeps of the default suite: (scene, technique, base params, param, values).
SWEEPS = (
    ("grazing_light", "shadow_map", {}, "slope_bias", (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)),
    ("grazing_light", "shadow_map", {"slope_bias": 1.0}, "bias", (0.0, 1e-3, 3e-3, 1e-2, 3e-2)),
    ("area_light", "multi_light", {}, "samples", (1, 4, 16, 64, 256)),
    ("env_mirrors", "cubemap", {}, "resolution", (32, 64, 128, 256, 512)),
    ("env_mirrors", "spheremap", {}, "resolution", (32, 64, 128, 256, 512)),
    ("two_mirrors", "mirror", {}, "depth", (1, 2, 3, 4)),
)


@dataclass(frozen=True)
class Case:
    scene: str
    technique: str
    params: dict = field(default_factory=dict)
    shading: str = "phong"


@dataclass(frozen=True)
class Suite:
    """cases; size (width = height) of every image; reference spp/seeds; oracle area
    samples."""

    cases: tuple
    size: int = 256
    spp: int = 64
    seeds: int = 4
    area_samples: int = 256


def applies(technique: str, features) -> str | None:
    """None when `technique` applies to a scene with `features`, else the reason."""
    needs = NEEDS.get(technique)
    if needs is None or set(needs) & set(features):
        return None
    return f"the scene has none of: {', '.join(needs)}"


def default_suite(quick: bool = False) -> Suite:
    """Every library scene × every registered technique, plus the sweeps."""
    from rasterizer import registry
    from scenes import library

    cases = [Case(name, tech) for name, _ in library() for tech in sorted(registry())]
    for scene, tech, base, param, values in SWEEPS:
        for value in values[:3] if quick else values:
            cases.append(Case(scene, tech, {**base, param: value}))
    unique = list(dict.fromkeys(cases_key(c) for c in cases))
    by_key = {cases_key(c): c for c in cases}
    cases = [by_key[k] for k in unique]
    if quick:
        return Suite(tuple(cases), size=48, spp=8, seeds=2, area_samples=16)
    return Suite(tuple(cases))


def cases_key(case: Case) -> tuple:
    return (case.scene, case.technique, tuple(sorted(case.params.items())), case.shading)


def _worker_init(threads: int) -> None:
    """A worker process: glibc keeps freed memory; numba gets its share of the cores
    (jobs × threads ≤ cores: oversubscribed spinning OpenMP threads stall each other)."""
    from .runtime import keep_freed_memory

    keep_freed_memory()
    os.environ["NUMBA_NUM_THREADS"] = str(threads)  # numba is imported after this


def _run_case(args):
    """One case in a worker: (record, images) or (skip record, None)."""
    case, suite = args
    from scenes import load

    from .variant import activate, choose_variant

    scene = load(case.scene, width=suite.size, height=suite.size)
    reason = applies(case.technique, scene.features)
    if reason:
        return {"scene": case.scene, "technique": case.technique, "params": dict(case.params),
                "skipped": reason}, None
    from . import metrics as m
    from .cache import ReferenceCache
    from .compare import compare
    from .reference import ReferenceSettings

    mi = activate(choose_variant())  # once per process: later calls reuse the import
    settings = ReferenceSettings(spp=suite.spp, seeds=suite.seeds, area_samples=suite.area_samples)
    record, frame, ref, orc = compare(mi, scene, case.scene, case.technique, dict(case.params), case.shading,
                                      settings, ReferenceCache())
    light = 0
    images = {"reference": ref.mean, "image": frame.color}
    if scene.lights:
        hard = orc.hard[light]
        images["shadow"] = frame.shadow[light]
        images["visibility"] = np.nan_to_num(orc.area[light] if np.isnan(hard).all() else hard).astype(np.float32)
        images["valid"] = m.valid_mask(frame.object_id, orc.object_id, facing=orc.facing[light])
    return record, images


def environment(jobs: int) -> dict:
    import importlib.metadata as md

    import numba

    versions = {}
    for name in ("mitsuba", "drjit", "numba", "numpy"):
        try:
            versions[name] = md.version(name)
        except md.PackageNotFoundError:
            versions[name] = None
    return {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count(),
            "numba_threads": numba.get_num_threads(), "jobs": jobs, **versions}


def run(suite: Suite, out_dir, jobs: int = 1, progress=None) -> dict:
    """Run every case; write out_dir/results.json and out_dir/index.html. Returns the
    results dict ({records, skipped, environment, time_s})."""
    from pathlib import Path

    from reports import SceneImages, TechniqueImages, record_key, write_report

    from .variant import choose_variant

    out = Path(out_dir)
    start = time.perf_counter()
    choice = choose_variant()  # once here: workers inherit the environment it sets
    if choice.llvm_path:
        os.environ["DRJIT_LIBLLVM_PATH"] = choice.llvm_path
    os.environ["PENUMBRA_VARIANT"] = choice.variant
    work = [(case, suite) for case in suite.cases]
    if jobs > 1:
        # spawn, not fork: a process that has loaded Dr.Jit/LLVM cannot be forked safely
        threads = max(1, (os.cpu_count() or 1) // jobs)
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init,
                                 initargs=(threads,)) as pool:
            results = []
            for i, result in enumerate(pool.map(_run_case, work)):
                results.append(result)
                if progress:
                    progress(i + 1, len(work), work[i][0])
    else:
        results = []
        for i, item in enumerate(work):
            results.append(_run_case(item))
            if progress:
                progress(i + 1, len(work), item[0])
    records = [r for r, images in results if images is not None]
    skipped = [r for r, images in results if images is None]
    # Images for the report, keyed as the report keys records.
    scenes: dict = {}
    for record, images in results:
        if images is None:
            continue
        entry = scenes.setdefault(record["scene"], {"reference": images["reference"], "techniques": {}})
        entry["techniques"][record_key(record)] = TechniqueImages(
            images["image"], images.get("shadow"), images.get("visibility"), images.get("valid"))
    scene_images = {s: SceneImages(e["reference"], e["techniques"]) for s, e in scenes.items()}
    env = environment(jobs)
    env["variant"] = choice.variant
    total = time.perf_counter() - start
    payload = {"records": records, "skipped": skipped, "environment": env, "time_s": total}
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / ".results.json.tmp"
    tmp.write_text(json.dumps(payload, indent=1, allow_nan=False, default=_json_default))
    os.replace(tmp, out / "results.json")
    write_report(out, records, scene_images, environment={**env, "skipped cases": len(skipped),
                                                          "wall time (s)": round(total, 1)})
    return payload


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
