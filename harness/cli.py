"""The `penumbra` command line (also `python -m harness`).

User mistakes (missing or bad files, bad values, unknown names) print one line on
stderr and exit with code 2; nothing is written. Every command takes `--json`.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import Optional, Sequence

EXIT_USAGE = 2


class UserError(Exception):
    """A mistake in what the user asked for: reported as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump) and exit code 2."""

    def error(self, message: str):
        # main() adds "penumbra: error: "; name the subcommand only ("render: ...")
        where = self.prog.removeprefix("penumbra").strip()
        raise UserError(f"{where}: {message}" if where else message)


# --- commands ----------------------------------------------------------------------


def _load_scene(name: str, width: Optional[int] = None, height: Optional[int] = None):
    from scenes import SceneError, load

    try:
        return load(name, width=width, height=height)
    except SceneError as exc:
        raise UserError(str(exc)) from None


#: A light's `type` in a scene file, by its model class name.
_LIGHT_TYPES = {"PointLight": "point", "SpotLight": "spot", "DirectionalLight": "directional",
                "RectLight": "rect", "SphereLight": "sphere"}


def scene_info(scene) -> dict:
    """What `penumbra scenes FILE` shows: the scene's name, file, purpose, inferred
    features, objects, lights, and for every registered technique whether `penumbra run`
    runs it on this scene or skips it, and why (harness.run.applies)."""
    from rasterizer import registry

    from .run import applies

    techniques = []
    for name in sorted(registry()):
        reason = applies(name, scene.features)
        techniques.append({"technique": name, "applies": reason is None, "reason": reason})
    return {
        "name": scene.name, "path": str(Path(scene.path).resolve()), "purpose": scene.purpose,
        "features": list(scene.features),
        "objects": [{"name": o.name, "shape": o.shape, "material": o.material, "triangles": o.mesh.n_triangles}
                    for o in scene.objects],
        "lights": [{"name": light.name, "type": _LIGHT_TYPES[type(light).__name__]} for light in scene.lights],
        "environment": scene.environment.kind if scene.environment is not None else None,
        "techniques": techniques,
    }


def _print_scene_info(info: dict) -> None:
    def table(rows):
        widths = [max(len(str(c)) for c in column) for column in zip(*rows)]
        for row in rows:
            print("  " + "  ".join(f"{str(c):<{w}}" for c, w in zip(row, widths)).rstrip())

    print(f"{info['name']}  {info['path']}")
    print(f"  {info['purpose']}")
    print(f"features: {', '.join(info['features']) or '(none)'}")
    print("objects:")
    table([(o["name"], o["shape"], o["material"], f"{o['triangles']} triangles") for o in info["objects"]])
    print("lights:" if info["lights"] else "lights: (none)")
    table([(light["name"] or f"lights[{i}]", light["type"]) for i, light in enumerate(info["lights"])])
    print(f"environment: {info['environment'] or '(none)'}")
    print("techniques:")
    table([(t["technique"], "runs" if t["applies"] else f"skipped: {t['reason']}") for t in info["techniques"]])


def cmd_scenes(args) -> int:
    from scenes import SceneError, library, load

    if args.scene is not None:  # one scene file (or library name): validate and describe it
        info = scene_info(_load_scene(args.scene))
        if args.json:
            print(json.dumps(info, indent=2))
        else:
            _print_scene_info(info)
        return 0
    rows = []
    for name, path in library():
        try:
            scene = load(path)
        except SceneError as exc:  # a broken library file is our bug, but say which
            raise UserError(str(exc)) from None
        rows.append({"name": name, "path": str(path), "purpose": scene.purpose, "features": list(scene.features)})
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        width = max(len(r["name"]) for r in rows)
        for r in rows:
            print(f"{r['name']:<{width}}  {r['purpose']}")
            print(f"{'':<{width}}  features: {', '.join(r['features'])}")
    return 0


def _parse_params(pairs: Sequence[str]) -> dict:
    params = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise UserError(f"--param {pair!r}: expected key=value")
        if key in params:
            raise UserError(f"--param {key}: given twice")
        params[key] = value
    return params


def _check_out(path: str) -> Path:
    from .images import IMAGE_SUFFIXES

    out = Path(path)
    if out.suffix.lower() not in IMAGE_SUFFIXES:
        raise UserError(f"--out {path}: must end in .png or .exr")
    if out.exists() and out.is_dir():
        raise UserError(f"--out {path}: is a directory")
    folder = out.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if folder.exists() and not folder.is_dir():
        raise UserError(f"--out {path}: {folder} is not a folder")
    return out


def cmd_render(args) -> int:
    from rasterizer import TechniqueError, render

    from .images import write_image

    out = _check_out(args.out)
    _check_size(args)
    scene = _load_scene(args.scene, args.width, args.height)
    try:
        frame = render(scene, args.technique, _parse_params(args.param), args.shading)
    except TechniqueError as exc:
        raise UserError(f"{args.scene}: {exc}") from None
    try:
        write_image(out, frame.color, args.exposure)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot write ({exc.strerror or exc})") from None
    result = {"out": str(out), "time_s": frame.time_s, "passes": frame.passes}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"wrote {out} ({scene.camera.width}×{scene.camera.height}, {args.technique}, "
              f"{args.shading} shading) in {frame.time_s['total'] * 1e3:.1f} ms")
    return 0


def _check_size(args) -> None:
    for key in ("width", "height"):
        value = getattr(args, key)
        if value is not None and not 1 <= value <= 8192:
            raise UserError(f"--{key} {value}: must be between 1 and 8192")
    # 2.0**exposure overflows (a traceback) past ~1024 stops; nan/inf make no image
    if hasattr(args, "exposure") and not -64.0 <= args.exposure <= 64.0:
        raise UserError(f"--exposure {args.exposure:g}: must be a number of stops between -64 and 64")


def cmd_bench(args) -> int:
    from .bench import CASES, MODES, bench_raster

    if args.what == "ground-truth":
        return _bench_ground_truth(args)
    if args.what == "techniques":
        return _bench_techniques(args)
    if args.what != "raster":
        raise UserError(f"bench: unknown benchmark '{args.what}' (known: raster, techniques, ground-truth)")
    if not 16 <= args.res <= 8192:
        raise UserError(f"--res {args.res}: must be between 16 and 8192")
    if args.repeats < 1:
        raise UserError(f"--repeats {args.repeats}: must be at least 1")
    cases = args.case or list(CASES)
    for c in cases:
        if c not in CASES:
            raise UserError(f"--case {c}: unknown (known: {', '.join(CASES)})")

    def show(row):
        if not args.json:
            print(f"{row['case']:<10} {row['mode']:<7} {row['res']}²  {row['ms_median']:8.2f} ms  "
                  f"{row['fragments_per_s'] / 1e6:8.1f} Mfrag/s  ({row['triangles']} tris, "
                  f"{row['threads']} threads, median of {row['repeats']})", flush=True)

    rows = bench_raster(args.res, args.repeats, cases, MODES, progress=show)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


def _bench_res(args) -> int:
    """--res for the 512²-specified benchmarks: 512 unless the user asked for another size."""
    if not 16 <= args.res <= 4096:
        raise UserError(f"--res {args.res}: must be between 16 and 4096")
    return 512 if args.res == 1024 else args.res  # 1024 is --res's default (for bench raster)


def _bench_techniques(args) -> int:
    from .bench import bench_techniques

    res = _bench_res(args)

    def show(row):
        if not args.json:
            extra = f"  ({row['ratio']:.2f}× one render of {row['single_render_ms']:.1f} ms)" if "ratio" in row else ""
            print(f"{row['case']:<26} {row['scene']:<18} {row['res']}²  {row['ms_median']:8.1f} ms{extra}", flush=True)

    rows = bench_techniques(res, repeats=min(args.repeats, 10), progress=show)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


def _bench_ground_truth(args) -> int:
    from .bench import bench_ground_truth

    res = _bench_res(args)
    mi, _ = _mitsuba()

    def show(row):
        if not args.json:
            print(f"{row['case']:<12} {row['variant']:<12} {row['res']}²  {row['s_median']:8.3f} s  "
                  f"{row['samples_per_s'] / 1e6:8.2f} M samples/s  ({row['samples_per_pixel']} per pixel, "
                  f"median of {row['repeats']})", flush=True)

    rows = bench_ground_truth(mi, res, repeats=min(args.repeats, 5), progress=show)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


def _mitsuba():
    """Choose the Mitsuba variant (PENUMBRA_VARIANT overrides) and activate it; must run
    before anything imports mitsuba or drjit. Returns (mitsuba module, VariantChoice)."""
    from .variant import activate, choose_variant

    try:
        choice = choose_variant()
    except ValueError as exc:
        raise UserError(str(exc)) from None
    return activate(choice), choice


def cmd_doctor(args) -> int:
    from .variant import doctor_info

    _, choice = _mitsuba()
    info = doctor_info(choice)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for key, value in info.items():
            print(f"{key:<16} {value}")
    return 0


def _settings(args):
    from .reference import ReferenceSettings

    for key in ("spp", "seeds", "area_samples"):
        value = getattr(args, key, None)
        if value is not None and not 1 <= value <= 1 << 20:
            raise UserError(f"--{key.replace('_', '-')} {value}: must be between 1 and {1 << 20}")
    if args.seeds < 2:
        raise UserError(f"--seeds {args.seeds}: need at least 2 independent renders for the noise estimate")
    return ReferenceSettings(spp=max(args.spp, args.seeds), seeds=args.seeds, area_samples=args.area_samples)


def _cache():
    from .cache import ReferenceCache

    return ReferenceCache()


def cmd_reference(args) -> int:
    from .reference import reference

    _check_size(args)
    scene = _load_scene(args.scene, args.width, args.height)
    settings = _settings(args)
    mi, _ = _mitsuba()
    ref = reference(mi, scene, settings, _cache())
    result = {
        "path": str(ref.path / "mean.exr"), "variance_path": str(ref.path / "variance.exr"),
        "cached": ref.cached, "time_s": ref.meta["time_s"], "variant": ref.meta["variant"],
        "spp": ref.meta["spp"], "noise_floor": ref.meta["noise_floor"],
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        state = "cached" if ref.cached else f"rendered in {ref.meta['time_s']:.2f} s"
        print(f"{result['path']} ({state}; {ref.meta['variant']}, {ref.meta['spp']} spp, "
              f"noise floor relMSE {ref.meta['noise_floor']:.2e})")
    return 0


def cmd_compare(args) -> int:
    from rasterizer import TechniqueError

    from .compare import compare

    _check_size(args)
    scene = _load_scene(args.scene, args.width, args.height)
    settings = _settings(args)
    params = _parse_params(args.param)
    from rasterizer.techniques import get

    try:
        get(args.technique).resolve(params)  # a bad technique or parameter fails before Mitsuba starts
    except TechniqueError as exc:
        raise UserError(f"{args.scene}: {exc}") from None
    mi, _ = _mitsuba()
    record, *_ = compare(mi, scene, scene.name, args.technique, params, args.shading, settings, _cache())
    _warn_degenerate([record])
    if args.json:
        print(json.dumps(record, indent=2, allow_nan=False))
    else:
        _print_record(record)
    return 0


def _warn_degenerate(records: list) -> None:
    """One warning line on stderr per scene whose comparison measures nothing."""
    scenes: dict = {}
    for r in records:
        if r.get("degenerate"):
            scenes.setdefault((r["scene"], r["degenerate"]), []).append(r)
    for (scene, reason), found in scenes.items():
        count = f" ({len(found)} records)" if len(found) > 1 else ""
        print(f"warning: {scene}: degenerate comparison{count}: {reason}; `penumbra check` fails it "
              "unless a threshold says allow_degenerate = true", file=sys.stderr)


def _print_record(record: dict) -> None:
    ref = record["reference"]
    print(f"{record['scene']} · {record['technique']} {record['params']} · {record['shading']} shading")
    print(f"reference {ref['key'][:12]}: {ref['variant']}, {ref['spp']} spp, path depth "
          f"{ref['integrator']['max_depth']} ({'cached' if ref['cached'] else 'rendered'}), "
          f"noise floor {ref['noise_floor']:.2e}")
    flags = record["metrics"].get("within_noise", {})
    for name, value in record["metrics"].items():
        if name == "within_noise":
            continue
        shown = "n/a" if value is None else f"{value:.4g}"
        print(f"  {name:<18} {shown}{'  (within noise)' if flags.get(name) else ''}")
    by_object = record.get("relmse_by_object") or {}
    if by_object:
        print("  relmse by object: " + ", ".join(f"{k} {'n/a' if v is None else f'{v:.4g}'}" for k, v in by_object.items()))
    if record.get("degenerate"):
        print(f"  DEGENERATE: {record['degenerate']}")
    print(f"time: {record['time_s']['total'] * 1e3:.1f} ms")
    for p in record["passes"]:
        if p["status"] != "ran":
            print(f"  {p['status']:<8} {p['name']}: {p['reason']}")


def _jobs(args) -> int:
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    if not 1 <= jobs <= 64:
        raise UserError(f"--jobs {jobs}: must be between 1 and 64")
    return jobs


def _out_dir(path: str) -> Path:
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: is not a folder")
    return out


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
    from rasterizer import registry

    from .run import default_suite, quick_settings
    from .suite import Case, Suite, SuiteError, load_suite, unique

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
    for t in targets:
        _load_scene(str(Path(t).resolve()) if t.endswith(".toml") else t, 8, 8)
    refs = [str(Path(t).resolve()) if t.endswith(".toml") else t for t in targets]
    suite = Suite(unique(Case(r, tech) for r in refs for tech in sorted(registry())), name="scenes")
    return quick_settings(suite) if quick else suite


def _run_progress(args):
    """Per-case progress on stderr (a tqdm bar on a terminal, lines otherwise); None
    with --json."""
    if args.json:
        return None
    from .suite import display_name

    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = {}

        def progress(done, total, case):
            if "bar" not in bar:
                bar["bar"] = tqdm(total=total, unit="case", file=sys.stderr)
            b = bar["bar"]
            b.set_description(f"{display_name(case.scene)} · {case.technique}")
            b.update(done - b.n)
            if done >= total:
                b.close()
        return progress

    def progress(done, total, case):
        print(f"[{done}/{total}] {display_name(case.scene)} · {case.technique} {case.params or ''}",
              file=sys.stderr, flush=True)
    return progress


def _execute_suite(args, suite, out: Path) -> dict:
    from .check import CheckError
    from .distributed import ClusterError
    from .run import ResumeError, run
    from .suite import SuiteError

    thresholds = getattr(args, "thresholds", None)
    if thresholds is not None:
        from .check import load_thresholds

        try:
            load_thresholds(thresholds)  # a bad file is an error before any work
        except CheckError as exc:
            raise UserError(str(exc)) from None
    try:
        return run(suite, out, jobs=_jobs(args), progress=_run_progress(args), resume=getattr(args, "resume", False),
                   thresholds=thresholds, scheduler=getattr(args, "scheduler", None))
    except (ResumeError, CheckError, ClusterError, SuiteError) as exc:
        raise UserError(str(exc)) from None


def _list_suite(args, suite) -> int:
    from .run import plan
    from .suite import SuiteError
    from .suite import display_name

    try:
        units, skips = plan(suite)
    except SuiteError as exc:
        raise UserError(str(exc)) from None
    rows = [{"scene": display_name(c.scene), "technique": c.technique, "params": c.params, "shading": c.shading}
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
    out = _out_dir(args.out)
    _jobs(args)
    suite = _suite_from_targets(args.targets, args.quick)
    if args.reference_seed is not None:
        if not 0 <= args.reference_seed < 1 << 15:
            raise UserError(f"--reference-seed {args.reference_seed}: must be between 0 and {(1 << 15) - 1}")
        suite = dataclasses.replace(suite, reference_seed=args.reference_seed)
    if args.list:
        return _list_suite(args, suite)
    result = _execute_suite(args, suite, out)
    _warn_degenerate(result["records"])
    summary = {"out": str(out), "results": str(out / "results.json"), "report": str(out / "index.html"),
               "records": len(result["records"]), "skipped": len(result["skipped"]), "time_s": result["time_s"]}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{summary['records']} records ({summary['skipped']} cases skipped) in {summary['time_s']:.1f} s → "
              f"{summary['report']}")
    return 0


SWEEP_METRICS = ("acne_rate", "leak_rate", "acne_mae", "leak_mae", "edge_error", "penumbra_rmse", "env_rmse",
                 "mirror_relmse", "mirror_lit_relmse", "relmse", "flip")


def _sweep_suite(args):
    import itertools

    from rasterizer import TechniqueError, registry

    from .suite import Case, Suite, SuiteError, parse_scalar, parse_values

    if args.technique not in registry():
        raise UserError(f"--technique {args.technique}: unknown (known: {', '.join(sorted(registry()))})")
    if not args.param:
        raise UserError("sweep needs at least one --param name=values")
    axes = []
    for pair in args.param:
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
    fixed = {k: parse_scalar(v) for k, v in _parse_params(args.fixed).items()}
    sets = [dict(fixed, **dict(combo)) for combo in itertools.product(*axes)]
    tech = registry()[args.technique]
    for p in sets:
        try:
            tech.resolve(p)
        except TechniqueError as exc:
            raise UserError(f"--param: {exc}") from None
    ref = str(Path(args.scene).resolve()) if args.scene.endswith(".toml") else args.scene
    scene = _load_scene(ref, 8, 8)
    for key, lo, hi in (("size", 8, 4096), ("spp", 1, 1 << 20), ("seeds", 2, 64), ("area_samples", 1, 1 << 16)):
        value = getattr(args, key)
        if not lo <= value <= hi:
            raise UserError(f"--{key.replace('_', '-')} {value}: must be between {lo} and {hi}")
    cases = tuple(Case(ref, args.technique, p, args.shading) for p in sets)
    return Suite(cases, size=args.size, spp=args.spp, seeds=args.seeds, area_samples=args.area_samples,
                 name=f"sweep {scene.name} · {args.technique}")


def cmd_sweep(args) -> int:
    from reports import pareto_front

    out = _out_dir(args.out)
    _jobs(args)
    suite = _sweep_suite(args)
    result = _execute_suite(args, suite, out)
    records = result["records"]
    _warn_degenerate(records)
    if result["skipped"]:
        raise UserError(f"{args.scene}: technique '{args.technique}' does not apply: {result['skipped'][0]['skipped']}")
    shown = [m for m in SWEEP_METRICS if any(r["metrics"].get(m) is not None for r in records)]
    varying = [m for m in shown if len({r["metrics"].get(m) for r in records}) > 1]
    error = (varying or shown or ["relmse"])[0]
    points = [(r["time_s"]["total"], r["metrics"].get(error)) for r in records]
    front = set(pareto_front([(t, e if e is not None else float("inf")) for t, e in points]))
    swept = [p.partition("=")[0] for p in args.param]
    if args.json:
        print(json.dumps({"out": str(out), "results": str(out / "results.json"), "report": str(out / "index.html"),
                          "error_metric": error, "pareto": sorted(front),
                          "references": sorted({r["reference"]["key"] for r in records}),
                          "rows": [{"params": {k: r["params"][k] for k in swept}, "time_s": r["time_s"]["total"],
                                    "metrics": {m: r["metrics"].get(m) for m in shown}} for r in records]},
                         indent=2, default=str))
        return 0
    head = "  ".join(f"{k:>12}" for k in swept) + "  " + "  ".join(f"{m:>13}" for m in shown) + "      ms"
    print(head)
    for i, r in enumerate(records):
        cells = "  ".join(f"{r['params'][k]!s:>12}" for k in swept)
        vals = "  ".join(f"{r['metrics'].get(m):>13.5g}" if r["metrics"].get(m) is not None else f"{'—':>13}"
                         for m in shown)
        print(f"{cells}  {vals}  {r['time_s']['total'] * 1e3:6.1f}{'  ← Pareto (' + error + ' vs time)' if i in front else ''}")
    reused = sum(1 for r in records for p in r["passes"] if p["status"] == "reused")
    refs = sorted({(r["reference"]["key"][:12], r["reference"]["integrator"]["max_depth"], r["reference"]["spp"])
                   for r in records})
    print("reference: " + "; ".join(f"{k} (path depth {d}, {spp} spp)" for k, d, spp in refs)
          + ("" if len(refs) == 1 else " — the records do NOT share one reference"))
    print(f"{len(records)} records, {reused} passes reused → {out / 'index.html'}")
    return 0


def cmd_stress(args) -> int:
    """The numerical stability suite: every case with its bound; exit 1 when one breaks."""
    from .cache import ReferenceCache
    from .stress import StressContext, run_stress, write_stress

    out = _out_dir(args.out)
    size = args.size or (64 if args.quick else 128)
    if not 16 <= size <= 1024:
        raise UserError(f"--size {size}: must be between 16 and 1024")
    mi, _ = _mitsuba()

    def progress(group):
        if not args.json:
            print(f"stress: {group}", file=sys.stderr, flush=True)

    result = run_stress(StressContext(mi, ReferenceCache(), quick=args.quick, size=size), progress=progress)
    write_stress(out, result)
    if args.json:
        print(json.dumps(result, indent=2, default=str))
    else:
        for r in result["results"]:
            mark = "ok  " if r["holds"] else "FAIL"
            value = "—" if r["value"] is None else f"{r['value']:.4g}"
            print(f"{mark} {r['group']}: {r['case']}: {value} ({r['bound']})")
        print(f"{result['cases']} cases, {result['holding']} hold, {result['broken']} broken, "
              f"{result['time_s']:.1f} s → {out / 'stress.json'}")
    return 1 if result["broken"] else 0


def cmd_check(args) -> int:
    from .check import CheckError, run_check, format_lines

    try:
        code, results = run_check(args.results, args.thresholds, args.junit, args.fail_percent, args.strict)
    except CheckError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        print(json.dumps({"exit_code": code, "checks": results}, indent=2, default=str))
    else:
        for line in format_lines(results, args.fail_percent, args.strict):
            print(line)
    return code


def cmd_cache(args) -> int:
    from .compare import metric_cache

    cache = _cache()
    metrics = metric_cache(cache)
    if args.action == "info":
        result = cache.info()
        result["root"] = str(result["root"])
        more = metrics.info()
        result["metric_entries"], result["metric_bytes"] = more["entries"], more["bytes"]
    else:
        result = {"root": str(cache.root), "removed": cache.clear(), "removed_metrics": metrics.clear()}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(", ".join(f"{k}: {v}" for k, v in result.items()))
    return 0


def _technique_args(p) -> None:
    p.add_argument("scene", help="library scene name or path to a scene .toml")
    p.add_argument("--technique", default="forward")
    p.add_argument("--param", action="append", default=[], metavar="K=V", help="technique parameter (repeatable)")
    p.add_argument("--shading", default="phong", choices=["flat", "gouraud", "phong"])


def _ground_truth_args(p) -> None:
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--spp", type=int, default=256, help="path-traced samples per pixel (default 256)")
    p.add_argument("--seeds", type=int, default=4, help="independent renders for the noise estimate (default 4)")
    p.add_argument("--area-samples", type=int, default=256, dest="area_samples",
                   help="stratified light samples per pixel for the area-light oracle (default 256)")
    p.add_argument("--json", action="store_true")


# --- parser ------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="penumbra", description="How wrong, and how fast, is each real-time rendering technique?")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("scenes", help="list the scene library, or check and describe one scene file")
    p.add_argument("scene", nargs="?", metavar="SCENE",
                   help="a scene .toml (or library name): validate it and show its inferred features, objects, "
                        "lights and which techniques apply")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_scenes)

    p = sub.add_parser("render", help="render one scene with the rasterizer")
    _technique_args(p)
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops (default 0)")
    p.add_argument("--out", required=True, help="output .png (sRGB) or .exr (linear)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("bench", help="benchmarks (raster | techniques | ground-truth)")
    p.add_argument("what", help="raster: rasterizer throughput; techniques: 512² render per technique and a "
                                "shadow-map bias sweep; ground-truth: Mitsuba reference and oracles")
    p.add_argument("--res", type=int, default=1024)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--case", action="append", help="only this case (repeatable)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("doctor", help="Mitsuba variant, LLVM, threads, and why")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser("reference", help="the Mitsuba path-traced reference of a scene (cached)")
    p.add_argument("scene", help="library scene name or path to a scene .toml")
    _ground_truth_args(p)
    p.set_defaults(func=cmd_reference)

    p = sub.add_parser("compare", help="one record: a technique against the ground truth")
    _technique_args(p)
    _ground_truth_args(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("run", help="a suite (default: the built-in one) → results.json + index.html")
    p.add_argument("targets", nargs="*", metavar="SUITE | SCENE",
                   help="a suite .toml, or scenes (library names or .toml files) × every technique; "
                        "none: the default suite")
    p.add_argument("--out", default="out", help="output folder (default out/)")
    p.add_argument("--quick", action="store_true", help="smoke size: 48² images, few samples, short sweeps")
    p.add_argument("--jobs", type=int, help="worker processes (default: the cores)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--list", action="store_true", help="check the suite and list its cases; run nothing")
    p.add_argument("--thresholds", help="thresholds TOML: the report shows each verdict")
    p.add_argument("--reference-seed", type=int, dest="reference_seed",
                   help="another realization of the reference noise (default: the suite's, 0); "
                        "scripts/make_thresholds.py uses it for the seed-to-seed spread")
    p.add_argument("--scheduler", help="Dask scheduler address (tcp://HOST:8786): run on that cluster")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("sweep", help="records over a parameter grid, with the error-vs-time Pareto front")
    p.add_argument("scene", help="library scene name or path to a scene .toml")
    p.add_argument("--technique", required=True)
    p.add_argument("--param", action="append", default=[], metavar="K=VALUES",
                   help="swept parameter: k=a,b,c or k=start:stop:num[:log] (repeatable: the grid is the product)")
    p.add_argument("--set", action="append", default=[], dest="fixed", metavar="K=V",
                   help="fixed technique parameter (repeatable)")
    p.add_argument("--shading", default="phong", choices=["flat", "gouraud", "phong"])
    p.add_argument("--size", type=int, default=256, help="image width = height (default 256)")
    p.add_argument("--spp", type=int, default=64, help="reference samples per pixel per seed (default 64)")
    p.add_argument("--seeds", type=int, default=4, help="independent reference renders (default 4)")
    p.add_argument("--area-samples", type=int, default=256, dest="area_samples",
                   help="area-light oracle rays per pixel (default 256)")
    p.add_argument("--out", default="out/sweep", help="output folder (default out/sweep)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1: one scene's passes are shared)")
    p.add_argument("--thresholds", help="thresholds TOML: the report shows each verdict")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("stress", help="the numerical stability suite (exit 1 when a bound breaks)")
    p.add_argument("--quick", action="store_true", help="smoke size: fewer, smaller cases")
    p.add_argument("--size", type=int, help="image width = height (default 128; 64 with --quick)")
    p.add_argument("--out", default="out", help="folder for stress.json (and the report's stress section)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_stress)

    p = sub.add_parser("check", help="CI verdict: results.json against a thresholds TOML (exit 0/1)")
    p.add_argument("results", help="results.json of a run")
    p.add_argument("--thresholds", required=True, help="thresholds TOML")
    p.add_argument("--junit", help="also write JUnit XML here")
    p.add_argument("--fail-percent", type=float, default=0.0, dest="fail_percent", metavar="P",
                   help="exit 0 while at most P %% of the checks fail (default 0: any failure exits 1)")
    p.add_argument("--strict", action="store_true", help="warns count as failures")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_check)

    from . import tune as _tune
    _tune.add_parser(sub)

    p = sub.add_parser("cache", help="the reference cache: info | clear")
    p.add_argument("action", choices=["info", "clear"])
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_cache)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    from .runtime import keep_freed_memory

    keep_freed_memory()
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except UserError as exc:
        print(f"penumbra: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("penumbra: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
