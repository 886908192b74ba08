"""How `penumbra run` spends a worker (issue 14): Mitsuba only where a ground truth must be
rendered, one ground-truth read per scene's units, pool tasks grouped by scene, and a
warm-up that loads every kernel the real render needs without the full-size work."""
from __future__ import annotations

import dataclasses
import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

import pytest

import scenes
from harness import run as run_mod
from harness import variant
from harness import worker
from harness.plan import Unit, plan
from harness.reference import ReferenceSettings
from harness.suite import Case, Suite

ROOT = Path(__file__).resolve().parents[2]


def test_deferred_mitsuba_names_cache_entries_without_importing_it():
    """variant() and __version__ (what reference_key / oracles_key read) answer without
    importing mitsuba, with the values the activated module gives."""
    code = """
import sys, importlib.metadata
from harness.variant import DeferredMitsuba, VariantChoice, mitsuba_version
mi = DeferredMitsuba(VariantChoice("scalar_rgb", "test", None))
assert mi.variant() == "scalar_rgb"
assert mitsuba_version(mi) == importlib.metadata.version("mitsuba")
assert "mitsuba" not in sys.modules and "drjit" not in sys.modules
real = mi.module()
assert "mitsuba" in sys.modules and real.variant() == "scalar_rgb" == mi.variant()
assert mitsuba_version(mi) == mitsuba_version(real)
assert mi.ScalarTransform4f is real.ScalarTransform4f  # any other name is the module's
print("ok")
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_deferred_mitsuba_activates_once_on_first_use(monkeypatch):
    calls = []

    class Module:
        def variant(self):
            return "llvm_ad_rgb"

        def load_dict(self, d):
            return ("loaded", d)

    monkeypatch.setattr(variant, "activate", lambda choice: calls.append(choice) or Module())
    choice = variant.VariantChoice("llvm_ad_rgb", "test", "/nowhere/libLLVM.so")
    mi = variant.DeferredMitsuba(choice)
    assert mi.variant() == "llvm_ad_rgb" and calls == []
    assert mi.load_dict({"a": 1}) == ("loaded", {"a": 1})
    assert mi.load_dict({}) == ("loaded", {})
    assert calls == [choice]
    with pytest.raises(AttributeError):
        mi._private  # noqa: B018 — never forwarded


def _units(cases_per_scene: dict) -> list:
    scene = scenes.load("box_on_plane", 8, 8)
    units = []
    index = 0
    for name, counts in cases_per_scene.items():
        for t, n in enumerate(counts):
            cases = tuple((index + k, Case(name, f"t{t}")) for k in range(n))
            index += n
            units.append(Unit(name, scene, f"t{t}", "phong", cases, ReferenceSettings()))
    return units


def test_pool_tasks_hold_one_scenes_units_biggest_first():
    units = _units({"a": [1, 1, 1], "b": [9], "c": [2] * 16})  # 44 cases: chunks of at most 44 // 16 = 2 at 2 jobs
    tasks = run_mod._tasks(units, jobs=2)
    assert sorted(u.cases for t in tasks for u in t) == sorted(u.cases for u in units)  # every unit once
    for task in tasks:
        assert len({u.scene_name for u in task}) == 1
        assert sum(len(u.cases) for u in task) <= 2 or len(task) == 1  # a big unit is a task of its own
    sizes = [sum(len(u.cases) for u in t) for t in tasks]
    assert sizes == sorted(sizes, reverse=True) and sizes[0] == 9


def test_one_job_runs_a_scenes_units_together():
    units = _units({"a": [1], "b": [1], "c": [1]})
    mixed = [units[0], units[1], dataclasses.replace(units[2], scene_name="a"), units[2]]
    assert [u.scene_name for u in run_mod._by_scene(mixed)] == ["a", "a", "b", "c"]


WARM_UP_CHECK = """
import sys
from numba.core.dispatcher import Dispatcher
from harness import worker
from harness.plan import plan
from harness.suite import Case, Suite
from rasterizer import PassMemo, render

