"""One record: a rasterizer technique against the ground truth of its scene.

A record (docs/metrics.md) is `{scene, technique, params, metrics, time_s, passes,
reference}` (`params`: every parameter as resolved; `params_set`: those the caller set): `metrics` holds every metric that applies to the scene (plus
`within_noise` flags), `time_s` the technique's passes, `passes` what ran, was reused
or was skipped and why (metric groups that do not apply to the scene are listed as
skipped), `reference` the ground truth's variant, spp, noise floor and cache status.
"""
from __future__ import annotations

import hashlib
import importlib.metadata

import numpy as np

from rasterizer import render
from rasterizer.techniques import get as get_technique
from scenes.model import Scene

from . import degenerate, perceptual, regions
from . import metrics as m
from .cache import ReferenceCache
from .oracle import AREA_LIGHTS, HARD_LIGHTS
from .reference import Oracles, Reference, ReferenceSettings, oracles, reference


def _skip(passes: list, name: str, reason: str) -> None:
    passes.append({"name": name, "status": "skipped", "reason": reason})


def _ground_truth_pass(passes: list, name: str, cached: bool, seconds) -> None:
    passes.append({"name": name, "status": "reused" if cached else "ran",
                   "reason": "from the reference cache" if cached else f"rendered in {seconds:.2f} s"})


FLIP_CACHE_VERSION = 3


def _digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a, np.float32)
    return hashlib.sha256(a.tobytes()).hexdigest() + str(a.shape)


def metric_cache(cache: ReferenceCache) -> ReferenceCache:
    """The derived-metrics namespace beside the references: ROOT/metrics (same atomic,
    locked entries; `penumbra cache info|clear` lists it separately)."""
    return ReferenceCache(cache.root / "metrics")


