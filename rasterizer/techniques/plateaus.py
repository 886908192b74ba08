"""`plateaus`: soft planar shadows using plateaus (Haines 2001, "Soft Planar Shadows
Using Plateaus", Journal of Graphics Tools 6(1)).

The hard planar projected shadow of the occluders (Blinn 1988, as `planar`) is made soft
by growing a penumbra *outwards* from its edge whose width grows with the height of the
occluder that casts the edge: the umbra is the whole hard shadow (the "plateau"), and the
shadow factor rises linearly from 0 at the hard edge to 1 at a distance w(h). Points that
touch the receiver (h = 0) keep a hard edge (contact hardening).

Per area light (rect/sphere) and planar receiver R (plane π, oriented with π·l > 0, l the
light's centre, H = π·l the light's height above π):

1. receiver texture(s) (`resolution`² texels each): an orthonormal frame (o, e_u, e_v)
   on π; with `fit = "receiver"` one texture covers R's bounding rectangle (in plane
   coordinates), as Haines' receiver texture; with "shadow" (one per receiver) or
   "occluder" (the default: one per occluder object, combined by their minimum — the
   lower envelope of the cones, which one texture holding them all would keep) it covers
   only the part of that rectangle the projected occluders, grown by their largest
   penumbra width, can reach: the resolution goes where the shadow is (on the 12 m
   `area_light` floor a whole-receiver 256² texture has 4.7 cm texels, coarser than the
   low objects' penumbrae, and the far-reaching penumbra of the high ball stretches a
   shared one too).
2. hard shadow + height, one draw: the occluders are cut to 0 ≤ h ≤ H(1 − 1e-3) (h = π·p;
   `planar.clip_to_front`: behind the plane there is no shadow, at or above the light the
   projection runs to infinity / behind it), each vertex p is projected from l onto π
   (s = l + (p − l)·H/(H − h)) and drawn into the texture with an orthographic matrix
   of plane coordinates, its depth carrying q = h/(H − h). q is exactly affine in the
   plane coordinates over a projected triangle (h is affine in p and H − h is the
   homogeneous w of Blinn's matrix M·p, so h/w interpolates linearly after the divide —
   the perspective-correct interpolation argument), so the texel's q is the exact one of
   the occluder point that casts it. The depth test keeps the largest q per texel: the
   occluder point nearest the light along the ray (what a shadow map would see).
3. plateau (Haines' cones, as a distance computation): every hard-shadow texel with a
   lit 4-neighbour is an edge texel b with penumbra width
       w_b = radius_scale · size · q_b = radius_scale · size · h/(H − h)
   (similar triangles: a light of width `size` at height H, an occluder edge at height h
   → a penumbra of width size·h/(H − h) on the plane). A lit texel t gets
       f(t) = min(1, min_b d(t, b)/w_b),   d = max(0, |t − b| − ½ texel)  (world units),
   the lower envelope of one cone per edge texel (Haines draws the cones/sheets with the
   z-buffer keeping the minimum; a numba loop over each edge texel's neighbourhood here).
   Hard-shadow texels get 0. `size` is √area for a rect light (its edge for a square) and
   the diameter for a sphere light.
4. projection onto the camera's fragments of R: world position → plane coordinates →
   bilinear lookup (clamped to the texture's edge; outside it the factor is 1).

Point, spot and directional lights have size 0, so every plateau has width 0 and the
technique is the hard planar shadow: for them it runs `planar`'s stencil pass (exact per
pixel, no texture). Only planar receivers are shadowed; non-planar ones are reported as
skipped and stay lit.

Known limits of the method (Haines 2001 discusses them): the umbra is never smaller than
the hard shadow of the light's centre (the true penumbra straddles the hard edge), and
occluders do not shadow each other.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from scenes.model import RectLight, SphereLight

from ..framebuffer import Framebuffer
from ..lights import area_kind, homogeneous_position, label
from ..passes import CameraPass
from ..pipeline import draw
from ..state import Cull, DepthState, Func, PipelineState
from ..compose import shadow_technique
from ..schema import SHADING_SAMPLES_DOC, Param, area_samples
from . import planar
from .planar import clip_to_front

#: The occluders are cut at this fraction of the light's height (see step 2).
TOP_FRACTION = 1.0 - 1e-3


def light_size(light) -> float:
    """Width of an area light for the penumbra: √area of a rect, diameter of a sphere,
    0 for point-like lights."""
    if isinstance(light, RectLight):
        return float(np.sqrt(light.area))
    if isinstance(light, SphereLight):
        return 2.0 * float(light.radius)
    return 0.0


def plane_frame(plane) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin, e_u, e_v) (3,) float64 each: an orthonormal frame on the plane with
    e_u × e_v = the plane's normal."""
    n = np.asarray(plane[:3], np.float64)
    origin = -float(plane[3]) * n
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e_u = np.cross(helper, n)
    e_u /= np.linalg.norm(e_u)
    return origin, e_u, np.cross(n, e_u)


