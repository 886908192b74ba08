"""Suites: scenes × techniques × parameter grids × reference settings.

A suite file is TOML; every key is checked (unknown keys, wrong types, bad values are a
`SuiteError` "FILE: key.path: problem")::

    [suite]                       # optional table; these are the defaults
    size = 256                    # image width = height, pixels (8 … 4096)
    spp = 64                      # path-traced samples per pixel in all (spp / seeds a seed)
    seeds = 4                     # independent reference renders (≥ 2: the noise estimate)
    area_samples = 256            # stratified rays per pixel of the area-light oracle
    reference_seed = 0            # which realization of the reference noise (0 … 32767)

    [[case]]                      # one or more; each expands to scenes × techniques × grid
    scenes = ["box_on_plane", "my/scene.toml"]   # library names or paths (relative to
                                  # this file), or "*": every library scene. A record's
                                  # scene is the scene's `name` key: two different
                                  # scenes with one name in a suite are an error
    techniques = ["shadow_map"]   # registered names, or "*": every technique
    shading = "phong"             # optional: flat | gouraud | phong
    params = { pcf = 3 }          # optional: fixed technique parameters; a shadow map's
                                  # bias = "tuned" (slope_bias, normal_offset too) leaves it
                                  # to `penumbra tune`'s search on the scene (harness.tuned)
    tuned = ["bias", "slope_bias"]  # optional: the same as params = { bias = "tuned", … }
    [case.grid]                   # optional: the parameters to sweep (cartesian product)
    bias = [0.0, 0.001, 0.003]    # a list of values, or
    slope_bias = { start = 0.0, stop = 4.0, num = 5 }            # linspace, or
    resolution = { start = 64, stop = 1024, num = 5, log = true }  # geomspace (ints rounded)
    [case.scene_grid]             # optional: scene parameters to sweep (scenes.scene_params),
                                  # by key path, in product with the grid; each set is a
                                  # scene of its own (named "scene[path=value, …]")
    "objects.ball.rings" = [8, 16, 32]                  # numbers or a range table, or
    "lights.sun.direction" = [[0, -1, 0], [1, -1, 0]]   # whole vectors, or
    "lights.panel.u.0&lights.panel.v.2" = [0.5, 1, 2]   # linked keys: one axis, each
                                  # value set at every key (a square light's side)

Every parameter set is checked against each technique it is given to (unknown names and
bad values are errors); a technique given scenes it does not apply to is recorded as
skipped with the reason, like the default suite. The same value syntax is used on the
command line by `penumbra sweep --param name=a,b,c | name=start:stop:num[:log]`.
"""
from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from scenes import validation as v

from .tuned import TUNED, check_tunable, has_shadow_map, without_tuned

SUITE_KEYS = {"size": (int, 8, 4096), "spp": (int, 1, 1 << 20), "seeds": (int, 2, 64),
              "area_samples": (int, 1, 1 << 16), "reference_seed": (int, 0, (1 << 15) - 1)}
CASE_KEYS = {"scenes", "techniques", "shading", "params", "grid", "scene_grid", "tuned"}
RANGE_KEYS = {"start", "stop", "num", "log"}
MAX_GRID = 10_000  # parameter sets per case: a typo like num = 1e9 is an error, not a hang


class SuiteError(ValueError):
    """A problem in a suite file or a sweep's values: "FILE: key.path: problem"."""

    def __init__(self, file: str, key: str, problem: str):
        # one line even when a key or value holds a newline (control characters escaped)
        key, problem = v.printable(key), v.printable(problem)
        self.file, self.key, self.problem = file, key, problem
        super().__init__(v.one_line(file, key, problem))


@dataclass(frozen=True)
class Case:
    """One record to make: `scene` is a library name or a scene file path;
    `scene_params` the scene parameters set on it, ((key path, value), …) in the order
    given (scenes.scene_params; () for the scene as written)."""

    scene: str
    technique: str
    params: dict = field(default_factory=dict)
    shading: str = "phong"
    scene_params: tuple = ()


@dataclass(frozen=True)
class Suite:
    """cases; size (width = height) of every image; reference spp/seeds; oracle area
    samples; reference_seed (ReferenceSettings.seed); name (for the report)."""

    cases: tuple
    size: int = 256
    spp: int = 64
    seeds: int = 4
    area_samples: int = 256
    name: str = "default"
    reference_seed: int = 0


