"""reports and the records' work counters (issue 14): the error-vs-fragments-shaded
Pareto plot beside error-vs-time, drawn only from records that carry `work`; its front
taken on the counter, not on time; the counters in the records tables and the cards.
Hand-made record dicts only (no rendering)."""
from __future__ import annotations

import re

import numpy as np
import pytest

from reports import SceneImages, TechniqueImages, error_vs_cost, error_vs_time, record_key, write_report
from reports.plots import cost_front
from reports.records import TIME_MS, cost_label, cost_value, count_text, has_work, work_value
from reports.rows import record_row, work_text, work_title


def _work(shaded, draws=1, taps=0, stencil=0, **more):
    work = {"triangles": 12, "draws": draws, "fragments_rasterized": 2 * shaded, "depth_tests": 2 * shaded,
            "stencil_ops": stencil, "fragments_passed": shaded + 7, "fragments_shaded": shaded,
            "texture_taps": taps, "passes": 4}
    work.update(more)
    return work


def _rec(name, technique, relmse, time_s, work=None, scene="s"):
    r = {"scene": scene, "technique": technique, "id": name, "params": {}, "params_set": {"name": name},
         "metrics": {"relmse": relmse, "within_noise": {}},
         "time_s": {"raster": time_s / 2, "total": time_s},
         "passes": [{"name": "raster", "status": "ran", "reason": ""}]}
    if work is not None:
        r["work"] = work
    return r


def _four():
    """Four records whose Pareto fronts on time and on fragments shaded differ:
    time front A, B, C (D is slower and worse than C); fragments front B, D, C (A shades
    the most fragments and is the worst)."""
    return [_rec("A", "t1", 0.4, 0.001, _work(4000)),
            _rec("B", "t2", 0.3, 0.002, _work(1000)),
            _rec("C", "t3", 0.1, 0.003, _work(3000)),
            _rec("D", "t4", 0.2, 0.004, _work(2000))]


def _texts(svg: str) -> list[str]:
    """The text elements of an SVG (svg.fonttype none keeps text as text)."""
    return re.findall(r"<text[^>]*>([^<]*)</text>", svg)


# ----------------------------------------------------------------------------- records helpers


def test_cost_values_and_labels():
    r = _rec("A", "t", 0.1, 0.25, _work(1530, taps=64))
    assert cost_value(r, TIME_MS) == pytest.approx(250.0)
    assert cost_value(r, "fragments_shaded") == 1530.0
    assert cost_value(r, "texture_taps") == 64.0
    assert cost_value(r, "no_such_counter") is None
    old = _rec("old", "t", 0.1, 0.25)
    assert cost_value(old, "fragments_shaded") is None and cost_value(old, TIME_MS) == pytest.approx(250.0)
    assert work_value({"work": "garbage"}, "draws") is None
    assert has_work(r) and not has_work(old) and not has_work({"work": {}})
    assert cost_label(TIME_MS) == "time (ms)" and cost_label("fragments_shaded") == "fragments shaded"


@pytest.mark.parametrize("value, text", [(0, "0"), (1, "1"), (950, "950"), (999, "999"), (1000, "1 k"),
                                         (1530, "1.53 k"), (64_000, "64 k"), (999_999, "1 M"),
                                         (1_200_000, "1.2 M"), (4.5e9, "4.5 G"), (None, "—")])
def test_count_text(value, text):
    assert count_text(value) == text


# ----------------------------------------------------------------------------- the plot


def test_pareto_front_on_the_fragments_axis_is_not_the_time_front():
    recs = _four()
    names = lambda idx: {recs[i]["id"] for i in idx}  # noqa: E731
    assert names(cost_front(recs, "relmse", TIME_MS)) == {"A", "B", "C"}
    assert names(cost_front(recs, "relmse", "fragments_shaded")) == {"B", "D", "C"}
    assert [recs[i]["id"] for i in cost_front(recs, "relmse", "fragments_shaded")] == ["B", "D", "C"]
    # the plot rings and labels the same front: annotations are written only next to front points
    note = lambda r: f"front-{r['id']}"  # noqa: E731
    frags = _texts(error_vs_cost(recs, "relmse", "fragments_shaded", annotate=note))
    assert {t for t in frags if t.startswith("front-")} == {"front-B", "front-C", "front-D"}
    assert "fragments shaded" in frags and "time (ms)" not in frags
    times = _texts(error_vs_cost(recs, "relmse", TIME_MS, annotate=note))
    assert {t for t in times if t.startswith("front-")} == {"front-A", "front-B", "front-C"}
    assert "time (ms)" in times
    # the old name is error vs time
    assert error_vs_time(recs, "relmse", annotate=note) == error_vs_cost(recs, "relmse", TIME_MS, annotate=note)


