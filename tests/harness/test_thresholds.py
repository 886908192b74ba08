"""The shipped thresholds.toml and the gate's resolution, on a part of the default suite
at the suite's own settings: the current techniques meet it; a 0.5 % acne or leak
regression of an exact technique, twice the error of an approximate one, and a real
regression (a shadow-map bias set back to 0, a z-pass stencil count with the eye inside a
shadow volume) fail it, naming the metric; a noise-sized change (the same technique
against another realization of the reference's noise, a pixel more of acne) passes."""
from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from pathlib import Path

import pytest

from harness.check import evaluate, exit_code, parse_thresholds
from harness.run import default_suite, run
from harness.suite import Case

pytestmark = pytest.mark.mitsuba

ROOT = Path(__file__).resolve().parents[2]
PART = {("box_on_plane", "shadow_map"), ("box_on_plane", "shadow_volume"), ("eye_in_shadow", "shadow_volume"),
        ("stairs", "shadow_map"), ("stairs", "shadow_volume"), ("area_light", "pcss")}
EXACT = "shadow_volume"  # 0 acne, 0 leak against the noise-free hard-shadow oracle
PIXELS = 5  # the handful of pixels scripts/make_thresholds.py allows an exact technique


def _part_of_default_suite():
    full = default_suite()
    cases = tuple(c for c in full.cases if (c.scene, c.technique) in PART and not c.scene_params)
    return dataclasses.replace(full, cases=cases)


def _shipped_thresholds_for_part():
    """The shipped per-record thresholds of those (scene, technique) pairs (the
    all-scene means are over the whole suite, so they are left out here)."""
    data = tomllib.loads((ROOT / "thresholds.toml").read_text())
    mine = [t for t in data["threshold"] if (t["scene"], t["technique"]) in PART]
    assert mine and all("max" in t for t in mine)
    return parse_thresholds({"threshold": mine}, "thresholds.toml")


def _failed(verdicts) -> set:
    return {(v["scene"], v["technique"], v["metric"]) for v in verdicts if v["status"] == "fail"}


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def good(tmp_path_factory, cache):
    """The part of the default suite, run on a cache of its own (kept for the module)."""
    out = tmp_path_factory.mktemp("good")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PENUMBRA_CACHE", str(cache))
        suite = _part_of_default_suite()
        yield suite, run(suite, out, jobs=1)


def test_the_current_techniques_meet_the_shipped_thresholds(good):
    suite, result = good
    assert len(result["records"]) == len(suite.cases) >= 9
    verdicts = evaluate(result["records"], _shipped_thresholds_for_part())
    assert verdicts and exit_code(verdicts) == 0, [v for v in verdicts if v["status"] == "fail"]


def _exact_records(records):
    found = [(i, r) for i, r in enumerate(records) if r["technique"] == EXACT and "acne_rate" in r["metrics"]]
    assert found and all(r["metrics"]["acne_rate"] == 0 and r["metrics"]["leak_rate"] == 0 for _, r in found)
    return found


@pytest.mark.parametrize("metric", ["acne_rate", "leak_rate"])
def test_a_half_percent_regression_of_an_exact_technique_fails(good, metric):
    """0.5 % more acne (or leak) on each of the exact technique's records: every record
    with enough counted pixels for 0.5 % to be more than the handful fails by name."""
    _, result = good
    records = copy.deepcopy(result["records"])
    exact = _exact_records(records)
    for _, r in exact:
        r["metrics"][metric] += 0.005
    verdicts = evaluate(records, _shipped_thresholds_for_part())
    assert exit_code(verdicts) == 1
    resolvable = [r for _, r in exact if 0.005 * r["counts"][metric] > PIXELS]
    assert resolvable  # the part holds scenes where 0.5 % is more than a handful of pixels
    assert {(r["scene"], EXACT, metric) for r in resolvable} <= _failed(verdicts)


@pytest.mark.parametrize("scene, technique, metric", [
    ("area_light", "pcss", "penumbra_rmse"), ("area_light", "pcss", "relmse"),
    ("box_on_plane", "shadow_map", "acne_mae"),  # the PCF records' partial darkening
    ("stairs", "shadow_map", "edge_error"), ("stairs", "shadow_map", "relmse")])
