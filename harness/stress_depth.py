"""The depth-precision half of the shadow stress cases (`penumbra stress`, issue 8;
harness/stress_shadows.py runs them with the others): the shadow map's and the camera's
depth buffers at extreme near/far ranges. Measured against the exact oracles with the
hard-shadow metrics of docs/metrics.md (band 2 px), as every shadow case. Groups:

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
from scenes.model import Material, Scene, SpotLight

from . import metrics as m
from .stress import StressContext
from .stress_shadow_common import (BAND_PX, SLACK, count_nonfinite, place, shadow_result, stress_oracles,
                                   with_camera)

GROUP_DEPTH = "depth range"
GROUP_CAMERA = "camera depth"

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

DECAL_HEIGHT = 2e-3  # metres above the floor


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


def map_axis(sm) -> np.ndarray:
    """(3,) unit view axis of a perspective ShadowMap: clip w = −z_e is row 3 of view_proj."""
    w_row = sm.view_proj[0, 3, :3]
    return w_row / np.linalg.norm(w_row)


def map_frustum(sm) -> tuple[float, float]:
    """(near, far) of a perspective ShadowMap, read back from its view_proj: GL's
    perspective gives clip z = A·z_e + B (A = (f+n)/(n−f), B = 2fn/(n−f)); z_e = 0 at
    the light, −1 one unit along the axis; then n = B/(A − 1), f = B/(A + 1)."""
    row = sm.view_proj[0, 2]
    b = float(row @ np.append(sm.origin, 1.0))
    a = b - float(row @ np.append(sm.origin + map_axis(sm), 1.0))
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
    orc = stress_oracles(ctx, scene)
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
        near, far = map_frustum(sm)
        unsafe, error, margin = depth_model(orc.position[counted], orc.normal[counted], light.position, map_axis(sm),
                                            texel_scale, near, far, model_format or p["depth_format"], NORMAL_OFFSET)
        share = float(unsafe.mean()) if len(unsafe) else 0.0
        hm, hm0 = (_hard_masked(f, orc, valid) for f in (frame, sw.frame(i + 1)))
        numbers = _depth_numbers(hm, hm0, share, error, margin, near, far, count_nonfinite(frame))
        bound, limit, holds = _depth_bound(numbers)
        fitted = p["light_far"] == 0.0
        what = f"fitted near={near:.3g} far={far:.3g}" if fitted else f"near={p['light_near']:g} far={p['light_far']:g}"
        out.append(shadow_result(GROUP_DEPTH, f"{p['depth_format']} {what}", bound, numbers["acne_rate"], limit,
                                 bool(holds), numbers))
    return out


# ----------------------------------------------------------------------------- camera depth


def decal_scene(size: int, near: float, far: float) -> Scene:
    """box_on_plane plus a 2 m × 2 m decal DECAL_HEIGHT above the floor (drawn after it),
    camera near/far replaced."""
    base = scenes.load("box_on_plane", width=size, height=size)
    decal = place("decal", shapes.plane((2.0, 2.0)), "decal", (-2.0, DECAL_HEIGHT, 1.5))
    materials = {**base.materials, "decal": Material("decal", (0.2, 0.6, 0.3))}
    scene = dataclasses.replace(base, objects=base.objects + (decal,), materials=materials)
    return with_camera(scene, near=near, far=far)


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
        orc = stress_oracles(ctx, scene)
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
        ok = math.isfinite(rate) and abs(rate - predicted) <= Z_FIGHT_TOLERANCE and count_nonfinite(frame) == 0
        out.append(shadow_result(
            group=GROUP_CAMERA, case=f"float32 camera near={near:g} far={far:g}, decal {DECAL_HEIGHT:g} m",
            bound=f"z_fight_rate within {Z_FIGHT_TOLERANCE} of the float32 prediction {predicted:.3f}",
            value=rate, limit=predicted + Z_FIGHT_TOLERANCE if math.isfinite(predicted) else None, holds=bool(ok),
            numbers={"z_fight_rate": rate, "predicted": predicted, "z_fight_rate_all": rate_all,
                     "decal_pixels": int(pixels.sum()), "near": near, "far": far,
                     "nonfinite": count_nonfinite(frame)}))
    return out


def _eye_depth(scene: Scene, position: np.ndarray) -> np.ndarray:
    """(H, W) eye-space depth −z_e of world points (H, W, 3)."""
    view, _ = camera_matrices(scene.camera)
    p = np.asarray(position, np.float64)
    return -(p @ view[2, :3] + view[2, 3])
