"""Plots as inline SVG strings (matplotlib, no pyplot, no external references).

The SVG text has no XML prolog, no metadata and no namespace URLs, so it can be
pasted into HTML5 as is (the HTML parser knows <svg> and xlink:href).
"""
from __future__ import annotations

import io
import math
import re
import textwrap
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .pareto import pareto_front
from .records import (BYTES_PER_TEXEL, TIME_MS, cost_label, cost_value, finite_number, metric_value, params_text,
                      record_params)

_SVG_RC = {"svg.fonttype": "none", "svg.hashsalt": "penumbra", "font.size": 9,
           "axes.titlesize": 10, "axes.labelsize": 9, "legend.fontsize": 8}
SUPTITLE_PT = 10.8  # a figure's title: matplotlib's "large" at font.size 9


def _figure(width_in: float, height_in: float, ncols: int = 1):
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, list(axes)


def _text_width_in(texts) -> float:
    """The widest of matplotlib Text artists, in inches, from the font's metrics
    (matplotlib's TextToPath: no draw, no renderer)."""
    from matplotlib.textpath import text_to_path

    return max((text_to_path.get_text_width_height_descent(t.get_text(), t.get_fontproperties(), ismath=False)[0]
                for t in texts if t.get_text()), default=0.0) / 72.0


