"""Scene files: TOML in, a validated `scenes.model.Scene` out.

Format (every key is checked: unknown keys, missing required keys, wrong types, NaN/Inf,
magnitudes above 1e12 (`validation.MAX_MAGNITUDE`) and out-of-range values are errors;
ints are accepted where floats are, bools never; vectors are lists of 3 numbers unless
stated)::

    name = "box_on_plane"        # required; must equal the file stem for library scenes
    purpose = "one line"         # required, one line
    features = ["planar_receiver", "point_light"]   # optional: computed from the content
                                 #   (scenes.features.infer_features); if given, it must
                                 #   equal that set (any order), or the load fails
    ambient = [0.0, 0.0, 0.0]    # optional, >= 0

    [camera]                     # required
    origin = [0, 4, 8]           # required
    target = [0, 0, 0]           # required, != origin
    up = [0, 1, 0]               # optional, non-zero, not parallel to target - origin
    fov_y = 45                   # required, degrees, in [0.001, 180)
    near = 0.1                   # required, > 0
    far = 100                    # required, > near
    width = 256                  # required, int in [1, 8192] (load() may override)
    height = 256                 # required, int in [1, 8192]

    [materials.NAME]             # at least one; NAME is what objects refer to
    albedo = [0.8, 0.8, 0.8]     # required unless texture, each in [0, 1]
    texture = { type = "file", file = "wood.png" }   # optional albedo texture instead
                                 #   of albedo (scenes.textures): type file | checker
                                 #   (size, squares, color_a, color_b), filter
                                 #   trilinear | bilinear | nearest, wrap repeat |
                                 #   clamp | mirror; objects using it need texture
                                 #   coordinates (plane, box, mesh files with UVs)
    specular = [0, 0, 0]         # optional, >= 0
    exponent = 1                 # optional, Blinn-Phong exponent, > 0
    mirror = [0, 0, 0]           # optional, mirror reflectance, each in [0, 1]

    [[lights]]                   # optional list; needs lights or an environment
    type = "point"               # position, intensity (W/sr, >= 0)
         | "spot"                # position, exactly one of target | direction,
                                 #   intensity, cutoff_angle in (0, 90],
                                 #   beam_width in [0, cutoff_angle] (default 0.75·cutoff)
         | "directional"         # direction (travel direction, non-zero), irradiance
         | "rect"                # position (centre), u, v (edge vectors, not parallel;
                                 #   emits towards u × v), radiance
         | "sphere"              # position, radius > 0, radiance
    name = "key"                 # optional

    [[objects]]                  # at least one
    name = "floor"               # required, unique
    shape = "plane"              # required: see scenes.shapes (plane, box, sphere,
                                 #   icosphere, cylinder, torus, stairs, mesh)
    material = "NAME"            # required, a [materials.NAME]
    role = "auto"                # optional: auto | occluder | receiver | both
    translate = [0, 0, 0]        # optional
    rotate = [0, 0, 0]           # optional, degrees: X, then Y, then Z (M = T·Rz·Ry·Rx·S)
    scale = 1                    # optional, a number or a vector, no zero component
    size = [10, 10]              # ...the shape's parameters inline; `file` of a mesh
                                 #   is relative to this TOML file

    [environment]                # optional distant environment (equirectangular)
    type = "sky"                 # sun_direction (towards the sun), sun_radiance,
                                 #   sun_angular_radius_deg in (0, 90), zenith, horizon,
                                 #   ground (see scenes.envmaps.sky for defaults)
         | "checker"             # squares_u, squares_v (ints >= 1), color_a, color_b
         | "file"                # file = "sky.exr" (relative to this TOML file)
    width = 256                  # sky/checker only: map size, width >= 2, height >= 3
    height = 128
    scale = 1.0                  # optional radiance scale, > 0

Errors are `SceneError`, one line: ``<file>: <key.path>: <problem>`` (key paths like
``objects[2].size``, ``lights[0].intensity``, ``materials.floor.albedo``), or
``<file>: <problem>`` when no key applies (syntax errors, bad encoding).
"""
from __future__ import annotations