def test_twice_the_error_of_an_approximate_technique_fails(good, scene, technique, metric):
    _, result = good
    records = copy.deepcopy(result["records"])
    ours = [r for r in records if (r["scene"], r["technique"]) == (scene, technique) and r["metrics"].get(metric)]
    # doubled, a value adds itself: more than the gate's handful of pixels (PIXELS) where
    # value × counted pixels exceeds it (a PCF kernel at receiver-plane depths leaves
    # ~1e-6 acne_mae, a fraction of one pixel: doubling it is no regression the gate sees)
    hit = [r for r in ours if r["metrics"][metric] * r["counts"].get(metric, math.inf) > PIXELS]
    assert hit
    for r in ours:
        r["metrics"][metric] *= 2
    verdicts = evaluate(records, _shipped_thresholds_for_part())
    assert exit_code(verdicts) == 1
    failed = [v for v in verdicts if v["status"] == "fail"]
    assert {(v["scene"], v["technique"], v["metric"]) for v in failed} == {(scene, technique, metric)}
    assert len(failed) == len(hit)  # every doubled record, nothing else


def test_a_pixel_more_of_acne_on_an_exact_technique_passes(good):
    _, result = good
    records = copy.deepcopy(result["records"])
    for _, r in _exact_records(records):
        r["metrics"]["acne_rate"] += 1 / r["counts"]["acne_rate"]
    assert exit_code(evaluate(records, _shipped_thresholds_for_part())) == 0


def test_another_realization_of_the_reference_noise_passes(good, cache, tmp_path):
    """The soft-shadow records against a reference and oracle with other seeds (5: none
    of those the shipped limits were derived from): their values move by the noise,
    the gate holds."""
    suite, result = good
    noisy = tuple(c for c in suite.cases if c.scene == "area_light")
    reseeded = dataclasses.replace(suite, cases=noisy, reference_seed=5)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PENUMBRA_CACHE", str(cache))
        again = run(reseeded, tmp_path / "reseeded", jobs=1)["records"]
    before = [r for r in result["records"] if r["scene"] == "area_light"]
    assert [r["reference"]["seed"] for r in again] == [5] * len(before) and not again[0]["reference"]["cached"]
    assert any(a["metrics"]["relmse"] != b["metrics"]["relmse"] for a, b in zip(again, before))  # it moved
    records = [r for r in result["records"] if r["scene"] != "area_light"] + again
    verdicts = evaluate(records, _shipped_thresholds_for_part())
    assert exit_code(verdicts) == 0, [v for v in verdicts if v["status"] == "fail"]


@pytest.mark.parametrize("scene, technique, broken, metric", [
    ("stairs", "shadow_map", {}, "acne_rate"),  # the tuned bias set back to 0
    ("box_on_plane", "shadow_map", {"normal_offset": 0.0, "bias": 0.0}, "acne_rate"),
    ("eye_in_shadow", "shadow_volume", {"mode": "zpass"}, "leak_rate"),  # z-pass with the eye in shadow
])
def test_a_broken_parameter_fails_the_check(good, cache, tmp_path, scene, technique, broken, metric):
    suite, result = good
    index = next(i for i, c in enumerate(suite.cases) if (c.scene, c.technique) == (scene, technique))
    case = suite.cases[index]
    params = {k: v for k, v in case.params.items() if k not in ("bias", "normal_offset", "slope_bias")} | broken
    broken_suite = dataclasses.replace(suite, cases=(Case(scene, technique, params, case.shading),))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PENUMBRA_CACHE", str(cache))
        record = run(broken_suite, tmp_path / "broken", jobs=1)["records"][0]
    assert record["reference"]["cached"]  # the same ground truth as the good run
    records = list(result["records"])
    records[index] = record  # the same suite with that one parameter broken
    verdicts = evaluate(records, _shipped_thresholds_for_part())
    assert exit_code(verdicts) == 1
    assert (scene, technique, metric) in _failed(verdicts)
