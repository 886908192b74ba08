"""User mistakes: each gives exactly one `penumbra: error:` line on stderr naming the
file and key path where there is one, exit code 2, no traceback, and writes nothing
(no output file, no temporary file, no output folder; an existing output is kept)."""
from pathlib import Path

import pytest

from clitools import assert_user_error, copy_scene, library_toml, listing, mutate

BOX = library_toml("box_on_plane")
MESH = library_toml("mesh_sphere_light")


def _render_fails(penumbra, tmp_path, scene, *mentions, extra=()):
    """Render `scene` into tmp_path/out/ and check the error; the output folder exists
    beforehand and must still be empty afterwards."""
    out_dir = tmp_path / "out"
    out_dir.mkdir(exist_ok=True)
    before = listing(tmp_path)
    out = out_dir / "image.png"
    line = assert_user_error(penumbra("render", scene, "--width", 16, "--height", 16, *extra, "--out", out),
                             *mentions)
    assert not out.exists()
    assert listing(tmp_path) == before, "nothing written, no temporary files left"
    return line


# --- bad scene files -----------------------------------------------------------------

# (id, library scene, old bytes, new bytes, key path the message must name)
MUTATIONS = [
    ("syntax_error", BOX, b"fov_y = 45", b"fov_y = = 45", "TOML syntax error"),
    ("duplicate_key", BOX, b"fov_y = 45", b"fov_y = 45\nfov_y = 50", "TOML syntax error"),
    ("unknown_key", BOX, b"rotate = [0.0, 30.0, 0.0]", b"rotate = [0.0, 30.0, 0.0]\ncolour = [1, 0, 0]",
     "objects[1].colour"),
    ("unknown_top_key", BOX, b'purpose = "', b'lens = "pinhole"\npurpose = "', "lens"),
    ("wrong_type_int", BOX, b"width = 256", b'width = "256"', "camera.width"),
    ("wrong_type_float_for_int", BOX, b"height = 256", b"height = 256.0", "camera.height"),
    ("wrong_type_bool", BOX, b"exponent = 32", b"exponent = true", "materials.box.exponent"),
    ("wrong_type_vector", BOX, b"intensity = [40.0, 40.0, 40.0]", b"intensity = 40.0", "lights[0].intensity"),
    ("short_vector", BOX, b"position = [2.0, 5.0, 1.5]", b"position = [2.0, 5.0]", "lights[0].position"),
    ("nan", BOX, b"fov_y = 45", b"fov_y = nan", "camera.fov_y"),
    ("inf_component", BOX, b"intensity = [40.0, 40.0, 40.0]", b"intensity = [inf, 40.0, 40.0]",
     "lights[0].intensity"),
    ("negative_size", BOX, b"size = [1.0, 1.0, 1.0]", b"size = [1.0, -1.0, 1.0]", "objects[1].size"),
    ("negative_width", BOX, b"width = 256", b"width = -256", "camera.width"),
    ("zero_scale", BOX, b"rotate = [0.0, 30.0, 0.0]", b"rotate = [0.0, 30.0, 0.0]\nscale = 0", "objects[1].scale"),
    ("albedo_above_one", BOX, b"albedo = [0.8, 0.3, 0.2]", b"albedo = [0.8, 1.3, 0.2]", "materials.box.albedo"),
    ("far_before_near", BOX, b"far = 100", b"far = 0.05", "camera.far"),
    ("missing_required", BOX, b"near = 0.1\n", b"", "camera.near"),
    ("unknown_material", BOX, b'material = "box"', b'material = "gold"', "objects[1].material"),
    ("unknown_shape", BOX, b'shape = "box"', b'shape = "cube"', "objects[1].shape"),
    ("unknown_feature", BOX, b'"point_light"]', b'"point_light", "caustics"]', "features[2]"),
    ("unknown_light_type", BOX, b'type = "point"', b'type = "laser"', "lights[0].type"),
    ("duplicate_object", BOX, b'name = "box"\nshape', b'name = "floor"\nshape', "objects[1].name"),
    ("non_utf8", BOX, b"the basic hard-shadow case", b"the basic \xff\xfe hard-shadow case", "UTF-8"),
    ("bad_mesh_scale", MESH, b"scale = 1.2", b"scale = [1.2, 1.2]", "objects[1].scale"),
]


