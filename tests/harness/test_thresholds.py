"""The shipped thresholds.toml: the current techniques meet it, and a real regression
(a shadow-map bias set back to 0, a stencil count that is wrong with the eye inside a
shadow volume) breaks it — on a part of the default suite, at the suite's own settings."""
from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from harness.check import evaluate, exit_code, parse_thresholds
from harness.run import default_suite, run
from harness.suite import Case

pytestmark = pytest.mark.mitsuba

ROOT = Path(__file__).resolve().parents[2]
PART = {("box_on_plane", "shadow_map"), ("box_on_plane", "shadow_volume"), ("eye_in_shadow", "shadow_volume"),
        ("stairs", "shadow_map")}


def _part_of_default_suite():
    full = default_suite()
    cases = tuple(c for c in full.cases if (c.scene, c.technique) in PART)
    return dataclasses.replace(full, cases=cases)


def _shipped_thresholds_for_part():
    """The shipped per-record thresholds of those (scene, technique) pairs (the
    all-scene means are over the whole suite, so they are left out here)."""
    data = tomllib.loads((ROOT / "thresholds.toml").read_text())
    mine = [t for t in data["threshold"] if (t["scene"], t["technique"]) in PART]
    assert mine and all("max" in t for t in mine)
    return parse_thresholds({"threshold": mine}, "thresholds.toml")


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """The part of the default suite, run on a cache of its own (kept for the module)."""
    out = tmp_path_factory.mktemp("good")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PENUMBRA_CACHE", str(tmp_path_factory.mktemp("cache")))
        suite = _part_of_default_suite()
        yield suite, run(suite, out, jobs=1)


def test_the_current_techniques_meet_the_shipped_thresholds(good):
    suite, result = good
    assert len(result["records"]) == len(suite.cases) >= 6
    verdicts = evaluate(result["records"], _shipped_thresholds_for_part())
    assert verdicts and exit_code(verdicts) == 0, [v for v in verdicts if v["status"] == "fail"]


@pytest.mark.parametrize("scene, technique, broken, metric", [
    ("stairs", "shadow_map", {}, "acne_rate"),  # the tuned bias set back to 0
    ("box_on_plane", "shadow_map", {"normal_offset": 0.0, "bias": 0.0}, "acne_rate"),
    ("eye_in_shadow", "shadow_volume", {"mode": "zpass"}, "leak_rate"),  # z-pass with the eye in shadow
])
def test_a_broken_parameter_fails_the_check(good, tmp_path, scene, technique, broken, metric):
    suite, result = good
    index = next(i for i, c in enumerate(suite.cases) if (c.scene, c.technique) == (scene, technique))
    case = suite.cases[index]
    params = {k: v for k, v in case.params.items() if k not in ("bias", "normal_offset", "slope_bias")} | broken
    broken_suite = dataclasses.replace(suite, cases=(Case(scene, technique, params, case.shading),))
    record = run(broken_suite, tmp_path / "broken", jobs=1)["records"][0]
    assert record["reference"]["cached"]  # the same ground truth as the good run
    records = list(result["records"])
    records[index] = record  # the same suite with that one parameter broken
    verdicts = evaluate(records, _shipped_thresholds_for_part())
    assert exit_code(verdicts) == 1
    failed = {(v["scene"], v["technique"], v["metric"]) for v in verdicts if v["status"] == "fail"}
    assert (scene, technique, metric) in failed, failed
