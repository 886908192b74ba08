"""`penumbra run`: the default suite → results.json + index.html, cache reuse, jobs."""
from __future__ import annotations

import json

import pytest

from harness.run import Case, Suite, applies, default_suite, run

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


def test_quick_default_suite_writes_results_and_report_and_reuses_the_cache(penumbra, tmp_path, cache):
    first = penumbra("run", "--quick", "--jobs", "1", "--out", tmp_path / "a", "--json")
    assert first.rc == 0, first.err
    results = json.loads((tmp_path / "a" / "results.json").read_text())
    suite = default_suite(quick=True)
    assert len(results["records"]) + len(results["skipped"]) == len(suite.cases)
    for record in results["records"]:
        assert FIELDS <= set(record), record["technique"]
        assert record["time_s"]["total"] > 0
    assert all(s["skipped"] for s in results["skipped"])  # every skip says why
    assert {"python", "variant", "jobs"} <= set(results["environment"])
    html = (tmp_path / "a" / "index.html").read_text()
    assert html.count("<tr") > len(results["records"])
    second = penumbra("run", "--quick", "--jobs", "1", "--out", tmp_path / "b", "--json")
    assert second.rc == 0
    again = json.loads((tmp_path / "b" / "results.json").read_text())
    assert all(r["reference"]["cached"] and r["reference"]["oracles_cached"] for r in again["records"])
    assert [r["metrics"] for r in again["records"]] == [r["metrics"] for r in results["records"]]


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