def case_key(case: Case) -> tuple:
    """A hashable identity of a case (for de-duplication and resuming)."""
    key = (case.scene, case.technique, tuple(sorted((k, repr(v)) for k, v in case.params.items())), case.shading)
    return key + ((tuple((k, repr(v)) for k, v in case.scene_params),) if case.scene_params else ())


def unique(cases) -> tuple:
    """Cases in first-seen order with duplicates dropped: two cases are the same when
    their parameters resolve to the same set (pcf = 1 given or left at its default)."""
    from rasterizer.techniques import TechniqueError, get

    seen: dict = {}
    for c in cases:
        try:
            resolved = get(c.technique).resolve(c.params)
        except TechniqueError:
            resolved = c.params  # reported where the case is checked
        seen.setdefault(case_key(Case(c.scene, c.technique, resolved, c.shading, c.scene_params)), c)
    return tuple(seen.values())


# --- values: lists and ranges ------------------------------------------------------------


def _known(keys, known, where: str, fail, listed=None) -> None:
    """`fail` at the first of `keys` not in `known` (validation.check_known's message)."""
    try:
        v.check_known(keys, known, where, listed)
    except v.Invalid as exc:
        fail(exc.key, exc.problem)


def expand_range(start, stop, num, log: bool, where) -> list:
    """num values from start to stop (inclusive), evenly or geometrically spaced; ints
    when start and stop are ints (rounded, duplicates dropped)."""
    for name, x in (("start", start), ("stop", stop)):
        if not v.is_number(x) or not math.isfinite(x):
            where(name, f"must be a finite number, got {x!r}")
    if not isinstance(num, int) or isinstance(num, bool) or not 1 <= num <= MAX_GRID:
        where("num", f"must be an integer from 1 to {MAX_GRID}, got {num!r}")
    if not isinstance(log, bool):
        where("log", f"must be true or false, got {log!r}")
    if log and (start <= 0 or stop <= 0):
        where("start", "log spacing needs start and stop > 0")
    if num == 1:
        values = [float(start)]
    elif log:
        values = [start * (stop / start) ** (i / (num - 1)) for i in range(num)]
    else:
        values = [start + (stop - start) * i / (num - 1) for i in range(num)]
    if isinstance(start, int) and isinstance(stop, int):
        return list(dict.fromkeys(int(round(v)) for v in values))
    return [float(v) for v in values]


def parse_values(text: str, where) -> list:
    """Command-line values: "a,b,c" (each a TOML scalar: 1, 0.5, true, "pcf") or
    "start:stop:num[:log]"."""
    text = text.strip()
    if not text:
        where("", "no values")
    if ":" in text and "," not in text:
        parts = text.split(":")
        if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] != "log"):
            where("", f"'{text}': a range is start:stop:num or start:stop:num:log")
        start, stop = (parse_scalar(p) for p in parts[:2])
        num = parse_scalar(parts[2])
        return expand_range(start, stop, num, len(parts) == 4, lambda k, p: where("", f"'{text}': {k} {p}"))
    return [parse_scalar(p) for p in text.split(",")]


def parse_scene_values(text: str, where) -> list:
    """Command-line values of a scene parameter: parse_values' "a,b,c" or
    "start:stop:num[:log]", or vectors "[0,4,1],[0,5,1]" (the text read as the items of
    a TOML array)."""
    if "[" not in text:
        return parse_values(text, where)
    try:
        return tomllib.loads(f"v = [{text}]")["v"]
    except tomllib.TOMLDecodeError:
        where("", f"'{text}': vectors are written [a,b,c],[d,e,f]")


def scene_axes(spec: dict, key: str, fail) -> list[list[tuple]]:
    """The axes of a scene grid ({key path: values}, TOML's dotted keys nested or
    quoted; "a&b" links two keys into one parameter): one axis per path, each value a
    ((path, value),) tuple."""
    from scenes import scene_params

    axes = []
    for path, values in _flat_paths(spec, key, fail):
        where = f"{key}.{path}"
        for link in scene_params.links(path):
            try:
                scene_params.split(link)
            except v.Invalid as exc:
                fail(where, exc.problem)
        axis = []
        for i, value in enumerate(values):
            try:
                value = scene_params.check_value(value, where)
            except v.Invalid as exc:
                fail(f"{where}[{i}]", exc.problem)
            axis.append(((path, value),))
        axes.append(list(dict.fromkeys(axis)))
    return axes