import dataclasses
import os
import tomllib
from pathlib import Path
from types import MappingProxyType
from typing import Any, Callable, Mapping, Optional, Sequence, Union

import numpy as np

from . import scene_params, shapes
from . import validation as v
from .environment import parse_environment
from .features import infer_features
from .model import (
    FEATURES, Camera, DirectionalLight, Material, Object, PointLight,
    RectLight, Scene, SphereLight, SpotLight, Texture,
)
from .textures import file_texture, parse_texture, texture_mean

#: Where the built-in scenes live.
LIBRARY_DIR = Path(__file__).resolve().parent / "library"

ROLES = ("auto", "occluder", "receiver", "both")
LIGHT_TYPES = ("point", "spot", "directional", "rect", "sphere")


class SceneError(Exception):
    """A bad scene file. `str()` is one line: ``<file>: <key>: <problem>`` (or
    ``<file>: <problem>`` without a key); the parts are `file`, `key`, `problem`."""

    def __init__(self, file: str, key: str, problem: str):
        # one line even for a key like "a\nb" (TOML quoted keys may hold any character)
        self.file, self.key = str(file), v.printable(key)
        self.problem = " ".join(str(problem).split())
        super().__init__(self.file, key, self.problem)  # picklable: args rebuild it

    def __str__(self) -> str:
        return v.one_line(self.file, self.key, self.problem)


# --- public entry points ---------------------------------------------------------


def library() -> list[tuple[str, Path]]:
    """The built-in scenes as (name, path of the TOML), sorted by name."""
    return sorted((p.stem, p) for p in LIBRARY_DIR.glob("*.toml"))


def load(path_or_name: Union[str, os.PathLike], width: Optional[int] = None, height: Optional[int] = None,
         approximate: bool = False, params: Sequence[tuple[str, Any]] = ()) -> Scene:
    """Load and validate a scene: a TOML path, a Mitsuba 3 XML file (scenes.mitsuba_xml;
    `approximate`: substitute what cannot be drawn instead of failing), or a library
    name like ``box_on_plane``.

    `width` / `height` override the camera's image size. `params`: scene parameters,
    ((key path, value), …) set in the TOML document before it is validated
    (scenes.scene_params; the scene is then named `scene_params.variant_name`). Every
    problem with the file (or the overrides) raises `SceneError`.
    """
    text = os.fspath(path_or_name)
    if text.lower().endswith(".xml") and Path(text).is_file():
        if params:
            raise SceneError(text, params[0][0], "scene parameters need a TOML scene (they set keys of its file)")
        return _load_xml(Path(text), width, height, approximate)
    path = _resolve(path_or_name)
    try:
        data = _read_toml(path)
        if not params:
            return _scene(data, path, {"width": width, "height": height})
        data = {k: x for k, x in scene_params.apply(data, params).items() if k != "features"}
        scene = _scene(data, path, {"width": width, "height": height})
        return dataclasses.replace(scene, name=scene_params.variant_name(scene.name, params))
    except v.Invalid as exc:
        raise SceneError(str(path), exc.key, exc.problem) from None
    except Exception as exc:  # a bug must still read as one line naming the file
        raise SceneError(str(path), "", f"internal error: {type(exc).__name__}: {exc}") from exc


#: What a scene argument can be, for the errors about one that is not.
SCENE_ARGUMENT = ("a scene is a library scene's name (`penumbra scenes` lists them), a .toml scene file or a "
                  "Mitsuba 3 .xml scene")

#: Mesh file suffixes (trimesh reads them): a scene's objects may use them, a scene is not one.
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")


def _not_a_scene(text: str, path: Path) -> Optional[str]:
    """Why an existing `path` cannot be a scene argument (None: it may be one)."""
    suffix = path.suffix.lower()
    if path.is_dir():
        return f"is a directory; {SCENE_ARGUMENT}"
    if suffix in MESH_SUFFIXES:
        return (f"is a mesh file, not a scene; {SCENE_ARGUMENT} — a scene's [[objects]] entry can use it "
                f'(shape = "mesh", file = "{path.name}")')
    return None


