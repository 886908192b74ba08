"""`penumbra run` (a suite, the default one, or scenes × every technique) and
`penumbra sweep` (a technique over a parameter grid, with its error-vs-time Pareto
front): both run a Suite with harness.run."""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Sequence

from .cli_common import (UserError, check_jobs, load_scene, out_dir, parse_params, print_result, scene_param_lists,
                         warn_degenerate)


def _is_suite_file(path: Path) -> bool:
    """A suite file has [suite] or [[case]] tables; a scene file has neither."""
    import tomllib

    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False  # let the scene loader say what is wrong with it
    return "case" in data or "suite" in data


def _suite_from_targets(targets: Sequence[str], quick: bool):
    """The suite to run: the default suite, one suite file, or scenes (library names or
    scene files) × every technique that applies."""
    from .run import default_suite, quick_settings
    from .suite import Case, Suite, SuiteError, is_scene_file, load_suite, unique

    if not targets:
        return default_suite(quick=quick)
    suites = [t for t in targets if t.endswith(".toml") and Path(t).is_file() and _is_suite_file(Path(t))]
    if suites:
        if len(targets) > 1:
            raise UserError(f"{suites[0]}: a suite file is run on its own (got {len(targets)} targets)")
        try:
            suite = load_suite(suites[0])
        except SuiteError as exc:
            raise UserError(str(exc)) from None
        return quick_settings(suite) if quick else suite
    for t in targets:  # a bad scene fails here, before the rasterizer loads
        load_scene(str(Path(t).resolve()) if is_scene_file(t) else t, 8, 8)
    from rasterizer import registry

    refs = [str(Path(t).resolve()) if is_scene_file(t) else t for t in targets]
    suite = Suite(unique(Case(r, tech) for r in refs for tech in sorted(registry())), name="scenes")
    return quick_settings(suite) if quick else suite


def _run_progress(args):
    """Per-case progress on stderr (a tqdm bar on a terminal, lines otherwise); None
    with --json."""
    if args.json:
        return None
    from .suite import case_scene_name

    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = {}

        def progress(done, total, case):
            if "bar" not in bar:
                bar["bar"] = tqdm(total=total, unit="case", file=sys.stderr)
            b = bar["bar"]
            b.set_description(f"{case_scene_name(case)} · {case.technique}")
            b.update(done - b.n)
            if done >= total:
                b.close()
        return progress

    def progress(done, total, case):
        print(f"[{done}/{total}] {case_scene_name(case)} · {case.technique} {case.params or ''}",
              file=sys.stderr, flush=True)
    return progress


def _skipped_lines(args):
    """The cases a run skips, on stderr once before it starts: one line per reason, with
    how many and which (the report and results.json list each); None with --json."""
    if args.json:
        return None
    from .suite import display_name

    def show(skips):
        by_reason: dict = {}
        for sk in skips:
            by_reason.setdefault(sk["skipped"], []).append(f"{display_name(sk['scene'])} · {sk['technique']}")
        print(f"skipping {len(skips)} cases that do not apply (listed in the report):", file=sys.stderr)
        for reason, which in by_reason.items():
            shown = ", ".join(dict.fromkeys(which[:3])) + (f", … ({len(which) - 3} more)" if len(which) > 3 else "")
            print(f"  {len(which):4d} × {reason}: {shown}", file=sys.stderr)
        sys.stderr.flush()
    return show


def _truth_progress(args):
    """A line on stderr as each reference or oracle set a run renders is done (above a
    tqdm bar on a terminal); None with --json."""
    if args.json:
        return None

    def show(scene, part, done, total):
        what = "path-traced reference" if part == "reference" else "oracles"
        line = f"ground truth {done}/{total}: {display_name(scene)} {what} rendered"
        if sys.stderr.isatty():
            from tqdm import tqdm

            tqdm.write(line, file=sys.stderr)
        else:
            print(line, file=sys.stderr, flush=True)
    from .suite import display_name
    return show


def _execute_suite(args, suite, out: Path) -> dict:
    from .check import CheckError
    from .distributed import ClusterError
    from .journal import ResumeError
    from .run import run
    from .suite import SuiteError

    thresholds = getattr(args, "thresholds", None)
    if thresholds is not None:
        from .check import load_thresholds

        try:
            load_thresholds(thresholds)  # a bad file is an error before any work
        except CheckError as exc:
            raise UserError(str(exc)) from None
    resume = getattr(args, "resume", False)
    if resume:
        from .journal import PARTIAL

        if not (out / PARTIAL).is_dir():
            done = " (its results.json is a finished run)" if (out / "results.json").is_file() else ""
            print(f"note: --resume: {out} holds no partial run{done}; running every case", file=sys.stderr)
    try:
        return run(suite, out, jobs=check_jobs(args), progress=_run_progress(args),
                   resume=resume, thresholds=thresholds,
                   scheduler=getattr(args, "scheduler", None), truth_progress=_truth_progress(args),
                   on_skipped=_skipped_lines(args))
    except (ResumeError, CheckError, ClusterError, SuiteError) as exc:
        raise UserError(str(exc)) from None


