"""Mitsuba 3 XML scenes in (scenes.mitsuba_xml): a Cornell box written here, imported,
against Mitsuba rendering the very XML file."""
from __future__ import annotations

import numpy as np
import pytest

from scenes import SceneError, load

pytestmark = pytest.mark.mitsuba

CORNELL = """<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="39.3"/> <string name="fov_axis" value="x"/>
    <float name="near_clip" value="0.1"/>
    <!-- off-centre by a fraction of a pixel: centred, the floor-wall seams run exactly
         through pixel centres, where which of two touching surfaces a ray hits is a tie -->
    <transform name="to_world"><lookat origin="0.0137, 1, 3.4" target="0.0137, 1, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{h}"/></film>
  </sensor>
  <bsdf type="twosided" id="white"><bsdf type="diffuse"><rgb name="reflectance" value="0.73, 0.73, 0.73"/></bsdf></bsdf>
  <bsdf type="twosided" id="red"><bsdf type="diffuse"><rgb name="reflectance" value="0.63, 0.065, 0.05"/></bsdf></bsdf>
  <bsdf type="twosided" id="green"><bsdf type="diffuse"><rgb name="reflectance" value="0.14, 0.45, 0.091"/></bsdf></bsdf>
  <!-- rectangles span [-1, 1]^2 in xy, normal +z; the walls face away from the room on purpose: twosided -->
  <shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="90"/><translate y="0"/></transform><ref id="white"/></shape>
  <shape type="rectangle" id="ceiling"><transform name="to_world"><rotate x="1" angle="90"/><translate y="2"/></transform><ref id="white"/></shape>
  <shape type="rectangle" id="back"><transform name="to_world"><translate z="-1" y="1"/></transform><ref id="white"/></shape>
  <shape type="rectangle" id="left"><transform name="to_world"><rotate y="1" angle="90"/><translate x="-1" y="1"/></transform><ref id="red"/></shape>
  <shape type="rectangle" id="right"><transform name="to_world"><rotate y="1" angle="90"/><translate x="1" y="1"/></transform><ref id="green"/></shape>
  <shape type="cube" id="short"><transform name="to_world"><scale x="0.3" y="0.3" z="0.3"/><rotate y="1" angle="-17"/><translate x="0.33" y="0.3" z="0.37"/></transform><ref id="white"/></shape>
  <shape type="cube" id="tall"><transform name="to_world"><scale x="0.3" y="0.6" z="0.3"/><rotate y="1" angle="18"/><translate x="-0.34" y="0.6" z="-0.29"/></transform><ref id="white"/></shape>
  <shape type="rectangle" id="lamp">
    <transform name="to_world"><scale x="0.24" y="0.19"/><rotate x="1" angle="90"/><translate y="1.98"/></transform>
    <emitter type="area"><rgb name="radiance" value="17, 12, 4"/></emitter>
  </shape>
</scene>
"""


@pytest.fixture
def cornell(tmp_path):
    path = tmp_path / "cbox.xml"
    path.write_text(CORNELL.format(w=48, h=48))
    return path


def test_the_cornell_box_is_imported_as_written(cornell):
    from scenes.model import RectLight

    scene = load(cornell)
    cam = scene.camera
    assert (cam.width, cam.height) == (48, 48) and cam.origin == pytest.approx((0.0137, 1.0, 3.4))
    assert cam.fov_y == pytest.approx(39.3, rel=1e-5)  # square film: the x fov is the y fov
    assert cam.far < 100  # fitted to the geometry, not Mitsuba's 10⁴
    assert [o.name for o in scene.objects] == ["floor", "ceiling", "back", "left", "right", "short", "tall"]
    assert [len(o.mesh.triangles) for o in scene.objects] == [2] * 5 + [12, 12]
    (lamp,) = scene.lights
    assert isinstance(lamp, RectLight) and lamp.radiance == (17.0, 12.0, 4.0)
    assert np.allclose(lamp.normal, [0, -1, 0]) and np.allclose(lamp.position, [0, 1.98, 0])
    assert scene.materials["red"].albedo == pytest.approx((0.63, 0.065, 0.05))
    # twosided walls turned to face the camera (penumbra's BRDFs are one-sided)
    for o in scene.objects[:5]:
        p = o.mesh.positions[o.mesh.triangles[0]]
        n = np.cross(p[1] - p[0], p[2] - p[0])
        assert np.dot(n, np.asarray(cam.origin) - p.mean(axis=0)) > 0, o.name
    assert load(cornell, width=32, height=24).camera.width == 32


