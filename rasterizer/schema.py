"""The technique schema: `Technique` (name, summary, render, declared `Param`s) and
`TechniqueError`, the one-line error of a user's bad technique name or parameter.
Parameters are validated against the schema before a technique runs: unknown names
and bad values are a TechniqueError, never a traceback."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Optional


class TechniqueError(ValueError):
    """A user mistake in a technique name or parameter (one line); `param`: the
    parameter's name when the mistake is in one (None: in the technique's name)."""

    def __init__(self, message: str, param: Optional[str] = None):
        super().__init__(message)
        self.param = param


@dataclass(frozen=True)
class Param:
    """One technique parameter: default value (its type is the parameter's type), a short
    doc, and optional bounds or choices. `when` = (other parameter, value): the parameter
    applies only when that one has that value (multi_light's inner-technique parameters);
    otherwise it must stay at its default and records do not list it (Technique.used)."""

    default: Any
    doc: str
    choices: Optional[tuple] = None
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    when: Optional[tuple] = None

    def coerce(self, name: str, value: Any) -> Any:
        kind = type(self.default)
        try:
            if isinstance(value, str) and kind is not str:
                value = _parse(kind, value)
            elif kind is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if type(value) is not kind:
                raise ValueError
        except ValueError:
            raise TechniqueError(f"parameter '{name}': expected {kind.__name__}, got {value!r}", name) from None
        if self.choices is not None and value not in self.choices:
            raise TechniqueError(f"parameter '{name}': {value!r} is not one of {', '.join(map(str, self.choices))}",
                                 name)
        if kind in (int, float):
            if value != value or value in (float("inf"), float("-inf")):
                raise TechniqueError(f"parameter '{name}': must be finite, got {value!r}", name)
            if self.minimum is not None and value < self.minimum:
                raise TechniqueError(f"parameter '{name}': must be ≥ {self.minimum}, got {value!r}", name)
            if self.maximum is not None and value > self.maximum:
                raise TechniqueError(f"parameter '{name}': must be ≤ {self.maximum}, got {value!r}", name)
        return value


def _parse(kind: type, text: str) -> Any:
    if kind is bool:
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError
    return kind(text)


@dataclass(frozen=True)
class Technique:
    """name; summary (one line); render(scene, params, shading, memo=None) → Frame;
    params: the schema. A shadow technique declares its provider (`shadow`: a
    rasterizer.compose.ShadowSpec), a reflection technique its render with a shadow
    provider (`reflection`: (scene, params, shading, memo, Shadows | None) → Frame), so
    that `reflection+shadow` composes them; not_composable: why a technique with shadows
    is not a provider (multi_light replaces the scene's lights)."""

    name: str
    summary: str
    render: Callable
    params: Mapping[str, Param] = field(default_factory=dict)
    shadow: Any = None
    reflection: Optional[Callable] = None
    not_composable: str = ""

    def resolve(self, params: Optional[Mapping[str, Any]]) -> dict:
        """Defaults overlaid with `params`, each checked; unknown names are an error."""
        params = dict(params or {})
        unknown = sorted(set(params) - set(self.params))
        if unknown:
            known = ", ".join(sorted(self.params)) or "none"
            raise TechniqueError(f"unknown parameter '{unknown[0]}' for technique '{self.name}' (known: {known})",
                                 unknown[0])
        return {k: p.coerce(k, params[k]) if k in params else p.default for k, p in self.params.items()}

    def used(self, params: Mapping[str, Any]) -> dict:
        """The resolved `params` this technique uses with them: those whose Param.when
        holds (or that have none) — what a record lists as its params."""
        def applies(p: Optional[Param]) -> bool:
            return p is None or p.when is None or params.get(p.when[0]) == p.when[1]
        return {k: v for k, v in params.items() if applies(self.params.get(k))}


#: The doc of most techniques' `area_samples` parameter, and the planar shadows' one.
AREA_SAMPLES_DOC = "point samples per rect area light (rounded to a square)"
SHADING_SAMPLES_DOC = "point samples per rect area light for shading (rounded to a square)"


def area_samples(doc: str = AREA_SAMPLES_DOC) -> Param:
    """The `area_samples` parameter every technique but multi_light has (rasterizer.shading's
    stratified samples of a rect light's unshadowed direct light), with its own doc."""
    return Param(16, doc, minimum=1, maximum=4096)
