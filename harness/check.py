"""CI thresholds: `penumbra check RESULTS --thresholds FILE [--junit OUT.xml]`.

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

    allow_degenerate = true     # optional; the matching records may be degenerate

Degenerate records (a comparison that cannot measure anything: the record's
`degenerate` names why, e.g. "light 'key' reaches no visible point") fail the check,
one check per record (metric ``degenerate``), unless a threshold that matches the
record says ``allow_degenerate = true``; such an entry needs no metric or limit.

At least one of `max`, `mean`, `p95` (finite, >= 0) is required; an entry may give
several, each is its own check. `max` is one check per matching record; `mean` and
`p95` are one check over the whole set (e.g. all records of a technique across the
scenes, or a sweep's records over its parameter grid). Key paths in errors count
entries from 0: ``threshold[2].max``.

Which records a threshold covers: those whose scene, technique (and shading, params
when given) match *and* whose `metrics` has the metric at all. A metric key absent
from a record means the metric does not apply to its scene (compare skipped that
metric group), so `scene = "*"` with `metric = "acne_rate"` covers only scenes with
hard-shadow lights. A threshold that covers no record is an error (a typo, or a suite
that no longer runs what the threshold guards), and so is a metric name that no
record has.

Verdicts (lower is better for every metric; `max` on `psnr` is meaningless):

- ``pass``: the value is <= the limit.
- ``fail``: the value is > the limit, or the metric was not computed (a record has
  it as null: the threshold asks for a number the run did not measure, e.g. no pixel
  was counted). A not-computed value in a `mean`/`p95` set fails that aggregate.
- ``cannot_resolve``: the value is > the limit but the reference's noise can explain
  it: the record flags the metric `within_noise` (value <= 2x its noise floor), so the
  true error may be anywhere down to 0. For an aggregate, the within-noise values are
  set to 0 (their lowest plausible value); if the aggregate then holds it is
  `cannot_resolve`, if it still exceeds the limit it is a `fail`. Not a failure.

Margin: ``margin_pct = (value - limit) / limit * 100`` (positive = over the limit);
None when the value is None, or when the limit is 0 and the value is not.

Exit codes of `main_check` / the CLI: 0 when no check fails, 1 when any fails;
`CheckError` (the CLI's exit 2) for a missing or malformed results or thresholds file
or any validation problem above, as one line ``file: key.path: problem``.

JUnit XML: one <testsuite name="penumbra.check">, one <testcase> per check with
classname ``scene.technique`` (the record's, or the threshold's selectors for an
aggregate, e.g. ``*.shadow_map``) and name ``metric`` or ``metric.mean`` /
``metric.p95``, with ``[k=v,...]`` appended when the check's record has params (so
the records of a sweep get distinct names); a failure holds <failure message=...>,
a cannot_resolve <skipped message=...>. Written atomically (temp file + rename).
"""
from __future__ import annotations

import fnmatch
import json
import math
import numbers
import os
import tempfile
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

