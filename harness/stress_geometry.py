"""Stress cases for geometry, environment maps and mirrors (issue 8, second half).

`run(ctx)` returns one `StressResult` per case, in five groups:

- "sphere map": GL_SPHERE_MAP at and around its singular direction R_eye = (0, 0, −1)
  (lookups finite, and within the environment's own variation over the cone the rim
  texels see), plus a render of env_mirrors (no NaN pixel).
- "cube map": directions on the 12 seams and 8 corners and 1 ulp around them (finite,
  no crack: a pair of directions straddling a seam gives nearly equal values), plus
  renders of env_checker / env_mirrors (no NaN pixel).
- "offset/scale": box_on_plane moved by +1e5 and scaled by 1e-4 / 1e4 (camera and
  lights with it; point intensities × s² so the image radiance stays the same): the
  rasterizer's shadow metrics against the transform-invariant truth (the oracle of the
  untransformed scene at the same pixel centres) within a stated tolerance of the
  origin's, and the ground truth's own loss (Mitsuba's float32 ray offsets) reported.
- "degenerate triangles": rasterizer.pipeline.draw with zero-area, 1e-7-wide, duplicate
  vertex, behind-the-eye, near-crossing and 1e6-unit triangles: no NaN, and tiled
  meshes still cover each pixel exactly once.
- "mirrors": two parallel facing mirrors at recursion 8 against the scene's reference
  (mirror chains to the deepest recursion, harness.transport), judged where the chain
  ends lit (the technique draws no shadows in mirrors), and a mirror seen exactly edge-on.

The case functions take what they stress as arguments (a lookup, a draw), so tests can
feed a deliberately broken one and see the bound break.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

import scenes
from rasterizer import render
from rasterizer.framebuffer import Framebuffer
from rasterizer.geometry import camera_matrices
from rasterizer.pipeline import draw
from rasterizer.state import Cull, DepthState, Func, PipelineState, StencilFace, StencilOp, StencilState
from rasterizer.techniques import cubemap, mirror, spheremap
from scenes import shapes
from scenes.model import DirectionalLight, PointLight, RectLight, SphereLight, SpotLight

from . import metrics as m
from .compare import compare, hard_metrics
from .mitsuba_scene import to_mitsuba
from .oracle import mirror_chains
from .reference import ReferenceSettings, oracles, reference
from .stress import StressContext, StressResult

EPS32 = float(np.finfo(np.float32).eps)  # 2⁻²³: one float32 ulp at 1.0


# ----------------------------------------------------------------------------- helpers


def result(group: str, case: str, bound: str, value: float, limit, holds: bool, **numbers) -> StressResult:
    """A StressResult whose `holds` is False whenever the value is not finite."""
    value = float(value)
    return StressResult(group, case, bound, value, None if limit is None else float(limit),
                        bool(holds) and math.isfinite(value), _clean(numbers))


def _clean(numbers: dict) -> dict:
    out = {}
    for k, v in numbers.items():
        if isinstance(v, (bool, np.bool_)):
            out[k] = int(v)
        elif isinstance(v, (int, np.integer)):
            out[k] = int(v)
        elif isinstance(v, (float, np.floating)):
            out[k] = float(v)
        elif v is None:
            out[k] = "n/a"
        else:
            out[k] = str(v)
    return out


def at_most(group: str, case: str, what: str, value: float, limit: float, **numbers) -> StressResult:
    """The common bound `what ≤ limit`."""
    return result(group, case, f"{what} ≤ {limit:.3g}", value, limit, value <= limit, **numbers)


def non_finite(*arrays) -> int:
    """Number of NaN/inf entries over all arrays (None skipped)."""
    return int(sum(np.count_nonzero(~np.isfinite(a)) for a in arrays if a is not None))


def settings(ctx: StressContext) -> ReferenceSettings:
    return ReferenceSettings(spp=8 if ctx.quick else 16, seeds=2, area_samples=4)


def size(ctx: StressContext) -> int:
    return min(ctx.size, 64) if ctx.quick else ctx.size


def ulp_neighbours(d: np.ndarray) -> np.ndarray:
    """(K, 3) directions → (K, 7, 3): each direction and its ±1 ulp steps in every
    component (np.nextafter towards ±inf)."""
    out = [d]
    for c in range(3):
        for toward in (np.inf, -np.inf):
            e = d.copy()
            e[:, c] = np.nextafter(d[:, c], toward)
            out.append(e)
    return np.stack(out, axis=1)


# ----------------------------------------------------------------------------- sphere map

NEIGHBOURHOOD = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-9)  # rad from eye −z: m = 4·sin(θ/2) ≥ EPS
SINGULAR = (0.0, 1e-12)  # m < spheremap.EPS: the rim value by definition
SPHERE_ANGLES = NEIGHBOURHOOD + SINGULAR
N_AZIMUTH = 64


def near_singular_directions(angles=SPHERE_ANGLES, n_azimuth: int = N_AZIMUTH) -> np.ndarray:
    """(A, Φ, 3) float64 eye-space unit directions at `angles` from the singular
    direction (0, 0, −1), at n_azimuth azimuths (offset by ½ step: off the axes)."""
    th = np.asarray(angles, np.float64)[:, None]
    ph = (np.arange(n_azimuth) + 0.5) * 2 * np.pi / n_azimuth
    return np.stack(np.broadcast_arrays(np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), -np.cos(th)), axis=-1)


def rim_cone_variation(smap: spheremap.SphereMap) -> tuple[float, float]:
    """The environment's own variation where a near-singular lookup can read: the
    directions (m → 0) land on the texture's rim circle |(s, t) − ½| = cos(θ/2)/2 → ½
    (OpenGL 2.1 §2.11.4: m = 4 sin(θ/2), |(Rx, Ry)| = sin θ), whose bilinear taps are
    texels within √2 texels of it, or the rim fill. Returns (max |texel − rim| over those
    texels, per channel; the cone's half-angle in rad: α = 2·acos(r_min), the angle to
    eye −z of the texel at disc radius r_min = 1 − 2√2/res)."""
    res = smap.image.shape[0]
    c = (np.arange(res) + 0.5) / res
    x, y = np.meshgrid(2 * c - 1, 2 * c - 1)
    r = np.hypot(x, y)
    r_min = 1.0 - 2.0 * math.sqrt(2.0) / res
    ring = r >= r_min  # includes the outside fill (= rim)
    variation = float(np.abs(smap.image[ring] - smap.rim).max())
    return variation, 2.0 * math.acos(r_min)


def sphere_map_lookup_cases(env_image: np.ndarray, view: np.ndarray, resolution: int = 256,
                            lookup=spheremap.lookup, where: str = "") -> list[StressResult]:
    """Lookups at the singular direction and its 1e-3…1e-12 rad neighbourhood (plus the
    singular direction ±1 ulp per component)."""
    g = "sphere map"
    smap = spheremap.generate(env_image, view, resolution)
    dirs = near_singular_directions()
    exact = ulp_neighbours(np.array([[0.0, 0.0, -1.0]]))[0]
    vals = lookup(smap, dirs)  # (A, Φ, 3)
    at_pole = lookup(smap, exact)
    bad = non_finite(vals, at_pole)
    variation, cone = rim_cone_variation(smap)
    peak = float(max(np.abs(smap.image).max(), np.abs(smap.rim).max()))
    out = [result(g, f"{where}singular direction and 1e-3…1e-12 rad around it: finite",
                  "non-finite lookups = 0", bad, 0, bad == 0, lookups=vals.size // 3 + len(exact))]
    # Every lookup is a convex combination of taps from the rim ring or the rim fill.
    dev = float(np.nanmax(np.abs(np.concatenate([vals.reshape(-1, 3), at_pole]) - smap.rim))) if bad == 0 else math.nan
    out.append(at_most(g, f"{where}neighbourhood within the environment's variation over the rim cone",
                       "max |lookup − rim value|", dev, variation + 4 * EPS32 * peak,
                       cone_half_angle_deg=math.degrees(cone), env_variation=variation, resolution=resolution))
    # Radial continuity: at a fixed azimuth every θ in the neighbourhood lands on the rim
    # circle within Δρ = (cos(θ₂/2) − cos(θ₁/2))/2 ≤ θ₁²/16 (texture units) of the others;
    # bilinear changes by at most (max tap difference ≤ 2·variation) per texel moved, so
    # |Δ| ≤ 2·variation·res·√2·θ₁²/16. (The limit depends on the azimuth: the singular
    # direction itself takes the rim value, which the bound above covers.)
    k = len(NEIGHBOURHOOD)
    radial = float(np.abs(vals[:k] - vals[0]).max()) if bad == 0 else math.nan
    lip = 2 * variation * resolution * math.sqrt(2) * NEIGHBOURHOOD[0] ** 2 / 16
    out.append(at_most(g, f"{where}continuous towards the singular direction (θ = 1e-3 → 1e-9 at fixed azimuth)",
                       "max |lookup(θ) − lookup(1e-3)|", radial, lip + 4 * EPS32 * peak,
                       singular_jump=float(np.abs(vals[k:] - vals[:1]).max()) if bad == 0 else None))
    return out


# ----------------------------------------------------------------------------- cube map


def seam_directions(n_along: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """Directions exactly on the 12 seams (|a| = |b| ≥ |c| for two axes a, b) at n_along
    places along each, and the 8 corners (|x| = |y| = |z|); (K, 3) float64 (not unit:
    exact ties), and the (K, 3) unit tangents across the seam (zero for corners)."""
    along = np.linspace(-0.9, 0.9, n_along)
    dirs, across = [], []
    for a, b in ((0, 1), (0, 2), (1, 2)):
        c = 3 - a - b
        for sa in (1.0, -1.0):
            for sb in (1.0, -1.0):
                for z in along:
                    d = np.zeros(3)
                    d[a], d[b], d[c] = sa, sb, z
                    n = np.zeros(3)
                    n[a], n[b] = sa, -sb
                    dirs.append(d)
                    across.append(n / math.sqrt(2))
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            for sz in (1.0, -1.0):
                dirs.append(np.array([sx, sy, sz]))
                across.append(np.zeros(3))
    return np.array(dirs), np.array(across)


def cube_map_lookup_cases(faces: np.ndarray, lookup=cubemap.lookup, where: str = "",
                          straddle: float = 1e-6) -> list[StressResult]:
    """faces: (6, N, N, 3) float32. Seam/corner lookups and 1 ulp around them: finite and
    equal within float32 rounding; a seam-straddling pair (±straddle rad across the seam)
    within the bilinear filter's Lipschitz bound."""
    g = "cube map"
    n = faces.shape[1]
    d, across = seam_directions()
    ulps = ulp_neighbours(d)  # (K, 7, 3)
    vals = lookup(faces, ulps)  # (K, 7, 3)
    seam = ~np.all(across == 0, axis=1)
    unit = d / np.linalg.norm(d, axis=1, keepdims=True)
    plus = lookup(faces, unit[seam] + straddle * across[seam])
    minus = lookup(faces, unit[seam] - straddle * across[seam])
    bad = non_finite(vals, plus, minus)
    span = float(faces.max() - faces.min())
    peak = float(np.abs(faces).max())
    out = [result(g, f"{where}12 seams, 8 corners and ±1 ulp: finite", "non-finite lookups = 0", bad, 0,
                  bad == 0, lookups=ulps.shape[0] * ulps.shape[1] + 2 * int(seam.sum()))]
    # A 1-ulp step moves (s, t) by ~1e-16 texels: only float32 rounding of the result.
    ulp_jump = float(np.abs(vals - vals[:, :1]).max()) if bad == 0 else math.nan
    out.append(at_most(g, f"{where}no crack at seams/corners: ±1 ulp gives the same value",
                       "max |lookup(d ± 1 ulp) − lookup(d)|", ulp_jump, 4 * EPS32 * peak,
                       corners_jump=float(np.abs(vals[~seam] - vals[~seam, :1]).max()) if bad == 0 else None))
    # Straddling pair: directions 2·straddle rad apart; on the ma = 1 cube near a seam
    # that is ≤ 2·straddle·2 in sc or tc (|d| ≤ √3 on the cube, ds = dsc/2), i.e.
    # ≤ 2·straddle·N texels; bilinear changes ≤ span per texel of motion.
    pair = float(np.abs(plus - minus).max()) if bad == 0 else math.nan
    lip = span * 2 * straddle * n * math.sqrt(3)
    out.append(at_most(g, f"{where}no crack: directions {straddle:g} rad either side of each seam agree",
                       "max |lookup(d + δn) − lookup(d − δn)|", pair, lip + 4 * EPS32 * peak,
                       face_texels=n, env_span=span))
    return out