def test_the_reference_of_the_imported_box_agrees_with_mitsuba_rendering_the_xml(cornell, tmp_path):
    """penumbra's reference of the imported scene and Mitsuba's own render of the XML
    file (its BSDFs and emitter, the same pixel-centre rays and estimator): relMSE within
    2× the two renders' noise floors together."""
    error, floors = _against_mitsuba_rendering_the_xml(cornell, tmp_path)
    assert error <= 2.0 * floors, (error, floors)


def test_every_technique_runs_on_the_imported_box(cornell):
    assert _every_applicable_technique_runs(cornell) >= 6


def test_what_cannot_be_drawn_is_one_line_or_with_approximate_a_listed_substitution(tmp_path):
    glass = CORNELL.format(w=16, h=16).replace(
        '<shape type="cube" id="short">',
        '<shape type="cube" id="short"><bsdf type="dielectric"/></shape><shape type="cube" id="unused">')
    path = tmp_path / "glass.xml"
    path.write_text(glass)
    with pytest.raises(SceneError) as err:
        load(path)
    text = str(err.value)
    assert str(path) in text and "shape 'short'" in text and "SmoothDielectric" in text and "--approximate" in text
    scene = load(path, approximate=True)
    assert "approximated" in scene.purpose and "SmoothDielectric" in scene.purpose
    broken = tmp_path / "broken.xml"
    broken.write_text("<scene version='3.0.0'><shape type='nonsense'/></scene>")
    with pytest.raises(SceneError, match="Mitsuba cannot load it"):
        load(broken)


def test_the_command_line_reads_xml_scenes_and_says_what_it_approximated(penumbra, tmp_path, cornell):
    from clitools import assert_user_error

    r = penumbra("render", cornell, "--technique", "shadow_volume", "--out", tmp_path / "c.png")
    assert r.rc == 0 and (tmp_path / "c.png").is_file(), r.err
    glass = tmp_path / "glass.xml"
    glass.write_text(cornell.read_text().replace('<shape type="cube" id="short">',
                                                 '<shape type="cube" id="short"><bsdf type="dielectric"/>'
                                                 '</shape><shape type="cube" id="unused">'))
    assert_user_error(penumbra("render", glass, "--out", tmp_path / "g.png"), str(glass), "SmoothDielectric",
                      "--approximate")
    r = penumbra("render", glass, "--approximate", "--out", tmp_path / "g.png")
    assert r.rc == 0 and "approximated" in r.err and "SmoothDielectric" in r.err
    empty = tmp_path / "empty.xml"
    empty.write_text('<scene version="3.0.0"/>')
    assert_user_error(penumbra("scenes", empty), str(empty), "no sensor")


# -- bitmap textures -------------------------------------------------------------------

#: penumbra's 8-bit sRGB decoding against Mitsuba's (tests/harness/test_mitsuba_textures.py).
SRGB_RTOL = 3e-6

TEXTURED = """<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="50"/>
    <transform name="to_world"><lookat origin="0.0137, 2.2, 3.3" target="0.0137, 0.3, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{h}"/></film>
  </sensor>
  <bsdf type="diffuse" id="checks">
    <texture type="bitmap" name="reflectance">
      <string name="filename" value="{png}"/>
      <transform name="to_uv"><scale x="2" y="2"/></transform>
    </texture>
  </bsdf>
  <bsdf type="diffuse" id="crate">
    <texture type="bitmap" name="reflectance">
      <string name="filename" value="{png}"/><string name="filter_type" value="nearest"/>
    </texture>
  </bsdf>
  <!-- the floor: a rectangle turned to face +y, textured twice over (to_uv) -->
  <shape type="rectangle" id="floor"><transform name="to_world"><scale x="3" y="3"/><rotate x="1" angle="-90"/></transform><ref id="checks"/></shape>
  <shape type="cube" id="box"><transform name="to_world"><scale value="0.4"/><rotate y="1" angle="25"/><translate x="0.2" y="0.4" z="-0.3"/></transform><ref id="crate"/></shape>
  <shape type="rectangle" id="lamp">
    <transform name="to_world"><scale x="0.5" y="0.4"/><rotate x="1" angle="90"/><translate x="-0.5" y="2.5" z="0.4"/></transform>
    <emitter type="area"><rgb name="radiance" value="12, 11, 9"/></emitter>
  </shape>
</scene>
"""


def _checker_png(path, size=32, squares=4):
    """An 8-bit RGB checkerboard PNG (two colours, one of them in the curve's linear
    part) with a gradient, so that no two texels of a row or column agree by accident."""
    from PIL import Image

    cell = (np.arange(size) * squares) // size
    odd = (cell[:, None] + cell[None, :]) % 2 == 1
    rgb = np.where(odd[..., None], np.array([200, 180, 40]), np.array([30, 60, 8]))
    rgb = rgb + np.arange(size)[None, :, None] // 4 + 2 * (np.arange(size)[:, None, None] // 8)
    Image.fromarray(rgb.astype(np.uint8)).save(path)
    return path


