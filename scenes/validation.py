"""The TOML validation toolkit: scene files (scenes.loader, scenes.shapes), suites
(harness.suite) and thresholds (harness.check_input) check their input with it.

Every checker takes a parsed TOML value and the key path it came from (for messages,
e.g. ``objects[2].size``) and returns the value in canonical Python form, or raises
`Invalid(key, problem)`. Each reader turns `Invalid` into its own one-line error,
"FILE: key.path: problem" (`one_line`, with control characters in keys escaped by
`printable`): `SceneError`, `SuiteError`, `CheckError`.
"""
from __future__ import annotations

import math
import numbers
from typing import Any, Callable, Collection, Iterable, Mapping, Optional

Checker = Callable[[Any, str], Any]

#: Marks a key without a default (it must be present).
REQUIRED = object()

#: The largest magnitude a number in a scene may have. Anything larger is a typo in
#: practice, and its square (distances, areas: 1e308 ** 2) overflows even float64 in
#: the renderers (an OverflowError, or inf/NaN in every pixel); 1e12 squared is still
#: far inside float32's range (3.4e38), which Mitsuba's rgb variants compute in.
MAX_MAGNITUDE = 1e12

#: The largest image side, in pixels (the camera's width and height, generated maps).
MAX_PIXELS = 8192


class Invalid(ValueError):
    """A bad value at `key` (a dotted key path, may be "" for the whole input)."""

    def __init__(self, key: str, problem: str):
        super().__init__(f"{key}: {problem}" if key else problem)
        self.key = key
        self.problem = problem

    def within(self, prefix: str) -> "Invalid":
        """The same problem with its key path under `prefix` (e.g. ``objects[2]``)."""
        return Invalid(join(prefix, self.key), self.problem)


def join(prefix: str, key: str) -> str:
    """``join("objects[2]", "size") == "objects[2].size"``; either side may be empty."""
    return f"{prefix}.{key}" if prefix and key else prefix or key


def describe(value: Any) -> str:
    """A short type-and-value description for error messages."""
    text = repr(value)
    text = text if len(text) <= 40 else text[:37] + "..."
    return f"{type(value).__name__} {text}"


