"""Ground truth: path-traced references and the oracles, rendered once and cached.

A reference is the mean of `seeds` independent Mitsuba renders of spp/seeds samples
each; the spread between them gives a per-pixel variance of the mean and the
reference's own expected relMSE (its noise floor). Both are cached under a key made
of the canonical scene, the settings, the variant and the Mitsuba version, so a second
run of the same suite renders nothing.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rasterizer.geometry import camera_rays
from scenes.model import Scene

from . import oracle, transport
from .cache import ReferenceCache, cache_key
from .metrics import noise_floor
from .mitsuba_scene import integrator_depth, to_mitsuba
from .variant import mitsuba_version

#: Progress of ground-truth renders (INFO: each seed and oracle as it finishes); the CLI
#: shows it on stderr (cli_common.ground_truth_progress).
_log = logging.getLogger(__name__)

ORACLE_VERSION = 3  # bump when an oracle's definition changes: old entries stop matching (3: chain_lit)
REFERENCE_VERSION = 2  # 2: pixel centres, mirror chains ending in direct light (CENTRE)


@dataclass(frozen=True)
class ReferenceSettings:
    """spp: samples per pixel in all; seeds: independent renders (≥ 2, for the variance);
    max_depth: path depth (None: what the scene needs); area_samples: stratified light
    samples per pixel for the area-light oracle; mirror_recursion: the recursion the
    path depth must cover for planar mirrors (None: `mirror_reference_recursion()`, the
    deepest the mirror technique draws, so every record of a scene — a depth sweep
    included — is measured against one reference); seed: which realization of the
    reference's and the area oracle's noise (0: the default; another seed gives an
    independent one, for the seed-to-seed spread scripts/make_thresholds.py measures)."""

    spp: int = 256
    seeds: int = 4
    max_depth: int | None = None
    area_samples: int = 256
    mirror_recursion: int | None = None
    seed: int = 0

    def render_seeds(self) -> list[int]:
        """The Mitsuba seeds of the independent renders: 0..seeds-1 for seed 0; disjoint
        ranges of 2^16 for the others."""
        return [(self.seed << 16) + i for i in range(self.seeds)]

    def oracle_seed(self, light: int) -> int:
        """The area oracle's random stream for light `light` (its index)."""
        return (self.seed << 16) + light

    def key_fields(self) -> dict:
        """The seed for a cache key: nothing for seed 0 (the keys of the default
        realization stay what they were), {"seed": seed} otherwise."""
        return {"seed": self.seed} if self.seed else {}

    def depth_for(self, scene: Scene) -> int:
        recursion = self.mirror_recursion or mirror_reference_recursion()
        return self.max_depth or integrator_depth(scene, recursion)


def mirror_reference_recursion() -> int:
    """The planar-mirror recursion every reference covers: the mirror technique's
    deepest `depth`. Records of one scene are compared with each other (sweeps, studies,
    tune, suite grids), so they must share one reference deep enough for the deepest of
    them; a reference per record's depth made deeper recursion look worse (it added
    bounces to the reference as fast as to the image)."""
    from rasterizer.techniques import get

    return int(get("mirror").params["depth"].maximum)


def scene_payload(scene: Scene) -> dict:
    """The canonical content of a scene (what both renderers draw), for cache keys:
    camera, lights, materials, every object's world-space arrays and the environment
    pixels. Names and file paths are left out: only what changes the image counts.
    A textured material adds its texture's pixels, filter and wrap mode, and an object
    with one its texture coordinates; without textures the payload is what it was
    before textures existed (no "texture" or "uvs" keys), so old cache entries match."""
    materials = scene.materials

    def textured(o) -> bool:
        return materials[o.material].texture is not None

    return {
        "camera": dataclasses.asdict(scene.camera),
        "lights": [{"type": type(light).__name__, **dataclasses.asdict(light)} for light in scene.lights],
        "materials": {name: _material_payload(m) for name, m in sorted(materials.items())},
        "objects": [
            {"material": o.material, "positions": o.mesh.positions, "triangles": o.mesh.triangles,
             "normals": o.mesh.normals, **({"uvs": o.mesh.uvs} if textured(o) else {})}
            for o in scene.objects
        ],
        "environment": None if scene.environment is None else scene.environment.image,
    }


def _material_payload(material) -> dict:
    """A material's fields; its texture (when it has one) as pixels, filter and wrap
    (its kind, parameters and path are how it was made, not what it is)."""
    out = dataclasses.asdict(dataclasses.replace(material, texture=None))  # no deep copy of the pixels
    del out["texture"]
    texture = material.texture
    if texture is not None:
        out["texture"] = {"image": texture.image, "filter": texture.filter, "wrap": texture.wrap}
    return out


@dataclass(frozen=True, eq=False)
class Reference:
    """mean, variance: (H, W, 3) float32 (variance of the mean); meta: the JSON sidecar."""

    mean: np.ndarray
    variance: np.ndarray
    meta: dict
    path: Path
    cached: bool


