"""Which features a scene has, decided from its content alone.

The loader sets `Scene.features` to `infer_features(scene)`; a scene file's optional
`features` list must equal it (harness.run decides from these which techniques apply).

Conventions:

- A *receiver* is a non-mirror object with role receiver/both, or a planar one with role
  auto; an *occluder* is a non-planar object with role auto/occluder/both. "Planar" means
  `Mesh.plane()` is not None.
- planar_receiver / nonplanar_receiver: a planar / non-planar receiver exists.
- self_shadowing: a non-planar object has role "both" (it shadows itself).
- point_light, spot_light, directional_light: a light of that type; area_light: a rect or
  sphere light; environment: an environment map.
- mirror / reflective_curved: an object with a mirror material that is planar / not.
- eye_in_shadow: the camera origin is hidden from a point, spot or directional light by
  some object (a ray test against every triangle).
- false_shadow: a point or spot light lies in front of a planar receiver but nearer to
  its plane than some vertex of an occluder — planar projection then casts a false
  (anti-)shadow from the vertices above the light.
- grazing_light: a directional light hits a planar receiver at >= 75° from its normal.
- albedo_texture: an object with texture coordinates has a textured material.
"""
from __future__ import annotations

import numpy as np

from .model import FEATURES, DirectionalLight, PointLight, RectLight, Scene, SphereLight, SpotLight

GRAZING_DEG = 75.0


def infer_features(scene: Scene) -> tuple[str, ...]:
    """The features `scene` has by the conventions above, in `FEATURES` order."""
    planar = {o.name: o.plane is not None for o in scene.objects}
    mirror = {o.name: scene.material_of(o).is_mirror for o in scene.objects}
    receivers = [o for o in scene.objects if _is_receiver(o, planar[o.name], mirror[o.name])]
    kinds = {type(light) for light in scene.lights}
    found = {
        "planar_receiver": any(planar[o.name] for o in receivers),
        "nonplanar_receiver": any(not planar[o.name] for o in receivers),
        "self_shadowing": any(o.role == "both" and not planar[o.name] for o in scene.objects),
        "point_light": PointLight in kinds,
        "spot_light": SpotLight in kinds,
        "directional_light": DirectionalLight in kinds,
        "area_light": bool(kinds & {RectLight, SphereLight}),
        "mirror": any(mirror[n] and planar[n] for n in planar),
        "reflective_curved": any(mirror[n] and not planar[n] for n in planar),
        "environment": scene.environment is not None,
        "eye_in_shadow": _eye_in_shadow(scene),
        "false_shadow": _false_shadow(scene, receivers, planar),
        "grazing_light": _grazing(scene, receivers, planar),
        "albedo_texture": any(scene.material_of(o).texture is not None and o.mesh.uvs is not None
                              for o in scene.objects),
    }
    return tuple(f for f in FEATURES if found[f])


def _is_receiver(obj, planar: bool, mirror: bool) -> bool:
    return not mirror and (obj.role in ("receiver", "both") or (planar and obj.role == "auto"))


def _eye_in_shadow(scene: Scene) -> bool:
    """Is the camera origin occluded from some point, spot or directional light?"""
    eye = np.asarray(scene.camera.origin, dtype=np.float64)
    tris = [o.mesh.positions[o.mesh.triangles] for o in scene.objects]
    tris = np.concatenate(tris) if tris else np.zeros((0, 3, 3))
    for light in scene.lights:
        if isinstance(light, (PointLight, SpotLight)):
            to_light = np.asarray(light.position) - eye
            t_max = 1.0
        elif isinstance(light, DirectionalLight):
            to_light, t_max = -np.asarray(light.direction), np.inf
        else:
            continue
        if segment_hits(eye, to_light, tris, t_max):
            return True
    return False


def segment_hits(origin: np.ndarray, direction: np.ndarray, tris: np.ndarray, t_max: float, eps: float = 1e-6) -> bool:
    """Does the ray origin + t·direction, eps < t < t_max·(1 − eps), hit any triangle
    of `tris` (M, 3, 3) float64 (either side)?"""
    return segment_crossings(origin, direction, tris, t_max, eps) > 0


def segment_crossings(origin: np.ndarray, direction: np.ndarray, tris: np.ndarray, t_max: float = np.inf,
                      eps: float = 1e-6) -> int:
    """How many triangles of `tris` (M, 3, 3) float64 the ray origin + t·direction,
    eps < t < t_max·(1 − eps), crosses (either side). Möller–Trumbore, vectorized."""
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.divide(1.0, det, out=np.zeros_like(det), where=ok)
    s = origin - tris[:, 0]
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    w = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > eps) & (t < t_max * (1 - eps))
    return int(np.count_nonzero(hit))


def _false_shadow(scene: Scene, receivers, planar) -> bool:
    """Is a point/spot light below an occluder's highest vertex over a planar receiver?"""
    occluders = [o for o in scene.objects if not planar[o.name] and o.role != "receiver"]
    lights = [l for l in scene.lights if isinstance(l, (PointLight, SpotLight))]
    for plane in (r.plane for r in receivers if planar[r.name]):
        for light in lights:
            height = float(np.dot(plane[:3], light.position) + plane[3])
            if height > 0 and any((o.mesh.positions @ plane[:3] + plane[3]).max() > height for o in occluders):
                return True
    return False


def _grazing(scene: Scene, receivers, planar) -> bool:
    """Does a directional light arrive at >= GRAZING_DEG from a planar receiver's normal?"""
    cos_limit = np.cos(np.radians(GRAZING_DEG))
    for plane in (r.plane for r in receivers if planar[r.name]):
        for light in scene.lights:
            if isinstance(light, DirectionalLight):
                cos = -float(np.dot(plane[:3], light.direction))
                if 0 < cos <= cos_limit:
                    return True
    return False
