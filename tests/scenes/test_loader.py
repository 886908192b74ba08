"""The TOML loader: a valid file becomes the right Scene; every class of bad input
becomes a one-line SceneError naming the file and the key path."""
import math
import pickle

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import scenes
from scenes import envmaps, files, loader
from scenes.loader import SceneError

BASE = """\
name = "test_scene"
purpose = "Exercise every part of the format."
features = ["environment", "area_light", "directional_light", "spot_light", "reflective_curved",
            "planar_receiver", "point_light"]   # any order
ambient = [0.01, 0.01, 0.01]

[camera]
origin = [0, 4, 8]
target = [0, 0, 0]
fov_y = 45
near = 0.1
far = 100
width = 64
height = 48

[materials.floor]
albedo = [0.8, 0.8, 0.8]

[materials.shiny]
albedo = [0.1, 0.2, 0.3]
specular = [0.5, 0.5, 0.5]
exponent = 20
mirror = [0.9, 0.9, 0.9]

[[lights]]
type = "point"
position = [0, 5, 0]
intensity = [10, 10, 10]

[[lights]]
type = "spot"
name = "spot"
position = [0, 5, 0]
target = [0, 0, 0]
intensity = [5, 5, 5]
cutoff_angle = 40

[[lights]]
type = "directional"
direction = [0, -2, 0]
irradiance = [1, 1, 1]

[[lights]]
type = "rect"
position = [0, 3, 0]
u = [1, 0, 0]
v = [0, 0, 1]
radiance = [2, 2, 2]

[[lights]]
type = "sphere"
position = [1, 3, 0]
radius = 0.2
radiance = [3, 3, 3]

[[objects]]
name = "floor"
shape = "plane"
material = "floor"
size = [10, 10]

[[objects]]
name = "ball"
shape = "sphere"
material = "shiny"
role = "occluder"
radius = 0.5
rings = 8
segments = 12
translate = [0, 1, 0]
rotate = [0, 90, 0]
scale = 2

[[objects]]
name = "blob"
shape = "mesh"
material = "floor"
file = "tri.obj"
scale = [1, 2, 1]

[environment]
type = "checker"
width = 16
height = 8
squares_u = 4
squares_v = 2
scale = 2.0
"""

OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"


@pytest.fixture
def write(tmp_path):
    """write(text=BASE, *edits) -> path of scene.toml with each (old, new) edit applied once."""
    (tmp_path / "tri.obj").write_text(OBJ)

    def _write(*edits, text=BASE, name="scene.toml"):
        for old, new in edits:
            assert text.count(old) >= 1, old
            text = text.replace(old, new, 1)
        path = tmp_path / name
        path.write_text(text) if isinstance(text, str) else path.write_bytes(text)
        return path

    return _write


def error_of(path) -> SceneError:
    with pytest.raises(SceneError) as err:
        scenes.load(path)
    return err.value


# --- a valid file ----------------------------------------------------------------


def test_valid_file_loads_everything(write):
    path = write()
    s = scenes.load(path)
    assert s.name == "test_scene" and s.path == str(path)
    assert s.features == ("planar_receiver", "point_light", "spot_light", "directional_light", "area_light",
                          "reflective_curved", "environment")  # inferred, in FEATURES order
    assert s.ambient == (0.01, 0.01, 0.01)
    assert s.camera == scenes.Camera((0, 4, 8), (0, 0, 0), (0, 1, 0), 45, 0.1, 100, 64, 48)
    assert [type(l).__name__ for l in s.lights] == ["PointLight", "SpotLight", "DirectionalLight", "RectLight", "SphereLight"]
    spot = s.lights[1]
    assert spot.name == "spot" and np.allclose(spot.direction, [0, -1, 0]) and spot.beam_width == 30.0
    assert s.lights[2].direction == (0.0, -1.0, 0.0)
    assert set(s.materials) == {"floor", "shiny"} and s.materials["shiny"].is_mirror
    assert s.materials["floor"].specular == (0, 0, 0) and s.materials["floor"].exponent == 1.0


def test_objects_are_placed_in_world_space(write):
    s = scenes.load(write())
    floor, ball, blob = s.objects
    assert floor.role == "auto" and ball.role == "occluder"
    assert ball.params == {"radius": 0.5, "rings": 8, "segments": 12, "flat": False}
    assert np.allclose(ball.transform[:3, 3], [0, 1, 0])
    assert np.allclose(np.linalg.norm(ball.mesh.positions - [0, 1, 0], axis=1), 1.0)  # radius 0.5 · 2
    assert not ball.mesh.positions.flags.writeable and not ball.transform.flags.writeable
    assert blob.params == {"file": "tri.obj", "smooth": True, "mtl": False, "flat": False}
    assert np.allclose(blob.mesh.positions.max(axis=0), [1, 2, 0])
    assert s.material_of(ball).name == "shiny"