#: How a reference pixel is sampled and what light it carries. JIT variants: every
#: path starts on the camera ray through the pixel centre (the rasterizer's own sample
#: point, as the oracles'), so the reference is the radiance the rasterizer estimates,
#: not its average over the pixel's area (which would count the missing antialiasing at
#: every edge and every small reflected detail as technique error), and it carries the
#: transport the techniques model: mirror chains ending in direct light, no diffuse
#: interreflection (harness.transport). Scalar variants trace one ray per Python call,
#: far too slow for that: they fall back to Mitsuba's own film (box-filtered pixel
#: area) and `path` integrator (which adds interreflection in mirror scenes), and the
#: reference's meta says so.
CENTRE = {"pixel_sampling": "centre", "transport": "direct light at the end of mirror chains",
          # the wavefront size decides which random numbers each sample gets: in the key
          "wavefront_lanes": transport.MAX_LANES}
SCALAR_FALLBACK = {"pixel_sampling": "area", "transport": "path (includes diffuse interreflection)"}


def sampling(variant: str) -> dict:
    """How a reference of `variant` is made (see CENTRE)."""
    return dict(SCALAR_FALLBACK if variant.startswith("scalar") else CENTRE)


def estimate(mi, mi_scene, scene: Scene, spp: int, seed: int, depth: int) -> np.ndarray:
    """(H, W, 3) float32: one independent estimate of the reference (see CENTRE)."""
    if sampling(mi.variant()) != CENTRE:
        return np.asarray(mi.render(mi_scene, spp=spp, seed=seed), np.float32)
    cam = scene.camera
    rgb = transport.centre_render(mi, mi_scene, camera_rays(cam).reshape(-1, 3), cam.origin, spp, seed, depth)
    return rgb.reshape(cam.height, cam.width, 3)


