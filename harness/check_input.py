"""Thresholds and results files for `penumbra check` (harness.check evaluates them).

A thresholds file is TOML: a list of ``[[threshold]]`` tables and nothing else.
Every key is checked (unknown keys, missing required keys, wrong types, NaN/Inf,
negative limits are errors; ints are accepted where floats are, bools never)::

    [[threshold]]
    scene = "box_on_plane"      # required; a name matches itself, "*" (or any fnmatch
                                # pattern) matches all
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
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from scenes import validation as v

FORMS = ("max", "mean", "p95")
LEVELS = ("warn", "fail")
_KEYS = {"scene", "technique", "metric", "shading", "params", "allow_degenerate", *FORMS}


class CheckError(ValueError):
    """A user mistake in a thresholds or results file: one line, the CLI's exit 2."""

    def __init__(self, source: str, key: str, problem: str):
        key, problem = v.printable(key), v.printable(problem)  # one line, whatever the key holds
        super().__init__(v.one_line(str(source), key, problem))
        self.source = str(source)
        self.key = key
        self.problem = problem


def _checked(parse, data: Any, source: str):
    """`parse(data, source)`, its `validation.Invalid` as a CheckError naming `source`."""
    try:
        return parse(data, source)
    except v.Invalid as exc:
        raise CheckError(source, exc.key, exc.problem) from None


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
        if not _name_matches(record["scene"], self.scene):
            return False
        if not _name_matches(record["technique"], self.technique):
            return False
        if self.shading is not None and not fnmatch.fnmatchcase(str(record.get("shading") or ""), self.shading):
            return False
        have = record.get("params") or {}
        return all(k in have and _param_equal(have[k], want) for k, want in self.params.items())


def _name_matches(name: str, pattern: str) -> bool:
    """A name equal to the entry's, or matching it as an fnmatch pattern (a scene
    variant's name, "area_light[lights.panel.u.0=2]", holds brackets: it matches itself)."""
    return name == pattern or fnmatch.fnmatchcase(name, pattern)


def _param_equal(have: Any, want: Any) -> bool:
    if isinstance(want, bool) or isinstance(have, bool):
        return isinstance(want, bool) and isinstance(have, bool) and have == want
    if v.is_number(want):
        return v.is_number(have) and v.to_float(have) == v.to_float(want)
    return type(have) is type(want) and have == want


def _string(table: dict, name: str, key: str, required: bool = True) -> Optional[str]:
    if name not in table:
        if required:
            raise v.Invalid(key, f"missing required key '{name}'")
        return None
    return v.non_empty(table[name], f"{key}.{name}")


def _limit(value: Any, key: str) -> float:
    x = v.number(value, key)
    if not math.isfinite(x):
        raise v.Invalid(key, f"must be finite, got {v.describe(value)}")
    if x < 0:
        raise v.Invalid(key, f"must be >= 0 (metrics are errors, lower is better), got {value!r}")
    return x


def _levels(value: Any, key: str) -> tuple[Optional[float], Optional[float]]:
    """(warn, fail) of a form: a number is the fail level; a table {warn, fail}."""
    if not isinstance(value, dict):
        return None, _limit(value, key)
    v.check_known(value, LEVELS, key)
    if not value:
        raise v.Invalid(key, "needs a level: warn, fail or both")
    warn, fail = (_limit(value[n], f"{key}.{n}") if n in value else None for n in LEVELS)
    if warn is not None and fail is not None and warn > fail:
        raise v.Invalid(f"{key}.warn", f"must be <= fail ({fail!r}), got {warn!r}")
    return warn, fail


def _params(value: Any, key: str) -> dict:
    out = {}
    for name, x in v.table(value, key).items():
        if isinstance(x, bool) or isinstance(x, str):
            out[name] = x
        elif v.is_number(x):
            if not math.isfinite(v.to_float(x)):
                raise v.Invalid(f"{key}.{name}", f"must be finite, got {v.describe(x)}")
            out[name] = x
        else:
            raise v.Invalid(f"{key}.{name}", f"must be a number, string or bool, got {v.describe(x)}")
    return out


def parse_thresholds(data: Any, source: str = "<thresholds>") -> list[Threshold]:
    """Validate parsed TOML (a dict) into Thresholds; raises CheckError."""
    return _checked(_thresholds, data, source)