@pytest.fixture
def textured(tmp_path):
    _checker_png(tmp_path / "checks.png")
    path = tmp_path / "textured.xml"
    path.write_text(TEXTURED.format(w=48, h=48, png="checks.png"))
    return path


def _mitsuba_texels(mi, filename, raw=False):
    """Mitsuba's own evaluation of a bitmap file at its texel centres (nearest): (H, W, 3)."""
    import drjit as dr

    texture = mi.load_dict({"type": "bitmap", "filename": str(filename), "filter_type": "nearest", "raw": raw})
    h, w = np.asarray(mi.traverse(texture)["data"]).shape[:2]
    i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    si = dr.zeros(mi.SurfaceInteraction3f, h * w)
    si.uv = mi.Point2f(((j.ravel() + 0.5) / w).astype(np.float32), ((i.ravel() + 0.5) / h).astype(np.float32))
    return np.asarray(texture.eval(si), np.float32).reshape(3, -1).T.reshape(h, w, 3)


def test_a_bitmap_reflectance_is_imported_as_a_texture(textured):
    """The floor's and the box's bitmaps: the pixels Mitsuba evaluates (penumbra's own
    decoding of the PNG to Mitsuba's precision), the filter and wrap each one has, the
    file; the rectangle's texture coordinates with to_uv baked in and v flipped (its
    corner (−1, −1) is Mitsuba's uv (0, 0): penumbra's (0, 1), scaled by to_uv's 2)."""
    from harness.cli_common import activate_mitsuba
    from scenes.textures import read_texture, texture_mean

    mi, _ = activate_mitsuba()
    scene = load(textured)
    floor, box = scene.objects
    checks, crate = scene.material_of(floor), scene.material_of(box)
    png = str(textured.parent / "checks.png")
    for material, filt in ((checks, "bilinear"), (crate, "nearest")):
        t = material.texture
        assert (t.kind, t.filter, t.wrap, t.path, t.params) == ("file", filt, "repeat", png, {"file": "checks.png"})
        assert t.image.shape == (32, 32, 3) and t.image.dtype == np.float32 and not t.image.flags.writeable
        assert np.allclose(t.image, read_texture(png), rtol=SRGB_RTOL, atol=0)
        assert np.allclose(t.image, _mitsuba_texels(mi, png), rtol=1e-7, atol=0)
        assert material.albedo == pytest.approx(texture_mean(t))
    corners = np.array([[0, 1], [2, 1], [2, -1], [0, -1]], float)  # Mitsuba (0,0) (1,0) (1,1) (0,1) × 2, v flipped
    assert floor.mesh.uvs is not None and np.allclose(floor.mesh.uvs, corners)
    assert box.mesh.uvs is not None and box.mesh.uvs.shape == (24, 2)


@pytest.mark.parametrize("filt, wrap", [("nearest", "clamp"), ("bilinear", "mirror"), ("nearest", "repeat"),
                                        ("bilinear", "clamp")])