def _render_reference(mi, scene: Scene, settings: ReferenceSettings, work_dir: Path):
    """Independent renders → (arrays, meta)."""
    depth = settings.depth_for(scene)
    per_seed = max(1, settings.spp // settings.seeds)
    start = time.perf_counter()
    mi_scene = to_mitsuba(mi, scene, work_dir, max_depth=depth, spp=per_seed)
    seeds = settings.render_seeds()
    cam = scene.camera
    _log.info("%s: path-tracing the reference, %d seeds × %d spp at %d×%d (%s)", scene.name, len(seeds), per_seed,
              cam.width, cam.height, mi.variant())
    renders = []
    for k, s in enumerate(seeds):
        renders.append(estimate(mi, mi_scene, scene, per_seed, s, depth))
        _log.info("%s: reference seed %d of %d done (%.1f s)", scene.name, k + 1, len(seeds),
                  time.perf_counter() - start)
    images = np.stack(renders)
    seconds = time.perf_counter() - start
    mean = images.mean(axis=0)
    variance = images.var(axis=0, ddof=1) / settings.seeds
    total = per_seed * settings.seeds
    h, w = mean.shape[:2]
    meta = {
        "kind": "reference", "spp": total, "seeds": seeds, "spp_per_seed": per_seed,
        "variant": mi.variant(), "mitsuba_version": mitsuba_version(mi),
        "integrator": {"type": "path" if sampling(mi.variant()) == SCALAR_FALLBACK else "mirror_chains_direct",
                       "max_depth": depth}, **sampling(mi.variant()), "time_s": seconds,
        "samples_per_s": total * h * w / seconds, "noise_floor": noise_floor(mean, variance),
        "width": w, "height": h,
    }
    return {"mean": mean, "variance": variance.astype(np.float32)}, meta


def reference_key(scene: Scene, settings: ReferenceSettings, variant: str, version: str) -> str:
    """The cache key of the reference (computable without Mitsuba: harness.ground_truth
    names ground-truth jobs and cluster tasks by it)."""
    return cache_key({
        "kind": "reference", "version": REFERENCE_VERSION, "scene": scene_payload(scene),
        "spp": settings.spp, "seeds": settings.seeds, "max_depth": settings.depth_for(scene),
        "variant": variant, "mitsuba": version, **sampling(variant), **settings.key_fields(),
    })


def reference(mi, scene: Scene, settings: ReferenceSettings, cache: ReferenceCache) -> Reference:
    """The path-traced reference of `scene` (from the cache when it is there)."""
    key = reference_key(scene, settings, mi.variant(), mitsuba_version(mi))
    entry, created = cache.get_or_create(key, lambda: _render_reference(mi, scene, settings, cache.root / "work"))
    arrays = entry.arrays()
    return Reference(arrays["mean"], arrays["variance"], dict(entry.meta), Path(entry.path), not created)


@dataclass(frozen=True, eq=False)
class Oracles:
    """At the rasterizer's pixel centres: the primary hit (object_id (H, W) int32,
    position, normal (H, W, 3), depth (H, W)); per light l: facing (L, H, W) bool,
    hard visibility (L, H, W) float32 (point/spot/directional; NaN otherwise), area
    visibility fraction and its σ (L, H, W) float32 (rect/sphere; NaN otherwise);
    env_reflection (H, W, 3) float32 and reflective (H, W) bool; chain_lit (H, W) bool:
    the pixel's mirror chain (oracle.mirror_chains, to the reference's recursion) ends on
    a surface that every point, spot and directional light reaches (False without
    such lights); meta."""

    object_id: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    depth: np.ndarray
    facing: np.ndarray
    hard: np.ndarray
    area: np.ndarray
    area_sigma: np.ndarray
    env_reflection: np.ndarray
    reflective: np.ndarray
    chain_lit: np.ndarray
    meta: dict
    cached: bool


def _render_oracles(mi, scene: Scene, settings: ReferenceSettings, work_dir: Path):
    times = {}
    start = time.perf_counter()
    _log.info("%s: ray-tracing the oracles (primary hits, visibility of %d light(s), reflections)", scene.name,
              len(scene.lights))
    mi_scene = to_mitsuba(mi, scene, work_dir)
    hit = oracle.primary(mi, mi_scene, scene)
    times["primary"] = time.perf_counter() - start
    t = time.perf_counter()
    hard = oracle.hard_visibility(mi, mi_scene, scene, hit)
    times["hard"] = time.perf_counter() - t
    t = time.perf_counter()
    area = np.full_like(hard, np.nan)
    sigma = np.full_like(hard, np.nan)
    for index, light in enumerate(scene.lights):
        if isinstance(light, oracle.AREA_LIGHTS):
            area[index], sigma[index] = oracle.area_visibility(mi, mi_scene, scene, hit, index,
                                                               settings.area_samples,
                                                               seed=settings.oracle_seed(index))
            _log.info("%s: area light %d visibility done, %d rays a pixel (%.1f s)", scene.name, index,
                      settings.area_samples, time.perf_counter() - start)
    times["area"] = time.perf_counter() - t
    t = time.perf_counter()
    env = oracle.environment_reflection(mi, mi_scene, scene, hit)
    times["environment"] = time.perf_counter() - t
    t = time.perf_counter()
    chains = oracle.mirror_chains(mi, mi_scene, scene, mirror_reference_recursion())
    hard_lights = [i for i, light in enumerate(scene.lights) if isinstance(light, oracle.HARD_LIGHTS)]
    chain_lit = hit.hit & bool(hard_lights) & chains.lit[hard_lights].all(axis=0)
    times["mirror_chains"] = time.perf_counter() - t
    arrays = {
        "chain_lit": chain_lit.astype(np.float32),
        "object_id": hit.object_id.astype(np.float32), "position": hit.position, "normal": hit.normal,
        "depth": hit.depth, "env_reflection": env, "reflective": oracle.reflective_mask(scene, hit).astype(np.float32),
    }
    per_light = {"facing": oracle.facing(scene, hit).astype(np.float32), "hard": hard, "area": area,
                 "area_sigma": sigma}
    for name, stack in per_light.items():  # the cache stores (H, W) planes: one per light
        for index, plane in enumerate(stack):
            arrays[f"{name}.{index}"] = plane
    meta = {"kind": "oracles", "variant": mi.variant(), "mitsuba_version": mitsuba_version(mi),
            "area_samples": int(round(np.sqrt(settings.area_samples))) ** 2,
            "area_sigma_mean": float(np.nanmean(sigma)) if np.isfinite(sigma).any() else None,
            "time_s": times}
    return arrays, meta


def oracles_key(scene: Scene, settings: ReferenceSettings, variant: str, version: str) -> str:
    """The cache key of the oracles (computable without Mitsuba, like reference_key)."""
    return cache_key({
        "kind": "oracles", "version": ORACLE_VERSION, "scene": scene_payload(scene),
        "area_samples": settings.area_samples, "variant": variant, "mitsuba": version, **settings.key_fields(),
    })


def oracles(mi, scene: Scene, settings: ReferenceSettings, cache: ReferenceCache) -> Oracles:
    """The oracles of `scene` (from the cache when they are there)."""
    key = oracles_key(scene, settings, mi.variant(), mitsuba_version(mi))
    entry, created = cache.get_or_create(key, lambda: _render_oracles(mi, scene, settings, cache.root / "work"))
    a = entry.arrays()
    shape = a["depth"].shape

    def stack(name):
        planes = [a[f"{name}.{i}"] for i in range(len(scene.lights))]
        return np.array(planes, np.float32).reshape((len(planes),) + shape)

    return Oracles(
        object_id=np.rint(a["object_id"]).astype(np.int32), position=a["position"], normal=a["normal"],
        depth=a["depth"], facing=stack("facing") > 0.5, hard=stack("hard"), area=stack("area"),
        area_sigma=stack("area_sigma"), env_reflection=a["env_reflection"], reflective=a["reflective"] > 0.5,
        chain_lit=a["chain_lit"] > 0.5, meta=dict(entry.meta), cached=not created,
    )
