"""Exact ray-traced oracles at the rasterizer's own pixel centres (Mitsuba's
`ray_intersect` / `ray_test`).

Camera rays are the rasterizer's (rasterizer.geometry.camera_rays): the same origin and
directions through (j + ½, i + ½), so both renderers answer for the same points.
All images are (H, W, ...) with row 0 at the top.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rasterizer import transforms
from rasterizer.geometry import camera_matrices, camera_rays
from scenes.model import DirectionalLight, PointLight, RectLight, Scene, SphereLight, SpotLight

from .mitsuba_scene import object_id, shape_object_ids

HARD_LIGHTS = (PointLight, SpotLight, DirectionalLight)
AREA_LIGHTS = (RectLight, SphereLight)


@dataclass(frozen=True, eq=False)
class PrimaryHit:
    """object_id (H, W) int32 (−1: nothing; ids ≥ len(objects) are area-light emitters);
    position (H, W, 3) float32 world; normal (H, W, 3) float32 geometric unit normal;
    shading_normal (H, W, 3) float32; depth (H, W) float32 window depth as the
    rasterizer computes it (1 where nothing is hit); direction (H, W, 3) float64 ray
    directions; origin (3,) float64."""

    object_id: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    shading_normal: np.ndarray
    depth: np.ndarray
    direction: np.ndarray
    origin: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.object_id >= 0


# Mitsuba's own ray offsets (include/mitsuba/core/math.h: RayEpsilon = 1500·2⁻²⁴ for
# float, ShadowEpsilon = 10·RayEpsilon; Interaction::spawn_ray offsets the origin by
# (1 + max|p|)·RayEpsilon along the normal, to the side the ray leaves from).
RAY_EPSILON = 1500 * 2.0**-24
SHADOW_EPSILON = 10 * RAY_EPSILON


def _scalar(mi) -> bool:
    return mi.variant().startswith("scalar")


def _vec(mi, a: np.ndarray, kind):
    a = np.ascontiguousarray(np.asarray(a).reshape(-1, 3), np.float32)
    return kind(a[:, 0], a[:, 1], a[:, 2])


def _xyz(v) -> np.ndarray:
    return np.stack([np.asarray(v.x), np.asarray(v.y), np.asarray(v.z)], axis=-1).reshape(-1, 3)


def _cast(mi, mi_scene, origins: np.ndarray, dirs: np.ndarray, n_objects: int):
    """First hits of K rays: object id (K,) int32 (−1: none), position, geometric normal,
    shading normal (K, 3) float64. Vectorized in JIT variants, one ray at a time in scalar
    ones (Mitsuba's scalar variants trace single rays)."""
    k = len(dirs)
    if _scalar(mi):
        obj = np.full(k, -1, np.int32)
        p, n, sh = (np.zeros((k, 3)) for _ in range(3))
        for i in range(k):
            si = mi_scene.ray_intersect(mi.Ray3f(mi.Point3f(*origins[i]), mi.Vector3f(*dirs[i])))
            if si.is_valid():
                obj[i] = object_id(si.shape.id(), n_objects)
                p[i], n[i], sh[i] = list(si.p), list(si.n), list(si.sh_frame.n)
        return obj, p, n, sh
    import drjit as dr

    si = mi_scene.ray_intersect(mi.Ray3f(_vec(mi, origins, mi.Point3f), _vec(mi, dirs, mi.Vector3f)))
    valid = np.asarray(si.is_valid())
    table = shape_object_ids(mi, mi_scene, n_objects)
    reg = np.asarray(dr.reinterpret_array(mi.UInt32, si.shape), np.int64)
    obj = np.where(valid, table[np.clip(reg, 0, len(table) - 1)], -1).astype(np.int32)
    return obj, _xyz(si.p), _xyz(si.n), _xyz(si.sh_frame.n)


def _blocked(mi, mi_scene, origins: np.ndarray, dirs: np.ndarray, maxt: np.ndarray) -> np.ndarray:
    """(K,) bool: a shape lies on each ray before maxt (Mitsuba's ray_test)."""
    if _scalar(mi):
        out = np.zeros(len(dirs), bool)
        for i, (o, d, t) in enumerate(zip(origins, dirs, maxt)):
            ray = mi.Ray3f(mi.Point3f(*o), mi.Vector3f(*d))
            ray.maxt = float(t)
            out[i] = bool(mi_scene.ray_test(ray))
        return out
    ray = mi.Ray3f(_vec(mi, origins, mi.Point3f), _vec(mi, dirs, mi.Vector3f))
    ray.maxt = mi.Float(np.asarray(maxt, np.float32))  # (the constructor's 3rd argument is time)
    return np.asarray(mi_scene.ray_test(ray)).reshape(-1)


def ray_offsets(p: np.ndarray) -> np.ndarray:
    """(K,) how far a ray leaving each surface point p (K, 3) starts off the surface along
    its normal: Mitsuba's (1 + max |p_i|)·ε."""
    return (1 + np.abs(p).max(axis=1)) * RAY_EPSILON


def _shadow_rays(p: np.ndarray, n: np.ndarray, target: np.ndarray | None = None, direction: np.ndarray | None = None,
                 offset: np.ndarray | None = None):
    """Rays leaving surface points p (K, 3) with geometric normals n towards target
    points (stopping just short of them) or along directions (to infinity), with
    Mitsuba's offsets (`ray_offsets(p)`, unless given). Returns origins, unit directions
    (K, 3), maxt (K,)."""
    d = (target - p) if target is not None else np.broadcast_to(direction, p.shape)
    side = np.sign(np.einsum("kc,kc->k", n, d))
    offset = ray_offsets(p) if offset is None else offset
    if target is None:
        origins = p + n * side[:, None] * offset[:, None]
        return origins, d / transforms.row_norms(d, keepdims=True), np.full(len(p), np.inf)
    from .oracle_rays import rays_to_targets  # numba: loaded where rays are traced, not on import

    origins, dirs, maxt = (np.empty_like(p), np.empty_like(p), np.empty(len(p)))
    rays_to_targets(np.ascontiguousarray(p, np.float64), np.ascontiguousarray(n, np.float64),
                    np.ascontiguousarray(target, np.float64), side, np.ascontiguousarray(offset, np.float64),
                    1 - SHADOW_EPSILON, origins, dirs, maxt)
    return origins, dirs, maxt


def primary(mi, mi_scene, scene: Scene) -> PrimaryHit:
    """First hits of the camera rays through the pixel centres."""
    cam = scene.camera
    shape = (cam.height, cam.width)
    dirs = camera_rays(cam)
    origin = np.asarray(cam.origin, np.float64)
    obj, p, n, sh = _cast(mi, mi_scene, np.broadcast_to(origin, (dirs.size // 3, 3)), dirs.reshape(-1, 3),
                          len(scene.objects))
    valid = (obj >= 0).reshape(shape)
    pos = np.where(valid[..., None], p.reshape(shape + (3,)), 0.0)
    view, proj = camera_matrices(cam)
    clip = np.concatenate([pos, np.ones(shape + (1,))], axis=-1) @ (proj @ view).T
    depth = np.where(valid, clip[..., 2] / np.where(valid, clip[..., 3], 1) * 0.5 + 0.5, 1.0)
    return PrimaryHit(
        object_id=obj.reshape(shape),
        position=pos.astype(np.float32),
        normal=np.where(valid[..., None], n.reshape(shape + (3,)), 0).astype(np.float32),
        shading_normal=np.where(valid[..., None], sh.reshape(shape + (3,)), 0).astype(np.float32),
        depth=depth.astype(np.float32),
        direction=dirs,
        origin=origin,
    )


def _to_light(light, pos: np.ndarray) -> np.ndarray:
    """(…, 3) vectors from surface points to a point-like light (unit for directional)."""
    if isinstance(light, DirectionalLight):
        d = -np.asarray(light.direction, float)
        return np.broadcast_to(d / np.linalg.norm(d), pos.shape)
    return np.asarray(light.position, float) - pos


def facing(scene: Scene, hit: PrimaryHit) -> np.ndarray:
    """(L, H, W) bool: the geometric surface faces light l (n·l > 0, toward a light's
    centre for area lights) and faces the camera (the one-sided convention)."""
    to_eye = hit.origin - hit.position
    front = np.einsum("hwc,hwc->hw", hit.normal, to_eye) > 0
    out = []
    for light in scene.lights:
        lvec = _to_light(light, hit.position.astype(np.float64))
        out.append(hit.hit & front & (np.einsum("hwc,hwc->hw", hit.normal, lvec) > 0))
    return np.array(out, bool).reshape((len(scene.lights),) + hit.object_id.shape)


def hard_visibility(mi, mi_scene, scene: Scene, hit: PrimaryHit) -> np.ndarray:
    """(L, H, W) float32: 1 where point/spot/directional light l is unoccluded from the
    visible surface point, 0 where a shape blocks it; NaN for area lights and where
    nothing is hit. Exact (one shadow ray per pixel and light)."""
    shape = hit.object_id.shape
    out = np.full((len(scene.lights),) + shape, np.nan, np.float32)
    mask = hit.hit
    p = hit.position[mask].astype(np.float64)
    n = hit.normal[mask].astype(np.float64)
    for index, light in enumerate(scene.lights):
        if not isinstance(light, HARD_LIGHTS):
            continue
        if isinstance(light, DirectionalLight):
            rays = _shadow_rays(p, n, direction=-np.asarray(light.direction, float))
        else:
            rays = _shadow_rays(p, n, target=np.broadcast_to(np.asarray(light.position, float), p.shape))
        out[index][mask] = np.where(_blocked(mi, mi_scene, *rays), 0.0, 1.0)
    return out


def _jitter(n_side: int, k: int, shift: np.ndarray, rng: np.random.Generator,
            mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample k of an n×n jittered grid, rotated per pixel by `shift` (2, H, W)
    (Cranley–Patterson), so neighbouring pixels do not share one pattern: u, v (K,) at
    the K pixels of `mask` (H, W). The random numbers are drawn for every pixel, so a
    pixel's samples do not depend on which others are hit."""
    shape = shift.shape[1:]
    u = ((k % n_side) + rng.random(shape, np.float32)[mask]) / n_side
    v = ((k // n_side) + rng.random(shape, np.float32)[mask]) / n_side
    return (u + shift[0][mask]) % 1.0, (v + shift[1][mask]) % 1.0


@dataclass(frozen=True, eq=False)
class SphereCone:
    """The cone a sphere light subtends from each of K surface points, the part of
    `sphere_cone_targets` that does not depend on the sample: w (K, 3) unit direction to
    the centre, dist (K,) distance to it, cos_max (K,) the cone's half-angle cosine, t1,
    t2 (K, 3) unit tangents completing w to a frame, inside (K,) bool (points inside the
    sphere see it whole)."""

    w: np.ndarray
    dist: np.ndarray
    cos_max: np.ndarray
    t1: np.ndarray
    t2: np.ndarray
    inside: np.ndarray


def sphere_cone(light: SphereLight, pos: np.ndarray) -> SphereCone:
    """The cone of `light` from each surface point pos (K, 3)."""
    c = np.asarray(light.position, float)
    w = c - pos
    dist = transforms.row_norms(w)
    inside = dist <= light.radius
    w = w / np.where(dist > 0, dist, 1)[..., None]
    cos_max = np.sqrt(np.clip(1 - (light.radius / np.maximum(dist, light.radius)) ** 2, 0, 1))
    a = np.where(np.abs(w[..., 1:2]) < 0.9, [0.0, 1.0, 0.0], [1.0, 0.0, 0.0])
    t1 = np.cross(w, a)
    t1 /= transforms.row_norms(t1, keepdims=True)
    t2 = np.cross(w, t1)
    return SphereCone(w, dist, cos_max, t1, t2, inside)


def sphere_cone_targets(light: SphereLight, cone: SphereCone, pos: np.ndarray, u: np.ndarray, v: np.ndarray):
    """Points on a sphere light along directions drawn uniformly in the cone it subtends
    from each surface point (`sphere_cone(light, pos)`). pos (K, 3); u, v (K,) →
    targets (K, 3)."""
    cos_t = 1 - u * (1 - cone.cos_max)
    sin_t = np.sqrt(np.clip(1 - cos_t**2, 0, 1))
    phi = 2 * np.pi * v
    d = (sin_t * np.cos(phi))[..., None] * cone.t1 + (sin_t * np.sin(phi))[..., None] * cone.t2 \
        + cos_t[..., None] * cone.w
    # Nearest intersection with the sphere along d.
    b = cone.dist * cos_t
    t_hit = b - np.sqrt(np.clip(light.radius**2 - cone.dist**2 * (1 - cos_t**2), 0, None))
    return pos + t_hit[..., None] * d


def area_visibility(mi, mi_scene, scene: Scene, hit: PrimaryHit, light_index: int,
                    samples: int = 256, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Visible fraction V (H, W) float32 of area light `light_index` from each visible
    point, by `samples` stratified samples (rounded to a square): uniform over a rect
    light's area, uniform in the solid angle a sphere light subtends. Also returns the
    per-pixel standard error σ = sqrt(V(1 − V)/N) (an upper bound for stratified
    samples). NaN where nothing is hit."""
    light = scene.lights[light_index]
    if not isinstance(light, AREA_LIGHTS):
        raise ValueError(f"light {light_index} is not an area light")
    shape = hit.object_id.shape
    n_side = max(1, int(round(np.sqrt(samples))))
    rng = np.random.default_rng(seed)
    shift = rng.random((2,) + shape, np.float32)
    mask = hit.hit
    # Every per-pixel step below is elementwise, so it runs on the K hit pixels only.
    p, n = hit.position[mask].astype(np.float64), hit.normal[mask].astype(np.float64)
    offset = ray_offsets(p)  # the same for every sample of a pixel, as a sphere's cone is
    cone = sphere_cone(light, p) if isinstance(light, SphereLight) else None
    seen = np.zeros(len(p), np.float64)
    for k in range(n_side * n_side):
        u, v = _jitter(n_side, k, shift, rng, mask)
        if isinstance(light, RectLight):
            target = (np.asarray(light.position) + (u - 0.5)[..., None] * np.asarray(light.u)
                      + (v - 0.5)[..., None] * np.asarray(light.v))
            inside = False
        else:
            target, inside = sphere_cone_targets(light, cone, p, u, v), cone.inside
        seen += ~_blocked(mi, mi_scene, *_shadow_rays(p, n, target=target, offset=offset)) | inside
    count = n_side * n_side
    frac, sigma = np.full(shape, np.nan, np.float32), np.full(shape, np.nan, np.float32)
    frac[mask] = seen / count
    sigma[mask] = np.sqrt((seen / count) * (1 - seen / count) / count)
    return frac, sigma


@dataclass(frozen=True, eq=False)
class MirrorChains:
    """Camera rays followed through planar and curved mirrors at the pixel centres.
    reflections (H, W) int32: mirror bounces before the chain ends; end_object (H, W)
    int32: the object it ends on (−1: nothing, the environment); lit (L, H, W) bool:
    that end point sees point, spot or directional light l unoccluded (False for area
    lights and where the chain ends on nothing)."""

    reflections: np.ndarray
    end_object: np.ndarray
    lit: np.ndarray


def mirror_chains(mi, mi_scene, scene: Scene, max_reflections: int) -> MirrorChains:
    """Follow each camera ray through up to `max_reflections` perfect reflections
    (R = I − 2N(N·I), the geometric normal; Mitsuba's offsets) and test the lights at
    the point it ends on: which mirror pixels show a lit surface, whatever the depth of
    the chain (a technique that draws no shadows in its reflections is judged on those)."""
    cam = scene.camera
    shape = (cam.height, cam.width)
    mirror = np.array([scene.material_of(o).is_mirror for o in scene.objects] + [False] * len(scene.lights))
    d = camera_rays(cam).reshape(-1, 3).astype(np.float64)
    o = np.broadcast_to(np.asarray(cam.origin, np.float64), d.shape).copy()
    k = len(d)
    bounces = np.zeros(k, np.int32)
    end = np.full(k, -1, np.int32)
    p_end, n_end = np.zeros((k, 3)), np.zeros((k, 3))
    going = np.arange(k)
    for step in range(max_reflections + 1):
        if not len(going):
            break
        obj, p, n, _ = _cast(mi, mi_scene, o[going], d[going], len(scene.objects))
        on_mirror = (obj >= 0) & mirror[np.clip(obj, 0, None)] & (step < max_reflections)
        stop = going[~on_mirror]
        end[stop], p_end[stop], n_end[stop] = obj[~on_mirror], p[~on_mirror], n[~on_mirror]
        going, p, n = going[on_mirror], p[on_mirror], n[on_mirror]
        i = d[going]
        d[going] = i - 2 * n * np.einsum("kc,kc->k", n, i)[:, None]
        side = np.sign(np.einsum("kc,kc->k", n, d[going]))[:, None]
        o[going] = p + n * side * ray_offsets(p)[:, None]
        bounces[going] += 1
    lit = np.zeros((len(scene.lights), k), bool)
    ends = end >= 0
    for index, light in enumerate(scene.lights):
        if not isinstance(light, HARD_LIGHTS) or not ends.any():
            continue
        p, n = p_end[ends], n_end[ends]
        if isinstance(light, DirectionalLight):
            rays = _shadow_rays(p, n, direction=-np.asarray(light.direction, float))
        else:
            rays = _shadow_rays(p, n, target=np.broadcast_to(np.asarray(light.position, float), p.shape))
        lit[index][ends] = ~_blocked(mi, mi_scene, *rays)
    return MirrorChains(bounces.reshape(shape), end.reshape(shape), lit.reshape((len(scene.lights),) + shape))


def reflective_mask(scene: Scene, hit: PrimaryHit) -> np.ndarray:
    """(H, W) bool: the visible surface has a mirror material."""
    mirror = np.array([scene.material_of(o).is_mirror for o in scene.objects] + [False] * len(scene.lights))
    return hit.hit & mirror[np.clip(hit.object_id, 0, None)]


def environment_reflection(mi, mi_scene, scene: Scene, hit: PrimaryHit) -> np.ndarray:
    """(H, W, 3) float32 radiance of the distant environment along the exact reflection
    direction R = I − 2N(N·I) (I the camera ray, N the oracle's shading normal) on
    reflective pixels whose shading normal faces the camera, 0 elsewhere; all zeros
    without an environment. Isolates an
    environment map's parameterization error from everything else."""
    import drjit as dr

    shape = hit.object_id.shape
    # One-sided, as Mitsuba's conductor: nothing is reflected where the shading normal
    # faces away from the camera (silhouette pixels of smooth meshes).
    toward_eye = np.einsum("hwc,hwc->hw", hit.shading_normal.astype(np.float64), -hit.direction) > 0
    mask = reflective_mask(scene, hit) & toward_eye
    out = np.zeros(shape + (3,), np.float32)
    env = mi_scene.environment()
    if env is None or not mask.any():
        return out
    i = hit.direction[mask]
    n = hit.shading_normal[mask].astype(np.float64)
    r = i - 2 * n * np.einsum("kc,kc->k", n, i)[:, None]
    if _scalar(mi):
        values = []
        for d in r:
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(*(-d))
            values.append(list(env.eval(si)))
        out[mask] = np.array(values, np.float32)
        return out
    si = dr.zeros(mi.SurfaceInteraction3f, len(r))
    si.wi = _vec(mi, -r, mi.Vector3f)
    value = env.eval(si)
    out[mask] = np.stack([np.asarray(value[0]), np.asarray(value[1]), np.asarray(value[2])], axis=-1)
    return out
