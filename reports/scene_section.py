"""One scene's section of the report: its records tables, its reference, a card of
pictures per technique (written as PNGs under images/<scene>/) and its plots."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
from markupsafe import Markup

from . import images as im
from .drawing import Drawer
from .plots import error_vs_cost, plot_sweep, varying_params
from .records import (TIME_MS, WORK_COUNTERS, base_scene, cost_label, format_number, metric_names, metric_value,
                      params_text)
from .rows import env_value, record_row, shown_params, slug, work_text, work_title
from .scene_images import SceneImages, TechniqueImages

#: The colour bar every error map's caption shows (written once, under images/).
COLOUR_BAR = "colour_bar.png"

#: Technique-specific error metrics that get their own error-vs-time plot where a scene has them.
FOCUS_METRICS = ("penumbra_rmse", "env_rmse")

#: The cost axes of a scene's Pareto plots, shown side by side: time, and the work counter
#: that stands for it independently of the machine (records without `work` get no such plot).
PARETO_COSTS = (TIME_MS, "fragments_shaded")


@dataclass(frozen=True)
class Indexed:
    """The report's records with what the sections look them up by: each record's key
    (records.record_key) and anchor, and the check results."""
    records: list
    keys: list
    anchors: list
    thresholds: list


def scene_section(name: str, scene_slug: str, ix: Indexed, images: SceneImages | None, img_dir: Path, *,
                  error_metric, sweeps, study_figs: list[dict], drawer: Drawer) -> dict:
    """The template's context of one scene (`images` may be None: tables and plots
    only). Its plots are submitted to `drawer` before the pictures are written, and
    are Futures in the context until `finish_section`; its pictures until `finish_pictures`."""
    idx = [i for i, r in enumerate(ix.records) if str(r.get("scene", "")) == name]
    srecs = [ix.records[i] for i in idx]
    ctx = {"name": name, "slug": scene_slug, **_tables(idx, ix),
           "reference": None, "techniques": [], "plots": [], "sweeps": [], "ref_info": _reference_info(srecs),
           "studies": []}
    if srecs:
        ctx.update(_plots(srecs, name, ctx["metrics"], error_metric, sweeps, study_figs, drawer))
    if images is not None:
        ctx.update(_pictures(images, scene_slug, idx, ix, img_dir, drawer))
    return ctx


def finish_pictures(ctx: dict) -> dict:
    """`ctx` (a scene_section's) with its pictures written: each card's figures in place
    of their Future (an error writing one is raised here)."""
    cards = [{**card, "figures": card["figures"].result()} for card in ctx["techniques"]]
    return {**ctx, "techniques": cards,
            "has_legend": any(fig.get("legend") for card in cards for fig in card["figures"])}


def finish_section(ctx: dict) -> dict:
    """`ctx` (a scene_section's, its pictures written: `finish_pictures`) with its plots
    drawn: the SVG text in place of each Future, and the plots that came back empty
    (None) left out."""
    plots = []
    for pl in ctx["plots"]:
        panels = [{**pn, "svg": Markup(svg)} for pn in pl["panels"] if (svg := pn["svg"].result())]
        if panels:
            plots.append({"metric": pl["metric"], "panels": panels, "costs": " and ".join(
                "total time (ms)" if p["cost"] == TIME_MS else p["label"] for p in panels)})
    sweeps = [{"param": sw["param"], "svg": Markup(svg)} for sw in ctx["sweeps"] if (svg := sw["svg"].result())]
    return {**ctx, "plots": plots, "sweeps": sweeps}


def _tables(idx: list[int], ix: Indexed) -> dict:
    """The scene's records table (this scene's metric columns) and relMSE-by-object table."""
    srecs = [ix.records[i] for i in idx]
    metrics = metric_names(srecs)
    rows = [record_row(ix.records[i], ix.keys[i], metrics, ix.thresholds, ix.anchors[i]) for i in idx]
    objects = list(dict.fromkeys(o for r in srecs for o in (r.get("relmse_by_object") or {})))
    object_rows = [{"technique": row["technique"], "params": row["params"], "anchor": row["anchor"],
                    "cells": [format_number((r.get("relmse_by_object") or {}).get(o)) for o in objects]}
                   for r, row in zip(srecs, rows)]
    return {"rows": rows, "metrics": metrics, "objects": objects, "object_rows": object_rows}


def _reference_info(srecs: list[dict]) -> list | None:
    """The first record's reference description as (name, text) pairs, or None."""
    meta = next((r.get("reference") for r in srecs if r.get("reference")), None)
    return [(k, env_value(v)) for k, v in meta.items()] if meta else None


def _pictures(si: SceneImages, scene_slug: str, idx: list[int], ix: Indexed, img_dir: Path,
              drawer: Drawer) -> dict:
    """The reference picture and one card per technique; error maps share one scale. Each
    card's figures are a Future (drawer.picture: written on the drawer's threads) until
    `finish_pictures`; the reference is written here."""
    sdir, rel = img_dir / scene_slug, f"images/{scene_slug}"
    im.srgb_png(sdir / "reference.png", si.reference)
    h, w = si.reference.shape[:2]
    zoom = max(1, min(4, 160 // max(w, 1)))  # small images shown at an integer zoom (pixelated)
    w, h = w * zoom, h * zoom
    errs = {key: im.abs_error(t.image, si.reference) for key, t in si.techniques.items()}
    vmax = im.error_vmax(errs.values())
    taken: set[str] = {"reference", "colour_bar"}
    cards = []
    for key, t in si.techniques.items():
        f = slug(key, taken)
        match = [i for i in idx if ix.keys[i] == key]
        rec = ix.records[match[0]] if match else None
        cards.append({
            "key": key, "anchor": ix.anchors[match[0]] if match else f"{scene_slug}--img-{f}",
            "label": _card_label(rec) if rec else key,
            "params": params_text(shown_params(rec)) if rec else "",
            "work": work_text(rec, WORK_COUNTERS) if rec else "", "work_title": work_title(rec) if rec else "",
            "figures": drawer.picture(_figures, t, sdir, rel, f, errs[key], vmax, si.band_px), "w": w, "h": h})
    return {"reference": {"src": f"{rel}/reference.png", "w": w, "h": h}, "techniques": cards}


def _card_label(record: dict) -> str:
    """A card's heading: the technique, and its shading mode where it is not Phong's (the
    default every record but a shading study's uses)."""
    shading = record.get("shading")
    return str(record.get("technique")) + (f" · {shading} shading" if shading and shading != "phong" else "")


def _figures(t: TechniqueImages, sdir: Path, rel: str, f: str, err: np.ndarray, vmax: float,
             band_px: float) -> list[dict]:
    """One technique's pictures, written as sdir/f….png and shown as rel/f….png: the
    image, |test − reference|, FLIP, the shadow classes and the shadow error."""
    bar = f"images/{COLOUR_BAR}"

    def png(suffix: str, rgb: np.ndarray) -> str:
        im.write_png(sdir / f"{f}{suffix}.png", rgb)
        return f"{rel}/{f}{suffix}.png"

    figs = [{"src": png("", im.srgb_encode(t.image)), "caption": "image (sRGB)"},
            {"src": png("-abs_error", im.false_colour(err, vmax)), "caption": "|test − reference| luminance",
             "bar": bar, "vmax": format_number(vmax)}]
    if t.flip is not None:
        figs.append({"src": png("-flip", im.false_colour(t.flip, 1.0)), "caption": "FLIP error", "bar": bar,
                     "vmax": "1"})
    if t.shadow is None or t.visibility is None:
        return figs
    if t.band is not None:
        figs.append({"src": png("-shadow_classes", im.shadow_classes(t.shadow, t.visibility, t.band, t.valid)),
                     "caption": f"shadow classes (band {format_number(band_px)} px; colours above)", "legend": True})
    v = t.visibility
    soft = bool(np.any((v > 0.02) & (v < 0.98)))
    figs.append({"src": png("-shadow_error", im.false_colour(im.shadow_error(t.shadow, v, t.valid), 1.0)),
                 "caption": "|shadow − visibility|" if soft else
                 "acne / leak error: 1 − s where lit, s where shadowed (acne_mae, leak_mae)",
                 "bar": bar, "vmax": "1"})
    return figs


def _plots(srecs: list[dict], scene: str, metrics: list[str], error_metric, sweeps, study_figs,
           drawer: Drawer) -> dict:
    """Error-vs-time plots, links to the scene's study figures and sweep plots (of the
    parameters that vary and no study figure plots, unless `sweeps` names them)."""
    em = error_metric.get(scene, "relmse") if isinstance(error_metric, Mapping) else error_metric
    if not any(metric_value(r, em) is not None for r in srecs):
        em = next((m for m in metrics if m != "noise_floor"
                   and any(metric_value(r, m) is not None for r in srecs)), em)
    bases = {base_scene(r) for r in srecs}
    mine = [f for f in study_figs if f["scene"] == scene or f["scene"] in bases]
    if all(r.get("scene_params") for r in srecs):  # a scene variant: its records are plotted against the
        return {"plots": [], "sweeps": [],         # scene parameters in its base scene's figures
                "studies": [{"anchor": f["anchor"], "title": f["title"]} for f in mine]}
    in_studies = {p for f in mine for p in f["params"]}
    plan = sweeps if sweeps is not None else [(p, default_sweep_metrics(srecs)) for p in varying_params(srecs)
                                              if p not in in_studies]
    plots = _pareto_plots(srecs, scene, em, drawer)
    drawn = [{"param": x_param, "svg": drawer.submit(plot_sweep, srecs, x_param, ms,
                                                     title=f"{scene}: sweep over {x_param}")}
             for x_param, ms in plan]
    return {"plots": plots, "studies": [{"anchor": f["anchor"], "title": f["title"]} for f in mine],
            "sweeps": drawn}


def front_note(record: dict) -> str:
    """A Pareto-front point's note: the params the run set."""
    return params_text(record.get("params_set") or {})


def _pareto_plots(srecs: list[dict], scene: str, metric: str, drawer: Drawer) -> list[dict]:
    """Error-vs-cost plots of one scene: `metric`, then each FOCUS_METRICS name with
    values; one panel per PARETO_COSTS axis (time, fragments shaded; a panel whose
    plot comes back None — no record has the cost — is left out by finish_section);
    front points are annotated with the params the run set."""
    out = []
    for m in dict.fromkeys((metric,) + FOCUS_METRICS):
        if m != metric and sum(metric_value(r, m) is not None for r in srecs) < 2:
            continue
        out.append({"metric": m, "panels": [
            {"cost": cost, "label": cost_label(cost),
             "svg": drawer.submit(error_vs_cost, srecs, m, cost, annotate=front_note,
                                  title=f"{scene}: {m} vs {cost_label(cost).removesuffix(' (ms)')}")}
            for cost in PARETO_COSTS]})
    return out


def default_sweep_metrics(records) -> list[str]:
    have = [m for m in metric_names(records) if any(metric_value(r, m) is not None for r in records)]
    for group in (("acne_mae", "leak_mae", "acne_rate", "leak_rate"), ("penumbra_mae", "umbra_error", "lit_error"),
                  ("env_rmse", "env_de2000_mean"), ("mirror_relmse", "relmse"), ("relmse", "flip")):
        chosen = [m for m in group if m in have]
        if chosen:
            return chosen[:4] + [TIME_MS]
    return [TIME_MS]
