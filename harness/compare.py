"""One record: a rasterizer technique against the ground truth of its scene.

A record (DESIGN.md) is `{scene, technique, params, metrics, time_s, passes,
reference}` (`params`: every parameter as resolved; `params_set`: those the caller set): `metrics` holds every metric that applies to the scene (plus
`within_noise` flags), `time_s` the technique's passes, `passes` what ran, was reused
or was skipped and why (metric groups that do not apply to the scene are listed as
skipped), `reference` the ground truth's variant, spp, noise floor and cache status.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata

import numpy as np

from rasterizer import render
from scenes.model import Scene

from . import metrics as m
from .cache import ReferenceCache
from .oracle import AREA_LIGHTS, HARD_LIGHTS
from .reference import Oracles, Reference, ReferenceSettings, oracles, reference


def _skip(passes: list, name: str, reason: str) -> None:
    passes.append({"name": name, "status": "skipped", "reason": reason})


def _ground_truth_pass(passes: list, name: str, cached: bool, seconds) -> None:
    passes.append({"name": name, "status": "reused" if cached else "ran",
                   "reason": "from the reference cache" if cached else f"rendered in {seconds:.2f} s"})


FLIP_CACHE_VERSION = 1


def _digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a, np.float32)
    return hashlib.sha256(a.tobytes()).hexdigest() + str(a.shape)


def metric_cache(cache: ReferenceCache) -> ReferenceCache:
    """The derived-metrics namespace beside the references: ROOT/metrics (same atomic,
    locked entries; `penumbra cache info|clear` lists it separately)."""
    return ReferenceCache(cache.root / "metrics")


def cached_flip_map(cache: ReferenceCache, test: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, bool]:
    """(HDR-FLIP map (H, W) float32 of test against reference, whether it came from the
    cache). The map is a pure function of the two images, so it is cached by their
    content (and flip-evaluator's version): an unchanged image against an unchanged
    reference is not evaluated again."""
    from .cache import cache_key

    cache = metric_cache(cache)
    key = cache_key({"kind": "flip_map", "version": FLIP_CACHE_VERSION, "mode": "HDR",
                     "flip_evaluator": importlib.metadata.version("flip-evaluator"),
                     "test": _digest(test), "reference": _digest(reference)})
    entry, created = cache.get_or_create(
        key, lambda: ({"flip": m.flip_map(test, reference, "HDR")}, {"kind": "flip_map"}))
    return entry.arrays("flip")["flip"], not created


def _flip_pass(passes: list, name: str, cached: bool) -> None:
    passes.append({"name": name, "status": "reused" if cached else "ran",
                   "reason": "FLIP map from the cache (the same image against the same reference)" if cached
                   else "HDR-FLIP evaluated (cached by image content)"})


def image_metrics(frame, ref: Reference, flip_map: np.ndarray | None = None) -> dict:
    """relMSE, FLIP and PSNR of the whole image against the path-traced reference."""
    return {"relmse": m.relmse(frame.color, ref.mean), "flip": m.flip(frame.color, ref.mean, precomputed=flip_map),
            "psnr": m.psnr(frame.color, ref.mean)}


def lights_of(scene: Scene, kinds) -> list[int]:
    return [i for i, light in enumerate(scene.lights) if isinstance(light, kinds)]


def valid_pixels(frame, orc: Oracles, light: int) -> np.ndarray:
    """Valid pixels for light l: same object both sides, facing the light, off edges."""
    return m.valid_mask(frame.object_id, orc.object_id, facing=orc.facing[light])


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


def hard_metrics(scene: Scene, frame, orc: Oracles, band_px: float) -> dict:
    """acne/leak/edge rates pooled over the point, spot and directional lights (each
    light with its own valid pixels and boundary band)."""
    parts = [m.hard_shadow_metrics(frame.shadow[l], np.nan_to_num(orc.hard[l]) > 0.5, valid_pixels(frame, orc, l), band_px)
             for l in lights_of(scene, HARD_LIGHTS)]
    return {name: pool_metrics([p[name] for p in parts]) for name in m.HARD_SHADOW_NAMES}


def soft_metrics(scene: Scene, frame, orc: Oracles) -> dict:
    """Penumbra/umbra/lit errors against the area-light visibility fraction, pooled over
    the area lights."""
    parts = [m.soft_shadow_metrics(frame.shadow[l], np.nan_to_num(orc.area[l]), valid_pixels(frame, orc, l))
             for l in lights_of(scene, AREA_LIGHTS)]
    return {name: pool_metrics([p[name] for p in parts], root=name.endswith("rmse")) for name in m.SOFT_SHADOW_NAMES}


def compare(mi, scene: Scene, scene_name: str, technique: str, params: dict, shading: str,
            settings: ReferenceSettings, cache: ReferenceCache, band_px: float = 2.0, memo=None,
            maps: dict | None = None):
    """Render the technique, get (or reuse) the reference and oracles, and measure.
    memo: a rasterizer PassMemo shared by the records of one scene (a sweep); maps: a
    dict that receives the error maps measured on the way ("flip": (H, W) float32), for
    reports.
    Returns (record dict, frame, reference, oracles) — the arrays for reports."""
    frame = render(scene, technique, params, shading, memo)
    if technique == "mirror":  # the path depth must cover the recursion being measured
        settings = dataclasses.replace(settings, mirror_recursion=int(frame.params["depth"]))
    ref = reference(mi, scene, settings, cache)
    orc = oracles(mi, scene, settings, cache)
    passes = list(frame.passes)
    _ground_truth_pass(passes, "reference", ref.cached, ref.meta.get("time_s", 0.0))
    _ground_truth_pass(passes, "oracles", orc.cached, sum(orc.meta.get("time_s", {}).values()))

    flip_map, flip_cached = cached_flip_map(cache, frame.color, ref.mean)
    _flip_pass(passes, "metrics:flip", flip_cached)
    if maps is not None:
        maps["flip"] = flip_map
    found = image_metrics(frame, ref, flip_map)
    floors = {"relmse": ref.meta["noise_floor"]}
    if lights_of(scene, HARD_LIGHTS):
        found.update(hard_metrics(scene, frame, orc, band_px))
    else:
        _skip(passes, "metrics:hard_shadow", "no point, spot or directional light")
    if lights_of(scene, AREA_LIGHTS):
        found.update(soft_metrics(scene, frame, orc))
        sigma = orc.meta.get("area_sigma_mean")
        if sigma is not None:
            floors.update({name: sigma for name in m.SOFT_SHADOW_NAMES})
    else:
        _skip(passes, "metrics:soft_shadow", "no area light")
    if frame.reflected is not None and orc.reflective.any() and scene.environment is not None:
        env_map, env_cached = cached_flip_map(cache, frame.reflected, orc.env_reflection)
        _flip_pass(passes, "metrics:env_flip", env_cached)
        found.update(m.env_metrics(frame.reflected, orc.env_reflection, orc.reflective & (frame.object_id == orc.object_id),
                                   flip_precomputed=env_map))
    else:
        reason = ("the technique computes no reflections" if frame.reflected is None
                  else "no reflective surface under an environment")
        _skip(passes, "metrics:environment", reason)

    values = m.summarize(found)
    values["noise_floor"] = ref.meta["noise_floor"]
    record = {
        "scene": scene_name,
        "technique": technique,
        "params": dict(frame.params),
        "params_set": dict(params or {}),
        "shading": shading,
        "metrics": m.with_noise_flags(values, floors),
        "time_s": dict(frame.time_s),
        "passes": passes,
        "reference": {
            "variant": ref.meta["variant"], "spp": ref.meta["spp"], "seeds": len(ref.meta["seeds"]),
            "integrator": ref.meta["integrator"], "noise_floor": ref.meta["noise_floor"],
            "cached": ref.cached, "oracles_cached": orc.cached, "area_samples": orc.meta.get("area_samples"),
            "area_sigma_mean": orc.meta.get("area_sigma_mean"), "mitsuba_version": ref.meta["mitsuba_version"],
        },
    }
    return record, frame, ref, orc