# ----------------------------------------------------------------------------- renders


def env_render_case(ctx: StressContext, group: str, scene_name: str, technique: str, params: dict) -> StressResult:
    """Render an environment-mapped library scene and measure it against the oracles:
    bound = no non-finite pixel (colour or reflected radiance); env metrics reported."""
    px = size(ctx)
    scene = scenes.load(scene_name, width=px, height=px)
    rec, frame, _, _ = compare(ctx.mi, scene, scene_name, technique, params, "phong", settings(ctx), ctx.cache)
    bad = non_finite(frame.color, frame.reflected, frame.shadow)
    mm = rec["metrics"]
    return result(group, f"{technique} render of {scene_name} ({px}²)", "non-finite pixels = 0", bad, 0, bad == 0,
                  env_rmse=mm.get("env_rmse"), env_relmse=mm.get("env_relmse"), env_flip=mm.get("env_flip"),
                  relmse=mm.get("relmse"), noise_floor=mm.get("noise_floor"),
                  reflective_pixels=int(np.count_nonzero(np.any(frame.reflected != 0, axis=-1)))
                  if frame.reflected is not None else 0)


def sphere_map_cases(ctx: StressContext) -> list[StressResult]:
    out = []
    for name in ("env_mirrors", "env_checker"):
        scene = scenes.load(name, width=32, height=32)
        view, _ = camera_matrices(scene.camera)
        out += sphere_map_lookup_cases(scene.environment.image, view, 64 if ctx.quick else 256, where=f"{name}: ")
    out.append(env_render_case(ctx, "sphere map", "env_mirrors", "spheremap", {"resolution": 128}))
    return out


