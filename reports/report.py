"""The HTML report: `write_report(out_dir, records, scenes, ...)` → out_dir/index.html.

The folder is self-contained: index.html, records.json and PNGs under images/,
plots inline as SVG; no scripts, no server, no external URL. Each file is written
atomically (reports.files). One scene's section is reports.scene_section's; the rows of
the records tables reports.rows'.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

from jinja2 import Environment, PackageLoader, select_autoescape
from markupsafe import Markup

from . import images as im
from .drawing import Drawer
from .files import write_atomic
from .plots import DEFAULT_STUDIES, Study, plot_study, plot_sweep, series_labels, study_panels
from .records import DASH, base_scene, format_number, has_work, metric_names, params_text, record_key, skipped_passes
from .overview import family_tables, overview
from .rows import STATUS_RANK, env_value, json_safe, record_row, shown_params, slug, status_text, threshold_matches
from .scene_images import SceneImages, TechniqueImages
from .scene_section import (COLOUR_BAR, Indexed, default_sweep_metrics, finish_pictures, finish_section,
                            scene_section)

__all__ = ["SceneImages", "TechniqueImages", "write_report"]

NOISE_TITLE = "within 2× the reference's noise floor: not distinguishable from the ground truth's own noise"


# ----------------------------------------------------------------------------- studies


def _fixed_text(series, study: Study) -> str:
    """The fixed params a reader needs for one series: those the run set (params_set)
    and the study's other x params (e.g. the other bias kinds)."""
    keys = {name for p in study.panels for name in p.x_param.split("|")}
    for r in series.records:
        keys |= set(r.get("params_set") or {})
    keys.discard(series.x_param)
    fixed = {k: series.fixed[k] for k in sorted(keys) if k in series.fixed}
    xs = ", ".join(f"{x:.4g}" for x in series.xs)  # 4 digits: a light angle of 60.0001° reads 60
    text = f"{series.x_param} ∈ {{{xs}}}"
    return text + (f"; fixed: {params_text(fixed)}" if fixed else "")


def _study_figures(records: list[dict], scene_names: list[str], studies, scene_slug: dict,
                   drawer: Drawer) -> list[dict]:
    """One figure per (study, scene) with data: {title, scene, anchor, svg (a Future
    of the SVG text, from `drawer`), note, series: [text], params: {x params drawn}}."""
    out = []
    bases = list(dict.fromkeys([base_scene(r) for r in records] + list(scene_names)))
    taken = set(scene_slug.values())
    for s in bases:  # a scene only its variants have (a sweep of scene parameters) gets a slug of its own
        scene_slug.setdefault(s, slug(s, taken))
    for study in studies:
        for s in bases:  # a scene's figure plots its variants' records too (scene parameters on x)
            srecs = [r for r in records if base_scene(r) == s]
            panels = study_panels(srecs, study)
            if not panels:
                continue
            svg = drawer.submit(plot_study, srecs, study, title=f"{study.title} — {s}")
            lines: list[str] = []
            for panel, series in panels:
                for ser, label in zip(series, series_labels(series)):
                    line = f"{label}: {_fixed_text(ser, study)}"
                    if line not in lines:
                        lines.append(line)
            drawn = {id(r) for _, series in panels for ser in series for r in ser.records}
            lines.append(_references_text([r for r in srecs if id(r) in drawn]))
            out.append({"title": study.title, "scene": s, "slug": scene_slug[s], "anchor": f"study-{study.key}-{scene_slug[s]}",
                        "svg": svg, "note": study.note, "series": lines,
                        "params": {name for p, _ in panels for name in p.x_param.split("|")}})
    return out + _scene_sweep_figures(records, bases, scene_slug, out, drawer)