def printable(text: Any) -> str:
    """`text` with control characters (newlines, tabs, ...) escaped as in repr(), so a
    message stays one line even for a key like "a\\nb" (TOML quoted keys may hold any
    character)."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def one_line(*parts: str) -> str:
    """The one-line error of the readers: its non-empty parts joined by ": "
    ("FILE: key.path: problem", or "FILE: problem" without a key)."""
    return ": ".join(str(part) for part in parts if part)


def check_known(keys: Iterable[str], known: Collection[str], where: str = "",
                listed: Optional[Iterable[str]] = None) -> None:
    """Invalid at the first of `keys` not in `known` ("where.key", or "key" when `where`
    is empty): "unknown key (known: a, b)", listing `listed` (default: `known`, sorted)."""
    for key in keys:
        if key not in known:
            names = ", ".join(sorted(known) if listed is None else listed)
            raise Invalid(f"{where}.{key}" if where else key, f"unknown key (known: {names})")


# --- scalar checkers -------------------------------------------------------------


def is_number(value: Any) -> bool:
    """An int or float (a real number), never a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def to_float(value: numbers.Real) -> float:
    """float(value), ±inf for an int beyond float range (tomllib does not bound ints;
    float(10**400) raises OverflowError)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def number(value: Any, key: str) -> float:
    """A real number (int or float, never bool) as a float (maybe ±inf or NaN)."""
    if not is_number(value):
        raise Invalid(key, f"must be a number, got {describe(value)}")
    return to_float(value)


def non_empty(value: Any, key: str) -> str:
    """A non-empty string (any content)."""
    if not isinstance(value, str) or not value:
        raise Invalid(key, f"must be a non-empty string, got {describe(value)}")
    return value


def real(
    lo: Optional[float] = None,
    hi: Optional[float] = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> Checker:
    """A finite real number (int or float, never bool) of magnitude <= MAX_MAGNITUDE in
    [lo, hi], returned as float; `*_open` excludes an end."""

    def check(value: Any, key: str) -> float:
        x = number(value, key)
        if math.isnan(x) or (math.isinf(x) and isinstance(value, float)):
            raise Invalid(key, f"must be finite, got {value!r}")
        if abs(x) > MAX_MAGNITUDE:
            raise Invalid(key, f"must be between {-MAX_MAGNITUDE:g} and {MAX_MAGNITUDE:g}, got {_shown(value)}")
        _check_range(x, key, lo, hi, lo_open, hi_open)
        return x

    return check


def _shown(x) -> str:
    """`x` for a message: floats as %g, ints exactly unless huge (``1234…(400 digits)``);
    `format(huge_int, "g")` would raise OverflowError."""
    if isinstance(x, numbers.Integral):
        text = str(int(x))
        return text if len(text) <= 20 else f"{text[:6]}…({len(text.lstrip('-'))} digits)"
    return f"{x:g}"


def integer(lo: int, hi: Optional[int] = None) -> Checker:
    """An integer (never bool or float) in [lo, hi], returned as int."""

    def check(value: Any, key: str) -> int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise Invalid(key, f"must be an integer, got {describe(value)}")
        _check_range(value, key, lo, hi, False, False)
        return int(value)

    return check


def _check_range(x, key, lo, hi, lo_open, hi_open) -> None:
    if lo is not None and (x <= lo if lo_open else x < lo):
        raise Invalid(key, f"must be {'>' if lo_open else '>='} {lo:g}, got {_shown(x)}")
    if hi is not None and (x >= hi if hi_open else x > hi):
        raise Invalid(key, f"must be {'<' if hi_open else '<='} {hi:g}, got {_shown(x)}")


def boolean(value: Any, key: str) -> bool:
    """A TOML boolean."""
    if not isinstance(value, bool):
        raise Invalid(key, f"must be true or false, got {describe(value)}")
    return value


def text(choices: Optional[tuple[str, ...]] = None) -> Checker:
    """A non-empty one-line string, optionally one of `choices`."""

    def check(value: Any, key: str) -> str:
        if not isinstance(value, str):
            raise Invalid(key, f"must be a string, got {describe(value)}")
        if not value.strip():
            raise Invalid(key, "must not be empty")
        if "\n" in value or "\r" in value:
            raise Invalid(key, "must be one line")
        if choices is not None and value not in choices:
            raise Invalid(key, f"unknown value {value!r} (expected one of: {', '.join(choices)})")
        return value

    return check


# --- vectors ---------------------------------------------------------------------


def vector(
    n: int,
    lo: Optional[float] = None,
    hi: Optional[float] = None,
    *,
    lo_open: bool = False,
    nonzero: bool = False,
) -> Checker:
    """A list of `n` finite numbers, each in [lo, hi] (`lo_open` excludes lo), returned
    as a tuple of floats; `nonzero` rejects the zero vector (directions, up vectors)."""
    component = real(lo, hi, lo_open=lo_open)

    def check(value: Any, key: str) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            got = f"{len(value)} values" if isinstance(value, (list, tuple)) else describe(value)
            raise Invalid(key, f"must be a list of {n} numbers, got {got}")
        out = tuple(_component(component, x, key, i) for i, x in enumerate(value))
        if nonzero and not any(out):
            raise Invalid(key, "must not be the zero vector")
        return out

    return check


def _component(check: Checker, value: Any, key: str, i: int) -> float:
    try:
        return check(value, key)
    except Invalid as exc:
        raise Invalid(key, f"component {i} {exc.problem}") from None


def string_list(choices: tuple[str, ...]) -> Checker:
    """A list of distinct strings from `choices`, returned as a tuple."""
    item = text(choices)

    def check(value: Any, key: str) -> tuple[str, ...]:
        if not isinstance(value, list):
            raise Invalid(key, f"must be a list of strings, got {describe(value)}")
        out = tuple(item(x, f"{key}[{i}]") for i, x in enumerate(value))
        if len(set(out)) != len(out):
            raise Invalid(key, "lists a value twice")
        return out

    return check


# --- tables ----------------------------------------------------------------------


def table(value: Any, key: str) -> Mapping[str, Any]:
    """A TOML table (dict)."""
    if not isinstance(value, dict):
        raise Invalid(key, f"must be a table, got {describe(value)}")
    return value


def table_type(value: Any, where: str, choices: tuple[str, ...]) -> str:
    """The ``type`` key of the table `value` (a light, an environment), checked first
    because it picks the rest of the spec."""
    value = table(value, where)
    if "type" not in value:
        raise Invalid(join(where, "type"), f"missing required key (one of: {', '.join(choices)})")
    return text(choices)(value["type"], join(where, "type"))


def parse(values: Any, spec: Mapping[str, tuple[Checker, Any]], where: str = "") -> dict:
    """Check the table `values` against `spec` (key -> (checker, default or REQUIRED)).

    Unknown keys and missing required keys are errors; absent optional keys take their
    default (None defaults stay None, so callers can tell "absent"). Returns a new dict
    in `spec` order.
    """
    values = table(values, where)
    for k in values:
        if k not in spec:
            raise Invalid(join(where, k), f"unknown key (allowed: {', '.join(spec)})")
    out = {}
    for k, (check, default) in spec.items():
        if k in values:
            out[k] = check(values[k], join(where, k))
        elif default is REQUIRED:
            raise Invalid(join(where, k), "missing required key")
        else:
            out[k] = default
    return out