def test_an_obj_with_texture_coordinates_keeps_them_and_the_bitmaps_settings(tmp_path, filt, wrap):
    """A linear (raw) EXR bitmap on an OBJ with vt: the EXR's float32 pixels exactly,
    its filter and wrap mode as the XML says, and the file's vt as written (Mitsuba's
    OBJ loader flips v, the import flips it back) — beyond [0, 1] too."""
    from scenes.files import write_exr

    image = np.random.default_rng(3).uniform(0.0, 1.0, (5, 7, 3)).astype(np.float32)
    write_exr(tmp_path / "t.exr", image)
    vt = np.array([[-0.3, 0.1], [1.7, 0.2], [1.4, 2.25], [0.05, 0.9]])
    (tmp_path / "quad.obj").write_text(
        "v -1 0 1\nv 1 0 1\nv 1 0 -1\nv -1 0 -1\n" + "".join(f"vt {float(a)!r} {float(b)!r}\n" for a, b in vt)
        + "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
    xml = CORNELL.format(w=16, h=16).split("  <bsdf")[0] + f"""
  <shape type="obj" id="quad"><string name="filename" value="quad.obj"/>
    <bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" value="t.exr"/>
      <boolean name="raw" value="true"/><string name="filter_type" value="{filt}"/>
      <string name="wrap_mode" value="{wrap}"/></texture></bsdf></shape>
  <emitter type="point"><point name="position" value="0, 3, 0"/><rgb name="intensity" value="5, 5, 5"/></emitter>
</scene>"""
    (tmp_path / "quad.xml").write_text(xml)
    scene = load(tmp_path / "quad.xml")
    (quad,) = scene.objects
    t = scene.material_of(quad).texture
    assert (t.filter, t.wrap) == (filt, wrap) and np.array_equal(t.image, image)
    p = quad.mesh.positions
    order = [int(np.argmin(np.abs(p - q).sum(axis=1))) for q in ([-1, 0, 1], [1, 0, 1], [1, 0, -1], [-1, 0, -1])]
    assert np.allclose(quad.mesh.uvs[order], vt, atol=1e-6)


def test_a_textured_shape_without_texture_coordinates_and_other_textures(tmp_path, textured):
    """A bitmap on a sphere (penumbra's icosphere has no texture coordinates) is one line,
    or with --approximate the texture's mean albedo; a checkerboard texture stays
    unsupported."""
    sphere = textured.read_text().replace('<shape type="cube" id="box">', '<shape type="sphere" id="box">')
    path = tmp_path / "sphere.xml"
    path.write_text(sphere)
    with pytest.raises(SceneError, match="no texture coordinates") as err:
        load(path)
    assert "shape 'box'" in str(err.value) and "--approximate" in str(err.value)
    scene = load(path, approximate=True)
    ball = scene.objects[1]
    assert ball.material == "crate.mean" and scene.material_of(ball).texture is None and ball.mesh.uvs is None
    assert scene.material_of(ball).albedo == pytest.approx(scene.materials["crate"].albedo)
    assert "mean albedo" in scene.purpose
    checker = textured.read_text().replace(
        '<texture type="bitmap" name="reflectance">\n      <string name="filename" value="checks.png"/>\n      '
        '<transform name="to_uv"><scale x="2" y="2"/></transform>\n    </texture>',
        '<texture type="checkerboard" name="reflectance"/>')
    assert checker != textured.read_text()
    path.write_text(checker)
    with pytest.raises(SceneError, match="checkerboard|color0"):
        load(path)


def test_the_reference_of_an_imported_textured_scene_agrees_with_mitsuba_rendering_the_xml(textured, tmp_path):
    """The issue's acceptance, for a bitmap-textured floor and box under an area light:
    penumbra's reference of the imported scene (its textures re-made from the imported
    pixels) and Mitsuba's own render of the XML file through the same pixel-centre rays
    and estimator agree to within 2× the two renders' noise floors (relMSE)."""
    error, floors = _against_mitsuba_rendering_the_xml(textured, tmp_path)
    print(f"textured acceptance: relMSE {error:.3g}, noise floors together {floors:.3g}")
    assert error <= 2.0 * floors, (error, floors)


def test_every_technique_runs_on_the_imported_textured_scene(textured):
    assert _every_applicable_technique_runs(textured) >= 6


def _against_mitsuba_rendering_the_xml(path, tmp_path):
    """(relMSE, noise floors together) of penumbra's reference of the imported scene
    against Mitsuba's own render of the XML file (its BSDFs, textures and emitters) through
    the same pixel-centre rays and estimator, 4 seeds of 32 spp on Mitsuba's side."""
    from harness.cache import ReferenceCache
    from harness.cli_common import activate_mitsuba
    from harness.metrics import noise_floor, relmse
    from harness.reference import ReferenceSettings, reference
    from harness.transport import centre_render
    from rasterizer.geometry import camera_rays

    mi, _ = activate_mitsuba()
    scene = load(path)
    ref = reference(mi, scene, ReferenceSettings(spp=128, seeds=4), ReferenceCache(tmp_path / "cache"))
    theirs = mi.load_file(str(path))
    cam = scene.camera
    rays = camera_rays(cam).reshape(-1, 3)
    runs = np.stack([centre_render(mi, theirs, rays, cam.origin, 32, 100 + k, 2).reshape(cam.height, cam.width, 3)
                     for k in range(4)])
    mean, var = runs.mean(axis=0), runs.var(axis=0, ddof=1) / len(runs)
    assert mean.max() > 0.1
    error = relmse(ref.mean, mean).value
    assert np.isfinite(error)
    return error, ref.meta["noise_floor"] + noise_floor(mean, var)


def _every_applicable_technique_runs(path):
    from harness.plan import applies
    from rasterizer import registry, render

    scene = load(path, width=24, height=24)
    ran = 0
    for name in sorted(registry()):
        if applies(name, scene.features) is None:
            frame = render(scene, name, {})
            assert np.isfinite(frame.color).all() and frame.color.max() > 0, name
            ran += 1
    return ran