def _scene_sweep_figures(records: list[dict], bases: list[str], scene_slug: dict, studied: list[dict],
                         drawer: Drawer) -> list[dict]:
    """A sweep figure per scene parameter that varies among a scene's variants and no
    study figure of that scene plots: the records' error metrics and time against it."""
    out = []
    for s in bases:
        variants = [r for r in records if base_scene(r) == s and r.get("scene_params")]
        done = {p for f in studied if f["scene"] == s for p in f["params"]}
        paths = list(dict.fromkeys(k for r in variants for k in r["scene_params"]))
        for path in paths:
            values = {repr(r["scene_params"].get(path)) for r in variants}
            if path in done or len(values) < 2:
                continue
            key = slug(f"sweep-{scene_slug[s]}-{path}", set())
            svg = drawer.submit(plot_sweep, variants, path, default_sweep_metrics(variants),
                                title=f"{s}: sweep over the scene parameter {path}")
            out.append({"title": f"Scene sweep over {path}", "scene": s, "slug": scene_slug[s], "anchor": key,
                        "svg": svg, "note": "Each value is a scene of its own, with its own reference: "
                                            f"{s} with {path} set (records.scene_params).",
                        "series": sorted({str(r.get("scene")) for r in variants if path in r["scene_params"]}),
                        "params": {path}})
    return out


def _references_text(records: list[dict]) -> str:
    """Which reference(s) the records were measured against: its key (short), path depth
    and spp; a warning when the records of one scene (variant) are not measured against
    one (the variants of a scene each have their own: that is said, not warned)."""
    refs, per_scene = {}, {}
    for r in records:
        ref = r.get("reference") or {}
        key = str(ref.get("key") or "?")[:12]
        depth = (ref.get("integrator") or {}).get("max_depth")
        refs[key] = f"{key} (path depth {depth}, {ref.get('spp')} spp)"
        per_scene.setdefault(str(r.get("scene", "")), set()).add(key)
    text = "reference: " + "; ".join(refs[k] for k in sorted(refs))
    if any(len(keys) > 1 for keys in per_scene.values()):
        return text + " — NOT one reference: these records are not comparable"
    return text if len(per_scene) <= 1 else text + f" — one per scene variant ({len(per_scene)})"


# ----------------------------------------------------------------------------- stress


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
            "groups": [{"name": g, "anchor": slug(f"stress-{g}", taken), "rows": rs,
                        "broken": sum(not r["holds"] for r in rs)} for g, rs in groups.items()]}


# ----------------------------------------------------------------------------- checks and skips


def _threshold_params(t: dict, records: list[dict]) -> str:
    """The params of a check as the reader knows them: the matched record's shown
    params (params_set) for a per-record check, else the check's own."""
    rec = next((r for r in records if threshold_matches(t, r)), None)
    if rec is not None:
        return params_text(shown_params(rec))
    return params_text(t["params"]) if isinstance(t.get("params"), Mapping) else ""


def _threshold_anchor(t: dict, records: list[dict], rows: list[dict]) -> str | None:
    return next((row["anchor"] for r, row in zip(records, rows) if threshold_matches(t, r)), None)


def _threshold_rows(thresholds: list[dict], records: list[dict], rows: list[dict]) -> list[dict]:
    """The thresholds table: one row per check result, linked to its record's row."""
    return [{"scene": str(t.get("scene", "")), "technique": str(t.get("technique", "")),
             "params": _threshold_params(t, records), "anchor": _threshold_anchor(t, records, rows),
             "form": str(t.get("form") or "max"),
             "records": "" if t.get("records") is None else str(t.get("records")),
             "metric": str(t.get("metric", "")), "value": format_number(t.get("value")),
             "warn": DASH if t.get("warn") is None else format_number(t.get("warn")),
             "limit": DASH if t.get("limit") is None else format_number(t.get("limit")),
             "status": t.get("status"),
             "status_text": status_text(t.get("status"))} for t in thresholds]


