"""Scene-parameter sweeps: suite files' [case.scene_grid], `penumbra sweep
--scene-param`, and what the planner and records make of them."""
from __future__ import annotations

import json

import pytest

from harness.plan import plan
from harness.reference import ReferenceSettings, reference_key, scene_payload
from harness.run import SCENE_SWEEPS, default_suite
from harness.suite import Case, Suite, SuiteError, case_key, load_suite


def _suite(tmp_path, text: str):
    path = tmp_path / "suite.toml"
    path.write_text(text)
    return load_suite(path)


def test_a_scene_grid_expands_in_product_with_the_technique_grid(tmp_path):
    suite = _suite(tmp_path, """
[[case]]
scenes = ["area_light"]
techniques = ["pcss"]
[case.grid]
blocker_samples = [8, 16]
[case.scene_grid]
"lights.panel.u.0&lights.panel.v.2" = [0.5, 1.0]
objects.plate_mid.translate = [[1.5, 1.0, 0.2], [1.5, 2.0, 0.2]]
""")
    got = [(c.scene_params, c.params["blocker_samples"]) for c in suite.cases]
    assert len(got) == 8 and len(set(got)) == 8
    assert {c.scene_params for c in suite.cases} == {
        (("lights.panel.u.0&lights.panel.v.2", u), ("objects.plate_mid.translate", t))
        for u in (0.5, 1.0) for t in ((1.5, 1.0, 0.2), (1.5, 2.0, 0.2))}


def test_a_range_table_gives_a_scene_axis(tmp_path):
    suite = _suite(tmp_path, """
[[case]]
scenes = ["specular_ball"]
techniques = ["forward"]
[case.scene_grid]
"objects.ball.rings" = { start = 4, stop = 16, num = 3 }
""")
    assert [c.scene_params for c in suite.cases] == [(("objects.ball.rings", v),) for v in (4, 10, 16)]


@pytest.mark.parametrize("grid, mentions", [
    ('"objects.bal.rings" = [8]', ("case[0].scene_grid", "no object named 'bal'")),
    ('"objects.ball.rings" = [1]', ("case[0].scene_grid", "objects[1].rings", ">= 2")),
    ('"objects.ball.rings" = ["many"]', ("case[0].scene_grid.objects.ball.rings[0]", "number")),
    ('"objects..rings" = [8]', ("dotted key path",)),
    ('"objects.ball.rings" = []', ("empty list",)),
    ('"lights.key.position" = [3]', ("lights[0].position is a vector of 3",)),
])
def test_a_bad_scene_grid_is_one_line_naming_the_case(tmp_path, grid, mentions):
    with pytest.raises(SuiteError) as exc:
        _suite(tmp_path, f'[[case]]\nscenes = ["specular_ball"]\ntechniques = ["forward"]\n[case.scene_grid]\n{grid}\n')
    text = str(exc.value)
    assert "\n" not in text
    for m in mentions:
        assert m in text, text


def test_variants_are_distinct_scenes_with_distinct_references():
    cases = tuple(Case("area_light", "pcss", {}, "phong", (("lights.panel.u.0&lights.panel.v.2", side),))
                  for side in (0.5, 1.5, 3.0))
    suite = Suite(cases + (Case("area_light", "pcss"),), size=16)
    units, skips = plan(suite)
    assert not skips and len(units) == 4
    names = [u.scene_name for u in units]
    assert len(set(names)) == 4 and "area_light[lights.panel.u.0&lights.panel.v.2=3]" in names
    settings = ReferenceSettings()
    keys = {u.scene_name: reference_key(u.scene, settings, "scalar_rgb", "3") for u in units}
    # 1.5 is the file's own side: that variant is the file's scene content, with its reference
    assert keys["area_light[lights.panel.u.0&lights.panel.v.2=1.5]"] == keys["area_light"]
    assert len(set(keys.values())) == 3
    assert scene_payload(units[0].scene) != scene_payload(units[2].scene)
    assert case_key(cases[0]) != case_key(cases[1]) != case_key(Case("area_light", "pcss"))


def test_the_default_suite_runs_every_scene_study_and_each_value_loads():
    suite = default_suite()
    for scene, techs, param_sets, shadings, path, values in SCENE_SWEEPS:
        for value in values:
            value = tuple(value) if isinstance(value, list) else value
            for tech in techs:
                for params in param_sets:
                    for shading in shadings:
                        assert Case(scene, tech, params, shading, ((path, value),)) in suite.cases
    units, _ = plan(default_suite(quick=True))
    assert any(u.scene_params for u in units)


