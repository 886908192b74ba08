"""The rows of the report's record tables, and the small text helpers its sections
share (anchors, a record's shown parameters, statuses, environment values)."""
from __future__ import annotations

import json
import math
import re

import numpy as np

from .records import (DASH, TIME_MS, WORK_COUNTERS, WORK_SHORT, count_text, format_number, metric_value,
                      params_text, record_key, skipped_passes, within_noise, work_value)

STATUS_RANK = {"pass": 0, "warn": 1, "cannot_resolve": 2, "fail": 3}


def shown_params(record: dict) -> dict:
    """The parameters a reader needs: those the run set (`params_set`) when the record
    says, else all of them."""
    given = record.get("params_set")
    return given if given is not None else (record.get("params") or {})


def slug(text: str, taken: set[str]) -> str:
    """A file-name and anchor-safe form of `text`, unique (case-insensitively) among
    `taken`, to which it is added."""
    base = re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("._")[:60] or "x"
    found, n = base, 1
    while found.lower() in taken:
        n += 1
        found = f"{base}-{n}"
    taken.add(found.lower())
    return found


def threshold_matches(t: dict, record: dict) -> bool:
    """Whether a per-record check result belongs to `record`. harness.check's `max`
    results carry the record's scene, technique and full params (so sweep records that
    differ only in params get their own); `mean`/`p95` results are over a set of records
    (their scene/technique may be patterns) and belong to no single row. Optional
    "key"/"id" and "shading" narrow the match further."""
    if t.get("form", "max") != "max":
        return False
    if t.get("scene") != record.get("scene") or t.get("technique") != record.get("technique"):
        return False
    key = t.get("key", t.get("id"))
    if key is not None and str(key) != record_key(record):
        return False
    if t.get("params") is not None and dict(t["params"]) != dict(record.get("params") or {}):
        return False
    if t.get("shading") is not None and str(t["shading"]) != str(record.get("shading") or ""):
        return False
    return True


def status_text(status) -> str:
    return str(status).replace("_", " ") if status else DASH


def _time_title(record: dict) -> str:
    parts = [f"{k}: {format_number(float(v) * 1000.0)} ms"
             for k, v in (record.get("time_s") or {}).items()
             if k != "total" and isinstance(v, (int, float)) and not isinstance(v, bool)]
    return "; ".join(parts)


#: The counters of a row's compact work text (the others are in its title and the card).
WORK_BRIEF = ("fragments_shaded", "draws", "texture_taps", "stencil_ops")


def work_text(record: dict, names=WORK_BRIEF) -> str:
    """The record's work counters `names` in a compact readable form, e.g. "1.2 M frags
    shaded, 3 draws, 64 k taps"; counters it lacks are left out, stencil ops also when
    0 (most techniques make none). "" when the record has no `work`."""
    parts = []
    for name in names:
        v = work_value(record, name)
        if v is None or (name == "stencil_ops" and v == 0):
            continue
        one, several = WORK_SHORT.get(name, (name.replace("_", " "),) * 2)
        parts.append(f"{count_text(v)} {one if v == 1 else several}")
    return ", ".join(parts)


def work_title(record: dict) -> str:
    """Every work counter of the record with its exact count ("" without `work`)."""
    parts = [f"{name}: {int(v) if float(v).is_integer() else v}" for name in WORK_COUNTERS
             if (v := work_value(record, name)) is not None]
    return "; ".join(parts)


def _worst(checks: list[dict]):
    return max((t.get("status") for t in checks), key=lambda s: STATUS_RANK.get(s, 1), default=None)


def record_row(record: dict, key: str, metrics: list[str], thresholds: list[dict], anchor: str) -> dict:
    """One record's row of a records table: its `metrics` columns (with the verdicts of
    the checks that belong to it), time, work (compact text; every counter in its
    title), skipped passes and overall verdict."""
    mine = [t for t in thresholds if threshold_matches(t, record)]
    cells = []
    for name in metrics:
        value = (record.get("metrics") or {}).get(name)
        checks = [t for t in mine if t.get("metric") == name]
        title = "; ".join(f"{status_text(t.get('status'))}: {format_number(t.get('value'))} "
                          f"vs limit {format_number(t.get('limit'))}" for t in checks)
        cells.append({"text": format_number(value), "noise": within_noise(record, name),
                      "status": _worst(checks), "title": title})
    verdict = _worst(mine)
    skipped = skipped_passes(record)
    return {
        "scene": str(record.get("scene", "")), "technique": str(record.get("technique", "")),
        "params": params_text(shown_params(record)), "shading": str(record.get("shading") or ""),
        "key": key, "anchor": anchor, "cells": cells,
        "time": format_number(metric_value(record, TIME_MS)), "time_title": _time_title(record),
        "work": work_text(record) or DASH, "work_title": work_title(record),
        "skipped": len(skipped),
        "skipped_title": "; ".join(f"{p.get('name')}: {p.get('reason', '')}" for p in skipped),
        "degenerate": str(record.get("degenerate") or ""),
        "verdict": verdict, "verdict_text": status_text(verdict) if mine else DASH,
        "verdict_title": "; ".join(f"{t.get('metric')}: {status_text(t.get('status'))}" for t in mine),
    }


def json_safe(x):
    """`x` as JSON-able values: non-finite floats None, numpy scalars Python ones, other
    objects their str()."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.generic):
        return json_safe(x.item())
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return str(x)


def env_value(v) -> str:
    """An environment or reference value as shown: containers as sorted JSON."""
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(json_safe(v), sort_keys=True)
    return str(v)
