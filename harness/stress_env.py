"""The environment-map stress cases (`penumbra stress`, issue 8; harness/stress_geometry.py
runs them with the others), groups "sphere map" and "cube map":

- "sphere map": GL_SPHERE_MAP at and around its singular direction R_eye = (0, 0, −1)
  (lookups finite, and within the environment's own variation over the cone the rim
  texels see), plus a render of env_mirrors (no NaN pixel).
- "cube map": directions on the 12 seams and 8 corners and 1 ulp around them (finite,
  no crack: a pair of directions straddling a seam gives nearly equal values), plus
  renders of env_checker / env_mirrors (no NaN pixel).

The case functions take the lookup they stress as an argument, so tests can feed a
deliberately broken one and see the bound break.
"""
from __future__ import annotations

import math

import numpy as np

import scenes
from rasterizer.geometry import camera_matrices
from rasterizer.techniques import cubemap, spheremap

from .compare import compare
from .stress import StressContext, StressResult
from .stress_geometry_common import EPS32, at_most, non_finite, result, settings, size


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