def _list_suite(args, suite) -> int:
    from .plan import plan
    from .suite import SuiteError, case_scene_name

    try:
        units, skips = plan(suite)
    except SuiteError as exc:
        raise UserError(str(exc)) from None
    rows = [{"scene": case_scene_name(c), "technique": c.technique, "params": c.params, "shading": c.shading}
            for u in units for _, c in u.cases]
    if args.json:
        print(json.dumps({"suite": suite.name, "size": suite.size, "spp": suite.spp, "seeds": suite.seeds,
                          "area_samples": suite.area_samples, "cases": rows, "skipped": [s for _, s in skips]},
                         indent=2))
        return 0
    print(f"suite {suite.name}: {len(rows)} cases to run, {len(skips)} skipped; {suite.size}² images, "
          f"{suite.spp} spp × {suite.seeds} seeds, {suite.area_samples} area-oracle rays")
    for r in rows:
        params = " ".join(f"{k}={v}" for k, v in r["params"].items())
        print(f"  {r['scene']:<18} {r['technique']:<15} {r['shading']:<8} {params}")
    for _, sk in skips:
        print(f"  skipped {sk['scene']} · {sk['technique']}: {sk['skipped']}")
    return 0


def cmd_run(args) -> int:
    out = out_dir(args.out)
    check_jobs(args)
    suite = _suite_from_targets(args.targets, args.quick)
    if args.reference_seed is not None:
        if not 0 <= args.reference_seed < 1 << 15:
            raise UserError(f"--reference-seed {args.reference_seed}: must be between 0 and {(1 << 15) - 1}")
        suite = dataclasses.replace(suite, reference_seed=args.reference_seed)
    if args.list:
        return _list_suite(args, suite)
    result = _execute_suite(args, suite, out)
    warn_degenerate(result["records"])
    summary = {"out": str(out), "results": str(out / "results.json"), "report": str(out / "index.html"),
               "records": len(result["records"]), "skipped": len(result["skipped"]), "time_s": result["time_s"]}
    return print_result(args, summary, f"{summary['records']} records ({summary['skipped']} cases skipped) in "
                                       f"{summary['time_s']:.1f} s → {summary['report']}")


SWEEP_METRICS = ("acne_rate", "leak_rate", "acne_mae", "leak_mae", "edge_error", "penumbra_rmse", "env_rmse",
                 "mirror_relmse", "mirror_lit_relmse", "relmse", "flip")


def _sweep_suite(args):
    import itertools

    from rasterizer import TechniqueError, registry
    from rasterizer.techniques import get

    from .suite import Case, Suite, is_scene_file, parse_scalar

    if "+" in args.technique:
        try:
            get(args.technique)
        except TechniqueError as exc:
            raise UserError(f"--technique {args.technique}: {exc}") from None
    elif args.technique not in registry():
        raise UserError(f"--technique {args.technique}: unknown (known: {', '.join(sorted(registry()))})")
    shadings = _shadings(args.shading)
    if not args.param and not args.scene_param and len(shadings) < 2:
        raise UserError("sweep needs at least one --param name=values, --scene-param key.path=values or "
                        "--shading list")
    axes = _param_axes(args.param)
    fixed = {k: parse_scalar(v) for k, v in parse_params(args.fixed).items()}
    for name, _ in (a[0] for a in axes):
        if name in fixed:
            raise UserError(f"--set {name}: {name} is swept by --param {name}; give it one or the other")
    sets = [dict(fixed, **dict(combo)) for combo in itertools.product(*axes)]
    tech = get(args.technique)
    for p in sets:
        try:
            tech.resolve(p)
        except TechniqueError as exc:
            raise UserError(f"--param: {exc}") from None
    ref = str(Path(args.scene).resolve()) if is_scene_file(args.scene) else args.scene
    scene = load_scene(ref, 8, 8)
    variants = _scene_variants(ref, args.scene_param)
    for key, lo, hi in (("size", 8, 4096), ("spp", 1, 1 << 20), ("seeds", 2, 64), ("area_samples", 1, 1 << 16)):
        value = getattr(args, key)
        if not lo <= value <= hi:
            raise UserError(f"--{key.replace('_', '-')} {value}: must be between {lo} and {hi}")
    cases = tuple(Case(ref, args.technique, p, sh, sp) for sp in variants for sh in shadings for p in sets)
    return Suite(cases, size=args.size, spp=args.spp, seeds=args.seeds, area_samples=args.area_samples,
                 name=f"sweep {scene.name} · {args.technique}")


def _shadings(text: str) -> list[str]:
    """--shading: one mode or a comma list of them (each once, in the order given)."""
    from rasterizer.passes import SHADING_MODES

    modes = list(dict.fromkeys(m.strip() for m in text.split(",")))
    for m in modes:
        if m not in SHADING_MODES:
            raise UserError(f"--shading {text}: '{m}' is not one of {', '.join(SHADING_MODES)}")
    return modes


