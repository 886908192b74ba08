"""Scene parameters: numeric values of a TOML scene set by their key path, so that a
sweep can vary the scene itself (a light's size, an occluder's height, a sphere's
tessellation) as it varies a technique's parameters.

A key path names a value of the TOML document as written, with array-of-tables entries
(``[[lights]]``, ``[[objects]]``) addressed by their ``name`` (or their position)::

    objects.ball.rings           # [[objects]] name = "ball", its `rings`
    lights.panel.u               # a whole vector: the value is a list of 3 numbers
    lights.panel.u.0             # one component of it: a number
    objects.plate.translate.1    # the plate's height
    camera.fov_y
    materials.floor.albedo.2
    lights.panel.u.0&lights.panel.v.2   # linked keys: one parameter, each key set to its
                                 # value (a square light's side)

The last key may be one the file leaves at its default (``rings`` of a sphere that
does not write it); every key before it must exist. Only numbers (and lists of numbers)
can be set: names, types, shapes and file paths stay as written. The changed document
is then validated as any scene file is, so a value out of range gets the loader's own
one-line error, naming the key as the loader does (``objects[2].rings``).

A scene with parameters set is a scene of its own: its `name` is the file's name with
the parameters in brackets (`variant_name`), its features are inferred from the changed
content (a `features` list in the file describes the file as written, and is not
checked), and everything downstream — references, oracles, caches — keys on its
content as for any scene.
"""
from __future__ import annotations

import copy
import math
from typing import Any, Mapping, Sequence

from . import validation as v

#: Tables whose entries are an array of tables addressed by `name`.
ARRAYS = ("lights", "objects")

#: Top-level keys a path may start with (the document's numeric parts).
ROOTS = ("ambient", "camera", "materials", "lights", "objects", "environment")

#: What a parameter value may be: a number, or a vector of numbers.
Value = float | int | tuple


def split(path: str) -> tuple[str, ...]:
    """The components of a dotted key path (`Invalid` for an empty one)."""
    parts = tuple(path.split("."))
    if not path or any(not p for p in parts):
        raise v.Invalid(path, "a scene parameter is a dotted key path like objects.ball.rings or lights.key.position.1")
    return parts


def check_value(value: Any, key: str) -> Value:
    """A parameter value in canonical form: an int, a float, or a tuple of numbers."""
    if isinstance(value, (list, tuple)):
        if not value:
            raise v.Invalid(key, "an empty list is not a scene value")
        return tuple(_number(x, key) for x in value)
    return _number(value, key)


def _number(x: Any, key: str) -> float | int:
    if not v.is_number(x):
        raise v.Invalid(key, f"a scene parameter must be a number or a list of numbers, got {v.describe(x)}")
    if isinstance(x, float) and not math.isfinite(x):
        raise v.Invalid(key, f"must be finite, got {x}")
    return x


def value_text(value: Value) -> str:
    """A value as the variant's name shows it: ``8``, ``0.5``, ``[1,0,0]``."""
    if isinstance(value, (tuple, list)):
        return "[" + ",".join(value_text(x) for x in value) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)


def variant_name(name: str, params: Sequence[tuple[str, Value]]) -> str:
    """``box_on_plane[lights.key.position.1=4]``: the scene's name with its parameters."""
    return f"{name}[" + ", ".join(f"{k}={value_text(x)}" for k, x in params) + "]"


def apply(data: Mapping[str, Any], params: Sequence[tuple[str, Value]]) -> dict:
    """A copy of the TOML document `data` with each (key path, value) set. `Invalid`
    (with the loader's key notation, ``objects[2].rings``) for a path that names nothing
    settable or a value of the wrong shape."""
    out = copy.deepcopy(dict(data))
    for path, value in params:
        value = check_value(value, path)
        for link in links(path):
            _set(out, split(link), value, link)
    return out


def links(path: str) -> list[str]:
    """The key paths a parameter sets: "a&b" links a and b (one value for both)."""
    return path.split("&")