def signatures():
    return sum(len(v.signatures) for m in list(sys.modules.values())
               if getattr(m, "__name__", "").startswith("rasterizer")
               for v in vars(m).values() if isinstance(v, Dispatcher))

suite = Suite((Case("env_checker", "cubemap"), Case("env_checker", "spheremap"), Case("env_floor", "equirect"),
               Case("env_floor", "cubemap+shadow_map")), size=32)
units, _ = plan(suite)
for unit in units:
    worker.warm_up(unit)
    before = signatures()
    for _, case in unit.cases:
        render(unit.scene, case.technique, dict(case.params), case.shading, PassMemo(unit.scene))
    assert signatures() == before, (unit.technique, before, signatures())
print("ok")
"""


def test_warm_up_loads_every_kernel_of_the_real_render():
    """In a fresh process, the warm-up (16², sizes at their minimum, the environment map
    subsampled) leaves nothing for numba to load in the timed render of an
    environment-mapped scene."""
    done = subprocess.run([sys.executable, "-c", WARM_UP_CHECK], cwd=ROOT, capture_output=True, text=True,
                          timeout=600, env={**os.environ, "NUMBA_NUM_THREADS": "1"})
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-3000:]


class FakePool:
    """Runs submitted jobs on threads (stand-ins for the tasks) and records what was
    submitted, how many jobs were in the pool at once (`of`: the pool whose count this
    one shares) and its shutdown calls."""

    def __init__(self, workers: int, of: "FakePool | None" = None):
        import threading
        from concurrent.futures import ThreadPoolExecutor

        self.threads = ThreadPoolExecutor(workers)
        self.count = of or self
        self.lock = threading.Lock()
        self.jobs, self.outstanding, self.most, self.shutdowns = [], 0, 0, []
        self.kinds: dict = {}  # (shared) jobs out per task name
        self.beside_truth = 0  # (shared) most jobs out while a truth job was out

    def submit(self, fn, *args):
        import time

        name, count = fn.__name__, self.count
        with count.lock:
            self.jobs.append((name, args))
            count.outstanding += 1
            count.most = max(count.most, count.outstanding)
            count.kinds[name] = count.kinds.get(name, 0) + 1
            if count.kinds.get("truth_task"):
                count.beside_truth = max(count.beside_truth, count.kinds.get("unit_task", 0)
                                         + min(count.kinds["truth_task"], 2))  # 2 workers: the rest wait

        def job():
            time.sleep(0.01)
            with count.lock:
                count.outstanding -= 1
                count.kinds[name] -= 1
            return {} if name == "truth_task" else [[] for _ in args[0]]

        return self.threads.submit(job)

    def shutdown(self, wait=True, cancel_futures=False):
        self.shutdowns.append(wait)
        self.threads.shutdown(wait=wait, cancel_futures=cancel_futures)


def test_the_pool_gets_the_missing_ground_truth_first_then_the_tasks(tmp_path):
    import numpy as np

    from harness.cache import ReferenceCache
    from harness.ground_truth import ground_truth_keys

    choice = variant.VariantChoice("llvm_ad_rgb", "test", None)
    version = importlib.metadata.version("mitsuba")
    a, b = scenes.load("box_on_plane", 8, 8), scenes.load("area_light", 8, 8)
    settings = ReferenceSettings()
    units = [Unit("box_on_plane", a, f"t{i}", "phong", ((i, Case("box_on_plane", f"t{i}")),), settings)
             for i in range(6)]
    units.append(Unit("area_light", b, "t", "phong", tuple((10 + k, Case("area_light", "t")) for k in range(3)),
                      settings))
    cache = ReferenceCache(tmp_path / "cache")
    for key in ground_truth_keys(a, settings, choice.variant, version).values():  # box_on_plane: all cached
        cache.put(key, {"x": np.zeros((2, 2), np.float32)}, {})
    pool, done = FakePool(2), []
    truth_pool = FakePool(2, of=pool)
    run_mod._execute_local(units, 2, str(tmp_path / "cache"), lambda unit, results, journalled: done.append(unit),
                           choice, pool, truth_pool=truth_pool)
    truths = [args[4] for name, args in truth_pool.jobs]
    assert truths == ["oracles", "reference"]  # area_light's only, oracles first
    assert all(name == "truth_task" and args[1] is b for name, args in truth_pool.jobs)  # in workers of their own
    assert pool.jobs and all(name == "unit_task" for name, _ in pool.jobs)
    assert pool.most <= 3  # jobs + 1 at most, in both pools together
    assert pool.beside_truth <= 2  # and while ground truth renders, no more than jobs at work at once
    assert sorted(id(u) for u in done) == sorted(id(u) for u in units)  # every unit once
    # area_light's task waited for its ground truth
    area = [args[0][0].scene is b for _, args in pool.jobs]
    assert area.count(True) == 1 and truth_pool.jobs
    # the ground truth's workers were let go once it was done (without waiting), then joined
    assert truth_pool.shutdowns[0] is False and pool.shutdowns == [True]


def test_a_run_with_its_ground_truth_cached_starts_no_ground_truth_workers(tmp_path, monkeypatch):
    import numpy as np

    from harness.cache import ReferenceCache
    from harness.ground_truth import ground_truth_keys

    choice = variant.VariantChoice("llvm_ad_rgb", "test", None)
    a = scenes.load("box_on_plane", 8, 8)
    settings = ReferenceSettings()
    cache = ReferenceCache(tmp_path / "cache")
    for key in ground_truth_keys(a, settings, choice.variant, importlib.metadata.version("mitsuba")).values():
        cache.put(key, {"x": np.zeros((2, 2), np.float32)}, {})
    started = []
    monkeypatch.setattr(run_mod, "start_pool", lambda *args, **kw: started.append(args) or FakePool(2))
    units = [Unit("box_on_plane", a, f"t{i}", "phong", ((i, Case("box_on_plane", f"t{i}")),), settings)
             for i in range(3)]
    pool = FakePool(2)
    run_mod._execute_local(units, 2, str(tmp_path / "cache"), lambda unit, results, journalled: None, choice, pool)
    assert started == [] and len(pool.jobs) == 3


def test_a_unit_task_given_the_journal_writes_each_unit_there_and_returns_only_the_records(tmp_path, monkeypatch):
    """The worker journals (save_unit) what the run's process would have, and sends back
    the records without their arrays; load_unit reads the same arrays back."""
    import numpy as np

    from harness import journal as journal_mod

    a = scenes.load("box_on_plane", 8, 8)
    units = [Unit("box_on_plane", a, t, "phong", ((k, Case("box_on_plane", t)),), ReferenceSettings())
             for k, t in enumerate(("forward", "planar"))]
    arrays = {u.key: np.full((2, 2, 3), float(k), np.float32) for k, u in enumerate(units)}

    def fake_run_units(todo, cache_root, choice):
        for unit in todo:
            i = unit.cases[0][0]
            yield unit, [(i, {"technique": unit.technique}, {"image": arrays[unit.key]})]

    monkeypatch.setattr(worker, "run_units", fake_run_units)
    choice = variant.VariantChoice("llvm_ad_rgb", "test", None)
    back = worker.unit_task(units, None, choice, str(tmp_path))
    assert back == [[(0, {"technique": "forward"}, {})], [(1, {"technique": "planar"}, {})]]
    for unit in units:
        (i, record, images), = journal_mod.load_unit(tmp_path, unit)
        assert record == {"technique": unit.technique}
        np.testing.assert_array_equal(images["image"], arrays[unit.key])
    # without a journal the arrays come back as before
    assert worker.unit_task(units[:1], None, choice)[0][0][2]["image"] is arrays[units[0].key]
