"""Reading plain result records (dicts) for reports — never importing their producer.

A record is `{scene, technique, params, shading, metrics: {name: value|None,
within_noise: {name: bool}}, time_s: {pass: s, total}, passes: [{name, status,
reason}], reference: {...}}`; every field is optional here, so partial records
still render.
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


def _param_text(value) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def params_text(params: dict | None, skip: tuple[str, ...] = ()) -> str:
    """"k=v, k=v" in key order (empty string when there are none)."""
    if not params:
        return ""
    return ", ".join(f"{k}={_param_text(params[k])}" for k in sorted(params) if k not in skip)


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


def metric_value(record: dict, name: str) -> float | None:
    """A metric as a finite float or None (TIME_MS gives time_ms)."""
    if name == TIME_MS:
        return time_ms(record)
    return finite_number((record.get("metrics") or {}).get(name))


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
