"""The shadow half of `penumbra stress` (issue 8): depth precision, grazing light, the
singular planar shadow matrix, and the eye inside / on a shadow volume.

Every case builds its scene in code (a library scene changed with dataclasses.replace,
or model objects), renders it, measures it against the exact oracles
(`harness.reference.oracles`: primary hit and hard visibility at the rasterizer's pixel
centres) with the hard-shadow metrics of docs/metrics.md (`acne_rate`, `leak_rate`,
`edge_error`, band 2 px), and states its bound. Groups (`GROUP_*`):

- depth range — shadow maps: a spot light's perspective frustum forced to near 1e-3
  and far 1e1 … 1e5 (`light_near` / `light_far`), plus the technique's own fit; depth
  formats float32, unorm24, unorm16; normal offset 1 texel (no-bias acne reported
  alongside). Bound: acne only where the precision model (`depth_model`) says the
  format's depth error reaches the normal offset's margin: acne_rate ≤ unsafe share +
  0.01 — or, where the model calls most pixels unsafe (unorm16 at near 1e-3), the acne
  is reported, not bounded (which pixels show it depends on rounding).
- camera depth — z-fighting in the camera's float32 depth buffer between the floor and
  a decal DECAL_HEIGHT above it, camera near/far as above. Bound: the z_fight_rate is
  within 0.02 of what float32 window depth predicts (`z_fight_prediction`).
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

Metric added here (not in harness.metrics, it needs the scene): `z_fight_rate` — the
share of the decal's oracle pixels, off id edges (1 px) and within the camera's
[near, far], where the rasterizer sees another object.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

import scenes
from rasterizer import render
from rasterizer.geometry import camera_matrices, camera_rays
from rasterizer.techniques import shadow_map
from scenes import shapes
from scenes.model import Material, Object, PointLight, Scene, SpotLight

from . import metrics as m
from .compare import hard_metrics
from .reference import ReferenceSettings, oracles
from .stress import StressContext, StressResult

GROUP_DEPTH = "depth range"
GROUP_CAMERA = "camera depth"
GROUP_GRAZING = "grazing light"
GROUP_PLANAR = "planar singular"
GROUP_VOLUME = "shadow volume eye"

#: Oracle settings: hard visibility needs no light samples (area_samples is for area lights).
SETTINGS = ReferenceSettings(area_samples=4)
BAND_PX = 2.0
#: Slack on the "no acne / no leak" bounds: pixels where a 1-px silhouette of the
#: rasterizer and the oracle disagree without being an id edge.
SLACK = 0.01
SV_LIMIT = 0.005
#: Planar shadows are exact projections: off the band, at most 1 pixel in 1000 may
#: differ between rasterized coverage and the ray-traced oracle.
PLANAR_LIMIT = 0.001
ZPASS_MIN_ERROR = 0.25
Z_FIGHT_TOLERANCE = 0.02

NEAR = 1e-3
FARS = (1e1, 1e3, 1e5)
FARS_QUICK = (1e1, 1e5)
FORMATS = tuple(shadow_map.DEPTH_FORMATS)  # float32, unorm24, unorm16
MAP_RESOLUTION = 1024
MAP_RESOLUTION_QUICK = 512
SPOT_CUTOFF = 60.0  # degrees: the widest spot shadow_map draws as one perspective map
SPOT_TARGET = (0.0, 0.5, 0.0)  # the box: the floor then lies at varying eye depths
NORMAL_OFFSET = 1.0  # texels: enough for any plane in exact arithmetic (see depth_model)
#: Above this share of pixels the model calls unsafe, the acne is reported, not bounded.
UNSAFE_REPORT_ONLY = 0.5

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

DECAL_HEIGHT = 2e-3  # metres above the floor
PLANAR_HEIGHTS = {"just above (π·l = +1e-3)": 1e-3, "on the plane (π·l = 0)": 0.0,
                  "just below (π·l = −1e-3)": -1e-3}


# ----------------------------------------------------------------------------- helpers


def _result(group: str, case: str, bound: str, value: float, limit, holds: bool, numbers: dict) -> StressResult:
    """A StressResult whose non-finite numbers are None (no pixel counted), so the
    record is valid JSON (as harness.metrics.summarize does for records)."""
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in numbers.items()}
    return StressResult(group, case, bound, float(value), None if limit is None else float(limit), bool(holds), clean)


def _worst(*values: float) -> float:
    """The largest of some rates; NaN when any is NaN (a rate over no pixel proves nothing)."""
    return float(np.max(np.asarray(values, np.float64)))


def _oracles(ctx: StressContext, scene: Scene):
    return oracles(ctx.mi, scene, SETTINGS, ctx.cache)


def _nonfinite(frame) -> int:
    """Number of NaN/Inf values in the frame's colour, depth, shadow and position."""
    return int(sum((~np.isfinite(a)).sum() for a in (frame.color, frame.depth, frame.shadow, frame.position)))