def _skipped_rows(records: list[dict], keys: list[str]) -> list[dict]:
    """Every pass the records skipped, with the reason."""
    return [{"scene": str(r.get("scene", "")), "technique": str(r.get("technique", "")),
             "key": k, "name": str(p.get("name", "")), "reason": str(p.get("reason", ""))}
            for r, k in zip(records, keys) for p in skipped_passes(r)]


# ----------------------------------------------------------------------------- report


def _scene_names(records: list[dict], scenes: Mapping) -> list[str]:
    """The records' scenes in first-seen order, then the scenes with images only."""
    names: list[str] = []
    for r in records:
        s = str(r.get("scene", ""))
        if s not in names:
            names.append(s)
    return names + [s for s in scenes if s not in names]


def _anchors(records: list[dict], keys: list[str], scene_slug: dict) -> list[str]:
    """A unique page anchor per record (scene slug and record key)."""
    taken: set[str] = set()
    return [slug(f"{scene_slug[str(r.get('scene', ''))]}--{k}", taken) for r, k in zip(records, keys)]


def _link_rows(scene_ctx: list[dict], rows: list[dict], scene_slug: dict) -> None:
    """Links to a record go to its image card; records without images link to their scene."""
    cards = {t["anchor"] for c in scene_ctx for t in c["techniques"]}
    for c in scene_ctx:
        for row in c["rows"]:
            if row["anchor"] not in cards:
                row["anchor"] = f"scene-{c['slug']}"
    for row in rows:
        if row["anchor"] not in cards:
            row["anchor"] = f"scene-{scene_slug[row['scene']]}"


def _linked_overview(over: dict, scene_ctx: list[dict]) -> dict:
    """The overview with each cell's link on its record's card, or on the scene's
    section for a record without pictures."""
    cards = {t["anchor"] for c in scene_ctx for t in c["techniques"]}
    for block in over["blocks"]:
        for row in block["rows"]:
            for cell, sc in zip(row["cells"], over["scenes"]):
                if cell["href"] is not None and cell["href"] not in cards:
                    cell["href"] = f"scene-{sc['slug']}"
    return over


def _with_pictures(records: list[dict], keys: list[str], scene_ctx: list[dict]) -> list[dict]:
    """records.json's records: each with "pictures" {image, reference} (paths relative to
    the report's folder) where its card has them — what `penumbra diff` shows side by side."""
    cards = {(c["name"], t["key"]): {"image": t["figures"][0]["src"], "reference": c["reference"]["src"]}
             for c in scene_ctx if c.get("reference") for t in c["techniques"] if t.get("figures")}
    return [{**r, "pictures": cards[str(r.get("scene", "")), k]} if (str(r.get("scene", "")), k) in cards else r
            for r, k in zip(records, keys)]


_ENV = Environment(loader=PackageLoader("reports", "templates"),
                   autoescape=select_autoescape(["html", "j2", "html.j2"], default=True),
                   trim_blocks=True, lstrip_blocks=True)


