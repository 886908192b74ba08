"""The `penumbra` command line (also `python -m harness`).

User mistakes (missing or bad files, bad values, unknown names) print one line on
stderr and exit with code 2; nothing is written. Every command takes `--json`.
"""
from __future__ import annotations

import argparse
import json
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


def cmd_scenes(args) -> int:
    from scenes import SceneError, library, load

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
    if not -64.0 <= args.exposure <= 64.0:
        raise UserError(f"--exposure {args.exposure:g}: must be a number of stops between -64 and 64")


def cmd_bench(args) -> int:
    from .bench import CASES, MODES, bench_raster

    if args.what != "raster":
        raise UserError(f"bench: unknown benchmark '{args.what}' (known: raster)")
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


# --- parser ------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="penumbra", description="How wrong, and how fast, is each real-time rendering technique?")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("scenes", help="list the scene library")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_scenes)

    p = sub.add_parser("render", help="render one scene with the rasterizer")
    p.add_argument("scene", help="library scene name or path to a scene .toml")
    p.add_argument("--technique", default="forward")
    p.add_argument("--param", action="append", default=[], metavar="K=V", help="technique parameter (repeatable)")
    p.add_argument("--shading", default="phong", choices=["flat", "gouraud", "phong"])
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops (default 0)")
    p.add_argument("--out", required=True, help="output .png (sRGB) or .exr (linear)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("bench", help="benchmarks (raster)")
    p.add_argument("what", help="raster")
    p.add_argument("--res", type=int, default=1024)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--case", action="append", help="only this case (repeatable)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)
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
