"""Albedo textures on the ground truth's side: penumbra's decoding of texture files
against Mitsuba's, the conversion's texture coordinates (penumbra's (u, v) is Mitsuba's
(u, 1 − v)) and filters, the Python Blinn-Phong BSDF with a texture, and the cache keys
of textured scenes."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from scenes import library, load
from scenes.files import write_exr

#: How far penumbra's 8-bit sRGB decoding (scenes.textures: the IEC curve, rounded to
#: float32) may be from Mitsuba's, relatively. Mitsuba 3.9 keeps 8-bit bitmaps as bytes
#: and decodes each texel it reads with Dr.Jit's float32 rational approximation of the
#: curve (drjit/color.h, srgb_to_linear), which is up to 2.4e-6 off the exact curve.
SRGB_RTOL = 3e-6

W, H = 8, 4  # a texture whose rows and columns cannot be confused

SCENE = """\
name = "textured_plane"
purpose = "A textured plane seen from above."

[camera]
origin = [0.01, 3, 0.02]
target = [0, 0, 0]
up = [0, 0, -1]
fov_y = 60
near = 0.1
far = 10
width = 16
height = 16

[materials.floor]
texture = {{ type = "file", file = "t.exr", filter = "{filter}", wrap = "{wrap}" }}
{extra}

[[lights]]
type = "directional"
direction = [0, -1, 0]
irradiance = [1, 1, 1]

[[objects]]
name = "floor"
shape = "plane"
material = "floor"
size = [2, 2]
"""


@pytest.fixture(scope="module")
def mi():
    from harness.cli_common import activate_mitsuba

    module, _ = activate_mitsuba()
    return module


def _image(seed=0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.05, 0.95, (H, W, 3)).astype(np.float32)


def _scene(folder, filter="nearest", wrap="repeat", extra=""):
    folder.mkdir(parents=True, exist_ok=True)
    write_exr(folder / "t.exr", _image())
    path = folder / "textured.toml"
    path.write_text(SCENE.format(filter=filter, wrap=wrap, extra=extra))
    return load(path)


def _rows(color) -> np.ndarray:
    """A JIT Color3f of K lanes as (K, 3)."""
    return np.asarray(color, np.float64).reshape(3, -1).T


def _eval_many(mi, texture, u, v):
    """A Mitsuba texture at Mitsuba coordinates (u, v) (arrays): (K, 3)."""
    import drjit as dr

    si = dr.zeros(mi.SurfaceInteraction3f, len(u))
    si.uv = mi.Point2f(np.asarray(u, np.float32), np.asarray(v, np.float32))
    return _rows(texture.eval(si))


def _centres():
    i, j = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    return i.ravel(), j.ravel()


# -- decoding ------------------------------------------------------------------------


@pytest.mark.mitsuba
def test_penumbra_decodes_an_8bit_png_as_mitsuba_does(mi, tmp_path):
    """read_texture (sRGB-decoded) against Mitsuba's bitmap of the same PNG (not raw,
    nearest) at the texel centres: Mitsuba's uv.y = 0 is the picture's top row."""
    from PIL import Image

    from scenes.textures import read_texture

    codes = np.random.default_rng(1).integers(0, 256, (H, W, 3), dtype=np.uint8)
    codes[0, :3] = [[0, 0, 0], [255, 255, 255], [10, 128, 250]]  # the curve's linear part, its ends
    Image.fromarray(codes).save(tmp_path / "t.png")
    ours = read_texture(str(tmp_path / "t.png"))
    texture = mi.load_dict({"type": "bitmap", "filename": str(tmp_path / "t.png"), "filter_type": "nearest"})
    i, j = _centres()
    theirs = _eval_many(mi, texture, (j + 0.5) / W, (i + 0.5) / H).reshape(H, W, 3)
    assert ours.shape == (H, W, 3) and ours.dtype == np.float32
    assert np.allclose(ours, theirs, rtol=SRGB_RTOL, atol=0), np.abs(ours - theirs).max()
    assert theirs[0, 0].max() == 0 and theirs[0, 1].min() == 1


# -- the conversion --------------------------------------------------------------------


def _hits(mi, mi_scene, points):
    """Surface interactions of vertical rays down onto world points (K, 3)."""
    p = np.asarray(points, np.float32)
    ray = mi.Ray3f(mi.Point3f(p[:, 0], p[:, 1] + 1.0, p[:, 2]), mi.Vector3f(0.0, -1.0, 0.0))
    si = mi_scene.ray_intersect(ray)
    assert np.asarray(si.is_valid()).all()
    return si


def _plane_point(u, v, size=2.0):
    """The world point of the TOML plane (size × size, y = 0) at penumbra's (u, v)
    (scenes.shapes.plane: u along +x, v along −z)."""
    return np.column_stack([(u - 0.5) * size, np.zeros_like(u), (0.5 - v) * size])


@pytest.mark.mitsuba
@pytest.mark.parametrize("filter", ["nearest", "bilinear", "trilinear"])
def test_the_reference_reads_texel_ij_at_penumbras_uv(mi, tmp_path, filter):
    """to_mitsuba's diffuse reflectance on a plane, through the mesh's interpolated
    texture coordinates, is texel (i, j) at penumbra's (u, v) = ((j + ½)/W, 1 − (i + ½)/H)
    (every filter returns the texel at its centre), and the material's own float32 pixels."""
    from harness.mitsuba_scene import to_mitsuba

    scene = _scene(tmp_path, filter)
    mi_scene = to_mitsuba(mi, scene, tmp_path / "work")
    i, j = _centres()
    u, v = (j + 0.5) / W, 1.0 - (i + 0.5) / H
    si = _hits(mi, mi_scene, _plane_point(u, v))
    assert np.allclose(np.asarray(si.uv).T, np.column_stack([u, 1 - v]), atol=1e-5)  # Mitsuba's (u, 1 − v)
    got = _rows(si.bsdf().eval_diffuse_reflectance(si))
    assert np.allclose(got, _image()[i, j], rtol=1e-5, atol=1e-6)
    # between texel centres the filters part: nearest keeps the texel, the others mix
    si = _hits(mi, mi_scene, _plane_point(u + 0.25 / W, v - 0.25 / H))
    got = _rows(si.bsdf().eval_diffuse_reflectance(si))
    same = np.isclose(got, _image()[i, j], rtol=1e-5, atol=1e-6).all(axis=1)
    assert same.all() if filter == "nearest" else not same.any()


