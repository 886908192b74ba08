"""`penumbra run`: the default suite → results.json + index.html, cache reuse, jobs."""
from __future__ import annotations

import json

import pytest

from harness.plan import applies
from harness.run import SCENE_SWEEPS, default_suite, run
from harness.suite import Case, Suite

pytestmark = pytest.mark.mitsuba

FIELDS = {"scene", "technique", "params", "params_set", "shading", "metrics", "time_s", "passes", "reference"}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PENUMBRA_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("PENUMBRA_VARIANT", raising=False)


def test_applicability_names_what_is_missing():
    assert applies("forward", ()) is None
    assert applies("multi_light", ("point_light",)) == "the scene has none of: area_light"
    assert applies("cubemap", ("reflective_curved", "environment")) is None


def test_the_report_gets_the_metrics_band_of_each_records_light():
    """The shadow-class picture's band is harness.metrics.boundary_band of the reference
    visibility (> 0.5 lit, NaN shadowed) and the valid mask, at compare's band_px."""
    import inspect

    import numpy as np

    from harness import metrics
    from harness.compare import compare
    from harness.run import _technique_images

    rng = np.random.default_rng(3)
    visibility = rng.random((12, 10)).astype(np.float32)
    visibility[0, 0] = np.nan
    valid = rng.random((12, 10)) > 0.2
    images = {"image": np.zeros((12, 10, 3), np.float32), "shadow": rng.random((12, 10)).astype(np.float32),
              "visibility": visibility, "valid": valid}
    band_px = inspect.signature(compare).parameters["band_px"].default
    got = _technique_images(images, band_px)
    want = metrics.boundary_band(np.nan_to_num(visibility) > 0.5, band_px, valid)
    assert got.band.any() and not (got.band & ~valid).any()
    np.testing.assert_array_equal(got.band, want)
    assert _technique_images({"image": images["image"]}, band_px).band is None  # no light: no picture


def test_quick_run_on_two_library_scenes_writes_every_field_and_reuses_the_cache(penumbra, tmp_path, cache):
    first = penumbra("run", "box_on_plane", "area_light", "--quick", "--jobs", "1", "--out", tmp_path / "a", "--json")
    assert first.rc == 0, first.err
    results = json.loads((tmp_path / "a" / "results.json").read_text())
    from rasterizer import registry

    assert len(results["records"]) + len(results["skipped"]) == 2 * len(registry())
    assert {r["scene"] for r in results["records"]} == {"box_on_plane", "area_light"}
    for record in results["records"]:
        assert FIELDS <= set(record), record["technique"]
        assert record["time_s"]["total"] > 0
        assert {"noise_floor", "within_noise"} <= set(record["metrics"])
        assert {"variant", "spp", "noise_floor", "cached"} <= set(record["reference"])
        assert all(p["status"] in ("ran", "reused", "skipped") for p in record["passes"])
        assert all(p["reason"] for p in record["passes"] if p["status"] != "ran")
    assert results["skipped"] and all(s["skipped"] for s in results["skipped"])  # every skip says why
    assert {"python", "variant", "jobs", "numba_threads", "mitsuba"} <= set(results["environment"])
    html = (tmp_path / "a" / "index.html").read_text()
    assert html.count("<tr") > len(results["records"])
    second = penumbra("run", "box_on_plane", "area_light", "--quick", "--jobs", "1", "--out", tmp_path / "b", "--json")
    assert second.rc == 0
    again = json.loads((tmp_path / "b" / "results.json").read_text())
    assert all(r["reference"]["cached"] and r["reference"]["oracles_cached"] for r in again["records"])
    assert [r["metrics"] for r in again["records"]] == [r["metrics"] for r in results["records"]]


def test_quick_default_suite_lists_every_library_scene(penumbra):
    from scenes import library

    listed = penumbra("run", "--quick", "--list", "--json").json()
    suite = default_suite(quick=True)
    assert len(listed["cases"]) + len(listed["skipped"]) == len(suite.cases)
    scenes = {c["scene"] for c in listed["cases"]}
    assert {s for s in scenes if "[" not in s} == {name for name, _ in library()}
    assert {s.partition("[")[0] for s in scenes if "[" in s} == {s for s, *_ in SCENE_SWEEPS}  # the scene studies
    assert listed["size"] == 48


