"""Value checkers shared by the shape builders and the scene loader.

Every checker takes a parsed TOML value and the key path it came from (for messages,
e.g. ``objects[2].size``) and returns the value in canonical Python form, or raises
`Invalid(key, problem)`. The loader turns `Invalid` into a one-line `SceneError`.
"""
from __future__ import annotations

import math
import numbers
from typing import Any, Callable, Mapping, Optional

Checker = Callable[[Any, str], Any]

#: Marks a key without a default (it must be present).
REQUIRED = object()

#: The largest magnitude a number in a scene may have. Anything larger is a typo in
#: practice, and its square (distances, areas: 1e308 ** 2) overflows even float64 in
#: the renderers (an OverflowError, or inf/NaN in every pixel); 1e12 squared is still
#: far inside float32's range (3.4e38), which Mitsuba's rgb variants compute in.
MAX_MAGNITUDE = 1e12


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


# --- scalar checkers -------------------------------------------------------------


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
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise Invalid(key, f"must be a number, got {describe(value)}")
        try:
            x = float(value)
        except OverflowError:  # an int beyond float range (tomllib does not bound ints)
            x = math.inf if value > 0 else -math.inf
        if math.isnan(x) or (math.isinf(x) and isinstance(value, float)):
            raise Invalid(key, f"must be finite, got {value!r}")
        if abs(x) > MAX_MAGNITUDE:
            raise Invalid(key, f"must be between {-MAX_MAGNITUDE:g} and {MAX_MAGNITUDE:g}, got {_number(value)}")
        _check_range(x, key, lo, hi, lo_open, hi_open)
        return x

    return check


def _number(x) -> str:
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
        raise Invalid(key, f"must be {'>' if lo_open else '>='} {lo:g}, got {_number(x)}")
    if hi is not None and (x >= hi if hi_open else x > hi):
        raise Invalid(key, f"must be {'<' if hi_open else '<='} {hi:g}, got {_number(x)}")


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
