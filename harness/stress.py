"""`penumbra stress`: the numerical stability suite.

Each stress case builds its scene in code (or from `scenes/stress/`), renders it with
the technique(s) it stresses, measures against the exact oracles (or an analytic
answer), and states its bound. A case returns one or more `StressResult`s; `run_stress`
collects every registered group; the CLI exits 1 when a result does not hold and the
report shows every case with its numbers.

Groups register by module: `GROUPS` names modules under `harness/` that define
`run(ctx: StressContext) -> list[StressResult]`.
"""
from __future__ import annotations

import importlib
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Optional

#: modules (under harness/) with `run(ctx) -> list[StressResult]`, in report order.
GROUPS = ("stress_shadows", "stress_geometry")


@dataclass(frozen=True)
class StressResult:
    """One measured stress case.

    group:  the study it belongs to ("depth range", "grazing light", ...).
    case:   what was run, unique within the group ("unorm16 near=1e-3 far=1e5").
    bound:  what must hold, in words with the limit ("acne_rate ≤ 0.02").
    value:  the number the bound is about (the worst one when several are folded); NaN
            when it could not be measured (then `holds` must be False).
    limit:  the bound's limit, or None for a qualitative bound ("finite").
    holds:  whether the bound holds.
    numbers: every other number measured, for the report ({name: float | int | str}).
    """

    group: str
    case: str
    bound: str
    value: float
    limit: Optional[float]
    holds: bool
    numbers: dict = field(default_factory=dict)

    def as_record(self) -> dict:
        d = asdict(self)
        d["value"] = None if not math.isfinite(self.value) else float(self.value)
        d["numbers"] = {k: _clean(v) for k, v in self.numbers.items()}
        return d


def _clean(v):
    """A number for strict JSON: NaN/Inf → None, numpy scalars → Python."""
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return None
    return int(v) if isinstance(v, int) or (hasattr(v, "dtype") and v.dtype.kind in "iu") else f


@dataclass(frozen=True)
class StressContext:
    """What every case gets: `mi` (the activated Mitsuba module), `cache` (a
    ReferenceCache for oracles), `quick` (smoke size: fewer and smaller cases), `size`
    (image width = height in pixels)."""

    mi: Any
    cache: Any
    quick: bool = False
    size: int = 128


def run_stress(ctx: StressContext, groups=None, progress: Optional[Callable[[str], None]] = None) -> dict:
    """Run every group (default: GROUPS); returns {results: [record], cases, holding,
    broken, time_s}."""
    start = time.perf_counter()
    groups = GROUPS if groups is None else groups
    results = []
    for name in groups:
        module = importlib.import_module(f"harness.{name}")
        if progress:
            progress(name)
        results.extend(r.as_record() for r in module.run(ctx))
    broken = [r for r in results if not r["holds"]]
    return {"results": results, "cases": len(results), "holding": len(results) - len(broken),
            "broken": len(broken), "time_s": time.perf_counter() - start}


def write_stress(out_dir, result: dict) -> None:
    """out_dir/stress.json, atomically, and its own report out_dir/stress/index.html
    (`penumbra run` into the same folder adds the stress section to the main report)."""
    import json
    from pathlib import Path

    from reports import write_report
    from scenes.files import atomic_write

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    text = json.dumps(result, indent=1, default=str)
    write_report(out / "stress", [], stress=result["results"], title="penumbra stress",
                 environment={"cases": result["cases"], "holding": result["holding"], "broken": result["broken"],
                              "time (s)": round(result["time_s"], 1)})
    atomic_write(out / "stress.json", text)
