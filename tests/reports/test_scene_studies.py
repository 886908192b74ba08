"""Studies and sweeps over scene parameters: records of scene variants (scene_base,
scene_params) plotted against a scene value, in the report's studies and sections."""
from __future__ import annotations

import math

import pytest

from reports import write_report
from reports.plots import DEFAULT_STUDIES, angle_from_up_deg, study_panels, study_series
from reports.records import metric_value

PATH = "objects.ball.rings&objects.ball.segments"


def _variant(base, path, value, technique, shading="phong", params=None, metrics=None, ref=None, by_object=None,
             work=None):
    scene = f"{base}[{path}={value}]"
    return {"scene": scene, "scene_base": base, "scene_params": {path: value}, "technique": technique,
            "params": dict(params or {}), "shading": shading, "metrics": dict(metrics or {}),
            "relmse_by_object": dict(by_object or {}), "time_s": {"total": 0.01}, "work": dict(work or {}),
            "passes": [], "reference": {"key": ref or f"ref-{scene}", "spp": 64,
                                        "integrator": {"max_depth": 2}}}


def _shading_records():
    out = []
    for rings in (6, 12, 24):
        for k, shading in enumerate(("flat", "gouraud", "phong")):
            err = (0.5, 0.3, 0.01)[k] / rings
            out.append(_variant("ball_scene", PATH, rings, "forward", shading, metrics={"relmse": 2 * err},
                                by_object={"ball": err}, work={"triangles": 2 * rings * rings}))
    return out


def test_one_objects_relmse_is_a_metric_by_name():
    rec = _shading_records()[0]
    assert metric_value(rec, "relmse_by_object.ball") == pytest.approx(0.5 / 6)
    assert metric_value(rec, "relmse_by_object.floor") is None


def test_a_scene_parameter_is_a_study_axis_with_a_series_per_shading_mode():
    study = next(s for s in DEFAULT_STUDIES if s.key == "shading")
    panels = study_panels(_shading_records(), study)
    assert [p.title for p, _ in panels] == ["on the ball", "on the ball vs triangles", "whole image", "time"]
    series = panels[0][1]
    assert sorted(s.shading for s in series) == ["flat", "gouraud", "phong"]
    assert all(s.xs == [6, 12, 24] for s in series)


def test_a_direction_vector_is_drawn_as_its_angle_from_the_normal():
    assert angle_from_up_deg([0, -1, 0]) == pytest.approx(0.0)
    assert angle_from_up_deg([-0.93, -0.139, -0.34]) == pytest.approx(82.0, abs=0.05)
    recs = []
    for angle in (30, 60, 86):
        y = -1 / math.tan(math.radians(angle))
        for kind in ("bias", "slope_bias"):
            recs.append(_variant("sunny", "lights.sun.direction", [1.0, y, 0.0], "shadow_map",
                                 params={kind: 0.5}, metrics={"acne_mae": angle / 1000}))
    series = study_series(recs, ("shadow_map",), "lights.sun.direction", x_of=angle_from_up_deg)
    assert len(series) == 2  # one per bias kind
    assert [round(x) for x in series[0].xs] == [30, 60, 86]


def test_variant_sections_link_the_scene_study_and_draw_no_pareto_plots_of_their_own(tmp_path):
    recs = _shading_records() + [{**_shading_records()[0], "scene": "ball_scene", "scene_base": None,
                                  "scene_params": None, "reference": {"key": "ref-base", "spp": 64}}]
    html = write_report(tmp_path, recs).read_text(encoding="utf-8")
    studies = html[html.index('<h2 id="studies">'):html.index('<h2 id="scene-')]
    assert 'id="study-shading-ball_scene"' in studies
    assert "one per scene variant (3)" in studies and "NOT one reference" not in studies
    sections = html.split('<h2 id="scene-')[1:]
    variant = next(s for s in sections if s.startswith("ball_scene_objects"))
    assert '<a href="#study-shading-ball_scene">' in variant and "<svg" not in variant


def test_a_scene_parameter_no_study_plots_gets_a_sweep_figure(tmp_path):
    recs = [_variant("room", "camera.fov_y", fov, "forward", metrics={"relmse": fov / 100}) for fov in (30, 45, 60)]
    html = write_report(tmp_path, recs).read_text(encoding="utf-8")
    studies = html[html.index('<h2 id="studies">'):html.index('<h2 id="scene-')]
    assert "Scene sweep over camera.fov_y" in studies and "room (its variants)" in studies
    assert studies.count("<svg") == 1
