"""`penumbra scenes [--json]`: the scene library as {name, path, purpose, features};
`penumbra scenes FILE.toml [--json]`: one scene checked and described (inferred features,
objects, lights, which techniques apply and why); and a scene name is accepted wherever
a scene path is."""
from pathlib import Path

import numpy as np
import pytest

import rasterizer
import scenes
from clitools import H, W, copy_scene, read_exr
from scenes.model import FEATURES

LIBRARY = [name for name, _ in scenes.library()]


def test_library_is_not_empty():
    assert len(LIBRARY) >= 10
    assert "box_on_plane" in LIBRARY and "mesh_sphere_light" in LIBRARY


def test_scenes_json_rows(penumbra):
    r = penumbra("scenes", "--json")
    assert r.rc == 0 and r.err == ""
    rows = r.json()
    assert isinstance(rows, list)
    assert [row["name"] for row in rows] == LIBRARY  # every scene, sorted by name
    for row in rows:
        assert set(row) == {"name", "path", "purpose", "features"}, row
        assert all(isinstance(row[k], str) for k in ("name", "path", "purpose"))
        path = Path(row["path"])
        assert path.is_absolute() and path.is_file() and path.suffix == ".toml"
        assert path.stem == row["name"]
        assert row["purpose"].strip() and "\n" not in row["purpose"]
        feats = row["features"]
        assert isinstance(feats, list) and feats, row
        assert all(isinstance(f, str) for f in feats)
        assert len(set(feats)) == len(feats)
        assert set(feats) <= set(FEATURES), set(feats) - set(FEATURES)
        scene = scenes.load(path)
        assert row["purpose"] == scene.purpose
        assert feats == list(scene.features)


def test_scenes_text_lists_every_scene(penumbra):
    r = penumbra("scenes")
    assert r.rc == 0 and r.err == ""
    lines = r.out.splitlines()
    assert len(lines) == 2 * len(LIBRARY)
    for i, (name, path) in enumerate(scenes.library()):
        scene = scenes.load(path)
        assert lines[2 * i].split()[0] == name
        assert scene.purpose in lines[2 * i]
        assert lines[2 * i + 1].strip() == "features: " + ", ".join(scene.features)


@pytest.mark.parametrize("name", LIBRARY)
def test_render_by_name_equals_render_by_path(penumbra, tmp_path, name):
    """Every library scene renders from the command line, and its name and its path
    give the same image (compared as linear EXR, bit for bit)."""
    by_name, by_path = tmp_path / "name.exr", tmp_path / "path.exr"
    path = scenes.library()[LIBRARY.index(name)][1]
    for scene, out in ((name, by_name), (path, by_path)):
        r = penumbra("render", scene, "--width", 16, "--height", 12, "--param", "area_samples=4", "--out", out)
        assert r.rc == 0, r.err
        assert r.err == ""
    a, b = read_exr(by_name), read_exr(by_path)
    assert a.shape == (12, 16, 3)
    assert np.isfinite(a).all()
    np.testing.assert_array_equal(a, b)


def test_copied_scene_resolves_mesh_relative_to_its_file(penumbra, tmp_path, monkeypatch):
    """A copy of a scene with a mesh file, run from another working directory, finds its
    mesh next to the TOML and renders the same image as the library scene."""
    path = copy_scene("mesh_sphere_light", tmp_path / "copy")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    r1 = penumbra("render", path, "--width", W, "--height", H, "--out", tmp_path / "copy.exr")
    r2 = penumbra("render", "mesh_sphere_light", "--width", W, "--height", H, "--out", tmp_path / "lib.exr")
    assert r1.rc == 0 and r2.rc == 0, (r1.err, r2.err)
    copy, lib = read_exr(tmp_path / "copy.exr"), read_exr(tmp_path / "lib.exr")
    np.testing.assert_array_equal(copy, lib)
    # the bunny is actually there: not every pixel is floor or background
    frame = rasterizer.render(scenes.load("mesh_sphere_light", W, H))
    assert (frame.object_id == 1).any()
    np.testing.assert_array_equal(copy, frame.color)


# --- penumbra scenes FILE.toml ---------------------------------------------------------


