"""`penumbra run`: a suite of records → results.json (and results.csv) + the HTML report.

A suite (harness/suite.py) is a list of cases (scene × technique × parameter set) plus
reference settings. The built-in default suite (`default_suite`) covers every library
scene with every technique that applies to it, the shadow map at the bias `penumbra
tune` chose per scene, the sweeps the report plots (shadow-map bias kinds and PCF,
multi_light samples, cube/sphere-map resolution, mirror depth), and the scene studies
(SCENE_SWEEPS: variants of a scene by its parameters — shading against tessellation,
acne against the light's angle, penumbrae against the light's size and the occluder's
height). The planner
(harness/plan.py) groups the cases into units and records the techniques that do not
apply as skipped; references are rendered once per scene (the cache) with the depth the
scene needs.

Units run in `jobs` spawned worker processes (harness/worker.py; started before the
variant probe, which their imports overlap; a task is units of one scene, which read its
ground truth once; Mitsuba loads only where a ground truth is missing from the cache), or
as tasks on a Dask cluster (harness/distributed.py); records come back in case order, so
the results do not depend on the number of workers. Each finished unit is
journalled under DIR/.partial/ (harness/journal.py); results.json is written once,
atomically, at the end, so an interrupted run leaves it absent (or the previous complete
one), and `resume=True` continues from the journalled units.
"""
from __future__ import annotations

import inspect
import json
import multiprocessing
import os
import platform
import shutil
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from collections.abc import Mapping
from pathlib import Path

from scenes.files import atomic_write

from .journal import journal_dir, json_default, load_images, load_unit, save_unit
from .plan import plan
from .results_csv import csv_text
from .suite import Case, Suite, unique
from .worker import run_units, truth_task, unit_task, worker_init


# --- the default suite ---------------------------------------------------------------------

#: The sweeps of the default suite: (scene, technique, base params, param, values).
SWEEPS = (
    ("grazing_light", "shadow_map", {}, "slope_bias", (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)),
    ("grazing_light", "shadow_map", {"slope_bias": 1.0}, "bias", (0.0, 1e-3, 3e-3, 1e-2, 3e-2)),
    ("grazing_light", "shadow_map", {}, "normal_offset", (0.0, 0.5, 1.0, 2.0, 4.0)),
    ("box_on_plane", "shadow_map", {"normal_offset": 0.25, "bias": 0.00115}, "pcf", (1, 3, 5, 7)),
    ("box_on_plane", "shadow_map", {"normal_offset": 0.25, "bias": 0.00115, "receiver_plane": True}, "pcf", (3, 5, 7)),
    ("box_on_plane", "shadow_map", {"normal_offset": 0.25, "bias": 0.00115, "pcf_filter": "bilinear"}, "pcf",
     (1, 3, 5, 7)),
    ("grazing_light", "csm", {"bias": 0.00316}, "cascades", (1, 2, 3, 4)),
    ("grazing_light", "csm", {"bias": 0.00316, "split_lambda": 0.5}, "cascades", (1, 2, 3, 4)),
    ("stacked_occluders", "shadow_map", {"bias": 0.000365}, "pcf", (1, 3, 5, 9, 15)),
    ("stacked_occluders", "vsm", {}, "blur", (1, 3, 5, 9, 15)),
    ("stacked_occluders", "esm", {}, "blur", (1, 3, 5, 9, 15)),
    ("stacked_occluders", "msm", {}, "blur", (1, 3, 5, 9, 15)),
    ("stacked_occluders", "msm", {"quantize": True}, "blur", (1, 3, 5, 9, 15)),
    ("area_light", "multi_light", {}, "samples", (1, 4, 16, 64, 256)),
    ("area_light", "planar_layers", {}, "layers", (1, 4, 16, 64, 255)),
    ("area_light", "planar_layers", {}, "spread", (0.25, 0.5, 1.0, 2.0)),
    ("env_mirrors", "cubemap", {}, "resolution", (32, 64, 128, 256, 512)),
    ("env_mirrors", "spheremap", {}, "resolution", (32, 64, 128, 256, 512)),
    ("two_mirrors", "mirror", {}, "depth", (1, 2, 3, 4)),
    ("two_mirrors", "mirror+shadow_volume", {}, "depth", (1, 2, 3, 4)),
)

