"""Procedural meshes in object space, and the transforms that place them in the world.

Every builder returns a `scenes.model.Mesh`: positions (N, 3) float64, triangles (M, 3)
int32 counter-clockwise seen from outside, unit vertex normals (N, 3) float64; arrays
are read-only. Shapes and their parameters (the names used in scene TOML files):

========== ============================================================================
plane      ``size = [sx, sz]``, ``subdivisions = 1``: an sx × sz quad in the xz-plane,
           centred at the origin, normal +y, split into n × n quads (2·n² triangles).
           Texture coordinates: u = 0 → 1 along +x, v = 0 → 1 along −z (seen from
           above with −z up, the picture upright).
box        ``size = [x, y, z]``: centred at the origin; 4 unshared vertices per face.
           Texture coordinates: each face maps the whole picture.
sphere     ``radius``, ``rings = 16``, ``segments = 32``: UV sphere, axis +y; triangle
           fans at the poles (no degenerate triangles); smooth; closed.
icosphere  ``radius``, ``subdivisions = 2``: subdivided icosahedron; smooth; closed.
cylinder   ``radius``, ``height``, ``segments = 32``, ``caps = true``: axis y, centred;
           smooth sides, flat caps with their own vertices.
torus      ``major_radius``, ``minor_radius``, ``major_segments = 48``,
           ``minor_segments = 24``: in the xz-plane, axis +y; smooth; closed (shared
           seam vertices). Needs minor_radius < major_radius.
stairs     ``steps``, ``width``, ``tread``, ``rise``: a closed solid staircase sitting on
           y = 0, centred in x (extent `width`) and z (depth steps·tread). It climbs
           towards −z: step k (k = 0 lowest) covers z in [D/2 − (k+1)·tread,
           D/2 − k·tread] with its tread at y = (k+1)·rise, so risers face +z; a back
           wall at z = −D/2. Flat faces (unshared vertices per face).
mesh       ``file`` (OBJ, PLY or another format trimesh reads, relative to the scene
           file), ``smooth = true``, ``mtl = false``: zero-area triangles dropped;
           smooth: the file's vertex normals where it has them, else area-weighted
           ones; false: flat. mtl: the loader splits an OBJ by its .mtl materials
           (`load_mtl_parts`). Texture coordinates: the file's (OBJ `vt`, PLY u/v),
           unless a multi-material file is joined into one mesh (use ``mtl``).
========== ============================================================================

Every shape also takes ``flat = false``; true gives unshared vertices with face normals.
The other shapes have no texture coordinates (a textured material on them is an error).
Counts are capped (1024, icosphere subdivisions 7) so that a typo cannot ask for a
billion triangles.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Mapping, Optional, Sequence, Union

import numpy as np

from . import validation as v
from .model import Mesh

_MAX_COUNT = 1024

#: Parameter spec per shape: name -> (checker, default or REQUIRED). `flat` is added
#: to every shape by `shape_params`.
SHAPE_PARAMS: Mapping[str, Mapping[str, tuple]] = MappingProxyType({
    "plane": MappingProxyType({
        "size": (v.vector(2, 0.0, lo_open=True), v.REQUIRED),
        "subdivisions": (v.integer(1, _MAX_COUNT), 1),
    }),
    "box": MappingProxyType({"size": (v.vector(3, 0.0, lo_open=True), v.REQUIRED)}),
    "sphere": MappingProxyType({
        "radius": (v.real(0.0, lo_open=True), v.REQUIRED),
        "rings": (v.integer(2, _MAX_COUNT), 16),
        "segments": (v.integer(3, _MAX_COUNT), 32),
    }),
    "icosphere": MappingProxyType({
        "radius": (v.real(0.0, lo_open=True), v.REQUIRED),
        "subdivisions": (v.integer(0, 7), 2),
    }),
    "cylinder": MappingProxyType({
        "radius": (v.real(0.0, lo_open=True), v.REQUIRED),
        "height": (v.real(0.0, lo_open=True), v.REQUIRED),
        "segments": (v.integer(3, _MAX_COUNT), 32),
        "caps": (v.boolean, True),
    }),
    "torus": MappingProxyType({
        "major_radius": (v.real(0.0, lo_open=True), v.REQUIRED),
        "minor_radius": (v.real(0.0, lo_open=True), v.REQUIRED),
        "major_segments": (v.integer(3, _MAX_COUNT), 48),
        "minor_segments": (v.integer(3, _MAX_COUNT), 24),
    }),
    "stairs": MappingProxyType({
        "steps": (v.integer(1, _MAX_COUNT), v.REQUIRED),
        "width": (v.real(0.0, lo_open=True), v.REQUIRED),
        "tread": (v.real(0.0, lo_open=True), v.REQUIRED),
        "rise": (v.real(0.0, lo_open=True), v.REQUIRED),
    }),
    "mesh": MappingProxyType({
        "file": (v.text(), v.REQUIRED),
        "smooth": (v.boolean, True),
        "mtl": (v.boolean, False),
    }),
})

SHAPES = tuple(SHAPE_PARAMS)


# --- public entry points ---------------------------------------------------------


def param_spec(kind: str) -> dict:
    """The parameter spec of shape `kind` including ``flat``: name -> (checker, default).
    Raises `Invalid` (key "shape") for an unknown kind."""
    if kind not in SHAPE_PARAMS:
        raise v.Invalid("shape", f"unknown shape {kind!r} (expected one of: {', '.join(SHAPES)})")
    return dict(SHAPE_PARAMS[kind], flat=(v.boolean, False))


def shape_params(kind: str, params: Mapping[str, Any]) -> dict:
    """Validate `params` for shape `kind` and fill in defaults (plus ``flat``).

    Raises `scenes.validation.Invalid` with the parameter name as key (`kind` unknown:
    key "shape"; torus with minor_radius >= major_radius: key "minor_radius").
    """
    out = v.parse(params, param_spec(kind))
    if kind == "torus" and out["minor_radius"] >= out["major_radius"]:
        raise v.Invalid("minor_radius", "must be < major_radius (the torus would self-intersect)")
    return out


def make_shape(kind: str, params: Mapping[str, Any], base_dir: Union[str, os.PathLike, None] = None) -> Mesh:
    """The object-space mesh of shape `kind` with `params` (validated by `shape_params`).

    `base_dir` resolves a relative ``file`` of the ``mesh`` shape (default: the current
    directory). Raises `Invalid` for bad parameters or an unreadable mesh file.
    """
    p = shape_params(kind, params)
    flat = p.pop("flat")
    if kind == "mesh":
        mesh = load_mesh_file(resolve_file(p["file"], base_dir), smooth=p["smooth"])
    else:
        mesh = _BUILDERS[kind](**p)
    return flatten(mesh) if flat else mesh


def transform_mesh(mesh: Mesh, matrix: np.ndarray) -> Mesh:
    """`mesh` moved by the affine (4, 4) `matrix`: positions by M, normals by the
    inverse-transpose of its upper 3×3 (renormalised); a mirroring matrix (det < 0)
    flips the winding so that triangles stay counter-clockwise seen from outside."""
    m = np.asarray(matrix, dtype=np.float64)
    linear = m[:3, :3]
    positions = mesh.positions @ linear.T + m[:3, 3]
    normals = _normalize(mesh.normals @ np.linalg.inv(linear))
    triangles = mesh.triangles[:, [0, 2, 1]] if np.linalg.det(linear) < 0 else mesh.triangles
    return _mesh(positions, triangles, normals, mesh.uvs)


def compose_transform(
    translate: Sequence[float] = (0.0, 0.0, 0.0),
    rotate_deg_xyz: Sequence[float] = (0.0, 0.0, 0.0),
    scale: Union[float, Sequence[float]] = 1.0,
) -> np.ndarray:
    """The (4, 4) float64 world-from-object matrix M = T · Rz · Ry · Rx · S.

    Applied to an object: scale first, then rotate about x, then y, then z (degrees,
    right-handed: counter-clockwise looking down the axis), then translate.
    """
    rx, ry, rz = np.radians(np.asarray(rotate_deg_xyz, dtype=np.float64))
    m = np.eye(4)
    m[:3, :3] = _rot(rz, 2) @ _rot(ry, 1) @ _rot(rx, 0) @ np.diag(np.broadcast_to(np.asarray(scale, float), (3,)))
    m[:3, 3] = translate
    return m


def flatten(mesh: Mesh) -> Mesh:
    """`mesh` with unshared vertices (3 per triangle) carrying the face normals (and
    their texture coordinates)."""
    positions = mesh.positions[mesh.triangles].reshape(-1, 3)
    triangles = np.arange(positions.shape[0], dtype=np.int32).reshape(-1, 3)
    normals = np.repeat(mesh.face_normals(), 3, axis=0)
    uvs = None if mesh.uvs is None else mesh.uvs[mesh.triangles].reshape(-1, 2)
    return _mesh(positions, triangles, normals, uvs)


def smooth_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(N, 3) unit area-weighted vertex normals; a vertex with no incident area gets +y."""
    p = positions[triangles]
    face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # length = 2 · area
    acc = np.zeros_like(positions)
    for corner in range(3):
        np.add.at(acc, triangles[:, corner], face)
    return _normalize(acc, fallback=(0.0, 1.0, 0.0))


