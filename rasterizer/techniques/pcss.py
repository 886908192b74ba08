"""`pcss`: percentage-closer soft shadows (Fernando 2005, "Percentage-Closer Soft
Shadows", SIGGRAPH sketch; the NVIDIA implementation notes of Bavoil 2008,
"Integrating Realistic Soft Shadows into Your Game Engine"), built on the shadow-map
library (rasterizer.shadowmaps, rasterizer.shadowlookup). Pass structure as the
lecture's:

1. camera visibility pass and G-buffer (`passes.open_frame`): ambient + emission and
   the unshadowed direct light per light;
2. per light, a depth-only pass from the light's centre (a perspective `ShadowMap`),
   then per camera fragment (one numba kernel, `_pcss`):
   a. blocker search — `blocker_samples` taps over the light's footprint, seen from the
      receiver, on the plane of the nearest caster; the mean *eye* depth d_b (linear
      distance along the light's axis, not window depth) of the taps closer than the
      receiver;
   b. penumbra estimate — similar triangles between the light (size w_light at depth 0),
      the blocker plane d_b and the receiver at eye depth d_r (Fernando 2005, eq. 1):
          w_penumbra = (d_r − d_b) · w_light / d_b        (world units at depth d_r)
      In the map's projective (tan) coordinates that is w_penumbra / d_r; one texel is
      2·tan(fov/2)/R of them, so the kernel is w_penumbra / (d_r · 2 tan(fov/2)/R)
      texels wide;
   c. percentage-closer filter (Reeves et al. 1987) with `filter_samples` taps over a
      kernel of that width (the light's own shape, scaled) → shadow factor in [0, 1];
3. `passes.lit`: ambient + emission + Σ shadow·direct.

Light frusta:
- rect: perspective from its centre along its normal (the light is one-sided and emits
  along u × v), the map's x/y axes along u/v, so the kernel is the light's own rectangle
  |u| × |v| (scaled). Square, its half-angle fitted to the camera-visible fragments in
  front of the light (+3 %), at most `MAX_HALF_ANGLE`; fragments beyond it are left lit
  (they see the emitter at < cos 80° and get almost no light);
- sphere: the same, along the mean direction from its centre to the camera-visible
  fragments; the kernel is a disc of the sphere's diameter (its silhouette);
- spot (cutoff ≤ 60°): `shadowmaps.render_depth`'s spot frustum; point, wide spot,
  directional: its cube / ortho maps. Their `light_size` is 0 → the hard
  result (`shadowlookup.lookup` with pcf = 1 and the same bias). A `light_size` > 0 on a
  narrow spot runs PCSS on its spot map; on cube / ortho maps it is not supported and
  stays hard (said in the pass reason).
Near/far planes as rasterizer.shadowmaps' (no geometry is near-clipped). A light's own emitter is
not drawn into its map.

Blocker-search plane: Fernando searches the light's footprint on the near plane; here the
plane is the nearest stored depth of the map (never in front of the near plane, a tighter
region with the same blockers: nothing is nearer than it).

Comparisons are rasterizer.shadowlookup's: lit where z_receiver − bias ≤ z_stored (window depth, GL
LEQUAL), taps outside the map are lit (border depth 1); `slope_bias` is the polygon
offset of the depth pass. Receiver-plane depth (after Isidoro 2006, "Shadow Mapping:
GPU-based Tips and Techniques", GDC): the receiver's depth at a tap is that of its
tangent plane (geometric normal) along the tap's ray — 1/eye-depth of a plane is affine
in screen coordinates, so it is exact for planes — and never more than the centre's
depth (min of the two: a tilted receiver neither shadows itself across a wide kernel nor
gains acne beyond the plain compare).

Sample patterns (`pattern`): "poisson" — Mitchell's best-candidate points (Mitchell
1991, "Spectrally optimal sampling for distribution ray tracing"), seeded, in the unit
square (rect) or unit disc (sphere); "grid" — k×k texel-centred grid, k = round(√n)
(clipped to the disc for spheres). The same pattern serves every fragment.
"""
from __future__ import annotations