def _load_xml(path: Path, width: Optional[int], height: Optional[int], approximate: bool) -> Scene:
    from .mitsuba_xml import XmlError, load_xml

    try:
        for key, value in (("width", width), ("height", height)):
            if value is not None:
                _SIZE(value, f"{key} (override)")  # as a TOML scene's overrides are checked
        scene, _ = load_xml(path, width, height, approximate)
    except v.Invalid as exc:
        raise SceneError(str(path), exc.key, exc.problem) from None
    except XmlError as exc:
        raise SceneError(str(path), exc.key, exc.problem) from None
    except Exception as exc:  # a bug must still read as one line naming the file
        raise SceneError(str(path), "", f"internal error: {type(exc).__name__}: {exc}") from exc
    return scene


def _resolve(path_or_name: Union[str, os.PathLike]) -> Path:
    """A TOML path from a path or a bare library name."""
    text = os.fspath(path_or_name)
    is_name = not isinstance(path_or_name, Path) and "/" not in text and os.sep not in text \
        and not text.endswith(".toml") and not Path(text).suffix.lower() in MESH_SUFFIXES + (".xml",) \
        and not Path(text).is_dir()
    path = LIBRARY_DIR / f"{text}.toml" if is_name else Path(text)
    why = None if is_name or not path.exists() else _not_a_scene(text, path)
    if why:
        raise SceneError(text, "", why)
    if not path.is_file():
        if is_name:
            names = ", ".join(name for name, _ in library())
            raise SceneError(text, "", f"unknown library scene (available: {names})")
        raise SceneError(text, "", "no such scene file")
    return path


