"""The shadow half of `penumbra stress` (issue 8): depth precision, grazing light, the
singular planar shadow matrix, and the eye inside / on a shadow volume.

Every case builds its scene in code (a library scene changed with dataclasses.replace,
or model objects), renders it, measures it against the exact oracles
(`harness.reference.oracles`: primary hit and hard visibility at the rasterizer's pixel
centres) with the hard-shadow metrics of docs/metrics.md (`acne_rate`, `leak_rate`,
`edge_error`, band 2 px), and states its bound. Groups (`GROUP_*`):

- depth range, camera depth — harness/stress_depth.py (the depth-precision model).
- grazing light — a directional light 89°, 89.9°, 89.99° from the floor's normal (1°,
  0.1°, 0.01° above the horizon), per bias kind: outputs finite always; acne_rate ≤ 0.01
  for normal_offset 1 texel and slope_bias 2 (both scale with the slope; the residue is
  thin grazing shadows the offset widens); the constant bias and no bias are reported
  (a constant cannot follow a slope of tan 89.99° ≈ 5730).
- planar singular — Blinn's matrix with the light just above (π·l = +1e-3), exactly on
  (π·l = 0) and just below (π·l = −1e-3) the receiver plane, the occluder sunk into the
  floor (parts behind π), measured on the floor: outputs finite; above: acne_rate and
  leak_rate ≤ 0.001 (false shadows clipped, the true shadow to the horizon kept); on and
  below: no planar shadow drawn at all (the floor gets no direct light).
- shadow volume eye — the eye inside a volume (library eye_in_shadow) and exactly on a
  volume's side plane: zfail and auto have acne_rate and leak_rate ≤ 0.005; zpass is
  expected to fail inside a volume (its bound: the error is ≥ 0.25, i.e. the case does
  put the eye in shadow); on the side plane zpass is reported only.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

import scenes
from rasterizer import render
from rasterizer.techniques import shadow_map
from scenes import shapes
from scenes.model import PointLight, Scene

from . import metrics as m
from .stress import StressContext, StressResult
from .stress_depth import camera_depth_cases, depth_range_cases
from .stress_shadow_common import (BAND_PX, SLACK, count_nonfinite, hard_numbers, place, shadow_result,
                                   stress_oracles, with_camera, worst_of)

GROUP_GRAZING = "grazing light"
GROUP_PLANAR = "planar singular"
GROUP_VOLUME = "shadow volume eye"

SV_LIMIT = 0.005
#: Planar shadows are exact projections: off the band, at most 1 pixel in 1000 may
#: differ between rasterized coverage and the ray-traced oracle.
PLANAR_LIMIT = 0.001
ZPASS_MIN_ERROR = 0.25

GRAZING_ANGLES = (89.0, 89.9, 89.99)  # degrees from the floor's normal
GRAZING_ANGLES_QUICK = (89.0, 89.99)
#: Bias kinds at the values the literature starts from: GL tutorial constant 0.005,
#: glPolygonOffset(factor 2), Holbert's normal offset of 1 texel.
BIAS_KINDS = {
    "no bias": {},
    "bias 0.005": {"bias": 0.005},
    "slope_bias 2": {"slope_bias": 2.0},
    "normal_offset 1": {"normal_offset": 1.0},
}
#: Bias kinds whose offset scales with the receiver's slope, hence no acne at any angle.
SLOPE_SCALED = ("slope_bias 2", "normal_offset 1")

PLANAR_HEIGHTS = {"just above (π·l = +1e-3)": 1e-3, "on the plane (π·l = 0)": 0.0,
                  "just below (π·l = −1e-3)": -1e-3}


# ----------------------------------------------------------------------------- grazing light


def grazing_scene(size: int, angle_deg: float) -> Scene:
    """grazing_light with its sun `angle_deg` from the floor's normal (same azimuth)."""
    scene = scenes.load("grazing_light", width=size, height=size)
    sun = scene.lights[0]
    h = np.array([sun.direction[0], 0.0, sun.direction[2]])
    h /= np.linalg.norm(h)
    a = math.radians(angle_deg)
    d = h * math.sin(a) + np.array([0.0, -math.cos(a), 0.0])
    light = dataclasses.replace(sun, direction=tuple(float(x) for x in d))
    return dataclasses.replace(scene, lights=(light,))