import functools
import math

import numba as nb
import numpy as np

from scenes.model import RectLight, SphereLight

from .. import transforms
from ..lights import is_area, position
from ..passes import CameraPass, geometric_normals
from ..shadowlookup import lookup
from ..shadowmaps import (KIND_NAMES, KIND_PERSPECTIVE, ShadowMap, depth_reason, draw_map, light_triangles, near_far,
                          render_depth)
from ..transforms import up_for
from ..compose import shadow_technique
from ..schema import Param, TechniqueError, area_samples

#: Widest half-angle of a rect/sphere light's frustum (degrees).
MAX_HALF_ANGLE = 80.0
#: Fixed seed of the Poisson (best-candidate) patterns.
PATTERN_SEED = 20050731


# ----------------------------------------------------------------------------- patterns


@functools.lru_cache(maxsize=64)
def _pattern(n: int, kind: str, disc: bool) -> np.ndarray:
    pts = make_pattern(n, kind, disc)
    pts.flags.writeable = False
    return pts


def pattern(n: int, kind: str, disc: bool) -> np.ndarray:
    """(S, 2) float64 read-only sample offsets (cached; see `make_pattern`)."""
    return _pattern(int(n), str(kind), bool(disc))


def blocker_pattern(n: int, kind: str, disc: bool) -> np.ndarray:
    """(n, 2) float64 blocker-search taps: the centre, then `pattern(n − 1, ...)`
    (grid: k×k, k = round(√(n − 1)), so n − 1 rounds to a square)."""
    if n <= 1:
        return np.zeros((1, 2))
    return np.ascontiguousarray(np.vstack([np.zeros((1, 2)), pattern(n - 1, kind, disc)]))


def make_pattern(n: int, kind: str, disc: bool) -> np.ndarray:
    """(S, 2) float64 sample offsets in the unit square [−1, 1]² (disc=False) or the unit
    disc (disc=True). poisson: n Mitchell best-candidate points (10·i + 1 candidates for
    point i, seeded); grid: a k×k grid of cell centres, k = round(√n) (disc: the ones
    inside it)."""
    if kind == "grid":
        k = max(1, int(round(math.sqrt(n))))
        g = (np.arange(k) + 0.5) / k * 2.0 - 1.0
        pts = np.stack(np.meshgrid(g, g, indexing="xy"), axis=-1).reshape(-1, 2)
        if disc:
            pts = pts[np.einsum("sc,sc->s", pts, pts) <= 1.0] if k > 1 else np.zeros((1, 2))
        return np.ascontiguousarray(pts)
    if kind != "poisson":
        raise TechniqueError(f"unknown pattern '{kind}' (known: poisson, grid)")
    rng = np.random.default_rng(PATTERN_SEED + n + (1 << 20) * disc)

    def draw_points(m):
        if not disc:
            return rng.uniform(-1.0, 1.0, (m, 2))
        r = np.sqrt(rng.uniform(0.0, 1.0, m))
        a = rng.uniform(0.0, 2.0 * math.pi, m)
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)

    pts = draw_points(1)
    for i in range(1, n):
        cand = draw_points(10 * i + 1)
        d2 = ((cand[:, None, :] - pts[None, :, :]) ** 2).sum(-1).min(axis=1)
        pts = np.vstack([pts, cand[np.argmax(d2)]])
    return np.ascontiguousarray(pts)


# ----------------------------------------------------------------------------- frusta


def frustum_terms(sm: ShadowMap) -> np.ndarray:
    """(12,) float64 of a perspective ShadowMap (symmetric, square frustum), read from its
    clip-from-world matrix: right (3), up (3), forward (3) unit world axes of the light's
    eye space, tan(half fov), and (a, b) with NDC z = a + b / d at eye depth d (so
    d = b / (2·z_window − 1 − a))."""
    if sm.kind != KIND_PERSPECTIVE:
        raise TechniqueError("pcss needs a perspective shadow map")
    vp = sm.view_proj[0]
    fwd = vp[3, :3]  # clip w = eye depth = forward · (p − origin)
    p00 = float(np.linalg.norm(vp[0, :3]))
    p11 = float(np.linalg.norm(vp[1, :3]))
    a = float(vp[2, :3] @ fwd)  # row 2 = a·forward (+ b in the translation)
    b = float(vp[2, 3] - a * vp[3, 3])
    return np.concatenate([vp[0, :3] / p00, vp[1, :3] / p11, fwd, [1.0 / p00, a, b]])


