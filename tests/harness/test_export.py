"""`penumbra export`: a scene as Mitsuba 3 XML that stock Mitsuba loads and renders as
the references' own scene description does."""
from __future__ import annotations

import numpy as np
import pytest

from clitools import assert_user_error
from scenes import library, load

pytestmark = pytest.mark.mitsuba

SIZE = 48


@pytest.fixture(scope="module")
def mi():
    from harness.cli_common import activate_mitsuba

    module, _ = activate_mitsuba()
    return module


def _render(mi, mi_scene, spp=16):
    return np.asarray(mi.render(mi_scene, spp=spp, seed=3), np.float64)


@pytest.mark.parametrize("name", [n for n, _ in library()])
def test_every_library_scene_loads_in_stock_mitsuba(mi, tmp_path, name):
    """Mitsuba's own XML loader takes the file (no penumbra plugin registered for it to
    find: roughplastic stands in for Blinn-Phong), with every object, light and the
    environment, and the camera's image size. Substitutions: Blinn-Phong, and a
    trilinear texture filter (written as bilinear)."""
    from harness.export import export_scene

    scene = load(name, width=SIZE, height=SIZE)
    result = export_scene(scene, tmp_path / f"{name}.xml", spp=4)
    loaded = mi.load_file(str(tmp_path / f"{name}.xml"), optimize=False)  # unmerged: one shape per object
    area = sum(1 for light in scene.lights if type(light).__name__ in ("RectLight", "SphereLight"))
    assert len(loaded.shapes()) == len(scene.objects) + area
    assert len(loaded.emitters()) == len(scene.lights) + (scene.environment is not None)
    assert tuple(loaded.sensors()[0].film().size()) == (SIZE, SIZE)
    has_phong = any(max(scene.material_of(o).specular) > 0 and not scene.material_of(o).is_mirror
                    for o in scene.objects)
    trilinear = any(scene.material_of(o).texture is not None and scene.material_of(o).texture.filter == "trilinear"
                    for o in scene.objects)
    assert bool(result["substitutions"]) == (has_phong or trilinear)
    assert any("trilinear" in n for n in result["substitutions"]) == trilinear


@pytest.mark.parametrize("name", ["area_light", "grazing_light", "env_mirrors", "mesh_sphere_light"])
def test_the_exported_file_renders_the_references_scene(mi, tmp_path, name):
    """Scenes without Blinn-Phong: the XML (PLY meshes, EXR environment) and
    harness.mitsuba_scene.to_mitsuba's scene render the same image, sample for sample
    (same integrator, sampler and seed)."""
    from harness.export import export_scene
    from harness.mitsuba_scene import to_mitsuba

    scene = load(name, width=SIZE, height=SIZE)
    export_scene(scene, tmp_path / "s.xml", spp=16)
    ours = _render(mi, to_mitsuba(mi, scene, tmp_path / "work", spp=16))
    theirs = _render(mi, mi.load_file(str(tmp_path / "s.xml")))
    assert ours.shape == theirs.shape == (SIZE, SIZE, 3) and ours.max() > 0
    assert np.abs(theirs - ours).max() <= 1e-4 * max(1.0, ours.max())


def test_export_cli_writes_the_xml_and_its_files(penumbra, tmp_path):
    out = tmp_path / "x" / "box.xml"
    r = penumbra("export", "box_on_plane", out, "--width", SIZE, "--height", SIZE, "--json")
    assert r.rc == 0, r.err
    body = r.json()
    assert body["xml"] == str(out) and out.is_file()
    assert all((out.parent / f).is_file() for f in body["files"]) and len(body["files"]) == 2
    assert "roughplastic" in body["substitutions"][0] and "approximated" in out.read_text()
    assert_user_error(penumbra("export", "box_on_plane", tmp_path / "box.txt"), "must end in .xml")
    assert_user_error(penumbra("export", tmp_path / "nope.toml", tmp_path / "a.xml"), "no such scene file")
    assert not (tmp_path / "a.xml").exists()


def _same_texture(o, m, q, n):
    """A material's texture and its object's texture coordinates came back: the very
    pixels (a float32 EXR), its wrap mode and filter (trilinear as bilinear), the UVs to
    the PLY's float32; an untextured one without either."""
    assert (m.texture is None) == (n.texture is None), o.name
    if m.texture is None:
        assert q.mesh.uvs is None, o.name
        return
    assert n.texture.image.dtype == np.float32 and np.array_equal(m.texture.image, n.texture.image), o.name
    assert n.texture.wrap == m.texture.wrap, o.name
    assert n.texture.filter == {"trilinear": "bilinear"}.get(m.texture.filter, m.texture.filter), o.name
    scale = max(1.0, float(np.abs(o.mesh.uvs).max()))
    assert np.allclose(o.mesh.uvs, q.mesh.uvs, rtol=0, atol=2 ** -23 * scale), o.name


TEXTURED = """name = "textured"
purpose = "Checker textures: a floor (trilinear, mirrored) and a box (nearest, clamped)."

[camera]
origin = [0.3, 3, 5]
target = [0, 0.3, 0]
fov_y = 45
near = 0.1
far = 100
width = 48
height = 48

[materials.floor]
texture = { type = "checker", size = 32, squares = 4, filter = "trilinear", wrap = "mirror" }

[materials.crate]
texture = { type = "checker", size = 8, squares = 2, filter = "nearest", wrap = "clamp", color_a = [0.9, 0.5, 0.2] }

[[lights]]
type = "rect"
position = [0, 3, 0]
u = [1, 0, 0]
v = [0, 0, 1]
radiance = [8, 8, 8]

[[objects]]
name = "floor"
shape = "plane"
material = "floor"
size = [6, 6]
rotate = [0, 20, 0]

[[objects]]
name = "crate"
shape = "box"
material = "crate"
size = [1, 1, 1]
translate = [0, 0.5, 0]
rotate = [0, 30, 0]
"""