def load_mesh_file(path: Union[str, os.PathLike], smooth: bool = True) -> Mesh:
    """An OBJ/PLY file as a Mesh (trimesh, ``process=False``; triangulated). Zero-area
    triangles and unreferenced vertices are dropped. The vertex normals are the file's
    where it has them (OBJ `vn`, PLY nx/ny/nz; normalized), else area-weighted from the
    triangles; `smooth=False` gives face normals either way. Raises `Invalid` (key "file").

    An OBJ of nothing but comments, `v x y z` and triangles `f i j k` (plain 1-based
    indices in range) is read here (`_plain_obj`): trimesh and the SciPy it imports take
    most of a second to load, and give the same arrays for such a file."""
    if not os.path.isfile(path):
        raise v.Invalid("file", f"no such mesh file: {os.fspath(path)}")
    _check_text(path)
    plain = _plain_obj(path)
    normals = uvs = None
    if plain is not None:
        positions, triangles = plain
    else:
        positions, triangles, normals, uvs = _trimesh_arrays(path)
    mesh = mesh_from_arrays(positions, triangles, os.fspath(path), normals, uvs)
    return mesh if smooth else flatten(mesh)


def mesh_from_arrays(positions, triangles, name: str, normals=None, uvs=None) -> Mesh:
    """A Mesh from loaded arrays (positions (N, 3), triangles (M, 3), optional vertex
    normals (N, 3) and texture coordinates (N, 2)): checked and cleaned (`_clean`), the
    given normals normalized (`_file_normals`), area-weighted ones where none are given.
    `name` names the source in errors (`Invalid`, key "file")."""
    optional = [None if a is None else np.asarray(a, np.float64) for a in (normals, uvs)]
    positions, triangles, normals, uvs = _clean(np.asarray(positions, np.float64), np.asarray(triangles, np.int64),
                                                name, *optional)
    computed = smooth_normals(positions, triangles)
    return _mesh(positions, triangles, computed if normals is None else _file_normals(normals, computed), uvs)