def area_depth(geo, scene, light_index: int, resolution: int, slope_bias: float,
               receivers: np.ndarray, work=None) -> tuple[ShadowMap, int]:
    """The depth pass of a rect or sphere light from its centre (see the module doc):
    a perspective ShadowMap (usable by `shadowlookup.lookup` too) and the number of
    receivers (K, 3) outside its frustum (left lit)."""
    light = scene.lights[light_index]
    origin = position(light)
    rel = np.asarray(receivers, np.float64).reshape(-1, 3) - origin
    if isinstance(light, RectLight):
        axis = light.normal
        up = transforms.unit(light.v)
        what = "rect: perspective from its centre along its normal, x/y along u/v"
    else:
        dist = transforms.row_norms(rel)
        mean = (rel / np.where(dist > 0, dist, 1.0)[:, None]).sum(axis=0) if len(rel) else np.zeros(3)
        axis = transforms.unit(mean) if np.linalg.norm(mean) > 1e-9 else np.array([0.0, -1.0, 0.0])
        up = up_for(axis)
        what = "sphere: perspective from its centre along the mean direction to the visible fragments"
    view = transforms.look_at(origin, origin + axis, up)
    e = rel @ view[:3, :3].T  # eye space; depth = −z
    depth_e = -e[:, 2]
    front = depth_e > 1e-9
    tmax = math.tan(math.radians(MAX_HALF_ANGLE))
    t = np.maximum(np.abs(e[front, 0]), np.abs(e[front, 1])) / depth_e[front] if front.any() else np.zeros(0)
    inside = t <= tmax
    tan_half = min(1.03 * float(t[inside].max()) if inside.any() else 1.0, tmax)
    tan_half = max(tan_half, 1e-3)
    outside = int(front.sum() - inside.sum())
    tris = light_triangles(geo, light_index)
    near, far = near_far(origin, geo.positions[tris], 1.0 / math.sqrt(1.0 + 2.0 * tan_half**2))
    fov = 2.0 * math.degrees(math.atan(tan_half))
    vp = transforms.perspective(fov, 1.0, near, far) @ view
    r = int(resolution)
    fit = (f"{what}, fov {fov:.4g}° fitted to {int(front.sum())} fragments in front of it"
           + (f" ({outside} beyond {MAX_HALF_ANGLE:g}°: lit)" if outside else "")
           + f", near {near:.3g}, far {far:.3g}; {r}² float32, slope_bias {slope_bias:g}; its own emitter not drawn")
    return draw_map(geo, light_index, KIND_PERSPECTIVE, tris, vp[None], origin, 2.0 * tan_half / r, r, slope_bias,
                    fit, work=work), outside


# ----------------------------------------------------------------------------- kernel


@nb.njit(cache=True, inline="always")
def _tap(depth, r, xw, yw, dx, dy, inv_d, gx, gy, a, b, zr, bias):
    """(stored window depth, receiver window depth − bias) at the tap offset (dx, dy)
    texels from window position (xw, yw): the receiver's depth there is its tangent
    plane's (1/d affine in texels: inv_d + gx·dx + gy·dy), never more than the centre's
    zr; border taps store depth 1."""
    col = int(math.floor(xw + dx))
    row = int(math.floor(yw + dy))
    if col < 0 or col >= r or row < 0 or row >= r:
        zs = 1.0
    else:
        zs = np.float64(depth[0, np.uint64(row), np.uint64(col)])
    z = zr
    ip = inv_d + gx * dx + gy * dy
    if ip > 0.0:
        z = min(zr, 0.5 * (a + b * ip) + 0.5)
    return zs, z - bias