def _thresholds(data: Any, source: str) -> list[Threshold]:
    for name in v.table(data, ""):
        if name != "threshold":
            raise v.Invalid(name, "unknown key (expected only [[threshold]] entries)")
    entries = data.get("threshold")
    if entries is None:
        raise v.Invalid("", "no [[threshold]] entries")
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise v.Invalid("threshold", f"must be an array of tables ([[threshold]]), got {v.describe(entries)}")
    if not entries:
        raise v.Invalid("threshold", "no [[threshold]] entries")
    return [_threshold(table, f"threshold[{i}]", source) for i, table in enumerate(entries)]


def _threshold(table: dict, key: str, source: str) -> Threshold:
    v.check_known(table, _KEYS, key)
    scene = _string(table, "scene", key)
    technique = _string(table, "technique", key)
    allow = v.boolean(table.get("allow_degenerate", False), f"{key}.allow_degenerate")
    levels = {form: _levels(table[form], f"{key}.{form}") for form in FORMS if form in table}
    limits = {form: fail for form, (_, fail) in levels.items() if fail is not None}
    warns = {form: warn for form, (warn, _) in levels.items() if warn is not None}
    metric = _string(table, "metric", key, required=not allow or bool(levels))
    shading = _string(table, "shading", key, required=False)
    params = _params(table["params"], f"{key}.params") if "params" in table else {}
    if not levels and not allow:
        raise v.Invalid(key, f"needs a limit: one or more of {', '.join(FORMS)}")
    if levels and metric is None:
        raise v.Invalid(key, "missing required key 'metric'")
    return Threshold(scene, technique, metric, limits, params, shading, source, key, allow, warns)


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
    return _checked(_results, data, source)


def _object(value: Any, key: str) -> dict:
    """A JSON object."""
    if not isinstance(value, dict):
        raise v.Invalid(key, f"must be an object, got {v.describe(value)}")
    return value


def _results(data: Any, source: str) -> list[dict]:
    if not isinstance(data, dict):
        raise v.Invalid("", f"must be a JSON object with 'records', got {v.describe(data)}")
    if "records" not in data:
        raise v.Invalid("", "missing key 'records'")
    records = data["records"]
    if not isinstance(records, list):
        raise v.Invalid("records", f"must be a list, got {v.describe(records)}")
    for i, rec in enumerate(records):
        _record(rec, f"records[{i}]")
    return records


def _record(rec: Any, key: str) -> None:
    _object(rec, key)
    for name in ("scene", "technique"):
        v.non_empty(rec.get(name), f"{key}.{name}")
    if "shading" in rec and rec["shading"] is not None and not isinstance(rec["shading"], str):
        raise v.Invalid(f"{key}.shading", f"must be a string, got {v.describe(rec['shading'])}")
    _object(rec.get("params", {}), f"{key}.params")
    if rec.get("degenerate") is not None:
        v.non_empty(rec["degenerate"], f"{key}.degenerate")
    metrics = _object(rec.get("metrics"), f"{key}.metrics")
    for name, value in metrics.items():
        if name == "within_noise":
            for flag, b in _object(value, f"{key}.metrics.within_noise").items():
                v.boolean(b, f"{key}.metrics.within_noise.{flag}")
        elif value is not None and not (v.is_number(value) and math.isfinite(v.to_float(value))):
            raise v.Invalid(f"{key}.metrics.{name}", f"must be a finite number or null, got {v.describe(value)}")


def load_results(path) -> list[dict]:
    """Read and validate results.json, or the results.csv beside it (harness.results_csv);
    returns its records. Raises CheckError."""
    from .results_csv import is_csv, read_records

    source = str(path)
    raw = _read_bytes(path, "results")
    try:
        text = raw.decode("utf-8")
        data = {"records": read_records(text)} if is_csv(path) else json.loads(text)
    except UnicodeDecodeError as exc:
        raise CheckError(source, "", f"not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise CheckError(source, "", f"not valid JSON: {exc}") from None
    except ValueError as exc:  # a malformed results.csv
        raise CheckError(source, "", f"not a results table: {exc}") from None
    return parse_results(data, source)