def write_report(out_dir, records: list[dict], scenes: dict[str, SceneImages] | None = None,
                 thresholds_result: list[dict] | None = None, environment: dict | None = None, *,
                 error_metric: str | Mapping[str, str] = "relmse",
                 sweeps: list[tuple[str, list[str]]] | None = None,
                 studies: tuple[Study, ...] | list[Study] = DEFAULT_STUDIES,
                 stress: list[dict] | None = None, skipped: list[dict] | None = None,
                 title: str = "penumbra report", jobs: int = 1) -> Path:
    """Write out_dir/index.html (+ images/, records.json) and return its path.

    records: result records (plain dicts). scenes: scene name → SceneImages, a dict or
    any Mapping, read one scene at a time in section order (may miss scenes: their
    records still get tables and plots). thresholds_result:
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
    skipped: the run's skipped cases ({scene, technique, skipped: reason}): the overview
    shows them as such. jobs: processes that draw the plots while this one writes the
    pictures (1: all here, in turn); the page is the same either way.
    The page opens with the overview (reports.overview: technique × scene, the family's
    key error, linked to each record's pictures), then the records by family; scene
    sections and studies are collapsible.
    """
    out = Path(out_dir)
    img_dir = out / "images"
    img_dir.mkdir(parents=True, exist_ok=True)
    # scenes may be any Mapping (harness reads each scene's arrays when its section is written)
    records, scenes, thresholds = list(records), scenes if scenes is not None else {}, list(thresholds_result or [])
    metrics = metric_names(records)
    scene_names = _scene_names(records, scenes)
    taken: set[str] = set()
    scene_slug = {s: slug(s, taken) for s in scene_names}
    keys = [record_key(r) for r in records]
    ix = Indexed(records, keys, _anchors(records, keys, scene_slug), thresholds)
    rows = [record_row(r, k, metrics, thresholds, a) for r, k, a in zip(records, keys, ix.anchors)]
    with Drawer(jobs) as drawer:  # the plots are drawn while the pictures are written
        study_figs = _study_figures(records, scene_names, studies, scene_slug, drawer)
        im.write_png(img_dir / COLOUR_BAR, im.colour_bar())
        scene_ctx = []
        for s in scene_names:  # a scene's pictures are written while the next scene's arrays are read
            ctx = scene_section(s, scene_slug[s], ix, scenes.get(s), img_dir, error_metric=error_metric,
                                sweeps=sweeps, study_figs=study_figs, drawer=drawer)
            if scene_ctx:  # no more than two scenes' arrays held at once
                scene_ctx[-1] = finish_pictures(scene_ctx[-1])
            scene_ctx.append(ctx)
        if scene_ctx:
            scene_ctx[-1] = finish_pictures(scene_ctx[-1])
        study_figs = [{**f, "svg": Markup(svg)} for f in study_figs if (svg := f["svg"].result())]
        shown = {f["anchor"] for f in study_figs}
        scene_ctx = [{**c, "studies": [st for st in c["studies"] if st["anchor"] in shown]}
                     for c in map(finish_section, scene_ctx)]
    families = family_tables(records, lambda i, ms: record_row(records[i], keys[i], ms, thresholds, ix.anchors[i]))
    _link_rows(scene_ctx, rows + [row for f in families for row in f["rows"]], scene_slug)
    over = _linked_overview(overview(records, ix.anchors, list(skipped or []), scene_slug), scene_ctx)
    variants = {str(r.get("scene", "")) for r in records if r.get("scene_params")}
    for c in scene_ctx:
        c["variant"] = c["name"] in variants
    text = json.dumps(_with_pictures(json_safe(records), keys, scene_ctx), indent=1, ensure_ascii=False)
    write_atomic(out / "records.json", lambda tmp: tmp.write_text(text, encoding="utf-8"))
    html = _ENV.get_template("index.html.j2").render(
        title=title, metrics=metrics, rows=rows, scenes=scene_ctx, has_thresholds=bool(thresholds),
        overview=over, families=families,
        has_work=any(has_work(r) for r in records),
        statuses={k: sum(1 for t in thresholds if t.get("status") == k) for k in STATUS_RANK},
        threshold_rows=_threshold_rows(thresholds, records, rows), skipped=_skipped_rows(records, keys),
        studies=[{**{k: v for k, v in f.items() if k != "params"}, "has_section": f["scene"] in scene_names}
                 for f in study_figs], stress=_stress_ctx(stress),
        environment=[(str(k), env_value(v)) for k, v in (environment or {}).items()],
        tone_mapping=im.TONE_MAPPING, noise_title=NOISE_TITLE, colour_map=im.COLOUR_MAP,
        legend=[(name, "rgb({},{},{})".format(*c)) for name, c in im.SHADOW_LEGEND], dash=DASH)
    return write_atomic(out / "index.html", lambda tmp: tmp.write_text(html, encoding="utf-8"))
