"""The HTML report: `write_report(out_dir, records, scenes, ...)` → out_dir/index.html.

The folder is self-contained: index.html, records.json and PNGs under images/,
plots inline as SVG; no scripts, no server, no external URL.
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
from jinja2 import Environment, PackageLoader, select_autoescape
from markupsafe import Markup

from . import images as im
from .plots import (DEFAULT_STUDIES, Study, error_vs_time, plot_study, plot_sweep, series_labels,
                    study_panels, varying_params)
from .records import (DASH, TIME_MS, format_number, metric_names, metric_value, params_text,
                      record_key, skipped_passes, within_noise)

STATUS_RANK = {"pass": 0, "warn": 1, "cannot_resolve": 2, "fail": 3}
NOISE_TITLE = "within 2× the reference's noise floor: not distinguishable from the ground truth's own noise"



def _shown_params(record: dict) -> dict:
    """The parameters a reader needs: those the run set (`params_set`) when the record
    says, else all of them."""
    given = record.get("params_set")
    return given if given is not None else (record.get("params") or {})

def _as_optional(a, shape, name, dtype) -> np.ndarray | None:
    if a is None:
        return None
    arr = np.asarray(a, dtype=dtype)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class TechniqueImages:
    """One technique's arrays on one scene (all (H, W) of the scene's reference).

    image:      (H, W, 3) float32, linear Rec.709 RGB (the rendered frame).
    shadow:     (H, W) float32 shadow factor in [0, 1] for one light (1 = lit), or None.
    visibility: (H, W) float32 exact reference visibility for that light (hard: 0/1;
                soft: the area-light visibility fraction in [0, 1]), or None.
    valid:      (H, W) bool valid-pixel mask (metrics' definition), or None (all valid).
    flip:       (H, W) float32 FLIP error map in [0, 1] against the reference, or None.
    """
    image: np.ndarray
    shadow: np.ndarray | None = None
    visibility: np.ndarray | None = None
    valid: np.ndarray | None = None
    flip: np.ndarray | None = None

    def __post_init__(self):
        img = np.asarray(self.image, dtype=np.float32)
        if img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"image must be (H, W, 3), got shape {img.shape}")
        hw = img.shape[:2]
        object.__setattr__(self, "image", img)
        object.__setattr__(self, "shadow", _as_optional(self.shadow, hw, "shadow", np.float32))
        object.__setattr__(self, "visibility", _as_optional(self.visibility, hw, "visibility", np.float32))
        object.__setattr__(self, "valid", _as_optional(self.valid, hw, "valid", bool))
        object.__setattr__(self, "flip", _as_optional(self.flip, hw, "flip", np.float32))


@dataclass(frozen=True, eq=False)
class SceneImages:
    """A scene's images for the report.

    reference:  (H, W, 3) float32 linear Rec.709 ground truth (Mitsuba mean).
    techniques: technique key → TechniqueImages; the key ties the images to a record:
                `records.record_key(record)` (the record's "id", else
                "technique[k=v,...]@shading"). Images whose key matches no record are
                shown under their key.
    band_px:    boundary-band radius for the shadow-classification maps (pixels).
    """
    reference: np.ndarray
    techniques: Mapping[str, TechniqueImages] = field(default_factory=dict)
    band_px: float = 2.0

    def __post_init__(self):
        ref = np.asarray(self.reference, dtype=np.float32)
        if ref.ndim != 3 or ref.shape[2] != 3:
            raise ValueError(f"reference must be (H, W, 3), got shape {ref.shape}")
        object.__setattr__(self, "reference", ref)
        techs = {}
        for key, t in dict(self.techniques).items():
            if not isinstance(t, TechniqueImages):
                t = TechniqueImages(**t) if isinstance(t, Mapping) else TechniqueImages(t)
            if t.image.shape != ref.shape:
                raise ValueError(f"technique {key!r}: image shape {t.image.shape} differs from the reference's {ref.shape}")
            techs[str(key)] = t
        object.__setattr__(self, "techniques", techs)


# ----------------------------------------------------------------------------- helpers


def _slug(text: str, taken: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("._")[:60] or "x"
    slug, n = base, 1
    while slug.lower() in taken:
        n += 1
        slug = f"{base}-{n}"
    taken.add(slug.lower())
    return slug


def _threshold_matches(t: dict, record: dict) -> bool:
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


def _threshold_params(t: dict, records: list[dict]) -> str:
    """The params of a check as the reader knows them: the matched record's shown
    params (params_set) for a per-record check, else the check's own."""
    rec = next((r for r in records if _threshold_matches(t, r)), None)
    if rec is not None:
        return params_text(_shown_params(rec))
    return params_text(t["params"]) if isinstance(t.get("params"), Mapping) else ""


def _threshold_anchor(t: dict, records: list[dict], rows: list[dict]) -> str | None:
    return next((row["anchor"] for r, row in zip(records, rows) if _threshold_matches(t, r)), None)


def _status_text(status) -> str:
    return str(status).replace("_", " ") if status else DASH


def _time_title(record: dict) -> str:
    parts = [f"{k}: {format_number(float(v) * 1000.0)} ms"
             for k, v in (record.get("time_s") or {}).items()
             if k != "total" and isinstance(v, (int, float)) and not isinstance(v, bool)]
    return "; ".join(parts)


def _row(record: dict, key: str, metrics: list[str], thresholds: list[dict], anchor: str) -> dict:
    mine = [t for t in thresholds if _threshold_matches(t, record)]
    cells = []
    for name in metrics:
        value = (record.get("metrics") or {}).get(name)
        checks = [t for t in mine if t.get("metric") == name]
        status = max((t.get("status") for t in checks), key=lambda s: STATUS_RANK.get(s, 1), default=None)
        title = "; ".join(f"{_status_text(t.get('status'))}: {format_number(t.get('value'))} "
                          f"vs limit {format_number(t.get('limit'))}" for t in checks)
        cells.append({"text": format_number(value), "noise": within_noise(record, name),
                      "status": status, "title": title})
    verdict = max((t.get("status") for t in mine), key=lambda s: STATUS_RANK.get(s, 1), default=None)
    skipped = skipped_passes(record)
    ms = metric_value(record, TIME_MS)
    return {
        "scene": str(record.get("scene", "")), "technique": str(record.get("technique", "")),
        "params": params_text(_shown_params(record)), "shading": str(record.get("shading") or ""),
        "key": key, "anchor": anchor, "cells": cells,
        "time": format_number(ms), "time_title": _time_title(record),
        "skipped": len(skipped),
        "skipped_title": "; ".join(f"{p.get('name')}: {p.get('reason', '')}" for p in skipped),
        "degenerate": str(record.get("degenerate") or ""),
        "verdict": verdict, "verdict_text": _status_text(verdict) if mine else DASH,
        "verdict_title": "; ".join(f"{t.get('metric')}: {_status_text(t.get('status'))}" for t in mine),
    }


def _json_safe(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, np.generic):
        return _json_safe(x.item())
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return str(x)


def _default_sweep_metrics(records) -> list[str]:
    have = [m for m in metric_names(records) if any(metric_value(r, m) is not None for r in records)]
    for group in (("acne_mae", "leak_mae", "acne_rate", "leak_rate"), ("penumbra_mae", "umbra_error", "lit_error"),
                  ("env_rmse", "env_de2000_mean"), ("mirror_relmse", "relmse"), ("relmse", "flip")):
        chosen = [m for m in group if m in have]
        if chosen:
            return chosen[:4] + [TIME_MS]
    return [TIME_MS]


def _env_value(v) -> str:
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(_json_safe(v), sort_keys=True)
    return str(v)


def _fixed_text(series, study: Study) -> str:
    """The fixed params a reader needs for one series: those the run set (params_set)
    and the study's other x params (e.g. the other bias kinds)."""
    keys = {p.x_param for p in study.panels}
    for r in series.records:
        keys |= set(r.get("params_set") or {})
    keys.discard(series.x_param)
    fixed = {k: series.fixed[k] for k in sorted(keys) if k in series.fixed}
    xs = ", ".join(f"{x:g}" for x in series.xs)
    text = f"{series.x_param} ∈ {{{xs}}}"
    return text + (f"; fixed: {params_text(fixed)}" if fixed else "")


def _study_figures(records: list[dict], scene_names: list[str], studies, scene_slug: dict) -> list[dict]:
    """One figure per (study, scene) with data: {title, scene, anchor, svg, note,
    series: [text], params: {x params drawn}}."""
    out = []
    for study in studies:
        for s in scene_names:
            srecs = [r for r in records if str(r.get("scene", "")) == s]
            svg = plot_study(srecs, study, title=f"{study.title} — {s}")
            if not svg:
                continue
            lines: list[str] = []
            for panel, series in study_panels(srecs, study):
                for ser, label in zip(series, series_labels(series)):
                    line = f"{label}: {_fixed_text(ser, study)}"
                    if line not in lines:
                        lines.append(line)
            drawn = {id(r) for _, series in study_panels(srecs, study) for ser in series for r in ser.records}
            lines.append(_references_text([r for r in srecs if id(r) in drawn]))
            out.append({"title": study.title, "scene": s, "slug": scene_slug[s], "anchor": f"study-{study.key}-{scene_slug[s]}",
                        "svg": Markup(svg), "note": study.note, "series": lines,
                        "params": {p.x_param for p, _ in study_panels(srecs, study)}})
    return out


def _references_text(records: list[dict]) -> str:
    """Which reference(s) the records were measured against: its key (short), path depth
    and spp; a warning when they are not one."""
    refs = {}
    for r in records:
        ref = r.get("reference") or {}
        key = str(ref.get("key") or "?")[:12]
        depth = (ref.get("integrator") or {}).get("max_depth")
        refs[key] = f"{key} (path depth {depth}, {ref.get('spp')} spp)"
    text = "reference: " + "; ".join(refs[k] for k in sorted(refs))
    return text if len(refs) <= 1 else text + " — NOT one reference: these records are not comparable"


#: Technique-specific error metrics that get their own error-vs-time plot where a scene has them.
FOCUS_METRICS = ("penumbra_rmse", "env_rmse")


def _pareto_plots(srecs: list[dict], scene: str, metric: str) -> list[dict]:
    """Error-vs-time plots of one scene: `metric`, then each FOCUS_METRICS name with
    values; front points are annotated with the params the run set."""
    out = []
    for m in dict.fromkeys((metric,) + FOCUS_METRICS):
        if m != metric and sum(metric_value(r, m) is not None for r in srecs) < 2:
            continue
        svg = error_vs_time(srecs, m, title=f"{scene}: {m} vs time",
                            annotate=lambda r: params_text(r.get("params_set") or {}))
        if svg:
            out.append({"metric": m, "svg": Markup(svg)})
    return out


def _numbers_text(numbers) -> str:
    if not isinstance(numbers, Mapping):
        return "" if numbers is None else str(numbers)
    parts = []
    for k, v in numbers.items():
        text = format_number(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)
        parts.append(f"{k} = {text}")
    return "; ".join(parts)


def _stress_ctx(stress) -> dict | None:
    """Stress records ({group, case, bound, value, limit, holds, numbers}) → the
    template's {count: {cases, hold, broken}, groups: [{name, anchor, rows}]}."""
    if stress is None:
        return None
    groups: dict[str, list[dict]] = {}
    for rec in stress:
        holds = rec.get("holds") is True
        groups.setdefault(str(rec.get("group", "")), []).append({
            "case": str(rec.get("case", "")), "bound": str(rec.get("bound", "")),
            "value": format_number(rec.get("value")),
            "limit": DASH if rec.get("limit") is None else format_number(rec.get("limit")),
            "holds": holds, "numbers": _numbers_text(rec.get("numbers"))})
    taken: set[str] = set()
    rows = [r for rs in groups.values() for r in rs]
    hold = sum(r["holds"] for r in rows)
    return {"count": {"cases": len(rows), "hold": hold, "broken": len(rows) - hold},
            "groups": [{"name": g, "anchor": _slug(f"stress-{g}", taken), "rows": rs,
                        "broken": sum(not r["holds"] for r in rs)} for g, rs in groups.items()]}


_ENV = Environment(loader=PackageLoader("reports", "templates"),
                   autoescape=select_autoescape(["html", "j2", "html.j2"], default=True),
                   trim_blocks=True, lstrip_blocks=True)


# ----------------------------------------------------------------------------- report


def write_report(out_dir, records: list[dict], scenes: dict[str, SceneImages] | None = None,
                 thresholds_result: list[dict] | None = None, environment: dict | None = None, *,
                 error_metric: str | Mapping[str, str] = "relmse",
                 sweeps: list[tuple[str, list[str]]] | None = None,
                 studies: tuple[Study, ...] | list[Study] = DEFAULT_STUDIES,
                 stress: list[dict] | None = None,
                 title: str = "penumbra report") -> Path:
    """Write out_dir/index.html (+ images/, records.json) and return its path.

    records: result records (plain dicts). scenes: scene name → SceneImages (may
    miss scenes: their records still get tables and plots). thresholds_result:
    `{scene, technique, metric, value, limit, status: pass|warn|fail|cannot_resolve}`
    as harness.check.evaluate returns them (optional "form": max|mean|p95 — only
    `max` results mark a record's row; "params" (the record's full params), "key"/"id"
    or "shading" narrow the match to one record).
    environment: name → value shown as a table (variant, versions, machine …).
    error_metric: the metric of the error-vs-time plots, one for all or per scene
    (falls back to the first metric with values). sweeps: [(x_param, [metrics])]
    sweep plots per scene; None picks params that vary within a technique, except
    those a study figure of that scene already plots.
    studies: the "Studies" section's figures (plots.Study; default: shadow-map bias,
    soft-shadow samples, env-map resolution), one per scene with data.
    stress: records of the stability suite ({group, case, bound, value, limit, holds,
    numbers}); given, the report gets a Stress section and a count in the summary.
    """
    out = Path(out_dir)
    img_dir = out / "images"
    img_dir.mkdir(parents=True, exist_ok=True)
    records = list(records)
    scenes = dict(scenes or {})
    thresholds = list(thresholds_result or [])
    metrics = metric_names(records)

    scene_names: list[str] = []
    for r in records:
        s = str(r.get("scene", ""))
        if s not in scene_names:
            scene_names.append(s)
    scene_names += [s for s in scenes if s not in scene_names]

    taken_scene: set[str] = set()
    scene_slug = {s: _slug(s, taken_scene) for s in scene_names}
    keys = [record_key(r) for r in records]
    anchors: list[str] = []
    taken_anchor: set[str] = set()
    for r, k in zip(records, keys):
        anchors.append(_slug(f"{scene_slug[str(r.get('scene', ''))]}--{k}", taken_anchor))
    rows = [_row(r, k, metrics, thresholds, a) for r, k, a in zip(records, keys, anchors)]
    study_figs = _study_figures(records, scene_names, studies, scene_slug)

    im.write_png(img_dir / "colour_bar.png", im.colour_bar())
    bar = "images/colour_bar.png"

    scene_ctx = []
    for s in scene_names:
        idx = [i for i, r in enumerate(records) if str(r.get("scene", "")) == s]
        srecs = [records[i] for i in idx]
        sm = metric_names(srecs)
        sdir = img_dir / scene_slug[s]
        rel = f"images/{scene_slug[s]}"
        scene_rows = [_row(records[i], keys[i], sm, thresholds, anchors[i]) for i in idx]  # this scene's columns
        objects = list(dict.fromkeys(o for r in srecs for o in (r.get("relmse_by_object") or {})))
        object_rows = [{"technique": row["technique"], "params": row["params"], "anchor": row["anchor"],
                        "cells": [format_number((r.get("relmse_by_object") or {}).get(o)) for o in objects]}
                       for r, row in zip(srecs, scene_rows)]
        ctx = {"name": s, "slug": scene_slug[s], "rows": scene_rows, "metrics": sm,
               "objects": objects, "object_rows": object_rows,
               "reference": None, "techniques": [], "plots": [], "sweeps": [], "ref_info": None, "studies": []}
        ref_meta = next((r.get("reference") for r in srecs if r.get("reference")), None)
        if ref_meta:
            ctx["ref_info"] = [(k, _env_value(v)) for k, v in ref_meta.items()]
        si = scenes.get(s)
        if si is not None:
            im.srgb_png(sdir / "reference.png", si.reference)
            h, w = si.reference.shape[:2]
            k = max(1, min(4, 160 // max(w, 1)))  # small images shown at an integer zoom (pixelated)
            w, h = w * k, h * k
            ctx["reference"] = {"src": f"{rel}/reference.png", "w": w, "h": h}
            errs = {k: im.abs_error(t.image, si.reference) for k, t in si.techniques.items()}
            vmax = im.error_vmax(errs.values())
            taken_img: set[str] = {"reference", "colour_bar"}
            for k, t in si.techniques.items():
                f = _slug(k, taken_img)
                match = [i for i in idx if keys[i] == k]
                rec = records[match[0]] if match else None
                figs = []
                im.srgb_png(sdir / f"{f}.png", t.image)
                figs.append({"src": f"{rel}/{f}.png", "caption": "image (sRGB)"})
                im.write_png(sdir / f"{f}-abs_error.png", im.false_colour(errs[k], vmax))
                figs.append({"src": f"{rel}/{f}-abs_error.png", "caption": "|test − reference| luminance",
                             "bar": bar, "vmax": format_number(vmax)})
                if t.flip is not None:
                    im.write_png(sdir / f"{f}-flip.png", im.false_colour(t.flip, 1.0))
                    figs.append({"src": f"{rel}/{f}-flip.png", "caption": "FLIP error", "bar": bar, "vmax": "1"})
                if t.shadow is not None and t.visibility is not None:
                    im.write_png(sdir / f"{f}-shadow_classes.png",
                                 im.shadow_classes(t.shadow, t.visibility, t.valid, si.band_px))
                    figs.append({"src": f"{rel}/{f}-shadow_classes.png",
                                 "caption": f"shadow classes (band {format_number(si.band_px)} px; colours above)",
                                 "legend": True})
                    v = t.visibility
                    soft = bool(np.any((v > 0.02) & (v < 0.98)))
                    im.write_png(sdir / f"{f}-shadow_error.png",
                                 im.false_colour(im.shadow_error(t.shadow, v, t.valid), 1.0))
                    figs.append({"src": f"{rel}/{f}-shadow_error.png",
                                 "caption": "|shadow − visibility|" if soft else
                                 "acne / leak error: 1 − s where lit, s where shadowed (acne_mae, leak_mae)",
                                 "bar": bar, "vmax": "1"})
                ctx["has_legend"] = ctx.get("has_legend") or any(f.get("legend") for f in figs)
                ctx["techniques"].append({
                    "key": k, "anchor": anchors[match[0]] if match else f"{scene_slug[s]}--img-{f}",
                    "label": str(rec.get("technique")) if rec else k,
                    "params": params_text(_shown_params(rec)) if rec else "", "figures": figs, "w": w, "h": h})
        if srecs:
            em = error_metric.get(s, "relmse") if isinstance(error_metric, Mapping) else error_metric
            if not any(metric_value(r, em) is not None for r in srecs):
                em = next((m for m in sm if m != "noise_floor"
                           and any(metric_value(r, m) is not None for r in srecs)), em)
            ctx["plots"] = _pareto_plots(srecs, s, em)
            in_studies = {p for f in study_figs if f["scene"] == s for p in f["params"]}
            ctx["studies"] = [{"anchor": f["anchor"], "title": f["title"]} for f in study_figs if f["scene"] == s]
            plan = sweeps if sweeps is not None else [(p, _default_sweep_metrics(srecs)) for p in varying_params(srecs)
                                                      if p not in in_studies]
            for x_param, ms in plan:
                svg = plot_sweep(srecs, x_param, ms, title=f"{s}: sweep over {x_param}")
                if svg:
                    ctx["sweeps"].append({"param": x_param, "svg": Markup(svg)})
        scene_ctx.append(ctx)

    # Links to a record go to its image card; records without images link to their scene.
    cards = {t["anchor"] for c in scene_ctx for t in c["techniques"]}
    for c in scene_ctx:
        for row in c["rows"]:
            if row["anchor"] not in cards:
                row["anchor"] = f"scene-{c['slug']}"
    for row in rows:
        if row["anchor"] not in cards:
            row["anchor"] = f"scene-{scene_slug[row['scene']]}"
    statuses = {k: sum(1 for t in thresholds if t.get("status") == k) for k in STATUS_RANK}
    all_skipped = [{"scene": str(r.get("scene", "")), "technique": str(r.get("technique", "")),
                    "key": k, "name": str(p.get("name", "")), "reason": str(p.get("reason", ""))}
                   for r, k in zip(records, keys) for p in skipped_passes(r)]
    threshold_rows = [{"scene": str(t.get("scene", "")), "technique": str(t.get("technique", "")),
                       "params": _threshold_params(t, records), "anchor": _threshold_anchor(t, records, rows),
                       "form": str(t.get("form") or "max"),
                       "records": "" if t.get("records") is None else str(t.get("records")),
                       "metric": str(t.get("metric", "")), "value": format_number(t.get("value")),
                       "warn": DASH if t.get("warn") is None else format_number(t.get("warn")),
                       "limit": DASH if t.get("limit") is None else format_number(t.get("limit")),
                       "status": t.get("status"),
                       "status_text": _status_text(t.get("status"))} for t in thresholds]

    (out / "records.json").write_text(json.dumps(_json_safe(records), indent=1, ensure_ascii=False), encoding="utf-8")
    html = _ENV.get_template("index.html.j2").render(
        title=title, metrics=metrics, rows=rows, scenes=scene_ctx, has_thresholds=bool(thresholds),
        statuses=statuses, threshold_rows=threshold_rows, skipped=all_skipped,
        studies=[{k: v for k, v in f.items() if k != "params"} for f in study_figs], stress=_stress_ctx(stress),
        environment=[(str(k), _env_value(v)) for k, v in (environment or {}).items()],
        tone_mapping=im.TONE_MAPPING, noise_title=NOISE_TITLE, colour_map=im.COLOUR_MAP,
        legend=[(name, "rgb({},{},{})".format(*c)) for name, c in im.SHADOW_LEGEND], dash=DASH)
    path = out / "index.html"
    path.write_text(html, encoding="utf-8")
    return path