FORMS = ("max", "mean", "p95")
STATUSES = ("pass", "fail", "cannot_resolve")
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
    for error messages; `limits` maps each given form to its limit."""

    scene: str
    technique: str
    metric: str
    limits: dict
    params: dict = field(default_factory=dict)
    shading: Optional[str] = None
    source: str = "<thresholds>"
    key: str = "threshold[0]"
    allow_degenerate: bool = False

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
        limits = {form: _limit(table[form], f"{key}.{form}", source) for form in FORMS if form in table}
        metric = _string(table, "metric", key, source, required=not allow or bool(limits))
        shading = _string(table, "shading", key, source, required=False)
        params = _params(table["params"], f"{key}.params", source) if "params" in table else {}
        if not limits and not allow:
            raise CheckError(source, key, f"needs a limit: one or more of {', '.join(FORMS)}")
        if limits and metric is None:
            raise CheckError(source, key, "missing required key 'metric'")
        out.append(Threshold(scene, technique, metric, limits, params, shading, source, key, allow))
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


# --------------------------------------------------------------------- evaluation


def metric_names(records: list[dict]) -> set[str]:
    """Every metric name in the records (`within_noise` is not one)."""
    return {name for rec in records for name in rec["metrics"] if name != "within_noise"}


def _margin(value: Optional[float], limit: float) -> Optional[float]:
    if value is None:
        return None
    if limit == 0:
        return 0.0 if value == 0 else None
    return (value - limit) / limit * 100.0


def _aggregate(form: str, values: list[float]) -> float:
    if form == "mean":
        return float(np.mean(values))
    return float(np.percentile(values, 95))


def _result(threshold, scene, technique, params, form, value, limit, status, detail, n):
    return {"scene": scene, "technique": technique, "params": dict(params), "metric": threshold.metric,
            "form": form, "value": value, "limit": limit, "margin_pct": _margin(value, limit),
            "status": status, "detail": detail, "records": n, "threshold": threshold.key}


def _covered(threshold: Threshold, records: list[dict], known: set[str]) -> list[dict]:
    """The records a threshold covers; CheckError for an unknown metric or none."""
    if threshold.metric not in known:
        raise CheckError(threshold.source, f"{threshold.key}.metric",
                         f"unknown metric '{threshold.metric}' (in the results: {', '.join(sorted(known)) or 'none'})")
    selected = [r for r in records if threshold.matches(r)]
    what = f"scene={threshold.scene!r}, technique={threshold.technique!r}"
    if threshold.shading is not None:
        what += f", shading={threshold.shading!r}"
    if threshold.params:
        what += f", params={threshold.params!r}"
    if not selected:
        raise CheckError(threshold.source, threshold.key, f"matches no record ({what})")
    covered = [r for r in selected if threshold.metric in r["metrics"]]
    if not covered:
        raise CheckError(threshold.source, threshold.key,
                         f"none of the {len(selected)} matching record(s) ({what}) has metric '{threshold.metric}'")
    return covered


def evaluate(records: list[dict], thresholds: list[Threshold]) -> list[dict]:
    """One result per check, in threshold order (per-record `max` checks in record
    order, then `mean`, then `p95`): dicts with scene, technique, params, metric, form
    ("max" | "mean" | "p95"), value (None when not computed), limit, margin_pct,
    status ("pass" | "fail" | "cannot_resolve"), detail (a sentence), records (how
    many records the value covers) and threshold (its key, e.g. "threshold[2]").
    Raises CheckError for a threshold that covers no record or names an unknown
    metric."""
    known = metric_names(records)
    out = []
    for t in thresholds:
        if t.metric is None:  # only allow_degenerate
            if not any(t.matches(r) for r in records):
                raise CheckError(t.source, t.key, f"matches no record (scene={t.scene!r}, technique={t.technique!r})")
            continue
        covered = _covered(t, records, known)
        for form, limit in t.limits.items():
            if form == "max":
                for rec in covered:
                    out.append(_check_one(t, rec, limit))
            else:
                out.append(_check_set(t, covered, form, limit))
    return out + _degenerate_checks(records, thresholds)


def _degenerate_checks(records: list[dict], thresholds: list[Threshold]) -> list[dict]:
    """One check per degenerate record: a fail naming the reason, or a pass when a
    matching threshold says allow_degenerate."""
    out = []
    for rec in records:
        reason = rec.get("degenerate")
        if not reason:
            continue
        allowed = next((t for t in thresholds if t.allow_degenerate and t.matches(rec)), None)
        status = "pass" if allowed else "fail"
        detail = (f"degenerate (allowed by {allowed.key}): {reason}" if allowed
                  else f"degenerate: {reason} — the comparison measures nothing")
        out.append({"scene": rec["scene"], "technique": rec["technique"], "params": dict(rec.get("params") or {}),
                    "metric": "degenerate", "form": "record", "value": None, "limit": None, "margin_pct": None,
                    "status": status, "detail": detail, "records": 1,
                    "threshold": allowed.key if allowed else None})
    return out


def _noisy(rec: dict, metric: str) -> bool:
    return bool((rec["metrics"].get("within_noise") or {}).get(metric, False))


def _check_one(t: Threshold, rec: dict, limit: float) -> dict:
    value = rec["metrics"][t.metric]
    args = (t, rec["scene"], rec["technique"], rec.get("params") or {}, "max")
    if value is None:
        return _result(*args, None, limit, "fail", "not computed: the record has no value for this metric", 1)
    value = float(value)
    if value <= limit:
        note = " (within the reference noise)" if _noisy(rec, t.metric) else ""
        return _result(*args, value, limit, "pass", f"holds{note}", 1)
    if _noisy(rec, t.metric):
        return _result(*args, value, limit, "cannot_resolve",
                       "exceeds the limit but is within the reference's noise (<= 2x its noise floor)", 1)
    return _result(*args, value, limit, "fail", "exceeds the limit", 1)


def _check_set(t: Threshold, covered: list[dict], form: str, limit: float) -> dict:
    args = (t, t.scene, t.technique, t.params, form)
    n = len(covered)
    missing = sum(1 for r in covered if r["metrics"][t.metric] is None)
    if missing:
        return _result(*args, None, limit, "fail", f"not computed in {missing} of {n} record(s)", n)
    values = [float(r["metrics"][t.metric]) for r in covered]
    value = _aggregate(form, values)
    noisy = [_noisy(r, t.metric) for r in covered]
    if value <= limit:
        return _result(*args, value, limit, "pass", f"holds over {n} record(s)", n)
    if any(noisy):
        low = _aggregate(form, [0.0 if q else v for v, q in zip(values, noisy)])
        if low <= limit:
            return _result(*args, value, limit, "cannot_resolve",
                           f"exceeds the limit over {n} record(s), but {sum(noisy)} within the reference's noise "
                           f"could account for it (with those at 0 the {form} is {_num(low)})", n)
    return _result(*args, value, limit, "fail", f"exceeds the limit over {n} record(s)", n)


def exit_code(results: list[dict]) -> int:
    """0 when no check failed, 1 otherwise."""
    return 1 if any(r["status"] == "fail" for r in results) else 0


# ------------------------------------------------------------------------ output


def _num(x: Optional[float]) -> str:
    if x is None:
        return "none"
    return f"{x:.4f}" if x == 0 or 1e-3 <= abs(x) < 1e5 else f"{x:.4g}"


def _params_text(params: dict) -> str:
    return ",".join(f"{k}={v}" for k, v in params.items())


def _label(r: dict) -> str:
    return {"pass": "PASS", "fail": "FAIL", "cannot_resolve": "CANNOT RESOLVE"}[r["status"]]


def format_result(r: dict) -> str:
    """One line, e.g. ``FAIL box_on_plane/shadow_map acne_rate = 0.0123 > max 0.0100
    (+23.0 %)``; aggregates read ``*/shadow_map {slope_bias=1.0} acne_rate mean over 3
    records = ...``."""
    where = f"{r['scene']}/{r['technique']}"
    if r["params"]:
        where += " {" + _params_text(r["params"]) + "}"
    if r["form"] == "record":
        return f"{_label(r)} {where} {r['detail']}"
    what = r["metric"] if r["form"] == "max" else f"{r['metric']} {r['form']} over {r['records']} records"
    head = f"{_label(r)} {where} {what}"
    if r["value"] is None:
        return f"{head}: {r['detail']} (limit {r['form']} {_num(r['limit'])})"
    op = "<=" if r["value"] <= r["limit"] else ">"
    margin = "" if r["margin_pct"] is None else f" ({r['margin_pct']:+.1f} %)"
    line = f"{head} = {_num(r['value'])} {op} {r['form']} {_num(r['limit'])}{margin}"
    if r["status"] == "cannot_resolve":
        line += ": within the reference noise"
    return line


def summary(results: list[dict]) -> str:
    counts = {s: sum(1 for r in results if r["status"] == s) for s in STATUSES}
    return (f"{len(results)} checks: {counts['pass']} passed, {counts['fail']} failed, "
            f"{counts['cannot_resolve']} cannot resolve")


def format_lines(results: list[dict]) -> list[str]:
    """A line per check, then a summary line."""
    return [format_result(r) for r in results] + [summary(results)]


def junit_tree(results: list[dict]) -> ET.ElementTree:
    """The JUnit XML document for the results."""
    failures = sum(1 for r in results if r["status"] == "fail")
    skipped = sum(1 for r in results if r["status"] == "cannot_resolve")
    suites = ET.Element("testsuites", name="penumbra", tests=str(len(results)),
                        failures=str(failures), errors="0", skipped=str(skipped))
    suite = ET.SubElement(suites, "testsuite", name="penumbra.check", tests=str(len(results)),
                          failures=str(failures), errors="0", skipped=str(skipped), time="0")
    for r in results:
        name = r["metric"] if r["form"] in ("max", "record") else f"{r['metric']}.{r['form']}"
        if r["params"]:
            name += f"[{_params_text(r['params'])}]"
        case = ET.SubElement(suite, "testcase", classname=f"{r['scene']}.{r['technique']}", name=name, time="0")
        line = format_result(r)
        if r["status"] == "fail":
            ET.SubElement(case, "failure", message=line, type="threshold").text = r["detail"]
        elif r["status"] == "cannot_resolve":
            ET.SubElement(case, "skipped", message=line).text = r["detail"]
    return ET.ElementTree(suites)


def write_junit(results: list[dict], path) -> Path:
    """Write the JUnit XML atomically (a temp file in the same folder, then rename)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise CheckError(str(path), "", "--junit: the folder does not exist")
    if path.is_dir():
        raise CheckError(str(path), "", "--junit: is a directory")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            junit_tree(results).write(f, encoding="utf-8", xml_declaration=True)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def run_check(results_path, thresholds_path, junit_path=None) -> tuple[int, list[dict]]:
    """Load, validate, evaluate, write JUnit if asked: (exit code 0 | 1, results).
    Raises CheckError (exit 2) before writing anything."""
    records = load_results(results_path)
    thresholds = load_thresholds(thresholds_path)
    results = evaluate(records, thresholds)
    if junit_path is not None:
        write_junit(results, junit_path)
    return exit_code(results), results


def main_check(results_path, thresholds_path, junit_path=None) -> tuple[int, list[str]]:
    """What `penumbra check` does: (exit code 0 | 1, lines to print). Raises
    CheckError for the CLI to turn into one line and exit code 2."""
    code, results = run_check(results_path, thresholds_path, junit_path)
    return code, format_lines(results)
