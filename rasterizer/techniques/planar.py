"""`planar`: planar projected shadows (Blinn 1988, "Me and My (Fake) Shadow").

For every light and every planar receiver (an object whose role is not "occluder" and
whose mesh is a plane, `Mesh.plane()`), the occluders (objects whose role is not
"receiver", other than the receiver itself) are drawn a second time with the shadow
matrix M = (π·l) I − l πᵀ (`transforms.planar_shadow`) as the model matrix: each vertex
lands where the ray from the light through it meets the receiver's plane π.

Passes, per light (the lecture's structure: ambient, find the shadowed pixels, then add
diffuse + specular where lit — `lit(s, shadow)`):

1. camera pass: depth of everything (shared by all lights).
2. per planar receiver R (stencil ref r, a value of its own):
   a. mark R's visible pixels: draw R again, depth test LEQUAL against the camera pass
      (the same triangles give the same depths), stencil ALWAYS → REPLACE r, no colour;
   b. draw the projected occluders: model = M, stencil EQUAL r → ZERO on pass, depth
      LEQUAL lifted towards the eye by polygon offset (factor −1, units −offset: the
      lecture's "lift a bit to avoid z-buffer errors"), no culling, no colour. A pixel
      leaves r on its first shadow fragment, so overlapping shadow triangles darken it
      once, and only R's visible pixels can pass, so no shadow hangs over R's edge
      (the stencil technique of Kilgard, "Improving shadows and reflections via the
      stencil buffer", NVIDIA 1999).
   c. shadowed pixels of R for this light = marked in (a) and cleared in (b): shadow
      factor 0 there.

False shadows (`clip_false`, default on). The ray from l through p meets π at
t* = (π·l)/(π·l − π·p) (point light); p lies between the light and the plane only for
0 < π·p < π·l (π oriented so π·l > 0). Two ways to break that:
  * anti-shadows, p beyond the light (π·p ≥ π·l, "the light below an occluder vertex"):
    the homogeneous w of M·p is (π·l)·p_w − l_w·(π·p) = π·l − π·p ≤ 0, the vertex
    projects *behind* the light, to the point X on the far side of it; divided by w
    it would give a shadow where there is none (the anti-shadow). Since a user clip
    plane's distance is taken on the position *after* `model` (pipeline.draw), the
    plane (0, 0, 0, 1) measures exactly that w: clip distance = w(M·p) ≥ 0 keeps the
    part of the occluder below the plane through the light parallel to π
    (e_wᵀ M = −(π − (π·l) e_w)ᵀ for l_w = 1), whose projection reaches the horizon at
    w = 0 as the true shadow does. (Blinn 1988 notes the projection of points above the
    light; clipping in homogeneous coordinates, Blinn & Newell 1978.)
    Measured consequence: with M as the model matrix, the camera's own near/far
    clipping already keeps only w_c > 0, and a vertex with w(M·p) < 0 has w_c > 0 only
    when X lies behind the camera — never the receiver point a pixel sees (the line
    from the eye through that point meets π once, in front of the eye). So in this
    pipeline the anti-shadow cannot reach a receiver pixel even with the clip off
    (`false_shadow` renders the same either way); it appears when the projection is
    divided by w in world space before drawing (tests/rasterizer/test_planar.py).
  * points behind the receiver (π·p < 0) project between the light and themselves onto
    π. That plane does not pass through the light, and M is singular with kernel l, so
    no plane on M·p can express it (every qᵀM vanishes on l): those triangles are cut
    against π in numpy before the draw (`clip_to_front`).
With `clip_false = false` the raw matrix is drawn with no clipping of either kind.

Limits: only planar receivers (others are reported as skipped and stay lit); area
lights are treated as a point light at their centre; a receiver whose plane faces away
from the light receives no direct light from it (one-sided BSDF) and is skipped.
"""
from __future__ import annotations

import numpy as np

from .. import transforms
from ..frame import PassLog
from ..framebuffer import Framebuffer
from ..lights import homogeneous_position, label
from ..passes import CameraPass
from ..pipeline import draw
from ..state import (STENCIL_MAX, Cull, DepthState, Func, PipelineState, PolygonOffset, StencilFace, StencilOp,
                     StencilState)