@nb.njit(cache=True, parallel=True)
def _pcss(pos, nrm, vp, depth, origin, terms, half_u, half_v, disc, z_search, bias, blocker_off, filter_off, out,
          taps):
    """PCSS shadow factor of each fragment.

    pos (K, 3) float64 world positions; nrm (K, 3) float64 unit geometric normals (zero:
    no receiver plane); vp (1, 4, 4) perspective clip-from-world; depth (1, R, R) float32
    window depth; origin (3,) light centre; terms: `frustum_terms`; half_u, half_v: half
    the light's extent along the map's x and y in world units (at depth 0); disc: the
    light's shape is the ellipse in that box (else the box); z_search:
    eye depth of the blocker-search plane; bias: window-depth bias; blocker_off (Sb, 2),
    filter_off (Sf, 2) float64 unit pattern offsets; out (K,) float32 ← factor (1 lit);
    taps (K,) int64 ← the texture taps each fragment made (docs/work.md)."""
    r = depth.shape[1]
    tan_half = terms[9]
    a = terms[10]
    b = terms[11]
    tex = r / (2.0 * tan_half)  # texels per tan unit
    n_b = blocker_off.shape[0]
    n_f = filter_off.shape[0]
    for k in nb.prange(pos.shape[0]):
        ku = np.uint64(k)
        px, py, pz = pos[ku, 0], pos[ku, 1], pos[ku, 2]
        cx = vp[0, 0, 0] * px + vp[0, 0, 1] * py + vp[0, 0, 2] * pz + vp[0, 0, 3]
        cy = vp[0, 1, 0] * px + vp[0, 1, 1] * py + vp[0, 1, 2] * pz + vp[0, 1, 3]
        cz = vp[0, 2, 0] * px + vp[0, 2, 1] * py + vp[0, 2, 2] * pz + vp[0, 2, 3]
        cw = vp[0, 3, 0] * px + vp[0, 3, 1] * py + vp[0, 3, 2] * pz + vp[0, 3, 3]
        if not cw > 0.0:
            out[ku] = 1.0  # behind the light's plane: no light to block
            continue
        xw = (cx / cw + 1.0) * 0.5 * r
        yw = (1.0 - cy / cw) * 0.5 * r
        if not (xw >= 0.0 and xw <= r and yw >= 0.0 and yw <= r):
            out[ku] = 1.0  # outside the frustum (see the module doc)
            continue
        zr = np.float64(np.float32(min(max((cz / cw + 1.0) * 0.5, 0.0), 1.0)))
        d_r = cw
        inv_d = 1.0 / d_r
        # Receiver plane in light eye space: n·X = c; 1/d = (nx·xt + ny·yt + nz)/c, with
        # xt = (2·xw/R − 1)·tan_half, yt = (1 − 2·yw/R)·tan_half → gradients per texel.
        gx = 0.0
        gy = 0.0
        ex = px - origin[0]
        ey = py - origin[1]
        ez = pz - origin[2]
        nx = nrm[ku, 0] * terms[0] + nrm[ku, 1] * terms[1] + nrm[ku, 2] * terms[2]
        ny = nrm[ku, 0] * terms[3] + nrm[ku, 1] * terms[4] + nrm[ku, 2] * terms[5]
        c = nrm[ku, 0] * ex + nrm[ku, 1] * ey + nrm[ku, 2] * ez
        if abs(c) > 1e-12 * d_r:
            gx = nx / c / tex
            gy = -ny / c / tex
        # (1) blocker search over the light's footprint on the plane z_search, seen from p
        # (blocker_off[0] is the centre: the ray to the light's centre, blocked wherever p
        # is in the umbra, so an umbra is never missed by a sparse search).
        if d_r > z_search:
            s = (d_r - z_search) / (d_r * z_search) * tex
        else:
            s = 0.0
        su = half_u * s
        sv = half_v * s
        count = 0
        total = 0.0
        for i in range(n_b):
            zs, zrb = _tap(depth, r, xw, yw, blocker_off[i, 0] * su, blocker_off[i, 1] * sv,
                           inv_d, gx, gy, a, b, zr, bias)
            if zrb > zs:
                d_s = b / (2.0 * zs - 1.0 - a)  # window → eye depth
                # Only a texel inside p's cone to the light at its own depth d_s blocks
                # some of the light: |offset| ≤ half extent·(d_r − d_s)/(d_r·d_s) (tan
                # units; + half a texel for the texel's own size).
                cone = max(d_r - d_s, 0.0) / (d_r * d_s) * tex
                qu = abs(blocker_off[i, 0] * su) / (half_u * cone + 0.5)
                qv = abs(blocker_off[i, 1] * sv) / (half_v * cone + 0.5)
                if (qu * qu + qv * qv <= 1.0) if disc else (qu <= 1.0 and qv <= 1.0):
                    count += 1
                    total += d_s
        taps[ku] = n_b
        if count == 0:
            out[ku] = 1.0
            continue
        taps[ku] = n_b + n_f
        d_b = total / count
        # (2) penumbra (Fernando 2005): w = (d_r − d_b)·w_light/d_b at depth d_r → texels.
        ratio = max(d_r - d_b, 0.0) / (d_b * d_r) * tex
        fu = half_u * ratio
        fv = half_v * ratio
        # (3) PCF over the light's shape scaled to the penumbra.
        lit_n = 0
        for i in range(n_f):
            zs, zrb = _tap(depth, r, xw, yw, filter_off[i, 0] * fu, filter_off[i, 1] * fv,
                           inv_d, gx, gy, a, b, zr, bias)
            if zrb <= zs:
                lit_n += 1
        out[ku] = np.float32(lit_n / n_f)


