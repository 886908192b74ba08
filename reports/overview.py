"""The report's overview: which technique is best on which scene, at what cost, at a
glance — and the records tables split by scene family, each with its own columns.

A scene's **family** is the first of FAMILIES whose own metrics one of its records has
(an environment-map scene is that, though it has a light; a mirror scene with a light is
a mirror scene). The overview is a technique × scene matrix of the scenes as written
(scene variants are in the studies): each cell is the record of that technique's main
case on the scene (its first record in the run: the default suite's tuned or default
setting, not a sweep point), showing the family's key error — coloured on the family's
stated scale — with relMSE and the time beneath, and linking to the record's card;
a technique that does not apply is shown as skipped, the reason in its title.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .records import DASH, format_number, metric_value, time_ms


@dataclass(frozen=True)
class Family:
    """name; key: the metrics summed into the key error; lo / hi: the key error's
    colour scale (log: lo and below green, hi and above red); own: the metrics that
    make a scene one of this family; columns: the metrics of its records table."""
    name: str
    key: tuple[str, ...]
    lo: float
    hi: float
    own: tuple[str, ...]
    columns: tuple[str, ...]

    @property
    def key_label(self) -> str:
        return " + ".join(self.key)


_IMAGE = ("relmse", "flip", "psnr")
_HARD = ("acne_rate", "leak_rate", "acne_mae", "leak_mae", "edge_error")
_ENV = ("env_rmse", "env_relmse", "env_de2000_mean", "env_de2000_p95", "env_flip")
_MIRROR = ("mirror_relmse", "mirror_lit_relmse", "mirror_flip")
_SOFT = ("penumbra_mae", "penumbra_rmse", "umbra_error", "lit_error")
FAMILIES = (
    Family("environment maps", ("env_de2000_mean",), 0.5, 20.0, _ENV, _IMAGE + _ENV + _HARD),
    Family("mirrors", ("mirror_relmse",), 1e-3, 1.0, _MIRROR, _IMAGE + _MIRROR + _HARD),
    Family("soft shadows", ("penumbra_mae",), 0.01, 0.5, _SOFT, _IMAGE + _SOFT + _HARD),
    Family("hard shadows", ("acne_mae", "leak_mae"), 1e-4, 0.3, _HARD, _IMAGE + _HARD),
    Family("shading", ("relmse",), 1e-3, 1.0, _IMAGE, _IMAGE),
)


def scene_family(records: list[dict]) -> Family:
    """The family of a scene's records: the first of FAMILIES one of whose own metrics
    a record has (shading when none)."""
    for fam in FAMILIES[:-1]:
        if any(metric_value(r, m) is not None for r in records for m in fam.own):
            return fam
    return FAMILIES[-1]


def key_error(record: dict, fam: Family) -> float | None:
    """The family's key error of a record: its key metrics summed (None if one is missing)."""
    values = [metric_value(record, m) for m in fam.key]
    return None if any(x is None for x in values) else float(sum(values))


def colour(value: float | None, fam: Family) -> str:
    """A cell's background: green at or below the family's `lo`, through yellow, to red at
    `hi` and above, on a log scale; grey without a value."""
    if value is None:
        return "#eeeeee"
    t = 0.0 if value <= fam.lo else 1.0 if value >= fam.hi else \
        math.log(value / fam.lo) / math.log(fam.hi / fam.lo)
    # green (120°) → red (0°), light enough for black text
    return f"hsl({round(120 * (1 - t))}, 65%, 78%)"


def scale_text() -> str:
    """The stated colour scales, one per family."""
    return "; ".join(f"{f.name}: {f.key_label} from {f.lo:g} (green) to {f.hi:g} (red), log scale" for f in FAMILIES)


def _is_variant(r: dict) -> bool:
    return bool(r.get("scene_params"))