@pytest.mark.mitsuba
def test_sweep_over_a_scene_parameter_and_shading_modes(penumbra, tmp_path, monkeypatch):
    """Every variant is its own scene, with its own reference; records say what was set."""
    monkeypatch.setenv("PENUMBRA_CACHE", str(tmp_path / "cache"))
    r = penumbra("sweep", "specular_ball", "--technique", "forward", "--scene-param",
                 "objects.ball.rings&objects.ball.segments=4,12", "--shading", "gouraud,phong", "--size", "24",
                 "--spp", "4", "--seeds", "2", "--out", tmp_path / "sw", "--json")
    assert r.rc == 0, r.err
    body = r.json()
    path = "objects.ball.rings&objects.ball.segments"
    assert [(row["scene_params"][path], row["shading"]) for row in body["rows"]] == [
        (4, "gouraud"), (4, "phong"), (12, "gouraud"), (12, "phong")]
    assert len(body["references"]) == 2
    records = json.loads((tmp_path / "sw" / "results.json").read_text())["records"]
    assert [rec["scene"] for rec in records[::2]] == [f"specular_ball[{path}=4]", f"specular_ball[{path}=12]"]
    assert all(rec["scene_base"] == "specular_ball" for rec in records)
    assert records[0]["work"]["triangles"] < records[2]["work"]["triangles"]
    html = (tmp_path / "sw" / "index.html").read_text()
    assert 'id="study-shading-specular_ball"' in html  # the report's shading study plots them over the rings


def test_scene_param_mistakes_are_one_line(penumbra, tmp_path):
    from clitools import assert_user_error

    def sweep(*args):
        return penumbra("sweep", "specular_ball", "--technique", "forward", *args, "--out", tmp_path / "out")

    assert_user_error(sweep("--scene-param", "objects.bal.rings=8,16"), "objects.bal.rings", "no object named")
    assert_user_error(sweep("--scene-param", "objects.ball.rings=1,8"), "objects[1].rings")
    assert_user_error(sweep("--scene-param", "objects.ball.rings"), "expected key.path=values")
    assert_user_error(sweep("--scene-param", "objects.ball.rings=8", "--scene-param", "objects.ball.rings=9"),
                      "given twice")
    assert_user_error(sweep("--scene-param", "lights.key.position=[1,2],[3"), "vectors are written")
    assert_user_error(sweep("--shading", "flat,toon"), "'toon'")
    assert not (tmp_path / "out").exists()


@pytest.mark.mitsuba
def test_phong_shading_is_nearest_the_truth_on_the_coarsest_ball(tmp_path, monkeypatch):
    """The shading study's acceptance, against Mitsuba: at the coarsest tessellation the
    ball's relMSE in Phong shading is below Gouraud's and flat's, and Gouraud, which
    lights the vertices only, misses the highlight there but not at the finest."""
    from harness.run import run

    monkeypatch.setenv("PENUMBRA_CACHE", str(tmp_path / "cache"))
    scene, techs, params, shadings, path, values = next(s for s in SCENE_SWEEPS if s[0] == "specular_ball")
    cases = tuple(Case(scene, "forward", {}, shading, ((path, n),)) for n in (min(values), max(values))
                  for shading in shadings)
    records = run(Suite(cases, size=64, spp=16, seeds=2, area_samples=4), tmp_path / "out", jobs=1)["records"]
    ball = {(r["scene_params"][path], r["shading"]): r["relmse_by_object"]["ball"] for r in records}
    coarse, fine = min(values), max(values)
    assert ball[coarse, "phong"] < 0.5 * min(ball[coarse, "gouraud"], ball[coarse, "flat"]), ball
    assert ball[coarse, "gouraud"] > 3 * ball[fine, "gouraud"], ball
    assert ball[fine, "phong"] < ball[fine, "gouraud"], ball


def test_render_and_compare_take_one_value_per_scene_parameter(penumbra, tmp_path):
    from clitools import assert_user_error

    out = tmp_path / "ball.png"
    coarse = penumbra("render", "specular_ball", "--scene-param", "objects.ball.rings&objects.ball.segments=6",
                      "--width", "32", "--height", "32", "--out", out, "--json")
    assert coarse.rc == 0, coarse.err
    fine = penumbra("render", "specular_ball", "--width", "32", "--height", "32", "--out", tmp_path / "f.png")
    assert fine.rc == 0 and out.read_bytes() != (tmp_path / "f.png").read_bytes()
    assert_user_error(penumbra("render", "specular_ball", "--scene-param", "objects.ball.rings=8,16", "--out", out),
                      "--scene-param objects.ball.rings", "one value")
    assert_user_error(penumbra("compare", "specular_ball", "--scene-param", "objects.ball.size=2"),
                      "objects[1].size", "unknown key")


@pytest.mark.mitsuba
def test_compare_of_a_variant_is_the_runs_record_of_it(penumbra, tmp_path, monkeypatch):
    monkeypatch.setenv("PENUMBRA_CACHE", str(tmp_path / "cache"))
    r = penumbra("compare", "specular_ball", "--scene-param", "objects.ball.rings=4", "--width", "16",
                 "--height", "16", "--spp", "4", "--seeds", "2", "--area-samples", "4", "--json")
    assert r.rc == 0, r.err
    rec = r.json()
    assert list(rec)[:3] == ["scene", "scene_base", "scene_params"]
    assert rec["scene"] == "specular_ball[objects.ball.rings=4]" and rec["scene_params"] == {"objects.ball.rings": 4}
