"""Procedural meshes: closed and consistently oriented, unit outward normals, analytic
areas and volumes; transforms; mesh files."""
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scenes import shapes
from scenes.validation import Invalid

CLOSED = [
    ("box", {"size": [1.0, 2.0, 3.0]}),
    ("sphere", {"radius": 1.5}),
    ("sphere", {"radius": 1.0, "rings": 2, "segments": 3}),
    ("icosphere", {"radius": 1.0, "subdivisions": 0}),
    ("icosphere", {"radius": 2.0}),
    ("cylinder", {"radius": 0.5, "height": 2.0}),
    ("torus", {"major_radius": 2.0, "minor_radius": 0.5}),
    ("stairs", {"steps": 1, "width": 1.0, "tread": 1.0, "rise": 1.0}),
    ("stairs", {"steps": 5, "width": 3.0, "tread": 0.5, "rise": 0.3}),
    ("sphere", {"radius": 1.0, "flat": True}),
    ("torus", {"major_radius": 1.0, "minor_radius": 0.2, "flat": True}),
]


def directed_edges(mesh):
    """Counter of directed edges after welding coincident vertices."""
    _, weld = np.unique(np.round(mesh.positions, 9), axis=0, return_inverse=True)
    t = weld.ravel()[mesh.triangles]
    return Counter(map(tuple, np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])))


def is_closed(mesh) -> bool:
    """Every edge used exactly twice, once in each direction."""
    edges = directed_edges(mesh)
    return all(n == 1 and edges.get((b, a)) == 1 for (a, b), n in edges.items())


def signed_volume(mesh) -> float:
    p = mesh.positions[mesh.triangles]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6)


def area(mesh) -> float:
    p = mesh.positions[mesh.triangles]
    return float(np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum() / 2)


# --- structure -------------------------------------------------------------------


@pytest.mark.parametrize("kind,params", CLOSED, ids=lambda x: str(x))
def test_closed_shapes_are_edge_manifold_and_outward(kind, params):
    mesh = shapes.make_shape(kind, params)
    assert is_closed(mesh)
    assert signed_volume(mesh) > 0  # closed + positive volume: wound outwards
    face = mesh.face_normals()
    assert np.allclose(np.linalg.norm(face, axis=1), 1.0)  # no degenerate triangles
    assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1.0)
    # vertex normals agree with the winding
    assert (np.einsum("ijk,ik->ij", mesh.normals[mesh.triangles], face) > 0).all()


@pytest.mark.parametrize("kind,params", CLOSED + [("plane", {"size": [2, 3]})], ids=lambda x: str(x))
def test_dtypes_and_read_only(kind, params):
    mesh = shapes.make_shape(kind, params)
    assert mesh.positions.dtype == np.float64 and mesh.positions.shape[1] == 3
    assert mesh.triangles.dtype == np.int32 and mesh.triangles.shape[1] == 3
    assert mesh.normals.dtype == np.float64 and mesh.normals.shape == mesh.positions.shape
    assert mesh.triangles.min() >= 0 and mesh.triangles.max() < len(mesh.positions)
    for a in (mesh.positions, mesh.triangles, mesh.normals):
        assert not a.flags.writeable


def test_convex_shapes_normals_point_away_from_centre():
    for kind, params in CLOSED[:6]:
        mesh = shapes.make_shape(kind, params)
        centroids = mesh.positions[mesh.triangles].mean(axis=1)
        assert (np.einsum("ij,ij->i", mesh.face_normals(), centroids) > 0).all(), kind


def test_torus_normals_point_away_from_the_tube_axis():
    mesh = shapes.torus(2.0, 0.5)
    ring = mesh.positions * [1, 0, 1]
    tube_centre = 2.0 * ring / np.linalg.norm(ring, axis=1, keepdims=True)
    assert np.allclose(mesh.normals, (mesh.positions - tube_centre) / 0.5)


def test_plane_faces_up_and_subdivides():
    mesh = shapes.plane([4.0, 2.0], subdivisions=3)
    assert mesh.n_triangles == 18
    assert np.allclose(mesh.face_normals(), [0, 1, 0])
    assert np.allclose(mesh.normals, [0, 1, 0])
    assert area(mesh) == pytest.approx(8.0)
    assert np.allclose(np.ptp(mesh.positions, axis=0), [4.0, 0.0, 2.0])
    assert np.allclose(mesh.plane(), [0, 1, 0, 0])
    assert shapes.plane([1, 1]).n_triangles == 2