def grazing_cases(ctx: StressContext, angles=None) -> list:
    angles = angles if angles is not None else (GRAZING_ANGLES_QUICK if ctx.quick else GRAZING_ANGLES)
    out = []
    for angle in angles:
        scene = grazing_scene(ctx.size, angle)
        orc = stress_oracles(ctx, scene)
        sw = shadow_map.sweep(scene, list(BIAS_KINDS.values()))
        for i, kind in enumerate(BIAS_KINDS):
            frame = sw.frame(i)
            hm = hard_numbers(scene, frame, orc)
            bad = count_nonfinite(frame)
            acne = hm["acne_rate"]
            numbers = {**{k: hm[k] for k in m.HARD_SHADOW_NAMES}, "nonfinite": bad,
                       "pixels": hm["acne_rate_pixels"], "cos_to_light": math.cos(math.radians(angle))}
            if kind in SLOPE_SCALED:
                bound = (f"finite outputs and acne_rate ≤ {SLACK} (the offset scales with the slope; what is left "
                         f"is thin grazing shadows the offset widens)")
                holds = bad == 0 and math.isfinite(acne) and acne <= SLACK
                limit = SLACK
            else:
                bound = "finite outputs (acne reported: a constant or no bias cannot follow the slope)"
                holds, limit = bad == 0 and math.isfinite(acne), None
            out.append(shadow_result(GROUP_GRAZING, f"{angle:g}° from the normal, {kind}", bound, acne, limit,
                                     holds, numbers))
    return out


# ----------------------------------------------------------------------------- planar


def planar_scene(size: int, light_height: float) -> Scene:
    """A floor (y = 0) and a 1 m box sunk 0.25 m into it (parts behind the receiver
    plane), a point light `light_height` above the floor beside the box."""
    base = scenes.load("false_shadow", width=size, height=size)
    floor = place("floor", shapes.plane((14.0, 14.0)), "floor")
    box = place("box", shapes.box((1.0, 1.0, 1.0)), "pillar", (0.0, 0.25, 0.0))
    light = PointLight((2.0, light_height, 0.5), (20.0, 20.0, 20.0), "low")
    return dataclasses.replace(base, objects=(floor, box), lights=(light,))


def planar_cases(ctx: StressContext, clip_false: bool = True, heights=None) -> list:
    """Planar shadows with the light just above, on and just below the floor's plane.
    Measured on the floor (the one planar receiver; the technique leaves other
    receivers lit by design)."""
    out = []
    for label, height in (heights or PLANAR_HEIGHTS).items():
        scene = planar_scene(ctx.size, height)
        orc = stress_oracles(ctx, scene)
        frame = render(scene, "planar", {"clip_false": clip_false})
        bad = count_nonfinite(frame)
        floor = (orc.object_id == 0) & (frame.object_id == 0)
        valid = m.valid_mask(frame.object_id, orc.object_id, facing=orc.facing[0]) & floor
        found = m.hard_shadow_metrics(frame.shadow[0], np.nan_to_num(orc.hard[0]) > 0.5, valid, BAND_PX)
        hm = {k: float(x.value) for k, x in found.items()}
        darkened = float((frame.shadow[0][floor] < 0.5).mean()) if floor.any() else math.nan
        numbers = {**hm, "acne_pixels": found["acne_rate"].count, "leak_pixels": found["leak_rate"].count,
                   "floor_darkened": darkened, "nonfinite": bad, "light_height": height}
        case = f"light {label}" + ("" if clip_false else ", clip_false=false")
        if height > 0.0:
            worst = worst_of(hm["acne_rate"], hm["leak_rate"])
            out.append(shadow_result(
                GROUP_PLANAR, case, f"finite outputs, acne_rate and leak_rate on the floor ≤ {PLANAR_LIMIT} "
                f"(false shadows clipped, the true shadow to the horizon kept)", float(worst), PLANAR_LIMIT,
                bad == 0 and worst <= PLANAR_LIMIT, numbers))
        else:
            out.append(shadow_result(
                GROUP_PLANAR, case, "finite outputs; no planar shadow drawn (the floor gets no direct light "
                "and M = (π·l)I − lπᵀ is singular or flips): floor_darkened = 0", darkened, 0.0,
                bool(bad == 0 and darkened == 0.0), numbers))
    return out


