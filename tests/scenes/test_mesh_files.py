"""Mesh files: a plain OBJ (vertices and triangles only) is read without trimesh, into the
very arrays trimesh's reading gives; anything else is trimesh's."""
from __future__ import annotations

import numpy as np
import pytest

from scenes import shapes, validation
from scenes.loader import LIBRARY_DIR


def _by_trimesh(path, monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(shapes, "_plain_obj", lambda path: None)
        return shapes.load_mesh_file(path)


def _same(a, b):
    for name in ("positions", "triangles", "normals"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)


PLAIN = {
    "unreferenced_vertex": "# comment\nv 0 0 0\nv 9 9 9\nv 1 0 0\nv 0 1 0\n\nf 1 3 4\n",
    "indices_out_of_order": "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 4 3 2\nf 2 3 1\n",
    "duplicate_position": "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 0\nf 1 2 3\nf 4 2 3\n",
    "exponents_and_degenerate": "v 1e-3 -2.5E2 0.1\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 1 2\n",
}


def test_the_library_mesh_reads_as_trimesh_reads_it(monkeypatch):
    path = LIBRARY_DIR / "meshes" / "blob_bunny.obj"
    assert shapes._plain_obj(path) is not None  # the fast path is the one taken
    _same(shapes.load_mesh_file(path), _by_trimesh(path, monkeypatch))


@pytest.mark.parametrize("text", PLAIN.values(), ids=PLAIN.keys())
def test_plain_obj_files_read_as_trimesh_reads_them(tmp_path, monkeypatch, text):
    path = tmp_path / "m.obj"
    path.write_text(text)
    assert shapes._plain_obj(path) is not None
    _same(shapes.load_mesh_file(path), _by_trimesh(path, monkeypatch))


@pytest.mark.parametrize("text", [
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3 4\n",  # a quad: trimesh triangulates
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n",  # normals
    "o thing\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",  # any other statement
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n",  # relative indices
    "v 0 0 0\nv 1 0 0\nf 1 2 9\n",  # out of range: trimesh's error
    "v 0 0 0 1 0 0\nv 1 0 0 1 0 0\nv 0 1 0 1 0 0\nf 1 2 3\n",  # vertex colours
])
def test_anything_else_is_left_to_trimesh(tmp_path, text):
    path = tmp_path / "m.obj"
    path.write_text(text)
    assert shapes._plain_obj(path) is None


def test_an_index_out_of_range_is_still_one_error_naming_the_file(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nf 1 2 9\n")
    with pytest.raises(validation.Invalid) as err:
        shapes.load_mesh_file(path)
    assert err.value.key == "file" and str(path) in err.value.problem


# --- normals from the file ----------------------------------------------------------

_QUAD = "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\n"


def test_obj_vertex_normals_from_the_file_are_used_normalized(tmp_path):
    """`vn` normals (one tilted, one of length 2, one zero) rather than the quad's
    computed ones; a zero normal falls back to the computed one."""
    from scenes.shapes import load_mesh_file, smooth_normals

    path = tmp_path / "quad.obj"
    path.write_text(_QUAD + "vn 0 1 0\nvn 0.6 0.8 0\nvn 0 0 0\nvn 0 2 0\nf 1//1 3//3 2//2\nf 1//1 4//4 3//3\n")
    mesh = load_mesh_file(path)
    computed = smooth_normals(mesh.positions, mesh.triangles)
    by_vertex = {tuple(p): n for p, n in zip(mesh.positions, mesh.normals)}
    assert np.allclose(by_vertex[(1.0, 0.0, 0.0)], [0.6, 0.8, 0.0])
    assert np.allclose(by_vertex[(0.0, 0.0, 1.0)], [0.0, 1.0, 0.0])  # (0, 2, 0) normalized
    k = [i for i, p in enumerate(mesh.positions) if tuple(p) == (1.0, 0.0, 1.0)][0]
    assert np.allclose(mesh.normals[k], computed[k])  # the zero one
    assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1.0)
    flat = load_mesh_file(path, smooth=False)  # smooth = false: face normals whatever the file says
    assert np.allclose(np.abs(flat.normals[:, 1]), 1.0)


def test_ply_normals_from_the_file_are_used(tmp_path):
    import trimesh

    from scenes.shapes import load_mesh_file

    tilted = np.array([[0.0, 1.0, 0.0], [0.6, 0.8, 0.0], [0.0, 0.8, 0.6]])
    mesh = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [1, 0, 1]], faces=[[0, 2, 1]], vertex_normals=tilted,
                           process=False)
    path = tmp_path / "tri.ply"
    path.write_bytes(trimesh.exchange.ply.export_ply(mesh, include_attributes=True))
    assert np.allclose(load_mesh_file(path).normals, tilted, atol=1e-6)