def cube_map_cases(ctx: StressContext) -> list[StressResult]:
    out = []
    for name in ("env_mirrors", "env_checker"):
        image = scenes.load(name, width=32, height=32).environment.image
        out += cube_map_lookup_cases(cubemap.static_faces(image, 32 if ctx.quick else 128), where=f"{name}: ")
    for name in ("env_checker",) if ctx.quick else ("env_checker", "env_mirrors"):
        out.append(env_render_case(ctx, "cube map", name, "cubemap", {"resolution": 64}))
    return out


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


# ----------------------------------------------------------------------------- degenerate triangles

COUNT = StencilState.both(StencilFace(Func.ALWAYS, 0, dppass=StencilOp.INCR))
NO_DEPTH = DepthState(test=False, write=False)
DEG_SIZE = 96
DEG_FOV = 50.0
DEG_NEAR, DEG_FAR = 0.5, 100.0


def _deg_camera():
    """view_proj (4, 4) of an eye at the origin looking down −z, and its tan(fov/2)."""
    from rasterizer import transforms

    return transforms.perspective(DEG_FOV, 1.0, DEG_NEAR, DEG_FAR), math.tan(math.radians(DEG_FOV) / 2)


def _pixel_rays(tan_half: float, n: int = DEG_SIZE) -> np.ndarray:
    """(n, n, 3) eye-space ray directions (z = −1) through the pixel centres."""
    c = ((np.arange(n) + 0.5) / n * 2 - 1) * tan_half
    x, y = np.meshgrid(c, -c)
    return np.stack([x, y, -np.ones_like(x)], axis=-1)


