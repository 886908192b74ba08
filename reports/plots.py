"""Plots as inline SVG strings (matplotlib, no pyplot, no external references).

The SVG text has no XML prolog, no metadata and no namespace URLs, so it can be
pasted into HTML5 as is (the HTML parser knows <svg> and xlink:href).
"""
from __future__ import annotations

import io
import math
import re

from .pareto import pareto_front
from .records import TIME_MS, metric_value, params_text, time_ms

_SVG_RC = {"svg.fonttype": "none", "svg.hashsalt": "penumbra", "font.size": 9,
           "axes.titlesize": 10, "axes.labelsize": 9, "legend.fontsize": 8}


def _figure(width_in: float, height_in: float, ncols: int = 1):
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, list(axes)


def svg_text(fig) -> str:
    """A matplotlib Figure → SVG text ready for inline HTML."""
    import matplotlib
    from matplotlib.backends.backend_svg import FigureCanvasSVG
    buf = io.StringIO()
    with matplotlib.rc_context(_SVG_RC):
        FigureCanvasSVG(fig)
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None, "Format": None, "Type": None})
    text = buf.getvalue()
    text = text[text.index("<svg"):]
    text = re.sub(r"<metadata>.*?</metadata>\s*", "", text, flags=re.S)
    text = re.sub(r'\s+xmlns(:\w+)?="[^"]*"', "", text)
    return text.strip()


def _label(name: str) -> str:
    return "time (ms)" if name == TIME_MS else name


def _log_ok(values) -> bool:
    v = [x for x in values if x is not None]
    return bool(v) and min(v) > 0 and max(v) / min(v) > 20


def error_vs_time(records, metric: str = "relmse", title: str | None = None,
                  label=None) -> str | None:
    """Error (`metric`) against time_s.total (ms), one marker per record, coloured by
    technique; the Pareto front (lower time and lower error dominate) is drawn as a
    step line and its points ringed. Returns SVG text, or None when no record has
    both numbers. `label(record) -> str` names each point (default: technique)."""
    label = label or (lambda r: str(r.get("technique", "?")))
    pts = [(time_ms(r), metric_value(r, metric)) for r in records]
    usable = [i for i, (t, e) in enumerate(pts) if t is not None and e is not None]
    if not usable:
        return None
    front = pareto_front(pts)
    fig, (ax,) = _figure(6.0, 3.6)
    groups: dict[str, list[int]] = {}
    for i in usable:
        groups.setdefault(label(records[i]), []).append(i)
    for name, idx in groups.items():
        ax.scatter([pts[i][0] for i in idx], [pts[i][1] for i in idx], s=28, label=name, zorder=3)
    if front:
        fx = [pts[i][0] for i in front]
        fy = [pts[i][1] for i in front]
        ax.step(fx, fy, where="post", color="0.3", lw=1.0, ls="--", zorder=2, label="Pareto front")
        ax.scatter(fx, fy, s=90, facecolors="none", edgecolors="k", lw=1.0, zorder=4)
    if _log_ok([pts[i][1] for i in usable]):
        ax.set_yscale("log")
    if _log_ok([pts[i][0] for i in usable]):
        ax.set_xscale("log")
    ax.set_xlabel("time (ms)")
    ax.set_ylabel(metric)
    ax.set_title(title or f"{metric} vs time")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", frameon=False)
    return svg_text(fig)


def _numeric(v) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def sweep_groups(records, x_param: str) -> dict[str, list[dict]]:
    """Records that have `x_param`, grouped by technique plus their other params
    (e.g. "cubemap (shading=…)"), each group sorted by the x value."""
    groups: dict[str, list[dict]] = {}
    for r in records:
        params = r.get("params") or {}
        if x_param not in params:
            continue
        rest = params_text(params, skip=(x_param,))
        name = str(r.get("technique", "?")) + (f" ({rest})" if rest else "")
        groups.setdefault(name, []).append(r)
    for rs in groups.values():
        rs.sort(key=lambda r: (_numeric(r["params"][x_param]) is None,
                               _numeric(r["params"][x_param]) or 0.0, str(r["params"][x_param])))
    return groups


def plot_sweep(records, x_param: str, metrics, title: str | None = None) -> str | None:
    """One panel per metric (TIME_MS = "time_ms" for time_s.total in ms), x = the
    value of params[x_param], one line per technique (plus its other params).
    Non-numeric x values are placed in first-seen order as categories. Returns SVG
    text, or None when no record has the parameter."""
    metrics = [metrics] if isinstance(metrics, str) else list(metrics)
    groups = sweep_groups(records, x_param)
    if not groups or not metrics:
        return None
    xs_all = [r["params"][x_param] for rs in groups.values() for r in rs]
    numeric = all(_numeric(x) is not None for x in xs_all)
    cats: list[str] = []
    if not numeric:
        for x in xs_all:
            if str(x) not in cats:
                cats.append(str(x))

    def xpos(v):
        return _numeric(v) if numeric else float(cats.index(str(v)))

    fig, axes = _figure(min(3.4 * len(metrics), 12.0), 3.2, ncols=len(metrics))
    for ax, metric in zip(axes, metrics):
        ys_all = []
        for name, rs in groups.items():
            xy = [(xpos(r["params"][x_param]), metric_value(r, metric)) for r in rs]
            xy = [(x, y) for x, y in xy if y is not None]
            if not xy:
                continue
            ys_all += [y for _, y in xy]
            ax.plot([x for x, _ in xy], [y for _, y in xy], marker="o", ms=4, lw=1.2, label=name)
        if numeric and _log_ok([_numeric(x) for x in xs_all]):
            ax.set_xscale("log")
        if _log_ok(ys_all):
            ax.set_yscale("log")
        if not numeric:
            ax.set_xticks(range(len(cats)), cats)
        ax.set_xlabel(x_param)
        ax.set_ylabel(_label(metric))
        ax.set_title(_label(metric))
        ax.grid(True, alpha=0.3)
        if not ys_all:
            ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
    handles, labels = axes[0].get_legend_handles_labels()
    for ax in axes[1:]:
        if handles:
            break
        handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 3), frameon=False)
    if title:
        fig.suptitle(title)
    return svg_text(fig)


def varying_params(records) -> list[str]:
    """Param names that take at least two different numeric values among records of
    one technique (candidates for sweep plots), sorted."""
    out = set()
    by_tech: dict[str, list[dict]] = {}
    for r in records:
        by_tech.setdefault(str(r.get("technique")), []).append(r)
    for rs in by_tech.values():
        names = {k for r in rs for k in (r.get("params") or {})}
        for k in names:
            vals = {_numeric((r.get("params") or {}).get(k)) for r in rs}
            vals.discard(None)
            if len(vals) >= 2:
                out.add(k)
    return sorted(out)


__all__ = ["error_vs_time", "plot_sweep", "sweep_groups", "svg_text", "varying_params"]