@dataclass(frozen=True)
class MtlPart:
    """The triangles of one OBJ material (`usemtl`) and that material's .mtl values:
    kd, ks (RGB, as written; kd None: no .mtl entry for these faces), ns (the exponent;
    None where not given), map_kd (the albedo texture's path, resolved; None: none)."""
    name: str
    mesh: Mesh
    kd: tuple
    ks: tuple
    ns: Optional[float]
    map_kd: Optional[str] = None


def load_mtl_parts(path: Union[str, os.PathLike], smooth: bool = True) -> list[MtlPart]:
    """An OBJ split by its materials (trimesh groups the faces by `usemtl`), each part's
    mesh as `load_mesh_file` makes one and its .mtl Kd / Ks / Ns. Raises `Invalid` (key
    "file") for a file that cannot be read."""
    import trimesh

    name = os.fspath(path)
    if not os.path.isfile(path):
        raise v.Invalid("file", f"no such mesh file: {name}")
    _check_text(path)
    loaded = _trimesh_load(path)
    parts = loaded.geometry.items() if isinstance(loaded, trimesh.Scene) else [("", loaded)]
    with_normals = _has_normals(path)
    maps = _mtl_maps(path)
    out = []
    for key, geometry in parts:
        material = getattr(geometry.visual, "material", None)
        values = getattr(material, "kwargs", None) or {}
        mesh = mesh_from_arrays(geometry.vertices, np.asarray(geometry.faces).reshape(-1, 3), name,
                                geometry.vertex_normals if with_normals else None, _uvs(geometry))
        ns = values.get("ns")
        mat_name = str(getattr(material, "name", key) or key or "default")
        out.append(MtlPart(mat_name, mesh if smooth else flatten(mesh),
                           None if "kd" not in values else tuple(float(c) for c in np.ravel(values["kd"])[:3]),
                           tuple(float(c) for c in np.ravel(values.get("ks", (0.0, 0.0, 0.0)))[:3]),
                           None if ns is None else float(np.ravel(ns)[0]), maps.get(mat_name)))
    return out


