"""`penumbra scenes [--json]`: the scene library as {name, path, purpose, features}, and a
scene name is accepted wherever a scene path is."""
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