def _sun_at(angle_deg: float) -> list[float]:
    """grazing_light's sun direction (travel direction) at `angle_deg` from the floor's
    normal: the file's horizontal part (-0.93, -0.34) kept, its height set (the file's
    -0.139 is 82°)."""
    import math

    return [-0.93, round(-math.hypot(0.93, 0.34) / math.tan(math.radians(angle_deg)), 5), -0.34]


#: The default suite's scene studies (harness.suite's scene parameters): (scene,
#: techniques, params per technique's case (several: one series each), shading modes,
#: scene parameter path, values). Each value is a scene of its own, with its own
#: reference; a value equal to the file's is the file's scene content (its reference
#: is shared).
SCENE_SWEEPS = (
    # flat, Gouraud and Phong shading against the ball's tessellation
    ("specular_ball", ("forward",), ({},), ("flat", "gouraud", "phong"),
     "objects.ball.rings&objects.ball.segments", (6, 8, 12, 24, 48)),
    # acne against the sun's angle from the floor's normal, each bias kind alone at the
    # value `penumbra tune grazing_light` chose for it alone (256²)
    # (and no bias at all: the acne the others remove)
    ("grazing_light", ("shadow_map",), ({"bias": 0.00365}, {"slope_bias": 1.0}, {"normal_offset": 0.5},
                                        {"bias": 0.0, "slope_bias": 0.0, "normal_offset": 0.0}),
     ("phong",), "lights.sun.direction", tuple(_sun_at(a) for a in (30, 60, 75, 82, 86, 88, 89))),
    # penumbra error against the square area light's side (the file's is 1.5)
    ("area_light", ("multi_light", "pcss", "plateaus"), ({},), ("phong",),
     "lights.panel.u.0&lights.panel.v.2", (0.5, 1.0, 1.5, 3.0)),
    # penumbra error against the one occluder's height above the floor (the file's 0:
    # resting on it; the light's centre is at 3)
    ("mesh_sphere_light", ("plateaus", "pcss"), ({},), ("phong",), "objects.bunny.translate.1", (0.0, 0.25, 0.6, 1.0)),
)


#: The shadow map's case in the default suite, per scene with hard lights: the bias that
#: `penumbra tune SCENE --technique shadow_map` chose at 256² (weights acne = leak = 1;
#: ties to the lowest edge_error); csm's the same with `--technique csm` (4 cascades).
#: The untuned bias-0 map is in grazing_light's sweeps.
TUNED = {
    ("box_on_plane", "shadow_map"): {"normal_offset": 0.25, "bias": 0.00115},
    ("checker_floor", "shadow_map"): {"bias": 0.00154},
    ("eye_in_shadow", "shadow_map"): {"bias": 0.00237},
    ("false_shadow", "shadow_map"): {"bias": 0.000562},
    ("grazing_light", "shadow_map"): {"slope_bias": 1.83, "bias": 0.00365},
    ("grazing_light", "csm"): {"bias": 0.00316},
    ("stacked_occluders", "shadow_map"): {"bias": 0.000365},
    ("stairs", "shadow_map"): {"normal_offset": 0.0625, "bias": 0.00866},
    ("torus_self_shadow", "shadow_map"): {"bias": 0.0316},
    ("two_mirrors", "shadow_map"): {"slope_bias": 1.09, "bias": 0.00486},
}


def tuned(scene: str, technique: str) -> dict:
    """The tuned parameters of a technique on a scene (a composition: its shadow part's)."""
    return dict(TUNED.get((scene, technique.split("+")[-1]), {}))