# ----------------------------------------------------------------------------- shadow volumes


def side_plane_scene(size: int) -> Scene:
    """The eye exactly on a shadow volume's side plane: a slab x, z ∈ [−1, 1], y ∈ [2, 3]
    under a point light at (0, 6, 0); its top edge x = 1, y = 3 and the light span the
    plane 3x + y = 6, which holds the eye (1.75, 0.75, 0) exactly (binary fractions)."""
    base = scenes.load("eye_in_shadow", width=size, height=size)
    floor = place("floor", shapes.plane((30.0, 30.0)), "floor")
    slab = place("slab", shapes.box((2.0, 1.0, 2.0)), "slab", (0.0, 2.5, 0.0))
    light = PointLight((0.0, 6.0, 0.0), (120.0, 120.0, 120.0), "key")
    scene = dataclasses.replace(base, name="eye_on_side_plane", objects=(floor, slab), lights=(light,))
    return with_camera(scene, origin=(1.75, 0.75, 0.0), target=(-3.0, 0.0, -3.0))


def volume_cases(ctx: StressContext) -> list:
    out = []
    cases = {"eye inside a volume (eye_in_shadow)": (scenes.load("eye_in_shadow", width=ctx.size,
                                                                 height=ctx.size), True),
             "eye on a volume's side plane": (side_plane_scene(ctx.size), False)}
    for label, (scene, inside) in cases.items():
        orc = stress_oracles(ctx, scene)
        for mode in ("zfail", "auto", "zpass"):
            frame = render(scene, "shadow_volume", {"mode": mode})
            hm = hard_numbers(scene, frame, orc)
            bad = count_nonfinite(frame)
            worst = worst_of(hm["acne_rate"], hm["leak_rate"])
            numbers = {**{k: hm[k] for k in m.HARD_SHADOW_NAMES}, "nonfinite": bad,
                       "pixels": hm["acne_rate_pixels"] + hm["leak_rate_pixels"]}
            if mode != "zpass":
                bound, limit = f"acne_rate and leak_rate ≤ {SV_LIMIT}", SV_LIMIT
                holds = bad == 0 and worst <= SV_LIMIT
            elif inside:
                bound = f"zpass is wrong here: max(acne_rate, leak_rate) ≥ {ZPASS_MIN_ERROR} (the eye is in shadow)"
                limit, holds = ZPASS_MIN_ERROR, bad == 0 and worst >= ZPASS_MIN_ERROR
            else:
                bound = "reported (zpass: the near plane straddles the volume)"
                limit, holds = None, bad == 0 and math.isfinite(worst)
            out.append(shadow_result(GROUP_VOLUME, f"{label}, mode={mode}", bound, worst, limit, holds, numbers))
    return out


# ----------------------------------------------------------------------------- entry


def run(ctx: StressContext) -> list[StressResult]:
    """Every shadow stress case (quick: fewer ranges and angles)."""
    return (depth_range_cases(ctx) + camera_depth_cases(ctx) + grazing_cases(ctx) + planar_cases(ctx)
            + volume_cases(ctx))