def test_environment_is_generated_and_scaled(write):
    env = scenes.load(write()).environment
    assert env.kind == "checker" and env.image.shape == (8, 16, 3) and env.image.dtype == np.float32
    assert np.allclose(env.image, 2.0 * envmaps.checker(16, 8, 4, 2))
    assert env.params["scale"] == 2.0 and env.params["color_a"] == (1.0, 1.0, 1.0)


def test_environment_from_exr(write, tmp_path):
    img = np.random.default_rng(5).uniform(size=(6, 8, 3)).astype(np.float32)
    files.write_exr(tmp_path / "env.exr", img)
    env_table = BASE[BASE.index("[environment]"):]
    path = write((env_table, '[environment]\ntype = "file"\nfile = "env.exr"\n'))
    env = scenes.load(path).environment
    assert env.kind == "file" and env.path == str(tmp_path / "env.exr")
    assert np.array_equal(env.image, img)


def test_sky_environment_and_width_override(write):
    env_table = BASE[BASE.index("[environment]"):]
    path = write((env_table, '[environment]\ntype = "sky"\nsun_direction = [0, 1, 1]\n'))
    s = scenes.load(path, width=32, height=20)
    assert (s.camera.width, s.camera.height) == (32, 20)
    assert s.environment.image.shape == (128, 256, 3)
    assert s.environment.params["sun_direction"] == (0.0, 1.0, 1.0)


def test_spot_with_direction_and_minimal_file(write):
    path = write(('target = [0, 0, 0]\nintensity = [5, 5, 5]', 'direction = [0, -1, 1]\nintensity = [5, 5, 5]\nbeam_width = 40'))
    spot = scenes.load(path).lights[1]
    assert np.allclose(spot.direction, [0, -math.sqrt(0.5), math.sqrt(0.5)]) and spot.beam_width == 40.0


def test_library_names_resolve():
    s = scenes.load("box_on_plane")
    assert s.name == "box_on_plane" and s.path.endswith("library/box_on_plane.toml")


# --- features: computed from the content; a declared list must agree --------------

FLOOR = """\
name = "floor_and_box"
purpose = "A box over a floor under a point light."
FEATURES_LINE
[camera]
origin = [0, 4, 8]
target = [0, 0, 0]
fov_y = 45
near = 0.1
far = 100
width = 32
height = 32

[materials.grey]
albedo = [0.8, 0.8, 0.8]

[[lights]]
type = "point"
position = [0, 5, 0]
intensity = [10, 10, 10]

[[objects]]
name = "floor"
shape = "plane"
material = "grey"
size = [10, 10]

[[objects]]
name = "box"
shape = "box"
material = "grey"
size = [1, 1, 1]
translate = [0, 1, 0]
"""


def floor_scene(tmp_path, features_line: str, name: str = "floor.toml"):
    path = tmp_path / name
    path.write_text(FLOOR.replace("FEATURES_LINE", features_line))
    return path


def test_omitted_features_are_inferred(tmp_path):
    s = scenes.load(floor_scene(tmp_path, ""))
    assert s.features == ("planar_receiver", "point_light")
    assert s.features == scenes.infer_features(s)


def test_features_follow_the_content_not_a_declaration(tmp_path):
    """The same file with a rect light instead of the point light: area_light, no
    point_light (a loader that kept a fixed or declared list fails this)."""
    path = floor_scene(tmp_path, "")
    text = path.read_text().replace('type = "point"\nposition = [0, 5, 0]\nintensity = [10, 10, 10]',
                                    'type = "rect"\nposition = [0, 5, 0]\nu = [1, 0, 0]\nv = [0, 0, 1]\n'
                                    'radiance = [5, 5, 5]')
    path.write_text(text)
    assert scenes.load(path).features == ("planar_receiver", "area_light")


def test_declared_features_equal_to_the_content_load_in_any_order(tmp_path):
    s = scenes.load(floor_scene(tmp_path, 'features = ["point_light", "planar_receiver"]'))
    assert s.features == ("planar_receiver", "point_light")  # FEATURES order, not the file's


def test_misdeclared_features_are_one_line_naming_the_difference(tmp_path):
    path = floor_scene(tmp_path, 'features = ["mirror", "area_light"]')
    err = error_of(path)
    assert str(err) == (f'{path}: features: declares "mirror", "area_light" that the content does not have; '
                        f'the content has "planar_receiver", "point_light" that are not declared')
    assert (err.file, err.key) == (str(path), "features")


