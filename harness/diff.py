"""`penumbra diff OLD NEW`: two runs' records compared, metric by metric.

Records are matched by (scene, technique, shading, params): the same case in both runs.
For each metric either has, the old and new value and the change; a change is
**beyond noise** when it exceeds what the two measurements can differ by without the
technique changing:

- both records measured against **one reference** (the same cache key: same scene
  content, settings and seeds): the comparison is deterministic, so anything beyond a
  float tolerance (1e-9 absolute + 1e-6 × |old|) is real;
- against **two references** (another reference seed, spp or variant): the tolerance is
  2 × the larger of the two records' noise floors for that metric (the report's
  within-noise factor: `noise_floors` — relMSE's floor, the area-light oracle's σ for the
  soft-shadow metrics; for a mean over a region of few pixels, at least 5 pixels' worth,
  since the oracle's noise moves which pixels the region holds); a metric measured
  against the path-traced reference without a
  floor of its own (`flip`, `psnr`, `mirror_flip`) cannot be judged across two
  references and is listed as unresolved; the others (hard-shadow and environment
  metrics, against exact oracles) keep the float tolerance.

`noise_floor` itself describes the reference, not the technique: it is listed, never
judged.

A metric got **worse** when it moved beyond noise in its bad direction (up for an error,
down for `psnr`). Times are listed, never judged: they are the machine's. The exit code
is 1 when any matched record got worse, else 0; records only one run has are listed
(new, removed) and do not change it.
"""
from __future__ import annotations

import json
from pathlib import Path

#: Metrics where more is better.
HIGHER_IS_BETTER = ("psnr",)

#: Metrics measured against the path-traced reference (its noise is theirs).
AGAINST_REFERENCE = ("relmse", "psnr", "flip", "mirror_relmse", "mirror_lit_relmse", "mirror_flip")

#: Values that describe the reference, not the technique: shown, not judged.
NOT_JUDGED = ("noise_floor",)

#: Metrics whose per-pixel error lies in [0, 1] (a mean of them: a pixel moves it by at
#: most 1 / the region's pixels), and the handful of pixels two oracles' noise may move
#: between regions (scripts/make_thresholds.py's PIXELS).
PER_PIXEL_SHARE = ("acne_rate", "leak_rate", "acne_mae", "leak_mae", "edge_error", "penumbra_mae", "penumbra_rmse",
                   "umbra_error", "lit_error")
PIXELS = 5

#: The report's within-noise factor (harness.metrics.within_noise).
NOISE_FACTOR = 2.0
FLOAT_ABS, FLOAT_REL = 1e-9, 1e-6


def identity(record: dict) -> tuple:
    """(scene, technique, shading, params as canonical JSON): what matches two runs' records."""
    return (str(record.get("scene")), str(record.get("technique")), str(record.get("shading") or ""),
            json.dumps(record.get("params") or {}, sort_keys=True, default=str))


def _label(key: tuple) -> str:
    scene, technique, shading, params = key
    params = ", ".join(f"{k}={v}" for k, v in json.loads(params).items())
    return f"{scene} · {technique}" + (f" ({params})" if params else "") + (f" · {shading}" if shading else "")


def _index(records: list[dict]) -> dict:
    """identity → record; a second record of one identity gets "#2", "#3" … appended."""
    out: dict = {}
    for r in records:
        key = identity(r)
        n = 1
        while key in out:
            n += 1
            key = identity(r)[:3] + (identity(r)[3] + f"#{n}",)
        out[key] = r
    return out


def tolerance(metric: str, old: dict, new: dict) -> tuple[float | None, str]:
    """(the largest change within noise — None where the change cannot be judged —, why)
    for `metric` between two records."""
    if metric in NOT_JUDGED:
        return None, "describes the reference: not judged"
    ref_old, ref_new = (old.get("reference") or {}).get("key"), (new.get("reference") or {}).get("key")
    base = FLOAT_ABS + FLOAT_REL * abs(float((old.get("metrics") or {}).get(metric) or 0.0))
    if ref_old is not None and ref_old == ref_new:
        return base, "one reference: float tolerance"
    floors = [(r.get("noise_floors") or {}).get(metric) for r in (old, new)]
    floors = [f for f in floors if isinstance(f, (int, float))]
    if floors:
        tol, basis = max(base, NOISE_FACTOR * max(floors)), f"two references: {NOISE_FACTOR:g} × noise floor"
        counts = [(r.get("counts") or {}).get(metric) for r in (old, new)]
        counts = [c for c in counts if isinstance(c, int) and c > 0]
        if metric in PER_PIXEL_SHARE and counts and PIXELS / min(counts) > tol:
            # the oracle's noise moves which pixels a region holds: a handful of them, each
            # off by up to 1, over a small region (an umbra of 27 pixels)
            tol, basis = PIXELS / min(counts), f"two references: {PIXELS} of the region's {min(counts)} pixels"
        return tol, basis
    if metric in AGAINST_REFERENCE:
        return None, "two references, no noise floor for this metric: unresolved"
    return base, "two references, an exact oracle: float tolerance"


