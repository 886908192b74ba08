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
    from harness.cache import ReferenceCache
    from harness.cli_common import activate_mitsuba
    from harness.metrics import noise_floor, relmse
    from harness.reference import ReferenceSettings, reference
    from harness.transport import centre_render
    from rasterizer.geometry import camera_rays

    mi, _ = activate_mitsuba()
    scene = load(cornell)
    ref = reference(mi, scene, ReferenceSettings(spp=128, seeds=4), ReferenceCache(tmp_path / "cache"))
    theirs = mi.load_file(str(cornell))
    cam = scene.camera
    rays = camera_rays(cam).reshape(-1, 3)
    runs = np.stack([centre_render(mi, theirs, rays, cam.origin, 32, 100 + k, 2).reshape(cam.height, cam.width, 3)
                     for k in range(4)])
    mean, var = runs.mean(axis=0), runs.var(axis=0, ddof=1) / len(runs)
    floors = ref.meta["noise_floor"] + noise_floor(mean, var)
    error = relmse(ref.mean, mean).value
    assert mean.max() > 0.1 and np.isfinite(error)
    assert error <= 2.0 * floors, (error, floors)


def test_every_technique_runs_on_the_imported_box(cornell):
    from harness.plan import applies
    from rasterizer import registry, render

    scene = load(cornell, width=24, height=24)
    ran = 0
    for name in sorted(registry()):
        if applies(name, scene.features) is None:
            frame = render(scene, name, {})
            assert np.isfinite(frame.color).all() and frame.color.max() > 0, name
            ran += 1
    assert ran >= 6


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