def _read_toml(path: Path) -> dict:
    """The parsed TOML document at `path`."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise v.Invalid("", f"cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise v.Invalid("", f"not valid UTF-8 (byte offset {exc.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise v.Invalid("", f"TOML syntax error: {exc}") from None


# --- the document ----------------------------------------------------------------


def _tables(value: Any, key: str) -> list:
    """An array of tables (``[[lights]]``), each element checked to be a table."""
    if not isinstance(value, list):
        raise v.Invalid(key, f"must be an array of tables ([[{key}]]), got {v.describe(value)}")
    return [v.table(item, f"{key}[{i}]") for i, item in enumerate(value)]


_TOP = MappingProxyType({
    "name": (v.text(), v.REQUIRED),
    "purpose": (v.text(), v.REQUIRED),
    "features": (v.string_list(FEATURES), None),
    "ambient": (v.vector(3, 0.0), (0.0, 0.0, 0.0)),
    "camera": (v.table, v.REQUIRED),
    "materials": (v.table, v.REQUIRED),
    "lights": (_tables, ()),
    "objects": (_tables, v.REQUIRED),
    "environment": (v.table, None),
})


def _scene(data: dict, path: Path, overrides: Mapping[str, Optional[int]]) -> Scene:
    """Validate the whole document and build the Scene."""
    top = v.parse(data, _TOP)
    if path.resolve().parent == LIBRARY_DIR and top["name"] != path.stem:
        raise v.Invalid("name", f"must equal the file name {path.stem!r} for a library scene, got {top['name']!r}")
    camera = _camera(top["camera"], overrides)
    materials = {name: _material(name, t, path.parent) for name, t in top["materials"].items()}
    lights = tuple(_light(t, f"lights[{i}]") for i, t in enumerate(top["lights"]))
    objects = _objects(top["objects"], materials, path.parent)
    environment = parse_environment(top["environment"], path.parent) if top["environment"] is not None else None
    if not lights and environment is None:
        raise v.Invalid("lights", "the scene has no lights and no environment")
    scene = Scene(
        name=top["name"], purpose=top["purpose"], features=(), camera=camera,
        lights=lights, materials=materials, objects=objects, environment=environment,
        ambient=top["ambient"], path=str(path),
    )
    features = infer_features(scene)
    if top["features"] is not None:
        _check_declared(top["features"], features)
    return dataclasses.replace(scene, features=features)


def _check_declared(declared: tuple[str, ...], inferred: tuple[str, ...]) -> None:
    """`features` as written must be the set the content has (scenes.features)."""
    extra = [f for f in declared if f not in inferred]
    missing = [f for f in inferred if f not in declared]
    parts = []
    if extra:
        parts.append(f"declares {_quoted(extra)} that the content does not have")
    if missing:
        parts.append(f"the content has {_quoted(missing)} that {'is' if len(missing) == 1 else 'are'} not declared")
    if parts:
        raise v.Invalid("features", "; ".join(parts))


def _quoted(names) -> str:
    return ", ".join(f'"{name}"' for name in names)


# --- camera ----------------------------------------------------------------------

_SIZE = v.integer(1, v.MAX_PIXELS)
_CAMERA = MappingProxyType({
    "origin": (v.vector(3), v.REQUIRED),
    "target": (v.vector(3), v.REQUIRED),
    "up": (v.vector(3, nonzero=True), (0.0, 1.0, 0.0)),
    "fov_y": (v.real(0.0, 180.0, lo_open=True, hi_open=True), v.REQUIRED),
    "near": (v.real(0.0, lo_open=True), v.REQUIRED),
    "far": (v.real(0.0, lo_open=True), v.REQUIRED),
    "width": (_SIZE, v.REQUIRED),
    "height": (_SIZE, v.REQUIRED),
})


#: The narrowest field of view: 1/tan(fov_y/2) scales every projected coordinate, and
#: tan of a denormal half-angle is 0 (a ZeroDivisionError in the projection).
_MIN_FOV = 1e-3


def _camera(table: Any, overrides: Mapping[str, Optional[int]]) -> Camera:
    c = v.parse(table, _CAMERA, "camera")
    if c["fov_y"] < _MIN_FOV:
        raise v.Invalid("camera.fov_y", f"must be >= {_MIN_FOV:g} degrees (a narrower view overflows the projection), got {c['fov_y']:g}")
    if c["far"] <= c["near"]:
        raise v.Invalid("camera.far", f"must be > near ({c['near']:g}), got {c['far']:g}")
    view = np.subtract(c["target"], c["origin"])
    if not view.any():
        raise v.Invalid("camera.target", "must differ from origin")
    if _parallel(view, c["up"]):
        raise v.Invalid("camera.up", "must not be parallel to the view direction (target - origin)")
    for key, value in overrides.items():
        if value is not None:
            c[key] = _SIZE(value, f"{key} (override)")
    return Camera(**c)


def _parallel(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.linalg.norm(np.cross(a / np.linalg.norm(a), b / np.linalg.norm(b)))) < 1e-6


# --- materials -------------------------------------------------------------------

_MATERIAL = MappingProxyType({
    "albedo": (v.vector(3, 0.0, 1.0), None),
    "texture": (v.table, None),
    "specular": (v.vector(3, 0.0), (0.0, 0.0, 0.0)),
    "exponent": (v.real(0.0, lo_open=True), 1.0),
    "mirror": (v.vector(3, 0.0, 1.0), (0.0, 0.0, 0.0)),
})


def _material(name: str, table: Any, base_dir: Path, texture: Optional[Texture] = None) -> Material:
    """A [materials.NAME] table (or a .mtl entry as one, with its map_Kd `texture`): an
    albedo or a texture (whose mean becomes the albedo), never both."""
    where = f"materials.{name}"
    p = v.parse(table, _MATERIAL, where)
    if p["texture"] is not None and p["albedo"] is not None:
        raise v.Invalid(f"{where}.albedo", "give an albedo or a texture, not both (a texture is the albedo)")
    if p["texture"] is not None:
        texture = parse_texture(p["texture"], f"{where}.texture", base_dir)
    if texture is None and p["albedo"] is None:
        raise v.Invalid(f"{where}.albedo", "missing required key (or give a texture)")
    if texture is not None:
        if max(p["mirror"]) > 0:
            raise v.Invalid(f"{where}.texture", "a mirror has no albedo to texture")
        p["albedo"] = texture_mean(texture)
    p["texture"] = texture
    return Material(name=name, **p)


# --- lights ----------------------------------------------------------------------

_COLOR = v.vector(3, 0.0)
_DIRECTION = v.vector(3, nonzero=True)
_LIGHTS: Mapping[str, Mapping] = MappingProxyType({
    "point": {"position": (v.vector(3), v.REQUIRED), "intensity": (_COLOR, v.REQUIRED)},
    "spot": {
        "position": (v.vector(3), v.REQUIRED), "target": (v.vector(3), None),
        "direction": (_DIRECTION, None), "intensity": (_COLOR, v.REQUIRED),
        "cutoff_angle": (v.real(0.0, 90.0, lo_open=True), v.REQUIRED),
        "beam_width": (v.real(0.0), None),
    },
    "directional": {"direction": (_DIRECTION, v.REQUIRED), "irradiance": (_COLOR, v.REQUIRED)},
    "rect": {
        "position": (v.vector(3), v.REQUIRED), "u": (_DIRECTION, v.REQUIRED),
        "v": (_DIRECTION, v.REQUIRED), "radiance": (_COLOR, v.REQUIRED),
    },
    "sphere": {
        "position": (v.vector(3), v.REQUIRED), "radius": (v.real(0.0, lo_open=True), v.REQUIRED),
        "radiance": (_COLOR, v.REQUIRED),
    },
})


def _light(table: Any, where: str):
    kind = v.table_type(table, where, LIGHT_TYPES)
    spec = {"type": (v.text(), v.REQUIRED), "name": (v.text(), ""), **_LIGHTS[kind]}
    p = v.parse(table, spec, where)
    del p["type"]
    return _LIGHT_BUILDERS[kind](p, where)


def _spot(p: dict, where: str) -> SpotLight:
    target, direction = p.pop("target"), p.pop("direction")
    if (target is None) == (direction is None):
        raise v.Invalid(where, "needs exactly one of 'target' or 'direction'")
    if target is not None:
        direction = np.subtract(target, p["position"])
        if not direction.any():
            raise v.Invalid(f"{where}.target", "must differ from position")
    if p["beam_width"] is None:
        p["beam_width"] = 0.75 * p["cutoff_angle"]
    if p["beam_width"] > p["cutoff_angle"]:
        raise v.Invalid(f"{where}.beam_width", f"must be <= cutoff_angle ({p['cutoff_angle']:g}), got {p['beam_width']:g}")
    return SpotLight(direction=_unit(direction), **p)


def _rect(p: dict, where: str) -> RectLight:
    if _parallel(p["u"], p["v"]):
        raise v.Invalid(f"{where}.v", "must not be parallel to u (zero area)")
    return RectLight(**p)


def _unit(d) -> tuple[float, float, float]:
    d = np.asarray(d, dtype=np.float64)
    return tuple(float(x) for x in d / np.linalg.norm(d))


_LIGHT_BUILDERS: Mapping[str, Callable[[dict, str], Any]] = MappingProxyType({
    "point": lambda p, where: PointLight(**p),
    "spot": _spot,
    "directional": lambda p, where: DirectionalLight(**dict(p, direction=_unit(p["direction"]))),
    "rect": _rect,
    "sphere": lambda p, where: SphereLight(**p),
})


# --- objects ---------------------------------------------------------------------


def _scale(value: Any, key: str) -> tuple[float, float, float]:
    """A uniform (number) or per-axis (vector) scale without zero components."""
    s = v.vector(3)(value, key) if isinstance(value, list) else (v.real()(value, key),) * 3
    if not all(s):
        raise v.Invalid(key, "must not have a zero component")
    return s


_PLACEMENT = MappingProxyType({
    "name": (v.text(), v.REQUIRED),
    "shape": (v.text(shapes.SHAPES), v.REQUIRED),
    "material": (v.text(), v.REQUIRED),
    "role": (v.text(ROLES), "auto"),
    "translate": (v.vector(3), (0.0, 0.0, 0.0)),
    "rotate": (v.vector(3), (0.0, 0.0, 0.0)),
    "scale": (_scale, (1.0, 1.0, 1.0)),
})


def _objects(tables: list, materials: dict, base_dir: Path) -> tuple[Object, ...]:
    """The objects; a mesh with `mtl = true` is one object per OBJ material, whose
    materials are added to `materials` (named "object/material")."""
    if not tables:
        raise v.Invalid("objects", "must list at least one object ([[objects]])")
    objects, seen = [], {}
    for i, table in enumerate(tables):
        for obj in _object_or_parts(table, f"objects[{i}]", materials, base_dir):
            if obj.name in seen:
                raise v.Invalid(f"objects[{i}].name",
                                f"duplicate object name {obj.name!r} (also objects[{seen[obj.name]}])")
            seen[obj.name] = i
            objects.append(obj)
    return tuple(objects)


def _object_or_parts(table: Any, where: str, materials: dict, base_dir: Path) -> list[Object]:
    obj = _object(table, where, materials, base_dir)
    if obj.shape != "mesh" or not obj.params.get("mtl"):
        return [obj]
    try:
        parts = shapes.load_mtl_parts(shapes.resolve_file(obj.params["file"], base_dir), smooth=obj.params["smooth"])
    except v.Invalid as exc:
        raise exc.within(where) from None
    out = []
    for part in parts:
        name = f"{obj.name}/{part.name}"
        if part.kd is None:  # faces with no .mtl material: the object's own
            out.append(dataclasses.replace(obj, name=name, mesh=shapes.transform_mesh(part.mesh, obj.transform)))
            _check_uvs(out[-1], materials[obj.material], where)
            continue
        try:
            texture = None if part.map_kd is None else _mtl_texture(part.map_kd)
            materials[name] = _material(name, {"albedo": list(part.kd), "specular": list(part.ks),
                                               **({"exponent": part.ns} if part.ns is not None and max(part.ks) > 0
                                                  else {})}, base_dir, texture)
        except v.Invalid as exc:
            raise v.Invalid(f"{where}.file", f"{obj.params['file']}: material '{part.name}': {exc.key}: "
                                             f"{exc.problem}") from None
        mesh = shapes.flatten(part.mesh) if obj.params.get("flat") else part.mesh
        out.append(dataclasses.replace(obj, name=name, material=name,
                                       mesh=shapes.transform_mesh(mesh, obj.transform)))
        _check_uvs(out[-1], materials[name], where)
    return out


def _mtl_texture(path: str) -> Texture:
    """A .mtl map_Kd as a texture (trilinear, repeating, as OBJ viewers draw it)."""
    try:
        return file_texture(path, params={"file": os.path.relpath(path)})
    except ValueError as exc:
        raise v.Invalid("map_Kd", str(exc)) from None


def _check_uvs(obj: Object, material: Material, where: str) -> None:
    """A textured material needs texture coordinates on every object that uses it."""
    if material.texture is not None and obj.mesh.uvs is None:
        raise v.Invalid(f"{where}.material", f"material {material.name!r} has a texture, but shape {obj.shape!r}"
                                             f"{' (this file)' if obj.shape == 'mesh' else ''} has no texture "
                                             "coordinates (planes, boxes and mesh files with UVs have them)")


def _object(table: Any, where: str, materials: Mapping[str, Material], base_dir: Path) -> Object:
    table = v.table(table, where)
    if "shape" not in table:
        raise v.Invalid(f"{where}.shape", f"missing required key (one of: {', '.join(shapes.SHAPES)})")
    kind = v.text(shapes.SHAPES)(table["shape"], f"{where}.shape")
    p = v.parse(table, {**_PLACEMENT, **shapes.param_spec(kind)}, where)
    if p["material"] not in materials:
        raise v.Invalid(f"{where}.material", f"unknown material {p['material']!r} (defined: {', '.join(materials) or 'none'})")
    params = {k: p[k] for k in shapes.param_spec(kind)}
    try:
        local = shapes.make_shape(kind, params, base_dir)
    except v.Invalid as exc:
        raise exc.within(where) from None
    transform = shapes.compose_transform(p["translate"], p["rotate"], p["scale"])
    transform.setflags(write=False)
    obj = Object(
        name=p["name"], shape=kind, params=params, transform=transform, material=p["material"],
        mesh=shapes.transform_mesh(local, transform), role=p["role"],
    )
    if not (kind == "mesh" and params.get("mtl")):
        _check_uvs(obj, materials[p["material"]], where)
    return obj
