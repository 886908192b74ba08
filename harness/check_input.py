"""Thresholds and results files for `penumbra check` (harness.check evaluates them).

A thresholds file is TOML: a list of ``[[threshold]]`` tables and nothing else.
Every key is checked (unknown keys, missing required keys, wrong types, NaN/Inf,
negative limits are errors; ints are accepted where floats are, bools never)::

    [[threshold]]
    scene = "box_on_plane"      # required; "*" (or any fnmatch pattern) matches all
    technique = "shadow_volume" # required; "*" or a pattern, like scene
    metric = "edge_error"       # required; a metric name that appears in the records
    shading = "blinn_phong"     # optional; matches the record's `shading` (pattern)
    params = { bias = 0.005 }   # optional; the record's params must contain every key
                                # with an equal value (1 == 1.0; bools only equal bools;
                                # strings only equal strings); scalars only
    max = 0.02                  # every matching record's value must be <= max
    mean = 0.01                 # the mean over the matching records must be <= mean
    p95 = 0.03                  # the 95th percentile (numpy linear interpolation) over
                                # the matching records must be <= p95
    max = { warn = 0.01, fail = 0.02 }   # any form may instead give idiff-style levels:
                                # above `warn` the check warns, above `fail` it fails
                                # (either may be left out; warn <= fail; a bare number
                                # is the fail level)

    allow_degenerate = true     # optional; the matching records may be degenerate

At least one of `max`, `mean`, `p95` is required (unless the entry only allows
degenerate records, which needs no metric); each form given is its own check. Key paths
in errors count entries from 0: ``threshold[2].max.warn``.

A results file is a penumbra run's results.json: ``{"records": [...], ...}``; only what
the check reads is validated (scene, technique, shading, params, degenerate, metrics).
"""
from __future__ import annotations

import fnmatch
import json
import math
import numbers
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

FORMS = ("max", "mean", "p95")
LEVELS = ("warn", "fail")
_KEYS = {"scene", "technique", "metric", "shading", "params", "allow_degenerate", *FORMS}


class CheckError(ValueError):
    """A user mistake in a thresholds or results file: one line, the CLI's exit 2."""

    def __init__(self, source: str, key: str, problem: str):
        # one line even for a key like "a\nb" (TOML quoted keys may hold any character)
        key, problem = _printable(key), _printable(problem)
        super().__init__(": ".join(part for part in (str(source), key, problem) if part))
        self.source = str(source)
        self.key = key
        self.problem = problem


def _printable(text: str) -> str:
    """`text` with control characters (newlines, tabs, ...) escaped as in repr()."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def _describe(value: Any) -> str:
    text = repr(value)
    text = text if len(text) <= 40 else text[:37] + "..."
    return f"{type(value).__name__} {text}"


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


# --------------------------------------------------------------------- thresholds


@dataclass(frozen=True)
class Threshold:
    """One ``[[threshold]]`` entry. `source` and `key` (``threshold[i]``) locate it
    for error messages; `limits` maps each form to its fail level, `warns` each form
    to its warn level (a form may have either or both)."""

    scene: str
    technique: str
    metric: str
    limits: dict
    params: dict = field(default_factory=dict)
    shading: Optional[str] = None
    source: str = "<thresholds>"
    key: str = "threshold[0]"
    allow_degenerate: bool = False
    warns: dict = field(default_factory=dict)

    def forms(self) -> list[str]:
        """The forms this entry checks, in FORMS order."""
        return [f for f in FORMS if f in self.limits or f in self.warns]

    def matches(self, record: dict) -> bool:
        """Scene, technique, shading and params match (the metric is not looked at)."""
        if not fnmatch.fnmatchcase(record["scene"], self.scene):
            return False
        if not fnmatch.fnmatchcase(record["technique"], self.technique):
            return False
        if self.shading is not None and not fnmatch.fnmatchcase(str(record.get("shading") or ""), self.shading):
            return False
        have = record.get("params") or {}
        return all(k in have and _param_equal(have[k], v) for k, v in self.params.items())


def _param_equal(have: Any, want: Any) -> bool:
    if isinstance(want, bool) or isinstance(have, bool):
        return isinstance(want, bool) and isinstance(have, bool) and have == want
    if _is_number(want):
        return _is_number(have) and _float(have) == _float(want)
    return type(have) is type(want) and have == want


def _string(table: dict, name: str, key: str, source: str, required: bool = True) -> Optional[str]:
    if name not in table:
        if required:
            raise CheckError(source, key, f"missing required key '{name}'")
        return None
    value = table[name]
    if not isinstance(value, str) or not value:
        raise CheckError(source, f"{key}.{name}", f"must be a non-empty string, got {_describe(value)}")
    return value


def _float(value) -> float:
    """float(value), ±inf for an int past float range (TOML ints are unbounded in
    tomllib; float(10**400) raises OverflowError)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _limit(value: Any, key: str, source: str) -> float:
    if not _is_number(value):
        raise CheckError(source, key, f"must be a number, got {_describe(value)}")
    x = _float(value)
    if not math.isfinite(x):
        raise CheckError(source, key, f"must be finite, got {_describe(value)}")
    if x < 0:
        raise CheckError(source, key, f"must be >= 0 (metrics are errors, lower is better), got {value!r}")
    return x


