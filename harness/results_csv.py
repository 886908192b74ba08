"""A run's records as a table: results.csv beside results.json, one row per record,
readable with pandas or a spreadsheet (and by `penumbra check` and `penumbra diff`).

Columns, in this order (a column appears when some record has a value for it):

    scene, scene_base, technique, shading    identity (scene_base: a scene variant's file scene)
    param.NAME                               every technique parameter the records carry
    scene_param.PATH                         a scene variant's scene parameters (docs/scenes.md)
    metric.NAME                              every metric (docs/metrics.md)
    within_noise.NAME                        true where the value is within 2× the reference's noise floor
    noise_floor.NAME                         that noise floor (relMSE's; the area oracle's σ)
    relmse_by_object.OBJECT                  each object's relMSE
    time_s.PASS                              seconds per pass, `total` first
    work.COUNTER                             the machine-independent work counters (docs/work.md)
    reference.FIELD                          key, variant, spp, seeds, seed, noise_floor, cached
    degenerate                               why a comparison is degenerate, if it is

Cells: numbers as Python writes them (full precision), true / false, lists (vectors)
as JSON, text as it is; an empty cell is a value the record does not have, and `null`
a metric it has without a value (not finite, or not computed).
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

IDENTITY = ("scene", "scene_base", "technique", "shading")
REFERENCE_FIELDS = ("key", "variant", "spp", "seeds", "seed", "noise_floor", "cached")

#: Column groups: (prefix, the record's field holding a {name: value} table).
GROUPS = (("param.", "params"), ("scene_param.", "scene_params"), ("metric.", "metrics"),
          ("within_noise.", None), ("noise_floor.", "noise_floors"), ("relmse_by_object.", "relmse_by_object"),
          ("time_s.", "time_s"), ("work.", "work"))


def _table(record: dict, prefix: str, field: str | None) -> dict:
    if prefix == "within_noise.":
        return dict((record.get("metrics") or {}).get("within_noise") or {})
    table = record.get(field) or {}
    if field == "metrics":
        return {k: x for k, x in table.items() if k != "within_noise"}
    return dict(table) if isinstance(table, dict) else {}


def columns(records: list[dict]) -> list[str]:
    """The table's columns for `records` (first seen order within a group; time_s.total
    first among the times)."""
    out = [c for c in IDENTITY if any(r.get(c) is not None for r in records)]
    for prefix, field in GROUPS:
        names = list(dict.fromkeys(k for r in records for k in _table(r, prefix, field)))
        if prefix == "time_s." and "total" in names:
            names = ["total"] + [n for n in names if n != "total"]
        out += [prefix + n for n in names]
    out += [f"reference.{k}" for k in REFERENCE_FIELDS if any(k in (r.get("reference") or {}) for r in records)]
    return out + (["degenerate"] if any(r.get("degenerate") for r in records) else [])


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value)
    return str(value)


def row(record: dict, cols: list[str]) -> list[str]:
    """One record's cells in `cols` order."""
    tables = {prefix: _table(record, prefix, field) for prefix, field in GROUPS}
    cells = []
    for c in cols:
        if c in IDENTITY or c == "degenerate":
            cells.append(_cell(record.get(c)))
        elif c.startswith("reference."):
            cells.append(_cell((record.get("reference") or {}).get(c.removeprefix("reference."))))
        else:
            prefix, name = c[:c.index(".") + 1], c[c.index(".") + 1:]
            have = tables[prefix]
            # a metric the record has but could not compute is "null"; one it does not have, empty
            cells.append("null" if prefix == "metric." and name in have and have[name] is None
                         else _cell(have.get(name)))
    return cells


def csv_text(records: list[dict]) -> str:
    """results.csv's text for `records`."""
    cols = columns(records)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(cols)
    for r in records:
        writer.writerow(row(r, cols))
    return buf.getvalue()


# --- reading back ------------------------------------------------------------------------


def _value(text: str):
    """A cell back as a value: "" and "null" → None, numbers, true/false, JSON lists;
    else text."""
    if text in ("", "null"):
        return None
    if text in ("true", "false"):
        return text == "true"
    if text[0] in "-0123456789[{" or text in ("inf", "nan"):
        try:
            return json.loads(text)
        except ValueError:
            pass
    return text


def read_records(text: str) -> list[dict]:
    """The records of a results.csv: identity, params, scene_params, metrics (with
    within_noise), relmse_by_object, time_s, work, reference and degenerate rebuilt
    from the columns (empty cells left out; a metric's empty cell is None, as in
    results.json). ValueError naming the line for a malformed table."""
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise ValueError("empty file: no header row") from None
    for name in ("scene", "technique"):
        if name not in header:
            raise ValueError(f"the header has no '{name}' column")
    out = []
    for n, cells in enumerate(reader, start=2):
        if len(cells) != len(header):
            raise ValueError(f"line {n}: {len(cells)} cells, the header has {len(header)}")
        out.append(_record(dict(zip(header, cells))))
    return out


def _record(cells: dict) -> dict:
    rec: dict = {}
    for name in IDENTITY:
        if cells.get(name):
            rec[name] = cells[name]
    for prefix, field in GROUPS:
        table = {c[len(prefix):]: _value(x) for c, x in cells.items() if c.startswith(prefix)}
        if prefix == "within_noise.":
            rec.setdefault("metrics", {})["within_noise"] = {k: x for k, x in table.items() if x is not None}
        elif prefix == "metric.":  # "null": the record has the metric without a value; empty: it has not
            rec.setdefault("metrics", {}).update({k: _value(cells[prefix + k]) for k in table
                                                  if cells[prefix + k] != ""})
        else:
            table = {k: x for k, x in table.items() if x is not None}
            if table or field in ("params", "time_s"):
                rec[field] = table
    ref = {c.removeprefix("reference."): _value(x) for c, x in cells.items() if c.startswith("reference.") and x}
    if ref:
        rec["reference"] = ref
    if cells.get("degenerate"):
        rec["degenerate"] = cells["degenerate"]
    return rec


def is_csv(path) -> bool:
    return Path(path).suffix.lower() == ".csv"


__all__ = ["columns", "csv_text", "is_csv", "read_records", "row"]
