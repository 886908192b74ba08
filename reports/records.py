"""Reading plain result records (dicts) for reports — never importing their producer.

A record is `{scene, technique, params, shading, metrics: {name: value|None,
within_noise: {name: bool}}, time_s: {pass: s, total}, passes: [{name, status,
reason}], reference: {...}, work: {counter: count}}`; every field is optional
here, so partial records (and older results.json without `work`) still render.
"""
from __future__ import annotations

import math

#: Preferred order of metric columns; other names follow alphabetically.
METRIC_ORDER = ("relmse", "flip", "psnr", "mirror_relmse", "mirror_lit_relmse", "mirror_flip",
                "acne_rate", "leak_rate", "acne_mae", "leak_mae", "edge_error",
                "penumbra_mae", "penumbra_rmse", "umbra_error", "lit_error",
                "env_rmse", "env_relmse", "env_de2000_mean", "env_de2000_p95", "env_flip",
                "noise_floor")

#: Pseudo-metric for time in plots and sweeps: time_s.total in milliseconds.
TIME_MS = "time_ms"

DASH = "—"

#: The work counters of a record's `work` (machine-independent counts of what the
#: technique did; docs/work.md), in the order the report lists them.
WORK_COUNTERS = ("triangles", "draws", "fragments_rasterized", "depth_tests", "stencil_ops",
                 "fragments_passed", "fragments_shaded", "texture_taps", "map_texels", "map_bytes", "passes")

#: Short names of the counters in a record's compact work text: (one, several).
WORK_SHORT = {"triangles": ("tri", "tris"), "draws": ("draw", "draws"),
              "fragments_rasterized": ("frag rasterized", "frags rasterized"),
              "depth_tests": ("depth test", "depth tests"), "stencil_ops": ("stencil op", "stencil ops"),
              "fragments_passed": ("frag passed", "frags passed"), "fragments_shaded": ("frag shaded", "frags shaded"),
              "texture_taps": ("tap", "taps"), "map_texels": ("map texel", "map texels"),
              "map_bytes": ("map byte", "map bytes"), "passes": ("pass", "passes")}


def _param_text(value) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def params_text(params: dict | None, skip: tuple[str, ...] = ()) -> str:
    """"k=v, k=v" in key order (empty string when there are none)."""
    if not params:
        return ""
    return ", ".join(f"{k}={_param_text(params[k])}" for k in sorted(params) if k not in skip)


def record_params(record: dict) -> dict:
    """What a study or sweep can put on its x axis: the record's technique params and,
    for a scene variant, its scene parameters by key path ("objects.ball.rings")."""
    return {**(record.get("params") or {}), **(record.get("scene_params") or {})}


def base_scene(record: dict) -> str:
    """The scene a record's scene varies (its `scene_base`), or its scene."""
    return str(record.get("scene_base") or record.get("scene", ""))


def record_key(record: dict) -> str:
    """The key that ties a record to its images in SceneImages.techniques: the record's
    "id" when it has one, else "technique[k=v,...]" (params sorted by name) plus
    "@shading" when a shading model is named."""
    if record.get("id") is not None:
        return str(record["id"])
    key = str(record.get("technique", "?"))
    params = record.get("params") or {}
    if params:
        key += "[" + ",".join(f"{k}={_param_text(params[k])}" for k in sorted(params)) + "]"
    if record.get("shading"):
        key += f"@{record['shading']}"
    return key


def finite_number(v) -> float | None:
    """v as a finite float, or None (None, bools, non-numbers, NaN and ±inf)."""
    if v is None or isinstance(v, bool):
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def time_ms(record: dict) -> float | None:
    """time_s.total in milliseconds, or None."""
    total = (record.get("time_s") or {}).get("total")
    f = finite_number(total)
    return None if f is None else f * 1000.0


#: A metric name's prefix for one object's relMSE: "relmse_by_object.ball" is the
#: record's relmse_by_object["ball"].
BY_OBJECT = "relmse_by_object."


def metric_value(record: dict, name: str) -> float | None:
    """A metric as a finite float or None (TIME_MS gives time_ms; BY_OBJECT + a name
    that object's relMSE)."""
    if name == TIME_MS:
        return time_ms(record)
    if name.startswith(BY_OBJECT):
        return finite_number((record.get("relmse_by_object") or {}).get(name.removeprefix(BY_OBJECT)))
    return finite_number((record.get("metrics") or {}).get(name))


def work_value(record: dict, name: str) -> float | None:
    """The work counter `name` of the record as a finite float, or None (no `work`, as
    in older records, or no such counter)."""
    work = record.get("work")
    return finite_number(work.get(name)) if isinstance(work, dict) else None


#: Pseudo-counter for cost axes: map_bytes / map_texels, the stored bytes per texel of
#: the shadow maps a record's lookups read (None without shadow maps).
BYTES_PER_TEXEL = "bytes_per_texel"


def cost_value(record: dict, cost: str) -> float | None:
    """A cost axis value: TIME_MS gives time_ms, BYTES_PER_TEXEL map_bytes / map_texels,
    any other name the work counter."""
    if cost == TIME_MS:
        return time_ms(record)
    if cost == BYTES_PER_TEXEL:
        texels, size = work_value(record, "map_texels"), work_value(record, "map_bytes")
        return size / texels if texels and size is not None else None
    return work_value(record, cost)


def cost_label(cost: str) -> str:
    """The axis label of a cost: "time (ms)", or the counter's name in words."""
    if cost == BYTES_PER_TEXEL:
        return "shadow-map bytes per texel"
    return "time (ms)" if cost == TIME_MS else cost.replace("_", " ")


def has_work(record: dict) -> bool:
    """Whether the record carries any work counter."""
    return any(work_value(record, n) is not None for n in WORK_COUNTERS)


def count_text(v) -> str:
    """A count in a compact readable form: 950, 64 k, 1.23 M, 4.5 G; None → "—"."""
    f = finite_number(v)
    if f is None:
        return DASH
    if abs(f) < 1000:
        return f"{f:.0f}" if float(f).is_integer() else f"{f:.3g}"
    for unit, scale in (("k", 1e3), ("M", 1e6), ("G", 1e9), ("T", 1e12)):
        text = f"{f / scale:.3g}"
        if abs(float(text)) < 1000 or unit == "T":
            return f"{text} {unit}"
    return f"{f:.3g}"  # not reached


def within_noise(record: dict, name: str) -> bool:
    return bool(((record.get("metrics") or {}).get("within_noise") or {}).get(name))


def metric_names(records) -> list[str]:
    """Every scalar metric name in the records, METRIC_ORDER first, then alphabetical."""
    seen = set()
    for r in records:
        for k, v in (r.get("metrics") or {}).items():
            if k != "within_noise" and (v is None or isinstance(v, (int, float))) and not isinstance(v, bool):
                seen.add(k)
    ordered = [m for m in METRIC_ORDER if m in seen]
    return ordered + sorted(seen - set(ordered))


def format_number(v) -> str:
    """4 significant digits; None/NaN → "—"."""
    f = finite_number(v)
    if f is None:
        if isinstance(v, float) and math.isinf(v):
            return "∞" if v > 0 else "−∞"
        return DASH
    if f != 0 and (abs(f) < 1e-3 or abs(f) >= 1e5):
        return f"{f:.3e}"
    return f"{f:.4g}"


def skipped_passes(record: dict) -> list[dict]:
    return [p for p in (record.get("passes") or []) if p.get("status") == "skipped"]