def test_two_jobs_give_the_same_metrics_as_one(tmp_path, cache):
    suite = Suite((Case("box_on_plane", "shadow_volume"), Case("box_on_plane", "shadow_map", {"slope_bias": 1.0}),
                   Case("area_light", "multi_light", {"samples": 4}), Case("area_light", "mirror")),
                  size=32, spp=4, seeds=2, area_samples=4)
    one = run(suite, tmp_path / "one", jobs=1)
    two = run(suite, tmp_path / "two", jobs=2)
    assert [r["metrics"] for r in one["records"]] == [r["metrics"] for r in two["records"]]
    assert [s["technique"] for s in one["skipped"]] == ["mirror"]


def test_run_mistakes_are_one_line(penumbra, tmp_path):
    from clitools import assert_user_error

    assert_user_error(penumbra("run", "--jobs", "0", "--out", tmp_path / "x"), "--jobs")
    (tmp_path / "file").write_text("x")
    assert_user_error(penumbra("run", "--out", tmp_path / "file"), "not a folder")


SMALL = dict(size=32, spp=4, seeds=2, area_samples=4)


def _small_suite():
    return Suite((Case("box_on_plane", "shadow_volume"),
                  Case("box_on_plane", "shadow_map", {"slope_bias": 1.0, "bias": 0.0}),
                  Case("box_on_plane", "shadow_map", {"slope_bias": 1.0, "bias": 0.003}),
                  Case("area_light", "forward")), **SMALL)


def test_a_sweep_unit_reuses_the_passes_its_parameter_does_not_change(tmp_path, cache):
    result = run(_small_suite(), tmp_path / "r", jobs=1)
    maps = [r for r in result["records"] if r["technique"] == "shadow_map"]
    status = [{p["name"]: p["status"] for p in r["passes"]} for r in maps]
    assert status[0]["shadow_depth"] == "ran" and status[0]["raster"] == "ran"
    assert status[1]["shadow_depth"] == "reused" and status[1]["raster"] == "reused"
    assert status[1]["shadow_lookup"] == "ran"  # the bias changes only the lookup
    # the reused record's total is its standalone cost: what ran + what it reused
    t = maps[1]["time_s"]
    assert t["total"] == pytest.approx(t["shadow_lookup"] + t["reused"] + sum(
        v for k, v in t.items() if k not in ("total", "reused", "shadow_lookup")))


def test_progress_counts_the_cases_that_run_one_record_at_a_time(tmp_path, cache):
    """The two shadow-map records are one unit (a sweep), still two progress steps; the
    mirror case does not apply: reported once through on_skipped, not counted."""
    suite = Suite(_small_suite().cases + (Case("box_on_plane", "mirror"),), **SMALL)
    steps, skipped = [], []
    run(suite, tmp_path / "p", jobs=1, progress=lambda done, total, case: steps.append((done, total, case)),
        on_skipped=skipped.append)
    assert [(d, t) for d, t, _ in steps] == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert sorted(c.technique for *_, c in steps) == ["forward", "shadow_map", "shadow_map", "shadow_volume"]
    assert {c.params.get("bias") for *_, c in steps if c.technique == "shadow_map"} == {0.0, 0.003}
    assert len(skipped) == 1 and [s["technique"] for s in skipped[0]] == ["mirror"]


def test_interrupted_run_writes_no_results_and_resume_finishes_it(tmp_path, cache):
    suite = _small_suite()
    full = run(suite, tmp_path / "full", jobs=1)
    out = tmp_path / "cut"
    calls = []

    def stop_after_first_unit(done, total, case):
        calls.append(done)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(suite, out, jobs=1, progress=stop_after_first_unit)
    assert not (out / "results.json").exists()  # absent, never half-written
    journalled = list((out / ".partial").glob("*.json"))
    assert len(journalled) == 1
    resumed = run(suite, out, jobs=1, resume=True)
    assert resumed["environment"]["resumed units"] == 1
    assert (out / "results.json").exists() and not (out / ".partial").exists()
    assert [r["metrics"] for r in resumed["records"]] == [r["metrics"] for r in full["records"]]
    assert [r["params"] for r in resumed["records"]] == [r["params"] for r in full["records"]]