def tiled_wall(z: float, inner: float, outer: float = 1e6) -> tuple[np.ndarray, np.ndarray]:
    """A wall at eye z, tiled by a 5×5 vertex grid whose inner 3×3 vertices lie within
    ±inner and whose border vertices are ±outer away (the ring of 1e6-unit triangles),
    with the inner quads cut into slivers: each inner quad ABCD is fanned around a point
    E 1e-7 inside its edge AB (triangle ABE is 1e-7 wide), plus zero-area (A, B, mid AB)
    and duplicate-vertex (A, A, C) triangles. Returns positions (N, 3), triangles (M, 3)
    int32, all counter-clockwise seen from the eye."""
    ticks = np.array([-outer, -inner, 0.0, inner, outer])
    gx, gy = np.meshgrid(ticks, ticks)
    pos = [np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1)]
    nv = gx.size
    tris = []
    for i in range(4):
        for j in range(4):
            a, b, c, d = i * 5 + j, i * 5 + j + 1, (i + 1) * 5 + j + 1, (i + 1) * 5 + j  # CCW (x right, y up)
            if 1 <= i <= 2 and 1 <= j <= 2:
                pa, pb = pos[0][a], pos[0][b]
                e = (pa + pb) / 2 + np.array([0.0, 1e-7, 0.0])  # AB runs along +x: E is 1e-7 above it
                mid = (pa + pb) / 2
                pos.append(np.array([e, mid]))
                ei, mi_ = nv, nv + 1
                nv += 2
                tris += [(a, b, ei), (b, c, ei), (c, d, ei), (d, a, ei), (a, mi_, b), (a, a, c)]
            else:
                tris += [(a, b, c), (a, c, d)]
    return np.concatenate(pos), np.array(tris, np.int32)