def _param_axes(pairs) -> list[list[tuple]]:
    """--param name=values … → one axis of (name, value) per name."""
    from .suite import SuiteError, parse_values

    axes = []
    for pair in pairs:
        name, sep, text = pair.partition("=")
        if not sep or not name:
            raise UserError(f"--param {pair!r}: expected name=a,b,c or name=start:stop:num[:log]")
        if any(name == a[0][0] for a in axes):
            raise UserError(f"--param {name}: given twice")

        def where(_key, problem, name=name):
            raise SuiteError("--param", name, problem)
        try:
            axes.append([(name, v) for v in parse_values(text, where)])
        except SuiteError as exc:
            raise UserError(str(exc)) from None
    return axes


def _scene_variants(ref: str, pairs) -> list[tuple]:
    """--scene-param key.path=values … → the scene parameter sets (their product; [()]
    without any), each loaded once here so a bad path or value is the loader's one line."""
    from scenes import SceneError, load

    from .suite import SuiteError, scene_axes, scene_sets

    spec = scene_param_lists(pairs, "objects.ball.rings=8,16,32")

    def fail(key, problem):
        raise SuiteError("--scene-param", key.removeprefix("scene_param."), problem)
    try:
        variants = scene_sets(scene_axes(spec, "scene_param", fail)) \
            if spec else [()]
    except SuiteError as exc:
        raise UserError(str(exc)) from None
    for sp in variants if spec else ():
        try:
            load(ref, width=8, height=8, params=sp)
        except SceneError as exc:
            raise UserError(str(exc)) from None
    return variants


def _significant(value) -> str:
    """A swept value as the sweep table prints it: floats to 4 significant digits (a
    log sweep's 0.0031622776601683794 reads 0.003162), anything else as it is."""
    if isinstance(value, list):
        return "[" + ",".join(_significant(x) for x in value) + "]"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def cmd_sweep(args) -> int:
    from reports import pareto_front

    out = out_dir(args.out)
    check_jobs(args)
    suite = _sweep_suite(args)
    result = _execute_suite(args, suite, out)
    records = result["records"]
    warn_degenerate(records)
    if result["skipped"]:
        raise UserError(f"{args.scene}: technique '{args.technique}' does not apply: {result['skipped'][0]['skipped']}")
    shown = [m for m in SWEEP_METRICS if any(r["metrics"].get(m) is not None for r in records)]
    varying = [m for m in shown if len({r["metrics"].get(m) for r in records}) > 1]
    error = (varying or shown or ["relmse"])[0]
    points = [(r["time_s"]["total"], r["metrics"].get(error)) for r in records]
    front = set(pareto_front([(t, e if e is not None else float("inf")) for t, e in points]))
    swept = [p.partition("=")[0] for p in args.param]
    scene_swept = [p.partition("=")[0] for p in args.scene_param]
    shadings = len({r["shading"] for r in records}) > 1
    if args.json:
        print(json.dumps({"out": str(out), "results": str(out / "results.json"), "report": str(out / "index.html"),
                          "error_metric": error, "pareto": sorted(front),
                          "references": sorted({r["reference"]["key"] for r in records}),
                          "rows": [{"params": {k: r["params"][k] for k in swept},
                                    **({"scene_params": r["scene_params"]} if scene_swept else {}),
                                    **({"shading": r["shading"]} if shadings else {}), "time_s": r["time_s"]["total"],
                                    "metrics": {m: r["metrics"].get(m) for m in shown}} for r in records]},
                         indent=2, default=str))
        return 0
    columns = [(k, lambda r, k=k: r["params"][k]) for k in swept]
    columns += [(k, lambda r, k=k: r["scene_params"][k]) for k in scene_swept]
    columns += [("shading", lambda r: r["shading"])] if shadings else []
    width = max([12] + [len(k) for k in scene_swept])
    head = "  ".join(f"{k:>{width}}" for k, _ in columns) + "  " + "  ".join(f"{m:>13}" for m in shown) + "      ms"
    print(head)
    for i, r in enumerate(records):
        cells = "  ".join(f"{_significant(value(r)):>{width}}" for _, value in columns)
        vals = "  ".join(f"{r['metrics'].get(m):>13.4g}" if r["metrics"].get(m) is not None else f"{'—':>13}"
                         for m in shown)
        print(f"{cells}  {vals}  {r['time_s']['total'] * 1e3:6.1f}{'  ← Pareto (' + error + ' vs time)' if i in front else ''}")
    reused = sum(1 for r in records for p in r["passes"] if p["status"] == "reused")
    refs = sorted({(r["reference"]["key"][:12], r["reference"]["integrator"]["max_depth"], r["reference"]["spp"])
                   for r in records})
    scenes = {r["scene"] for r in records}
    print("reference: " + "; ".join(f"{k} (path depth {d}, {spp} spp)" for k, d, spp in refs)
          + ("" if len(refs) <= len(scenes) else " — the records of one scene do NOT share one reference")
          + (f" — one per scene variant ({len(scenes)})" if len(scenes) > 1 else ""))
    print(f"{len(records)} records, {reused} passes reused → {out / 'index.html'}")
    return 0