@pytest.fixture
def textured(tmp_path):
    path = tmp_path / "textured.toml"
    path.write_text(TEXTURED)
    return path


def test_a_textured_scene_exports_its_pixels_uvs_filter_and_wrap(mi, tmp_path, textured):
    """The textures are float32 EXRs beside the XML (raw: no second decoding), the PLYs
    carry Mitsuba's texture coordinates (u, 1 − v), the trilinear filter is listed as
    written bilinear; stock Mitsuba renders the file as the references' own scene
    description does, sample for sample; and the import gives the scene back."""
    from harness.export import export_scene
    from harness.mitsuba_scene import to_mitsuba
    from scenes.files import read_exr

    scene = load(textured)
    result = export_scene(scene, tmp_path / "out" / "t.xml", spp=16)
    exrs = [f for f in result["files"] if f.endswith(".exr")]
    assert len(exrs) == 2 and all((tmp_path / "out" / f).is_file() for f in result["files"])
    assert np.array_equal(read_exr(tmp_path / "out" / exrs[0]), scene.materials["floor"].texture.image)
    assert result["substitutions"] == ["material 'floor': trilinear (mip-mapped) texture filter as bilinear "
                                       "(as the references filter it)"]
    text = (tmp_path / "out" / "t.xml").read_text()
    assert text.count('<texture type="bitmap" name="reflectance">') == 2 and 'name="raw" value="true"' in text
    assert 'value="mirror"' in text and 'value="clamp"' in text and 'value="nearest"' in text
    mesh = mi.load_dict({"type": "ply", "filename": str(tmp_path / "out" / "meshes" / "00_floor.ply")})
    uv = np.asarray(mesh.vertex_texcoords_buffer(), np.float64).reshape(-1, 2)
    floor = scene.objects[0].mesh.uvs
    assert np.allclose(uv, np.column_stack([floor[:, 0], 1 - floor[:, 1]]), atol=1e-7)
    ours = _render(mi, to_mitsuba(mi, scene, tmp_path / "work", spp=16))
    theirs = _render(mi, mi.load_file(str(tmp_path / "out" / "t.xml")))
    assert ours.max() > 0 and np.abs(theirs - ours).max() <= 1e-4 * max(1.0, ours.max())
    back = load(tmp_path / "out" / "t.xml")
    assert [o.name for o in back.objects] == ["floor", "crate"]
    for o, q in zip(scene.objects, back.objects):
        _same_texture(o, scene.material_of(o), q, back.material_of(q))


def _direction(cam):
    d = np.subtract(cam.target, cam.origin)
    return d / np.linalg.norm(d)


@pytest.mark.parametrize("name", [n for n, _ in library()])
def test_toml_to_xml_and_back_is_the_same_scene(mi, tmp_path, name):
    """export, then import (scenes.mitsuba_xml): the same objects (names, roles) and
    triangles (to the PLY's float32), camera, lights, materials, environment pixels and
    features. Blinn-Phong comes back with its
    albedo and exponent but its specular scaled by roughplastic's coating Fresnel (the
    export's documented approximation)."""
    from harness.export import export_scene

    scene = load(name, width=SIZE, height=SIZE)
    export_scene(scene, tmp_path / f"{name}.xml", spp=4)
    back = load(tmp_path / f"{name}.xml")
    a, b = scene.camera, back.camera
    assert (a.width, a.height) == (b.width, b.height) and b.fov_y == pytest.approx(a.fov_y, rel=1e-5)
    assert np.allclose(a.origin, b.origin, atol=1e-5) and np.allclose(_direction(a), _direction(b), atol=1e-6)
    assert b.near == pytest.approx(a.near, rel=1e-6) and b.far <= a.far
    assert len(back.objects) == len(scene.objects)
    for o, q in zip(scene.objects, back.objects):
        scale = max(1.0, float(np.abs(o.mesh.positions).max()))
        assert (q.name, q.role) == (o.name, o.role)  # the role rides in the shape id
        assert np.array_equal(o.mesh.triangles, q.mesh.triangles), o.name
        assert np.allclose(o.mesh.positions, q.mesh.positions, atol=1e-6 * scale), o.name
        assert np.allclose(o.mesh.normals, q.mesh.normals, atol=1e-5), o.name
        m, n = scene.material_of(o), back.material_of(q)
        assert np.allclose(m.albedo, n.albedo, atol=1e-6) and np.allclose(m.mirror, n.mirror, atol=1e-6), o.name
        if max(m.specular) > 0:
            assert n.exponent == pytest.approx(m.exponent, rel=1e-4) and max(n.specular) > 0
        _same_texture(o, m, q, n)
    assert [type(light).__name__ for light in scene.lights] == [type(light).__name__ for light in back.lights]
    for la, lb in zip(scene.lights, back.lights):
        for field in ("position", "u", "v", "direction", "intensity", "radiance", "irradiance"):
            if hasattr(la, field):
                assert np.allclose(getattr(la, field), getattr(lb, field), atol=1e-5), (type(la).__name__, field)
        for field in ("radius", "cutoff_angle", "beam_width"):
            if hasattr(la, field):
                assert getattr(lb, field) == pytest.approx(getattr(la, field), rel=1e-5), field
    assert (scene.environment is None) == (back.environment is None)
    if scene.environment is not None:
        assert np.allclose(scene.environment.image, back.environment.image, rtol=1e-6, atol=1e-7)
    assert back.features == scene.features