def pcss_lookup(sm: ShadowMap, position: np.ndarray, normal: np.ndarray | None, light_size,
                disc: bool, bias: float = 0.0, blocker_samples: int = 16, filter_samples: int = 32,
                kind: str = "poisson", work=None) -> np.ndarray:
    """(K,) float32 PCSS factors of world points `position` (K, 3) in perspective map
    `sm`. light_size: the light's extent in world units — a scalar (square or disc side)
    or (along the map's x, along its y); disc: a disc kernel (sphere lights) instead of a
    rectangle; normal: (K, 3) unit geometric normals (None: no receiver-plane depth);
    work: a frame.Work that counts the taps (blocker samples, + filter samples where a
    blocker was found)."""
    pos = np.ascontiguousarray(position, np.float64).reshape(-1, 3)
    nrm = np.zeros_like(pos) if normal is None else np.ascontiguousarray(normal, np.float64).reshape(-1, 3)
    size = np.broadcast_to(np.asarray(light_size, np.float64), (2,))
    terms = frustum_terms(sm)
    a, b = terms[10], terms[11]
    # Blocker-search plane: the nearest stored depth (eye), no nearer than the near plane.
    near = b / (-1.0 - a)
    zmin = float(sm.depth.min())
    z_search = max(near, float(b / (2.0 * zmin - 1.0 - a))) if zmin < 1.0 else near
    out = np.ones(len(pos), np.float32)
    taps = np.zeros(len(pos), np.int64)
    if len(pos):
        _pcss(pos, nrm, sm.view_proj, sm.depth, sm.origin, terms, 0.5 * float(size[0]), 0.5 * float(size[1]),
              bool(disc), float(z_search), float(bias), blocker_pattern(blocker_samples, kind, disc),
              pattern(filter_samples, kind, disc),
              out, taps)
    if work is not None:
        work.add(texture_taps=int(taps.sum()))
    return out


# ----------------------------------------------------------------------------- technique


def _light_extent(light, override: float) -> tuple[tuple[float, float], bool, str]:
    """((size along map x, along map y), disc kernel?, text) of a light; override ≥ 0
    replaces its own size (0: hard)."""
    if isinstance(light, RectLight):
        own = (float(np.linalg.norm(light.u)), float(np.linalg.norm(light.v)))
        disc, shape = False, "rect"
    elif isinstance(light, SphereLight):
        own = (2.0 * light.radius,) * 2
        disc, shape = True, "disc"
    else:
        own, disc, shape = (0.0, 0.0), False, "square"
    if override >= 0.0:
        return (override, override), disc, f"light_size {override:g} (override), {shape} kernel"
    if own[0] == 0.0:
        return own, disc, "light_size 0 (a point-like light)"
    return own, disc, f"light_size {own[0]:.3g}×{own[1]:.3g} (the light's own), {shape} kernel"