def _levels(value: Any, key: str, source: str) -> tuple[Optional[float], Optional[float]]:
    """(warn, fail) of a form: a number is the fail level; a table {warn, fail}."""
    if not isinstance(value, dict):
        return None, _limit(value, key, source)
    for name in value:
        if name not in LEVELS:
            raise CheckError(source, f"{key}.{name}", "unknown key (known: fail, warn)")
    if not value:
        raise CheckError(source, key, "needs a level: warn, fail or both")
    warn, fail = (_limit(value[n], f"{key}.{n}", source) if n in value else None for n in LEVELS)
    if warn is not None and fail is not None and warn > fail:
        raise CheckError(source, f"{key}.warn", f"must be <= fail ({fail!r}), got {warn!r}")
    return warn, fail


def _params(value: Any, key: str, source: str) -> dict:
    if not isinstance(value, dict):
        raise CheckError(source, key, f"must be a table, got {_describe(value)}")
    out = {}
    for name, v in value.items():
        if isinstance(v, bool) or isinstance(v, str):
            out[name] = v
        elif _is_number(v):
            if not math.isfinite(_float(v)):
                raise CheckError(source, f"{key}.{name}", f"must be finite, got {_describe(v)}")
            out[name] = v
        else:
            raise CheckError(source, f"{key}.{name}", f"must be a number, string or bool, got {_describe(v)}")
    return out


def parse_thresholds(data: Any, source: str = "<thresholds>") -> list[Threshold]:
    """Validate parsed TOML (a dict) into Thresholds; raises CheckError."""
    if not isinstance(data, dict):
        raise CheckError(source, "", f"must be a table, got {_describe(data)}")
    for name in data:
        if name != "threshold":
            raise CheckError(source, name, "unknown key (expected only [[threshold]] entries)")
    entries = data.get("threshold")
    if entries is None:
        raise CheckError(source, "", "no [[threshold]] entries")
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise CheckError(source, "threshold", f"must be an array of tables ([[threshold]]), got {_describe(entries)}")
    if not entries:
        raise CheckError(source, "threshold", "no [[threshold]] entries")
    out = []
    for i, table in enumerate(entries):
        key = f"threshold[{i}]"
        for name in table:
            if name not in _KEYS:
                raise CheckError(source, f"{key}.{name}", f"unknown key (known: {', '.join(sorted(_KEYS))})")
        scene = _string(table, "scene", key, source)
        technique = _string(table, "technique", key, source)
        allow = table.get("allow_degenerate", False)
        if not isinstance(allow, bool):
            raise CheckError(source, f"{key}.allow_degenerate", f"must be true or false, got {_describe(allow)}")
        levels = {form: _levels(table[form], f"{key}.{form}", source) for form in FORMS if form in table}
        limits = {form: fail for form, (_, fail) in levels.items() if fail is not None}
        warns = {form: warn for form, (warn, _) in levels.items() if warn is not None}
        metric = _string(table, "metric", key, source, required=not allow or bool(levels))
        shading = _string(table, "shading", key, source, required=False)
        params = _params(table["params"], f"{key}.params", source) if "params" in table else {}
        if not levels and not allow:
            raise CheckError(source, key, f"needs a limit: one or more of {', '.join(FORMS)}")
        if levels and metric is None:
            raise CheckError(source, key, "missing required key 'metric'")
        out.append(Threshold(scene, technique, metric, limits, params, shading, source, key, allow, warns))
    return out


