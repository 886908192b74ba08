"""What the `penumbra` commands share: the one-line user error, the argument parser that
raises it, and the checks and loaders every command applies to its arguments (scenes,
--param pairs, sizes, --jobs, --out folders, ground-truth settings), the Mitsuba set-up
and the reference cache.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
from pathlib import Path
from typing import Optional, Sequence


class UserError(Exception):
    """A mistake in what the user asked for: reported as one line, exit code 2 (with
    --json, as {"error", "file", "key"} on stdout). `file` and `key` name where the
    mistake is, when it is in a file; by default those of the scene or suite error it
    was raised from (their .file and .key)."""

    def __init__(self, message: str, file: Optional[str] = None, key: Optional[str] = None):
        super().__init__(message)
        self.file, self.key = file, key

    def fields(self) -> dict:
        """{"error": the line, "file": …, "key": …} (None where not known)."""
        cause = self.__cause__ or self.__context__
        file = self.file if self.file is not None else getattr(cause, "file", None)
        key = self.key if self.key is not None else getattr(cause, "key", None)
        return {"error": str(self), "file": None if file is None else str(file), "key": key or None}


class ArgParser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump) and exit code 2."""

    def error(self, message: str):
        # main() adds "penumbra: error: "; name the subcommand only ("render: ...")
        where = self.prog.removeprefix("penumbra").strip()
        raise UserError(f"{where}: {message}" if where else message)


def print_result(args, result: dict, text: str) -> int:
    """What a command prints at the end: `result` as JSON with --json, else `text`.
    Returns exit code 0."""
    print(json.dumps(result, indent=2) if args.json else text)
    return 0


def load_scene(name: str, width: Optional[int] = None, height: Optional[int] = None, args=None):
    """A library scene or scene file (optionally at another size); a SceneError is a
    UserError. `args.approximate` (where the command has it): a Mitsuba XML scene's
    undrawable parts substituted instead of failing, each listed on stderr."""
    from scenes import SceneError, load

    approximate = bool(getattr(args, "approximate", False))
    params = scene_param_values(args)
    try:
        scene = load(name, width=width, height=height, approximate=approximate, params=params)
        if approximate and "approximated: " in scene.purpose:
            for note in scene.purpose.split("approximated: ", 1)[1].split("; "):
                print(f"note: {name}: approximated: {note}", file=sys.stderr)
        return scene
    except SceneError as exc:
        raise UserError(str(exc)) from None


def scene_param_lists(pairs: Sequence[str], example: str = "objects.ball.rings=8") -> dict:
    """--scene-param KEY.PATH=VALUES … → {path: [value, …]} (suite.parse_scene_values:
    a,b,c, start:stop:num[:log] or vectors [a,b,c],[d,e,f]); UserError naming the argument."""
    from .suite import SuiteError, parse_scene_values

    out: dict = {}
    for path, text in parse_params(pairs, "--scene-param", f"key.path=values (e.g. {example})").items():

        def where(_key, problem, path=path):
            raise SuiteError("--scene-param", path, problem)
        try:
            out[path] = parse_scene_values(text, where)
        except SuiteError as exc:
            raise UserError(str(exc)) from None
    return out


def scene_param_values(args) -> tuple:
    """--scene-param KEY.PATH=V … (where the command has it) as ((path, value), …): one
    value each (a number, or a vector [a,b,c])."""
    out = []
    for path, values in scene_param_lists(getattr(args, "scene_param", None) or ()).items():
        if len(values) != 1:
            raise UserError(f"--scene-param {path}: one value here (penumbra sweep --scene-param sweeps several)")
        out.append((path, tuple(values[0]) if isinstance(values[0], list) else values[0]))
    return tuple(out)


@contextlib.contextmanager
def ground_truth_progress(args):
    """While Mitsuba renders a reference or oracles, one line on stderr per seed and
    oracle as it finishes (harness.reference's INFO log); nothing with --json."""
    logger = logging.getLogger("harness.reference")
    if getattr(args, "json", False):
        yield
        return
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("  %(message)s"))
    logger.addHandler(handler)
    level, logger.level = logger.level, logging.INFO
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