from ..compose import shadow_technique
from ..schema import SHADING_SAMPLES_DOC, Param, area_samples

NO_COLOR = (False, False, False, False)
#: Clip plane on post-model homogeneous positions keeping w ≥ 0 (see the module doc).
W_POSITIVE = (0.0, 0.0, 0.0, 1.0)


def _lex_greater(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(E,) bool: row a lexicographically after row b ((E, 3) arrays)."""
    out = np.zeros(len(a), bool)
    tie = np.ones(len(a), bool)
    for c in range(a.shape[1]):
        out |= tie & (a[:, c] > b[:, c])
        tie &= a[:, c] == b[:, c]
    return out


def clip_to_front(positions: np.ndarray, triangles: np.ndarray, plane) -> tuple[np.ndarray, np.ndarray]:
    """Cut triangles to the half-space plane·(p, 1) ≥ 0 (Sutherland–Hodgman against one
    plane, vectorized; winding kept).

    positions (N, 3) float64 world, triangles (M, 3) int; returns (N', 3) positions
    (the input ones followed by the new edge points) and (M', 3) int32 triangles. An
    edge point is computed from its endpoints in lexicographic order of their
    positions, so an edge shared by two triangles (even through duplicated vertices) is
    cut at the bit-identical point and the clipped mesh stays watertight."""
    pos = np.asarray(positions, np.float64)
    tris = np.asarray(triangles, np.int64).reshape(-1, 3)
    pl = np.asarray(plane, np.float64)
    d = pos @ pl[:3] + pl[3]
    inside = d >= 0.0
    count = inside[tris].sum(axis=1)
    keep = [tris[count == 3]]
    new_pos = [pos]
    n_next = len(pos)

    def edge_points(i, j):
        nonlocal n_next
        pi_, pj = pos[i], pos[j]
        di, dj = d[i], d[j]
        swap = _lex_greater(pi_, pj)
        a = np.where(swap[:, None], pj, pi_)
        b = np.where(swap[:, None], pi_, pj)
        da, db = np.where(swap, dj, di), np.where(swap, di, dj)
        pts = a + (b - a) * (da / (da - db))[:, None]
        ids = np.arange(n_next, n_next + len(pts))
        n_next += len(pts)
        new_pos.append(pts)
        return ids

    for n_in in (1, 2):
        sel = tris[count == n_in]
        if not len(sel):
            continue
        # Roll each triangle so its odd vertex (the lone inside one for n_in = 1, the
        # lone outside one for n_in = 2) comes first: winding is preserved.
        odd = inside[sel] if n_in == 1 else ~inside[sel]
        k = np.argmax(odd, axis=1)
        rows = np.arange(len(sel))[:, None]
        rot = sel[rows, (k[:, None] + np.arange(3)) % 3]
        a, b, c = rot[:, 0], rot[:, 1], rot[:, 2]
        ab, ca = edge_points(a, b), edge_points(c, a)
        if n_in == 1:  # a inside: the corner triangle (a, ab, ac)
            keep.append(np.stack([a, ab, ca], axis=1))
        else:  # a outside: the quad (ab, b, c, ca)
            keep.append(np.stack([ab, b, c], axis=1))
            keep.append(np.stack([ab, c, ca], axis=1))
    return np.concatenate(new_pos), np.concatenate(keep).astype(np.int32)


def shadow_geometry(positions, triangles, plane, light_h, clip_false: bool):
    """Occluder geometry and draw state extras for one receiver plane and light.

    positions (N, 3), triangles (M, 3) world occluder triangles; plane π (4,) oriented
    with π·l > 0; light_h (4,) homogeneous. Returns (positions, triangles, M (4, 4),
    clip_planes) to draw with model = M."""
    m = transforms.planar_shadow(plane, light_h)
    if not clip_false:
        return positions, triangles, m, ()
    pos, tris = clip_to_front(positions, triangles, plane)
    return pos, tris, m, (W_POSITIVE,)


def false_shadow_vertices(positions, triangles, plane, light_h) -> tuple[int, int]:
    """(above, behind): occluder vertices whose projection has w ≤ 0 (at or beyond the
    plane through the light parallel to π: anti-shadow) and vertices behind π."""
    used = np.unique(np.asarray(triangles).reshape(-1))
    p = np.c_[np.asarray(positions, np.float64)[used], np.ones(len(used))]
    side = p @ np.asarray(plane, np.float64)
    w = float(np.asarray(plane, np.float64) @ light_h) - light_h[3] * side  # (π·l) p_w − l_w (π·p)
    return int((w <= 0).sum()), int((side < 0).sum())



def stencil_shadow(fb: Framebuffer, view_proj, receiver_positions, receiver_triangles, occluder_positions,
                   occluder_triangles, model, clip_planes, ref: int, offset: PolygonOffset,
                   work=None) -> np.ndarray:
    """Steps (a)–(c) of the module doc for one receiver and light, into fb's stencil
    (fb.depth holds the camera pass, fb.stencil has no `ref` on it yet).

    Returns (H·W,) bool: the receiver's visible pixels the projected occluders cover.
    The draws count into `work` (a frame.Work) when given."""
    # (a) mark the receiver's visible pixels with its own value.
    draw(fb, receiver_positions, receiver_triangles, view_proj, PipelineState(
        depth=DepthState(True, Func.LEQUAL, False), cull=Cull.NONE, color_mask=NO_COLOR,
        stencil=StencilState.both(StencilFace(Func.ALWAYS, ref, dppass=StencilOp.REPLACE))), work=work)
    marked = fb.stencil.reshape(-1) == ref
    # (b) the projected occluders, once per pixel, lifted by polygon offset.
    draw(fb, occluder_positions, occluder_triangles, view_proj, PipelineState(
        depth=DepthState(True, Func.LEQUAL, False), cull=Cull.NONE, color_mask=NO_COLOR, offset=offset,
        stencil=StencilState.both(StencilFace(Func.EQUAL, ref, dppass=StencilOp.ZERO)),
        clip_planes=tuple(clip_planes)), model=model, work=work)
    # (c) shadowed = marked, then cleared.
    return marked & (fb.stencil.reshape(-1) != ref)


def occluders_of(scene, geo, receiver: int) -> tuple[list[int], np.ndarray]:
    """Objects that may shadow `receiver` (not itself, role not "receiver") and their
    (m, 3) world triangles in geo."""
    ids = [i for i, o in enumerate(scene.objects) if i != receiver and o.role != "receiver"]
    return ids, (geo.object_triangles(ids) if ids else np.zeros((0, 3), np.int32))


def receivers_of(scene, log: PassLog) -> list[int]:
    """Objects that can receive a planar shadow (role not "occluder"); none is logged."""
    receivers = [i for i, o in enumerate(scene.objects) if o.role != "occluder"]
    if not receivers:
        log.skip("shadow", "no receivers (every object has role 'occluder')")
    return receivers


def shadowed_receivers(scene, geo, receivers: list[int], light_h, lname: str, log: PassLog, not_planar: str):
    """The receivers light_h can shadow by projection onto their plane: yields (receiver,
    pass name, plane (4,), occluder ids, occluder triangles (m, 3)). Those it cannot
    are logged as skipped with the reason (`not_planar`: why a curved receiver is)."""
    for r in receivers:
        name = f"shadow:{lname}:{scene.objects[r].name}"
        plane = scene.objects[r].mesh.plane()
        if plane is None:
            log.skip(name, not_planar)
            continue
        if not float(plane @ light_h) > 0.0:
            log.skip(name, "the light is behind the receiver's plane: it receives no direct light from it")
            continue
        occ_ids, occ_tris = occluders_of(scene, geo, r)
        if not len(occ_tris):
            log.skip(name, "no occluders for this receiver")
            continue
        yield r, name, plane, occ_ids, occ_tris


def projected_shadow(fb: Framebuffer, view_proj, geo, receiver: int, occ_tris, plane, light_h,
                     clip_false: bool, offset: PolygonOffset, ref: int, work=None) -> tuple[np.ndarray, int]:
    """The hard planar shadow on one receiver (steps a–c above) with the next free
    stencil value after `ref` (the stencil is cleared when the 8 bits run out).
    Returns (shadowed (H·W,) bool, the value used)."""
    if ref == STENCIL_MAX:
        fb.clear(stencil=0)
        ref = 0
    ref += 1
    pos, tris, m, planes = shadow_geometry(geo.positions, occ_tris, plane, light_h, clip_false)
    return stencil_shadow(fb, view_proj, geo.positions, geo.object_triangles([receiver]),
                          pos, tris, m, planes, ref, offset, work), ref


def lift(units: float) -> PolygonOffset:
    """The polygon offset lifting a projected shadow towards the eye (step b)."""
    return PolygonOffset(factor=-1.0, units=-float(units))


class StencilShadow:
    """One light's hard planar shadows, receiver after receiver, in the camera pass's
    stencil (cleared here): `add` draws one receiver's (steps a–c) with the next free
    stencil value; in_shadow (H·W,) bool collects the shadowed pixels. Mutable: the work
    of one light, local to one render."""

    def __init__(self, c: CameraPass, offset: PolygonOffset):
        c.fb.clear(stencil=0)
        self.c, self.offset, self.ref = c, offset, 0
        self.in_shadow = np.zeros(c.fb.height * c.fb.width, bool)

    def add(self, receiver: int, occ_tris: np.ndarray, plane, light_h, clip_false: bool) -> None:
        v = self.c.view
        shadowed, self.ref = projected_shadow(self.c.fb, v.view_proj, v.geo, receiver, occ_tris, plane, light_h,
                                              clip_false, self.offset, self.ref, self.c.log.work)
        self.in_shadow |= shadowed

    def apply(self, shadow: np.ndarray, light: int) -> None:
        """shadow (K, L) float32 ← 0 for `light` on the fragments in its shadow."""
        shadow[self.in_shadow[self.c.surface.frags.pixels], light] = 0.0


def _false_shadow_note(geo, occ_tris, plane, light_h, note: str, clip_false: bool) -> str:
    above, behind = false_shadow_vertices(geo.positions, occ_tris, plane, light_h)
    notes = [note] if note else []
    if above or behind:
        what = "clipped" if clip_false else "not clipped (clip_false = false)"
        notes.append(f"false-shadow geometry {what}: {above} occluder vertices at or above the "
                     f"light's plane (w <= 0), {behind} behind the receiver")
    return "; ".join(notes)


def shadow_factors(c: CameraPass, params: dict) -> np.ndarray:
    """The shadow provider: (K, L) float32 factors, 0 on a planar receiver's pixels in a
    light's projected shadow."""
    scene, g, log = c.view.scene, c.view.geo, c.log
    shadow = c.unshadowed()
    receivers = receivers_of(scene, log)
    offset = lift(params["offset"])
    for li, light in enumerate(scene.lights):
        light_h, note = homogeneous_position(light)
        hard = StencilShadow(c, offset)
        for r, name, plane, _, occ_tris in shadowed_receivers(
                scene, g, receivers, light_h, label(light, li), log,
                "receiver is not planar: planar projection cannot shadow it (shadow factor stays 1)"):
            with log.run(name):
                hard.add(r, occ_tris, plane, light_h, params["clip_false"])
            log.note(_false_shadow_note(g, occ_tris, plane, light_h, note, params["clip_false"]))
        hard.apply(shadow, li)
    return shadow


TECHNIQUE = shadow_technique("planar", "Planar projected shadows (Blinn '88) with stencil and polygon "
                             "offset", shadow_factors, {
    "offset": Param(4.0, "polygon offset units lifting the projected shadow towards the eye "
                         "(PolygonOffset(factor=-1, units=-offset))", minimum=0.0, maximum=1e6),
    "clip_false": Param(True, "clip false shadows: occluder parts above the light (w ≤ 0 after "
                              "projection) and behind the receiver plane"),
    "area_samples": area_samples(SHADING_SAMPLES_DOC),
})
