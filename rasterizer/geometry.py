"""A scene flattened into one triangle batch, plus camera matrices and rays.

Area lights are drawn as emissive geometry (a rect light's quad, a sphere light's
sphere), as Mitsuba sees them; their object ids follow the scene's objects.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scenes import shapes
from scenes.model import Camera, RectLight, Scene, SphereLight

from . import transforms
from .lights import position


@dataclass(frozen=True, eq=False)
class SceneGeometry:
    """World-space triangles of all objects and emitters, and per-object materials.

    positions (N, 3) float64, normals (N, 3) float64 unit, triangles (M, 3) int32,
    face_normals (M, 3) float64, tri_object (M,) int32, vertex_object (N,) int32;
    per object o (scene objects, then emitters): albedo, specular, mirror, emission
    (O, 3) float64 and exponent (O,) float64. Albedo textures: uvs (N, 2) float64 (zero
    on objects without a texture), object_texture (O,) and tri_texture (M,) int64 index
    into `textures` per object and per triangle (−1: none), textures the scene's distinct scenes.model.Texture objects (their mip
    pyramids are the "textures" pass's: rasterizer.textures.texture_set)."""

    positions: np.ndarray
    normals: np.ndarray
    triangles: np.ndarray
    face_normals: np.ndarray
    tri_object: np.ndarray
    vertex_object: np.ndarray
    albedo: np.ndarray
    specular: np.ndarray
    exponent: np.ndarray
    mirror: np.ndarray
    emission: np.ndarray
    n_objects: int
    uvs: np.ndarray
    object_texture: np.ndarray
    tri_texture: np.ndarray
    textures: tuple

    @property
    def textured(self) -> bool:
        """Whether any triangle has an albedo texture."""
        return bool(self.textures)

    def object_triangles(self, ids) -> np.ndarray:
        """(m, 3) triangles of the objects in `ids`."""
        return self.triangles[np.isin(self.tri_object, np.asarray(ids))]


def _emitter_mesh(light):
    """World-space mesh of an area light, or None for point-like lights."""
    if isinstance(light, RectLight):
        p = position(light)
        u, v = np.asarray(light.u, float) / 2, np.asarray(light.v, float) / 2
        pos = np.array([p - u - v, p + u - v, p + u + v, p - u + v])
        nrm = np.tile(light.normal, (4, 1))
        return pos, nrm, np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    if isinstance(light, SphereLight):
        m = shapes.icosphere(light.radius, 3)
        return m.positions + position(light), m.normals, m.triangles
    return None


def scene_geometry(scene: Scene) -> SceneGeometry:
    """Flatten scene.objects (ids 0..n−1) and area-light emitters (id n + light index)
    into one batch; material arrays have one row per id (zero for point-like lights)."""
    n_ids = len(scene.objects) + len(scene.lights)
    albedo, spec, mirror, emission = (np.zeros((n_ids, 3)) for _ in range(4))
    expo = np.ones(n_ids)
    texture_of = np.full(n_ids, -1, np.int64)
    textures: list = []  # distinct Texture objects, in first-use order
    parts = []  # (id, positions, normals, triangles, uvs)
    for o_id, obj in enumerate(scene.objects):
        mat = scene.material_of(obj)
        albedo[o_id], spec[o_id], mirror[o_id], expo[o_id] = mat.albedo, mat.specular, mat.mirror, mat.exponent
        uvs = np.zeros((len(obj.mesh.positions), 2))
        if mat.texture is not None and obj.mesh.uvs is not None:
            if not any(t is mat.texture for t in textures):
                textures.append(mat.texture)
            texture_of[o_id] = next(k for k, t in enumerate(textures) if t is mat.texture)
            uvs = obj.mesh.uvs
        parts.append((o_id, obj.mesh.positions, obj.mesh.normals, obj.mesh.triangles, uvs))
    for index, light in enumerate(scene.lights):
        em = _emitter_mesh(light)
        if em is not None:
            emission[len(scene.objects) + index] = light.radiance
            parts.append((len(scene.objects) + index, *em, np.zeros((len(em[0]), 2))))

    # Concatenate with offset vertex indices.
    sizes = np.array([len(p[1]) for p in parts], np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)])[:-1]
    positions = np.concatenate([p[1] for p in parts]) if parts else np.zeros((0, 3))
    normals = np.concatenate([p[2] for p in parts]) if parts else np.zeros((0, 3))
    uvs = np.concatenate([p[4] for p in parts]) if parts else np.zeros((0, 2))
    triangles = (
        np.concatenate([np.asarray(p[3], np.int64) + o for p, o in zip(parts, offsets)]) if parts else np.zeros((0, 3))
    ).astype(np.int32)
    tri_object = np.concatenate([np.full(len(p[3]), p[0], np.int32) for p in parts]) if parts else np.zeros(0, np.int32)
    vertex_object = np.repeat(np.array([p[0] for p in parts], np.int32), sizes) if parts else np.zeros(0, np.int32)
    p = positions[triangles]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    fl = np.linalg.norm(fn, axis=1, keepdims=True)
    return SceneGeometry(
        positions=positions,
        normals=normals,
        triangles=triangles,
        face_normals=np.divide(fn, fl, out=np.zeros_like(fn), where=fl > 0),
        tri_object=tri_object,
        vertex_object=vertex_object,
        albedo=albedo,
        specular=spec,
        exponent=expo,
        mirror=mirror,
        emission=emission,
        n_objects=len(scene.objects),
        uvs=np.ascontiguousarray(uvs, np.float64),
        object_texture=texture_of,
        tri_texture=np.ascontiguousarray(texture_of[tri_object]),
        textures=tuple(textures),
    )


def camera_matrices(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(view, projection) 4×4 matrices of the scene camera."""
    view = transforms.look_at(camera.origin, camera.target, camera.up)
    proj = transforms.perspective(camera.fov_y, camera.width / camera.height, camera.near, camera.far)
    return view, proj


def camera_rays(camera: Camera) -> np.ndarray:
    """(H, W, 3) float64 unit world directions through the pixel centres."""
    view, _ = camera_matrices(camera)
    h, w = camera.height, camera.width
    t = math.tan(math.radians(camera.fov_y) / 2)
    xs = ((np.arange(w) + 0.5) / w * 2 - 1) * t * w / h
    ys = (1 - (np.arange(h) + 0.5) / h * 2) * t
    d = np.stack(np.broadcast_arrays(xs[None, :], ys[:, None], -np.ones((h, 1))), axis=-1)
    d = d @ view[:3, :3]  # eye → world: rows of the view rotation
    return d / transforms.row_norms(d, keepdims=True)
