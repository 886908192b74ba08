"""`penumbra run`: a suite of records → results.json + the HTML report.

A suite (harness/suite.py) is a list of cases (scene × technique × parameter set) plus
reference settings. The built-in default suite covers every library scene with every
technique that applies to it, and the sweeps the report plots (shadow-map bias kinds and
PCF, multi_light samples, cube/sphere-map resolution, mirror depth).

Work is planned in units: the cases of one (scene, technique, shading) group, run in one
worker with one `PassMemo`, so a sweep over a parameter that does not change a pass
reuses it (a bias or PCF sweep renders the light's depth once; every sweep draws the
camera pass once) and the records say so. A technique that does not apply to a scene is
recorded as skipped with the reason without any work; references are rendered once per
scene (the cache) with the depth the scene needs. Scenes are loaded once, by the
planner, and units carry the scene content (not paths) to the workers.

Units run in `jobs` spawned worker processes (each activates Mitsuba once); records come
back in case order, so the results do not depend on the number of workers. Each finished
unit is journalled under DIR/.partial/; results.json is written once, atomically, at the
end, so an interrupted run leaves it absent (or the previous complete one), and
`resume=True` continues from the journalled units.
"""
from __future__ import annotations

import functools
import hashlib
import json
import multiprocessing
import os
import platform
import shutil
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .suite import Case, Suite, case_key, fingerprint, unique

#: The lights a hard-shadow technique casts from: every kind (a rect or sphere area light
#: as a point at its centre).
LIGHTS = ("point_light", "spot_light", "directional_light", "area_light")

#: What a technique needs of a scene's features (scenes.features.infer_features, which
#: the loader puts on the Scene): every group, each met by any one of its features.
#: () : every scene.
NEEDS = {
    "forward": (),
    "planar": (("planar_receiver",), LIGHTS),  # a plane to project onto, a light to project from
    "shadow_texture": (LIGHTS,),
    "shadow_volume": (LIGHTS,),
    "shadow_map": (LIGHTS,),
    "multi_light": (("area_light",),),
    "plateaus": (("planar_receiver",), ("area_light",)),  # soft *planar* shadows
    "pcss": (("area_light",),),
    "mirror": (("mirror",),),
    # environment mapping: a curved mirror, and an environment for it to reflect
    "cubemap": (("reflective_curved",), ("environment",)),
    "spheremap": (("reflective_curved",), ("environment",)),
    "equirect": (("reflective_curved",), ("environment",)),
}

#: The sweeps of the default suite: (scene, technique, base params, param, values).
SWEEPS = (
    ("grazing_light", "shadow_map", {}, "slope_bias", (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)),
    ("grazing_light", "shadow_map", {"slope_bias": 1.0}, "bias", (0.0, 1e-3, 3e-3, 1e-2, 3e-2)),
    ("grazing_light", "shadow_map", {}, "normal_offset", (0.0, 0.5, 1.0, 2.0, 4.0)),
    ("box_on_plane", "shadow_map", {"normal_offset": 0.25, "bias": 0.00115}, "pcf", (1, 3, 5, 7)),
    ("area_light", "multi_light", {}, "samples", (1, 4, 16, 64, 256)),
    ("env_mirrors", "cubemap", {}, "resolution", (32, 64, 128, 256, 512)),
    ("env_mirrors", "spheremap", {}, "resolution", (32, 64, 128, 256, 512)),
    ("two_mirrors", "mirror", {}, "depth", (1, 2, 3, 4)),
)

#: The shadow map's case in the default suite, per scene with hard lights: the bias that
#: `penumbra tune SCENE --technique shadow_map` chose at 256² (weights acne = leak = 1;
#: ties to the lowest edge_error). The untuned bias-0 map is in grazing_light's sweeps.
TUNED = {
    ("box_on_plane", "shadow_map"): {"normal_offset": 0.25, "bias": 0.00115},
    ("eye_in_shadow", "shadow_map"): {"bias": 0.00237},
    ("false_shadow", "shadow_map"): {"bias": 0.000562},
    ("grazing_light", "shadow_map"): {"slope_bias": 1.83, "bias": 0.00365},
    ("stairs", "shadow_map"): {"normal_offset": 0.0625, "bias": 0.00866},
    ("torus_self_shadow", "shadow_map"): {"bias": 0.0316},
    ("two_mirrors", "shadow_map"): {"slope_bias": 1.09, "bias": 0.00486},
}