def to_plane(points, frame) -> np.ndarray:
    """(N, 2) float64 plane coordinates of world points (N, 3)."""
    o, e_u, e_v = frame
    d = np.asarray(points, np.float64) - o
    return np.stack([d @ e_u, d @ e_v], axis=1)


def project_occluders(positions, triangles, plane, light_pos):
    """Step 2's geometry: occluder triangles cut to 0 ≤ h ≤ H·TOP_FRACTION, each vertex
    projected from the light onto the plane.

    positions (N, 3) world, triangles (M, 3), plane (4,) with π·l = H > 0, light_pos (3,).
    Returns (s (N', 3) world points on the plane, q (N',) float64 = h/(H − h) ≥ 0,
    triangles (M', 3) int32)."""
    pl = np.asarray(plane, np.float64)
    l = np.asarray(light_pos, np.float64)
    height = float(pl[:3] @ l + pl[3])
    pos, tris = clip_to_front(positions, triangles, pl)
    below = np.r_[-pl[:3], height * TOP_FRACTION - pl[3]]  # H·f − h ≥ 0
    pos, tris = clip_to_front(pos, tris, below)
    h = np.clip(pos @ pl[:3] + pl[3], 0.0, None)
    w = np.maximum(height - h, height * (1.0 - TOP_FRACTION))  # unused vertices may lie higher
    s = l + (pos - l) * (height / w)[:, None]
    return s, h / w, tris


@nb.njit(cache=True)
def plateau_factor(shadow, q, width_scale, du, dv):
    """Step 3. shadow (R, C) bool hard shadow, q (R, C) float64 (valid in the shadow),
    width_scale = radius_scale·size, du/dv texel sizes (world) along columns/rows.
    Returns (R, C) float32: 0 in the hard shadow, min(1, min_b d/w_b) outside."""
    rows, cols = shadow.shape
    out = np.ones((rows, cols), np.float32)
    half = 0.5 * min(du, dv)
    for i in range(rows):
        for j in range(cols):
            if shadow[i, j]:
                out[i, j] = 0.0
    for i in range(rows):
        for j in range(cols):
            if not shadow[i, j]:
                continue
            edge = False
            if i > 0 and not shadow[i - 1, j]:
                edge = True
            elif i + 1 < rows and not shadow[i + 1, j]:
                edge = True
            elif j > 0 and not shadow[i, j - 1]:
                edge = True
            elif j + 1 < cols and not shadow[i, j + 1]:
                edge = True
            if not edge:
                continue
            w = width_scale * q[i, j]
            if not w > 0.0:
                continue  # a contact edge: hard
            ri = int(np.ceil((w + half) / dv))
            rj = int(np.ceil((w + half) / du))
            for a in range(max(0, i - ri), min(rows, i + ri + 1)):
                y = (a - i) * dv
                for b in range(max(0, j - rj), min(cols, j + rj + 1)):
                    if shadow[a, b]:
                        continue
                    x = (b - j) * du
                    d = np.sqrt(x * x + y * y) - half
                    if d < 0.0:
                        d = 0.0
                    f = d / w
                    if f < out[a, b]:
                        out[a, b] = f
    return out