@pytest.mark.mitsuba
@pytest.mark.parametrize("wrap", ["repeat", "clamp", "mirror"])
def test_the_reference_wraps_texture_coordinates_as_the_texture_says(mi, tmp_path, wrap):
    """Texture coordinates beyond [0, 1] (the plane's UVs doubled: u in [0, 2]) read
    texel column j + W (repeat: j, clamp: W − 1, mirror: W − 1 − j)."""
    from harness.mitsuba_scene import to_mitsuba

    scene = _scene(tmp_path, "nearest", wrap)
    (floor,) = scene.objects
    mesh = dataclasses.replace(floor.mesh, uvs=floor.mesh.uvs * np.array([2.0, 1.0]))
    scene = dataclasses.replace(scene, objects=(dataclasses.replace(floor, mesh=mesh),))
    mi_scene = to_mitsuba(mi, scene, tmp_path / "work")
    i, j = _centres()
    u, v = 1.0 + (j + 0.5) / W, 1.0 - (i + 0.5) / H
    si = _hits(mi, mi_scene, _plane_point(u / 2.0, v))
    got = _rows(si.bsdf().eval_diffuse_reflectance(si))
    column = {"repeat": j, "clamp": np.full_like(j, W - 1), "mirror": W - 1 - j}[wrap]
    assert np.allclose(got, _image()[i, column], rtol=1e-5, atol=1e-6)


@pytest.mark.mitsuba
def test_blinn_phong_takes_a_texture_for_its_albedo(mi, tmp_path):
    """The Python BSDF evaluates its albedo texture at the hit: at wi = wo = n,
    f·cos = albedo/π + specular·(e + 8)/(8π)."""
    from harness.mitsuba_scene import to_mitsuba

    scene = _scene(tmp_path, "nearest", extra="specular = [0.1, 0.2, 0.3]\nexponent = 8")
    mi_scene = to_mitsuba(mi, scene, tmp_path / "work")
    i, j = _centres()
    si = _hits(mi, mi_scene, _plane_point((j + 0.5) / W, 1.0 - (i + 0.5) / H))
    si.wi = mi.Vector3f(0.0, 0.0, 1.0)
    value = _rows(si.bsdf().eval(mi.BSDFContext(), si, mi.Vector3f(0.0, 0.0, 1.0)))
    albedo = np.pi * value - np.array([0.1, 0.2, 0.3]) * (8 + 8) / 8
    assert np.allclose(albedo, _image()[i, j], rtol=1e-4, atol=1e-5)
    img = np.asarray(mi.render(mi_scene, spp=4, seed=1))
    assert np.isfinite(img).all() and img.max() > 0