PARTIAL = ".partial"


def applies(technique: str, features) -> str | None:
    """None when `technique` applies to a scene with `features`, else the reason, naming
    each unmet group of NEEDS: "the scene has none of: a, b; and none of: c". A
    technique without an entry applies everywhere."""
    have = set(features)
    unmet = [", ".join(group) for group in NEEDS.get(technique, ()) if not have & set(group)]
    if not unmet:
        return None
    return "the scene has none of: " + "; and none of: ".join(unmet)


def default_suite(quick: bool = False) -> Suite:
    """Every library scene × every registered technique (the shadow map at its tuned
    bias), plus the sweeps."""
    from rasterizer import registry
    from scenes import library

    cases = [Case(name, tech, dict(TUNED.get((name, tech), {}))) for name, _ in library() for tech in sorted(registry())]
    for scene, tech, base, param, values in SWEEPS:
        for value in values[:3] if quick else values:
            cases.append(Case(scene, tech, {**base, param: value}))
    if quick:
        return Suite(unique(cases), size=48, spp=8, seeds=2, area_samples=16, name="default (quick)")
    return Suite(unique(cases))


def quick_settings(suite: Suite) -> Suite:
    """A suite at smoke size (--quick on a suite file)."""
    import dataclasses

    return dataclasses.replace(suite, size=min(suite.size, 48), spp=min(suite.spp, 8), seeds=2,
                               area_samples=min(suite.area_samples, 16))


# --- planning ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Unit:
    """The cases of one (scene, technique, shading) group: run together in one worker
    with one PassMemo. scene: the loaded Scene (its content travels with the unit);
    cases: ((index in the suite, Case), …); settings: the reference settings."""

    scene_name: str
    scene: object
    technique: str
    shading: str
    cases: tuple
    settings: object

    @functools.cached_property
    def key(self) -> str:
        """A stable name of the unit's work (journal file name): its cases, settings and
        the scene's content, so --resume reuses a unit only for an unchanged scene."""
        from .distributed import scene_hash

        body = repr([case_key(c) for _, c in self.cases]) + repr(self.settings) + scene_hash(self.scene)
        return hashlib.sha256(body.encode()).hexdigest()[:20]


def plan(suite: Suite) -> tuple[list[Unit], list[tuple[int, dict]]]:
    """(units to run, [(case index, skip record)]): every scene loaded once at the suite
    size; a record's scene is the scene's `name`; techniques that do not apply to a scene
    (its inferred features, `applies`) become skip records. Two different scenes with one
    name are a SuiteError naming both files, before any work."""
    from scenes import load

    from .reference import ReferenceSettings
    from .suite import check_names

    settings = ReferenceSettings(spp=suite.spp, seeds=suite.seeds, area_samples=suite.area_samples,
                                 seed=suite.reference_seed)
    scenes: dict = {}
    for case in suite.cases:
        if case.scene not in scenes:
            scenes[case.scene] = load(case.scene, width=suite.size, height=suite.size)
    check_names(scenes.values())
    groups: dict = {}
    skips = []
    for index, case in enumerate(suite.cases):
        scene = scenes[case.scene]
        reason = applies(case.technique, scene.features)
        if reason:
            skips.append((index, {"scene": scene.name, "technique": case.technique,
                                  "params": dict(case.params), "skipped": reason}))
            continue
        groups.setdefault((case.scene, case.technique, case.shading), []).append((index, case))
    units = [Unit(scenes[s].name, scenes[s], t, sh, tuple(members), settings)
             for (s, t, sh), members in groups.items()]
    return units, skips


# --- executing (in a worker) -------------------------------------------------------------


def _worker_init(threads: int) -> None:
    """A worker process: glibc keeps freed memory; numba and OpenMP (FLIP) get its share
    of the cores (jobs × threads ≤ cores: oversubscribed spinning threads stall each
    other — FLIP at 2 × 2 threads on 2 cores is slower than one process)."""
    from .runtime import keep_freed_memory

    keep_freed_memory()
    os.environ["NUMBA_NUM_THREADS"] = str(threads)  # numba is imported after this
    os.environ["OMP_NUM_THREADS"] = str(threads)  # flip-evaluator's OpenMP loops, likewise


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