@pytest.mark.parametrize("src, old, new, key", [m[1:] for m in MUTATIONS], ids=[m[0] for m in MUTATIONS])
def test_bad_scene_file(penumbra, tmp_path, src, old, new, key):
    copy_scene(src.stem, tmp_path / "scene")  # meshes/ beside it, so only the mutation is wrong
    bad = mutate(src, tmp_path / "scene" / src.name, old, new)
    line = _render_fails(penumbra, tmp_path, bad, str(bad), key)
    assert line.count(str(bad)) == 1


def test_key_path_is_separated_from_file(penumbra, tmp_path):
    """The message reads `<file>: <key.path>: <problem>`."""
    bad = mutate(BOX, tmp_path / "box.toml", b"size = [1.0, 1.0, 1.0]", b"size = [1.0, -1.0, 1.0]")
    line = _render_fails(penumbra, tmp_path, bad)
    assert line.startswith(f"penumbra: error: {bad}: objects[1].size: ")


@pytest.mark.parametrize("cut", ["mid_value", "mid_table_header", "empty", "mid_string"])
def test_truncated_file(penumbra, tmp_path, cut):
    raw = BOX.read_bytes()
    marker = {"mid_value": b"origin = [0.0, 5.", "mid_table_header": b"[materials.fl",
              "mid_string": b'purpose = "A box hov', "empty": b""}[cut]
    at = raw.index(marker) + len(marker) if marker else 0
    bad = tmp_path / "box_on_plane.toml"
    bad.write_bytes(raw[:at])
    key = {"empty": "name"}.get(cut, "TOML syntax error")
    _render_fails(penumbra, tmp_path, bad, str(bad), key)


def test_truncated_mid_utf8_character(penumbra, tmp_path):
    """A file cut inside a multi-byte character is a UTF-8 error, not a crash."""
    src = mutate(BOX, tmp_path / "full.toml", b"hard-shadow", "hard‑shadow".encode())  # U+2011
    raw = src.read_bytes()
    bad = tmp_path / "cut.toml"
    bad.write_bytes(raw[: raw.index("‑".encode()) + 1])
    src.unlink()
    _render_fails(penumbra, tmp_path, bad, str(bad), "UTF-8")


def test_missing_mesh_file(penumbra, tmp_path):
    bad = copy_scene("mesh_sphere_light", tmp_path / "scene", with_meshes=False)
    line = _render_fails(penumbra, tmp_path, bad, str(bad), "objects[1].file", "blob_bunny.obj")
    assert "no such mesh file" in line


def test_mesh_file_pointing_elsewhere(penumbra, tmp_path):
    bad = mutate(MESH, tmp_path / "m.toml", b'file = "meshes/blob_bunny.obj"', b'file = "nowhere/rabbit.obj"')
    _render_fails(penumbra, tmp_path, bad, str(bad), "objects[1].file", "rabbit.obj")


def test_garbage_mesh_file(penumbra, tmp_path):
    scene = copy_scene("mesh_sphere_light", tmp_path / "scene", with_meshes=False)
    (tmp_path / "scene" / "meshes").mkdir()
    (tmp_path / "scene" / "meshes" / "blob_bunny.obj").write_bytes(b"v 0 0 0\nv 1 0 0\nf 1 2 9\n")
    _render_fails(penumbra, tmp_path, scene, str(scene), "objects[1].file")


def test_missing_scene_file(penumbra, tmp_path):
    missing = tmp_path / "nope" / "missing.toml"
    _render_fails(penumbra, tmp_path, missing, str(missing), "no such scene file")


def test_scene_path_is_a_directory(penumbra, tmp_path):
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    _render_fails(penumbra, tmp_path, folder, str(folder))


def test_unknown_scene_name(penumbra, tmp_path):
    line = _render_fails(penumbra, tmp_path, "box_on_plain", "box_on_plain", "unknown library scene")
    assert "box_on_plane" in line, "the message lists the available scenes"


def test_renamed_copy_of_library_scene_loads(penumbra, tmp_path):
    """The name-equals-stem rule is for library files only: a renamed copy loads (a
    control for the tests above, which rely on copies outside the library)."""
    copy = tmp_path / "renamed.toml"
    copy.write_bytes(BOX.read_bytes())
    r = penumbra("render", copy, "--width", 8, "--height", 8, "--out", tmp_path / "ok.png")
    assert r.rc == 0 and r.err == ""
    assert (tmp_path / "ok.png").is_file()


# --- bad command-line values -----------------------------------------------------------