def _uvs(geometry) -> Optional[np.ndarray]:
    """A trimesh geometry's per-vertex texture coordinates (N, 2), or None."""
    uv = getattr(geometry.visual, "uv", None) if getattr(geometry.visual, "kind", None) == "texture" else None
    if uv is None or np.shape(uv) != (len(geometry.vertices), 2):
        return None
    return np.asarray(uv, np.float64)


def _mtl_maps(obj_path) -> dict[str, str]:
    """{material name: its map_Kd file, resolved against the .mtl's folder} of the .mtl
    files an OBJ names (`mtllib`); options before the file name (-bm, -s …) are skipped:
    the name is the last field."""
    folder = os.path.dirname(os.fspath(obj_path))
    maps: dict[str, str] = {}
    try:
        with open(obj_path, encoding="utf-8") as f:
            libs = [line.split(None, 1)[1].strip() for line in f if line.startswith("mtllib ")]
        for lib in libs:
            lib_path = os.path.join(folder, lib)
            if not os.path.isfile(lib_path):
                continue
            current = None
            with open(lib_path, encoding="utf-8", errors="replace") as f:
                for line in f:
                    fields = line.split()
                    if fields[:1] == ["newmtl"] and len(fields) > 1:
                        current = " ".join(fields[1:])
                    elif fields[:1] and fields[0].lower() == "map_kd" and len(fields) > 1 and current is not None:
                        maps[current] = os.path.join(os.path.dirname(lib_path), fields[-1])
    except OSError:
        return {}
    return maps


def _trimesh_arrays(path):
    """(positions, triangles, the file's vertex normals or None, its texture coordinates
    or None) via trimesh. Loaded without `force="mesh"`, which drops a file's normals; a
    file of several meshes is joined into one (its normals, if any, recomputed; its
    texture coordinates dropped: trimesh repacks them into an atlas of its own)."""
    import trimesh  # lazy: only other mesh files need it

    loaded = _trimesh_load(path)
    joined = not isinstance(loaded, trimesh.Trimesh)
    if joined:
        loaded = _trimesh_load(path, force="mesh")
    normals = uvs = None
    try:
        if not joined and _has_normals(path):
            normals = np.asarray(loaded.vertex_normals, np.float64)
        if not joined:
            uvs = _uvs(loaded)
        positions = np.asarray(loaded.vertices, dtype=np.float64)
        triangles = np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3)
    except Exception as exc:  # trimesh computes some of these lazily, and raises anything
        raise v.Invalid("file", f"cannot read mesh {os.fspath(path)}: {type(exc).__name__}: {exc}") from None
    if normals is not None and normals.shape != positions.shape:
        normals = None
    return positions, triangles, normals, uvs


def _trimesh_load(path, **options):
    """trimesh.load(path, process=False, **options); its failures are `Invalid` (key "file")."""
    import trimesh

    try:
        return trimesh.load(os.fspath(path), process=False, **options)
    except Exception as exc:  # trimesh raises anything from IndexError to ImportError
        raise v.Invalid("file", f"cannot read mesh {os.fspath(path)}: {type(exc).__name__}: {exc}") from None