# --- the journal of finished units (for --resume) ------------------------------------------


def _journal_dir(out: Path, suite: Suite, resume: bool) -> Path:
    """DIR/.partial for this suite: kept on resume (same suite only), else started anew."""
    journal = out / PARTIAL
    stamp = journal / "suite.txt"
    mine = fingerprint(suite)
    if resume and journal.is_dir():
        theirs = stamp.read_text().strip() if stamp.exists() else ""
        if theirs != mine:
            raise ResumeError(f"--resume: {journal} holds a partial run of a different suite or settings "
                              "(run without --resume to start over)")
        return journal
    shutil.rmtree(journal, ignore_errors=True)
    journal.mkdir(parents=True)
    stamp.write_text(mine + "\n")
    return journal


class ResumeError(ValueError):
    """--resume cannot continue this folder (one line)."""


def _save_unit(journal: Path, unit: Unit, results) -> None:
    """Atomically journal a finished unit: records (JSON) + images (npz)."""
    arrays = {f"{i}/{name}": a for i, _, images in results for name, a in images.items()}
    tmp = journal / f".{unit.key}.tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, journal / f"{unit.key}.npz")
    text = json.dumps([[i, record] for i, record, _ in results], allow_nan=False, default=_json_default)
    tmp = journal / f".{unit.key}.tmp.json"
    tmp.write_text(text)
    os.replace(tmp, journal / f"{unit.key}.json")  # the json marks the unit done


def _load_unit(journal: Path, unit: Unit):
    """A journalled unit's results, or None."""
    path = journal / f"{unit.key}.json"
    if not path.exists() or not (journal / f"{unit.key}.npz").exists():
        return None
    entries = json.loads(path.read_text())
    with np.load(journal / f"{unit.key}.npz") as z:
        images = {}
        for name in z.files:
            i, key = name.split("/", 1)
            images.setdefault(int(i), {})[key] = z[name]
    return [(i, record, images.get(i, {})) for i, record in entries]


# --- the run -------------------------------------------------------------------------------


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


def _truth_job(scene, settings, cache_root, part: str) -> dict:
    """One reference or oracle set into the cache, in a local worker."""
    from .distributed import ground_truth

    return ground_truth(scene, settings, cache_root, part)