def _tick_texts_width_in(axis) -> float:
    """Width (inches) of the widest major tick label `axis` will draw at its current
    limits and scale."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.text import Text

    lo, hi = sorted(axis.get_view_interval())
    values = [v for v in axis.get_major_locator()() if lo <= v <= hi]
    size = axis.get_major_ticks()[0].label1.get_fontsize() if values else 9
    labels = axis.get_major_formatter().format_ticks(values)
    return _text_width_in([Text(text=s, fontproperties=FontProperties(size=size)) for s in labels])


def _place_beside_legend(fig, ax, legend, cols: int, axes_w: float, axes_h: float) -> None:
    """Size `fig` around one axes of axes_w × axes_h inches with `legend` (`cols`
    columns) outside on its right: margins from the measured widths of the tick labels and legend entries, so
    that nothing is cut off and the figure is drawn once (constrained layout measures
    by drawing the whole figure first, which took half of a plot's time)."""
    fs = legend.get_texts()[0].get_fontsize() / 72.0 if legend.get_texts() else 0.11
    # matplotlib.legend.Legend's geometry, in font-size units: border and handle pads,
    # handle length, column spacing (rcParams legend.*: 0.4, 0.8, 2.0, 2.0)
    # (labelspacing 0.5); text widths × 1.15: the SVG's text is set in the browser's
    # sans-serif, which may run wider than the DejaVu Sans it was measured in
    per_col = 1.15 * _text_width_in(legend.get_texts()) + fs * (legend.handlelength + legend.handletextpad)
    legend_w = cols * per_col + (cols - 1) * fs * legend.columnspacing + 2 * fs * legend.borderpad
    rows = math.ceil(len(legend.get_texts()) / cols)
    axes_h = max(axes_h, fs * (rows * (1 + legend.labelspacing) + 2 * legend.borderpad))
    left = 0.35 + 1.15 * _tick_texts_width_in(ax.yaxis) + 0.1
    right = 0.12 + legend_w + 0.1
    bottom, top = 0.55, 0.35
    width, height = left + axes_w + right, bottom + axes_h + top
    fig.set_size_inches(width, height)
    ax.set_position([left / width, bottom / height, axes_w / width, axes_h / height])
    legend.set_bbox_to_anchor((1.0 + 0.12 / axes_w, 1.0), transform=ax.transAxes)


def _place_row(fig, axes, axes_w: float, axes_h: float, suptitle: bool) -> None:
    """Size `fig` around a row of axes, each axes_w × axes_h inches, with margins from
    the measured widths of each one's y tick labels and its title's lines (the
    measured layout of _place_beside_legend; axes turned off take their slot)."""
    lefts = [0.12 + ((0.3 + 1.15 * _tick_texts_width_in(ax.yaxis)) if ax.axison else 0.0) + 0.08 for ax in axes]
    lines = max((ax.get_title().count("\n") + 1 for ax in axes if ax.get_title()), default=0)
    width = sum(lefts) + axes_w * len(axes) + 0.15
    heading = ""
    if suptitle:  # wrapped to the figure's width (a one-panel row would clip a long one at both ends)
        heading = textwrap.fill(fig.get_suptitle(), max(24, int(width * 72 / (0.56 * SUPTITLE_PT))))
    top = 0.15 + 0.2 * lines + (0.35 + 0.22 * heading.count("\n") if suptitle else 0.0)
    below = max((_legend_rows_below(ax) for ax in axes), default=0)
    bottom = 0.55 + (0.1 + _LEGEND_ROW_IN * below if below else 0.0)
    height = bottom + axes_h + top
    fig.set_size_inches(width, height)
    x = 0.0
    for ax, left in zip(axes, lefts):
        x += left
        ax.set_position([x / width, bottom / height, axes_w / width, axes_h / height])
        x += axes_w
    if suptitle:
        fig.suptitle(heading, y=1.0 - 0.12 / height, va="top", fontsize=SUPTITLE_PT)


def _plain_log_labels(fig) -> None:
    """Log and symlog axes labelled as plain numbers (1e-14, 0.01, 100) instead of
    mathtext powers: the same ticks, without matplotlib's mathtext parser, which took
    most of a report's plotting time on axes spanning many decades."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() in ("log", "symlog"):
                axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
                axis.set_minor_formatter(NullFormatter())


def svg_text(fig) -> str:
    """A matplotlib Figure → SVG text ready for inline HTML."""
    import matplotlib
    from matplotlib.backends.backend_svg import FigureCanvasSVG
    _plain_log_labels(fig)
    buf = io.StringIO()
    # the SVG's ids hash repr()s of numpy scalars, which numpy's print options change
    # (colour-science sets legacy=1.13 on import): pinned, the text is the same in every
    # process, whatever it imported (the report's plots are drawn in several)
    with matplotlib.rc_context(_SVG_RC), np.printoptions(legacy=False):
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


def cost_front(records, metric: str = "relmse", cost: str = TIME_MS) -> list[int]:
    """Indices of the records on the Pareto front of (`cost`, `metric`) — lower is
    better on both — ordered by increasing cost; records without either are never on it.
    `cost` as in error_vs_cost."""
    return pareto_front([(cost_value(r, cost), metric_value(r, metric)) for r in records])


def _svg_rc(plot):
    """Run a plot function under the report's rcParams, so that its artists get the
    report's font sizes when they are made (and the layout measures those)."""
    import functools

    @functools.wraps(plot)
    def wrapper(*args, **kwargs):
        import matplotlib
        with matplotlib.rc_context(_SVG_RC):
            return plot(*args, **kwargs)
    return wrapper


@_svg_rc
def error_vs_cost(records, metric: str = "relmse", cost: str = TIME_MS, title: str | None = None,
                  label=None, annotate=None) -> str | None:
    """Error (`metric`) against a cost, one marker per record, coloured by technique; the
    Pareto front (lower cost and lower error dominate) is drawn as a step line and its
    points ringed. `cost`: TIME_MS (time_s.total in ms) or a work counter of the
    records' `work` ("fragments_shaded", "texture_taps", …; records without it are
    left out). The x axis is logarithmic where the costs span more than 20×. Returns
    SVG text, or None when no record has both numbers. `label(record) -> str` names
    each point (default: technique); `annotate(record) -> str` (optional) writes a
    note next to each front point (e.g. the params of a sweep record)."""
    label = label or (lambda r: str(r.get("technique", "?")))
    pts = [(cost_value(r, cost), metric_value(r, metric)) for r in records]
    usable = [i for i, (c, e) in enumerate(pts) if c is not None and e is not None]
    if not usable:
        return None
    front = cost_front(records, metric, cost)
    # colours and markers follow the labels of every record with an error, so that the
    # plots of one metric against different costs colour a technique alike even where
    # some records lack a cost
    order = list(dict.fromkeys(label(r) for r, (_, e) in zip(records, pts) if e is not None))
    groups: dict[str, list[int]] = {}
    for i in usable:
        groups.setdefault(label(records[i]), []).append(i)
    # the legend beside the axes: one column up to 14 entries, more columns (and a taller
    # figure) beyond, so that a scene with many techniques keeps its plot and every entry
    entries = len(groups) + bool(front)
    columns = 1 if entries <= 14 else 2
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.add_subplot()
    for name in order:
        if name not in groups:
            continue
        idx, k = groups[name], order.index(name)
        ax.scatter([pts[i][0] for i in idx], [pts[i][1] for i in idx], s=28, label=name, zorder=3,
                   marker="os^Dv<>p"[(k // 10) % 8], color=f"C{k % 10}")
    if front:
        fx = [pts[i][0] for i in front]
        fy = [pts[i][1] for i in front]
        ax.step(fx, fy, where="post", color="0.3", lw=1.0, ls="--", zorder=2, label="Pareto front")
        ax.scatter(fx, fy, s=90, facecolors="none", edgecolors="k", lw=1.0, zorder=4)
        for i in front if annotate else ():
            note = annotate(records[i])
            if note:
                ax.annotate(note, pts[i], xytext=(5, 4), textcoords="offset points", fontsize=7, color="0.25")
    if _log_ok([pts[i][1] for i in usable]):
        ax.set_yscale("log")
    if _log_ok([pts[i][0] for i in usable]):
        ax.set_xscale("log")
    elif cost != TIME_MS and min(pts[i][0] for i in usable) >= 0:
        # counts on a linear axis start at 0: records that did the same work (every
        # deferred technique shades each visible pixel once) line up visibly at one count
        ax.set_xlim(left=0, right=max(pts[i][0] for i in usable) * 1.08 or 1.0)
    ax.set_xlabel(cost_label(cost))
    ax.set_ylabel(metric)
    ax.set_title(title or f"{metric} vs {cost_label(cost).removesuffix(' (ms)')}")
    ax.grid(True, alpha=0.3)
    _plain_log_labels(fig)
    legend = ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, ncols=columns)
    _place_beside_legend(fig, ax, legend, columns, 4.6, 2.7)
    return svg_text(fig)


def error_vs_time(records, metric: str = "relmse", title: str | None = None,
                  label=None, annotate=None) -> str | None:
    """error_vs_cost against time_s.total in ms."""
    return error_vs_cost(records, metric, TIME_MS, title=title, label=label, annotate=annotate)


def sweep_groups(records, x_param: str) -> dict[str, list[dict]]:
    """Records that have `x_param`, grouped by technique plus their other params
    (e.g. "cubemap (shading=…)"), each group sorted by the x value."""
    groups: dict[str, list[dict]] = {}
    for r in records:
        params = record_params(r)
        if x_param not in params:
            continue
        rest = params_text(params, skip=(x_param,))
        name = str(r.get("technique", "?")) + (f" ({rest})" if rest else "")
        groups.setdefault(name, []).append(r)
    for rs in groups.values():
        rs.sort(key=lambda r: (finite_number(record_params(r)[x_param]) is None,
                               finite_number(record_params(r)[x_param]) or 0.0, str(record_params(r)[x_param])))
    return groups


@_svg_rc
def plot_sweep(records, x_param: str, metrics, title: str | None = None) -> str | None:
    """One panel per metric (TIME_MS = "time_ms" for time_s.total in ms), x = the
    value of params[x_param], one line per technique (plus its other params).
    Non-numeric x values are placed in first-seen order as categories. Returns SVG
    text, or None when no record has the parameter."""
    metrics = [metrics] if isinstance(metrics, str) else list(metrics)
    groups = sweep_groups(records, x_param)
    if not groups or not metrics:
        return None
    xs_all = [record_params(r)[x_param] for rs in groups.values() for r in rs]
    numeric = all(finite_number(x) is not None for x in xs_all)
    cats: list[str] = []
    if not numeric:
        for x in xs_all:
            if str(x) not in cats:
                cats.append(str(x))

    def xpos(v):
        return finite_number(v) if numeric else float(cats.index(str(v)))

    fig, axes = _figure(min(3.4 * len(metrics), 12.0), 3.2, ncols=len(metrics))
    for ax, metric in zip(axes, metrics):
        ys_all = []
        for name, rs in groups.items():
            xy = [(xpos(record_params(r)[x_param]), metric_value(r, metric)) for r in rs]
            xy = [(x, y) for x, y in xy if y is not None]
            if not xy:
                continue
            ys_all += [y for _, y in xy]
            ax.plot([x for x, _ in xy], [y for _, y in xy], marker="o", ms=4, lw=1.2, label=name)
        if numeric and _log_ok([finite_number(x) for x in xs_all]):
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
            vals = {finite_number((r.get("params") or {}).get(k)) for r in rs}
            vals.discard(None)
            if len(vals) >= 2:
                out.add(k)
    return sorted(out)


# ----------------------------------------------------------------------------- studies


@dataclass(frozen=True)
class Panel:
    """One axes of a study figure: `metrics` (TIME_MS for time) against params[x_param],
    a line per series. x_param may name alternatives, "pcf|blur": a record's x is the
    first of them it has (techniques that call one filter width differently share the
    axis). With `cost` (TIME_MS, BYTES_PER_TEXEL or a work counter) the x is that cost of
    each record instead, drawn as markers, the series still grouped by x_param. x_param
    may be a scene parameter's key path (records.record_params); `x_of` maps its value
    to the x drawn (e.g. a light's direction vector to its angle from the normal)."""
    x_param: str
    metrics: tuple[str, ...]
    title: str
    xlabel: str
    ylabel: str
    cost: str | None = None
    x_of: Callable[[Any], float] | None = None


@dataclass(frozen=True)
class Study:
    """A named figure per scene: `panels` over the records of `techniques`. A panel
    is drawn only where some series has >= `min_points` points (records with a value) of
    one of its metrics (and its series come from at least `min_techniques` techniques: a
    comparison study is left out where one technique alone was swept); the figure only
    where some panel is drawn. min_points 1 (for cost panels) keeps a technique run at
    one setting as a single marker beside the sweeps. `note` is shown under the figure."""
    key: str
    title: str
    techniques: tuple[str, ...]
    panels: tuple[Panel, ...]
    note: str = ""
    min_techniques: int = 1
    min_points: int = 2


@dataclass(frozen=True)
class Series:
    """Records of one technique and shading whose params differ only in `x_param`,
    one record per x value, sorted by x. `fixed`: the other params (all of them)."""
    technique: str
    shading: str
    x_param: str
    fixed: dict
    records: tuple
    x_of: Callable[[Any], float] | None = None

    @property
    def xs(self) -> list[float]:
        return [x_number(record_params(r)[self.x_param], self.x_of) for r in self.records]


def x_number(value, x_of=None) -> float | None:
    """A record's x: `value` (through `x_of`, where given) as a finite number, or None."""
    if x_of is not None and value is not None:
        try:
            value = x_of(value)
        except (TypeError, ValueError, ZeroDivisionError):
            return None
    return finite_number(value)


def _x_name(params: dict, x_param: str, x_of=None) -> str | None:
    """The first of x_param's alternatives ("pcf|blur") that params has as a number."""
    return next((n for n in x_param.split("|") if x_number(params.get(n), x_of) is not None), None)


def study_series(records, techniques, x_param: str, min_points: int = 2, x_of=None) -> list[Series]:
    """The sweeps over `x_param` (or the first of its alternatives "a|b" a record has)
    among records of `techniques`: records are grouped by technique, shading and every
    other param (so a bias sweep at slope_bias=1 and one at slope_bias=0 are two
    series); a series keeps the first record per x value and needs >= min_points
    numeric x values. Order: first seen."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        params = record_params(r)
        name = _x_name(params, x_param, x_of)
        if r.get("technique") not in techniques or name is None:
            continue
        key = (str(r["technique"]), str(r.get("shading") or ""), name, params_text(params, skip=(name,)))
        rs = groups.setdefault(key, [])
        x = x_number(params[name], x_of)
        if all(x_number(record_params(q)[name], x_of) != x for q in rs):
            rs.append(r)
    out = []
    for (tech, shading, name, _), rs in groups.items():
        if len(rs) < min_points:
            continue
        rs.sort(key=lambda r: x_number(record_params(r)[name], x_of))
        fixed = {k: v for k, v in record_params(rs[0]).items() if k != name}
        out.append(Series(tech, shading, name, fixed, tuple(rs), x_of))
    return out


def _panel_points(panel: Panel, s: Series, metric: str) -> list[tuple[float, float]]:
    """(x, y) of a series in a panel: x its param (or the panel's cost), y the metric."""
    xs = [cost_value(r, panel.cost) for r in s.records] if panel.cost else s.xs
    xy = [(x, metric_value(r, metric)) for x, r in zip(xs, s.records)]
    return [(x, y) for x, y in xy if x is not None and y is not None]


def series_labels(series: list[Series]) -> list[str]:
    """Legend names: the technique, plus the fixed params (and shading) that differ
    between series of that technique."""
    labels = []
    for s in series:
        peers = [q for q in series if q.technique == s.technique]
        keys = sorted({k for q in peers for k in q.fixed})
        diff = [k for k in keys if len({repr(q.fixed.get(k)) for q in peers}) > 1]
        extra = params_text({k: s.fixed.get(k) for k in diff})
        if len({q.shading for q in peers}) > 1:
            extra = ", ".join(x for x in (extra, s.shading) if x)
        labels.append(s.technique + (f" ({extra})" if extra else ""))
    return labels


def _powers_of_two(xs) -> bool:
    return all(x > 0 and float(x).is_integer() and (int(x) & (int(x) - 1)) == 0 for x in xs)


def set_x_scale(ax, xs) -> str:
    """log (base 2 for powers of two) when positive values span > 20× (powers of two:
    >= 4×); symlog with the
    linear range up to the smallest positive value when 0 is one of the values and the
    positive ones span >= 10×; else linear. Returns the scale's name."""
    xs = [x for x in xs if x is not None]
    pos = [x for x in xs if x > 0]
    if pos and min(xs) >= 0 and 0 in xs and max(pos) / min(pos) >= 10:
        ax.set_xscale("symlog", linthresh=min(pos), linscale=0.5)
        return "symlog"
    if pos and len(pos) == len(xs) and (max(pos) / min(pos) > 20
                                        or (_powers_of_two(xs) and max(pos) / min(pos) >= 4)):
        ax.set_xscale("log", base=2 if _powers_of_two(xs) else 10)
        return "log"
    return "linear"


def _draw_panel(ax, panel: Panel, series: list[Series]) -> bool:
    """One study panel: a line per series and metric. A metric that is 0 at every point
    of every series gets no lines (they would stack on the axis and crowd the legend):
    the title names it once, "0 throughout"."""
    labels = series_labels(series)
    xs_all, ys_all, missing, zero = [], [], [], []
    for metric_i, metric in enumerate(panel.metrics):
        points = [_panel_points(panel, s, metric) for s in series]
        if len(panel.metrics) > 1 and any(points) and all(y == 0 for xy in points for _, y in xy):
            zero.append(_label(metric))
            xs_all += [x for xy in points for x, _ in xy]
            ys_all.append(0.0)
            continue
        drawn = False
        for xy, label, k in zip(points, labels, range(len(series))):
            if not xy:
                continue
            drawn = True
            xs_all += [x for x, _ in xy]
            ys_all += [y for _, y in xy]
            name = label if len(panel.metrics) == 1 else f"{label}: {_label(metric)}"
            style = {"ls": "none", "ms": 5, "alpha": 0.8} if panel.cost else \
                {"ls": ("-", "--", ":", "-.")[metric_i % 4], "ms": 4, "lw": 1.2}
            ax.plot([x for x, _ in xy], [y for _, y in xy], marker="osD^v"[metric_i % 5], color=f"C{k % 10}",
                    label=name, **style)
        if not drawn:
            missing.append(_label(metric))
    if len(set(xs_all)) < 2:
        return False
    set_x_scale(ax, xs_all)
    if _log_ok(ys_all):
        ax.set_yscale("log")
    elif ys_all and min(ys_all) >= 0:
        # errors, rates and times are >= 0: only a sliver below 0, so points at 0 stay visible
        lo, hi = ax.get_ylim()
        ax.set_ylim(bottom=max(lo, -0.04 * hi))
    ax.set_xlabel(panel.xlabel)
    ax.set_ylabel(panel.ylabel)
    ax.set_title(panel.title + (f"\n(no value: {', '.join(missing)})" if missing else "")
                 + (f"\n(0 throughout: {', '.join(zero)})" if zero else ""))
    ax.grid(True, alpha=0.3)
    entries = len(ax.get_legend_handles_labels()[0])
    if entries > _LEGEND_INSIDE:  # many lines: the legend goes under the axes (_place_row makes room)
        ax.legend(loc="upper left", bbox_to_anchor=(-0.02, -0.2), frameon=False, fontsize=7, borderaxespad=0)
    elif entries:
        ax.legend(loc="best", frameon=False)
    return True


#: The most legend entries a study panel keeps inside its axes; more go below them.
_LEGEND_INSIDE = 3
#: Height of a legend entry under the axes (7 pt text), inches.
_LEGEND_ROW_IN = 0.135


def _legend_rows_below(ax) -> int:
    legend = ax.get_legend()
    return len(legend.get_texts()) if legend is not None and len(legend.get_texts()) > _LEGEND_INSIDE else 0


def study_panels(records, study: Study) -> list[tuple[Panel, list[Series]]]:
    """The panels of `study` that have something to draw, with their series."""
    out = []
    for panel in study.panels:
        series = study_series(records, study.techniques, panel.x_param, study.min_points, panel.x_of)
        usable = [s for s in series  # enough points of one metric (not one point each of two metrics)
                  if max(len(_panel_points(panel, s, m)) for m in panel.metrics) >= study.min_points]
        if usable and len({s.technique for s in usable}) >= study.min_techniques:
            out.append((panel, usable))
    return out


@_svg_rc
def plot_study(records, study: Study, title: str | None = None) -> str | None:
    """SVG text of `study` over `records` (one panel per drawable Panel, side by side),
    or None when no panel has data."""
    panels = study_panels(records, study)
    if not panels:
        return None
    from matplotlib.figure import Figure

    fig = Figure()
    axes = list(fig.subplots(1, len(panels), squeeze=False)[0])
    drawn = [_draw_panel(ax, panel, series) for ax, (panel, series) in zip(axes, panels)]
    if not any(drawn):
        return None
    for ax, ok in zip(axes, drawn):
        if not ok:
            ax.set_axis_off()
    fig.suptitle(title or study.title)
    _plain_log_labels(fig)
    _place_row(fig, axes, 3.3 if len(panels) > 2 else 3.9, 2.6, suptitle=True)
    return svg_text(fig)


_BIAS_UNITS = {"bias": "window-depth units", "slope_bias": "polygon-offset factor",
               "normal_offset": "shadow-map texels"}
_SHARE = "share of pixels (0–1)"
_SHARE_OR_MEAN = "share of pixels / mean error (0–1)"
_HARD = ("acne_rate", "leak_rate", "acne_mae", "leak_mae")
_HARD_NOTE = ("acne_rate: reference-lit pixels outside the boundary band that the technique darkens (s < 0.5); "
              "acne_mae: their mean darkening 1 − s; leak_rate: reference-shadowed pixels outside the band that "
              "it lights (s ≥ 0.5); leak_mae: their mean s. Pixels where the light's shadow cannot show "
              "(no direct light from it) count for neither.")

_PASSES_LABEL = "samples (multi_light) or layers (planar_layers): shadow passes"
_FILTERED = ("shadow_map", "vsm", "esm", "msm")
_WIDTH = "pcf|blur"
_WIDTH_LABEL = "filter width (texels: pcf kernel, or blur box)"
_FILTERED_NOTE = ("PCF filters the depth compares over a pcf × pcf kernel; vsm, esm and msm blur their moment maps "
                  "with a blur × blur box and read them with one bilinear lookup, so one width is one footprint. "
                  "leak_mae: mean s over reference-shadowed pixels outside the boundary band (light bleeding through "
                  "stacked occluders shows there); acne_mae: mean 1 − s over reference-lit pixels outside it.")

def angle_from_up_deg(direction) -> float:
    """Degrees between the way back to a directional light (−direction) and +y, a
    horizontal floor's normal: 0 overhead, 90 at the horizon."""
    x, y, z = (float(c) for c in direction)
    return math.degrees(math.acos(max(-1.0, min(1.0, -y / math.sqrt(x * x + y * y + z * z)))))


_TESSELLATION = "objects.ball.rings&objects.ball.segments"
_TESSELLATION_LABEL = "rings = segments of the UV sphere"
_SHADING_NOTE = ("forward in each shading mode against the path-traced reference, which shades the same triangles "
                 "with their interpolated vertex normals (the smooth surface's normals at the mesh's points): flat "
                 "shading lights each triangle once with its face normal, Gouraud lights the vertices and "
                 "interpolates the colour, Phong interpolates the normal and lights every pixel. relmse_by_object.ball "
                 "is the relMSE over the ball's pixels (the floor, two triangles, does not change with the ball's "
                 "tessellation); each tessellation is a scene of its own with its own reference. relMSE weighs an "
                 "error by 1 / reference², so a facet that flat shading lights across the dark side of the ball "
                 "weighs heavily. The floor is lit and unshadowed in forward, so the whole image's relMSE also holds "
                 "the ball's missing shadow.")
_LIGHT_SIDE = "lights.panel.u.0&lights.panel.v.2"
_OCCLUDER_HEIGHT = "objects.bunny.translate.1"
_PENUMBRA_NOTE = ("penumbra_mae: mean |shadow − V| over the oracle's penumbra pixels (0.02 < V < 0.98), V the "
                  "area light's visible fraction; each point is a scene of its own, with its own reference and "
                  "oracles. ")

#: The report's studies: shadow-map bias and PCF, soft-shadow samples, env-map resolution,
#: mirror recursion; and the scene studies (scene parameters on x: shading against
#: tessellation, acne against the light's angle, penumbrae against the light's size and
#: the occluder's height).
DEFAULT_STUDIES = (
    Study("shadow_bias", "Shadow-map bias: acne and light leaking", ("shadow_map",),
          tuple(Panel(kind, _HARD, f"vs {kind}", f"{kind} ({unit})", _SHARE_OR_MEAN)
                for kind, unit in _BIAS_UNITS.items()),
          _HARD_NOTE + " Each panel varies one bias kind with every other parameter fixed."),
    Study("shadow_pcf", "Shadow-map PCF: filtered acne and light leaking", ("shadow_map",),
          (Panel("pcf", _HARD, "vs pcf", "pcf (kernel width, texels)", _SHARE_OR_MEAN),
           Panel("pcf", (TIME_MS,), "time", "pcf (kernel width, texels)", "total time (ms)")),
          _HARD_NOTE + " A filtered shadow darkens partially (s between 0 and 1): the rates, which count a "
          "pixel only when s crosses 0.5, miss it; the mean errors see it."),
    Study("filter_width", "Filterable shadow maps: light leaking and acne vs filter width",
          _FILTERED, (Panel(_WIDTH, ("leak_mae",), "leak_mae vs filter width", _WIDTH_LABEL, "mean s (0–1)"),
                      Panel(_WIDTH, ("acne_mae",), "acne_mae vs filter width", _WIDTH_LABEL, "mean 1 − s (0–1)")),
          _FILTERED_NOTE, min_techniques=2),
    Study("filter_cost", "Filterable shadow maps: light leaking vs storage and time",
          _FILTERED, (Panel(_WIDTH, ("leak_mae",), "vs bytes per texel", "stored bytes per shadow-map texel",
                            "leak_mae (0–1)", cost=BYTES_PER_TEXEL),
                      Panel(_WIDTH, ("leak_mae",), "vs time", "total time (ms)", "leak_mae (0–1)", cost=TIME_MS)),
          _FILTERED_NOTE + " One marker per filter width: bytes per texel are the stored map's (PCF: the depth, 4 "
          "bytes as float32; VSM 2 × float32; ESM 1; MSM 4, or 4 × 16 bits quantized).", min_techniques=2),
    Study("cascades", "Cascaded shadow maps: edge error vs cascades at equal texels", ("csm",),
          (Panel("cascades", ("edge_error",), "edge_error", "cascades (view-depth slices; texels shared)",
                 "misclassified share of the boundary band"),
           Panel("cascades", (TIME_MS,), "time", "cascades (view-depth slices; texels shared)", "total time (ms)")),
          "edge_error: the share of pixels within the boundary band of the reference's shadow edges that the "
          "technique classifies wrongly — what a coarser texel widens. Every cascade count spends resolution² "
          "texels (each cascade round(resolution/√cascades) per side); split_lambda 0 is uniform slices, 1 "
          "logarithmic. The error need not fall with every cascade added: the texels are shared, so each added "
          "cascade makes the others coarser, and a slice that still spans a far, wide part of the floor loses."),
    Study("mirror_depth", "Planar mirrors: error vs recursion depth", ("mirror", "mirror+shadow_volume"),
          (Panel("depth", ("mirror_relmse", "mirror_lit_relmse"), "on the mirrors", "depth (recursion levels)",
                 "relMSE"),
           Panel("depth", ("relmse",), "whole image", "depth (recursion levels)", "relMSE")),
          "mirror_relmse: relMSE over the pixels whose primary hit is a planar mirror; mirror_lit_relmse: over "
          "those whose reflection chain ends on a lit surface (the reflection itself: shadows, which `mirror` "
          "alone does not draw, make no difference there). mirror+shadow_volume draws the shadows in the reflected "
          "worlds too. All against one reference that covers the deepest recursion the technique draws."),
    Study("soft_samples", "Soft shadows: penumbra error and time vs samples (or layers)",
          ("multi_light", "planar_layers"),
          (Panel("samples|layers", ("penumbra_rmse", "penumbra_mae"), "penumbra error", _PASSES_LABEL,
                 "error in visibility (0–1)"),
           Panel("samples|layers", (TIME_MS,), "time", _PASSES_LABEL, "total time (ms)")),
          "Penumbra error against the oracle's area-light visibility fraction V over 0.02 < V < 0.98; "
          "time is the record's total (all passes). multi_light moves the light (samples point lights over the "
          "area light); planar_layers moves the projection plane (layers planes along the receiver's normal, "
          "from the light's centre): one shadow pass per sample or layer, so the x axis is the pass count."),
    Study("soft_spread", "Soft shadows: moving the projection plane — error vs the spread of the layers",
          ("planar_layers",),
          (Panel("spread", ("penumbra_rmse", "penumbra_mae", "umbra_error"), "vs spread",
                 "spread (world units along the receiver's normal)", "error in visibility (0–1)"),),
          "A wider spread widens every projected edge's blur, in proportion to the edge's distance from the light's "
          "foot (not to the light's size): the penumbra error falls while the umbra error rises."),
    Study("soft_compare", "Soft shadows: penumbra error vs time, every soft technique",
          ("multi_light", "planar_layers", "pcss", "plateaus", "soft_shadow_volume"),
          (Panel("samples|layers|area_samples", ("penumbra_mae",), "vs time", "total time (ms)",
                 "penumbra_mae (0–1)", cost=TIME_MS),),
          "One marker per record: a marker for each point of the multi_light (samples) and planar_layers (layers) "
          "sweeps, one for each technique run at one setting (pcss, plateaus, soft_shadow_volume). "
          "soft_shadow_volume's error is the method's own: silhouettes from the light's centre, and coverage "
          "that adds where occluders overlap on the light (too dark there: see mesh_sphere_light's error maps). "
          "Times are the records' totals in this run.", min_techniques=3, min_points=1),
    Study("shading", "Shading modes: error vs tessellation (flat, Gouraud, Phong)", ("forward",),
          (Panel(_TESSELLATION, ("relmse_by_object.ball",), "on the ball", _TESSELLATION_LABEL, "relMSE"),
           Panel(_TESSELLATION, ("relmse_by_object.ball",), "on the ball vs triangles", "triangles submitted",
                 "relMSE", cost="triangles"),
           Panel(_TESSELLATION, ("relmse",), "whole image", _TESSELLATION_LABEL, "relMSE"),
           Panel(_TESSELLATION, (TIME_MS,), "time", _TESSELLATION_LABEL, "total time (ms)")),
          _SHADING_NOTE),
    Study("grazing_angle", "Shadow-map acne vs the light angle from the normal, each bias kind at its tuned value",
          ("shadow_map",),
          (Panel("lights.sun.direction", ("acne_mae", "acne_rate"), "acne", "sun's angle from the floor's normal (°)",
                 _SHARE_OR_MEAN, x_of=angle_from_up_deg),
           Panel("lights.sun.direction", ("leak_mae", "edge_error"), "leaks and edges",
                 "sun's angle from the floor's normal (°)", _SHARE_OR_MEAN, x_of=angle_from_up_deg)),
          _HARD_NOTE + " One bias kind per series, at the value `penumbra tune` chose for it alone on the scene as "
          "written (82°), kept while the sun moves; and no bias at all, whose acne (about half the lit floor, at "
          "every angle) is what the others remove. Where a tuned kind leaves acne, it is a few pixels; what the "
          "kinds differ in is edge_error, the misclassified share of the shadow boundary band: the normal offset "
          "moves the edges the most."),
    Study("light_size", "Soft shadows: penumbra error vs the area light size", ("multi_light", "pcss", "plateaus"),
          (Panel(_LIGHT_SIDE, ("penumbra_mae",), "penumbra_mae", "side of the square light (world units)",
                 "mean |shadow − V| (0–1)"),
           Panel(_LIGHT_SIDE, (TIME_MS,), "time", "side of the square light (world units)", "total time (ms)")),
          _PENUMBRA_NOTE + "The light keeps its radiance, so a larger light is brighter; multi_light samples it "
          "with 16 point lights. plateaus' outer soft region grows with the light while its umbra stays the hard "
          "shadow's, so its error grows with the light's size.", min_techniques=2),
    Study("occluder_height", "Soft shadows: penumbra error vs the occluder height", ("plateaus", "pcss"),
          (Panel(_OCCLUDER_HEIGHT, ("penumbra_mae",), "penumbra_mae", "the bunny's lift above the floor "
                 "(world units; 0: resting on it)", "mean |shadow − V| (0–1)"),
           Panel(_OCCLUDER_HEIGHT, ("umbra_error", "lit_error"), "umbra and lit regions", "the bunny's lift above "
                 "the floor (world units; 0: resting on it)", "mean error (0–1)")),
          _PENUMBRA_NOTE + "umbra_error and lit_error: the same mean error where V ≤ 0.02 and V ≥ 0.98. One occluder "
          "(the bunny) under a sphere light whose centre is 3 above the floor. Plateaus (Haines 2001) keeps the "
          "hard shadow from the light's centre as its umbra and grows a soft region outward from it by the "
          "occluder's distance: the inner half of every penumbra stays dark, which keeps its penumbra error high "
          "at any height, and the outer region it adds darkens lit floor more as the occluder rises (lit_error). "
          "PCSS estimates the blocker depth per pixel.", min_techniques=2),
    Study("env_resolution", "Environment maps: error vs map resolution", ("cubemap", "spheremap", "equirect"),
          (Panel("resolution", ("env_rmse",), "env_rmse", "resolution (texels: cube face edge / sphere map side)",
                 "env_rmse (linear radiance)"),
           Panel("resolution", ("env_de2000_mean",), "env_de2000_mean", "resolution (texels: cube face edge / "
                 "sphere map side)", "mean CIEDE2000 ΔE")),
          "Error of the reflected environment over reflective pixels against the oracle's exact reflection."),
)

__all__ = ["DEFAULT_STUDIES", "Panel", "Series", "Study", "angle_from_up_deg", "cost_front", "error_vs_cost",
           "error_vs_time", "plot_study", "plot_sweep", "series_labels", "set_x_scale", "study_panels", "study_series", "sweep_groups",
           "svg_text", "varying_params"]
