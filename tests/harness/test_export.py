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
    environment, and the camera's image size."""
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
    assert bool(result["substitutions"]) == has_phong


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