def _execute_local(units, jobs: int, cache_root, on_done) -> None:
    """Run units in this process (jobs = 1) or in `jobs` spawned workers; on_done(unit,
    results) as each finishes. With workers, the ground truth comes first: each distinct
    reference and oracle set is its own job (as on a Dask cluster), and a unit is
    submitted once everything it reads is in the cache — no worker sits on another's
    cache lock. Ctrl-C cancels what has not started."""
    if jobs <= 1:
        for unit in units:
            on_done(unit, execute(unit, cache_root))
        return
    from .distributed import _client_variant, ground_truth_needs

    variant, version = _client_variant()
    needs = [ground_truth_needs(u, variant, version) for u in units]
    truths = {}  # dask-style key → (scene, settings, part), first unit's scene
    for unit, need in zip(units, needs):
        for key, (part, settings) in need.items():
            truths.setdefault(key, (unit.scene, settings, part))
    # spawn, not fork: a process that has loaded Dr.Jit/LLVM cannot be forked safely
    threads = max(1, (os.cpu_count() or 1) // jobs)
    pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init,
                               initargs=(threads,))
    try:
        # the costliest ground truth first (area-light oracles), biggest units first
        order = sorted(truths, key=lambda k: (not k.startswith("oracles"), k))
        pending = {pool.submit(_truth_job, *truths[k][:2], cache_root, truths[k][2]): ("truth", k) for k in order}
        waiting = sorted(zip(units, needs), key=lambda un: -len(un[0].cases))
        ready: set = set()
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                kind, item = pending.pop(future)
                if kind == "truth":
                    future.result()
                    ready.add(item)
                else:
                    on_done(item, future.result())
            still = []
            for unit, need in waiting:
                if set(need) <= ready:
                    pending[pool.submit(execute, unit, cache_root)] = ("unit", unit)
                else:
                    still.append((unit, need))
            waiting = still
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run(suite: Suite, out_dir, jobs: int = 1, progress=None, resume: bool = False, thresholds=None,
        scheduler: str | None = None) -> dict:
    """Run every case; write out_dir/results.json and out_dir/index.html. Returns the
    results dict ({records, skipped, environment, time_s}). thresholds: a thresholds
    TOML whose verdicts the report shows; scheduler: a Dask scheduler address (the units
    run as tasks on that cluster instead of local processes)."""
    from .variant import choose_variant

    out = Path(out_dir)
    start = time.perf_counter()
    client = None
    if scheduler:  # connect first: an unreachable scheduler must leave nothing written
        from .distributed import connect

        client = connect(scheduler)
    choice = choose_variant()  # once here: workers inherit the environment it sets
    if choice.llvm_path:
        os.environ["DRJIT_LIBLLVM_PATH"] = choice.llvm_path
    os.environ["PENUMBRA_VARIANT"] = choice.variant
    units, skips = plan(suite)
    out.mkdir(parents=True, exist_ok=True)
    journal = _journal_dir(out, suite, resume)
    finished: dict = {}
    total = len(suite.cases)
    count = [len(skips)]

    def on_done(unit, results, reused=False):
        if not reused:
            _save_unit(journal, unit, results)
        for i, record, images in results:
            finished[i] = (record, images)
        count[0] += len(results)
        if progress:
            progress(count[0], total, unit.cases[-1][1])

    todo = []
    for unit in units:
        done = _load_unit(journal, unit) if resume else None
        if done is None:
            todo.append(unit)
        else:
            on_done(unit, done, reused=True)
    resumed = len(units) - len(todo)
    cache_root = os.environ.get("PENUMBRA_CACHE")
    if client is not None:
        from .distributed import execute_on_cluster

        try:
            execute_on_cluster(client, todo, cache_root, on_done)
        finally:
            client.close()
    else:
        _execute_local(todo, jobs, cache_root, on_done)

    records = [finished[i][0] for i in sorted(finished)]
    skipped = [s for _, s in skips]
    env = environment(jobs)
    env["variant"] = choice.variant
    env["suite"] = suite.name
    if scheduler:
        env["scheduler"] = scheduler
    if resumed:
        env["resumed units"] = resumed
    elapsed = time.perf_counter() - start
    payload = {"records": records, "skipped": skipped, "environment": env, "time_s": elapsed}
    checks = _checks(records, thresholds)
    tmp = out / ".results.json.tmp"
    tmp.write_text(json.dumps(payload, indent=1, allow_nan=False, default=_json_default))
    _report(out, suite, records, skipped, finished, env, elapsed, checks)
    os.replace(tmp, out / "results.json")  # last: results.json exists only when complete
    shutil.rmtree(journal, ignore_errors=True)
    if checks is not None:
        payload["checks"] = checks
    return payload


def _checks(records, thresholds):
    """Threshold verdicts for the report, or None without a thresholds file."""
    if thresholds is None:
        return None
    from .check import evaluate, load_thresholds

    return evaluate(records, load_thresholds(thresholds))


def _report(out: Path, suite: Suite, records, skipped, finished, env, elapsed, checks) -> None:
    from reports import SceneImages, TechniqueImages, record_key, write_report

    scenes: dict = {}
    for i in sorted(finished):
        record, images = finished[i]
        entry = scenes.setdefault(record["scene"], {"reference": images["reference"], "techniques": {}})
        entry["techniques"][record_key(record)] = TechniqueImages(
            images["image"], images.get("shadow"), images.get("visibility"), images.get("valid"), images.get("flip"))
    scene_images = {s: SceneImages(e["reference"], e["techniques"]) for s, e in scenes.items()}
    stress = None
    if (out / "stress.json").is_file():  # `penumbra stress --out DIR` ran before: its section
        try:
            stress = json.loads((out / "stress.json").read_text())["results"]
        except (OSError, ValueError, KeyError, TypeError):
            stress = None
    write_report(out, records, scene_images, thresholds_result=checks, stress=stress,
                 environment={**env, "cases": len(suite.cases), "skipped cases": len(skipped),
                              "wall time (s)": round(elapsed, 1)})


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