def test_scene_file_json_describes_content_and_applicability(penumbra, tmp_path):
    from harness.plan import applies
    from scenefiles import write_scene

    path = write_scene(tmp_path / "room" / "scene.toml", "my_room", chrome_ball=True)
    r = penumbra("scenes", path, "--json")
    assert r.rc == 0 and r.err == "", r.err
    info = r.json()
    assert set(info) == {"name", "path", "purpose", "features", "objects", "lights", "environment", "techniques"}
    assert info["name"] == "my_room" and Path(info["path"]) == path.resolve()
    assert info["features"] == ["planar_receiver", "point_light", "reflective_curved"]  # inferred, none declared
    scene = scenes.load(path)
    assert info["objects"] == [
        {"name": "floor", "shape": "plane", "material": "grey", "triangles": scene.objects[0].mesh.n_triangles},
        {"name": "box", "shape": "sphere", "material": "chrome", "triangles": scene.objects[1].mesh.n_triangles}]
    assert info["objects"][1]["triangles"] > 2
    assert info["lights"] == [{"name": "", "type": "point"}]
    assert info["environment"] is None
    rows = {t["technique"]: t for t in info["techniques"]}
    assert sorted(rows) == [t["technique"] for t in info["techniques"]] == sorted(rasterizer.registry())
    for name, row in rows.items():
        assert row["reason"] == applies(name, scene.features)
        assert row["applies"] is (row["reason"] is None)
    assert rows["planar"]["applies"] and rows["shadow_map"]["applies"]
    assert rows["cubemap"] == {"technique": "cubemap", "applies": False,
                               "reason": "the scene has none of: environment"}
    assert rows["mirror"]["reason"] == "the scene has none of: mirror"


def test_scene_file_text_lists_features_objects_lights_and_techniques(penumbra, tmp_path):
    from scenefiles import write_scene

    path = write_scene(tmp_path / "scene.toml", "soft_room", light="rect")
    r = penumbra("scenes", path)
    assert r.rc == 0 and r.err == "", r.err
    lines = r.out.splitlines()
    assert lines[0].split() == ["soft_room", str(path.resolve())]
    assert "features: planar_receiver, area_light" in lines
    assert lines[lines.index("objects:") + 1].split() == ["floor", "plane", "grey", "2", "triangles"]
    assert lines[lines.index("objects:") + 2].split() == ["box", "box", "grey", "12", "triangles"]
    assert lines[lines.index("lights:") + 1].split() == ["lights[0]", "rect"]
    techniques = {line.split()[0]: line.split(None, 1)[1] for line in lines[lines.index("techniques:") + 1:]}
    assert len(techniques) == len(rasterizer.registry())
    assert techniques["plateaus"] == techniques["multi_light"] == techniques["planar"] == "runs"
    assert techniques["mirror"] == "skipped: the scene has none of: mirror"


def test_library_name_is_described_like_its_file(penumbra):
    by_name = penumbra("scenes", "two_mirrors", "--json").json()
    by_path = penumbra("scenes", scenes.library()[LIBRARY.index("two_mirrors")][1], "--json").json()
    assert by_name == by_path
    assert by_name["features"] == ["planar_receiver", "point_light", "mirror"]
    assert [o["name"] for o in by_name["objects"]][:4] == ["floor", "mirror_left", "mirror_right", "ball"]
    assert {t["technique"] for t in by_name["techniques"] if t["applies"]} >= {"mirror", "planar"}


@pytest.mark.parametrize("json_flag", [(), ("--json",)])
def test_bad_scene_file_is_the_loaders_one_line_and_exit_2(penumbra, tmp_path, json_flag):
    from clitools import assert_user_error
    from scenefiles import write_scene

    wrong = write_scene(tmp_path / "wrong.toml", features=["mirror", "area_light"])
    line = assert_user_error(penumbra("scenes", wrong, *json_flag), str(wrong), "features")
    assert line == (f'penumbra: error: {wrong}: features: declares "mirror", "area_light" that the content does '
                    f'not have; the content has "planar_receiver", "point_light" that are not declared')
    assert_user_error(penumbra("scenes", tmp_path / "missing.toml", *json_flag), "missing.toml", "no such scene file")
    broken = tmp_path / "broken.toml"
    broken.write_text(wrong.read_text().replace("fov_y = 45", "fov_y = 400"))
    assert_user_error(penumbra("scenes", broken, *json_flag), str(broken), "camera.fov_y")
    assert_user_error(penumbra("scenes", "no_such_scene", *json_flag), "unknown library scene")