def test_cylinder_without_caps_is_open():
    mesh = shapes.cylinder(1.0, 1.0, caps=False)
    assert not is_closed(mesh)
    assert mesh.n_triangles == 64
    assert np.allclose(mesh.normals[:, 1], 0.0)


def test_counts():
    assert shapes.box([1, 1, 1]).n_triangles == 12
    assert shapes.sphere(1.0, rings=16, segments=32).n_triangles == 2 * 32 + 2 * 32 * 14
    assert shapes.icosphere(1.0, 2).n_triangles == 320
    assert shapes.torus(2.0, 1.0, 48, 24).n_triangles == 2 * 48 * 24
    assert shapes.stairs(5, 1, 1, 1).n_triangles == 4 + 8 * 5


def test_sphere_poles_have_no_degenerate_triangles():
    mesh = shapes.sphere(1.0, rings=8, segments=12)
    top = mesh.positions[:, 1].argmax()
    assert (mesh.positions[:, 1] == mesh.positions[top, 1]).sum() == 1  # one pole vertex
    assert np.allclose(mesh.positions[top], [0, 1, 0])
    assert (np.linalg.norm(mesh.face_normals(), axis=1) > 0.99).all()


# --- sizes -----------------------------------------------------------------------


def test_analytic_volumes_and_areas():
    r, h, R = 1.3, 2.0, 2.0
    assert signed_volume(shapes.box([1, 2, 3])) == pytest.approx(6.0)
    assert area(shapes.box([1, 2, 3])) == pytest.approx(22.0)
    assert signed_volume(shapes.sphere(r, 64, 128)) == pytest.approx(4 / 3 * np.pi * r**3, rel=3e-3)
    assert area(shapes.sphere(r, 64, 128)) == pytest.approx(4 * np.pi * r**2, rel=3e-3)
    assert signed_volume(shapes.icosphere(r, 5)) == pytest.approx(4 / 3 * np.pi * r**3, rel=3e-3)
    assert signed_volume(shapes.cylinder(r, h, 256)) == pytest.approx(np.pi * r**2 * h, rel=1e-3)
    assert signed_volume(shapes.torus(R, 0.5, 256, 128)) == pytest.approx(2 * np.pi**2 * R * 0.25, rel=1e-3)
    assert area(shapes.torus(R, 0.5, 256, 128)) == pytest.approx(4 * np.pi**2 * R * 0.5, rel=1e-3)
    assert signed_volume(shapes.stairs(5, 3.0, 0.5, 0.3)) == pytest.approx(3.0 * 0.5 * 0.3 * 15)


def test_smooth_normals_are_radial_on_spheres():
    for mesh in (shapes.sphere(2.0), shapes.icosphere(2.0), shapes.torus(1.0, 0.3)):
        assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1.0)
    s = shapes.icosphere(2.0, 3)
    assert np.allclose(s.normals, s.positions / 2.0)


def test_stairs_placement():
    mesh = shapes.stairs(4, 2.0, 0.5, 0.25)
    lo, hi = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
    assert np.allclose(lo, [-1.0, 0.0, -1.0]) and np.allclose(hi, [1.0, 1.0, 1.0])
    # climbs towards -z: the lowest tread (y = 0.25) lies at the front (z > 0.5)
    up = mesh.face_normals()[:, 1] > 0.99
    centroids = mesh.positions[mesh.triangles].mean(axis=1)
    first = up & np.isclose(centroids[:, 1], 0.25)
    assert first.any() and (centroids[first, 2] > 0.5).all()
    assert set(np.round(centroids[up, 1], 6)) == {0.25, 0.5, 0.75, 1.0}


def test_flat_option_unshares_vertices():
    mesh = shapes.make_shape("icosphere", {"radius": 1.0, "subdivisions": 1, "flat": True})
    assert len(mesh.positions) == 3 * mesh.n_triangles
    assert np.allclose(mesh.normals[mesh.triangles[:, 0]], mesh.face_normals())


# --- transforms ------------------------------------------------------------------


def test_compose_transform_order():
    # X first, then Y: +y -> (Rx 90) +z -> (Ry 90) +x
    m = shapes.compose_transform((0, 0, 0), (90, 90, 0), 1.0)
    assert np.allclose(m[:3, :3] @ [0, 1, 0], [1, 0, 0])
    # scale before rotation, translation last
    m = shapes.compose_transform((1, 2, 3), (0, 0, 90), (2, 1, 1))
    assert np.allclose(m @ [1, 0, 0, 1], [1, 4, 3, 1])
    assert m.shape == (4, 4) and np.allclose(m[3], [0, 0, 0, 1])