#: Shadow providers beyond the lecture: in the default suite on their own (and in their
#: sweeps), not in compositions, whose shadows would be those of the standalone records.
STANDALONE = ("vsm", "esm", "msm")


def default_suite(quick: bool = False) -> Suite:
    """Every library scene × every registered technique and every composition
    (reflection+shadow; the shadow map at its tuned bias) but those of STANDALONE
    shadows, plus the sweeps. Cases that do not apply to a scene are skipped at
    planning, with the reason."""
    from rasterizer import registry
    from rasterizer.techniques import compositions
    from scenes import library

    techniques = sorted(registry()) + [c for c in compositions() if c.split("+")[1] not in STANDALONE]
    cases = [Case(name, tech, tuned(name, tech)) for name, _ in library() for tech in techniques]
    for scene, tech, base, param, values in SWEEPS:
        for value in values[:3] if quick else values:
            cases.append(Case(scene, tech, {**base, param: value}))
    for scene, techs, param_sets, shadings, path, values in SCENE_SWEEPS:
        for value in values[:2] if quick else values:
            value = tuple(value) if isinstance(value, list) else value
            cases += [Case(scene, tech, params, shading, ((path, value),))
                      for tech in techs for params in param_sets for shading in shadings]
    if quick:
        return Suite(unique(cases), size=48, spp=8, seeds=2, area_samples=16, name="default (quick)")
    return Suite(unique(cases))


def quick_settings(suite: Suite) -> Suite:
    """A suite at smoke size (--quick on a suite file)."""
    import dataclasses

    return dataclasses.replace(suite, size=min(suite.size, 48), spp=min(suite.spp, 8), seeds=2,
                               area_samples=min(suite.area_samples, 16))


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


def _by_scene(units) -> list:
    """The units, those of one scene together (in order of each scene's first unit)."""
    order: dict = {}
    for unit in units:
        order.setdefault(unit.scene_name, []).append(unit)
    return [unit for group in order.values() for unit in group]


def _tasks(units, jobs: int) -> list[list]:
    """The units as pool tasks: one scene's units together (a task reads its scene's
    ground truth once), a scene's cut into chunks of at most ~total/(8·jobs) cases so
    that no task is much of a worker's share (a unit is never cut: its cases share one
    PassMemo); biggest first (by cases)."""
    limit = max(1, sum(len(u.cases) for u in units) // (8 * jobs))
    groups: dict = {}
    for unit in units:
        groups.setdefault(unit.scene_name, []).append(unit)
    tasks = []
    for group in groups.values():
        chunk, size = [], 0
        for unit in sorted(group, key=lambda u: -len(u.cases)):
            if chunk and size + len(unit.cases) > limit:
                tasks.append(chunk)
                chunk, size = [], 0
            chunk.append(unit)
            size += len(unit.cases)
        tasks.append(chunk)
    return sorted(tasks, key=lambda t: -sum(len(u.cases) for u in t))


def start_pool(jobs: int, preload: bool = True) -> ProcessPoolExecutor:
    """`jobs` spawned worker processes, started now (with `preload`, each imports the
    rasterizer and the metrics while the caller goes on: planning, the variant probe)."""
    from .runtime import worker_threads

    # spawn, not fork: a process that has loaded Dr.Jit/LLVM cannot be forked safely
    pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"), initializer=worker_init,
                               initargs=(worker_threads(jobs), preload))
    for _ in range(jobs):  # a pool spawns a worker per submitted task
        pool.submit(os.getpid)
    return pool


