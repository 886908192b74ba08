"""The `penumbra` command line (also `python -m harness`).

User mistakes (missing or bad files, bad values, unknown names) print one line on
stderr and exit with code 2; nothing is written. Every command takes `--json`.

The parser and `main` live here with the smaller commands (render, doctor, reference,
compare, stress, check, cache); the larger ones have their own modules — cli_scenes,
cli_bench, cli_run (run, sweep), cli_tune — and cli_common holds what they share.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional, Sequence

from .cli_bench import cmd_bench
from .cli_convert import cmd_convert
from .cli_common import (ArgParser, UserError, activate_mitsuba, check_size, ground_truth_settings, load_scene,
                         check_image_out, ground_truth_progress, out_dir, parse_params, print_result, reference_cache,
                         scene_param_values, technique_error, warn_degenerate)
from .cli_run import cmd_run, cmd_sweep
from .cli_scenes import cmd_scenes
from .cli_diff import add_parser as add_diff_parser
from .cli_tune import add_parser as add_tune_parser

EXIT_USAGE = 2


# --- commands ----------------------------------------------------------------------


def cmd_render(args) -> int:
    out = check_image_out(args.out)
    check_size(args)
    scene = load_scene(args.scene, args.width, args.height, args)  # a bad file fails before the rasterizer loads
    from rasterizer import TechniqueError, render

    from .images import write_image

    try:
        frame = render(scene, args.technique, parse_params(args.param), args.shading)
    except TechniqueError as exc:
        raise technique_error(exc, args.technique) from None
    try:
        write_image(out, frame.color, args.exposure)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot write ({exc.strerror or exc})") from None
    result = {"out": str(out), "time_s": frame.time_s, "passes": frame.passes}
    return print_result(args, result, f"wrote {out} ({scene.camera.width}×{scene.camera.height}, {args.technique}, "
                                      f"{args.shading} shading) in {frame.time_s['total'] * 1e3:.1f} ms")


def cmd_export(args) -> int:
    out = Path(args.output)
    if out.suffix.lower() != ".xml":
        raise UserError(f"{args.output}: must end in .xml")
    if out.is_dir():
        raise UserError(f"{args.output}: is a directory")
    check_size(args)
    if not 1 <= args.spp <= 1 << 20:
        raise UserError(f"--spp {args.spp}: must be between 1 and {1 << 20}")
    scene = load_scene(args.scene, args.width, args.height, args)
    activate_mitsuba()
    from .export import export_scene

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        result = export_scene(scene, out, args.spp)
    except OSError as exc:
        raise UserError(f"{args.output}: cannot write ({exc.strerror or exc})") from None
    notes = "".join(f"\n  approximated: {n}" for n in result["substitutions"])
    return print_result(args, result, f"wrote {out} ({len(scene.objects)} objects, {len(result['files'])} files "
                                      f"beside it){notes}")


def cmd_doctor(args) -> int:
    from .variant import doctor_info

    _, choice = activate_mitsuba()
    info = doctor_info(choice)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for key, value in info.items():
            print(f"{key:<16} {value}")
    return 0


def cmd_reference(args) -> int:
    from .reference import reference

    check_size(args)
    scene = load_scene(args.scene, args.width, args.height, args)
    settings = ground_truth_settings(args)
    mi, _ = activate_mitsuba()
    with ground_truth_progress(args):
        ref = reference(mi, scene, settings, reference_cache())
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
    check_size(args)
    scene = load_scene(args.scene, args.width, args.height, args)
    settings = ground_truth_settings(args)
    params = parse_params(args.param)
    from rasterizer import TechniqueError
    from rasterizer.techniques import get

    from .compare import compare
    from .plan import with_scene_fields

    try:
        get(args.technique).resolve(params)  # a bad technique or parameter fails before Mitsuba starts
    except TechniqueError as exc:
        raise technique_error(exc, args.technique) from None
    out = out_dir(args.out) if args.out is not None else None
    mi, _ = activate_mitsuba()
    maps: dict = {}
    with ground_truth_progress(args):
        record, frame, ref, orc = compare(mi, scene, scene.name, args.technique, params, args.shading, settings,
                                          reference_cache(), maps=maps)
    record = with_scene_fields(record, scene_param_values(args))  # as a run's record of the variant
    warn_degenerate([record])
    pictures = None
    if out is not None:
        from .compare import record_images
        from .compare_images import write_comparison

        try:
            pictures = write_comparison(out, record_images(scene, frame, ref, orc, maps))
        except OSError as exc:
            raise UserError(f"--out {out}: cannot write ({exc.strerror or exc})") from None
    if args.json:
        print(json.dumps(record if pictures is None else {**record, "pictures": {"dir": str(out), **pictures}},
                         indent=2, allow_nan=False))
    else:
        _print_record(record)
        if pictures is not None:
            print(f"pictures in {out}: {', '.join(pictures['files'])}")
    return 0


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


def cmd_stress(args) -> int:
    """The numerical stability suite: every case with its bound; exit 1 when one breaks."""
    from .cache import ReferenceCache
    from .stress import StressContext, run_stress, write_stress

    out = out_dir(args.out)
    size = args.size or (64 if args.quick else 128)
    if not 16 <= size <= 1024:
        raise UserError(f"--size {size}: must be between 16 and 1024")
    mi, _ = activate_mitsuba()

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

    cache = reference_cache()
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
    p.add_argument("--approximate", action="store_true",
                   help="a Mitsuba XML scene: substitute what penumbra cannot draw (listed) instead of failing")
    _scene_param_arg(p)


def _scene_param_arg(p) -> None:
    p.add_argument("--scene-param", action="append", default=[], dest="scene_param", metavar="KEY.PATH=V",
                   help="a scene value set by its TOML key path, e.g. objects.ball.rings=8 or "
                        "lights.sun.direction=[0,-1,0] (repeatable; the scene is then named with them)")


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
    parser = ArgParser(prog="penumbra", description="How wrong, and how fast, is each real-time rendering technique?")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgParser)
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

    p = sub.add_parser("bench", help="benchmarks (raster | techniques | ground-truth | suite)")
    p.add_argument("what", help="raster: rasterizer throughput; techniques: 512² render per technique and a "
                                "shadow-map bias sweep; ground-truth: Mitsuba reference and oracles; suite: "
                                "whole runs of the default suite (cold, FLIP's share, warm) and each "
                                "process's peak memory")
    p.add_argument("--res", type=int, help="image size (default: 1024 for raster, 512 for the others)")
    p.add_argument("--repeats", type=int, help="frames per row, medians (default 10; ground-truth: at most 5 "
                                               "renders; suite: rounds of three runs, default 1)")
    p.add_argument("--case", action="append", help="only this case (repeatable)")
    p.add_argument("--peer", action="store_true",
                   help="also draw the same meshes with Mesa's llvmpipe (OpenGL through moderngl, "
                        "pip install 'penumbra[peer]') and print penumbra / llvmpipe ratios")
    p.add_argument("--jobs", type=int, help="bench suite: the runs' worker processes (default: the cores)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("export", help="a scene as Mitsuba 3 XML (PLY meshes beside it), to open in Mitsuba")
    p.add_argument("scene", metavar="SCENE", help="library scene name or path to a scene .toml")
    p.add_argument("output", metavar="OUT.xml")
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--spp", type=int, default=64, help="the sensor's sample count (default 64)")
    p.add_argument("--approximate", action="store_true", help="as render's (a Mitsuba XML SCENE)")
    _scene_param_arg(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("convert", help="an EXR as an sRGB PNG (at an exposure) or an EXR, or its numbers (--json)")
    p.add_argument("input", metavar="IN", help="a linear .exr (e.g. `penumbra reference`'s mean.exr)")
    p.add_argument("output", metavar="OUT", nargs="?", help=".png (sRGB, tone mapped as render's) or .exr")
    p.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops (default 0)")
    p.add_argument("--json", action="store_true", help="the image's numbers (size, min/mean/median/max per channel "
                                                       "and of luminance, NaN/Inf/negative counts) as JSON")
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("doctor", help="Mitsuba variant, LLVM, threads, and why")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser("reference", help="the Mitsuba path-traced reference of a scene (cached)")
    p.add_argument("scene", help="library scene name or path to a scene .toml")
    _scene_param_arg(p)
    _ground_truth_args(p)
    p.set_defaults(func=cmd_reference)

    p = sub.add_parser("compare", help="one record: a technique against the ground truth")
    _technique_args(p)
    _ground_truth_args(p)
    p.add_argument("--out", metavar="DIR", help="also write the pictures: the image, the reference, |test − "
                                                "reference|, the FLIP map (EXR and PNG), the shadow classes")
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
    p.add_argument("--scene-param", action="append", default=[], dest="scene_param", metavar="KEY.PATH=VALUES",
                   help="swept scene value by its TOML key path: objects.ball.rings=8,16,32, "
                        "lights.key.position.1=2:6:5, lights.sun.direction=[0,-1,0],[1,-1,0]; linked keys "
                        "'a&b=VALUES' set both to each value (repeatable: in the product; each set is a scene "
                        "of its own)")
    p.add_argument("--shading", default="phong", metavar="MODES",
                   help="flat, gouraud or phong, or a list of them to sweep: flat,gouraud,phong (default phong)")
    p.add_argument("--size", type=int, default=256, help="image width = height (default 256)")
    p.add_argument("--spp", type=int, default=64,
                   help="reference samples per pixel in all, split over the seeds (default 64)")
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

    add_diff_parser(sub)
    add_tune_parser(sub)

    p = sub.add_parser("cache", help="the reference cache: info | clear")
    p.add_argument("action", choices=["info", "clear"])
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_cache)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    from .runtime import keep_freed_memory

    keep_freed_memory()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except UserError as exc:
        if "--json" in argv:  # the caller reads stdout as JSON, errors included
            print(json.dumps(exc.fields()))
        else:
            print(f"penumbra: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("penumbra: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `penumbra scenes | head`: the reader has what it wanted
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