def overview(records: list[dict], anchors: list[str], skipped: list[dict], scene_slug: dict,
             split: str = "+") -> dict:
    """The template's overview: {scenes: [{name, slug, family, key}], blocks: [{title, rows:
    [{technique, cells: [{text, lines, colour, href, title, skipped}]}]}], scale, nowhere:
    the techniques that apply to none of the scenes (no row)}. The techniques' rows come
    in two blocks: single techniques, then compositions ("mirror+shadow_volume")."""
    scenes: list[str] = []
    for r in records:
        if not _is_variant(r) and str(r.get("scene")) not in scenes:
            scenes.append(str(r.get("scene")))
    by_scene = {s: [r for r in records if str(r.get("scene")) == s] for s in scenes}
    families = {s: scene_family(rs) for s, rs in by_scene.items()}
    first: dict = {}
    for r, a in zip(records, anchors):
        if not _is_variant(r):
            first.setdefault((str(r.get("scene")), str(r.get("technique"))), (r, a))
    reasons = {(str(k.get("scene")), str(k.get("technique"))): str(k.get("skipped", "")) for k in skipped
               if not k.get("scene_params")}
    techniques = list(dict.fromkeys([t for _, t in first] + [t for _, t in reasons]))
    ran = {t for _, t in first}
    blocks = []
    for title, names in (("techniques", [t for t in techniques if split not in t and t in ran]),
                         ("compositions (reflection + shadow)", [t for t in techniques if split in t and t in ran])):
        rows = [{"technique": t, "cells": [_cell(first.get((s, t)), reasons.get((s, t)), families[s], s)
                                           for s in scenes]} for t in names]
        if rows:
            blocks.append({"title": title, "rows": rows})
    return {"scenes": [{"name": s, "slug": scene_slug.get(s, ""), "family": families[s].name,
                        "key": families[s].key_label} for s in scenes],
            "blocks": blocks, "scale": scale_text(), "nowhere": [t for t in techniques if t not in ran]}


def _cell(found, reason: str | None, fam: Family, scene: str) -> dict:
    if found is None:
        return {"text": "skip" if reason else "", "lines": [], "colour": "#f7f7f7", "href": None,
                "title": f"{scene}: skipped — {reason}" if reason else "", "skipped": bool(reason)}
    record, anchor = found
    key = key_error(record, fam)
    rel = metric_value(record, "relmse")
    ms = time_ms(record)
    title = (f"{scene} · {record.get('technique')}: {fam.key_label} = {format_number(key)}, relMSE = "
             f"{format_number(rel)}, {format_number(ms)} ms")
    lines = ([] if fam.key == ("relmse",) else [f"rel {compact(rel)}"]) + [_ms(ms)]
    return {"text": compact(key), "lines": lines, "colour": colour(key, fam), "href": anchor, "title": title,
            "skipped": False}


def compact(v) -> str:
    """A number in at most about 7 characters: 3 significant digits, a short exponent
    outside [0.01, 1000) ("4.42e-4"); "—" for none."""
    if v is None:
        return DASH
    if v == 0 or 0.01 <= abs(v) < 1000:
        return f"{v:.3g}"
    mantissa, exponent = f"{v:.2e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _ms(ms: float | None) -> str:
    if ms is None:
        return DASH
    return f"{ms:.0f} ms" if ms >= 10 else f"{ms:.1f} ms"


def family_tables(records: list[dict], row) -> list[dict]:
    """The records tables by family: [{name, key, metrics (its columns that some record
    has), rows}] in FAMILIES order, a scene's records in its family's table (its
    variants with it); row(i, metrics) makes record i's row of those columns."""
    bases: dict = {}
    for r in records:
        bases.setdefault(str(r.get("scene_base") or r.get("scene")), []).append(r)
    fam_of = {s: scene_family(rs) for s, rs in bases.items()}
    out = []
    for fam in FAMILIES:
        idx = [i for i, r in enumerate(records) if fam_of[str(r.get("scene_base") or r.get("scene"))] is fam]
        if not idx:
            continue
        metrics = [m for m in fam.columns if any(metric_value(records[i], m) is not None for i in idx)]
        out.append({"name": fam.name, "key": fam.key_label, "metrics": metrics, "rows": [row(i, metrics) for i in idx]})
    return out