def bilinear(tex, fi, fj) -> np.ndarray:
    """Bilinear lookup of tex (R, C) at continuous texel coordinates fi, fj (K,) (texel
    centres at integers), clamped to the edge."""
    rows, cols = tex.shape
    fi = np.clip(fi, 0.0, rows - 1.0)
    fj = np.clip(fj, 0.0, cols - 1.0)
    i0 = np.minimum(np.floor(fi).astype(np.int64), rows - 2 if rows > 1 else 0)
    j0 = np.minimum(np.floor(fj).astype(np.int64), cols - 2 if cols > 1 else 0)
    i1, j1 = np.minimum(i0 + 1, rows - 1), np.minimum(j0 + 1, cols - 1)
    ti, tj = fi - i0, fj - j0
    top = tex[i0, j0] * (1 - tj) + tex[i0, j1] * tj
    bottom = tex[i1, j0] * (1 - tj) + tex[i1, j1] * tj
    return (top * (1 - ti) + bottom * ti).astype(np.float32)


def receiver_texture(receiver_positions, s, q, tris, frame, width_scale: float, resolution: int,
                     whole: bool = False, work=None):
    """Steps 1–3 for one receiver and light. receiver_positions (n, 3) world; s, q, tris
    from `project_occluders`; whole: cover the receiver's whole bounding rectangle instead
    of the part the grown shadow reaches. Returns None (no shadow reaches the receiver) or
    (factor (res, res) float32, u0, v1, du, dv): texel (i, j) is centred at
    u = u0 + (j + ½)·du, v = v1 − (i + ½)·dv (row 0 at the top, as the framebuffer).
    The draw counts into `work` (a frame.Work) when given."""
    rec = to_plane(receiver_positions, frame)
    lo, hi = rec.min(axis=0), rec.max(axis=0)
    used = np.unique(tris)
    if not len(used):
        return None
    uv = to_plane(s, frame)
    grow = width_scale * float(q[used].max())
    if not whole:
        lo = np.maximum(lo, uv[used].min(axis=0) - grow)
        hi = np.minimum(hi, uv[used].max(axis=0) + grow)
    if not np.all(hi > lo):
        return None
    du, dv = (hi - lo) / resolution
    q_max = float(q[used].max()) * (1.0 + 1e-6) + 1e-12
    # Clip from (u, v, q): x, y to NDC over [lo, hi]; z_ndc = ½ − q/q_max, so window depth
    # = ¾ − ½ q/q_max ∈ [¼, ¾] (LESS keeps the largest q; the cleared 1 marks no cover).
    vp = np.eye(4)
    vp[0, 0], vp[0, 3] = 2.0 / (hi[0] - lo[0]), -(hi[0] + lo[0]) / (hi[0] - lo[0])
    vp[1, 1], vp[1, 3] = 2.0 / (hi[1] - lo[1]), -(hi[1] + lo[1]) / (hi[1] - lo[1])
    vp[2, 2], vp[2, 3] = -1.0 / q_max, 0.5
    fb = Framebuffer.create(resolution, resolution, color=False)
    draw(fb, np.c_[uv, q], tris, vp, PipelineState(depth=DepthState(True, Func.LESS, True), cull=Cull.NONE,
                                                    color_mask=(False, False, False, False)), work=work)
    depth = fb.depth.astype(np.float64)
    shadow = depth < 1.0
    q_tex = np.where(shadow, (0.75 - depth) * 2.0 * q_max, 0.0)
    factor = plateau_factor(shadow, np.clip(q_tex, 0.0, None), float(width_scale), float(du), float(dv))
    return factor, float(lo[0]), float(hi[1]), float(du), float(dv)


