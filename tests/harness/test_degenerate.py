"""A broken comparison fails loudly: black references, lights that reach no visible
point and a camera inside a closed mesh are found by compare, warned about by the CLI
and failed by `penumbra check` (unless allowed). The compare tests need Mitsuba."""
from __future__ import annotations

import json

import pytest
from scenefiles import write_floor_box

from harness import check
from harness.cache import ReferenceCache
from harness.compare import compare
from harness.reference import ReferenceSettings
from scenes import load

POINT_ABOVE = 'type = "point"\nposition = [1, 4, 1]\nintensity = [20, 20, 20]'
CASES = {
    "fine": ("[0, 3, 5]", POINT_ABOVE, None),
    "light_in_box": ("[0, 3, 5]", 'type = "point"\nposition = [0, 0.75, 0]\nintensity = [20, 20, 20]',
                     "light 'key' reaches no visible point"),
    "light_below_floor": ("[0, 3, 5]", 'type = "point"\nposition = [0, -1, 0]\nintensity = [20, 20, 20]',
                          "light 'key' reaches no visible point"),
    "rect_facing_away": ("[0, 3, 5]", 'type = "rect"\nposition = [0, 4, 0]\nu = [1, 0, 0]\nv = [0, 0, -1]\n'
                         'radiance = [5, 5, 5]', "light 'key' reaches no visible point"),
    "camera_in_box": ("[0.1, 0.8, 0.2]", POINT_ABOVE, "the camera is inside the closed mesh 'box'"),
}


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


def scene_file(tmp_path, name):
    """A grey floor and a 1.5 m box standing on it, lit and seen as CASES[name] says."""
    eye, light, _ = CASES[name]
    grey = "[0.7, 0.7, 0.7]"
    return write_floor_box(tmp_path / f"{name}.toml", name, light, eye=eye, size=32, floor_albedo=grey,
                           box_albedo=grey, box=1.5, box_y=0.75)


@pytest.mark.mitsuba
@pytest.mark.parametrize("name", list(CASES))
def test_compare_names_what_cannot_be_measured(mi, tmp_path, name):
    scene = load(scene_file(tmp_path, name))
    record, *_ = compare(mi, scene, scene.name, "forward", {}, "phong", ReferenceSettings(spp=4, seeds=2, area_samples=4),
                         ReferenceCache(tmp_path / "cache"))
    expected = CASES[name][2]
    if expected is None:
        assert "degenerate" not in record
    else:
        assert expected in record["degenerate"], record["degenerate"]


@pytest.mark.mitsuba
def test_the_cli_warns_in_one_line(tmp_path, penumbra, monkeypatch):
    monkeypatch.setenv("PENUMBRA_CACHE", str(tmp_path / "cache"))
    result = penumbra("compare", scene_file(tmp_path, "light_in_box"), "--technique", "forward", "--spp", "4",
                      "--json")
    assert result.rc == 0
    warnings = [line for line in result.err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "light 'key' reaches no visible point" in warnings[0]
    assert json.loads(result.out)["degenerate"]


def _record(scene, degenerate=None):
    rec = {"scene": scene, "technique": "forward", "params": {}, "metrics": {"relmse": 0.0}}
    if degenerate:
        rec["degenerate"] = degenerate
    return rec


THRESHOLD = {"scene": "*", "technique": "*", "metric": "relmse", "max": 0.1}


def test_check_fails_a_degenerate_record_naming_the_reason():
    records = [_record("ok"), _record("dark", "light 'key' reaches no visible point")]
    results = check.evaluate(records, check.parse_thresholds({"threshold": [THRESHOLD]}))
    assert check.exit_code(results) == 1
    failed = [r for r in results if r["status"] == "fail"]
    assert len(failed) == 1 and failed[0]["scene"] == "dark" and failed[0]["metric"] == "degenerate"
    line = check.format_result(failed[0])
    assert line.startswith("FAIL dark/forward degenerate: light 'key' reaches no visible point")


def test_allow_degenerate_lets_it_pass():
    records = [_record("ok"), _record("dark", "the reference is black (or below its noise) everywhere")]
    allow = {"scene": "dark", "technique": "*", "allow_degenerate": True}
    results = check.evaluate(records, check.parse_thresholds({"threshold": [THRESHOLD, allow]}))
    assert check.exit_code(results) == 0
    passed = [r for r in results if r["metric"] == "degenerate"]
    assert len(passed) == 1 and passed[0]["status"] == "pass" and "allowed by threshold[1]" in passed[0]["detail"]
    # allowing another scene does not cover this one
    other = dict(allow, scene="ok")
    results = check.evaluate(records, check.parse_thresholds({"threshold": [THRESHOLD, other]}))
    assert check.exit_code(results) == 1


def test_allow_degenerate_must_be_a_bool_and_degenerate_a_string():
    with pytest.raises(check.CheckError, match=r"threshold\[0\]\.allow_degenerate: must be true or false"):
        check.parse_thresholds({"threshold": [dict(THRESHOLD, allow_degenerate="yes")]})
    with pytest.raises(check.CheckError, match=r"records\[0\]\.degenerate: must be a non-empty string"):
        check.parse_results({"records": [dict(_record("x"), degenerate=3)]})
    with pytest.raises(check.CheckError, match="needs a limit"):
        check.parse_thresholds({"threshold": [{"scene": "*", "technique": "*", "metric": "relmse"}]})