BAD_ARGS = [
    ("width_zero", ["--width", "0"], "--width"),
    ("width_negative", ["--width", "-5"], "--width"),
    ("height_too_big", ["--height", "9000"], "--height"),
    ("width_not_int", ["--width", "abc"], "--width"),
    ("width_float", ["--width", "3.5"], "--width"),
    ("param_without_equals", ["--param", "area_samples"], "area_samples"),
    ("param_empty_key", ["--param", "=4"], "--param"),
    ("param_twice", ["--param", "area_samples=4", "--param", "area_samples=8"], "area_samples"),
    ("unknown_technique", ["--technique", "raytrace"], "raytrace"),
    ("unknown_param", ["--param", "bias=0.1"], "bias"),
    ("param_not_int", ["--param", "area_samples=abc"], "area_samples"),
    ("param_float_for_int", ["--param", "area_samples=1.5"], "area_samples"),
    ("param_zero", ["--param", "area_samples=0"], "area_samples"),
    ("param_zero_json", ["--json", "--param", "area_samples=0"], "area_samples"),  # the error as JSON on stdout
    ("param_too_big", ["--param", "area_samples=100000"], "area_samples"),
    ("param_empty_value", ["--param", "area_samples="], "area_samples"),
    ("unknown_shading", ["--shading", "toon"], "--shading"),
    ("exposure_not_number", ["--exposure", "bright"], "--exposure"),
    ("exposure_nan", ["--exposure", "nan"], "--exposure"),
    ("exposure_inf", ["--exposure", "inf"], "--exposure"),
    ("exposure_overflows", ["--exposure", "2000"], "--exposure"),
]


@pytest.mark.parametrize("extra, mention", [b[1:] for b in BAD_ARGS], ids=[b[0] for b in BAD_ARGS])
def test_bad_render_values(penumbra, tmp_path, extra, mention):
    _render_fails(penumbra, tmp_path, "box_on_plane", mention, extra=extra)


def test_unknown_technique_lists_known(penumbra, tmp_path):
    line = _render_fails(penumbra, tmp_path, "box_on_plane", extra=["--technique", "raytrace"])
    assert "forward" in line


def test_unknown_param_lists_known(penumbra, tmp_path):
    line = _render_fails(penumbra, tmp_path, "box_on_plane", extra=["--param", "bias=0.1"])
    assert "area_samples" in line


@pytest.mark.parametrize("name", ["x.jpg", "x", "x.png.tmp", "x.tiff"])
def test_bad_output_suffix(penumbra, tmp_path, name):
    out = tmp_path / name
    assert_user_error(penumbra("render", "box_on_plane", "--width", 8, "--height", 8, "--out", out),
                      "--out", name)
    assert listing(tmp_path) == []


def test_output_is_a_directory(penumbra, tmp_path):
    out = tmp_path / "d.png"
    out.mkdir()
    assert_user_error(penumbra("render", "box_on_plane", "--width", 8, "--height", 8, "--out", out),
                      str(out), "directory")
    assert listing(tmp_path) == ["d.png"]


@pytest.mark.parametrize("below", ["a.png", "sub/a.png"])
def test_output_folder_is_a_file(penumbra, tmp_path, below):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder")
    out = blocker / below
    assert_user_error(penumbra("render", "box_on_plane", "--width", 8, "--height", 8, "--out", out),
                      "--out", str(out), f"{blocker} is not a folder")
    assert listing(tmp_path) == ["blocker"]
    assert blocker.read_text() == "a file, not a folder"


def test_existing_output_is_kept_on_error(penumbra, tmp_path):
    out = tmp_path / "a.png"
    out.write_bytes(b"previous image")
    bad = mutate(BOX, tmp_path / "bad.toml", b"fov_y = 45", b"fov_y = nan")
    assert_user_error(penumbra("render", bad, "--out", out), str(bad), "camera.fov_y")
    assert out.read_bytes() == b"previous image"
    assert listing(tmp_path) == ["a.png", "bad.toml"]


def test_output_folder_not_created_on_error(penumbra, tmp_path):
    out = tmp_path / "new" / "a.png"
    assert_user_error(penumbra("render", "no_such_scene", "--out", out), "no_such_scene")
    assert not (tmp_path / "new").exists()


