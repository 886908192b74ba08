"""CI thresholds: `penumbra check RESULTS --thresholds FILE [--junit OUT.xml]
[--fail-percent P] [--strict]`.

The files and their validation are harness.check_input's (its docstring is the
thresholds format). Which records a threshold covers: those whose scene, technique
(and shading, params when given) match *and* whose `metrics` has the metric at all. A
metric key absent from a record means the metric does not apply to its scene (compare
skipped that metric group), so `scene = "*"` with `metric = "acne_rate"` covers only
scenes with hard-shadow lights. A threshold that covers no record is an error (a typo,
or a suite that no longer runs what the threshold guards), and so is a metric name that
no record has.

Degenerate records (a comparison that cannot measure anything: the record's
`degenerate` names why, e.g. "light 'key' reaches no visible point") fail the check,
one check per record (metric ``degenerate``), unless a threshold that matches the
record says ``allow_degenerate = true``.

Verdicts (lower is better for every metric; `max` on `psnr` is meaningless), per check
of a value against a form's levels:

- ``pass``: the value is <= the warn level (or <= fail when there is no warn level).
- ``warn``: the value is above the warn level but <= the fail level (or there is no
  fail level). Reported, not a failure (unless --strict).
- ``fail``: the value is > the fail level, or the metric was not computed (a record has
  it as null: the threshold asks for a number the run did not measure, e.g. no pixel
  was counted). A not-computed value in a `mean`/`p95` set fails that aggregate.
- ``cannot_resolve``: the value is > the fail level but the reference's noise can
  explain it: the record flags the metric `within_noise` (value <= 2x its noise floor),
  so the true error may be anywhere down to 0. For an aggregate, the within-noise
  values are set to 0 (their lowest plausible value); if the aggregate then holds it is
  `cannot_resolve`, if it still exceeds the limit it is a `fail`. Not a failure. A
  within-noise value above only the warn level passes (noted).

Each result carries `limit` (the fail level, None without one), `warn` (the warn level
or None) and ``margin_pct = (value - limit) / limit * 100`` against the fail level (the
warn level when there is none; positive = over); None when the value is None, or when
the level is 0 and the value is not.

Exit codes of `run_check` / the CLI: 0 when no check fails (warns are reported), 1 when
any fails — or, with ``fail_percent`` P, when more than P % of the checks fail (idiff's
-failpercent: a large suite may tolerate a few); ``strict`` counts warns as failures.
`CheckError` (the CLI's exit 2) for a missing or malformed results or thresholds file
or any validation problem, as one line ``file: key.path: problem``.

JUnit XML: one <testsuite name="penumbra.check">, one <testcase> per check with
classname ``scene.technique`` (the record's, or the threshold's selectors for an
aggregate, e.g. ``*.shadow_map``) and name ``metric`` or ``metric.mean`` /
``metric.p95``, with ``[k=v,...]`` appended when the check's record has params (so
the records of a sweep get distinct names); a failure holds <failure message=...>,
a cannot_resolve <skipped message=...>, a warn <system-out>WARN ...</system-out>.
Written atomically (temp file + rename).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Optional

import numpy as np

from scenes.files import atomic_write

from .check_input import (FORMS, CheckError, Threshold, load_results, load_thresholds, parse_results,
                          parse_thresholds)

STATUSES = ("pass", "warn", "fail", "cannot_resolve")
__all__ = ["FORMS", "STATUSES", "CheckError", "Threshold", "load_results", "load_thresholds", "parse_results",
           "parse_thresholds", "metric_names", "evaluate", "exit_code", "format_result", "summary", "format_lines",
           "junit_tree", "write_junit", "run_check"]


# --------------------------------------------------------------------- evaluation


def metric_names(records: list[dict]) -> set[str]:
    """Every metric name in the records (`within_noise` is not one)."""
    return {name for rec in records for name in rec["metrics"] if name != "within_noise"}


def _margin(value: Optional[float], limit: Optional[float]) -> Optional[float]:
    if value is None or limit is None:
        return None
    if limit == 0:
        return 0.0 if value == 0 else None
    return (value - limit) / limit * 100.0


def _aggregate(form: str, values: list[float]) -> float:
    if form == "mean":
        return float(np.mean(values))
    return float(np.percentile(values, 95))


def _levels(t: Threshold, form: str) -> tuple[Optional[float], Optional[float]]:
    """(warn, fail) of one form of a threshold."""
    return t.warns.get(form), t.limits.get(form)


def _result(threshold, scene, technique, params, form, value, status, detail, n):
    warn, fail = _levels(threshold, form)
    return {"scene": scene, "technique": technique, "params": dict(params), "metric": threshold.metric,
            "form": form, "value": value, "limit": fail, "warn": warn,
            "margin_pct": _margin(value, fail if fail is not None else warn),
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
    order, then `mean`, then `p95`), then one per degenerate record: dicts with scene,
    technique, params, metric, form ("max" | "mean" | "p95" | "record"), value (None
    when not computed), limit (fail level), warn (warn level), margin_pct, status
    ("pass" | "warn" | "fail" | "cannot_resolve"), detail (a sentence), records (how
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
        for form in t.forms():
            if form == "max":
                out.extend(_check_one(t, rec) for rec in covered)
            else:
                out.append(_check_set(t, covered, form))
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
                    "metric": "degenerate", "form": "record", "value": None, "limit": None, "warn": None,
                    "margin_pct": None, "status": status, "detail": detail, "records": 1,
                    "threshold": allowed.key if allowed else None})
    return out


def _noisy(rec: dict, metric: str) -> bool:
    return bool((rec["metrics"].get("within_noise") or {}).get(metric, False))


def _verdict(value: float, warn: Optional[float], fail: Optional[float], noisy: bool) -> str:
    """pass | warn | fail for a value against its levels; `noisy`: the value is within
    the reference noise (an excess is cannot_resolve, a warn a pass)."""
    if fail is not None and value > fail:
        return "cannot_resolve" if noisy else "fail"
    if warn is not None and value > warn and not noisy:
        return "warn"
    return "pass"


_DETAIL = {"pass": "holds", "warn": "exceeds the warn level", "fail": "exceeds the limit",
           "cannot_resolve": "exceeds the limit but is within the reference's noise (<= 2x its noise floor)"}


def _check_one(t: Threshold, rec: dict) -> dict:
    value = rec["metrics"][t.metric]
    args = (t, rec["scene"], rec["technique"], rec.get("params") or {}, "max")
    if value is None:
        return _result(*args, None, "fail", "not computed: the record has no value for this metric", 1)
    value, noisy = float(value), _noisy(rec, t.metric)
    status = _verdict(value, *_levels(t, "max"), noisy)
    note = " (within the reference noise)" if noisy and status == "pass" else ""
    return _result(*args, value, status, _DETAIL[status] + note, 1)


def _check_set(t: Threshold, covered: list[dict], form: str) -> dict:
    args = (t, t.scene, t.technique, t.params, form)
    n = len(covered)
    missing = sum(1 for r in covered if r["metrics"][t.metric] is None)
    if missing:
        return _result(*args, None, "fail", f"not computed in {missing} of {n} record(s)", n)
    values = [float(r["metrics"][t.metric]) for r in covered]
    value = _aggregate(form, values)
    noisy = [_noisy(r, t.metric) for r in covered]
    warn, fail = _levels(t, form)
    status = _verdict(value, warn, fail, False)
    if status == "fail" and any(noisy):
        low = _aggregate(form, [0.0 if q else v for v, q in zip(values, noisy)])
        if low <= fail:
            return _result(*args, value, "cannot_resolve",
                           f"exceeds the limit over {n} record(s), but {sum(noisy)} within the reference's noise "
                           f"could account for it (with those at 0 the {form} is {_num(low)})", n)
    return _result(*args, value, status, f"{_DETAIL[status]} over {n} record(s)", n)


def failures(results: list[dict], strict: bool = False) -> int:
    """How many checks count as failed (warns too when `strict`)."""
    counted = ("fail", "warn") if strict else ("fail",)
    return sum(1 for r in results if r["status"] in counted)


def exit_code(results: list[dict], fail_percent: float = 0.0, strict: bool = False) -> int:
    """0 when no check failed — or at most `fail_percent` % of them; 1 otherwise.
    `strict`: warns count as failures."""
    allowed = math.floor(fail_percent / 100.0 * len(results) + 1e-9)
    return 1 if failures(results, strict) > allowed else 0


# ------------------------------------------------------------------------ output


def _num(x: Optional[float]) -> str:
    if x is None:
        return "none"
    return f"{x:.4f}" if x == 0 or 1e-3 <= abs(x) < 1e5 else f"{x:.4g}"


def _params_text(params: dict) -> str:
    return ",".join(f"{k}={v}" for k, v in params.items())


def _label(r: dict) -> str:
    return {"pass": "PASS", "warn": "WARN", "fail": "FAIL", "cannot_resolve": "CANNOT RESOLVE"}[r["status"]]


def _levels_text(r: dict) -> str:
    """'max 0.0100' or 'max warn 0.0050 / fail 0.0100'."""
    if r.get("warn") is None:
        return f"{r['form']} {_num(r['limit'])}"
    if r["limit"] is None:
        return f"{r['form']} warn {_num(r['warn'])}"
    return f"{r['form']} warn {_num(r['warn'])} / fail {_num(r['limit'])}"


def format_result(r: dict) -> str:
    """One line, e.g. ``FAIL box_on_plane/shadow_map acne_rate = 0.0123 > max 0.0100
    (+23.0 %)``; aggregates read ``*/shadow_map {slope_bias=1.0} acne_rate mean over 3
    records = ...``; with a warn level ``... <= max warn 0.0050 / fail 0.0100``."""
    where = f"{r['scene']}/{r['technique']}"
    if r["params"]:
        where += " {" + _params_text(r["params"]) + "}"
    if r["form"] == "record":
        return f"{_label(r)} {where} {r['detail']}"
    what = r["metric"] if r["form"] == "max" else f"{r['metric']} {r['form']} over {r['records']} records"
    head = f"{_label(r)} {where} {what}"
    if r["value"] is None:
        return f"{head}: {r['detail']} (limit {_levels_text(r)})"
    over = r["status"] in ("fail", "cannot_resolve", "warn")
    margin = "" if r["margin_pct"] is None else f" ({r['margin_pct']:+.1f} %)"
    line = f"{head} = {_num(r['value'])} {'>' if over else '<='} {_levels_text(r)}{margin}"
    if r["status"] == "cannot_resolve":
        line += ": within the reference noise"
    return line


def summary(results: list[dict], fail_percent: float = 0.0, strict: bool = False) -> str:
    counts = {s: sum(1 for r in results if r["status"] == s) for s in STATUSES}
    line = (f"{len(results)} checks: {counts['pass']} passed, {counts['warn']} warned, {counts['fail']} failed, "
            f"{counts['cannot_resolve']} cannot resolve")
    failed = failures(results, strict)
    if fail_percent and failed and not exit_code(results, fail_percent, strict):
        line += f" ({failed} failed: within --fail-percent {fail_percent:g})"
    if strict and counts["warn"]:
        line += " (--strict: warns fail)"
    return line


def format_lines(results: list[dict], fail_percent: float = 0.0, strict: bool = False) -> list[str]:
    """A line per check, then a summary line."""
    return [format_result(r) for r in results] + [summary(results, fail_percent, strict)]


def junit_tree(results: list[dict]) -> ET.ElementTree:
    """The JUnit XML document for the results."""
    failures_ = sum(1 for r in results if r["status"] == "fail")
    skipped = sum(1 for r in results if r["status"] == "cannot_resolve")
    suites = ET.Element("testsuites", name="penumbra", tests=str(len(results)),
                        failures=str(failures_), errors="0", skipped=str(skipped))
    suite = ET.SubElement(suites, "testsuite", name="penumbra.check", tests=str(len(results)),
                          failures=str(failures_), errors="0", skipped=str(skipped), time="0")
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
        elif r["status"] == "warn":
            ET.SubElement(case, "system-out").text = line
    return ET.ElementTree(suites)


def write_junit(results: list[dict], path) -> Path:
    """Write the JUnit XML atomically (a temp file in the same folder, then rename)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise CheckError(str(path), "", "--junit: the folder does not exist")
    if path.is_dir():
        raise CheckError(str(path), "", "--junit: is a directory")
    return atomic_write(path, lambda tmp: junit_tree(results).write(tmp, encoding="utf-8", xml_declaration=True))


def _fail_percent(value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and 0 <= value <= 100):
        raise CheckError("--fail-percent", "", f"must be a number from 0 to 100, got {value!r}")
    return float(value)


def run_check(results_path, thresholds_path, junit_path=None, fail_percent: float = 0.0,
              strict: bool = False) -> tuple[int, list[dict]]:
    """Load, validate, evaluate, write JUnit if asked: (exit code 0 | 1, results).
    Raises CheckError (exit 2) before writing anything."""
    fail_percent = _fail_percent(fail_percent)
    records = load_results(results_path)
    thresholds = load_thresholds(thresholds_path)
    results = evaluate(records, thresholds)
    if junit_path is not None:
        write_junit(results, junit_path)
    return exit_code(results, fail_percent, strict), results