@pytest.mark.parametrize("declared, problem", [
    ('["planar_receiver", "point_light", "mirror"]', 'declares "mirror" that the content does not have'),
    ('["planar_receiver"]', 'the content has "point_light" that is not declared'),
    ("[]", 'the content has "planar_receiver", "point_light" that are not declared'),
])
def test_one_sided_feature_differences(tmp_path, declared, problem):
    path = floor_scene(tmp_path, f"features = {declared}")
    err = error_of(path)
    assert err.key == "features" and err.problem == problem, str(err)


# --- bad files: (edits, key path, message fragment) ------------------------------

ENV = BASE[BASE.index("[environment]"):]
CAMERA = BASE[BASE.index("[camera]"):BASE.index("[materials.floor]")]
OBJECTS = BASE[BASE.index("[[objects]]"):BASE.index("[environment]")]
LIGHTS = BASE[BASE.index("[[lights]]"):BASE.index("[[objects]]")]
BAD = {
    "unknown top key": ([('ambient = ', 'colour = 1\nambient = ')], "colour", "unknown key"),
    "unknown camera key": ([("fov_y = 45", "fovy = 45")], "camera.fovy", "unknown key"),
    "unknown object key": ([("radius = 0.5", "radius = 0.5\nradiuss = 1")], "objects[1].radiuss", "unknown key"),
    "unknown material key": ([("exponent = 20", "exponent = 20\nroughness = 1")], "materials.shiny.roughness", "unknown key"),
    "unknown light key": ([("radius = 0.2", "radius = 0.2\ncolor = 1")], "lights[4].color", "unknown key"),
    "missing fov": ([("fov_y = 45\n", "")], "camera.fov_y", "missing required key"),
    "missing material": ([('material = "shiny"\n', "")], "objects[1].material", "missing required key"),
    "missing camera": ([(CAMERA, "")], "camera", "missing required key"),
    "missing name": ([('name = "test_scene"\n', "")], "name", "missing required key"),
    "missing light type": ([('type = "sphere"\n', "")], "lights[4].type", "missing required key"),
    "string number": ([("fov_y = 45", 'fov_y = "45"')], "camera.fov_y", "must be a number"),
    "bool number": ([("near = 0.1", "near = true")], "camera.near", "must be a number"),
    "bool in vector": ([("intensity = [10, 10, 10]", "intensity = [10, true, 10]")], "lights[0].intensity", "component 1"),
    "nan": ([("fov_y = 45", "fov_y = nan")], "camera.fov_y", "finite"),
    "inf": ([("radius = 0.5", "radius = inf")], "objects[1].radius", "finite"),
    "negative size": ([("size = [10, 10]", "size = [10, -1]")], "objects[0].size", ">"),
    "zero radius": ([("radius = 0.5", "radius = 0")], "objects[1].radius", "> 0"),
    "negative light radius": ([("radius = 0.2", "radius = -0.2")], "lights[4].radius", "> 0"),
    "short vector": ([("origin = [0, 4, 8]", "origin = [0, 4]")], "camera.origin", "list of 3"),
    "vector not a list": ([("target = [0, 0, 0]", "target = 0")], "camera.target", "list of 3"),
    "zero up": ([("fov_y = 45", "up = [0, 0, 0]\nfov_y = 45")], "camera.up", "zero vector"),
    "up parallel": ([("fov_y = 45", "up = [0, -4, -8]\nfov_y = 45")], "camera.up", "parallel"),
    "target is origin": ([("target = [0, 0, 0]", "target = [0, 4, 8]")], "camera.target", "differ"),
    "zero near": ([("near = 0.1", "near = 0")], "camera.near", "> 0"),
    "far below near": ([("far = 100", "far = 0.05")], "camera.far", "> near"),
    "fov 180": ([("fov_y = 45", "fov_y = 180")], "camera.fov_y", "< 180"),
    "fov 0": ([("fov_y = 45", "fov_y = 0")], "camera.fov_y", "> 0"),
    "width 0": ([("width = 64", "width = 0")], "camera.width", ">= 1"),
    "width huge": ([("width = 64", "width = 9000")], "camera.width", "<= 8192"),
    "width float": ([("width = 64", "width = 64.0")], "camera.width", "integer"),
    "cutoff too wide": ([("cutoff_angle = 40", "cutoff_angle = 95")], "lights[1].cutoff_angle", "<= 90"),
    "cutoff zero": ([("cutoff_angle = 40", "cutoff_angle = 0")], "lights[1].cutoff_angle", "> 0"),
    "beam over cutoff": ([("cutoff_angle = 40", "cutoff_angle = 40\nbeam_width = 41")], "lights[1].beam_width", "cutoff_angle"),
    "spot target and direction": ([("target = [0, 0, 0]\nintensity", "target = [0, 0, 0]\ndirection = [0, -1, 0]\nintensity")], "lights[1]", "exactly one"),
    "spot target on position": ([("target = [0, 0, 0]\nintensity", "target = [0, 5, 0]\nintensity")], "lights[1].target", "differ"),
    "zero direction": ([("direction = [0, -2, 0]", "direction = [0, 0, 0]")], "lights[2].direction", "zero vector"),
    "rect parallel edges": ([("v = [0, 0, 1]", "v = [2, 0, 0]")], "lights[3].v", "parallel"),
    "negative intensity": ([("intensity = [10, 10, 10]", "intensity = [10, -1, 10]")], "lights[0].intensity", ">= 0"),
    "albedo over 1": ([("albedo = [0.8, 0.8, 0.8]", "albedo = [0.8, 1.2, 0.8]")], "materials.floor.albedo", "<= 1"),
    "negative albedo": ([("albedo = [0.1, 0.2, 0.3]", "albedo = [0.1, -0.2, 0.3]")], "materials.shiny.albedo", ">= 0"),
    "mirror over 1": ([("mirror = [0.9, 0.9, 0.9]", "mirror = [0.9, 1.1, 0.9]")], "materials.shiny.mirror", "<= 1"),
    "zero exponent": ([("exponent = 20", "exponent = 0")], "materials.shiny.exponent", "> 0"),
    "negative ambient": ([("ambient = [0.01, 0.01, 0.01]", "ambient = [0.01, -1, 0.01]")], "ambient", ">= 0"),
    "unknown shape": ([('shape = "sphere"', 'shape = "blob"')], "objects[1].shape", "unknown value"),
    "unknown light type": ([('type = "sphere"', 'type = "laser"')], "lights[4].type", "unknown value"),
    "unknown env type": ([('type = "checker"', 'type = "cube"')], "environment.type", "unknown value"),
    "unknown role": ([('role = "occluder"', 'role = "caster"')], "objects[1].role", "unknown value"),
    "unknown material": ([('material = "shiny"', 'material = "gold"')], "objects[1].material", "unknown material"),
    "unknown feature": ([('"point_light"]', '"point_lite"]')], "features[6]", "unknown value"),
    "duplicate feature": ([('"point_light"]', '"point_light", "point_light"]')], "features", "twice"),
    "duplicate names": ([('name = "blob"', 'name = "floor"')], "objects[2].name", "duplicate object name"),
    "missing mesh file": ([('file = "tri.obj"', 'file = "nope.obj"')], "objects[2].file", "no such mesh file"),
    "garbage mesh file": ([('file = "tri.obj"', 'file = "garbage.obj"')], "objects[2].file", "cannot read mesh"),
    "missing exr": ([(ENV, '[environment]\ntype = "file"\nfile = "nope.exr"\n')], "environment.file", "no such EXR"),
    "env size on file": ([(ENV, '[environment]\ntype = "file"\nfile = "x.exr"\nwidth = 4\n')], "environment.width", "unknown key"),
    "env too small": ([("height = 8", "height = 2")], "environment.height", ">= 3"),
    "torus radii": ([('shape = "sphere"\nmaterial = "shiny"\nrole = "occluder"\nradius = 0.5\nrings = 8\nsegments = 12',
                      'shape = "torus"\nmaterial = "shiny"\nmajor_radius = 0.5\nminor_radius = 0.6')],
                    "objects[1].minor_radius", "< major_radius"),
    "segments too few": ([("segments = 12", "segments = 2")], "objects[1].segments", ">= 3"),
    "segments float": ([("segments = 12", "segments = 12.0")], "objects[1].segments", "integer"),
    "zero scale": ([("scale = 2", "scale = 0")], "objects[1].scale", "zero component"),
    "zero scale component": ([("scale = [1, 2, 1]", "scale = [1, 0, 1]")], "objects[2].scale", "zero component"),
    "objects not tables": ([(OBJECTS, ""), ("ambient = ", "objects = 3\nambient = ")], "objects", "array of tables"),
    "object not a table": ([(OBJECTS, ""), ("ambient = ", "objects = [3]\nambient = ")], "objects[0]", "must be a table"),
    "empty objects": ([(OBJECTS, ""), ("ambient = ", "objects = []\nambient = ")], "objects", "at least one"),
    "no objects": ([(OBJECTS, "")], "objects", "missing required key"),
    "no light or environment": ([(LIGHTS, ""), (ENV, "")], "lights", "no lights and no environment"),
    "multi-line purpose": ([('purpose = "Exercise every part of the format."', 'purpose = """two\nlines"""')],
                           "purpose", "one line"),
    "camera not a table": ([(CAMERA, ""), ("ambient = ", 'camera = "yes"\nambient = ')], "camera", "must be a table"),
}