def _has_normals(path) -> bool:
    """Whether the file stores vertex normals: an OBJ's `vn` lines, a PLY's nx property."""
    name = os.fspath(path).lower()
    try:
        if name.endswith(".obj"):
            with open(path, encoding="utf-8") as f:
                return any(line.startswith("vn ") for line in f)
        if name.endswith(".ply"):
            with open(path, "rb") as f:
                header = f.read(1 << 16).split(b"end_header", 1)[0]
            return any(line.split()[-1:] == [b"nx"] for line in header.splitlines() if line.startswith(b"property"))
    except (OSError, UnicodeDecodeError):
        return False
    return False


def _file_normals(normals: np.ndarray, computed: np.ndarray) -> np.ndarray:
    """The file's vertex normals, unit length; where one is zero or not finite, the
    area-weighted normal computed from the triangles instead."""
    length = np.linalg.norm(normals, axis=1)
    ok = np.isfinite(normals).all(axis=1) & (length > 1e-12)
    out = computed.copy()
    out[ok] = normals[ok] / length[ok, None]
    return out


def _plain_obj(path: Union[str, os.PathLike]) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """(positions (N, 3) float64, triangles (M, 3) int64, 0-based) of an OBJ file made only
    of blank lines, comments, `v x y z` and `f i j k` with 1-based indices of existing
    vertices; None for any other file (trimesh reads it). Vertices no face uses are kept
    (trimesh drops them; `_clean` drops them either way, in the same order)."""
    if not os.fspath(path).lower().endswith(".obj"):
        return None
    positions, triangles = [], []
    try:
        with open(path, encoding="utf-8") as f:
            for line in f:
                fields = line.split()
                if not fields or fields[0].startswith("#"):
                    continue
                if fields[0] == "v" and len(fields) == 4:
                    positions.append([float(x) for x in fields[1:]])
                elif fields[0] == "f" and len(fields) == 4 and all(x.isdigit() for x in fields[1:]):
                    triangles.append([int(x) - 1 for x in fields[1:]])
                else:
                    return None
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not positions or not triangles:
        return None
    tri = np.array(triangles, dtype=np.int64)
    if tri.min() < 0 or tri.max() >= len(positions):
        return None  # trimesh's own error says which index
    return np.array(positions, dtype=np.float64), tri


def _check_text(path: Union[str, os.PathLike]) -> None:
    """An OBJ is a text format: not UTF-8 is an error here. (trimesh would guess the
    encoding with charset_normalizer, an optional dependency, and fail with a
    ModuleNotFoundError that reads like a broken install.)"""
    if not os.fspath(path).lower().endswith(".obj"):
        return
    try:
        with open(path, "rb") as f:
            f.read().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise v.Invalid("file", f"mesh {os.fspath(path)} is not UTF-8 text (byte offset {exc.start})") from None
    except OSError as exc:
        raise v.Invalid("file", f"cannot read mesh {os.fspath(path)}: {exc.strerror or exc}") from None


def _clean(positions: np.ndarray, triangles: np.ndarray, name: str, normals: Optional[np.ndarray] = None,
           uvs: Optional[np.ndarray] = None):
    """Check a loaded mesh; drop zero-area triangles and unreferenced vertices (and their
    normals and texture coordinates, when given). Returns (positions, triangles, normals
    or None, uvs or None)."""
    if positions.ndim != 2 or positions.shape[1] != 3 or not np.isfinite(positions).all():
        raise v.Invalid("file", f"mesh {name} has missing or non-finite vertex positions")
    if len(positions) and np.abs(positions).max() > v.MAX_MAGNITUDE:
        raise v.Invalid("file", f"mesh {name} has vertex coordinates beyond ±{v.MAX_MAGNITUDE:g}")
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(positions)):
        raise v.Invalid("file", f"mesh {name} has triangle indices out of range")
    p = positions[triangles]
    area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    triangles = triangles[area > 0]
    if len(triangles) == 0:
        raise v.Invalid("file", f"mesh {name} has no triangles of non-zero area")
    if uvs is not None and (uvs.shape != (len(positions), 2) or not np.isfinite(uvs).all()):
        raise v.Invalid("file", f"mesh {name} has missing or non-finite texture coordinates")
    used, inverse = np.unique(triangles, return_inverse=True)
    return (positions[used], inverse.reshape(-1, 3), None if normals is None else normals[used],
            None if uvs is None else uvs[used])