def test_a_mesh_file_without_normals_gets_the_computed_ones(tmp_path):
    from scenes.shapes import load_mesh_file, smooth_normals

    path = tmp_path / "plain.obj"
    path.write_text(_QUAD + "vt 0 0\nf 1/1 3/1 2/1\nf 1/1 4/1 3/1\n")  # not the plain reader's format: trimesh's
    mesh = load_mesh_file(path)
    assert np.allclose(mesh.normals, smooth_normals(mesh.positions, mesh.triangles))


# --- .mtl materials ------------------------------------------------------------------

_MTL = "newmtl red\nKd 0.8 0.1 0.1\nKs 0.2 0.2 0.2\nNs 40\nnewmtl blue\nKd 0.1 0.1 0.8\n"
_TWO_PARTS = ("mtllib m.mtl\n" + _QUAD + "v 2 0 0\nv 2 0 1\n"
              "usemtl red\nf 1 3 2\nf 1 4 3\nusemtl blue\nf 2 5 6\nf 2 6 3\n")


def _mtl_scene(tmp_path, obj_text, mtl_text=_MTL):
    from scenes import load

    (tmp_path / "m.mtl").write_text(mtl_text)
    (tmp_path / "parts.obj").write_text(obj_text)
    text = (LIBRARY_DIR / "mesh_sphere_light.toml").read_text()
    text = text.replace('file = "meshes/blob_bunny.obj"', 'file = "parts.obj"\nmtl = true')
    text = text.replace('name = "mesh_sphere_light"', 'name = "parts"')
    (tmp_path / "s.toml").write_text(text)
    return load(tmp_path / "s.toml")


def test_mtl_materials_split_the_mesh_into_one_object_per_material(tmp_path):
    """mtl = true: Kd → albedo, Ks → specular, Ns → exponent (where Ks is given), one
    object per `usemtl` group, named object/material; the triangles are the file's."""
    scene = _mtl_scene(tmp_path, _TWO_PARTS)
    parts = {o.name: o for o in scene.objects if o.name.startswith("bunny/")}
    assert set(parts) == {"bunny/red", "bunny/blue"}
    red, blue = scene.material_of(parts["bunny/red"]), scene.material_of(parts["bunny/blue"])
    assert red.albedo == pytest.approx((0.8, 0.1, 0.1)) and red.specular == pytest.approx((0.2, 0.2, 0.2))
    assert red.exponent == 40.0
    assert blue.albedo == pytest.approx((0.1, 0.1, 0.8)) and max(blue.specular) == 0.0
    assert all(len(o.mesh.triangles) == 2 for o in parts.values())
    whole = [o for o in scene.objects if o.name.startswith("bunny")]
    assert sum(len(o.mesh.positions) for o in whole) >= 6


def test_faces_without_an_mtl_material_keep_the_objects_own(tmp_path):
    scene = _mtl_scene(tmp_path, _TWO_PARTS.replace("usemtl blue\n", "usemtl nowhere\n"))
    names = {o.name: o.material for o in scene.objects if o.name.startswith("bunny/")}
    assert names["bunny/red"] == "bunny/red"
    (other,) = [m for n, m in names.items() if n != "bunny/red"]
    assert other == "clay"  # the [[objects]] entry's material


def test_an_mtl_value_out_of_range_is_the_files_error(tmp_path):
    from scenes import SceneError

    with pytest.raises(SceneError) as err:
        _mtl_scene(tmp_path, _TWO_PARTS, _MTL.replace("Kd 0.8 0.1 0.1", "Kd 1.8 0.1 0.1"))
    text = str(err.value)
    assert "objects[1].file" in text and "parts.obj" in text and "material 'red'" in text and "albedo" in text