def _metric_names(record: dict) -> list[str]:
    return [k for k, v in (record.get("metrics") or {}).items() if k != "within_noise"]


def compare_records(old: dict, new: dict) -> list[dict]:
    """Per metric of either record: {metric, old, new, change, tolerance, basis,
    beyond_noise, worse}; a metric only one has: change None."""
    rows = []
    names = list(dict.fromkeys(_metric_names(old) + _metric_names(new)))
    for m in names:
        a, b = (old.get("metrics") or {}).get(m), (new.get("metrics") or {}).get(m)
        row = {"metric": m, "old": a, "new": b, "change": None, "tolerance": None, "basis": "",
               "beyond_noise": False, "worse": False, "unresolved": False}
        if isinstance(a, (int, float)) and isinstance(b, (int, float)):
            tol, basis = tolerance(m, old, new)
            change = float(b) - float(a)
            beyond = tol is not None and abs(change) > tol
            worse = beyond and (change < 0 if m in HIGHER_IS_BETTER else change > 0)
            row.update(change=change, tolerance=tol, basis=basis, beyond_noise=beyond, worse=worse,
                       unresolved=tol is None and change != 0 and m not in NOT_JUDGED)
        elif m in NOT_JUDGED:
            pass
        elif (a is None) != (b is None):  # a value appeared or went away (not computed now)
            row.update(beyond_noise=True, worse=b is None, basis="measured in one run only")
        rows.append(row)
    return rows


def diff_runs(old_records: list[dict], new_records: list[dict]) -> dict:
    """{matched: [{key, label, old, new, metrics: [compare_records rows], time_ms: (old,
    new), worse, changed}], new: [label], removed: [label], worse: [(label, metric)],
    changed: count of matched records with a change beyond noise}."""
    old_ix, new_ix = _index(old_records), _index(new_records)
    matched = []
    for key, new in new_ix.items():
        if key not in old_ix:
            continue
        old = old_ix[key]
        rows = compare_records(old, new)
        times = tuple((r.get("time_s") or {}).get("total") for r in (old, new))
        matched.append({"key": key, "label": _label(key), "old": old, "new": new, "metrics": rows,
                        "time_ms": tuple(None if t is None else 1e3 * t for t in times),
                        "worse": any(r["worse"] for r in rows), "changed": any(r["beyond_noise"] for r in rows)})
    return {"matched": matched,
            "new": [_label(k) for k in new_ix if k not in old_ix],
            "removed": [_label(k) for k in old_ix if k not in new_ix],
            "worse": [(m["label"], r["metric"]) for m in matched for r in m["metrics"] if r["worse"]],
            "changed": sum(m["changed"] for m in matched),
            "unresolved": sum(r["unresolved"] for m in matched for r in m["metrics"])}


def exit_code(result: dict) -> int:
    """1 when a matched record got worse beyond noise, else 0."""
    return 1 if result["worse"] else 0


def pictures_of(run_dir: Path) -> dict:
    """identity → {"image": path, "reference": path} from the report's records.json in
    `run_dir` (the report keeps each record's picture paths there); {} without one."""
    path = run_dir / "records.json"
    try:
        records = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    out = {}
    for key, r in _index([r for r in records if isinstance(r, dict)]).items():
        pics = r.get("pictures") or {}
        files = {k: run_dir / p for k, p in pics.items() if isinstance(p, str) and (run_dir / p).is_file()}
        if "image" in files:
            out[key] = files
    return out


def json_result(result: dict) -> dict:
    """The diff as JSON: the matched records' changes (without the records themselves)."""
    return {"worse": [{"record": label, "metric": m} for label, m in result["worse"]],
            "changed_records": result["changed"], "unresolved_changes": result["unresolved"],
            "new": result["new"], "removed": result["removed"],
            "matched": [{"record": m["label"], "worse": m["worse"], "changed": m["changed"],
                         "time_ms": {"old": m["time_ms"][0], "new": m["time_ms"][1]},
                         "metrics": [r for r in m["metrics"] if r["beyond_noise"]]} for m in result["matched"]]}


__all__ = ["compare_records", "diff_runs", "exit_code", "identity", "json_result", "pictures_of", "tolerance"]