def technique_error(exc, technique: str) -> UserError:
    """A rasterizer.TechniqueError as the CLI argument it is about: `--param NAME` for a
    parameter, `--technique NAME` for the technique itself."""
    where = f"--param {exc.param}" if getattr(exc, "param", None) else f"--technique {technique}"
    return UserError(f"{where}: {exc}", key=where)


def parse_params(pairs: Sequence[str], flag: str = "--param", form: str = "key=value") -> dict:
    """`flag` key=value pairs (--param by default) → {key: value text}; UserError for a
    pair without "=" (expected `form`) or a key given twice."""
    params = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise UserError(f"{flag} {pair!r}: expected {form}")
        if key in params:
            raise UserError(f"{flag} {key}: given twice")
        params[key] = value
    return params


def check_size(args) -> None:
    """--width and --height (and --exposure, where the command has it) in range."""
    for key in ("width", "height"):
        value = getattr(args, key)
        if value is not None and not 1 <= value <= 8192:
            raise UserError(f"--{key} {value}: must be between 1 and 8192")
    # 2.0**exposure overflows (a traceback) past ~1024 stops; nan/inf make no image
    if hasattr(args, "exposure") and not -64.0 <= args.exposure <= 64.0:
        raise UserError(f"--exposure {args.exposure:g}: must be a number of stops between -64 and 64")


def activate_mitsuba():
    """Choose the Mitsuba variant (PENUMBRA_VARIANT overrides) and activate it; must run
    before anything imports mitsuba or drjit. Returns (mitsuba module, VariantChoice)."""
    from .variant import activate, choose_variant

    try:
        choice = choose_variant()
    except ValueError as exc:
        raise UserError(str(exc)) from None
    return activate(choice), choice


def ground_truth_settings(args):
    """The ReferenceSettings of --spp, --seeds and --area-samples."""
    from .reference import ReferenceSettings

    for key in ("spp", "seeds", "area_samples"):
        value = getattr(args, key, None)
        if value is not None and not 1 <= value <= 1 << 20:
            raise UserError(f"--{key.replace('_', '-')} {value}: must be between 1 and {1 << 20}")
    if args.seeds < 2:
        raise UserError(f"--seeds {args.seeds}: need at least 2 independent renders for the noise estimate")
    return ReferenceSettings(spp=max(args.spp, args.seeds), seeds=args.seeds, area_samples=args.area_samples)


def reference_cache():
    """The reference cache (PENUMBRA_CACHE, else the default root)."""
    from .cache import ReferenceCache

    return ReferenceCache()


def warn_degenerate(records: list) -> None:
    """One warning line on stderr per scene whose comparison measures nothing."""
    scenes: dict = {}
    for r in records:
        if r.get("degenerate"):
            scenes.setdefault((r["scene"], r["degenerate"]), []).append(r)
    for (scene, reason), found in scenes.items():
        count = f" ({len(found)} records)" if len(found) > 1 else ""
        print(f"warning: {scene}: degenerate comparison{count}: {reason}; `penumbra check` fails it "
              "unless a threshold says allow_degenerate = true", file=sys.stderr)


def check_jobs(args) -> int:
    """--jobs, default the cores, in range."""
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    if not 1 <= jobs <= 64:
        raise UserError(f"--jobs {jobs}: must be between 1 and 64")
    return jobs


def check_image_out(path: str, flag: str = "--out") -> Path:
    """An output image path: .png or .exr, not a directory, under a folder (or a path
    that can become one)."""
    from .images import IMAGE_SUFFIXES

    out = Path(path)
    where = f"{flag} {path}" if flag else str(path)
    if out.suffix.lower() not in IMAGE_SUFFIXES:
        raise UserError(f"{where}: must end in .png or .exr")
    if out.exists() and out.is_dir():
        raise UserError(f"{where}: is a directory")
    _check_can_make(out.parent, where)
    return out


def _check_can_make(folder: Path, where: str) -> None:
    """`folder` exists as a folder or can be made: its nearest existing ancestor is one."""
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if folder.exists() and not folder.is_dir():
        raise UserError(f"{where}: {folder} is not a folder")


def out_dir(path: str) -> Path:
    """--out as a folder (made later, by the command); an existing file, or one where a
    folder above it would have to be, is a UserError."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: is not a folder")
    _check_can_make(out, f"--out {out}")
    return out