def _soft_receiver(c: CameraPass, shadow: np.ndarray, li: int, r: int, plane, occ_ids: list[int], light_h,
                   size: float, params: dict) -> int:
    """Steps 1–4 for receiver r and light li: shadow[fragments of r, li] ← the minimum of
    it and each texture's factor; returns how many textures reached the receiver."""
    g, s, res = c.view.geo, c.surface, int(params["resolution"])
    frame = plane_frame(plane)
    rec_pos = g.positions[np.unique(g.object_triangles([r]))]
    mine = np.flatnonzero(s.object == r)
    uv = to_plane(s.position[mine], frame)
    groups = [[i] for i in occ_ids] if params["fit"] == "occluder" else [occ_ids]
    reached = 0
    for group in groups:
        sp, q, tris = project_occluders(g.positions, g.object_triangles(group), plane, light_h[:3])
        tex = receiver_texture(rec_pos, sp, q, tris, frame, params["radius_scale"] * size, res,
                               whole=params["fit"] == "receiver", work=c.log.work)
        if tex is None or not len(mine):
            continue
        reached += 1
        factor, u0, v1, du, dv = tex
        fj = (uv[:, 0] - u0) / du - 0.5
        fi = (v1 - uv[:, 1]) / dv - 0.5
        inside = (fj > -0.5) & (fj < res - 0.5) & (fi > -0.5) & (fi < res - 0.5)
        val = np.ones(len(mine), np.float32)
        val[inside] = bilinear(factor, fi[inside], fj[inside])
        c.log.work.add(texture_taps=int(inside.sum()))
        # Textures of several occluders combine by their minimum: the lower
        # envelope of all the cones, as one texture holds them.
        shadow[mine, li] = np.minimum(shadow[mine, li], val)
    return reached


def shadow_factors(c: CameraPass, params: dict) -> np.ndarray:
    """The shadow provider: (K, L) float32 factors on the planar receivers — plateau
    textures for area lights, planar's hard stencil shadow for point-like ones."""
    scene, g, log = c.view.scene, c.view.geo, c.log
    shadow = c.unshadowed()
    receivers = planar.receivers_of(scene, log)
    offset = planar.lift(planar.TECHNIQUE.params["offset"].default)
    res = int(params["resolution"])
    for li, light in enumerate(scene.lights):
        light_h, _ = homogeneous_position(light)
        size = light_size(light)
        hard = planar.StencilShadow(c, offset)
        for r, name, plane, occ_ids, occ_tris in planar.shadowed_receivers(
                scene, g, receivers, light_h, label(light, li), log,
                "receiver is not planar: plateaus need a receiver plane (shadow factor stays 1)"):
            if size == 0.0:
                # Point-like light: plateau width 0 → the hard planar shadow (planar's stencil pass).
                with log.run(name):
                    hard.add(r, occ_tris, plane, light_h, True)
                log.note("point-like light (size 0): plateau width 0, the hard planar shadow (planar's stencil "
                         "projection)")
                continue
            with log.run(name):
                reached = _soft_receiver(c, shadow, li, r, plane, occ_ids, light_h, size, params)
            log.note(f"{area_kind(light)} area light: hard shadow projected from its centre, plateau penumbra of "
                     f"width radius_scale·size·h/(H−h), size {size:.4g}, {reached} texture(s) of {res}² (fit "
                     f"{params['fit']})" + ("" if reached else "; no occluder projects onto the receiver"))
        hard.apply(shadow, li)
    return shadow


TECHNIQUE = shadow_technique("plateaus", "Soft planar shadows using plateaus (Haines 2001): hard projected shadow + "
                             "height-scaled penumbra", shadow_factors, {
    "resolution": Param(256, "receiver-plane shadow texture size (texels per side)", minimum=16, maximum=4096),
    "radius_scale": Param(1.0, "penumbra width = radius_scale · light size · h/(H − h) (1: the geometric width)",
                          minimum=0.0, maximum=100.0),
    "fit": Param("occluder", "what one texture covers: 'occluder' one texture per occluder object over the "
                             "part of the receiver its grown shadow reaches (combined by minimum), 'shadow' "
                             "one per receiver over all occluders' grown shadows, 'receiver' one per receiver "
                             "over its whole bounding rectangle", choices=("occluder", "shadow", "receiver")),
    "area_samples": area_samples(SHADING_SAMPLES_DOC),
})