# --- builders --------------------------------------------------------------------


def plane(size: Sequence[float], subdivisions: int = 1) -> Mesh:
    """sx × sz quad in the xz-plane centred at the origin, normal +y, n × n quads."""
    n = subdivisions
    x = np.linspace(-size[0] / 2, size[0] / 2, n + 1)
    z = np.linspace(-size[1] / 2, size[1] / 2, n + 1)
    zz, xx = np.meshgrid(z, x, indexing="ij")  # row: z, column: x
    positions = np.stack([xx, np.zeros_like(xx), zz], axis=-1).reshape(-1, 3)
    # columns step +x, rows step +z: (+x) × (+z) = −y, so flip to face +y
    triangles = _grid(n + 1, n + 1, wrap_cols=False, wrap_rows=False)[:, [0, 2, 1]]
    normals = np.tile([0.0, 1.0, 0.0], (len(positions), 1))
    uvs = np.column_stack([positions[:, 0] / size[0] + 0.5, 0.5 - positions[:, 2] / size[1]])
    return _mesh(positions, triangles, normals, uvs)


def box(size: Sequence[float]) -> Mesh:
    """Axis-aligned box of extents `size` centred at the origin; 6 flat quads."""
    h = np.asarray(size, dtype=np.float64) / 2
    faces = []
    for axis in range(3):
        a, b = (axis + 1) % 3, (axis + 2) % 3  # e_a × e_b = e_axis
        for sign in (1.0, -1.0):
            quad = np.zeros((4, 3))
            quad[:, axis] = sign * h[axis]
            quad[:, a] = np.array([-1, 1, 1, -1]) * h[a]
            quad[:, b] = np.array([-1, -1, 1, 1]) * h[b] * sign  # sign flips the winding
            faces.append(quad)
    return _faceted(faces, np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))


def sphere(radius: float, rings: int = 16, segments: int = 32) -> Mesh:
    """UV sphere with `rings` latitude bands and `segments` longitudes, axis +y."""
    theta = np.pi * np.arange(1, rings) / rings  # interior latitudes
    phi = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([
        np.outer(np.sin(theta), np.cos(phi)),
        np.repeat(np.cos(theta)[:, None], segments, axis=1),
        np.outer(np.sin(theta), np.sin(phi)),
    ], axis=-1).reshape(-1, 3)
    unit = np.vstack([[0.0, 1.0, 0.0], ring, [0.0, -1.0, 0.0]])
    # columns step +φ, rows step +θ (downwards): dφ × dθ points outwards
    body = _grid(rings - 1, segments, wrap_cols=True, wrap_rows=False) + 1
    s = np.arange(segments)
    north = np.stack([np.zeros(segments, int), (s + 1) % segments + 1, s + 1], axis=1)
    last = 1 + (rings - 2) * segments
    south = np.stack([last + s, last + (s + 1) % segments, np.full(segments, len(unit) - 1)], axis=1)
    return _mesh(radius * unit, np.vstack([north, body, south]), unit)