def _read_bytes(path, kind: str) -> bytes:
    """The bytes of a `kind` ("thresholds", "results") file; CheckError when it cannot be
    read."""
    source = str(path)
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise CheckError(source, "", f"no such {kind} file") from None
    except IsADirectoryError:
        raise CheckError(source, "", f"is a directory, not a {kind} file") from None
    except OSError as exc:
        raise CheckError(source, "", f"cannot read: {exc.strerror or exc}") from None


def load_thresholds(path) -> list[Threshold]:
    """Read and validate a thresholds TOML file; raises CheckError."""
    source = str(path)
    raw = _read_bytes(path, "thresholds")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise CheckError(source, "", f"invalid TOML: {exc}") from None
    return parse_thresholds(data, source)


# ------------------------------------------------------------------------ results


def parse_results(data: Any, source: str = "<results>") -> list[dict]:
    """Validate a parsed results.json (``{"records": [...], "environment": {...}}``)
    as far as the check uses it; returns the records. Raises CheckError."""
    if not isinstance(data, dict):
        raise CheckError(source, "", f"must be a JSON object with 'records', got {_describe(data)}")
    if "records" not in data:
        raise CheckError(source, "", "missing key 'records'")
    records = data["records"]
    if not isinstance(records, list):
        raise CheckError(source, "records", f"must be a list, got {_describe(records)}")
    for i, rec in enumerate(records):
        key = f"records[{i}]"
        if not isinstance(rec, dict):
            raise CheckError(source, key, f"must be an object, got {_describe(rec)}")
        for name in ("scene", "technique"):
            if not isinstance(rec.get(name), str) or not rec[name]:
                raise CheckError(source, f"{key}.{name}", f"must be a non-empty string, got {_describe(rec.get(name))}")
        if "shading" in rec and rec["shading"] is not None and not isinstance(rec["shading"], str):
            raise CheckError(source, f"{key}.shading", f"must be a string, got {_describe(rec['shading'])}")
        if not isinstance(rec.get("params", {}), dict):
            raise CheckError(source, f"{key}.params", f"must be an object, got {_describe(rec['params'])}")
        if rec.get("degenerate") is not None and not (isinstance(rec["degenerate"], str) and rec["degenerate"]):
            raise CheckError(source, f"{key}.degenerate", f"must be a non-empty string, got {_describe(rec['degenerate'])}")
        metrics = rec.get("metrics")
        if not isinstance(metrics, dict):
            raise CheckError(source, f"{key}.metrics", f"must be an object, got {_describe(metrics)}")
        for name, value in metrics.items():
            if name == "within_noise":
                if not isinstance(value, dict):
                    raise CheckError(source, f"{key}.metrics.within_noise", f"must be an object, got {_describe(value)}")
                for flag, b in value.items():
                    if not isinstance(b, bool):
                        raise CheckError(source, f"{key}.metrics.within_noise.{flag}", f"must be true or false, got {_describe(b)}")
            elif value is not None and not (_is_number(value) and math.isfinite(_float(value))):
                raise CheckError(source, f"{key}.metrics.{name}", f"must be a finite number or null, got {_describe(value)}")
    return records


def load_results(path) -> list[dict]:
    """Read and validate results.json; returns its records. Raises CheckError."""
    source = str(path)
    raw = _read_bytes(path, "results")
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckError(source, "", f"not valid JSON: {exc}") from None
    return parse_results(data, source)