def _execute_local(units, jobs: int, cache_root, on_done, choice=None, pool=None, on_truth=None,
                   truth_pool=None, journal: Path | None = None) -> None:
    """Run units in this process (jobs = 1) or in `pool`'s workers (started by
    `start_pool(jobs)` unless given; `truth_pool` likewise, for the ground truth: below);
    on_done(unit, results, journalled) as each finishes — journalled: the workers have
    written the unit to `journal` (harness.journal.save_unit; given, the workers do,
    and its results come without their images). With
    workers, the ground truth comes first: each distinct reference and oracle set missing
    from the cache is its own job (as on a Dask cluster), and a task (`_tasks`: units of
    one scene) is submitted once everything it reads is in the cache — no worker sits on
    another's cache lock. Ctrl-C cancels what has not started. choice: the VariantChoice
    (None: `choose_variant()`).

    Ground-truth jobs run in workers of their own, which end when the last one is done:
    a worker that has rendered with Mitsuba keeps Dr.Jit's and LLVM's memory (~350 MB on
    the default suite), and the techniques and metrics a unit needs on top of it made a
    worker's peak 650 MB; apart, neither kind passes ~540 MB."""
    from .variant import choose_variant

    choice = choice if choice is not None else choose_variant()
    if not units:
        return
    if jobs <= 1:
        for unit, results in run_units(_by_scene(units), cache_root, choice):
            on_done(unit, results, False)
        return
    import importlib.metadata

    from .cache import ReferenceCache
    from .ground_truth import ground_truth_keys

    version = importlib.metadata.version("mitsuba")  # as ground_truth.client_variant names it
    cache = ReferenceCache(cache_root) if cache_root else ReferenceCache()
    tasks = _tasks(units, jobs)
    needs, truths, keys = [], {}, {}
    for task in tasks:
        unit = task[0]  # the units of a task share the scene and the settings
        if (unit.scene_name, unit.settings) not in keys:
            keys[unit.scene_name, unit.settings] = {
                f"{part}-{key}": (part, key) for part, key in
                ground_truth_keys(unit.scene, unit.settings, choice.variant, version).items()}
        found = keys[unit.scene_name, unit.settings]
        needs.append(set(found))
        for name, (part, key) in found.items():
            truths.setdefault(name, (unit.scene, unit.settings, part, key))
    ready = {name for name, (*_, key) in truths.items() if cache.get(key) is not None}  # no job for those
    pool = pool if pool is not None else start_pool(jobs)
    if truth_pool is None and len(ready) < len(truths):
        truth_pool = start_pool(jobs, preload=False)
    try:
        _schedule(pool, jobs, tasks, needs, truths, ready, cache_root, choice, on_done, on_truth, truth_pool,
                  journal)
    finally:
        if truth_pool is not None:
            truth_pool.shutdown(wait=True, cancel_futures=True)
        pool.shutdown(wait=True, cancel_futures=True)


def _schedule(pool, jobs: int, tasks, needs, truths: dict, ready: set, cache_root, choice, on_done,
              on_truth=None, truth_pool=None, journal: Path | None = None) -> None:
    """Keep `jobs` + 1 jobs in the pools (so that the order is this one, not a pool's
    queue's): the missing ground truth first — a scene's oracles, then its reference,
    scenes by the work they hold up — then the tasks whose ground truth is in the cache,
    biggest first; small tasks are the last to run, and the workers finish together.
    Ground-truth jobs go to `truth_pool` (None: `pool`), which is shut down, its
    workers' memory released, once the last of them is done."""
    def size(task):
        return sum(len(u.cases) for u in task)

    held_up: dict = {}
    for task, need in zip(tasks, needs):
        for name in need:
            held_up[name] = held_up.get(name, 0) + size(task)
    queue = sorted((k for k in truths if k not in ready), key=lambda k: (-held_up[k], not k.startswith("oracles"), k))
    made = set(queue)  # the ground truth this run renders (on_truth counts it)
    waiting = sorted(zip(tasks, needs), key=lambda tn: -size(tn[0]))
    pending: dict = {}

    def fill():
        while len(pending) < jobs + 1:
            if queue:
                name = queue.pop(0)
                scene, settings, part, _ = truths[name]
                pending[(truth_pool or pool).submit(truth_task, choice, scene, settings, cache_root, part)] = (
                    "truth", name)
                continue
            truths_out = sum(kind == "truth" for kind, _ in pending.values())
            if truth_pool is not None and truths_out and len(pending) >= jobs:
                return  # two pools: no more than `jobs` jobs run at once (the +1 waits in the truth pool)
            free = next((i for i, (_, need) in enumerate(waiting) if need <= ready), None)
            if free is None:
                return
            task, _ = waiting.pop(free)
            pending[pool.submit(unit_task, task, cache_root, choice, None if journal is None else str(journal))] = (
                "units", task)

    fill()
    while pending:
        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        finished = []
        for future in done:
            kind, item = pending.pop(future)
            result = future.result()
            if kind == "truth":
                ready.add(item)
                if on_truth:
                    scene, _, part, _ = truths[item]
                    on_truth(scene.name, part, len(ready & made), len(made))
            else:
                finished.append((item, result))
        fill()  # the workers get their next job before this process takes the results in
        if truth_pool is not None and not queue and not any(kind == "truth" for kind, _ in pending.values()):
            truth_pool.shutdown(wait=False)  # no more ground truth: its workers exit
            truth_pool = None
        for task, result in finished:
            for unit, results in zip(task, result):
                on_done(unit, results, journal is not None)
    if waiting:  # cannot happen: every need is in the cache or was queued
        raise RuntimeError(f"{len(waiting)} tasks never got their ground truth")


