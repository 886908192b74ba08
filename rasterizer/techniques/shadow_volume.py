"""`shadow_volume`: stencil shadow volumes (Crow 1977, "Shadow algorithms for computer
graphics"; Heidmann 1991; z-fail and the infinite far plane after Everitt & Kilgard
2002, "Practical and Robust Stenciled Shadow Volumes for Hardware-Accelerated
Rendering", NVIDIA).

A shadow volume is the closed region of space an occluder hides from a light. A visible
point is in shadow when it lies inside any volume; the stencil buffer counts, per
pixel, the volume faces between the eye and the visible point (z-pass) or behind it
(z-fail), and a count of 0 means lit.

Passes (the lecture's structure: ambient pass, find the shadowed pixels, then add
diffuse + specular where lit — `lit(s, shadow)` combines them):

1. camera pass (`passes.open_frame`): depth of everything, drawn with this technique's
   camera projection (below). Every object receives.
2. per light: clear the stencil, build the volumes of every caster (`casters`: every
   object by default, as the ground truth's shadow rays hit every shape — a "receiver"
   such as the library's stairs does shadow the floor beside it; or with `roles` the
   objects whose role is not "receiver"; plus the emitter geometry of *other* area
   lights, which the shadow rays hit as well), and draw them into the camera pass's
   stencil with the same view-projection: two-sided stencil in one pass (different ops
   for front and back faces), Cull.NONE, colour writes off, depth test LESS without depth writes,
   INCR_WRAP / DECR_WRAP so that counts are exact modulo 256 in any order.
     z-pass: front faces INCR_WRAP on depth pass, back faces DECR_WRAP on depth pass.
     z-fail ("Carmack's reverse"): back faces INCR_WRAP on depth fail, front faces
             DECR_WRAP on depth fail; needs closed volumes, so near caps (the
             light-facing triangles) and far caps are drawn (Everitt & Kilgard §3).
   The light's shadow factor is 1 where the stencil is 0 at a fragment's pixel, else 0.
3. shading: ambient + emission + Σ_l shadow_l · direct_l.

Volumes (`volumes`):
  * silhouette: for a closed, consistently wound mesh (every edge shared by exactly two
    triangles, once in each direction, after welding coincident vertices), the
    light-facing triangles are the near cap, the other triangles extruded to infinity
    the far cap, and each silhouette edge (between a light-facing and a back-facing
    triangle) is extruded into a side quad (Everitt & Kilgard §4). Open meshes (planes)
    fall back to per-triangle volumes.
  * triangle: every triangle's own volume (the triangle, oriented towards the light, its
    three extruded edges and its extruded copy). Shared edges give coinciding side quads
    of opposite orientation that cancel; they are split along the same diagonal with the
    same first vertex (`_side_quads`), so both copies rasterize alike and cancel. For a
    closed mesh every triangle gets a volume, so counts double (zero-ness is the same).
  Extrusion to infinity puts vertex p at the homogeneous point (p − l, 0) for a point
  or spot light at l, and every vertex at (d, 0) for a directional light travelling
  along d (the volume closes at that single point; its far cap is degenerate). The
  homogeneous clipper handles w = 0 points (Blinn & Newell 1978).

Projection (`extrusion`):
  * 0 (default): volumes reach infinity. The camera depth *and* the volume pass use
    `transforms.perspective_infinite` (ε = 0: points at infinity land exactly on the
    far plane z = w, which the clipper keeps, and at window depth 1, behind every
    finite surface; Everitt & Kilgard §5), so z-fail's far caps are never clipped.
    The near caps are the scene's own triangles with the same vertices and first
    vertex, so they rasterize to the bit-identical depths of the camera pass and the
    LESS test counts them as behind the surface they lie on. This technique's camera
    has no far plane: geometry beyond camera.far is drawn. Frame.depth is converted
    back to the scene camera's projection (depth of the same eye distance).
  * d > 0: every vertex is moved d along the light ray away from the light (finite
    volumes with real far caps), and camera and volumes use the scene camera's own
    projection. Points farther than d behind an occluder are not shadowed, and z-fail
    breaks where a far cap lies beyond camera.far (the failure the infinite projection
    removes).

Mode (`mode`):
  * zpass / zfail: that counting for every volume.
  * auto: per light and per caster, z-fail when the caster (the convex hull of its
    vertices) may meet the near-clip volume — the convex hull of the light and the
    camera's near-plane rectangle (for a directional light, the rectangle swept towards
    the light) — and z-pass otherwise (Lengyel 2002, "The Mechanics of Robust Stencil Shadows"). Only an
    occluder inside that hull can put its volume across the near-plane rectangle, which
    is what breaks z-pass (the eye, or the part of the near plane the image sees, is in
    shadow); the test (no face plane of the near-clip volume separates it from the
    caster's vertices) is conservative, so it may choose z-fail when z-pass would
    have done, never the reverse. Each closed volume adds its own inside/outside count,
    so z-pass and z-fail volumes mix in one stencil buffer.

Lights: point and spot lights extrude from their position, directional lights along
their direction; rect and sphere area lights are treated as a point light at their
centre (a hard shadow; stated in the pass reason), and their own emitter does not cast.
Multiple lights: the stencil is cleared for every light, and every light's factor comes
from its own stencil pass.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .. import transforms
from ..geometry import SceneGeometry
from ..lights import LightPoint, is_area, label, light_point
from ..passes import CameraPass, View, close_frame, open_frame
from ..pipeline import draw
from ..state import Cull, DepthState, Func, PipelineState, StencilFace, StencilOp, StencilState
from ..compose import ShadowSpec
from ..schema import Param, Technique, area_samples

NO_COLOR = (False, False, False, False)
_DEPTH_LESS_NO_WRITE = DepthState(test=True, func=Func.LESS, write=False)

#: z-pass: count the volume faces in front of the visible point.
ZPASS_STATE = PipelineState(
    depth=_DEPTH_LESS_NO_WRITE,
    stencil=StencilState(True, StencilFace(dppass=StencilOp.INCR_WRAP), StencilFace(dppass=StencilOp.DECR_WRAP)),
    cull=Cull.NONE,
    color_mask=NO_COLOR,
)
#: z-fail (Carmack's reverse): count the volume faces behind the visible point.
ZFAIL_STATE = PipelineState(
    depth=_DEPTH_LESS_NO_WRITE,
    stencil=StencilState(True, StencilFace(dpfail=StencilOp.DECR_WRAP), StencilFace(dpfail=StencilOp.INCR_WRAP)),
    cull=Cull.NONE,
    color_mask=NO_COLOR,
)

WELD_DECIMALS = 9  # coincident vertices: equal after rounding to 1e-9 (as tests/scenes does)


# --- casters: welded topology, prepared once per render ------------------------------


@dataclass(frozen=True, eq=False)
class Caster:
    """One casting object of the scene batch (indices are into SceneGeometry.positions).

    obj: object id; name: for the pass log; tris (m, 3) int32 its triangles in batch
    order; rep (m, 3) int32 the same corners replaced by one representative vertex per
    welded position; closed: edge-manifold and consistently wound (silhouette volumes
    possible); edges (e, 2) int32 undirected welded edges (a < b) with adj (e, 2) int32 the
    local triangle holding a→b and the one holding b→a (closed meshes only);
    points (k, 3) float64 its distinct world vertices (for the near-clip volume test);
    normals (m, 3) float64 each triangle's (p1 − p0) × (p2 − p0) (unnormalised) and
    corner0 (m, 3) float64 its p0, world: what `facing` needs of the triangles for any
    light (a multi_light frame asks for hundreds of lights)."""

    obj: int
    name: str
    tris: np.ndarray
    rep: np.ndarray
    closed: bool
    edges: np.ndarray
    adj: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    corner0: np.ndarray


def _topology(positions: np.ndarray, tris: np.ndarray):
    """Weld a mesh and find its edge adjacency.

    positions (N, 3) float64 (the batch); tris (m, 3) int32. Returns rep (m, 3) int32,
    closed, edges (e, 2) int32, adj (e, 2) int32 (see Caster)."""
    verts = np.unique(tris)
    _, first, inverse = np.unique(np.round(positions[verts], WELD_DECIMALS), axis=0,
                                  return_index=True, return_inverse=True)
    lookup = np.zeros(int(verts.max()) + 1, np.int64)
    lookup[verts] = verts[first[inverse.ravel()]]
    rep = lookup[tris].astype(np.int32)
    m = len(tris)
    a = rep.ravel()
    b = rep[:, [1, 2, 0]].ravel()
    owner = np.repeat(np.arange(m), 3)
    n = int(lookup.max()) + 1
    key = a.astype(np.int64) * n + b
    twin = b.astype(np.int64) * n + a
    order = np.argsort(key, kind="stable")
    sk = key[order]
    empty = np.zeros((0, 2), np.int32)
    degenerate = (a == b).any()
    if degenerate or (np.diff(sk) == 0).any():
        return rep, False, empty, empty
    pos = np.searchsorted(sk, twin)
    found = (pos < len(sk)) & (sk[np.minimum(pos, len(sk) - 1)] == twin)
    if not found.all():
        return rep, False, empty, empty
    first_dir = a < b  # each undirected edge once, from the triangle holding a → b
    edges = np.stack([a[first_dir], b[first_dir]], axis=1).astype(np.int32)
    adj = np.stack([owner[first_dir], owner[order[pos[first_dir]]]], axis=1).astype(np.int32)
    return rep, True, edges, adj


def casters(v: View, which: str = "all") -> list[Caster]:
    """The casting objects — every object ("all"), or those whose role is not
    "receiver" ("roles") — then every area-light emitter."""
    g: SceneGeometry = v.geo
    ids = [i for i, o in enumerate(v.scene.objects) if which == "all" or o.role != "receiver"]
    names = {i: o.name for i, o in enumerate(v.scene.objects)}
    for index, light in enumerate(v.scene.lights):
        if is_area(light):
            ids.append(g.n_objects + index)
            names[g.n_objects + index] = f"emitter of {label(light, index)}"
    out = []
    for obj in ids:
        tris = g.triangles[g.tri_object == obj]
        if len(tris) == 0:
            continue
        rep, closed, edges, adj = _topology(g.positions, tris)
        points = g.positions[np.unique(rep)]
        p = g.positions[tris]
        normals = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        out.append(Caster(obj, names[obj], tris, rep, closed, edges, adj, points, normals,
                          np.ascontiguousarray(p[:, 0])))
    return out


# --- lights (rasterizer.lights.light_point: a position or a travel direction) ----------


def _extruded(positions: np.ndarray, lp: LightPoint, extrusion: float) -> np.ndarray:
    """(N, 4) float64 homogeneous positions of every batch vertex moved away from the
    light: at infinity (w = 0) when extrusion is 0, else `extrusion` further along the
    light ray (w = 1)."""
    if lp.direction is not None:
        d = np.broadcast_to(lp.direction, positions.shape)
    else:
        d = positions - lp.position
    if extrusion == 0.0:
        return np.concatenate([d, np.zeros((len(d), 1))], axis=1)
    length = transforms.row_norms(d, keepdims=True)
    step = np.divide(d, length, out=np.zeros_like(d), where=length > 0) * extrusion
    return np.concatenate([positions + step, np.ones((len(d), 1))], axis=1)


def facing(c: "Caster", lp: LightPoint) -> np.ndarray:
    """(m,) float64 sign-carrying measure of each of caster c's triangles facing the
    light: ((p1 − p0) × (p2 − p0)) · (l − p0), or · (−d) for a directional light (the
    cross products are c's, made once per render)."""
    to_light = -lp.direction[None, :] if lp.direction is not None else lp.position - c.corner0
    return np.einsum("mc,mc->m", c.normals, to_light)


# --- volume geometry -------------------------------------------------------------------


def _side_quads(u: np.ndarray, v: np.ndarray, n: int) -> np.ndarray:
    """(2e, 3) int32 triangles extruding directed edges u → v (welded vertex ids, the
    edge as the light-facing triangle winds it) into the quads (v, u, u∞, v∞), u∞ = u + n.

    The diagonal always runs from a = min(u, v) to b∞ (b = max) and both triangles start
    at a, so the two copies of an edge shared by two per-triangle volumes are the same
    triangles with vertices 1 and 2 swapped: the rasterizer sets them up identically
    (its triangle setup reorders to a positive area, keeping vertex 0), so unclipped copies
    cover the same pixels at bit-identical depths and cancel exactly. (Clipped copies
    can differ in the last float64 bits, which the float32 depth test almost never sees.)"""
    a, b = np.minimum(u, v), np.maximum(u, v)
    forward = u < v  # u → v = a → b: cycle b, a, a∞, b∞
    ai, bi = a + n, b + n
    t1 = np.where(forward[:, None], np.stack([a, ai, bi], 1), np.stack([a, b, bi], 1))
    t2 = np.where(forward[:, None], np.stack([a, bi, b], 1), np.stack([a, bi, ai], 1))
    return np.concatenate([t1, t2]).astype(np.int32)


def light_edges(c: Caster, lp: LightPoint, volumes: str = "silhouette",
                facing_values: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """The edges that bound caster c's shadow as seen from the light, each directed as
    the light-facing triangle that holds it winds it: u, w, o (e,) int32 welded vertex
    ids — the edge u → w and the third corner o of that triangle (the shadow's side of
    the edge) — and which kind ("silhouette" or "triangle").

    silhouette (closed meshes): the edges between a light-facing and a back-facing
    triangle; triangle (open meshes, or asked for): all three edges of every triangle
    not seen edge-on, each triangle oriented towards the light. facing_values: `facing`'s
    values of c's triangles, when the caller has them."""
    f = facing(c, lp) if facing_values is None else facing_values
    if volumes == "silhouette" and c.closed:
        lit = f > 0
        la, lb = lit[c.adj[:, 0]], lit[c.adj[:, 1]]
        sil = la != lb
        a, b = c.edges[sil, 0], c.edges[sil, 1]
        from_a = la[sil]  # the light-facing triangle winds a → b
        u = np.where(from_a, a, b)
        w = np.where(from_a, b, a)
        front = np.where(from_a, c.adj[sil, 0], c.adj[sil, 1])
        o = c.rep[front].sum(axis=1) - u - w  # a welded triangle's corners are distinct
        return u.astype(np.int32), w.astype(np.int32), o.astype(np.int32), "silhouette"
    keep = f != 0
    rep = c.rep[keep]
    oriented = np.where((f[keep] > 0)[:, None], rep, rep[:, [0, 2, 1]])  # towards the light, vertex 0 kept
    return (oriented.ravel().astype(np.int32), oriented[:, [1, 2, 0]].ravel().astype(np.int32),
            oriented[:, [2, 0, 1]].ravel().astype(np.int32), "triangle")


def volume_triangles(c: Caster, positions: np.ndarray, lp: LightPoint, volumes: str,
                     caps: bool) -> tuple[np.ndarray, str]:
    """Triangles (k, 3) int32 of caster c's shadow volume(s) for one light, indexing
    [batch positions (w = 1); extruded positions] (vertex i at infinity is i + N, N =
    len(positions)), and which kind was built ("silhouette" or "triangle"): the side
    quads of light_edges, and with them the caps.

    caps: include near and far caps (z-fail, finite volumes); without them only the side
    faces are drawn (z-pass with infinite volumes, where the near caps coincide with the
    occluder's own depth and the far caps lie at depth 1: neither ever passes LESS)."""
    n = len(positions)
    f = facing(c, lp)
    u, w, _, kind = light_edges(c, lp, volumes, f)
    parts = [_side_quads(u, w, n)]
    if caps:
        if kind == "silhouette":
            lit = f > 0
            parts.append(c.tris[lit])  # near cap: the scene's own triangles, as drawn
            parts.append(c.rep[~lit] + n)  # far cap: back-facing triangles at infinity
        else:
            keep = f != 0
            front = f[keep] > 0
            tris, rep = c.tris[keep], c.rep[keep]
            oriented = np.where(front[:, None], rep, rep[:, [0, 2, 1]])
            parts.append(np.where(front[:, None], tris, tris[:, [0, 2, 1]]))
            parts.append(oriented[:, [0, 2, 1]] + n)
    return np.concatenate(parts).astype(np.int32), kind


# --- z-pass or z-fail: the near-clip volume test --------------------------------------


def near_rectangle(v: View) -> np.ndarray:
    """(4, 3) float64 world corners of the camera's near-plane rectangle, in order."""
    cam = v.scene.camera
    t = np.tan(np.radians(cam.fov_y) / 2) * cam.near
    s = t * cam.width / cam.height
    r = v.view[:3, :3]  # rows: right, up, backwards
    eye = v.eye
    corners = [(-s, -t), (s, -t), (s, t), (-s, t)]
    return np.array([eye + x * r[0] + y * r[1] - cam.near * r[2] for x, y in corners])


def near_clip_planes(rect: np.ndarray, lp: LightPoint) -> np.ndarray | None:
    """(5, 4) float64 planes (unit normal, offset; inside ≥ 0) of the near-clip volume:
    the convex hull of a point light and the near rectangle, or the rectangle swept
    towards a directional light. None when it is degenerate (the light in the near
    plane, or a directional light parallel to it): then every caster counts as meeting it."""
    centre = rect.mean(axis=0)
    nrm = np.cross(rect[1] - rect[0], rect[2] - rect[0])
    nrm /= np.linalg.norm(nrm)
    size = np.linalg.norm(rect[2] - rect[0])
    towards = -lp.direction if lp.direction is not None else lp.position - centre
    reach = float(nrm @ towards)
    if abs(reach) <= 1e-9 * max(size, np.linalg.norm(towards)):
        return None
    if reach < 0:
        nrm = -nrm
    planes = [np.append(nrm, -nrm @ centre)]
    for i in range(4):
        p, q = rect[i], rect[(i + 1) % 4]
        along = -lp.direction if lp.direction is not None else lp.position - p
        k = np.cross(q - p, along)
        length = np.linalg.norm(k)
        if length <= 1e-12 * size * np.linalg.norm(along):
            return None
        k /= length
        if k @ (centre - p) < 0:
            k = -k
        planes.append(np.append(k, -k @ p))
    return np.array(planes)


def meets(planes: np.ndarray | None, points: np.ndarray) -> bool:
    """Conservative overlap of a caster (its vertices (k, 3), i.e. their convex hull) and
    the near-clip volume: True unless one of the volume's face planes has every vertex
    strictly outside. (Only the volume's faces are tried as separating planes, so a
    caster near an edge of the volume may be reported as meeting it: z-fail, still
    correct.)"""
    if planes is None:
        return True
    return not bool(((points @ planes[:, :3].T + planes[:, 3]).max(axis=0) < 0).any())


# --- the technique ------------------------------------------------------------------------


def scene_depth(depth_inf: np.ndarray, cam) -> np.ndarray:
    """Window depth of the infinite-far projection (ε = 0: d = 1 − n/z_eye) → the scene
    camera's window depth at the same eye distance (1 where nothing was drawn)."""
    d = depth_inf.astype(np.float64)
    hit = d < 1.0
    z = cam.near / np.where(hit, 1.0 - d, 1.0)  # eye distance along −z
    n, f = cam.near, cam.far
    ndc = (f + n) / (f - n) - 2.0 * f * n / ((f - n) * z)
    return np.where(hit, np.clip(ndc * 0.5 + 0.5, 0.0, 1.0), 1.0).astype(np.float32)


def view_for(v: View, extrusion: float) -> View:
    """The view this technique draws with: the far plane at infinity for infinite
    volumes, the scene camera's own projection for finite ones."""
    if extrusion != 0.0:
        return v
    cam = v.scene.camera
    return dataclasses.replace(v, proj=transforms.perspective_infinite(cam.fov_y, cam.width / cam.height, cam.near))


def stencil_pass(v: View, fb, cs: list[Caster], index: int, mode: str = "auto", volumes: str = "silhouette",
                 extrusion: float = 0.0, work=None) -> str:
    """Clear fb's stencil and count light `index`'s shadow volumes into it against fb's
    depth (the camera pass of `v`, drawn with view_for(v, extrusion)). Afterwards
    fb.stencil (H, W) uint8 holds, modulo 256, the number of volumes around each visible
    point: 0 = lit. Returns a description for the pass log; the draws count into `work`
    (a frame.Work) when given."""
    g = v.geo
    light = v.scene.lights[index]
    lp = light_point(light)
    own = g.n_objects + index
    fb.clear(stencil=0)
    planes = near_clip_planes(near_rectangle(v), lp) if mode == "auto" else None
    verts = np.concatenate([np.concatenate([g.positions, np.ones((len(g.positions), 1))], axis=1),
                            _extruded(g.positions, lp, extrusion)])
    groups: dict[str, list] = {"zpass": [], "zfail": []}
    kinds: dict[str, list] = {"zpass": [], "zfail": []}
    for c in cs:
        if c.obj == own:
            continue
        which = ("zfail" if meets(planes, c.points) else "zpass") if mode == "auto" else mode
        caps = which == "zfail" or extrusion > 0.0
        tris, kind = volume_triangles(c, g.positions, lp, volumes, caps)
        groups[which].append(tris)
        kinds[which].append(f"{c.name} ({kind})")
    for which, state in (("zpass", ZPASS_STATE), ("zfail", ZFAIL_STATE)):
        if groups[which]:
            draw(fb, verts, np.concatenate(groups[which]), v.view_proj, state, work=work)
    reason = "; ".join(f"{m.replace('z', 'z-')}: {', '.join(kinds[m])}" for m in ("zpass", "zfail") if kinds[m])
    return "; ".join(x for x in (lp.note, reason or "no casters") if x)


def frame_depth(c: CameraPass, extrusion: float) -> np.ndarray:
    """(H, W) float32 window depth of the frame: the camera pass's, in the scene camera's
    projection (scene_depth, for the infinite far plane of extrusion 0)."""
    return scene_depth(c.fb.depth, c.view.scene.camera) if extrusion == 0.0 else c.fb.depth


def caster_pass(c: CameraPass, which: str) -> list[Caster]:
    """Pass "volumes": the casters (see `casters`) of the scene."""
    with c.log.run("volumes"):
        cs = casters(c.view, which)
    c.log.note("; ".join(f"{x.name}: {'closed' if x.closed else 'open'}" for x in cs) or "no casters")
    return cs


def shadow_factors(c: CameraPass, params: dict) -> np.ndarray:
    """The shadow provider: (K, L) float32 0/1 factors of the camera fragments, 1 where
    light l's stencil count is 0 (c must be drawn with view_for(·, extrusion))."""
    cs = caster_pass(c, params["casters"])
    pixels = c.surface.frags.pixels
    shadow = c.unshadowed()
    extrusion = float(params["extrusion"])
    for index, light in enumerate(c.view.scene.lights):
        with c.log.run(f"stencil:{label(light, index)}"):
            reason = stencil_pass(c.view, c.fb, cs, index, params["mode"], params["volumes"], extrusion,
                                  work=c.log.work)
            shadow[:, index] = c.fb.stencil.reshape(-1)[pixels] == 0
        c.log.note(reason)
    return shadow


def render(scene, params: dict, shading: str, memo=None):
    extrusion = float(params["extrusion"])
    c = open_frame(scene, shading, params["area_samples"], memo, adapt=lambda v: view_for(v, extrusion))
    c.log.note("camera depth with the far plane at infinity" if extrusion == 0.0
               else "camera depth with the scene camera's projection", name="raster")
    shadow = shadow_factors(c, params)
    return close_frame(c, TECHNIQUE.name, params, shading, shadow, depth=frame_depth(c, extrusion),
                       lighting="ambient + emission, plus diffuse + specular of each light where its stencil "
                                "count is 0")


TECHNIQUE = Technique("shadow_volume", "Stencil shadow volumes: z-pass / z-fail (Carmack's reverse), silhouette or "
                      "per-triangle, extruded to infinity", render, {
    "mode": Param("auto", "stencil counting: zpass, zfail (Carmack's reverse), or auto (z-fail for the casters "
                  "whose volume may cross the near-plane rectangle)", choices=("auto", "zpass", "zfail")),
    "volumes": Param("silhouette", "silhouette-edge volumes for closed meshes (open ones fall back to "
                     "per-triangle), or per-triangle volumes for all", choices=("silhouette", "triangle")),
    "extrusion": Param(0.0, "volume length: 0 = to infinity (w = 0 vertices, infinite-far camera projection); "
                       "d > 0 = d beyond each vertex, with the scene camera's projection", minimum=0.0),
    "casters": Param("all", "which objects cast: all (as the ground truth's shadow rays see them) or roles "
                     "(every object whose role is not \"receiver\")", choices=("all", "roles")),
    "area_samples": area_samples("point samples per rect area light for the unshadowed direct light (rounded "
                                 "to a square)"),
}, shadow=ShadowSpec(
    shadow_factors, adapt=lambda v, p: view_for(v, float(p["extrusion"])),
    depth=lambda c, p: frame_depth(c, float(p["extrusion"])),
    reflected_params=lambda p: {**p, "mode": "zfail"}))  # compose: z-fail in mirrors' reflected worlds