def _flat_paths(spec, key: str, fail, prefix: str = "") -> list[tuple[str, list]]:
    """(dotted path, values) of a scene grid table: nested tables are path components;
    a list, or a table with `start`, is an axis's values."""
    if not isinstance(spec, dict) or not spec:
        fail(key, "must be a table of \"key.path\" = values")
    out = []
    for name, value in spec.items():
        path = f"{prefix}.{name}" if prefix else name
        if isinstance(value, dict) and "start" not in value:
            out += _flat_paths(value, key, fail, path)
        elif isinstance(value, list) and value and all(isinstance(x, list) for x in value):
            out.append((path, value))  # vectors
        else:
            out.append((path, grid_values(value, f"{key}.{path}", fail)))
    return out


def scene_sets(axes) -> list[tuple]:
    """The scene parameter sets of `axes` (their product): ((path, value), …) each."""
    return [tuple(pair for value in combo for pair in value) for combo in itertools.product(*axes)] or [()]


def parse_scalar(text: str):
    """One command-line value: a TOML scalar (1, 0.5, true, "x"), else the bare word."""
    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string value (choices like "pcf")


# --- the suite file ------------------------------------------------------------------------


def load_suite(path) -> Suite:
    """Read and check a suite file; returns the expanded Suite (SuiteError on any
    problem, naming the file and the key)."""
    from rasterizer.passes import SHADING_MODES
    from rasterizer.techniques import TechniqueError, registry

    path = Path(path)
    name = str(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SuiteError(name, "", f"cannot read: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise SuiteError(name, "", f"not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SuiteError(name, "", f"not valid TOML: {exc}") from None

    def fail(key, problem):
        raise SuiteError(name, key, problem)

    _known(sorted(data), {"suite", "case"}, "", fail, ("suite", "case"))
    settings = data.get("suite", {})
    if not isinstance(settings, dict):
        fail("suite", "must be a table")
    _known(sorted(settings), {"name", *SUITE_KEYS}, "suite", fail, ("name", *SUITE_KEYS))
    options = {}
    for key, (kind, lo, hi) in SUITE_KEYS.items():
        if key in settings:
            value = settings[key]
            if not isinstance(value, kind) or isinstance(value, bool) or not lo <= value <= hi:
                fail(f"suite.{key}", f"must be an integer from {lo} to {hi}, got {value!r}")
            options[key] = value
    suite_name = settings.get("name", path.stem)
    if not isinstance(suite_name, str) or not suite_name.strip():
        fail("suite.name", f"must be a non-empty string, got {suite_name!r}")
    entries = data.get("case")
    if not isinstance(entries, list) or not entries:
        fail("case", "needs at least one [[case]] table")
    techniques = dict(registry())
    cases = []
    loaded: dict = {}  # scene ref -> (key of its first mention, Scene)
    for i, entry in enumerate(entries):
        cases.extend(_expand_case(entry, f"case[{i}]", path, techniques, SHADING_MODES, TechniqueError, fail,
                                  loaded))
    clash = name_clash(scene for _, scene in loaded.values())
    if clash is not None:
        where = {id(scene): key for key, scene in loaded.values()}
        fail(where[id(clash[0])], f"{clash[0].path}: name: {_clash_problem(*clash)}")
    return Suite(unique(cases), name=suite_name, **options)


def _names(value, key, known, fail, what) -> list:
    if value == "*":
        return sorted(known)
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        fail(key, f"must be \"*\" or a non-empty list of {what} names")
    return value


def _expand_case(entry, key, path: Path, techniques, shading_modes, technique_error, fail, loaded: dict) -> list:
    from rasterizer.techniques import get as get_technique

    from scenes import SceneError, library, load

    if not isinstance(entry, dict):
        fail(key, "must be a table")
    _known(sorted(entry), CASE_KEYS, key, fail)
    for k in ("scenes", "techniques"):
        if k not in entry:
            fail(f"{key}.{k}", "missing")
    library_names = [n for n, _ in library()]
    scene_list = _names(entry["scenes"], f"{key}.scenes", library_names, fail, "scene")
    scenes = []
    for j, s in enumerate(scene_list):
        ref = s if s in library_names else str((path.parent / s).resolve()) if is_scene_file(s) else None
        if ref is None:
            fail(f"{key}.scenes[{j}]", f"'{s}' is neither a library scene nor a .toml or .xml path")
        if ref not in loaded:
            try:
                loaded[ref] = (f"{key}.scenes[{j}]", load(ref, width=8, height=8))  # now, not in a worker
            except SceneError as exc:
                fail(f"{key}.scenes[{j}]", str(exc))
        scenes.append(ref)
    tech_list = _names(entry["techniques"], f"{key}.techniques", techniques, fail, "technique")
    for j, t in enumerate(tech_list):
        if t not in techniques and "+" in t:
            try:
                techniques[t] = get_technique(t)  # reflection+shadow
            except technique_error as exc:
                fail(f"{key}.techniques[{j}]", str(exc))
        if t not in techniques:
            fail(f"{key}.techniques[{j}]", f"unknown technique '{t}' (known: {', '.join(sorted(techniques))})")
    shading = entry.get("shading", "phong")
    if shading not in shading_modes:
        fail(f"{key}.shading", f"must be one of {', '.join(shading_modes)}, got {shading!r}")
    params = entry.get("params", {})
    if not isinstance(params, dict):
        fail(f"{key}.params", "must be a table of parameter = value")
    grid = entry.get("grid", {})
    if not isinstance(grid, dict):
        fail(f"{key}.grid", "must be a table of parameter = values")
    axes = []
    for name, spec in grid.items():
        axes.append([(name, v) for v in grid_values(spec, f"{key}.grid.{name}", fail)])
    variants = scene_sets(scene_axes(entry["scene_grid"], f"{key}.scene_grid", fail)) \
        if "scene_grid" in entry else [()]
    for ref in scenes if variants != [()] else ():
        for sp in variants:  # each variant loads now (a bad value is the loader's one line)
            try:
                load(ref, width=8, height=8, params=sp)
            except SceneError as exc:
                fail(f"{key}.scene_grid", str(exc))
    tuned = entry.get("tuned", [])
    if not isinstance(tuned, list) or not all(isinstance(n, str) for n in tuned):
        fail(f"{key}.tuned", f"must be a list of parameter names, got {tuned!r}")
    for name in tuned:
        if name in grid:
            fail(f"{key}.tuned", f"'{name}' is both tuned and a grid axis")
        if name in params and params[name] != TUNED:
            fail(f"{key}.tuned", f"'{name}' is both tuned and set in params (= {params[name]!r})")
    params = {**params, **{name: TUNED for name in tuned}}
    sets = [dict(params, **dict(combo)) for combo in itertools.product(*axes)] if axes else [dict(params)]
    total = len(sets) * len(variants) * len(scenes) * len(tech_list)
    if total > MAX_GRID:
        fail(f"{key}.grid", f"{total} cases: more than {MAX_GRID}")
    # "tuned" applies to the techniques with a shadow map; the others run without it (an
    # error only when none of the case's techniques has one, or a name is not tunable)
    with_map = [t for t in tech_list if has_shadow_map(t)]
    if not with_map and any(v == TUNED for p in sets for v in p.values()):
        fail(f"{key}.tuned" if tuned else f"{key}.params",
             f"only shadow_map's bias parameters can be tuned; none of {', '.join(tech_list)} has a shadow map")
    out = []
    for t in tech_list:
        for p in sets:
            if t not in with_map:
                p = without_tuned(p)
            why = check_tunable(t, p)
            if why:
                fail(f"{key}.tuned" if tuned else f"{key}.params", f"technique '{t}': {why}")
            try:
                techniques[t].resolve(without_tuned(p))
            except technique_error as exc:
                where = f"{key}.grid" if any(k in grid for k in p) else f"{key}.params"
                fail(where, f"technique '{t}': {exc}")
            out += [(t, p)]
    return [Case(s, t, p, shading, sp) for s in scenes for sp in variants for t, p in out]



def grid_values(spec, key, fail) -> list:
    """The values of one grid axis: a non-empty list of scalars or a range table."""
    if isinstance(spec, list):
        if not spec:
            fail(key, "empty list")
        for i, value in enumerate(spec):
            if isinstance(value, (dict, list)):
                fail(f"{key}[{i}]", "must be a number, string or boolean")
            if isinstance(value, float) and not math.isfinite(value):
                fail(f"{key}[{i}]", f"must be finite, got {value!r}")
        return list(dict.fromkeys(spec))
    if isinstance(spec, dict):
        _known(sorted(spec), RANGE_KEYS, key, fail, ("start", "stop", "num", "log"))
        for k in ("start", "stop", "num"):
            if k not in spec:
                fail(f"{key}.{k}", "missing")
        return expand_range(spec["start"], spec["stop"], spec["num"], spec.get("log", False),
                            lambda k, p: fail(f"{key}.{k}" if k else key, p))
    fail(key, "must be a list of values or a {start, stop, num[, log]} table")


def fingerprint(suite: Suite) -> str:
    """A short hash of everything that changes a suite's records (for --resume)."""
    import hashlib
    import json

    body = json.dumps({"cases": [list(map(str, case_key(c))) for c in suite.cases], "size": suite.size,
                       "spp": suite.spp, "seeds": suite.seeds, "area_samples": suite.area_samples,
                       **({"reference_seed": suite.reference_seed} if suite.reference_seed else {})},
                      sort_keys=True)
    return hashlib.sha256(body.encode()).hexdigest()[:16]


def is_scene_file(ref: str) -> bool:
    """Whether a scene reference is a file path (a .toml scene or a Mitsuba .xml), not a
    library name."""
    return ref.endswith(".toml") or ref.lower().endswith(".xml")


def display_name(scene_ref: str) -> str:
    """The scene name records carry: the scene's `name` key (a library name as is: a
    library scene's name is its file stem, the loader enforces it). A file whose name
    cannot be read here (the loader reports why) falls back to its stem."""
    if scene_ref.lower().endswith(".xml"):
        return Path(scene_ref).stem  # an imported scene's name (scenes.mitsuba_xml)
    if not scene_ref.endswith(".toml"):
        return scene_ref
    try:
        name = tomllib.loads(Path(scene_ref).read_text(encoding="utf-8")).get("name")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        name = None
    return name if isinstance(name, str) and name.strip() else Path(scene_ref).stem


def case_scene_name(case: Case) -> str:
    """The scene name a case's record carries: display_name, with the case's scene
    parameters in brackets (scenes.scene_params.variant_name) for a variant."""
    from scenes.scene_params import variant_name

    name = display_name(case.scene)
    return variant_name(name, case.scene_params) if case.scene_params else name


def _content_key(scene) -> str:
    """A hash of what a renderer reads of `scene`, not where its files are: two copies of
    one scene in two folders are the same scene."""
    import dataclasses

    from .ground_truth import scene_hash

    env = scene.environment
    if env is not None:
        env = dataclasses.replace(env, path=None)
    return scene_hash(dataclasses.replace(scene, path=None, environment=env))


def name_clash(scenes) -> tuple | None:
    """(scene, other) for the first two loaded scenes of `scenes` (an iterable of
    Scene) that share a name but differ in content; None when the names identify them."""
    first: dict = {}  # name -> (scene, content key)
    for scene in scenes:
        key = _content_key(scene)
        other, other_key = first.setdefault(scene.name, (scene, key))
        if other_key != key:
            return scene, other
    return None


def _clash_problem(scene, other) -> str:
    return (f"\"{scene.name}\" is also the name of {other.path}, a different scene "
            f"(the scenes of one run need distinct names)")


def check_names(scenes) -> None:
    """SuiteError "FILE: name: …" naming both files when two different scenes among the
    loaded `scenes` share a name (records, the report and check know a scene by it)."""
    clash = name_clash(scenes)
    if clash is not None:
        scene, other = clash
        raise SuiteError(str(scene.path), "name", _clash_problem(scene, other))


__all__ = ["Case", "Suite", "SuiteError", "load_suite", "parse_values", "parse_scalar", "parse_scene_values",
           "scene_axes", "scene_sets", "grid_values", "case_key", "unique",
           "fingerprint", "display_name", "case_scene_name", "check_names", "name_clash"]