def run(suite: Suite, out_dir, jobs: int = 1, progress=None, resume: bool = False, thresholds=None,
        scheduler: str | None = None, truth_progress=None, on_skipped=None) -> dict:
    """Run every case; write out_dir/results.json and out_dir/index.html. Returns the
    results dict ({records, skipped, environment, time_s}). thresholds: a thresholds
    TOML whose verdicts the report shows; scheduler: a Dask scheduler address (the units
    run as tasks on that cluster instead of local processes). truth_progress(scene name,
    "reference" | "oracles", done, total): each ground-truth job of local workers as it
    finishes. progress(done, total, case) after each record, counting the cases that
    run; on_skipped([skip records]) once, before any runs."""
    from .variant import choose_variant

    out = Path(out_dir)
    start = time.perf_counter()
    client = None
    if scheduler:  # connect first: an unreachable scheduler must leave nothing written
        from .distributed import connect

        client = connect(scheduler)
    units, skips = plan(suite)
    out.mkdir(parents=True, exist_ok=True)
    journal = journal_dir(out, suite, resume)
    finished: dict = {}
    cases = {i: case for unit in units for i, case in unit.cases}
    total, count = len(cases), [0]  # the cases that run: the skipped are reported once, here
    if on_skipped is not None and skips:
        on_skipped([s for _, s in skips])

    def on_done(unit, results, journalled=False):
        if not journalled:
            save_unit(journal, unit, results)
        for i, record, _ in results:  # one progress step per record (a sweep's too)
            finished[i] = (record, unit)  # its images stay in the journal until the report reads them
            count[0] += 1
            if progress:
                progress(count[0], total, cases[i])

    todo = []
    for unit in units:
        done = load_unit(journal, unit) if resume else None
        if done is None:
            todo.append(unit)
        else:
            on_done(unit, done, journalled=True)
    resumed = len(units) - len(todo)
    cache_root = os.environ.get("PENUMBRA_CACHE")
    # local workers start before the variant probe: their imports overlap it
    pool = start_pool(jobs) if client is None and jobs > 1 and todo else None
    try:
        choice = choose_variant()  # once here: its environment for this process and Dask; local tasks get it
        if choice.llvm_path:
            os.environ["DRJIT_LIBLLVM_PATH"] = choice.llvm_path
        os.environ["PENUMBRA_VARIANT"] = choice.variant
        if client is not None:
            from .distributed import execute_on_cluster

            try:
                execute_on_cluster(client, todo, cache_root, on_done)
            finally:
                client.close()
        else:
            _execute_local(todo, jobs, cache_root, on_done, choice, pool, truth_progress, journal=journal)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    records = [finished[i][0] for i in sorted(finished)]
    skipped = [s for _, s in skips]
    env = environment(jobs)
    env["variant"] = choice.variant
    env["suite"] = suite.name
    env.update({"size": suite.size, "spp": suite.spp, "seeds": suite.seeds, "area_samples": suite.area_samples})
    if scheduler:
        env["scheduler"] = scheduler
    if resumed:
        env["resumed units"] = resumed
    elapsed = time.perf_counter() - start
    payload = {"records": records, "skipped": skipped, "environment": env, "time_s": elapsed}
    checks = _checks(records, thresholds)
    text = json.dumps(payload, indent=1, allow_nan=False, default=json_default)
    _report(out, suite, records, skipped, finished, journal, env, elapsed, checks, jobs)
    atomic_write(out / "results.csv", csv_text(records))  # the records as a table (harness.results_csv)
    atomic_write(out / "results.json", text)  # last: results.json exists only when complete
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