def _depth_map(c: CameraPass, index: int, params: dict) -> ShadowMap:
    """Light `index`'s map: from the centre of an area light (area_depth), else
    shadowmaps.render_depth's."""
    v = c.view
    if is_area(v.scene.lights[index]):
        return area_depth(v.geo, v.scene, index, params["resolution"], params["slope_bias"], c.surface.position,
                          work=c.log.work)[0]
    return render_depth(v.geo, v.scene, index, params["resolution"], params["slope_bias"], receivers=c.surface.position,
                        work=c.log.work)


def _lookup_reason(sm: ShadowMap, hard: bool, size_text: str, params: dict) -> str:
    if hard:
        why = f"{size_text}: hard shadow (shadow_map lookup, one compare, bias {params['bias']:g})"
    elif sm.kind != KIND_PERSPECTIVE:
        why = (f"{size_text}, but a {KIND_NAMES[sm.kind]} map: PCSS needs a perspective map, "
               f"hard shadow (one compare, bias {params['bias']:g})")
    else:
        why = (f"PCSS: {size_text}, {params['blocker_samples']} blocker / {params['filter_samples']} filter "
               f"{params['pattern']} samples, bias {params['bias']:g}, receiver-plane depth")
    return f"light {sm.light}: {why}"


def shadow_factors(c: CameraPass, params: dict) -> np.ndarray:
    """The shadow provider: (K, L) float32 PCSS factors (hard ones where the light has no
    size or its map is not perspective), per light a depth pass and a lookup."""
    s, log = c.surface, c.log
    nrm = geometric_normals(c.view, s)
    shadow = c.unshadowed()
    for index, light in enumerate(c.view.scene.lights):
        size, disc, size_text = _light_extent(light, params["light_size"])
        with log.run("shadow_depth"):
            sm = _depth_map(c, index, params)
        log.note(depth_reason(light, sm))
        hard = size[0] <= 0.0 and size[1] <= 0.0
        with log.run("shadow_lookup"):
            if hard or sm.kind != KIND_PERSPECTIVE:
                shadow[:, index] = lookup(sm, s.position, None, params["bias"], 0.0, 1, work=log.work)
            else:
                shadow[:, index] = pcss_lookup(sm, s.position, nrm, size, disc, params["bias"],
                                               params["blocker_samples"], params["filter_samples"],
                                               params["pattern"], work=log.work)
        log.note(_lookup_reason(sm, hard, size_text, params))
    if not c.view.scene.lights:
        log.skip("shadow_depth", "scene has no lights")
    return shadow


TECHNIQUE = shadow_technique("pcss", "Percentage-closer soft shadows: blocker search, penumbra estimate, variable-size "
                             "PCF", shadow_factors, {
    "blocker_samples": Param(16, "taps of the blocker search", minimum=1, maximum=1024),
    "filter_samples": Param(32, "taps of the variable-size PCF", minimum=1, maximum=1024),
    "pattern": Param("poisson", "sample pattern: poisson (best-candidate) or grid", choices=("poisson", "grid")),
    "resolution": Param(1024, "shadow-map texels per side", minimum=16, maximum=8192),
    "bias": Param(1e-4, "constant depth bias in window-depth units, subtracted at lookup",
                  minimum=-1.0, maximum=1.0),
    "slope_bias": Param(2.0, "slope-scaled bias: polygon offset factor on the light's depth pass",
                        minimum=-1000.0, maximum=1000.0),
    "light_size": Param(-1.0, "light extent in world units (negative: the light's own — rect |u|×|v|, "
                        "sphere diameter, others 0; 0: hard shadow)", minimum=-1.0, maximum=1000.0),
    "area_samples": area_samples("point samples per rect area light for the unshadowed shading"),
})