# --- failures while writing ----------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".png", ".exr"])
def test_write_failure_leaves_no_temp_file(penumbra, tmp_path, monkeypatch, suffix):
    """An OSError while the image is being written (disk full, say) is one line, exit 2,
    and the half-written temporary file is removed; an existing output is untouched."""
    import OpenEXR
    from PIL import Image

    def fail(path):
        Path(path).write_bytes(b"partial")
        raise OSError(28, "No space left on device")

    if suffix == ".png":
        monkeypatch.setattr(Image.Image, "save", lambda self, fp, *args, **kwargs: fail(fp))
    else:
        class FailingFile:
            def __init__(self, *args):
                pass

            def write(self, path):
                fail(path)

        monkeypatch.setattr(OpenEXR, "File", FailingFile)
    out = tmp_path / f"a{suffix}"
    out.write_bytes(b"keep me")
    assert_user_error(penumbra("render", "box_on_plane", "--width", 8, "--height", 8, "--out", out),
                      str(out), "No space left on device")
    assert out.read_bytes() == b"keep me"
    assert listing(tmp_path) == [f"a{suffix}"]


def test_interrupt_while_writing_leaves_no_temp_file(penumbra, tmp_path, monkeypatch):
    from PIL import Image

    def interrupted(self, fp, *args, **kwargs):
        Path(fp).write_bytes(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(Image.Image, "save", interrupted)
    r = penumbra("render", "box_on_plane", "--width", 8, "--height", 8, "--out", tmp_path / "a.png")
    assert r.rc == 130
    assert r.err.splitlines() == ["penumbra: interrupted"]
    assert listing(tmp_path) == []


# --- the command line itself ------------------------------------------------------------


@pytest.mark.parametrize("argv, mention", [
    (["frobnicate"], "frobnicate"),
    ([], "COMMAND"),
    (["render"], "scene"),
    (["render", "box_on_plane"], "--out"),
    (["render", "--out", "x.png"], "scene"),
    (["render", "box_on_plane", "--out"], "--out"),
    (["scenes", "--bogus"], "--bogus"),
    (["render", "box_on_plane", "--out", "x.png", "extra"], "extra"),
    (["bench"], "what"),
    (["bench", "gpu"], "gpu"),
    (["bench", "raster", "--res", "8"], "--res"),
    (["bench", "raster", "--res", "many"], "--res"),
    (["bench", "raster", "--repeats", "0"], "--repeats"),
    (["bench", "raster", "--case", "teapot"], "teapot"),
], ids=lambda x: "-".join(x) if isinstance(x, list) else None)
def test_bad_command_line(penumbra, tmp_path, monkeypatch, argv, mention):
    monkeypatch.chdir(tmp_path)
    line = assert_user_error(penumbra(*argv), mention)
    assert "penumbra: error: penumbra" not in line, "the program name is not repeated"
    assert listing(tmp_path) == []


# --- what a scene argument can be --------------------------------------------------


@pytest.mark.parametrize("name,content,says", [
    ("folder", None, "is a directory"),
    ("knot.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "is a mesh file, not a scene"),
])
def test_a_scene_argument_that_is_not_a_scene_says_what_one_can_be(penumbra, tmp_path, name, content, says):
    target = tmp_path / name
    if content is None:
        target.mkdir()
    else:
        target.write_text(content)
    line = _render_fails(penumbra, tmp_path, target, str(target), says, "library scene's name", ".toml scene file")
    assert "TOML" not in line and "missing required key" not in line


def test_a_bad_param_names_the_argument_not_the_scene(penumbra, tmp_path):
    line = _render_fails(penumbra, tmp_path, "box_on_plane", "--param bias", "unknown parameter 'bias'",
                         extra=("--param", "bias=0.1"))
    assert "box_on_plane" not in line
    line = _render_fails(penumbra, tmp_path, "box_on_plane", "--param area_samples",
                         extra=("--param", "area_samples=0"))
    assert "box_on_plane" not in line


def test_json_errors_name_the_file_and_the_key(penumbra, tmp_path):
    bad = mutate(BOX, tmp_path / "b.toml", b"fov_y = 45", b"fov_y = 400")
    r = penumbra("render", bad, "--out", tmp_path / "x.png", "--json")
    assert r.rc == 2 and r.err == ""
    assert r.json() == {"error": r.json()["error"], "file": str(bad), "key": "camera.fov_y"}
    assert r.json()["error"].startswith(f"{bad}: camera.fov_y: ")
    r = penumbra("render", "box_on_plane", "--technique", "forward", "--param", "bias=1", "--out", tmp_path / "x.png",
                 "--json")
    assert r.rc == 2 and r.json()["key"] == "--param bias" and r.json()["file"] is None
    assert not (tmp_path / "x.png").exists()
