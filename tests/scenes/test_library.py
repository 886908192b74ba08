"""The built-in scene library: every scene loads, is light enough, and declares exactly
the features its content has (scenes.features.infer_features)."""
import dataclasses
import tomllib

import numpy as np
import pytest

import scenes
from scenes import FEATURES, infer_features
from scenes.loader import LIBRARY_DIR
from scenes.model import DirectionalLight, PointLight, RectLight, SphereLight, SpotLight

REQUIRED = ["box_on_plane", "stairs", "torus_self_shadow", "false_shadow", "eye_in_shadow",
            "grazing_light", "area_light", "two_mirrors", "env_mirrors"]
NAMES = [name for name, _ in scenes.library()]


@pytest.fixture(scope="module")
def library():
    return {name: scenes.load(name) for name in NAMES}


def test_library_listing():
    assert NAMES == sorted(NAMES) and len(NAMES) >= 10
    assert set(REQUIRED) <= set(NAMES)
    assert all(path.parent == LIBRARY_DIR and path.name == f"{name}.toml" for name, path in scenes.library())


@pytest.mark.parametrize("name", NAMES)
def test_scene_is_well_formed(library, name):
    s = library[name]
    assert s.name == name and s.purpose and "\n" not in s.purpose
    assert (s.camera.width, s.camera.height) == (256, 256)
    assert set(s.features) <= set(FEATURES)
    assert sum(o.mesh.n_triangles for o in s.objects) <= 50_000
    for o in s.objects:
        assert np.allclose(np.linalg.norm(o.mesh.normals, axis=1), 1.0)
        if s.materials[o.material].is_mirror:
            assert max(s.materials[o.material].albedo) <= 0.05  # mirrors are (almost) pure


@pytest.mark.parametrize("name", NAMES)
def test_declared_features_equal_inferred(library, name):
    """The library keeps its `features` lists (documentation the loader checks): each is
    the inferred set, in FEATURES order, and is what the loaded scene carries."""
    s = library[name]
    declared = tomllib.loads((LIBRARY_DIR / f"{name}.toml").read_text())["features"]
    assert tuple(declared) == infer_features(s) == s.features


def test_library_covers_every_feature_and_kind(library):
    declared = {f for s in library.values() for f in s.features}
    assert declared == set(FEATURES)
    lights = {type(l) for s in library.values() for l in s.lights}
    assert lights == {PointLight, SpotLight, DirectionalLight, RectLight, SphereLight}
    envs = {s.environment.kind for s in library.values() if s.environment is not None}
    assert {"sky", "checker"} <= envs
    assert "mesh" in {o.shape for s in library.values() for o in s.objects}


def test_mesh_files_are_small():
    files = list((LIBRARY_DIR / "meshes").iterdir())
    assert files and all(f.stat().st_size < 200_000 for f in files)


# --- the required scenes are what their names say ---------------------------------


def test_false_shadow_light_is_below_the_occluder_top(library):
    s = library["false_shadow"]
    (light,) = s.lights
    top = max(o.mesh.positions[:, 1].max() for o in s.objects if o.shape != "plane")
    assert 0 < light.position[1] < top


def test_grazing_light_angle(library):
    (sun,) = library["grazing_light"].lights
    angle = np.degrees(np.arccos(-sun.direction[1]))
    assert 80 <= angle <= 85


def test_two_mirrors_face_each_other(library):
    s = library["two_mirrors"]
    mirrors = [o for o in s.objects if s.material_of(o).is_mirror]
    assert len(mirrors) == 2 and all(min(s.material_of(o).mirror) >= 0.9 for o in mirrors)
    (a, b) = (o.plane for o in mirrors)
    assert np.allclose(a[:3], -b[:3])
    # each mirror's front side faces the other mirror
    centre = [o.mesh.positions.mean(axis=0) for o in mirrors]
    assert a[:3] @ centre[1] + a[3] > 0 and b[:3] @ centre[0] + b[3] > 0


def test_area_light_occluders_at_several_heights(library):
    s = library["area_light"]
    lows = {round(float(o.mesh.positions[:, 1].min()), 2) for o in s.objects if o.shape != "plane"}
    assert len(lows) >= 3 and 0.0 in lows  # one rests on the floor (contact hardening)


def test_env_mirrors_content(library):
    s = library["env_mirrors"]
    assert s.environment.kind == "sky"
    assert {o.shape for o in s.objects if s.material_of(o).is_mirror} >= {"sphere", "torus"}


# --- the inference itself reacts to the content ----------------------------------


def test_inference_follows_edits(library):
    fs = library["false_shadow"]
    high = dataclasses.replace(fs.lights[0], position=(2.0, 5.0, 0.5))
    assert "false_shadow" not in infer_features(dataclasses.replace(fs, lights=(high,)))
    eye = library["eye_in_shadow"]
    camera = dataclasses.replace(eye.camera, origin=(0.0, 2.0, 9.0))
    assert "eye_in_shadow" not in infer_features(dataclasses.replace(eye, camera=camera))
    grazing = library["grazing_light"]
    steep = dataclasses.replace(grazing.lights[0], direction=(0.0, -1.0, 0.0))
    inferred = infer_features(dataclasses.replace(grazing, lights=(steep,)))
    assert "grazing_light" not in inferred and "directional_light" in inferred
