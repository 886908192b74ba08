"""Albedo textures in scene files: the texture table, texture files (sRGB decoding),
texture coordinates of the shapes, OBJ `vt` and .mtl `map_Kd`, and the errors."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from scenes import loader, shapes
from scenes.loader import SceneError
from scenes.textures import checker, read_texture, srgb_to_linear

SCENE = """
name = "t"
purpose = "t"
[camera]
origin = [0, 3, 4]
target = [0, 0, 0]
fov_y = 45
near = 0.1
far = 100
width = 32
height = 32
[[lights]]
type = "point"
position = [0, 4, 0]
intensity = [10, 10, 10]
"""


def _scene(tmp_path, materials: str, objects: str):
    path = tmp_path / "s.toml"
    path.write_text(SCENE + materials + objects)
    return loader.load(path)


FLOOR = """
[[objects]]
name = "floor"
shape = "{shape}"
material = "m"
{params}
"""


def test_checker_texture_on_a_plane(tmp_path):
    s = _scene(tmp_path, '[materials.m]\ntexture = { type = "checker", size = 8, squares = 2 }\n',
               FLOOR.format(shape="plane", params="size = [2, 2]"))
    m = s.materials["m"]
    assert m.texture.image.shape == (8, 8, 3) and m.texture.filter == "trilinear" and m.texture.wrap == "repeat"
    np.testing.assert_allclose(m.albedo, m.texture.image.reshape(-1, 3).mean(0), rtol=1e-6)
    # the top-left cell is color_a; plane uv: u along +x, v along −z
    assert m.texture.image[0, 0, 0] == pytest.approx(0.8) and m.texture.image[0, 4, 0] == pytest.approx(0.1)
    mesh = s.objects[0].mesh
    corner = np.argmin(mesh.positions[:, 0] - mesh.positions[:, 2])  # x = −1, z = +1: near left
    np.testing.assert_allclose(mesh.uvs[corner], (0.0, 0.0))
    far_right = np.argmax(mesh.positions[:, 0] - mesh.positions[:, 2])
    np.testing.assert_allclose(mesh.uvs[far_right], (1.0, 1.0))


def test_png_texture_is_srgb_decoded(tmp_path):
    rng = np.random.default_rng(0)
    pixels = rng.integers(0, 256, (3, 5, 3), dtype=np.uint8)
    Image.fromarray(pixels).save(tmp_path / "a.png")
    img = read_texture(str(tmp_path / "a.png"))
    assert img.dtype == np.float32 and img.shape == (3, 5, 3)
    c = pixels / 255.0
    want = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(img, want, rtol=1e-6, atol=1e-9)
    assert srgb_to_linear(np.array([0.0, 1.0])).tolist() == [0.0, 1.0]
    Image.fromarray(pixels[..., 0]).save(tmp_path / "grey.png")  # grey → RGB
    np.testing.assert_allclose(read_texture(str(tmp_path / "grey.png"))[..., 2], want[..., 0], rtol=1e-6)


def test_texture_file_in_a_scene_with_filter_and_wrap(tmp_path):
    Image.fromarray(np.full((4, 4, 3), 128, np.uint8)).save(tmp_path / "g.png")
    s = _scene(tmp_path, '[materials.m]\ntexture = { type = "file", file = "g.png", filter = "nearest", '
                         'wrap = "clamp" }\n', FLOOR.format(shape="box", params="size = [1, 1, 1]"))
    t = s.materials["m"].texture
    assert (t.filter, t.wrap, t.path) == ("nearest", "clamp", str(tmp_path / "g.png"))
    assert s.objects[0].mesh.uvs.shape == (24, 2)


@pytest.mark.parametrize("material,objects,key,text", [
    ('[materials.m]\nalbedo = [0.5, 0.5, 0.5]\ntexture = { type = "checker" }\n', "plane", "materials.m.albedo",
     "not both"),
    ('[materials.m]\ntexture = { type = "checker" }\n', "icosphere", "objects[0].material", "no texture coordinates"),
    ('[materials.m]\ntexture = { type = "file", file = "missing.png" }\n', "plane", "materials.m.texture.file",
     "no such texture file"),
    ('[materials.m]\ntexture = { type = "checker", filter = "anisotropic" }\n', "plane",
     "materials.m.texture.filter", "anisotropic"),
    ('[materials.m]\ntexture = { type = "wood" }\n', "plane", "materials.m.texture.type", "wood"),
    ('[materials.m]\ntexture = { type = "checker" }\nmirror = [1, 1, 1]\n', "plane", "materials.m.texture",
     "mirror"),
    ('[materials.m]\nspecular = [0.1, 0.1, 0.1]\n', "plane", "materials.m.albedo", "missing required key"),
])
def test_texture_errors_name_the_key(tmp_path, material, objects, key, text):
    params = {"plane": "size = [2, 2]", "icosphere": "radius = 1"}[objects]
    with pytest.raises(SceneError) as err:
        _scene(tmp_path, material, FLOOR.format(shape=objects, params=params))
    assert err.value.key == key and text in str(err.value)


def test_bad_texture_files_are_one_line_errors(tmp_path):
    import struct
    import zlib

    # a 16-bit RGB PNG (Pillow would read it as 8 bits)
    raw = b"".join(b"\x00" + b"\x00" * 12 for _ in range(2))
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 2, 2, 16, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))
    (tmp_path / "deep.png").write_bytes(png)
    (tmp_path / "junk.png").write_bytes(b"not an image")
    for name, text in (("deep.png", "16-bit"), ("junk.png", "cannot read texture")):
        with pytest.raises(ValueError, match=text):
            read_texture(str(tmp_path / name))


def test_checker_cells():
    img = checker(6, 3, (1, 1, 1), (0, 0, 0))
    assert img[:, :, 0].tolist()[0] == [1, 1, 0, 0, 1, 1]
    assert img[:, :, 0].tolist()[2] == [0, 0, 1, 1, 0, 0]


OBJ = """mtllib m.mtl
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vt 1 0
vt 1 1
vt 0 1
usemtl textured
f 1/1 2/2 3/3
f 1/1 3/3 4/4
"""


def test_obj_vt_and_mtl_map_kd(tmp_path):
    (tmp_path / "q.obj").write_text(OBJ)
    (tmp_path / "m.mtl").write_text("newmtl textured\nKd 1 1 1\nmap_Kd -bm 1 tex/c.png\n")
    (tmp_path / "tex").mkdir()
    pixels = np.zeros((2, 2, 3), np.uint8)
    pixels[0, 1] = 255
    Image.fromarray(pixels).save(tmp_path / "tex" / "c.png")
    mesh = shapes.load_mesh_file(tmp_path / "q.obj")
    assert mesh.uvs is not None
    # uv follows its vertex through trimesh's reindexing
    for p, uv in zip(mesh.positions, mesh.uvs):
        np.testing.assert_allclose(uv, p[:2])
    s = _scene(tmp_path, '[materials.m]\nalbedo = [0.5, 0.5, 0.5]\n',
               FLOOR.format(shape="mesh", params='file = "q.obj"\nmtl = true'))
    mat = s.materials["floor/textured"]
    assert mat.texture is not None and mat.texture.image[0, 1].tolist() == [1.0, 1.0, 1.0]
    assert mat.texture.path == str(tmp_path / "tex" / "c.png")
    # without mtl the file's UVs stay, and a texture can be given in the TOML
    s = _scene(tmp_path, '[materials.m]\ntexture = { type = "checker", size = 4, squares = 2 }\n',
               FLOOR.format(shape="mesh", params='file = "q.obj"'))
    assert s.objects[0].mesh.uvs is not None
