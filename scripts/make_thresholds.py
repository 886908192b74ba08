#!/usr/bin/env python3
"""Write thresholds.toml from default-suite runs of this repository's code.

    penumbra run --out runs/seed0
    penumbra run --out runs/seed1 --reference-seed 1        # another realization of the
    penumbra run --out runs/seed2 --reference-seed 2        # reference's noise
    NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR=runs/numba penumbra run --out runs/generic
    python scripts/make_thresholds.py runs/seed0/results.json \\
        --spread runs/seed1/results.json runs/seed2/results.json runs/generic/results.json \\
        > thresholds.toml

The first results file holds the values; each `--spread` file is the same suite run
again with something that should not matter changed: the reference's random seeds
(Monte Carlo noise of the reference and the area-light oracle) or the CPU the
rasterizer's kernels are compiled for (float rounding and vectorization). A limit is
the value plus the most the value can honestly vary by, and nothing flat:

    margin = max(pixel term, SPREAD_K × spread, RELATIVE × value)
    fail   = value + margin          warn = value + margin / 2

- pixel term: PIXELS / counted pixels — a stated handful of pixels each changing their
  error by one unit: for a metric whose per-pixel error lies in [0, 1] (the rates, the
  mean shadow errors, FLIP) whatever their error; for relMSE a pixel off by its own
  value, for ΔE2000 a just-noticeable difference; for an RMS metric the same in the
  mean square. An exact technique (value 0 against a noise-free oracle, no spread) so
  gets fail = 5 / counted pixels: 1.7e-4 on 30 000 lit pixels, so a 0.5 % acne
  regression fails.
- spread: max |value − value in a spread run| of that record; ×3 (SPREAD_K) so that a
  rerun on another machine or seed stays inside.
- RELATIVE × value: 2 % of the value for the unbounded image errors (relMSE, env RMSE
  and ΔE): the float-level tolerance of a deterministic comparison, where a large
  value's few pixels move a lot. A 2× error increase exceeds it by far.

Limits rounded up to 3 significant digits. A limit that cannot fail (a [0, 1] metric
whose fail level is ≥ 1: forward's leak_rate, which is 1 by definition) is left out and
listed in the header. A threshold's `params` selects the record among the others of its
(scene, technique) — only the parameters that vary within that group are named. Plus a
`mean` per hard-shadow metric over all scenes for each technique the suite runs at one
setting (margin: the records' margins combined as independent, sqrt(Σ m²) / n).

The gate's resolution (the smallest regression each technique's checks catch: fail −
value) is printed on stderr and summarized in the file's header.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections import defaultdict

GUARDED = ("relmse", "flip", "acne_rate", "leak_rate", "acne_mae", "leak_mae", "edge_error", "penumbra_mae",
           "penumbra_rmse", "umbra_error", "lit_error", "env_rmse", "env_de2000_mean", "mirror_relmse",
           "mirror_lit_relmse", "mirror_flip")
BOUNDED = {"flip", "acne_rate", "leak_rate", "acne_mae", "leak_mae", "edge_error", "penumbra_mae", "umbra_error",
           "lit_error", "mirror_flip"}  # per-pixel error in [0, 1]: a mean of them is in [0, 1]
RMS_BOUNDED = {"penumbra_rmse"}  # the root of such a mean
RMS = RMS_BOUNDED | {"env_rmse"}  # the root of a mean of squares (env: linear RGB, 1 = white)
MEANS = ("acne_rate", "leak_rate", "acne_mae", "leak_mae", "edge_error")
PIXELS = 5
SPREAD_K = 3.0
RELATIVE = 0.02


def record_key(r: dict) -> tuple:
    return r["scene"], r["technique"], json.dumps(r["params"], sort_keys=True), r.get("shading")


def round_up(x: float) -> float:
    """x rounded up to 3 significant digits (0 stays 0)."""
    if x <= 0:
        return 0.0
    digits = 3 - int(math.floor(math.log10(x))) - 1
    step = 10.0 ** -digits
    return round(math.ceil(x / step - 1e-9) * step, max(digits, 0))


def pixel_term(metric: str, value: float, count: int | None) -> float:
    """The change of the metric when PIXELS of its counted pixels each change their error
    by one unit: 1 for a [0, 1] error, a relMSE of 1 (a pixel off by its own value), a
    ΔE2000 of 1 (a just-noticeable difference); for an RMS metric in the mean square."""
    if not count:
        return 0.0
    if metric in RMS:
        return math.sqrt(value * value + PIXELS / count) - value
    return PIXELS / count


def margin(metric: str, value: float, count: int | None, spread: float) -> float:
    relative = 0.0 if metric in BOUNDED | RMS_BOUNDED else RELATIVE * value
    return max(pixel_term(metric, value, count), SPREAD_K * spread, relative)


def can_fail(metric: str, fail: float) -> bool:
    return not (metric in BOUNDED | RMS_BOUNDED and fail >= 1.0)


def spreads(records: list[dict], others: list[list[dict]]) -> dict:
    """(record key, metric) → max |value − value elsewhere| over the spread runs."""
    out = defaultdict(float)
    for run in others:
        by_key = {record_key(r): r for r in run}
        for r in records:
            other = by_key.get(record_key(r))
            if other is None:
                raise SystemExit(f"make_thresholds: a spread run lacks record {record_key(r)}")
            for metric in GUARDED:
                a, b = r["metrics"].get(metric), other["metrics"].get(metric)
                if a is not None and b is not None:
                    out[record_key(r), metric] = max(out[record_key(r), metric], abs(a - b))
    return out


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def entry(scene: str, tech: str, metric: str, form: str, warn: float, fail: float, params: dict | None = None,
          comment: str = "", shading: str | None = None) -> list[str]:
    lines = ["[[threshold]]", f'scene = "{scene}"', f'technique = "{tech}"', f'metric = "{metric}"']
    if shading:
        lines.append(f'shading = "{shading}"')
    if params:
        lines.append("params = { " + ", ".join(f"{k} = {toml_value(v)}" for k, v in params.items()) + " }")
    lines.append(f"{form} = {{ warn = {round_up(warn)!r}, fail = {round_up(fail)!r} }}" + comment)
    return lines + [""]


def record_entries(records: list[dict], spread: dict, resolution: dict, left_out: list) -> list[str]:
    groups = defaultdict(list)
    for r in records:
        groups[(r["scene"], r["technique"])].append(r)
    lines = []
    for (scene, tech), recs in groups.items():
        varying = sorted(k for k in recs[0]["params"] if len({repr(r["params"].get(k)) for r in recs}) > 1)
        shadings = len({r.get("shading") for r in recs}) > 1  # the shading study's modes: one entry each
        for r in recs:
            params = {k: r["params"][k] for k in varying}
            shading = r.get("shading") if shadings else None
            for metric in GUARDED:
                value = r["metrics"].get(metric)
                if value is None:
                    continue
                count = (r.get("counts") or {}).get(metric)
                m = margin(metric, value, count, spread[record_key(r), metric])
                if not can_fail(metric, value + m):
                    where = "".join(f" {k}={v}" for k, v in params.items())
                    left_out.append(f"{scene}/{tech}{where} {metric} = {value:.4g}")
                    continue
                resolution[tech][metric].append((m, value))
                note = f"  # value {value:.4g}" + (f" over {count} px" if count else "")
                lines += entry(scene, tech, metric, "max", value + m / 2, value + m, params, note, shading)
    return lines


def mean_entries(records: list[dict], spread: dict) -> list[str]:
    swept = {r["technique"] for r in records if r["params_set"]}
    # a technique run in several shading modes (the shading study) gets its means over its
    # Phong records, the entry saying so (the check matches the same records)
    shaded = {r["technique"] for r in records if r.get("shading", "phong") != "phong"}
    by_tech = defaultdict(lambda: defaultdict(list))
    for r in records:
        if r["technique"] in swept or (r["technique"] in shaded and r.get("shading") != "phong"):
            continue  # a mean over a technique's records only where they share one setting
        for metric in MEANS:
            value = r["metrics"].get(metric)
            if value is not None:
                count = (r.get("counts") or {}).get(metric)
                by_tech[r["technique"]][metric].append((value, margin(metric, value, count, spread[record_key(r), metric])))
    lines = []
    for tech, metrics in by_tech.items():
        for metric, pairs in metrics.items():
            if len(pairs) < 2:
                continue
            mean = sum(v for v, _ in pairs) / len(pairs)
            m = math.sqrt(sum(x * x for _, x in pairs)) / len(pairs)
            if can_fail(metric, mean + m):
                lines += entry("*", tech, metric, "mean", mean + m / 2, mean + m,
                               comment=f"  # mean {mean:.4g} over {len(pairs)} scenes",
                               shading="phong" if tech in shaded else None)
    return lines


def resolution_lines(resolution: dict) -> list[str]:
    """Per technique and metric: the median smallest caught regression (fail − value),
    absolute for [0, 1] metrics and where the value is near 0, else relative (×)."""
    out = []
    for tech in sorted(resolution):
        parts = []
        for metric in GUARDED:
            pairs = resolution[tech].get(metric)
            if not pairs:
                continue
            absolute = statistics.median(m for m, _ in pairs)
            relative = [m / v for m, v in pairs if v > 0]
            if metric in BOUNDED | RMS_BOUNDED or len(relative) < len(pairs) or statistics.median(relative) > 1:
                parts.append(f"{metric} +{absolute:.2g}")
            else:
                parts.append(f"{metric} ×{1 + statistics.median(relative):.3g}")
        out.append(f"#   {tech}: " + ", ".join(parts))
    return out


SUITE_KEYS = ("suite", "size", "spp", "seeds", "area_samples")


def suite_of(results: dict, path: str) -> dict:
    """The suite a results.json was run from (its environment's suite, size, spp, seeds
    and area_samples, which `penumbra run` records)."""
    env = results.get("environment") or {}
    missing = [k for k in SUITE_KEYS if k not in env]
    if missing:
        raise SystemExit(f"make_thresholds: {path}: its environment lacks {', '.join(missing)} "
                         "(run this code's penumbra)")
    return {k: env[k] for k in SUITE_KEYS}


def describe(suite: dict) -> str:
    """'the default suite (penumbra run; 256² images, 64 spp × 4 seeds, 256 area-oracle rays)'."""
    return (f"the {suite['suite']} suite (penumbra run; {suite['size']}² images, {suite['spp']} spp × "
            f"{suite['seeds']} seeds, {suite['area_samples']} area-oracle rays)")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("results", help="results.json of the default suite: the values")
    p.add_argument("--spread", nargs="*", default=[], help="results.json of the same suite, reseeded or recompiled")
    args = p.parse_args(argv)
    results = json.load(open(args.results))
    records = results["records"]
    if any("counts" not in r for r in records):
        raise SystemExit(f"make_thresholds: {args.results}: records without 'counts' (run this code's penumbra)")
    suite = suite_of(results, args.results)
    others = [json.load(open(path)) for path in args.spread]
    for path, other in zip(args.spread, others):
        if suite_of(other, path) != suite:
            raise SystemExit(f"make_thresholds: {path}: a run of {describe(suite_of(other, path))}, "
                             f"not of {describe(suite)} as {args.results}")
    spread = spreads(records, [o["records"] for o in others])
    resolution, left_out = defaultdict(lambda: defaultdict(list)), []
    body = record_entries(records, spread, resolution, left_out) + mean_entries(records, spread)
    head = [f"# CI thresholds for {describe(suite)}.",
            "# Generated by scripts/make_thresholds.py (its docstring has the rule) from one run and "
            f"{len(args.spread)} spread run(s):",
            f"#   fail = value + max({PIXELS} px × one unit of error / counted px, {SPREAD_K:g} × seed/CPU spread, "
            f"{RELATIVE:g} × value for relMSE/env RMSE/ΔE); warn = value + margin / 2.",
            "# Smallest regression each technique's checks catch (median over its records; + absolute, × relative):",
            *resolution_lines(resolution),
            f"# Left out, cannot fail (a [0, 1] metric at a fail level ≥ 1): {len(left_out)}",
            *(f"#   {line}" for line in left_out),
            "# Check: penumbra check out/results.json --thresholds thresholds.toml", ""]
    print("\n".join(head + body))
    print("\n".join(line[1:] for line in resolution_lines(resolution)), file=sys.stderr)


if __name__ == "__main__":
    main()