@pytest.mark.parametrize("edits,key,fragment", BAD.values(), ids=BAD.keys())
def test_bad_input_names_file_and_key(write, tmp_path, edits, key, fragment):
    (tmp_path / "garbage.obj").write_bytes(b"v 1 2\nf 1 2 3\n")
    path = write(*edits)
    err = error_of(path)
    message = str(err)
    assert "\n" not in message
    assert message.startswith(f"{path}: {key}: "), message
    assert fragment in err.problem, message
    assert (err.file, err.key) == (str(path), key)


@pytest.mark.parametrize("content,fragment", [
    (BASE.encode().replace(b"Exercise", b"Ex\xff\xfeercise"), "not valid UTF-8"),
    (BASE[: BASE.index("far = 100") + 5].encode(), "TOML syntax error"),  # truncated
    (b"name = \n", "TOML syntax error"),
    (b"[camera\n", "TOML syntax error"),
])
def test_unparseable_files_have_no_key(write, content, fragment):
    path = write(text=content)
    err = error_of(path)
    assert err.key == "" and str(err).startswith(f"{path}: {fragment}")
    assert "\n" not in str(err)


def test_missing_file_and_unknown_library_name(tmp_path):
    err = error_of(tmp_path / "nope.toml")
    assert str(err) == f"{tmp_path / 'nope.toml'}: no such scene file"
    err = error_of("no_such_scene")
    assert str(err).startswith("no_such_scene: unknown library scene (available: ") and "box_on_plane" in str(err)


