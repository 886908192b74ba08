"""Composed techniques: a reflection provider with a shadow provider, `A+B`.

A frame is camera pass → shadow provider → reflection provider → shading
(rasterizer.passes). A shadow technique declares its provider as a `ShadowSpec`
(`Technique.shadow`); a reflection technique declares `Technique.reflection`, its render
taking a bound `Shadows` (or None: no shadows). `compose(reflection, shadow)` is the
technique `mirror+shadow_volume`, `cubemap+shadow_map`, …:

- parameters: the union of both schemas; a name both declare with the same `Param`
  (`area_samples`) is one parameter; any other name both declare is qualified on both
  sides, `cubemap.resolution` and `shadow_map.resolution`;
- the camera pass is drawn as the shadow provider needs it (`ShadowSpec.adapt`, e.g.
  shadow volumes' far plane at infinity), its fragments shadowed by the provider;
- in a planar mirror's reflected world (technique `mirror`) the provider shadows the
  real-world points of the reflected draw (`Shadows.reflected`): it runs on a
  `CameraPass` whose view is the camera's seen through the mirror (view · M', M' the
  reflected world's model) and whose depth is the reflected draw's, so a lookup (shadow
  maps, PCSS) reads the light's map at those points and a stencil technique counts its
  volumes against the reflected depth inside the mirror's stencil region. Shadow volumes
  count z-fail there (`ShadowSpec.reflected_params`): between the eye and the mirror
  the reflected ray does not exist, so z-pass's count from the eye would be wrong, while
  z-fail counts only behind the surface (Everitt & Kilgard, "Practical and Robust
  Stenciled Shadow Volumes", 2002, §3).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Mapping, Optional

import numpy as np

from .frame import PassLog
from .framebuffer import Framebuffer
from .passes import CameraPass, Surface, View, no_shadows, shadowed_frame
from .schema import Param, Technique, TechniqueError


@dataclass(frozen=True)
class ShadowSpec:
    """A technique's shadow provider.

    factors: (CameraPass, params) → (K, L) float32 shadow factors of its fragments;
    adapt: (View, params) → the View the camera pass must be drawn with (None: as is);
    depth: (CameraPass, params) → (H, W) float32 window depth the frame reports (None:
    the camera pass's); check: params → None, raising TechniqueError for values the
    schema cannot express; reflected_params: params → the parameters it runs with in a
    mirror's reflected world."""

    factors: Callable[[CameraPass, dict], np.ndarray]
    adapt: Optional[Callable[[View, dict], View]] = None
    depth: Optional[Callable[[CameraPass, dict], np.ndarray]] = None
    check: Optional[Callable[[dict], None]] = None
    reflected_params: Optional[Callable[[dict], dict]] = None


@dataclass(frozen=True, eq=False)
class ReflectedWorld:
    """One reflected draw of a planar mirror: level (1 = seen in a mirror), mirror (its
    object's name), model (4, 4) float64 drawn-from-real transform of that world, depth
    (H, W) float32 window depth after the draw (the reflected surfaces inside the
    mirror's stencil region), surface: the draw's fragments at their real-world points
    (positions, normals, unshadowed terms towards the virtual eye)."""

    level: int
    mirror: str
    model: np.ndarray
    depth: np.ndarray  # the live framebuffer plane: read (and copied) before the next draw
    surface: Surface


@dataclass(frozen=True, eq=False)
class Shadows:
    """A shadow provider bound to its technique's name and resolved parameters: what a
    reflection provider calls."""

    technique: str
    spec: ShadowSpec
    params: dict

    def adapt(self, v: View) -> View:
        return v if self.spec.adapt is None else self.spec.adapt(v, self.params)

    def camera(self, c: CameraPass) -> np.ndarray:
        """(K, L) float32 factors of the camera fragments."""
        return self.spec.factors(c, self.params)

    def depth(self, c: CameraPass) -> np.ndarray:
        """(H, W) float32 window depth of the frame, a copy."""
        return (c.fb.depth if self.spec.depth is None else self.spec.depth(c, self.params)).copy()

    def reflected(self, c: CameraPass, world: ReflectedWorld) -> np.ndarray:
        """(K', L) float32 factors of a reflected draw's fragments (pass
        "reflect_shadow"; its own passes listed in the reason)."""
        params = self.params if self.spec.reflected_params is None else self.spec.reflected_params(self.params)
        view = dataclasses.replace(c.view, view=c.view.view @ world.model, memo=None)
        fb = Framebuffer(np.zeros_like(c.fb.color), world.depth.copy(), np.zeros_like(c.fb.stencil))
        inner = CameraPass(PassLog(work=c.log.work), view, fb, world.surface)  # its work is this frame's
        with c.log.run("reflect_shadow"):
            factors = self.spec.factors(inner, params)
        ran = ", ".join(dict.fromkeys(p["name"] for p in inner.log.passes if p["status"] == "ran")) or "nothing"
        c.log.note(f"{world.mirror} at level {world.level}: {self.technique} in the reflected world ({ran})")
        return factors


def camera_shadows(c: CameraPass, shadows: Optional[Shadows], reason: str) -> tuple[np.ndarray, Optional[np.ndarray]]:
    """A reflection provider's shadow step: ((K, L) float32 factors of the camera
    fragments, the frame's (H, W) window depth or None for the camera pass's). Without a
    provider, passes.no_shadows for `reason`; with one, its factors — and then the
    framebuffer's colour and stencil cleared for the reflection provider's own draws."""
    if shadows is None:
        return no_shadows(c, reason), None
    depth = shadows.depth(c)
    shadow = shadows.camera(c)
    c.fb.clear(color=(0.0, 0.0, 0.0, 0.0), stencil=0)
    return shadow, depth


def shadow_technique(name: str, summary: str, shadows: Callable, params: Mapping[str, Param],
                     check: Optional[Callable[[dict], None]] = None) -> Technique:
    """A shadow technique whose frame is passes.shadowed_frame with the provider
    `shadows` (CameraPass, params) → (K, L) float32 factors, composable as such;
    check(params), if given, first rejects values the schema cannot express
    (TechniqueError)."""
    def render(scene, params: dict, shading: str, memo=None):
        if check is not None:
            check(params)
        return shadowed_frame(name, shadows, scene, params, shading, memo)

    spec = ShadowSpec(shadows, check=check)
    return Technique(name, summary, render, params, shadow=spec)


def _same(a, b) -> bool:
    """The same parameter but for its doc (area_samples: shading samples either way)."""
    return b is not None and dataclasses.replace(a, doc="") == dataclasses.replace(b, doc="")


def _qualified(reflection: Technique, shadow: Technique) -> tuple[dict, dict, dict]:
    """(params of the composed schema, composed name → reflection's name, composed name
    → shadow's name)."""
    params, to_r, to_s = {}, {}, {}
    for name, p in reflection.params.items():
        other = shadow.params.get(name)
        key = name if other is None or _same(p, other) else f"{reflection.name}.{name}"
        params[key], to_r[key] = p, name
    for name, p in shadow.params.items():
        mine = reflection.params.get(name)
        if _same(p, mine):
            to_s[name] = name  # one parameter for both
            continue
        key = name if mine is None else f"{shadow.name}.{name}"
        params[key], to_s[key] = p, name
    return params, to_r, to_s


def compose(reflection: Technique, shadow: Technique) -> Technique:
    """The technique `reflection.name + "+" + shadow.name` (module doc). TechniqueError
    unless the first is a reflection provider and the second a shadow provider."""
    name = f"{reflection.name}+{shadow.name}"
    if reflection.reflection is None and shadow.reflection is not None and reflection.shadow is not None:
        raise TechniqueError(f"unknown technique '{name}': write the reflection provider first "
                             f"('{shadow.name}+{reflection.name}')")
    if reflection.reflection is None:
        raise TechniqueError(f"unknown technique '{name}': '{reflection.name}' is not a reflection provider")
    if shadow.shadow is None:
        why = f" ({shadow.not_composable})" if shadow.not_composable else ""
        raise TechniqueError(f"unknown technique '{name}': '{shadow.name}' is not a shadow provider{why}")
    params, to_r, to_s = _qualified(reflection, shadow)
    spec = shadow.shadow

    def render(scene, resolved: dict, shading: str, memo=None):
        r_params = {to_r[k]: v for k, v in resolved.items() if k in to_r}
        s_params = {to_s[k]: v for k, v in resolved.items() if k in to_s}
        if spec.check is not None:
            spec.check(s_params)
        frame = reflection.reflection(scene, r_params, shading, memo, Shadows(shadow.name, spec, s_params))
        return dataclasses.replace(frame, technique=name, params=dict(resolved))

    summary = f"{reflection.summary}; shadows: {shadow.summary}"
    return Technique(name, summary, render, params)
