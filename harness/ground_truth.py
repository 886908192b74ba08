"""What a unit of `penumbra run` reads, named without Mitsuba; and the job that puts it
in the cache.

A unit (harness/plan.py) reads its scene's path-traced reference and oracle set from the
reference cache. Their cache keys (harness.reference `reference_key`, `oracles_key`)
depend on the scene's content, the reference settings (the path depth among them:
`ReferenceSettings.depth_for`, which covers planar mirrors to
`reference.mirror_reference_recursion()`), the Mitsuba variant and the Mitsuba version —
all known before Mitsuba is imported (`client_variant`). Local worker pools
(harness/run.py) and Dask clusters (harness/distributed.py) both schedule one
`ensure_ground_truth` job per distinct key before the units that read it.
"""
from __future__ import annotations

import dataclasses
import importlib.metadata
import os
import socket

from .cache import cache_key, canonical


def scene_hash(scene) -> str:
    """sha256 of the whole Scene's content (every field, arrays by their bytes): two
    scenes share a scene task only when everything a renderer can read is equal."""
    return cache_key({"scene": _plain(scene)})


def _plain(obj):
    """Dataclasses → tagged dicts, paths → strings, recursively (for `canonical`)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"__type__": type(obj).__name__,
                **{f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
    if isinstance(obj, dict) or hasattr(obj, "items"):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return canonical(obj)


def ground_truth_keys(scene, settings, variant: str, version: str) -> dict:
    """{"reference": cache key, "oracles": cache key} of the scene's ground truth."""
    from .reference import oracles_key, reference_key

    return {"reference": reference_key(scene, settings, variant, version),
            "oracles": oracles_key(scene, settings, variant, version)}


def ground_truth_needs(unit, variant: str, version: str) -> dict:
    """{dask key: (part, settings)} of the ground truth the unit's cases read: one
    reference and one oracle set, whatever the cases (records of a scene share them)."""
    return {f"{part}-{key}": (part, unit.settings)
            for part, key in ground_truth_keys(unit.scene, unit.settings, variant, version).items()}


def client_variant() -> tuple[str, str]:
    """(variant, Mitsuba version) this run's ground truth is named by (run() has set
    PENUMBRA_VARIANT to its choice, so this probes nothing)."""
    from .variant import choose_variant

    return choose_variant().variant, importlib.metadata.version("mitsuba")


def ensure_ground_truth(scene, settings, cache_root: str | None, part: str = "reference") -> dict:
    """Render (or find cached) the scene's path-traced reference (part="reference") or
    its oracles (part="oracles") in the cache at cache_root (None: the worker's default).
    Returns {part, key, rendered, variant, mitsuba, host, pid}: `rendered` is True only
    when this call made the cache entry."""
    from .cache import ReferenceCache
    from .reference import oracles, reference
    from .variant import activate, choose_variant, mitsuba_version

    mi = activate(choose_variant())
    cache = ReferenceCache(cache_root) if cache_root else ReferenceCache()
    make = {"reference": reference, "oracles": oracles}[part]
    found = make(mi, scene, settings, cache)
    variant, version = mi.variant(), mitsuba_version(mi)
    return {"part": part, "key": ground_truth_keys(scene, settings, variant, version)[part],
            "rendered": not found.cached, "variant": variant, "mitsuba": version, "host": socket.gethostname(),
            "pid": os.getpid()}