def cached_flip_map(cache: ReferenceCache, test: np.ndarray, reference: np.ndarray,
                    valid: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
    """(HDR-FLIP map (H, W) float32 of test against reference, whether it came from the
    cache). The map is a pure function of the two images, so it is cached by their
    content (and flip-evaluator's version): an unchanged image against an unchanged
    reference is not evaluated again."""
    from .cache import cache_key

    cache = metric_cache(cache)
    key = cache_key({"kind": "flip_map", "version": FLIP_CACHE_VERSION, "mode": "HDR",
                     "flip_evaluator": importlib.metadata.version("flip-evaluator"),
                     "test": _digest(test), "reference": _digest(reference),
                     "valid": None if valid is None else _digest(valid)})
    entry, created = cache.get_or_create(
        key, lambda: ({"flip": perceptual.flip_map(test, reference, "HDR", valid)}, {"kind": "flip_map"}))
    return entry.arrays("flip")["flip"], not created


def _flip_pass(passes: list, name: str, cached: bool) -> None:
    passes.append({"name": name, "status": "reused" if cached else "ran",
                   "reason": "FLIP map from the cache (the same image against the same reference)" if cached
                   else "HDR-FLIP evaluated (cached by image content)"})


def image_metrics(frame, ref: Reference, counted: np.ndarray, flip_map: np.ndarray | None = None) -> dict:
    """relMSE, FLIP and PSNR of the image against the path-traced reference over the
    `counted` pixels (H, W) bool: every pixel but the visible emitters (harness.regions).
    PSNR's peak is the reference's maximum over those pixels."""
    return {"relmse": m.relmse(frame.color, ref.mean, counted),
            "flip": m.flip(frame.color, ref.mean, counted, precomputed=flip_map),
            "psnr": m.psnr(frame.color, ref.mean, counted)}


def region_metrics(scene: Scene, frame, ref: Reference, orc: Oracles, flip_map: np.ndarray,
                   mirror: np.ndarray) -> tuple[dict, dict, dict]:
    """The errors on the regions techniques are about: (metrics, noise floors,
    relmse_by_object). mirror_relmse / mirror_flip over the pixels whose primary hit is a
    planar mirror (absent when none is seen); mirror_lit_relmse over those of them whose
    reflection chain ends on a surface every hard light reaches — the reflection itself,
    where shadows (which `mirror` alone does not draw) make no difference; scenes with
    area lights have no such binary region and skip it. relmse_by_object: object name →
    relMSE over the pixels that see it. mirror: (H, W) bool planar-mirror pixels
    (regions.planar_mirror_pixels)."""
    objects = regions.object_pixels(scene, orc.object_id)
    masks = {f"object {name}": mask for name, mask in objects.items()}
    if mirror.any():
        masks["mirror_relmse"] = mirror
        lit_end = mirror & orc.chain_lit
        if lit_end.any() and not lights_of(scene, AREA_LIGHTS):
            masks["mirror_lit_relmse"] = lit_end
    relmses = m.relmse_regions(frame.color, ref.mean, masks)  # one relMSE map for every region
    found, floors = {}, {}
    if "mirror_relmse" in masks:
        found["mirror_relmse"] = relmses["mirror_relmse"]
        found["mirror_flip"] = m.flip(frame.color, ref.mean, mirror, precomputed=flip_map)
        floors["mirror_relmse"] = m.noise_floor(ref.mean, ref.variance, mirror)
    if "mirror_lit_relmse" in masks:
        found["mirror_lit_relmse"] = relmses["mirror_lit_relmse"]
        floors["mirror_lit_relmse"] = m.noise_floor(ref.mean, ref.variance, masks["mirror_lit_relmse"])
    by_object = {name: m.summarize({"v": relmses[f"object {name}"]})["v"] for name in objects}
    return found, floors, by_object


def lights_of(scene: Scene, kinds) -> list[int]:
    return [i for i, light in enumerate(scene.lights) if isinstance(light, kinds)]


def valid_pixels(frame, orc: Oracles, light: int, shows: np.ndarray | None = None) -> np.ndarray:
    """Valid pixels for light l: same object both sides, facing the light, off edges —
    and, given `shows` (L, H, W) bool (harness.regions.shows), where that light's shadow
    can show at all."""
    valid = m.valid_mask(frame.object_id, orc.object_id, facing=orc.facing[light])
    return valid if shows is None else valid & shows[light]


def record_images(scene: Scene, frame, ref: Reference, orc: Oracles, maps: dict) -> dict:
    """A record's arrays, as the report and `compare --out` show them: "reference" and
    "image" (H, W, 3) float32, "flip" (H, W) float32 (compare's maps), and for a scene
    with lights the first light's "shadow" (the technique's factor), "visibility" (the
    oracle's: hard, or the area light's) (H, W) float32 and "valid" (H, W) bool."""
    images = {"reference": ref.mean, "image": frame.color, "flip": maps["flip"]}
    if scene.lights:
        light = 0
        hard = orc.hard[light]
        images["shadow"] = frame.shadow[light]
        images["visibility"] = np.nan_to_num(orc.area[light] if np.isnan(hard).all() else hard).astype(np.float32)
        images["valid"] = valid_pixels(frame, orc, light, maps["shows"])
    return images


def pool_metrics(parts: list, root: bool = False) -> m.Metric:
    """Combine per-light metrics (means over their pixels) into one mean over all the
    pixels counted; `root` for RMS metrics."""
    count = sum(p.count for p in parts)
    error_map = np.sum([p.error_map for p in parts], axis=0).astype(np.float32)
    if not count:
        return m.Metric(float("nan"), error_map, 0)
    if root:
        return m.Metric(float(np.sqrt(sum(p.value**2 * p.count for p in parts if p.count) / count)), error_map, count)
    return m.Metric(float(sum(p.value * p.count for p in parts if p.count) / count), error_map, count)


def hard_metrics(scene: Scene, frame, orc: Oracles, band_px: float, shows: np.ndarray | None = None) -> dict:
    """acne/leak rates and mean errors and edge_error pooled over the point, spot and
    directional lights (each light with its own valid pixels and boundary band). shows:
    regions.light_shows(scene, orc), computed here when not given."""
    shows = regions.light_shows(scene, orc) if shows is None else shows
    parts = [m.hard_shadow_metrics(frame.shadow[l], np.nan_to_num(orc.hard[l]) > 0.5,
                                   valid_pixels(frame, orc, l, shows), band_px)
             for l in lights_of(scene, HARD_LIGHTS)]
    return {name: pool_metrics([p[name] for p in parts]) for name in m.HARD_SHADOW_NAMES}


def soft_metrics(scene: Scene, frame, orc: Oracles, shows: np.ndarray | None = None) -> dict:
    """Penumbra/umbra/lit errors against the area-light visibility fraction, pooled over
    the area lights. shows: as for `hard_metrics`."""
    shows = regions.light_shows(scene, orc) if shows is None else shows
    parts = [m.soft_shadow_metrics(frame.shadow[l], np.nan_to_num(orc.area[l]), valid_pixels(frame, orc, l, shows))
             for l in lights_of(scene, AREA_LIGHTS)]
    return {name: pool_metrics([p[name] for p in parts], root=name.endswith("rmse")) for name in m.SOFT_SHADOW_NAMES}


def ground_truth(mi, scene: Scene, settings: ReferenceSettings, cache: ReferenceCache, truth: dict | None):
    """(reference, oracles, shows, degenerate reasons) of the scene — all the scene's, not
    a record's; with `truth` (a dict kept by the caller for the records of one scene)
    read from the cache and derived once, and kept there."""
    key = repr(settings)
    if truth is not None and key in truth:
        return truth[key]
    ref = reference(mi, scene, settings, cache)
    orc = oracles(mi, scene, settings, cache)
    shows = regions.light_shows(scene, orc)
    found = (ref, orc, shows, degenerate.reasons(scene, ref.mean, ref.variance, orc, shows))
    if truth is not None:
        truth[key] = found
    return found


def compare(mi, scene: Scene, scene_name: str, technique: str, params: dict, shading: str,
            settings: ReferenceSettings, cache: ReferenceCache, band_px: float = 2.0, memo=None,
            maps: dict | None = None, truth: dict | None = None):
    """Render the technique, get (or reuse) the reference and oracles, and measure.
    memo: a rasterizer PassMemo shared by the records of one scene (a sweep); maps: a
    dict that receives the maps measured on the way, for reports ("flip": (H, W)
    float32; "shows": (L, H, W) bool, where each light's shadow can show); truth: a dict
    shared by the records of one scene, like memo, that keeps the reference and oracles
    read from the cache once (records still say they came from the cache).
    Every record of a scene is measured against the same reference (the settings alone
    decide it; planar mirrors are covered to the technique's deepest recursion).
    Returns (record dict, frame, reference, oracles) — the arrays for reports."""
    frame = render(scene, technique, params, shading, memo)
    ref, orc, shows, reasons = ground_truth(mi, scene, settings, cache, truth)
    passes = list(frame.passes)
    _ground_truth_pass(passes, "reference", ref.cached, ref.meta.get("time_s", 0.0))
    _ground_truth_pass(passes, "oracles", orc.cached, sum(orc.meta.get("time_s", {}).values()))

    emitters = regions.emitter_pixels(scene, orc.object_id)
    counted = ~emitters
    flip_map, flip_cached = cached_flip_map(cache, frame.color, ref.mean, counted & (orc.object_id >= 0))
    _flip_pass(passes, "metrics:flip", flip_cached)
    if maps is not None:
        maps["flip"], maps["shows"] = flip_map, shows
    found = image_metrics(frame, ref, counted, flip_map)
    floor = m.noise_floor(ref.mean, ref.variance, counted)
    floors = {"relmse": floor}
    mirror = regions.planar_mirror_pixels(scene, orc.object_id)
    more, more_floors, by_object = region_metrics(scene, frame, ref, orc, flip_map, mirror)
    found.update(more)
    floors.update(more_floors)
    if "mirror_relmse" not in found:
        _skip(passes, "metrics:mirror", "no planar mirror in view")
    if lights_of(scene, HARD_LIGHTS):
        found.update(hard_metrics(scene, frame, orc, band_px, shows))
    else:
        _skip(passes, "metrics:hard_shadow", "no point, spot or directional light")
    if lights_of(scene, AREA_LIGHTS):
        found.update(soft_metrics(scene, frame, orc, shows))
        sigma = orc.meta.get("area_sigma_mean")
        if sigma is not None:
            floors.update({name: sigma for name in m.SOFT_SHADOW_NAMES})
    else:
        _skip(passes, "metrics:soft_shadow", "no area light")
    if frame.reflected is not None and orc.reflective.any() and scene.environment is not None:
        env_map, env_cached = cached_flip_map(cache, frame.reflected, orc.env_reflection, orc.reflective)
        _flip_pass(passes, "metrics:env_flip", env_cached)
        found.update(m.env_metrics(frame.reflected, orc.env_reflection, orc.reflective & (frame.object_id == orc.object_id),
                                   flip_precomputed=env_map))
    else:
        reason = ("the technique computes no reflections" if frame.reflected is None
                  else "no reflective surface under an environment")
        _skip(passes, "metrics:environment", reason)

    values = m.summarize(found)
    values["noise_floor"] = floor
    record = {
        "scene": scene_name,
        "technique": technique,
        "params": get_technique(technique).used(frame.params),  # not those that do not apply (multi_light's inner)
        "params_set": dict(params or {}),
        "shading": shading,
        "metrics": m.with_noise_flags(values, floors),
        "relmse_by_object": by_object,
        "counts": {name: int(metric.count) for name, metric in found.items()},
        "noise_floors": {name: float(f) for name, f in floors.items() if name in found and f is not None},
        "regions": {
            "image": "every pixel but visible emitters (area-light geometry, the environment seen directly)",
            "pixels": int(counted.sum()), "emitter_pixels": int(emitters.sum()),
            "mirror_pixels": int(mirror.sum()),
            "shadow": f"valid pixels where the light's direct radiance > {regions.SHOW_REL:g} × its 99th percentile",
        },
        "time_s": dict(frame.time_s),
        "work": dict(frame.work),
        "passes": passes,
        "reference": {
            "key": ref.path.name, "variant": ref.meta["variant"], "spp": ref.meta["spp"],
            "seeds": len(ref.meta["seeds"]), "seed": settings.seed, "integrator": ref.meta["integrator"],
            "pixel_sampling": ref.meta.get("pixel_sampling"), "transport": ref.meta.get("transport"),
            "noise_floor": floor,
            "cached": ref.cached, "oracles_cached": orc.cached, "area_samples": orc.meta.get("area_samples"),
            "area_sigma_mean": orc.meta.get("area_sigma_mean"), "mitsuba_version": ref.meta["mitsuba_version"],
        },
    }
    if reasons:
        record["degenerate"] = "; ".join(reasons)
    return record, frame, ref, orc
