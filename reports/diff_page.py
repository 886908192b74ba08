"""The page of `penumbra diff --out DIR`: DIR/index.html, the records that changed
beyond the reference noise between two runs — each metric's old and new value and the
change, and the pictures side by side (old | new | reference) where both runs kept them.
Self-contained (the pictures are beside it under images/), no scripts."""
from __future__ import annotations

from pathlib import Path

from jinja2 import Environment, PackageLoader, select_autoescape

from .files import write_atomic
from .records import format_number

_ENV = Environment(loader=PackageLoader("reports", "templates"), autoescape=select_autoescape(default=True),
                   trim_blocks=True, lstrip_blocks=True)


def write_diff_page(out_dir, entries: list[dict], new: list[str], removed: list[str], matched: int) -> Path:
    """entries: per changed record {label, worse, time_ms: (old, new), pictures: {old,
    new, reference: relative paths, any missing}, metrics: [{metric, old, new, change,
    tolerance, basis, worse}]}; new / removed: labels of records one run lacks."""
    rows = [{**e, "metrics": [{**m, **{k: format_number(m.get(k)) for k in ("old", "new", "change", "tolerance")}}
                              for m in e["metrics"]],
             "time": " → ".join(format_number(t) for t in e["time_ms"])} for e in entries]
    html = _ENV.get_template("diff.html.j2").render(
        entries=rows, new=new, removed=removed, matched=matched, worse=sum(e["worse"] for e in entries))
    return write_atomic(Path(out_dir) / "index.html", lambda tmp: tmp.write_text(html, encoding="utf-8"))