def _technique_images(images: dict, band_px: float):
    """A record's arrays for the report. The shadow-class picture's boundary band is the
    metrics' (harness.metrics.boundary_band: the pixels edge_error counts) of the
    reference visibility as the picture reads it (> 0.5 lit, NaN shadowed)."""
    from reports import TechniqueImages

    from .metrics import picture_band

    shadow, visibility, valid = images.get("shadow"), images.get("visibility"), images.get("valid")
    band = None
    if shadow is not None and visibility is not None:
        band = picture_band(visibility, valid, band_px)
    return TechniqueImages(images["image"], shadow, visibility, valid, images.get("flip"), band)


class JournalImages(Mapping):
    """scene name → reports.SceneImages, read from the run's journal (DIR/.partial: each
    finished unit's arrays) when the report reaches that scene: one scene's arrays in
    memory at a time, not every record's (about 2 MB a record at 256²: the main process
    held 560 MB of them on the default suite). finished: case index → (record, unit)."""

    def __init__(self, journal: Path, finished: dict, band_px: float):
        self._journal, self._band_px, self._last = journal, band_px, (None, None)
        self._scenes: dict = {}  # scene → [(case index, record, unit)] in case order
        for i in sorted(finished):
            record, unit = finished[i]
            self._scenes.setdefault(record["scene"], []).append((i, record, unit))

    def __iter__(self):
        return iter(self._scenes)

    def __len__(self) -> int:
        return len(self._scenes)

    def __getitem__(self, scene: str):
        from reports import SceneImages, record_key

        if self._last[0] == scene:
            return self._last[1]
        entries = self._scenes[scene]  # KeyError for a scene without records, as a dict's
        self._last = (None, None)  # the previous scene's arrays go before this one's come
        loaded: dict = {}
        for unit in {unit.key: unit for _, _, unit in entries}.values():
            loaded.update(load_images(self._journal, unit))
        first = loaded[entries[0][0]]
        techniques = {record_key(record): _technique_images(loaded[i], self._band_px) for i, record, _ in entries}
        self._last = (scene, SceneImages(first["reference"], techniques, self._band_px))
        return self._last[1]


def _report(out: Path, suite: Suite, records, skipped, finished, journal: Path, env, elapsed, checks,
            jobs: int) -> None:
    from reports import write_report

    from .metrics import boundary_band

    # the records' band: compare's default, which tests/harness/test_compare.py holds equal
    # to the metrics' (importing compare here would load colour-science and FLIP for it)
    band_px = inspect.signature(boundary_band).parameters["band_px"].default
    scene_images = JournalImages(journal, finished, band_px)
    stress = None
    if (out / "stress.json").is_file():  # `penumbra stress --out DIR` ran before: its section
        try:
            stress = json.loads((out / "stress.json").read_text())["results"]
        except (OSError, ValueError, KeyError, TypeError):
            stress = None
    write_report(out, records, scene_images, thresholds_result=checks, stress=stress, skipped=skipped,
                 environment={**env, "cases": len(suite.cases), "skipped cases": len(skipped),
                              "wall time (s)": round(elapsed, 1)}, jobs=jobs)
