"""Tuned parameters in suites: `params = { bias = "tuned" }` or `tuned = ["bias", …]`.

A case of `shadow_map` (or `reflection+shadow_map`) may leave any of its three bias
parameters (slope_bias, normal_offset, bias) to `penumbra tune`'s bias search
(harness.tune.tune_bias: default weights and rounds, at the suite's image size and the
case's shading), run against the scene's oracles; the bias parameters the case does not
leave to it are held at their values. The search runs once per scene content and
request: its result is cached beside the references (ROOT/metrics), keyed by the scene,
the image size, the shading, the fixed parameters, what is tuned and the oracles' key,
so a second run — or another case asking the same — reads it back.

The record's `params` are the tuned values; its `params_set` keep "tuned" where the
suite said so, and its `tuned` entry says what was chosen, how good it measured, and
whether it came from the cache (also a `tune` pass in `passes`).
"""
from __future__ import annotations

import time

from .tune_settings import BIAS_KINDS, DEFAULT_ROUNDS, DEFAULT_WEIGHTS

#: The parameter value that asks for tuning.
TUNED = "tuned"

#: Bump when the search or its defaults change: cached choices stop matching.
TUNED_VERSION = 1


def tuned_names(params: dict) -> list[str]:
    """The parameters `params` leaves to tuning, in BIAS_KINDS order."""
    return [k for k in BIAS_KINDS if params.get(k) == TUNED]


def has_shadow_map(technique: str) -> bool:
    """Whether the technique draws shadow_map's shadows (itself, or `reflection+shadow_map`)."""
    return technique == "shadow_map" or technique.endswith("+shadow_map")


def check_tunable(technique: str, params: dict) -> str | None:
    """Why the case cannot be tuned (None: it can): only shadow_map's bias parameters."""
    asked = [k for k, v in params.items() if v == TUNED]
    if not asked:
        return None
    if not has_shadow_map(technique):
        return f"only shadow_map's bias parameters can be tuned; technique '{technique}' has no shadow map"
    wrong = [k for k in asked if k not in BIAS_KINDS]
    if wrong:
        return f"'{wrong[0]}' cannot be tuned (tunable: {', '.join(BIAS_KINDS)})"
    return None


def without_tuned(params: dict) -> dict:
    """`params` without the entries left to tuning (what the technique can check now)."""
    return {k: v for k, v in params.items() if v != TUNED}


def resolve_tuned(scene, technique: str, params: dict, shading: str, orc, oracles_key: str, cache) -> tuple:
    """(params with each "tuned" entry replaced by the search's choice, the record's
    `tuned` entry). `orc`: the scene's Oracles; `cache`: the ReferenceCache."""
    from rasterizer.techniques import shadow_map

    from .cache import cache_key
    from .compare import metric_cache
    from .reference import scene_payload
    from .tune import tune_bias

    names = tuned_names(params)
    fixed = without_tuned(params)
    sm_names = set(shadow_map.TECHNIQUE.params)
    base = {k: v for k, v in fixed.items() if k in sm_names}
    defaults = shadow_map.TECHNIQUE.resolve({})
    base.update({k: base.get(k, defaults[k]) for k in BIAS_KINDS if k not in names})  # held where not tuned
    cam = scene.camera
    key = cache_key({"kind": "tuned_bias", "version": TUNED_VERSION, "scene": scene_payload(scene),
                     "size": [cam.width, cam.height], "shading": shading, "base": sorted(base.items()),
                     "tuned": names, "weights": sorted(DEFAULT_WEIGHTS.items()), "rounds": DEFAULT_ROUNDS,
                     "oracles": oracles_key})
    start = time.perf_counter()

    def search():
        result = tune_bias(scene, orc, base=base, shading=shading)
        return {}, {"kind": "tuned_bias", "chosen": result["chosen"], "metrics": result["metrics"],
                    "evaluations": result["evaluations"], "time_s": time.perf_counter() - start}

    entry, created = metric_cache(cache).get_or_create(key, search)
    chosen = {k: entry.meta["chosen"][k] for k in names}
    info = {"params": names, "chosen": chosen, "metrics": entry.meta["metrics"],
            "evaluations": entry.meta["evaluations"], "cached": not created, "time_s": entry.meta["time_s"]}
    return {**fixed, **chosen}, info


def tune_pass(info: dict) -> dict:
    """The record's `passes` entry of a tuning."""
    chosen = ", ".join(f"{k}={v:g}" for k, v in info["chosen"].items())
    how = "from the cache" if info["cached"] else f"searched in {info['time_s']:.1f} s, {info['evaluations']} settings"
    return {"name": "tune", "status": "reused" if info["cached"] else "ran",
            "reason": f"bias tuned on this scene against the oracles ({how}): {chosen}"}
