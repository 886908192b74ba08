"""Scene parameters: numeric values of a TOML scene set by key path (scenes.scene_params,
scenes.load(params=…))."""
from __future__ import annotations

import math

import pytest

import scenes
from scenes import scene_params


def test_a_named_objects_key_a_vector_component_and_a_whole_vector_are_set():
    base = scenes.load("area_light")
    s = scenes.load("area_light", params=[("objects.ball_low.rings", 8), ("lights.panel.u.0", 2.0),
                                          ("objects.plate_mid.translate", [1.0, 2.5, 0.0])])
    ball = {o.name: o for o in s.objects}["ball_low"]
    ball0 = {o.name: o for o in base.objects}["ball_low"]
    assert len(ball.mesh.triangles) < len(ball0.mesh.triangles)  # 8 rings instead of the default 16
    assert s.lights[0].u == (2.0, 0.0, 0.0) and s.lights[0].v == base.lights[0].v
    plate = {o.name: o for o in s.objects}["plate_mid"]
    assert plate.mesh.positions[:, 1].mean() == pytest.approx(2.5, abs=1e-6)
    assert s.name == "area_light[objects.ball_low.rings=8, lights.panel.u.0=2, objects.plate_mid.translate=[1,2.5,0]]"


def test_linked_keys_take_one_value():
    s = scenes.load("area_light", params=[("lights.panel.u.0&lights.panel.v.2", 0.5)])
    assert s.lights[0].u[0] == 0.5 and s.lights[0].v[2] == 0.5
    assert s.name == "area_light[lights.panel.u.0&lights.panel.v.2=0.5]"


def test_a_variants_features_are_its_own():
    """grazing_light declares grazing_light; at 30° from the normal the sun no longer grazes."""
    assert "grazing_light" in scenes.load("grazing_light").features
    y = -math.hypot(0.93, 0.34) / math.tan(math.radians(30))
    s = scenes.load("grazing_light", params=[("lights.sun.direction", (-0.93, y, -0.34))])
    assert "grazing_light" not in s.features and "directional_light" in s.features


@pytest.mark.parametrize("path, value, mentions", [
    ("objects.bal.rings", 8, ("objects.bal.rings", "no object named 'bal'", "ball_low")),
    ("lights.nope.u", [1, 0, 0], ("no light named 'nope'", "panel")),
    ("lights.panel.u", 3, ("lights[0].u is a vector of 3",)),
    ("lights.panel.u.3", 3, ("components are 0 … 2",)),
    ("lights.panel.type", 1, ("lights[0].type", "only numbers and vectors")),
    ("camera.fov_y", [1, 2], ("camera.fov_y is a number, got a list",)),
    ("lens.focal", 1, ("unknown scene key 'lens'",)),
    ("objects.ball_low.translate.1.0", 1, ("the path goes on past it",)),
    ("objects.ball_low", 1, ("objects[2] is a table",)),
    ("camera.fov_y", float("nan"), ("must be finite",)),
    ("camera.fov_y", "wide", ("must be a number or a list of numbers",)),
    ("objects..rings", 8, ("dotted key path",)),
    # the loader's own checks, with its key notation
    ("objects.ball_low.rings", 1, ("objects[2].rings", ">= 2")),
    ("objects.ball_low.colour", 1, ("objects[2].colour", "unknown key")),
    ("camera.fov_y", 200, ("camera.fov_y",)),
])
def test_a_bad_path_or_value_is_one_line_naming_file_and_key(path, value, mentions):
    with pytest.raises(scenes.SceneError) as exc:
        scenes.load("area_light", params=[(path, value)])
    text = str(exc.value)
    assert "\n" not in text and text.startswith(str(scenes.loader.LIBRARY_DIR / "area_light.toml"))
    for m in mentions:
        assert m in text, text


def test_a_mitsuba_xml_scene_takes_no_scene_parameters(tmp_path):
    xml = tmp_path / "s.xml"
    xml.write_text("<scene version='3.0.0'/>")
    with pytest.raises(scenes.SceneError, match="scene parameters need a TOML scene"):
        scenes.load(xml, params=[("camera.fov_y", 30)])


def test_apply_leaves_the_document_it_was_given_alone():
    doc = {"camera": {"fov_y": 45}, "objects": [{"name": "a", "translate": [0, 1, 0]}]}
    out = scene_params.apply(doc, [("camera.fov_y", 30), ("objects.a.translate.1", 2)])
    assert out["camera"]["fov_y"] == 30 and out["objects"][0]["translate"] == [0, 2, 0]
    assert doc == {"camera": {"fov_y": 45}, "objects": [{"name": "a", "translate": [0, 1, 0]}]}
    # an entry without a name is addressed by its position
    assert scene_params.apply(doc, [("objects.0.translate.0", 5)])["objects"][0]["translate"] == [5, 1, 0]