@pytest.mark.parametrize("override", [{"width": 0}, {"height": 9000}, {"width": 2.5}, {"height": True}])
def test_bad_size_overrides(write, override):
    path = write()
    with pytest.raises(SceneError) as err:
        scenes.load(path, **override)
    (key,) = override
    assert str(err.value).startswith(f"{path}: {key} (override): ")


def test_library_scene_name_must_match_file(write, tmp_path, monkeypatch):
    monkeypatch.setattr(loader, "LIBRARY_DIR", tmp_path.resolve())
    path = write(name="other.toml")
    assert error_of(path).key == "name"
    assert scenes.load(write(('name = "test_scene"', 'name = "renamed"'), name="renamed.toml")).name == "renamed"


def test_scene_error_is_one_line_and_picklable():
    err = SceneError("a.toml", "camera.fov_y", "bad\nvalue\r\n here")
    assert str(err) == "a.toml: camera.fov_y: bad value here"
    assert str(SceneError("a.toml", "", "x")) == "a.toml: x"
    again = pickle.loads(pickle.dumps(err))
    assert str(again) == str(err) and again.key == "camera.fov_y"


def test_numpy_integers_are_accepted_as_overrides(write):
    assert scenes.load(write(), width=np.int64(20)).camera.width == 20


# --- fuzz: any mutation gives a Scene or a SceneError, never a raw exception ------


@settings(max_examples=120, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_files_never_raise_raw_exceptions(write, data):
    raw = bytearray(BASE.encode())
    for _ in range(data.draw(st.integers(1, 3))):
        op = data.draw(st.sampled_from(["flip", "cut", "delete_line", "swap_value"]))
        if op == "flip" and raw:
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
        elif op == "cut":
            raw = raw[: data.draw(st.integers(0, len(raw)))]
        elif op == "delete_line":
            lines = raw.split(b"\n")
            del lines[data.draw(st.integers(0, len(lines) - 1))]
            raw = bytearray(b"\n".join(lines))
        else:
            lines = raw.split(b"\n")
            i = data.draw(st.integers(0, len(lines) - 1))
            if b"=" in lines[i]:
                value = data.draw(st.sampled_from([b"-1", b"0", b"true", b'"x"', b"[]", b"[1, 2]", b"1e400", b"nan", b"{}"]))
                lines[i] = lines[i].split(b"=")[0] + b"= " + value
            raw = bytearray(b"\n".join(lines))
    path = write(text=bytes(raw))
    try:
        scenes.load(path)
    except SceneError as err:
        assert "\n" not in str(err) and str(err).startswith(str(path))
        assert "internal error" not in str(err), str(err)