def test_work_plot_needs_records_with_work():
    recs = _four()
    old = [{k: v for k, v in r.items() if k != "work"} for r in recs]
    assert error_vs_cost(old, "relmse", "fragments_shaded") is None
    assert error_vs_cost(old, "relmse", TIME_MS) is not None
    # a mix: only the records with the counter are drawn (and can be on the front)
    mixed = old[:2] + recs[2:]
    assert [mixed[i]["id"] for i in cost_front(mixed, "relmse", "fragments_shaded")] == ["D", "C"]
    svg = error_vs_cost(mixed, "relmse", "fragments_shaded", annotate=lambda r: f"front-{r['id']}")
    assert svg is not None and {t for t in _texts(svg) if t.startswith("front-")} == {"front-C", "front-D"}


def test_work_axis_is_logarithmic_over_a_wide_range():
    recs = [_rec(f"r{i}", "t", 0.1 / i, 0.001 * i, _work(10 ** (i + 2))) for i in range(1, 5)]
    ticks = _texts(error_vs_cost(recs, "relmse", "fragments_shaded"))
    assert {"1000", "10000", "100000"} <= set(ticks)   # decades: a log axis
    narrow = [_rec(f"r{i}", "t", 0.1 / i, 0.001 * i, _work(1000 + 100 * i)) for i in range(1, 5)]
    assert "0" in _texts(error_vs_cost(narrow, "relmse", "fragments_shaded"))   # a linear count axis from 0


# ----------------------------------------------------------------------------- rows


def test_rows_show_the_counters():
    r = _rec("A", "t", 0.1, 0.25, _work(1_200_000, draws=3, taps=64_000))
    assert work_text(r) == "1.2 M frags shaded, 3 draws, 64 k taps"
    assert work_text(_rec("B", "t", 0.1, 0.2, _work(1530, draws=1, taps=1, stencil=3742))) == \
        "1.53 k frags shaded, 1 draw, 1 tap, 3.74 k stencil ops"
    row = record_row(r, record_key(r), ["relmse"], [], "a")
    assert row["work"] == "1.2 M frags shaded, 3 draws, 64 k taps"
    assert "fragments_shaded: 1200000" in row["work_title"] and "texture_taps: 64000" in row["work_title"]
    assert "passes: 4" in work_title(r)
    old = record_row(_rec("old", "t", 0.1, 0.25), "old", ["relmse"], [], "o")
    assert old["work"] == "—" and old["work_title"] == ""


# ----------------------------------------------------------------------------- the report


def _report(tmp_path, records, images: bool = False) -> str:
    scenes = None
    if images:
        rng = np.random.default_rng(3)
        ref = rng.random((8, 8, 3), dtype=np.float32)
        scenes = {"s": SceneImages(reference=ref, techniques={
            record_key(r): TechniqueImages(image=ref * 0.9) for r in records})}
    return write_report(tmp_path, records, scenes).read_text(encoding="utf-8")


def test_report_shows_the_work_plot_and_column_with_work(tmp_path):
    html = _report(tmp_path, _four(), images=True)
    assert html.count("<svg") == 2                 # relmse vs time and vs fragments shaded
    assert "s: relmse vs time" in html and "s: relmse vs fragments shaded" in html
    assert "<th class=\"text\">work</th>" in html
    assert "4 k frags shaded, 1 draw, 0 taps" in html
    assert 'title="triangles: 12; draws: 1;' in html
    # the card's detail lists every counter
    assert "work: 12 tris, 1 draw, 8 k frags rasterized, 8 k depth tests, 4.01 k frags passed, " \
           "4 k frags shaded, 0 taps, 4 passes" in html


def test_report_without_work_has_no_work_plot_or_column(tmp_path):
    old = [{k: v for k, v in r.items() if k != "work"} for r in _four()]
    html = _report(tmp_path, old, images=True)
    assert html.count("<svg") == 1
    assert "vs fragments shaded" not in html and "<th class=\"text\">work</th>" not in html
    assert "frags shaded" not in html and "work:" not in html