def test_resume_refuses_another_suites_journal(tmp_path, cache):
    from harness.journal import ResumeError

    suite = _small_suite()
    out = tmp_path / "cut"

    def stop(done, total, case):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(suite, out, jobs=1, progress=stop)
    other = Suite(suite.cases[:2], **SMALL)
    with pytest.raises(ResumeError, match="different suite"):
        run(other, out, jobs=1, resume=True)


def test_ctrl_c_on_the_command_line_then_resume(tmp_path, cache):
    """A real SIGINT to `penumbra run --jobs 2` (spawned workers): exit 130, no
    results.json; `--resume` completes the run."""
    import os
    import signal
    import subprocess
    import sys

    suite = tmp_path / "suite.toml"
    suite.write_text('[suite]\nsize = 32\nspp = 4\nseeds = 2\narea_samples = 4\n'
                     '[[case]]\nscenes = ["box_on_plane", "area_light", "stairs", "grazing_light"]\n'
                     'techniques = ["forward", "shadow_volume"]\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "harness", "run", str(suite), "--out", str(out), "--jobs", "2"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    for line in proc.stderr:  # wait for the first finished case
        if line.startswith("[") and "/8]" in line:
            break
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert not (out / "results.json").exists()
    done = subprocess.run(cmd + ["--resume", "--json"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    results = json.loads((out / "results.json").read_text())
    assert len(results["records"]) == 8
    assert results["environment"].get("resumed units", 0) >= 1


def test_suite_file_and_scene_targets_on_the_command_line(penumbra, tmp_path, cache):
    suite = tmp_path / "s.toml"
    suite.write_text('[suite]\nsize = 32\nspp = 4\nseeds = 2\narea_samples = 4\n'
                     '[[case]]\nscenes = ["box_on_plane", "two_mirrors"]\ntechniques = ["mirror", "forward"]\n')
    listed = penumbra("run", suite, "--list", "--json")
    assert listed.rc == 0
    body = listed.json()
    assert [(c["scene"], c["technique"]) for c in body["cases"]] == [
        ("box_on_plane", "forward"), ("two_mirrors", "mirror"), ("two_mirrors", "forward")]
    assert body["skipped"][0]["technique"] == "mirror" and "mirror" in body["skipped"][0]["skipped"]
    ran = penumbra("run", suite, "--out", tmp_path / "o", "--jobs", "1", "--json")
    assert ran.rc == 0, ran.err
    assert ran.json()["records"] == 3 and ran.json()["skipped"] == 1
    scenes = penumbra("run", "box_on_plane", "--list", "--quick", "--json")
    assert scenes.rc == 0 and {c["scene"] for c in scenes.json()["cases"]} == {"box_on_plane"}


def test_sweep_command_prints_the_grid_with_its_pareto_front(penumbra, tmp_path, cache):
    r = penumbra("sweep", "box_on_plane", "--technique", "shadow_map", "--param", "bias=0,0.003",
                 "--param", "pcf=1,3", "--set", "slope_bias=1", "--size", "32", "--spp", "4", "--seeds", "2",
                 "--area-samples", "4", "--out", tmp_path / "sw", "--json")
    assert r.rc == 0, r.err
    body = r.json()
    assert [row["params"] for row in body["rows"]] == [
        {"bias": 0, "pcf": 1}, {"bias": 0, "pcf": 3}, {"bias": 0.003, "pcf": 1}, {"bias": 0.003, "pcf": 3}]
    assert body["pareto"] and set(body["pareto"]) <= {0, 1, 2, 3}
    results = json.loads((tmp_path / "sw" / "results.json").read_text())
    assert all(rec["params"]["slope_bias"] == 1.0 for rec in results["records"])
    assert (tmp_path / "sw" / "index.html").exists()


def test_sweep_mistakes_are_one_line(penumbra, tmp_path):
    from clitools import assert_user_error

    assert_user_error(penumbra("sweep", "box_on_plane", "--technique", "nope", "--param", "x=1"), "nope")
    assert_user_error(penumbra("sweep", "box_on_plane", "--technique", "shadow_map"), "--param")
    assert_user_error(penumbra("sweep", "box_on_plane", "--technique", "shadow_map", "--param", "biass=1,2"),
                      "biass")
    assert_user_error(penumbra("sweep", "box_on_plane", "--technique", "shadow_map", "--param", "bias=1:2"),
                      "start:stop:num")
    assert_user_error(penumbra("sweep", "box_on_plane", "--technique", "shadow_map", "--param", "pcf=1,x"), "pcf")
    assert_user_error(penumbra("sweep", "box_on_plane", "--technique", "shadow_map", "--param", "bias=0,0.01",
                               "--set", "bias=0.5", "--out", tmp_path / "out"), "--set bias", "--param bias")
    assert not (tmp_path / "out").exists()


def test_resume_without_a_partial_run_says_so_and_runs_everything(penumbra, tmp_path, cache):
    out = tmp_path / "fresh"
    r = penumbra("run", "box_on_plane", "--quick", "--resume", "--out", out, "--json", "--jobs", 1)
    assert r.rc == 0, r.err
    assert "--resume" in r.err and "holds no partial run" in r.err and "finished run" not in r.err
    assert r.json()["records"] > 0
    again = penumbra("run", "box_on_plane", "--quick", "--resume", "--out", out, "--json", "--jobs", 1)
    assert again.rc == 0 and "its results.json is a finished run" in again.err


def test_sweep_table_prints_four_significant_digits(penumbra, tmp_path, cache):
    r = penumbra("sweep", "box_on_plane", "--technique", "shadow_map", "--param", "bias=0.001:0.01:3:log",
                 "--size", "32", "--spp", "4", "--seeds", "2", "--area-samples", "4", "--out", tmp_path / "sw")
    assert r.rc == 0, r.err
    rows = r.out.splitlines()[1:4]
    assert [row.split()[0] for row in rows] == ["0.001", "0.003162", "0.01"]
    for row in rows:  # every metric cell: at most 4 significant digits
        for cell in row.split()[1:-1]:
            if cell[0].isdigit():
                assert len(cell.replace(".", "").lstrip("0").split("e")[0]) <= 4, row


# --- a scene is its name -------------------------------------------------------------


def _two_rooms_suite(tmp_path, name_a, name_b, box_b):
    from scenefiles import write_scene

    a = write_scene(tmp_path / "a" / "scene.toml", name_a)
    b = write_scene(tmp_path / "b" / "scene.toml", name_b, box=box_b)
    return a, b, Suite((Case(str(a), "forward"), Case(str(b), "forward"), Case(str(a), "mirror"),
                        Case(str(b), "mirror")), size=8, spp=2, seeds=2, area_samples=1)


def test_two_scene_files_with_one_stem_are_two_scenes_in_results_and_report(tmp_path, cache):
    _, _, suite = _two_rooms_suite(tmp_path, "room_a", "room_b", 2.0)
    result = run(suite, tmp_path / "out", jobs=1)
    assert [r["scene"] for r in result["records"]] == ["room_a", "room_b"]
    assert [s["scene"] for s in result["skipped"]] == ["room_a", "room_b"]
    on_disk = json.loads((tmp_path / "out" / "results.json").read_text())
    assert [r["scene"] for r in on_disk["records"]] == ["room_a", "room_b"]
    assert on_disk["records"][0]["metrics"] != on_disk["records"][1]["metrics"]  # two scenes, not one twice
    html = (tmp_path / "out" / "index.html").read_text()
    assert "room_a" in html and "room_b" in html


def test_two_different_scenes_with_one_name_stop_the_run_before_anything_is_written(tmp_path, cache):
    from harness.suite import SuiteError

    a, b, suite = _two_rooms_suite(tmp_path, "room", "room", 2.0)
    out = tmp_path / "out"
    with pytest.raises(SuiteError) as info:
        run(suite, out, jobs=1)
    assert str(a) in str(info.value) and str(b) in str(info.value)
    assert not out.exists()


def test_a_tuned_bias_is_tune_bias_choice_searched_once_then_cached(tmp_path, cache):
    """params = { bias = "tuned" }: the record's bias is what tune_bias chooses on the
    scene at the suite's size against its oracles (the others held at theirs), its
    params_set keeps "tuned", a `tune` pass says it ran; a second run reads the choice
    back from the cache (pass "reused") and gets the same record params."""
    from harness.cache import ReferenceCache
    from harness.reference import ReferenceSettings, oracles
    from harness.tune import tune_bias
    from harness.variant import DeferredMitsuba, choose_variant
    from scenes import load

    suite = Suite((Case("torus_self_shadow", "shadow_map", {"bias": "tuned", "pcf": 3}),), **SMALL)
    first = run(suite, tmp_path / "a", jobs=1)["records"][0]
    assert first["params_set"] == {"bias": "tuned", "pcf": 3} and isinstance(first["params"]["bias"], float)
    assert first["tuned"]["params"] == ["bias"] and not first["tuned"]["cached"]
    assert first["passes"][0]["name"] == "tune" and first["passes"][0]["status"] == "ran"
    scene = load("torus_self_shadow", width=SMALL["size"], height=SMALL["size"])
    settings = ReferenceSettings(spp=SMALL["spp"], seeds=SMALL["seeds"], area_samples=SMALL["area_samples"])
    orc = oracles(DeferredMitsuba(choose_variant()), scene, settings, ReferenceCache(tmp_path / "cache"))
    assert orc.cached  # the run's oracles
    want = tune_bias(scene, orc, base={"pcf": 3, "slope_bias": 0.0, "normal_offset": 0.0})["chosen"]
    assert first["params"]["bias"] == want["bias"] and first["params"]["slope_bias"] == 0.0
    again = run(suite, tmp_path / "b", jobs=1)["records"][0]
    assert again["tuned"]["cached"] and again["passes"][0]["status"] == "reused"
    assert again["params"] == first["params"] and again["metrics"] == first["metrics"]


def test_the_report_reads_each_scenes_arrays_from_the_journal_one_scene_at_a_time(tmp_path):
    """The main process keeps no record's arrays: JournalImages reads a scene's from the
    journal when its section asks, equal to what the unit journalled, and lets the
    previous scene's go."""
    import gc
    import weakref

    import numpy as np

    import scenes
    from harness.journal import save_unit
    from harness.plan import Unit
    from harness.reference import ReferenceSettings
    from harness.run import JournalImages

    rng = np.random.default_rng(3)
    finished, arrays = {}, {}
    for n, name in enumerate(("box_on_plane", "stairs")):
        case = Case(name, "forward")
        unit = Unit(name, scenes.load(name, width=8, height=8), "forward", "phong", ((n, case),), ReferenceSettings())
        images = {"reference": rng.random((8, 8, 3), dtype=np.float32), "image": rng.random((8, 8, 3), dtype=np.float32),
                  "flip": rng.random((8, 8), dtype=np.float32)}
        record = {"scene": name, "technique": "forward", "params": {}, "shading": "phong"}
        save_unit(tmp_path, unit, [(n, record, images)])
        finished[n], arrays[name] = (record, unit), images
    lazy = JournalImages(tmp_path, finished, 2.0)
    assert list(lazy) == ["box_on_plane", "stairs"] and len(lazy) == 2
    first = lazy["box_on_plane"]
    assert np.array_equal(first.reference, arrays["box_on_plane"]["reference"])
    (tech,) = first.techniques.values()
    assert np.array_equal(tech.image, arrays["box_on_plane"]["image"]) and np.array_equal(tech.flip,
                                                                                           arrays["box_on_plane"]["flip"])
    assert lazy["box_on_plane"] is first                      # the scene being written is kept
    gone = weakref.ref(first)
    del first, tech
    assert lazy["stairs"] is not None and lazy.get("none") is None
    gc.collect()
    assert gone() is None                                     # and let go once the next is read