def icosphere(radius: float, subdivisions: int = 2) -> Mesh:
    """Icosahedron subdivided `subdivisions` times (20·4^n triangles), projected to the sphere."""
    t = (1 + 5 ** 0.5) / 2
    positions = _normalize(np.array([
        [-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
        [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
        [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1],
    ], dtype=np.float64))
    triangles = np.array([
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
        [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
        [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
        [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
    ])
    for _ in range(subdivisions):
        positions, triangles = _subdivide(positions, triangles)
    return _mesh(radius * positions, triangles, positions)


def _subdivide(positions: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split every triangle into 4 at its edge midpoints (projected to the unit sphere)."""
    edges = np.sort(triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    mid = _normalize(positions[unique[:, 0]] + positions[unique[:, 1]])
    m = (inverse.reshape(-1, 3) + len(positions)).T  # midpoints of edges ab, bc, ca
    a, b, c = triangles.T
    new = np.concatenate([
        np.stack([a, m[0], m[2]], 1), np.stack([b, m[1], m[0]], 1),
        np.stack([c, m[2], m[1]], 1), np.stack([m[0], m[1], m[2]], 1),
    ])
    return np.vstack([positions, mid]), new


def cylinder(radius: float, height: float, segments: int = 32, caps: bool = True) -> Mesh:
    """Cylinder about the y axis from y = −height/2 to +height/2."""
    phi = 2 * np.pi * np.arange(segments) / segments
    rim = np.stack([np.cos(phi), np.zeros(segments), np.sin(phi)], axis=1)
    top, bottom = radius * rim + [0, height / 2, 0], radius * rim - [0, height / 2, 0]
    # side: columns step +φ, rows step −y: dφ × (−y) points outwards
    positions = [np.vstack([top, bottom])]
    normals = [np.vstack([rim, rim])]
    triangles = [_grid(2, segments, wrap_cols=True, wrap_rows=False)]
    if caps:
        s = np.arange(segments)
        for ring, ny in ((top, 1.0), (bottom, -1.0)):
            base = sum(len(p) for p in positions)
            positions.append(np.vstack([[0, ring[0, 1], 0], ring]))
            normals.append(np.tile([0.0, ny, 0.0], (segments + 1, 1)))
            fan = np.stack([np.zeros(segments, int), (s + 1) % segments + 1, s + 1], axis=1)
            triangles.append(base + (fan if ny > 0 else fan[:, [0, 2, 1]]))
    return _mesh(np.vstack(positions), np.vstack(triangles), np.vstack(normals))


def torus(major_radius: float, minor_radius: float, major_segments: int = 48, minor_segments: int = 24) -> Mesh:
    """Torus in the xz-plane around +y; rows follow the tube angle ψ, columns the ring angle φ."""
    phi = 2 * np.pi * np.arange(major_segments) / major_segments
    psi = 2 * np.pi * np.arange(minor_segments) / minor_segments
    cp, sp = np.cos(phi)[None, :], np.sin(phi)[None, :]
    cs, ss = np.cos(psi)[:, None], np.sin(psi)[:, None]
    # ψ runs downwards on the outer equator so that dφ × dψ points outwards
    normal = np.stack(np.broadcast_arrays(cs * cp, -ss, cs * sp), axis=-1).reshape(-1, 3)
    centre = np.stack(np.broadcast_arrays(major_radius * cp, 0 * cs, major_radius * sp), axis=-1).reshape(-1, 3)
    triangles = _grid(minor_segments, major_segments, wrap_cols=True, wrap_rows=True)
    return _mesh(centre + minor_radius * normal, triangles, normal)


def stairs(steps: int, width: float, tread: float, rise: float) -> Mesh:
    """Closed staircase solid (see the module docstring for its placement)."""
    front, x = steps * tread / 2, width / 2
    back, top = front - steps * tread, steps * rise
    # the side profile in (z, y): front-bottom, then inner/outer corners up to the back-top
    profile = [(front, 0.0)]
    for k in range(steps):
        z = front - k * tread
        profile += [(z, (k + 1) * rise), (z - tread, (k + 1) * rise)]
    # the last outer corner is (back, top); the fan apex is the back-bottom corner,
    # from which every profile vertex is visible. Listed this way the profile faces −x.
    profile = np.vstack([[back, 0.0], profile])
    reverse = np.vstack([profile[:1], profile[:0:-1]])
    faces = [_side(reverse, x), _side(profile, -x)]
    faces.append(_yz_quad(x, (front, 0), (back, 0)))  # bottom, faces −y
    faces.append(_yz_quad(x, (back, 0), (back, top)))  # back wall, faces −z
    for k in range(steps):
        z, y = front - k * tread, k * rise
        faces.append(_yz_quad(x, (z, y + rise), (z, y)))  # riser, faces +z
        faces.append(_yz_quad(x, (z - tread, y + rise), (z, y + rise)))  # tread, faces +y
    return _faceted(faces)


def _side(profile_zy: np.ndarray, x: float) -> np.ndarray:
    """The profile polygon at constant x, as (K, 3) points."""
    return np.column_stack([np.full(len(profile_zy), x), profile_zy[:, 1], profile_zy[:, 0]])


def _yz_quad(x: float, p: tuple, q: tuple) -> np.ndarray:
    """Quad spanning [−x, x] along the profile edge p → q (each (z, y)); for an edge
    direction (dz, dy) its normal is (0, dz, −dy)/|·|."""
    (z0, y0), (z1, y1) = p, q
    return np.array([[-x, y0, z0], [-x, y1, z1], [x, y1, z1], [x, y0, z0]])


_BUILDERS = MappingProxyType({
    "plane": plane, "box": box, "sphere": sphere, "icosphere": icosphere,
    "cylinder": cylinder, "torus": torus, "stairs": stairs,
})


# --- helpers ---------------------------------------------------------------------


def _grid(rows: int, cols: int, *, wrap_cols: bool, wrap_rows: bool) -> np.ndarray:
    """Triangles of a rows × cols vertex grid (index r·cols + c), two per quad:
    (a, b, c), (a, c, d) with a = (r, c), b = (r, c+1), c = (r+1, c+1), d = (r+1, c).
    Front side: where (column step) × (row step) points."""
    r = np.arange(rows if wrap_rows else rows - 1)[:, None]
    c = np.arange(cols if wrap_cols else cols - 1)[None, :]
    r1, c1 = (r + 1) % rows, (c + 1) % cols
    a, b, cc, d = r * cols + c, r * cols + c1, r1 * cols + c1, r1 * cols + c
    quads = np.stack(np.broadcast_arrays(a, b, cc, d), axis=-1).reshape(-1, 4)
    return np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])


def _faceted(polygons: list, quad_uvs: Optional[np.ndarray] = None) -> Mesh:
    """Mesh of planar polygons, each (K, 3) counter-clockwise seen from the front and
    star-shaped from vertex 0, fan-triangulated from vertex 0, with unshared vertices per
    polygon; quad_uvs (4, 2): the texture coordinates of every polygon (all quads)."""
    positions, triangles, normals, base = [], [], [], 0
    for poly in polygons:
        poly = np.asarray(poly, dtype=np.float64)
        k = len(poly)
        fan = np.stack([np.zeros(k - 2, int), np.arange(1, k - 1), np.arange(2, k)], axis=1)
        n = _normalize(np.cross(poly[1] - poly[0], poly[2] - poly[0])[None])[0]
        positions.append(poly)
        triangles.append(fan + base)
        normals.append(np.tile(n, (k, 1)))
        base += k
    uvs = None if quad_uvs is None else np.tile(quad_uvs, (len(polygons), 1))
    return _mesh(np.vstack(positions), np.vstack(triangles), np.vstack(normals), uvs)


def _rot(angle: float, axis: int) -> np.ndarray:
    """3×3 right-handed rotation by `angle` radians about coordinate axis 0/1/2."""
    c, s = np.cos(angle), np.sin(angle)
    a, b = (axis + 1) % 3, (axis + 2) % 3
    m = np.eye(3)
    m[a, a], m[a, b], m[b, a], m[b, b] = c, -s, s, c
    return m


def _normalize(x: np.ndarray, fallback: Optional[Sequence[float]] = None) -> np.ndarray:
    """Rows of `x` scaled to unit length; zero rows become `fallback` (or stay zero)."""
    length = np.linalg.norm(x, axis=-1, keepdims=True)
    out = np.divide(x, length, out=np.zeros_like(x, dtype=np.float64), where=length > 0)
    if fallback is not None:
        out[length[..., 0] == 0] = fallback
    return out


def resolve_file(file: str, base_dir: Union[str, os.PathLike, None]) -> str:
    """A mesh file's path: relative to `base_dir` (the scene file's folder) when given."""
    return os.path.join(os.fspath(base_dir), file) if base_dir is not None else file


def _mesh(positions: np.ndarray, triangles: np.ndarray, normals: np.ndarray,
          uvs: Optional[np.ndarray] = None) -> Mesh:
    """A Mesh with contiguous, read-only arrays of the contract's dtypes."""
    arrays = (
        np.ascontiguousarray(positions, dtype=np.float64),
        np.ascontiguousarray(triangles, dtype=np.int32),
        np.ascontiguousarray(normals, dtype=np.float64),
        None if uvs is None else np.ascontiguousarray(uvs, dtype=np.float64),
    )
    for a in arrays:
        if a is not None:
            a.setflags(write=False)
    return Mesh(*arrays)