def behind_eye(z: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Triangles wholly behind the eye (eye z > 0), facing it and not."""
    pos = np.array([[-5.0, -5, z], [5, -5, z], [0, 5, z], [-1e6, -1e6, z * 10], [1e6, -1e6, z * 10], [0, 1e6, z * 10]])
    return pos, np.array([[0, 1, 2], [0, 2, 1], [3, 4, 5]], np.int32)


def near_crossing_plane(n_tiles: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """A tilted plane through the near plane and behind the eye, tiled into n² quads
    (shared edges cut by the near plane). Returns positions, triangles, its unit normal
    (3,) and offset d (n·p = d)."""
    normal = np.array([0.0, 0.8, 0.6])
    p0 = np.array([0.03, 0.0, -0.5])  # n·p0 = −0.3: the near plane (z = −0.5) cuts it at y = 0
    u = np.cross(normal, [1.0, 0.0, 0.0])
    v = np.cross(normal, u)
    ticks = np.linspace(-4.0, 4.0, n_tiles + 1)  # 1-unit tiles; the view sees hits up to ~1.4 away
    su, sv = np.meshgrid(ticks, ticks)
    pos = p0 + su.reshape(-1, 1) * u + sv.reshape(-1, 1) * v
    k = n_tiles + 1
    tris = []
    for i in range(n_tiles):
        for j in range(n_tiles):
            a, b, c, d = i * k + j, i * k + j + 1, (i + 1) * k + j + 1, (i + 1) * k + j
            tris += [(a, b, c), (a, c, d)]
    return pos, np.array(tris, np.int32), normal, float(normal @ p0)


def count_coverage(positions, triangles, view_proj, drawer=draw):
    """Draw with stencil INCR and no depth test: (stencil (H, W) coverage count, VisBuffer)."""
    fb = Framebuffer.create(DEG_SIZE, DEG_SIZE)
    vis = drawer(fb, positions, triangles, view_proj, PipelineState(depth=NO_DEPTH, cull=Cull.NONE, stencil=COUNT))
    return fb.stencil.astype(np.int64), vis


def _vis_non_finite(vis) -> int:
    covered = vis.tri >= 0
    return non_finite(vis.bary[covered], vis.depth[covered])


def degenerate_cases(ctx: StressContext, drawer=draw) -> list[StressResult]:
    g = "degenerate triangles"
    proj, tan_half = _deg_camera()
    rays = _pixel_rays(tan_half)
    out = []
    # 1. The wall: every pixel exactly once; slivers/zero-area/duplicates add nothing.
    z = -5.0
    wall_p, wall_t = tiled_wall(z, inner=1.5)
    bp, bt = behind_eye()
    pos = np.concatenate([wall_p, bp])
    tris = np.concatenate([wall_t, bt + len(wall_p)])
    try:
        count, vis = count_coverage(pos, tris, proj, drawer)
        err = ""
    except Exception as exc:  # a crash is a broken bound, reported
        count, vis, err = None, None, f"{type(exc).__name__}: {exc}"
    if count is None:
        out.append(result(g, "tiled wall with slivers, zero-area, duplicates, 1e6-unit and behind-eye triangles",
                          "pixels not covered exactly once = 0 (no crash)", math.nan, 0, False, error=err))
    else:
        wrong = int(np.count_nonzero(count != 1))
        nan = _vis_non_finite(vis)
        hit = rays * (z / -1.0)  # eye-space hit points of the wall (z = −5)
        interp = _interpolate(pos, tris, vis)
        diff = np.abs(interp - hit)
        pos_err = float(np.nanmax(diff)) if np.isfinite(diff).any() else math.nan  # over drawn pixels
        # VisBuffer barycentrics are float32: Σ bᵢ·Pᵢ with |Pᵢ| ≤ 1e6 errs by ≤ 3·1e6·ulp32(1).
        pos_tol = 3 * 1e6 * EPS32
        sliver_drawn = int(np.isin(vis.tri, np.flatnonzero(_areas(pos, tris) < 1e-6)).sum())
        out.append(result(g, "tiled wall with slivers, zero-area, duplicates, 1e6-unit and behind-eye triangles",
                          "pixels not covered exactly once = 0, non-finite bary/depth = 0", wrong + nan, 0,
                          wrong == 0 and nan == 0, twice_or_more=int(np.count_nonzero(count > 1)),
                          holes=int(np.count_nonzero(count == 0)), non_finite=nan, triangles=len(tris),
                          sliver_or_degenerate_pixels=sliver_drawn, fragments=vis.fragments))
        out.append(at_most(g, "1e6-unit triangles: interpolated position error (float32 barycentrics)",
                           "max |Σ bᵢPᵢ − ray hit|", pos_err, pos_tol,
                           pixel_footprint=float(2 * tan_half * 5.0 / DEG_SIZE)))
    # 2. The near-crossing plane: covered exactly where the ray hits it in [near, far].
    np_pos, np_tris, normal, d = near_crossing_plane()
    count, vis = count_coverage(np_pos, np_tris, proj, drawer)
    t = d / (rays @ normal)  # ray parameter; eye z of the hit = −t
    inside = (t > 0) & (t >= DEG_NEAR) & (t <= DEG_FAR)
    ambiguous = np.abs(t - DEG_NEAR) < 1e-9 * DEG_NEAR
    wrong = int(np.count_nonzero((count != inside.astype(np.int64)) & ~ambiguous))
    nan = _vis_non_finite(vis)
    out.append(result(g, "tiled plane crossing the near plane and passing behind the eye",
                      "pixels whose count ≠ [ray hit in near..far] = 0, non-finite = 0", wrong + nan, 0,
                      wrong == 0 and nan == 0, covered=int(inside.sum()), ambiguous=int(ambiguous.sum()),
                      twice_or_more=int(np.count_nonzero(count > 1)), non_finite=nan))
    # 3. Behind the eye alone: nothing drawn.
    count, vis = count_coverage(bp, bt, proj, drawer)
    out.append(result(g, "triangles wholly behind the eye (incl. 1e6-unit)", "fragments = 0", vis.fragments, 0,
                      vis.fragments == 0 and not count.any()))
    return out


def _areas(pos, tris) -> np.ndarray:
    p = pos[tris]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def _interpolate(pos, tris, vis) -> np.ndarray:
    """(H, W, 3) float64 Σ bᵢPᵢ of each pixel's triangle (NaN where nothing was drawn)."""
    b1, b2 = vis.bary[..., 0].astype(np.float64), vis.bary[..., 1].astype(np.float64)
    known = (vis.tri >= 0) & (vis.tri < len(tris))  # a broken draw may report any id
    tri = tris[np.where(known, vis.tri, 0)]
    p = ((1 - b1 - b2)[..., None] * pos[tri[..., 0]] + b1[..., None] * pos[tri[..., 1]]
         + b2[..., None] * pos[tri[..., 2]])
    p[~known] = np.nan
    return p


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