def _hard(scene: Scene, frame, orc) -> dict:
    """acne_rate, leak_rate, edge_error (floats, NaN when no pixel counts) and the
    number of pixels each is over."""
    found = hard_metrics(scene, frame, orc, BAND_PX)
    out = {name: float(x.value) for name, x in found.items()}
    out.update({f"{name}_pixels": int(x.count) for name, x in found.items()})
    return out


def _with_camera(scene: Scene, **changes) -> Scene:
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, **changes))


def _place(name: str, mesh, material: str, translate=(0.0, 0.0, 0.0)) -> Object:
    matrix = shapes.compose_transform(translate, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    return Object(name, "mesh", {}, matrix, material, shapes.transform_mesh(mesh, matrix))


# ----------------------------------------------------------------------------- depth range


def depth_error_window(depth_format: str) -> float:
    """Worst |stored − receiver| window-depth error of one depth compare, both depths of
    the same surface point, z_w in [0.5, 1): the stored depth rounds to the format
    (half a step for unorm_n, half an ulp for float32) and both sides round to float32
    (half an ulp, 2⁻²⁴ in [0.5, 1), each)."""
    bits = shadow_map.DEPTH_FORMATS[depth_format]
    return 2.0**-24 + (0.5 / (2**bits - 1) if bits else 0.0)


def depth_model(position, normal, light_pos, axis, texel_scale: float, near: float, far: float,
                depth_format: str, normal_offset: float):
    """The precision model of a perspective shadow-map compare (first order,
    plane-local): returns (unsafe (K,) bool — acne is possible there, error (K,),
    margin (K,) in eye-depth metres).

    position, normal: (K, 3) world receiver points and unit normals (any sign); axis:
    (3,) unit view axis of the light frustum; texel_scale: world size of one texel per
    unit eye depth (2·tan(fov/2)/R).
    With x = p − l, the eye depth is z = x·axis and one texel spans texel_scale·z.
    Window depth z_w = f/(f−n)·(1 − n/z), so a window error Δ (`depth_error_window`) is
    an eye-depth error Δ·(f−n)·z²/(f·n) (its derivative; the precision argument of the
    shadow-acne slides: it grows with z²/n and hardly depends on f).
    The receiver's plane n·x = c has |c| = dist·cosθ (θ: normal to light ray). On it
    z = c/(n·(u, v, 1)) in image coordinates (u, v), so over one texel its eye depth
    changes by sinφ·z/|c|·texel (φ: normal to the axis); the texel centre lies up to
    half a diagonal (1/√2 texel) from the lookup point. The normal offset t = k texels
    moves the lookup point t off the plane, which then lies t/cosθ behind it along its
    light ray: an eye-depth margin t·(z/dist)/cosθ. So
    margin = texel·z/(dist·cosθ)·(k − sinφ/√2), > 0 for k = 1 and any plane; acne is
    possible where error ≥ margin."""
    x = np.asarray(position, np.float64) - np.asarray(light_pos, np.float64)
    a = np.asarray(axis, np.float64)
    dist = np.linalg.norm(x, axis=1)
    z = x @ a
    n = np.asarray(normal, np.float64)
    cos_theta = np.maximum(np.abs(np.einsum("kc,kc->k", n, x)) / dist, 1e-12)
    sin_phi = np.sqrt(np.clip(1.0 - (n @ a) ** 2, 0.0, 1.0))
    texel = texel_scale * z
    margin = texel * z / (dist * cos_theta) * (normal_offset - sin_phi / math.sqrt(2.0))
    error = depth_error_window(depth_format) * (far - near) * z**2 / (far * near)
    return error >= margin, error, margin


def spot_scene(size: int) -> Scene:
    """box_on_plane with its point light made a spot aimed at the box, SPOT_CUTOFF wide
    (one perspective map instead of a cube of six: the same depth precision, a sixth of
    the draws; tilted, so the floor spans many depths and their rounding varies)."""
    scene = scenes.load("box_on_plane", width=size, height=size)
    key = scene.lights[0]
    axis = np.asarray(SPOT_TARGET) - np.asarray(key.position)
    axis = tuple(float(c) for c in axis / np.linalg.norm(axis))
    spot = SpotLight(key.position, axis, key.intensity, SPOT_CUTOFF, SPOT_CUTOFF - 5.0, "key")
    return dataclasses.replace(scene, lights=(spot,))


def _in_cone(light: SpotLight, position: np.ndarray) -> np.ndarray:
    """(H, W) bool: inside the spot's cutoff cone (where its map applies)."""
    x = np.asarray(position, np.float64) - np.asarray(light.position, np.float64)
    cos = (x @ np.asarray(light.direction, np.float64)) / np.maximum(np.linalg.norm(x, axis=-1), 1e-30)
    return cos >= math.cos(math.radians(light.cutoff_angle))


def _axis(sm) -> np.ndarray:
    """(3,) unit view axis of a perspective ShadowMap: clip w = −z_e is row 3 of view_proj."""
    w_row = sm.view_proj[0, 3, :3]
    return w_row / np.linalg.norm(w_row)


def _frustum(sm) -> tuple[float, float]:
    """(near, far) of a perspective ShadowMap, read back from its view_proj: GL's
    perspective gives clip z = A·z_e + B (A = (f+n)/(n−f), B = 2fn/(n−f)); z_e = 0 at
    the light, −1 one unit along the axis; then n = B/(A − 1), f = B/(A + 1)."""
    row = sm.view_proj[0, 2]
    b = float(row @ np.append(sm.origin, 1.0))
    a = b - float(row @ np.append(sm.origin + _axis(sm), 1.0))
    return b / (a - 1.0), b / (a + 1.0)


def _hard_masked(frame, orc, valid, light: int = 0) -> dict:
    """acne_rate, leak_rate, edge_error of light `light` over `valid` pixels (NaN when
    none counts), and the number of pixels each is over."""
    found = m.hard_shadow_metrics(frame.shadow[light], np.nan_to_num(orc.hard[light]) > 0.5, valid, BAND_PX)
    out = {name: float(x.value) for name, x in found.items()}
    out.update({f"{name}_pixels": int(x.count) for name, x in found.items()})
    return out


def _depth_numbers(hm: dict, hm0: dict, share: float, error, margin, near, far, bad: int) -> dict:
    return {"acne_rate": hm["acne_rate"], "leak_rate": hm["leak_rate"], "edge_error": hm["edge_error"],
            "acne_rate_no_bias": hm0["acne_rate"], "unsafe_share": share,
            "depth_error_max_m": float(error.max()) if len(error) else math.nan,
            "margin_min_m": float(margin.min()) if len(margin) else math.nan,
            "light_near": near, "light_far": far, "pixels": hm["acne_rate_pixels"], "nonfinite": bad}


def _depth_bound(numbers: dict) -> tuple[str, float | None, bool]:
    """(bound text, limit, holds) of one depth-range case."""
    share, acne, bad = numbers["unsafe_share"], numbers["acne_rate"], numbers["nonfinite"]
    if share > UNSAFE_REPORT_ONLY:
        return (f"finite outputs; acne reported, not bounded: the precision model predicts acne possible at "
                f"{share:.0%} of the lit pixels (depth error up to {numbers['depth_error_max_m']:.3g} m vs a "
                f"normal-offset margin from {numbers['margin_min_m']:.3g} m); which pixels show it depends on "
                f"which way their depth rounds"), None, bad == 0
    limit = share + SLACK
    return (f"finite outputs and acne_rate ≤ unsafe share {share:.3f} + {SLACK} (normal_offset {NORMAL_OFFSET:g} "
            f"texel: acne only where the format's depth error ≥ the offset's margin)"), limit, \
        bad == 0 and math.isfinite(acne) and acne <= limit


def depth_range_cases(ctx: StressContext, formats=FORMATS, fars=None, model_format: str | None = None) -> list:
    """Shadow-map acne vs the light frustum's depth range and format (`spot_scene`,
    R = 1024, quick 512), each with normal_offset 1 texel (bounded) and without bias
    (reported). `model_format` evaluates the bound with another format's precision
    (tests use it to show the bound breaks when the model is wrong)."""
    fars = fars if fars is not None else (FARS_QUICK if ctx.quick else FARS)
    scene = spot_scene(ctx.size)
    light = scene.lights[0]
    orc = _oracles(ctx, scene)
    ranges = [(0.0, 0.0)] + [(NEAR, f) for f in fars]  # (0, 0): the technique's own fit
    variations = [{"depth_format": fmt, "light_near": n, "light_far": f, "normal_offset": k}
                  for fmt in formats for n, f in ranges for k in (NORMAL_OFFSET, 0.0)]
    resolution = MAP_RESOLUTION_QUICK if ctx.quick else MAP_RESOLUTION
    sw = shadow_map.sweep(scene, variations, base={"resolution": resolution})
    valid = m.valid_mask(sw.frame(0).object_id, orc.object_id, facing=orc.facing[0]) & _in_cone(light, orc.position)
    lit = np.nan_to_num(orc.hard[0]) > 0.5
    counted = valid & lit & ~m.boundary_band(lit, BAND_PX, valid)
    texel_scale = 2.0 * math.tan(math.radians(light.cutoff_angle)) / resolution
    out = []
    for i in range(0, len(variations), 2):
        p = variations[i]
        frame = sw.frame(i)
        sm = sw.maps[tuple(sw.params[i][k] for k in shadow_map.DEPTH_KEYS)][0]
        near, far = _frustum(sm)
        unsafe, error, margin = depth_model(orc.position[counted], orc.normal[counted], light.position, _axis(sm),
                                            texel_scale, near, far, model_format or p["depth_format"], NORMAL_OFFSET)
        share = float(unsafe.mean()) if len(unsafe) else 0.0
        hm, hm0 = (_hard_masked(f, orc, valid) for f in (frame, sw.frame(i + 1)))
        numbers = _depth_numbers(hm, hm0, share, error, margin, near, far, _nonfinite(frame))
        bound, limit, holds = _depth_bound(numbers)
        fitted = p["light_far"] == 0.0
        what = f"fitted near={near:.3g} far={far:.3g}" if fitted else f"near={p['light_near']:g} far={p['light_far']:g}"
        out.append(_result(GROUP_DEPTH, f"{p['depth_format']} {what}", bound, numbers["acne_rate"], limit,
                                bool(holds), numbers))
    return out


# ----------------------------------------------------------------------------- camera depth


def decal_scene(size: int, near: float, far: float) -> Scene:
    """box_on_plane plus a 2 m × 2 m decal DECAL_HEIGHT above the floor (drawn after it),
    camera near/far replaced."""
    base = scenes.load("box_on_plane", width=size, height=size)
    decal = _place("decal", shapes.plane((2.0, 2.0)), "decal", (-2.0, DECAL_HEIGHT, 1.5))
    materials = {**base.materials, "decal": Material("decal", (0.2, 0.6, 0.3))}
    scene = dataclasses.replace(base, objects=base.objects + (decal,), materials=materials)
    return _with_camera(scene, near=near, far=far)


def z_fight_prediction(scene: Scene, decal_pixels: np.ndarray, dtype=np.float32) -> np.ndarray:
    """(H, W) bool: the decal loses the depth test to the floor under it where their
    window depths round to `dtype` in the wrong order (LESS, floor drawn first: equal
    depths keep the floor). decal_pixels: (H, W) bool; depths along the pixel-centre rays
    (rasterizer.geometry.camera_rays) to the planes y = DECAL_HEIGHT and y = 0."""
    cam = scene.camera
    view, proj = camera_matrices(cam)
    eye = np.asarray(cam.origin, np.float64)
    rays = camera_rays(cam)

    def window(height):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (height - eye[1]) / rays[..., 1]
        p = np.concatenate([eye + t[..., None] * rays, np.ones(t.shape + (1,))], axis=-1)
        clip = p @ (proj @ view).T
        return np.clip(clip[..., 2] / clip[..., 3] * 0.5 + 0.5, 0.0, 1.0).astype(dtype)

    return decal_pixels & (window(DECAL_HEIGHT) >= window(0.0))


def camera_depth_cases(ctx: StressContext, fars=None, dtype=np.float32) -> list:
    """z-fighting of a decal over the floor vs the camera's near/far (float32 depth)."""
    fars = fars if fars is not None else (FARS_QUICK if ctx.quick else FARS)
    base = scenes.load("box_on_plane", width=ctx.size, height=ctx.size).camera
    out = []
    for near, far in [(base.near, base.far)] + [(NEAR, f) for f in fars]:
        scene = decal_scene(ctx.size, near, far)
        orc = _oracles(ctx, scene)
        frame = render(scene, "forward")
        decal = len(scene.objects) - 1
        eye_z = _eye_depth(scene, orc.position)
        inside = (eye_z >= near) & (eye_z <= far)
        off_edge = m.valid_mask(orc.object_id, orc.object_id, edge_px=1)
        pixels = (orc.object_id == decal) & off_edge & inside
        fight = pixels & (frame.object_id != orc.object_id)
        rate = float(fight.sum() / pixels.sum()) if pixels.any() else math.nan
        predicted_map = z_fight_prediction(scene, pixels, dtype)
        predicted = float(predicted_map.sum() / pixels.sum()) if pixels.any() else math.nan
        all_pixels = (orc.object_id >= 0) & off_edge & inside
        rate_all = float((all_pixels & (frame.object_id != orc.object_id)).sum() / max(all_pixels.sum(), 1))
        ok = math.isfinite(rate) and abs(rate - predicted) <= Z_FIGHT_TOLERANCE and _nonfinite(frame) == 0
        out.append(_result(
            group=GROUP_CAMERA, case=f"float32 camera near={near:g} far={far:g}, decal {DECAL_HEIGHT:g} m",
            bound=f"z_fight_rate within {Z_FIGHT_TOLERANCE} of the float32 prediction {predicted:.3f}",
            value=rate, limit=predicted + Z_FIGHT_TOLERANCE if math.isfinite(predicted) else None, holds=bool(ok),
            numbers={"z_fight_rate": rate, "predicted": predicted, "z_fight_rate_all": rate_all,
                     "decal_pixels": int(pixels.sum()), "near": near, "far": far,
                     "nonfinite": _nonfinite(frame)}))
    return out


def _eye_depth(scene: Scene, position: np.ndarray) -> np.ndarray:
    """(H, W) eye-space depth −z_e of world points (H, W, 3)."""
    view, _ = camera_matrices(scene.camera)
    p = np.asarray(position, np.float64)
    return -(p @ view[2, :3] + view[2, 3])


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
        orc = _oracles(ctx, scene)
        sw = shadow_map.sweep(scene, list(BIAS_KINDS.values()))
        for i, kind in enumerate(BIAS_KINDS):
            frame = sw.frame(i)
            hm = _hard(scene, frame, orc)
            bad = _nonfinite(frame)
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
            out.append(_result(GROUP_GRAZING, f"{angle:g}° from the normal, {kind}", bound, acne, limit, holds,
                               numbers))
    return out


# ----------------------------------------------------------------------------- planar


def planar_scene(size: int, light_height: float) -> Scene:
    """A floor (y = 0) and a 1 m box sunk 0.25 m into it (parts behind the receiver
    plane), a point light `light_height` above the floor beside the box."""
    base = scenes.load("false_shadow", width=size, height=size)
    floor = _place("floor", shapes.plane((14.0, 14.0)), "floor")
    box = _place("box", shapes.box((1.0, 1.0, 1.0)), "pillar", (0.0, 0.25, 0.0))
    light = PointLight((2.0, light_height, 0.5), (20.0, 20.0, 20.0), "low")
    return dataclasses.replace(base, objects=(floor, box), lights=(light,))


def planar_cases(ctx: StressContext, clip_false: bool = True, heights=None) -> list:
    """Planar shadows with the light just above, on and just below the floor's plane.
    Measured on the floor (the one planar receiver; the technique leaves other
    receivers lit by design)."""
    out = []
    for label, height in (heights or PLANAR_HEIGHTS).items():
        scene = planar_scene(ctx.size, height)
        orc = _oracles(ctx, scene)
        frame = render(scene, "planar", {"clip_false": clip_false})
        bad = _nonfinite(frame)
        floor = (orc.object_id == 0) & (frame.object_id == 0)
        valid = m.valid_mask(frame.object_id, orc.object_id, facing=orc.facing[0]) & floor
        found = m.hard_shadow_metrics(frame.shadow[0], np.nan_to_num(orc.hard[0]) > 0.5, valid, BAND_PX)
        hm = {k: float(x.value) for k, x in found.items()}
        darkened = float((frame.shadow[0][floor] < 0.5).mean()) if floor.any() else math.nan
        numbers = {**hm, "acne_pixels": found["acne_rate"].count, "leak_pixels": found["leak_rate"].count,
                   "floor_darkened": darkened, "nonfinite": bad, "light_height": height}
        case = f"light {label}" + ("" if clip_false else ", clip_false=false")
        if height > 0.0:
            worst = _worst(hm["acne_rate"], hm["leak_rate"])
            out.append(_result(
                GROUP_PLANAR, case, f"finite outputs, acne_rate and leak_rate on the floor ≤ {PLANAR_LIMIT} "
                f"(false shadows clipped, the true shadow to the horizon kept)", float(worst), PLANAR_LIMIT,
                bad == 0 and worst <= PLANAR_LIMIT, numbers))
        else:
            out.append(_result(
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
    floor = _place("floor", shapes.plane((30.0, 30.0)), "floor")
    slab = _place("slab", shapes.box((2.0, 1.0, 2.0)), "slab", (0.0, 2.5, 0.0))
    light = PointLight((0.0, 6.0, 0.0), (120.0, 120.0, 120.0), "key")
    scene = dataclasses.replace(base, name="eye_on_side_plane", objects=(floor, slab), lights=(light,))
    return _with_camera(scene, origin=(1.75, 0.75, 0.0), target=(-3.0, 0.0, -3.0))


def volume_cases(ctx: StressContext) -> list:
    out = []
    cases = {"eye inside a volume (eye_in_shadow)": (scenes.load("eye_in_shadow", width=ctx.size,
                                                                 height=ctx.size), True),
             "eye on a volume's side plane": (side_plane_scene(ctx.size), False)}
    for label, (scene, inside) in cases.items():
        orc = _oracles(ctx, scene)
        for mode in ("zfail", "auto", "zpass"):
            frame = render(scene, "shadow_volume", {"mode": mode})
            hm = _hard(scene, frame, orc)
            bad = _nonfinite(frame)
            worst = _worst(hm["acne_rate"], hm["leak_rate"])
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
            out.append(_result(GROUP_VOLUME, f"{label}, mode={mode}", bound, worst, limit, holds, numbers))
    return out


# ----------------------------------------------------------------------------- entry


def run(ctx: StressContext) -> list[StressResult]:
    """Every shadow stress case (quick: fewer ranges and angles)."""
    return (depth_range_cases(ctx) + camera_depth_cases(ctx) + grazing_cases(ctx) + planar_cases(ctx)
            + volume_cases(ctx))