def test_transform_mesh_moves_positions_and_normals():
    mesh = shapes.box([1, 1, 1])
    m = shapes.compose_transform((0, 5, 0), (0, 0, 90), 1.0)
    out = shapes.transform_mesh(mesh, m)
    assert np.allclose(out.positions, mesh.positions @ m[:3, :3].T + [0, 5, 0])
    assert np.allclose(out.normals, mesh.normals @ m[:3, :3].T)


@settings(max_examples=40, derandomize=True, deadline=None)
@given(
    angles=st.tuples(*[st.floats(-180, 180)] * 3),
    scale=st.tuples(*[st.floats(0.2, 3.0)] * 3),
    signs=st.tuples(*[st.sampled_from([-1.0, 1.0])] * 3),
)
def test_transform_keeps_closed_meshes_outward(angles, scale, signs):
    mesh = shapes.make_shape("torus", {"major_radius": 1.0, "minor_radius": 0.4, "flat": True,
                                        "major_segments": 12, "minor_segments": 8})
    s = np.multiply(scale, signs)
    m = shapes.compose_transform((1.0, -2.0, 0.5), angles, s)
    out = shapes.transform_mesh(mesh, m)
    assert signed_volume(out) == pytest.approx(abs(np.prod(s)) * signed_volume(mesh), rel=1e-9)
    assert np.allclose(np.linalg.norm(out.normals, axis=1), 1.0)
    # flat mesh: the normal matrix must reproduce the transformed face normals
    assert np.allclose(out.normals[out.triangles[:, 0]], out.face_normals(), atol=1e-9)


# --- parameters and files --------------------------------------------------------


@pytest.mark.parametrize("kind,params,key", [
    ("nope", {}, "shape"),
    ("box", {}, "size"),
    ("box", {"size": [1, 1]}, "size"),
    ("box", {"size": [1, -1, 1]}, "size"),
    ("sphere", {"radius": 0}, "radius"),
    ("sphere", {"radius": True}, "radius"),
    ("sphere", {"radius": 1, "segments": 2}, "segments"),
    ("sphere", {"radius": 1, "segments": 8.0}, "segments"),
    ("sphere", {"radius": 1, "colour": 1}, "colour"),
    ("torus", {"major_radius": 1, "minor_radius": 1}, "minor_radius"),
    ("cylinder", {"radius": 1, "height": 1, "caps": 1}, "caps"),
    ("plane", {"size": [1, float("nan")]}, "size"),
    ("icosphere", {"radius": 1, "subdivisions": 9}, "subdivisions"),
])
def test_bad_parameters(kind, params, key):
    with pytest.raises(Invalid) as err:
        shapes.make_shape(kind, params)
    assert err.value.key == key


def test_shape_params_fill_defaults():
    assert shapes.shape_params("sphere", {"radius": 2}) == {"radius": 2.0, "rings": 16, "segments": 32, "flat": False}


def write_obj(path):
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 0 -1\nv 0 0 -1\nv 0 1 0\nf 1 2 3 4\nf 1 3 3\n")


def test_mesh_obj_is_triangulated_and_cleaned(tmp_path):
    write_obj(tmp_path / "quad.obj")
    mesh = shapes.make_shape("mesh", {"file": "quad.obj"}, base_dir=tmp_path)
    assert mesh.n_triangles == 2  # the zero-area triangle is dropped
    assert len(mesh.positions) == 4  # the unreferenced vertex is dropped
    assert np.allclose(mesh.normals, [0, 1, 0])
    flat = shapes.make_shape("mesh", {"file": "quad.obj", "smooth": False}, base_dir=tmp_path)
    assert len(flat.positions) == 6


def test_mesh_ply(tmp_path):
    (tmp_path / "t.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    mesh = shapes.make_shape("mesh", {"file": str(tmp_path / "t.ply")})
    assert mesh.n_triangles == 1 and np.allclose(mesh.normals, [0, 0, 1])


@pytest.mark.parametrize("content", [b"v 1 2\nf 1 2 3\n", b"", b"# nothing\n"])
def test_bad_mesh_files(tmp_path, content):
    (tmp_path / "bad.obj").write_bytes(content)
    with pytest.raises(Invalid) as err:
        shapes.make_shape("mesh", {"file": "bad.obj"}, base_dir=tmp_path)
    assert err.value.key == "file"
    with pytest.raises(Invalid, match="no such mesh file"):
        shapes.make_shape("mesh", {"file": "missing.obj"}, base_dir=tmp_path)
