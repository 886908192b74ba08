"""Stress cases for geometry, environment maps and mirrors (issue 8, second half).

`run(ctx)` returns one `StressResult` per case, in five groups:

- "sphere map", "cube map": harness/stress_env.py.
- "offset/scale": box_on_plane moved by +1e5 and scaled by 1e-4 / 1e4 (camera and
  lights with it; point intensities × s² so the image radiance stays the same): the
  rasterizer's shadow metrics against the transform-invariant truth (the oracle of the
  untransformed scene at the same pixel centres) within a stated tolerance of the
  origin's, and the ground truth's own loss (Mitsuba's float32 ray offsets) reported.
- "degenerate triangles": harness/stress_triangles.py.
- "mirrors": two parallel facing mirrors at recursion 8 against the scene's reference
  (mirror chains to the deepest recursion, harness.transport), judged where the chain
  ends lit (the technique draws no shadows in mirrors), and a mirror seen exactly edge-on.

The case functions take what they stress as arguments (a lookup, a draw, a renderer),
so tests can feed a deliberately broken one and see the bound break.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

import scenes
from rasterizer import render
from rasterizer.techniques import mirror
from scenes import shapes
from scenes.model import DirectionalLight, PointLight, RectLight, SphereLight, SpotLight

from . import metrics as m
from .compare import compare, hard_metrics
from .mitsuba_scene import to_mitsuba
from .oracle import mirror_chains
from .reference import oracles, reference
from .stress import StressContext, StressResult
from .stress_env import cube_map_cases, sphere_map_cases
from .stress_geometry_common import at_most, non_finite, result, settings, size
from .stress_triangles import degenerate_cases


# ----------------------------------------------------------------------------- offset / scale


def transform_scene(scene, scale: float = 1.0, offset=(0.0, 0.0, 0.0)):
    """`scene` under the similarity p ↦ scale·p + offset: meshes, camera (near/far × s),
    lights (positions, area-light sizes; point/spot intensities × s² so irradiance
    I/r² — and so the image — stays the same; radiances and directions unchanged)."""
    s, t = float(scale), np.asarray(offset, np.float64)
    mat = np.diag([s, s, s, 1.0])
    mat[:3, 3] = t

    def point(p):
        return tuple(float(x) for x in s * np.asarray(p, np.float64) + t)

    def vec(v):
        return tuple(float(x) * s for x in v)

    cam = dataclasses.replace(scene.camera, origin=point(scene.camera.origin), target=point(scene.camera.target),
                              near=scene.camera.near * s, far=scene.camera.far * s)
    lights = []
    for light in scene.lights:
        if isinstance(light, (PointLight, SpotLight)):
            light = dataclasses.replace(light, position=point(light.position),
                                        intensity=tuple(i * s * s for i in light.intensity))
        elif isinstance(light, RectLight):
            light = dataclasses.replace(light, position=point(light.position), u=vec(light.u), v=vec(light.v))
        elif isinstance(light, SphereLight):
            light = dataclasses.replace(light, position=point(light.position), radius=light.radius * s)
        else:
            assert isinstance(light, DirectionalLight)
        lights.append(light)
    objects = tuple(dataclasses.replace(o, transform=mat @ o.transform, mesh=shapes.transform_mesh(o.mesh, mat))
                    for o in scene.objects)
    return dataclasses.replace(scene, camera=cam, lights=tuple(lights), objects=objects)


TRANSFORMS = (("offset +1e5", 1.0, (1e5, 1e5, 1e5)), ("scale 1e-4", 1e-4, (0.0, 0.0, 0.0)),
              ("scale 1e4", 1e4, (0.0, 0.0, 0.0)))
OFFSET_TECHNIQUES = (("shadow_map", {"slope_bias": 1.0}), ("shadow_volume", {}))
RATE_TOL = 0.01  # |Δ acne_rate|, |Δ leak_rate|: 1 % of the pixels counted
EDGE_TOL = 0.05  # |Δ edge_error| (the band holds few pixels: one pixel is ~1 %)
IMAGE_TOL = 1e-4  # relMSE of the transformed image against the origin's image


def _shadow_numbers(scene, frame, orc) -> dict:
    found = m.summarize(hard_metrics(scene, frame, orc, 2.0))
    return {k: found[k] for k in m.HARD_SHADOW_NAMES}


def _delta(a, b) -> float:
    """|a − b| with None (no pixel counted) equal to None and NaN against a number."""
    if a is None and b is None:
        return 0.0
    if a is None or b is None:
        return math.nan
    return abs(a - b)


def offset_scale_cases(ctx: StressContext, renderer=render, transforms=TRANSFORMS) -> list[StressResult]:
    """box_on_plane at the origin vs transformed. The truth is transform-invariant: the
    oracle of the untransformed scene at the same pixel centres. The transformed
    scene's own Mitsuba oracle is also measured against it: the ground truth's loss."""
    g = "offset/scale"
    px = size(ctx)
    base = scenes.load("box_on_plane", width=px, height=px)
    st = settings(ctx)
    truth = oracles(ctx.mi, base, st, ctx.cache)
    origin = {t: renderer(base, t, p, "phong") for t, p in OFFSET_TECHNIQUES}
    out = []
    for label, s, offset in transforms:
        moved = transform_scene(base, s, offset)
        for tech, params in OFFSET_TECHNIQUES:
            frame = renderer(moved, tech, params, "phong")
            a, b = _shadow_numbers(base, origin[tech], truth), _shadow_numbers(base, frame, truth)
            rates = max(_delta(a["acne_rate"], b["acne_rate"]), _delta(a["leak_rate"], b["leak_rate"]))
            edge = _delta(a["edge_error"], b["edge_error"])
            image = m.relmse(frame.color, origin[tech].color).value
            worst = max(rates / RATE_TOL, edge / EDGE_TOL, image / IMAGE_TOL)
            out.append(result(
                g, f"{tech} {label}",
                f"|Δ acne|, |Δ leak| ≤ {RATE_TOL:g}, |Δ edge| ≤ {EDGE_TOL:g}, image relMSE vs origin ≤ {IMAGE_TOL:g} "
                "(value: worst share of its tolerance)", worst, 1.0, worst <= 1.0, d_rates=rates, d_edge=edge,
                image_relmse=image, non_finite=non_finite(frame.color),
                **{f"origin_{k}": v for k, v in a.items()}, **{f"moved_{k}": v for k, v in b.items()}))
        out.append(_ground_truth_loss(ctx, base, moved, truth, label, st))
    return out


def _ground_truth_loss(ctx, base, moved, truth, label, st) -> StressResult:
    """Mitsuba's own hard-shadow oracle on the transformed scene against the origin's:
    Mitsuba offsets shadow rays by (1 + max|p|)·1500·2⁻²⁴ (include/mitsuba/core/math.h,
    RayEpsilon), an absolute length that at 1e5 is ~9 units and at scale 1e-4 is a tenth
    of the box. Bound: "loss reported" — holds when measured (this is the reference's
    float32 limit, not the rasterizer's)."""
    orc = oracles(ctx.mi, moved, st, ctx.cache)
    ref_lit = np.nan_to_num(truth.hard[0]) > 0.5
    got_lit = np.nan_to_num(orc.hard[0]) > 0.5
    same_obj = (orc.object_id == truth.object_id) & (truth.object_id >= 0)
    flipped = float(np.count_nonzero((ref_lit != got_lit) & same_obj) / max(1, np.count_nonzero(same_obj)))
    numbers = {"object_id_mismatch": float(np.mean(orc.object_id != truth.object_id))}
    if not ctx.quick:  # the path-traced images too (quick mode: oracles only)
        ref0, ref1 = reference(ctx.mi, base, st, ctx.cache), reference(ctx.mi, moved, st, ctx.cache)
        numbers.update(reference_relmse_vs_origin=m.relmse(ref1.mean, ref0.mean).value,
                       noise_floor=ref0.meta["noise_floor"])
    return result("offset/scale", f"ground truth (Mitsuba float32) {label}",
                  "loss reported: share of pixels whose oracle hard visibility differs from the origin's",
                  flipped, None, True, **numbers)


# ----------------------------------------------------------------------------- mirrors


def facing_mirrors_case(ctx: StressContext, depth: int = 8) -> list[StressResult]:
    """two_mirrors (mirrors at x = ±2, parallel, facing) at recursion `depth` against
    the scene's reference (mirror chains to the technique's deepest recursion)."""
    g = "mirrors"
    px = size(ctx)
    scene = scenes.load("two_mirrors", width=px, height=px)
    rec, frame, ref, _ = compare(ctx.mi, scene, "two_mirrors", "mirror", {"depth": depth}, "phong",
                                 settings(ctx), ctx.cache)
    _, levels, _ = mirror.render_levels(scene, {"depth": depth})
    bad = non_finite(frame.color, frame.reflected)
    mm = rec["metrics"]
    out = [result(g, f"parallel facing mirrors, recursion {depth}: finite and level {depth} reached",
                  f"non-finite pixels = 0 and deepest stencil level = {depth}", bad, 0,
                  bad == 0 and int(levels.max()) == depth, deepest_level=int(levels.max()),
                  pixels_at_deepest=int(np.count_nonzero(levels == depth)),
                  integrator_depth=rec["reference"]["integrator"]["max_depth"])]
    # The technique draws no shadows in its reflected worlds (mirror.py's doc); the
    # reference has them, and each deeper level adds reflected floor that the mirrors
    # themselves shadow — so over all mirror pixels deeper is not closer. What recursion
    # must get right: (1) mirror pixels err no more than the surfaces they reflect —
    # relMSE(mirrors) ≤ MIRROR_RATIO × relMSE(other pixels), the same shading error seen
    # through a mirror chain (0.9 reflectance per bounce) plus a margin; (2) over the
    # mirror pixels whose reflection chain ends on a lit surface (oracle.mirror_chains:
    # where the missing shadows do not matter), depth 8 is closer to the reference than
    # depth 1.
    mirror_ids = [i for i, o in enumerate(scene.objects) if scene.material_of(o).is_mirror]
    on_mirror = np.isin(frame.object_id, mirror_ids)
    others = (frame.object_id >= 0) & ~on_mirror
    err = m.relmse(frame.color, ref.mean, mask=on_mirror).value
    err_others = m.relmse(frame.color, ref.mean, mask=others).value
    shallow = render(scene, "mirror", {"depth": 1}, "phong")
    chains = mirror_chains(ctx.mi, to_mitsuba(ctx.mi, scene, ctx.cache.root / "work"), scene,
                           rec["reference"]["integrator"]["max_depth"] - 2)
    lit_end = on_mirror & (chains.reflections > 0) & chains.lit.all(axis=0)
    err_lit = m.relmse(frame.color, ref.mean, mask=lit_end).value
    err_lit_shallow = m.relmse(shallow.color, ref.mean, mask=lit_end).value
    ratio = err / err_others
    common = dict(relmse_mirrors=err, relmse_others=err_others,
                  relmse_mirrors_depth1=m.relmse(shallow.color, ref.mean, mask=on_mirror).value,
                  relmse_lit_ends=err_lit, relmse_lit_ends_depth1=err_lit_shallow, lit_end_pixels=int(lit_end.sum()),
                  relmse_image=mm.get("relmse"), noise_floor_mirrors=m.noise_floor(ref.mean, ref.variance, mask=on_mirror),
                  mirror_pixels=int(on_mirror.sum()), spp=rec["reference"]["spp"])
    out.append(at_most(g, f"parallel facing mirrors, recursion {depth}: mirror pixels vs the rest",
                       "relMSE(mirror pixels) / relMSE(other pixels)", ratio, MIRROR_RATIO, **common))
    out.append(result(g, f"parallel facing mirrors: recursion {depth} closer to the truth than recursion 1",
                      f"relMSE(depth {depth}) < relMSE(depth 1) over the mirror pixels whose chain ends lit, "
                      f"both vs the one depth-{depth + 2} reference", err_lit, err_lit_shallow,
                      err_lit < err_lit_shallow, **common))
    return out


MIRROR_RATIO = 1.25


def edge_on_mirror_case(ctx: StressContext, renderer=render) -> list[StressResult]:
    """two_mirrors with the camera in the left mirror's plane (x = −2) looking along it:
    the mirror projects to the image's centre line, between pixel columns."""
    g = "mirrors"
    px = size(ctx)
    base = scenes.load("two_mirrors", width=px, height=px)
    mirror_id = next(i for i, o in enumerate(base.objects) if o.name == "mirror_left")
    plane = base.objects[mirror_id].mesh.plane()
    out = []
    for label, shift in (("exactly in its plane", 0.0), ("1e-9 in front of it", 1e-9)):
        origin = np.array([-2.0 + shift, 1.35, 5.0])
        cam = dataclasses.replace(base.camera, origin=tuple(origin), target=(-2.0 + shift, 1.35, 0.0), up=(0.0, 1.0, 0.0))
        scene = dataclasses.replace(base, camera=cam)
        try:
            frame = renderer(scene, "mirror", {"depth": 8}, "phong")
        except Exception as exc:
            out.append(result(g, f"mirror seen edge-on ({label})", "no crash", math.nan, 0, False,
                              error=f"{type(exc).__name__}: {exc}"))
            continue
        bad = non_finite(frame.color, frame.reflected)
        covered = int(np.count_nonzero(frame.object_id == mirror_id))
        out.append(result(g, f"mirror seen edge-on ({label}), recursion 8",
                          f"non-finite pixels = 0 and mirror pixels ≤ {px} (one column at most)",
                          covered, px, bad == 0 and covered <= px, non_finite=bad,
                          eye_to_plane=float(plane[:3] @ origin + plane[3])))
    return out


# ----------------------------------------------------------------------------- entry point


def run(ctx: StressContext) -> list[StressResult]:
    """Every case of this half of the stress suite (see the module doc)."""
    out = []
    for part in (sphere_map_cases, cube_map_cases, offset_scale_cases, degenerate_cases, facing_mirrors_case,
                 edge_on_mirror_case):
        start = time.perf_counter()
        found = part(ctx)
        seconds = time.perf_counter() - start
        out += [dataclasses.replace(r, numbers={**r.numbers, "part_time_s": seconds}) for r in found]
    return out