def _set(doc: dict, parts: tuple[str, ...], value: Value, path: str) -> None:
    root = parts[0]
    if root not in ROOTS:
        raise v.Invalid(path, f"unknown scene key {root!r} (a path starts with one of: {', '.join(ROOTS)})")
    if root not in doc:
        raise v.Invalid(path, f"the scene has no {root}")
    node, where, rest = doc[root], root, parts[1:]
    if root in ARRAYS:
        if not rest:
            raise v.Invalid(path, f"name one of the {root} (e.g. {root}.NAME.key)")
        index = _entry(node, rest[0], root, path)
        node, where, rest = node[index], f"{root}[{index}]", rest[1:]
    elif root == "materials" and rest:
        if rest[0] not in node:
            raise v.Invalid(path, f"no material {rest[0]!r} (the scene has: {', '.join(node)})")
        node, where, rest = node[rest[0]], f"materials.{rest[0]}", rest[1:]
    if not rest:
        if root in ("ambient",):
            _replace_leaf(doc, root, value, root, path)
            return
        raise v.Invalid(path, f"{where} is a table: name one of its values")
    for i, key in enumerate(rest):
        last = i == len(rest) - 1
        if isinstance(node, list):
            _set_component(node, key, value, where, path, last)
            return
        if not isinstance(node, dict):
            raise v.Invalid(path, f"{where} is a value, it has no {key!r}")
        if last:
            _replace_leaf(node, key, value, v.join(where, key), path)
            return
        if key not in node:
            raise v.Invalid(path, f"{v.join(where, key)} is not in the scene (only the last key may be one left "
                                  "at its default)")
        node, where = node[key], v.join(where, key)


def _entry(entries: Any, name: str, root: str, path: str) -> int:
    """The index of the [[root]] entry called `name` (or at position `name`)."""
    names = [e.get("name") if isinstance(e, dict) else None for e in entries] if isinstance(entries, list) else []
    if name in names:
        return names.index(name)
    if name.isdigit() and int(name) < len(names):
        return int(name)
    listed = ", ".join(str(n) for n in names if n is not None) or "none named"
    raise v.Invalid(path, f"no {root[:-1]} named {name!r} (the scene's {root}: {listed})")


def _replace_leaf(node: dict, key: str, value: Value, where: str, path: str) -> None:
    """node[key] = value, where the value's shape matches what is there (a number for a
    number, a list of as many numbers for a vector); a key the file leaves out takes either."""
    old = node.get(key)
    if key in node and not _numeric(old):
        raise v.Invalid(path, f"{where} is {v.describe(old)}: only numbers and vectors can be scene parameters")
    if isinstance(old, list) and not (isinstance(value, tuple) and len(value) == len(old)):
        raise v.Invalid(path, f"{where} is a vector of {len(old)}: give [a, b, …] with {len(old)} numbers, or set "
                              f"one component ({path}.0)")
    if key in node and not isinstance(old, list) and isinstance(value, tuple):
        raise v.Invalid(path, f"{where} is a number, got a list")
    node[key] = list(value) if isinstance(value, tuple) else value


def _set_component(vector: list, key: str, value: Value, where: str, path: str, last: bool) -> None:
    if not (key.isdigit() and int(key) < len(vector)):
        raise v.Invalid(path, f"{where} is a vector of {len(vector)}: its components are 0 … {len(vector) - 1}")
    if not last:
        raise v.Invalid(path, f"{where}.{key} is a number, the path goes on past it")
    if isinstance(value, tuple):
        raise v.Invalid(path, f"{where}.{key} is a number, got a list")
    if not v.is_number(vector[int(key)]):
        raise v.Invalid(path, f"{where}.{key} is {v.describe(vector[int(key)])}, not a number")
    vector[int(key)] = value


def _numeric(x: Any) -> bool:
    return v.is_number(x) or (isinstance(x, list) and bool(x) and all(v.is_number(e) for e in x))