@pytest.mark.mitsuba
def test_untextured_objects_get_no_texture_coordinates(mi, tmp_path):
    """Only the objects of textured materials carry texture coordinates to Mitsuba."""
    from harness.mitsuba_scene import to_mitsuba

    scene = load("box_on_plane", width=8, height=8)
    mi_scene = to_mitsuba(mi, scene, tmp_path / "work")
    meshes = [s for s in mi_scene.shapes() if s.id().startswith("obj")]
    assert meshes and not any(m.has_vertex_texcoords() for m in meshes)
    textured = to_mitsuba(mi, _scene(tmp_path), tmp_path / "work")
    assert [s.has_vertex_texcoords() for s in textured.shapes() if s.id().startswith("obj")] == [True]


# -- cache keys --------------------------------------------------------------------------


def _committed_payload(scene) -> dict:
    """scene_payload as it was before textures (its committed form): what the keys of
    every untextured scene must stay."""
    fields = ("name", "albedo", "specular", "exponent", "mirror")
    return {
        "camera": dataclasses.asdict(scene.camera),
        "lights": [{"type": type(light).__name__, **dataclasses.asdict(light)} for light in scene.lights],
        "materials": {name: {f: getattr(m, f) for f in fields} for name, m in sorted(scene.materials.items())},
        "objects": [{"material": o.material, "positions": o.mesh.positions, "triangles": o.mesh.triangles,
                     "normals": o.mesh.normals} for o in scene.objects],
        "environment": None if scene.environment is None else scene.environment.image,
    }


def _untextured(scene) -> bool:
    return all(m.texture is None for m in scene.materials.values())


@pytest.mark.parametrize("name", [n for n, _ in library() if _untextured(load(n, width=8, height=8))])
def test_untextured_scenes_keep_their_cache_keys(name):
    from harness.cache import cache_key
    from harness.reference import CENTRE, REFERENCE_VERSION, ReferenceSettings, reference_key, scene_payload

    scene = load(name, width=32, height=32)
    payload = scene_payload(scene)
    assert cache_key(payload) == cache_key(_committed_payload(scene))
    assert all("texture" not in m for m in payload["materials"].values())
    assert all("uvs" not in o for o in payload["objects"])
    settings = ReferenceSettings(spp=8, seeds=2, max_depth=2, mirror_recursion=1)
    assert reference_key(scene, settings, "llvm_ad_rgb", "3.9.1") == cache_key({
        "kind": "reference", "version": REFERENCE_VERSION, "scene": _committed_payload(scene), "spp": 8, "seeds": 2,
        "max_depth": 2, "variant": "llvm_ad_rgb", "mitsuba": "3.9.1", **CENTRE})


def test_the_cache_key_follows_the_texels_filter_wrap_and_uvs(tmp_path):
    from harness.cache import cache_key
    from harness.reference import scene_payload

    scene = _scene(tmp_path, "trilinear")
    key = cache_key(scene_payload(scene))
    material = scene.materials["floor"]
    texture = material.texture

    def with_texture(**changes):
        textured = dataclasses.replace(material, texture=dataclasses.replace(texture, **changes))
        return dataclasses.replace(scene, materials={"floor": textured})

    texel = texture.image.copy()
    texel[1, 2, 0] += 0.01
    (floor,) = scene.objects
    shifted = dataclasses.replace(floor, mesh=dataclasses.replace(floor.mesh, uvs=floor.mesh.uvs + 0.125))
    variants = {"texel": with_texture(image=texel), "filter": with_texture(filter="bilinear"),
                "wrap": with_texture(wrap="mirror"), "uvs": dataclasses.replace(scene, objects=(shifted,))}
    keys = {what: cache_key(scene_payload(s)) for what, s in variants.items()}
    assert key not in keys.values() and len(set(keys.values())) == len(keys), keys
    # how the texture was made (kind, parameters, path) is not what it is
    assert cache_key(scene_payload(with_texture(path="elsewhere.exr", params={}))) == key
    assert "uvs" in scene_payload(scene)["objects"][0]
