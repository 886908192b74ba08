"""`shadow_map`: Williams' depth-map shadows (Williams 1978, "Casting curved shadows on
curved surfaces"), with the lecture's pass structure:

1. the camera's visibility pass and G-buffer (`passes.camera_pass`, `passes.surface`):
   ambient + emission and the unshadowed direct light per light;
2. per light, a depth-only pass from the light (`render_depth` → an immutable
   `ShadowMap`) and a per-fragment projective-texturing lookup (`lookup`) that compares
   the fragment's light-space depth with the stored one → shadow factor (K,) in [0, 1];
3. `passes.lit`: ambient + emission + Σ shadow·direct (diffuse + specular where lit).

Light frusta:
- spot: perspective, square, vertical fov = 2·cutoff_angle (the cone is inscribed);
  a spot wider than 60° uses a cube map instead (a square frustum that wide wastes
  most of its texels and its near plane collapses);
- directional: orthographic, fitted tightly in light space to the camera-visible
  points (the fragments of the camera pass — the camera frustum clipped by the scene,
  exactly) plus 8 texels of padding for PCF / normal offset, with the near plane at the
  nearest caster whose light-space bounds overlap that rectangle and the far plane just
  behind the farthest visible point;
- point: a cube map of 6 faces, 90° each, oriented by OpenGL's cube-face table
  (OpenGL 4.6 core, §8.13 "Cube Map Texture Selection", the table "Selection of cube
  map images"); the face of a
  lookup is chosen by the major axis of the light→point vector, as there;
- rect and sphere area lights: treated as a point light at their centre (cube map),
  without their own emitter geometry (said in the pass reason).
Near planes of perspective/cube frusta: 0.9·(min distance light→geometry)·cos(corner
angle), so no geometry is near-clipped; far planes: 1.01·max distance. `light_near` /
`light_far` (> 0) force either plane instead (the depth-precision study of `penumbra
stress`: window depth resolution is ≈ Δz·d²/near at eye depth d); geometry outside a
forced range is clipped from the map (and a receiver beyond `light_far` reads as lit).
Directional (ortho) maps ignore them.

All geometry is drawn into every depth map (objects' roles are hints for planar
techniques; a shadow map needs every caster), except a light's own emitter. The depth
pass culls nothing by default (`cull=none`: open shapes such as the floor plane cast
too); `cull=front` draws only the faces that look away from the light (back faces: the
common variant of Wang & Molnar 1994, "Second-depth shadow mapping"), which removes
acne on closed lit faces but drops open lit surfaces from the map.

Bias (all 0 by default, so acne can be measured):
- `slope_bias`: glPolygonOffset(factor, 0) on the light's depth pass — the stored depth
  grows by factor·max(|∂z/∂x|, |∂z/∂y|) per light texel (GL 4.6 §14.6.5);
- `bias`: a constant in window-depth units, subtracted from the receiver's depth at
  lookup;
- `normal_offset`: the receiver point moves along its geometric normal (flipped to face
  the light) by that many shadow-map texels, measured as the world size of one texel at
  that point (ortho: extent/resolution; perspective: 2·d·tan(fov/2)/resolution at eye
  depth d; cube: 2·|ma|/resolution), before it is projected (Holbert, "Normal Offset
  Shadows", GDC 2010; "Saying Goodbye to Shadow Acne", GDC 2011).
The comparison is GL's LEQUAL compare mode: lit where z_receiver − bias ≤ z_stored; the
reference depth is clamped to [0, 1] (as GL does for fixed-point depth textures);
samples outside the map are lit (CLAMP_TO_BORDER with border depth 1).

Filtering: percentage-closer filtering (Reeves, Salesin & Cook 1987): `pcf` × `pcf`
nearest texels around the lookup, each compared, then averaged (`pcf` = 1: one plain
compare); `pcf_poisson` takes 16 Poisson-disc samples of radius pcf/2 texels instead
(the disc of opengl-tutorial.org, tutorial 16). In a cube map every PCF sample is a direction
displaced within the primary face; its face is chosen again by its own major axis and
the receiver's depth *in that face* is compared there, so a kernel that crosses a seam
does in the next face what it does within one (no lit/shadow discontinuity at seams).

Depth formats (`depth_format`): the stored light depth is quantized — float32 as is,
unorm_n to round(z·(2ⁿ − 1))/(2ⁿ − 1). (The rasterizer computes depth in float64 and
stores float32; unorm24 is quantized from that float32, like hardware converting its
internal depth.) By default the receiver's depth is compared unrounded, as GL does (D_ref
is only clamped, GL 4.6 §8.23.1): a stored depth rounded down by up to half a step then
shows as extra acne at a just-sufficient bias. `quantize_receiver=true` rounds both
sides; that is monotone and equal codes compare lit, so with bias 0 unorm_n can then only
show *less* acne than float32.

Reuse for sweeps: `render_depth` returns an immutable `ShadowMap` that depends only on
(light, resolution, slope_bias, depth_format, cull) and, for directional lights, the
receivers; `lookup` takes the bias parameters. `sweep` renders the camera pass and each
depth map once and looks up many parameter sets.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from scenes.model import DirectionalLight, PointLight, RectLight, Scene, SphereLight, SpotLight

from .. import transforms
from ..frame import Frame, PassLog
from ..framebuffer import Framebuffer
from ..geometry import SceneGeometry
from ..passes import Surface, View, assemble, background, camera_pass, lit, prepare, surface
from ..pipeline import draw
from ..state import Cull, PipelineState, PolygonOffset
from . import Param, Technique, TechniqueError

#: depth_format → mantissa/integer bits (0: float32, stored as is).
DEPTH_FORMATS = {"float32": 0, "unorm24": 24, "unorm16": 16}

#: Texels of padding around the directional fit (PCF radius and normal offset).
ORTHO_PAD_TEXELS = 8

#: Spot cones wider than this (half-angle, degrees) are shadowed with a cube map.
SPOT_MAX_HALF_ANGLE = 60.0

#: OpenGL cube-face table (GL 4.6 §8.13, "Selection of cube map images"), faces +X, −X, +Y, −Y, +Z, −Z:
#: sc = FACE_SC·r, tc = FACE_TC·r, ma = FACE_MA·r (= |major component|),
#: s = (sc/|ma| + 1)/2, t = (tc/|ma| + 1)/2. (6, 3) float64 each.
FACE_SC = np.array([[0, 0, -1], [0, 0, 1], [1, 0, 0], [1, 0, 0], [1, 0, 0], [-1, 0, 0]], np.float64)
FACE_TC = np.array([[0, -1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [0, -1, 0], [0, -1, 0]], np.float64)
FACE_MA = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float64)

#: 16-sample Poisson disc (the point set of opengl-tutorial.org, tutorial 16, which lies in
#: [−1, 1]², radius up to 1.23), moved so its centroid is 0: the set as published is off
#: centre by (−0.006, −0.020), which would shift every filtered shadow edge.
_POISSON_16_PUBLISHED = np.array([
    [-0.94201624, -0.39906216], [0.94558609, -0.76890725], [-0.094184101, -0.92938870],
    [0.34495938, 0.29387760], [-0.91588581, 0.45771432], [-0.81544232, -0.87912464],
    [-0.38277543, 0.27676845], [0.97484398, 0.75648379], [0.44323325, -0.97511554],
    [0.53742981, -0.47373420], [-0.26496911, -0.41893023], [0.79197514, 0.19090188],
    [-0.24188840, 0.99706507], [-0.81409955, 0.91437590], [0.19984126, 0.78641367],
    [0.14383161, -0.14100790],
], np.float64)
POISSON_16 = _POISSON_16_PUBLISHED - _POISSON_16_PUBLISHED.mean(axis=0)
POISSON_16.flags.writeable = False

KIND_PERSPECTIVE, KIND_ORTHO, KIND_CUBE = 0, 1, 2
_KIND_NAMES = {KIND_PERSPECTIVE: "perspective", KIND_ORTHO: "ortho", KIND_CUBE: "cube"}


@dataclass(frozen=True, eq=False)
class ShadowMap:
    """The depth of one light's shadow casters, as the lookup reads it.

    light:      index of the scene light.
    kind:       KIND_PERSPECTIVE (spot), KIND_ORTHO (directional) or KIND_CUBE (point,
                area lights at their centre, wide spots).
    depth:      (F, R, R) float32 read-only window depth in [0, 1], quantized to
                `depth_format`, row 0 at the top (F = 1, or 6 cube faces in FACE_* order);
                1 where nothing was drawn.
    view_proj:  (F, 4, 4) float64 read-only clip-from-world matrix of each face.
    origin:     (3,) float64 light position (the ortho frustum's: unused).
    texel_scale: world size of one texel: ortho — constant (max of x, y); perspective and
                cube — per unit eye depth.
    fit:        how the frustum was chosen (for the pass reason).
    """

    light: int
    kind: int
    depth: np.ndarray
    view_proj: np.ndarray
    origin: np.ndarray
    texel_scale: float
    resolution: int
    depth_format: str
    slope_bias: float
    cull: str
    fit: str


# ----------------------------------------------------------------------------- frusta


def _unit(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def _up_for(direction: np.ndarray) -> np.ndarray:
    """An up vector not parallel to `direction`."""
    return np.array([1.0, 0.0, 0.0]) if abs(direction[1]) > 0.99 else np.array([0.0, 1.0, 0.0])


def point_triangle_distance(p: np.ndarray, tri_pos: np.ndarray) -> np.ndarray:
    """(M,) float64 Euclidean distance from point p (3,) to triangles tri_pos (M, 3, 3)."""
    a, b, c = tri_pos[:, 0], tri_pos[:, 1], tri_pos[:, 2]
    n = np.cross(b - a, c - a)
    nn = np.einsum("mc,mc->m", n, n)
    safe = np.where(nn > 0, nn, 1.0)
    # Projection onto the plane and its barycentrics (inside: the plane distance).
    t = np.einsum("mc,mc->m", p - a, n) / safe
    q = p - t[:, None] * n
    w0 = np.einsum("mc,mc->m", np.cross(c - b, q - b), n) / safe
    w1 = np.einsum("mc,mc->m", np.cross(a - c, q - c), n) / safe
    w2 = 1.0 - w0 - w1
    inside = (nn > 0) & (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
    plane = np.abs(t) * np.sqrt(nn)

    def segment(u, v):
        d = v - u
        dd = np.einsum("mc,mc->m", d, d)
        s = np.clip(np.einsum("mc,mc->m", p - u, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        return np.linalg.norm(p - (u + s[:, None] * d), axis=1)

    edges = np.minimum(np.minimum(segment(a, b), segment(b, c)), segment(c, a))
    return np.where(inside, plane, edges)


def _forced(near: float, far: float, light_near: float, light_far: float) -> tuple[float, float]:
    """The fitted (near, far) with the planes the caller forced (> 0) put in."""
    near = light_near if light_near > 0.0 else near
    far = light_far if light_far > 0.0 else far
    if not far > near:
        raise TechniqueError(f"light frustum: far ({far:g}) must be beyond near ({near:g})")
    return near, far


def _near_far(origin: np.ndarray, tri_pos: np.ndarray, corner_cos: float) -> tuple[float, float]:
    """Near and far planes of a perspective frustum at `origin` that clip no geometry:
    eye depth ≥ distance·cos(angle off the axis) ≥ distance·corner_cos."""
    if len(tri_pos) == 0:
        return 0.1, 10.0
    far = 1.01 * float(np.linalg.norm(tri_pos.reshape(-1, 3) - origin, axis=1).max()) + 1e-6
    dmin = float(point_triangle_distance(origin, tri_pos).min())
    near = max(0.9 * dmin * corner_cos, far * 1e-5)
    return near, max(far, near * 2.0)


def cube_views(origin) -> np.ndarray:
    """(6, 4, 4) view matrices of the cube faces +X, −X, +Y, −Y, +Z, −Z: eye x = sc,
    eye y = tc, eye −z = ma, so a 90° perspective maps the face to s, t of the GL table
    (NDC x = 2s − 1, y = 2t − 1)."""
    o = np.asarray(origin, np.float64)
    views = np.zeros((6, 4, 4))
    for f in range(6):
        rot = np.stack([FACE_SC[f], FACE_TC[f], -FACE_MA[f]])
        views[f, :3, :3] = rot
        views[f, :3, 3] = -rot @ o
        views[f, 3, 3] = 1.0
    return views


def _light_triangles(geo: SceneGeometry, light_index: int) -> np.ndarray:
    """(M, 3) triangles drawn into light l's map: everything but its own emitter."""
    return geo.triangles[geo.tri_object != geo.n_objects + light_index]


@nb.njit(cache=True)
def _light_bounds(points, rot):
    """(2, 3) min and max of rot @ p over points (N, 3) float64 (a numba loop, not
    numpy's matmul, whose BLAS threads would keep spinning against the rasterizer's)."""
    out = np.empty((2, 3))
    out[0, :] = np.inf
    out[1, :] = -np.inf
    for i in range(points.shape[0]):
        for r in range(3):
            v = rot[r, 0] * points[i, 0] + rot[r, 1] * points[i, 1] + rot[r, 2] * points[i, 2]
            out[0, r] = min(out[0, r], v)
            out[1, r] = max(out[1, r], v)
    return out


def _ortho_fit(geo: SceneGeometry, tris: np.ndarray, direction: np.ndarray, receivers: np.ndarray | None,
               resolution: int):
    """View and ortho projection of a directional light fitted to the receivers (K, 3)
    and the casters in front of them; returns view, proj, texel size, description."""
    view = transforms.look_at((0.0, 0.0, 0.0), direction, _up_for(direction))
    rot = view[:3, :3]
    tri_pos = geo.positions[tris]  # (M, 3, 3)
    all_ls = np.einsum("rc,mvc->mvr", rot, tri_pos)  # (M, 3 vertices, 3) light space
    if receivers is None or len(receivers) == 0:
        pts = all_ls.reshape(-1, 3)
        source = "all scene geometry (no receivers given)"
        bounds = np.stack([pts.min(axis=0), pts.max(axis=0)]) if len(pts) else np.zeros((2, 3))
    else:
        source = f"{len(receivers)} camera-visible points"
        bounds = _light_bounds(np.ascontiguousarray(receivers, np.float64), np.ascontiguousarray(rot))
    lo, hi = bounds
    scale = 1.0 + float(np.abs(bounds).max())
    ext = np.maximum(hi[:2] - lo[:2], 1e-6 * scale)
    pad = ext * ORTHO_PAD_TEXELS / max(resolution - 2 * ORTHO_PAD_TEXELS, 1)
    x0, y0 = lo[:2] - pad
    x1, y1 = hi[:2] + pad
    # Light-space distance along the light's travel direction: −z_eye.
    recv_far = float(-lo[2])
    near = float(-hi[2])
    n_casters = 0
    if len(all_ls):
        tlo, thi = all_ls.min(axis=1), all_ls.max(axis=1)
        overlap = (thi[:, 0] >= x0) & (tlo[:, 0] <= x1) & (thi[:, 1] >= y0) & (tlo[:, 1] <= y1)
        overlap &= -thi[:, 2] <= recv_far  # some part no farther than the farthest receiver
        n_casters = int(overlap.sum())
        if n_casters:
            near = min(near, float((-thi[overlap, 2]).min()))
    margin = 0.01 * (recv_far - near) + 1e-4 * scale
    near, far = near - margin, recv_far + margin
    proj = transforms.ortho(x0, x1, y0, y1, near, far)
    texel = max(x1 - x0, y1 - y0) / resolution
    fit = (f"ortho fitted to {source} (+{ORTHO_PAD_TEXELS} texels): x [{x0:.3g}, {x1:.3g}], "
           f"y [{y0:.3g}, {y1:.3g}], depth [{near:.3g}, {far:.3g}] along the light, "
           f"near plane at the nearest of the {n_casters} triangles over that rectangle; texel {(x1 - x0) / resolution:.3g}×{(y1 - y0) / resolution:.3g}")
    return view, proj, texel, fit


def quantize(z: np.ndarray, depth_format: str) -> np.ndarray:
    """Window depth → float32 values representable in `depth_format`."""
    bits = DEPTH_FORMATS[depth_format]
    z = np.asarray(z, np.float64)
    if bits == 0:
        return z.astype(np.float32)
    scale = float(2**bits - 1)
    return (np.rint(np.clip(z, 0.0, 1.0) * scale) / scale).astype(np.float32)


def render_depth(geo: SceneGeometry, scene: Scene, light_index: int, resolution: int = 1024,
                 slope_bias: float = 0.0, depth_format: str = "float32", cull: str = "none",
                 receivers: np.ndarray | None = None, light_near: float = 0.0,
                 light_far: float = 0.0) -> ShadowMap:
    """The light-depth pass of scene light `light_index`: a depth-only draw per face.

    geo: the scene's geometry (`passes.prepare(...).geo`); receivers: (K, 3) world
    positions the map must cover (directional lights; the camera's fragments);
    light_near, light_far: > 0 force that plane of a perspective / cube frustum.
    """
    if depth_format not in DEPTH_FORMATS:
        raise TechniqueError(f"unknown depth_format '{depth_format}' (known: {', '.join(DEPTH_FORMATS)})")
    if cull not in ("none", "front"):
        raise TechniqueError(f"unknown cull '{cull}' (known: none, front)")
    light = scene.lights[light_index]
    tris = _light_triangles(geo, light_index)
    tri_pos = geo.positions[tris]
    r = int(resolution)
    if isinstance(light, DirectionalLight):
        kind = KIND_ORTHO
        direction = _unit(light.direction)
        view, proj, texel, fit = _ortho_fit(geo, tris, direction, receivers, r)
        vps = (proj @ view)[None]
        origin = np.zeros(3)
    elif isinstance(light, SpotLight) and light.cutoff_angle <= SPOT_MAX_HALF_ANGLE:
        kind = KIND_PERSPECTIVE
        origin = np.asarray(light.position, np.float64)
        axis = _unit(light.direction)
        half = math.radians(light.cutoff_angle)
        near, far = _near_far(origin, tri_pos, 1.0 / math.sqrt(1.0 + 2.0 * math.tan(half) ** 2))
        near, far = _forced(near, far, light_near, light_far)
        view = transforms.look_at(origin, origin + axis, _up_for(axis))
        proj = transforms.perspective(2.0 * light.cutoff_angle, 1.0, near, far)
        vps = (proj @ view)[None]
        texel = 2.0 * math.tan(half) / r
        fit = (f"spot: perspective, fov {2 * light.cutoff_angle:g}° (2·cutoff), near {near:.3g}, far {far:.3g}")
    else:
        kind = KIND_CUBE
        origin = np.asarray(light.position, np.float64)
        near, far = _near_far(origin, tri_pos, 1.0 / math.sqrt(3.0))
        near, far = _forced(near, far, light_near, light_far)
        proj = transforms.perspective(90.0, 1.0, near, far)
        vps = np.einsum("ij,fjk->fik", proj, cube_views(origin))
        texel = 2.0 / r
        what = {PointLight: "point", SpotLight: f"spot wider than {SPOT_MAX_HALF_ANGLE:g}°",
                RectLight: "rect area light treated as a point at its centre",
                SphereLight: "sphere area light treated as a point at its centre"}[type(light)]
        fit = f"{what}: cube map, 6 faces of 90° (GL face table), near {near:.3g}, far {far:.3g}"
        if isinstance(light, (RectLight, SphereLight)):
            fit += ", its own emitter not drawn"
    state = PipelineState(
        color_mask=(False, False, False, False),
        cull=Cull.FRONT if cull == "front" else Cull.NONE,
        offset=PolygonOffset(factor=float(slope_bias), units=0.0),
    )
    depth = np.empty((len(vps), r, r), np.float32)
    for f, vp in enumerate(vps):
        fb = Framebuffer.create(r, r)
        draw(fb, geo.positions, tris, vp, state)
        depth[f] = fb.depth if depth_format == "float32" else quantize(fb.depth, depth_format)
    depth.flags.writeable = False
    vps = np.ascontiguousarray(vps)
    vps.flags.writeable = False
    origin = np.array(origin, np.float64)
    origin.flags.writeable = False
    fit += f"; {r}² {depth_format}, slope_bias {slope_bias:g} (polygon offset), cull {cull}"
    return ShadowMap(light_index, kind, depth, vps, origin, float(texel), r, depth_format,
                     float(slope_bias), cull, fit)


# ----------------------------------------------------------------------------- lookup


@nb.njit(cache=True, inline="always")
def _q(z, scale):
    """Clamp to [0, 1] and quantize (scale = 2ⁿ − 1, or 0 for float32); float64 result."""
    z = min(max(z, 0.0), 1.0)
    if scale > 0.0:
        return np.float64(np.float32(np.rint(z * scale) / scale))
    return np.float64(np.float32(z))


@nb.njit(cache=True, inline="always")
def _cube_face(vx, vy, vz):
    """Face (0..5 = +X, −X, +Y, −Y, +Z, −Z) of direction v by its major axis (ties go
    to x, then y)."""
    ax, ay, az = abs(vx), abs(vy), abs(vz)
    if ax >= ay and ax >= az:
        return 0 if vx >= 0.0 else 1
    if ay >= az:
        return 2 if vy >= 0.0 else 3
    return 4 if vz >= 0.0 else 5


@nb.njit(cache=True, inline="always")
def _cube_sample(wx, wy, wz, px, py, pz, depth, vp, sc_t, tc_t, ma_t, scale, r):
    """(receiver depth, stored depth) of one cube-map sample: the texel is the one
    direction w (from the light) falls in, in the face of w's major axis; the receiver
    depth is that of the receiver point p in that same face. (0, 1) — lit — where p is
    not in front of that face's light plane."""
    f = _cube_face(wx, wy, wz)
    ma = ma_t[f, 0] * wx + ma_t[f, 1] * wy + ma_t[f, 2] * wz
    s = 0.5 * ((sc_t[f, 0] * wx + sc_t[f, 1] * wy + sc_t[f, 2] * wz) / ma + 1.0)
    t = 0.5 * ((tc_t[f, 0] * wx + tc_t[f, 1] * wy + tc_t[f, 2] * wz) / ma + 1.0)
    # Texel (column s·R, row (1 − t)·R: window row 0 is the top, t = 1).
    col = min(max(int(math.floor(s * r)), 0), r - 1)
    row = min(max(int(math.floor((1.0 - t) * r)), 0), r - 1)
    cz = vp[f, 2, 0] * px + vp[f, 2, 1] * py + vp[f, 2, 2] * pz + vp[f, 2, 3]
    cw = vp[f, 3, 0] * px + vp[f, 3, 1] * py + vp[f, 3, 2] * pz + vp[f, 3, 3]
    if not cw > 0.0:
        return 0.0, 1.0
    return _q((cz / cw + 1.0) * 0.5, scale), np.float64(depth[f, np.uint64(row), np.uint64(col)])


@nb.njit(cache=True, parallel=True)
def _lookup(pos, nrm, kind, vp, depth, origin, texel_scale, biases, normal_offset, offsets, scale,
            sc_t, tc_t, ma_t, out):
    """Shadow factors of each fragment for each bias.

    pos (K, 3) float64 world positions; nrm (K, 3) float64 unit geometric normals facing
    the light (zero: no normal offset); vp (F, 4, 4); depth (F, R, R) float32; origin
    (3,) light position; biases (B,) float64; offsets (S, 2) float64 PCF sample offsets
    in texels (column, row); out (K, B) float32 ← mean over the S samples of
    [z_receiver − bias ≤ z_stored]. Projection and fetch are shared by the biases."""
    r = depth.shape[1]
    n_s = offsets.shape[0]
    n_b = biases.shape[0]
    inv_s = 1.0 / n_s
    ox, oy, oz = origin[0], origin[1], origin[2]
    for k in nb.prange(pos.shape[0]):
        ku = np.uint64(k)
        for b in range(n_b):
            out[ku, b] = 0.0
        px, py, pz = pos[ku, 0], pos[ku, 1], pos[ku, 2]
        # World size of one texel at p, then the normal offset.
        if kind == KIND_CUBE:
            texel = texel_scale * max(abs(px - ox), max(abs(py - oy), abs(pz - oz)))
        elif kind == KIND_PERSPECTIVE:
            texel = texel_scale * (vp[0, 3, 0] * px + vp[0, 3, 1] * py + vp[0, 3, 2] * pz + vp[0, 3, 3])
        else:
            texel = texel_scale
        d = normal_offset * texel
        px += d * nrm[ku, 0]
        py += d * nrm[ku, 1]
        pz += d * nrm[ku, 2]
        if kind == KIND_CUBE:
            vx, vy, vz = px - ox, py - oy, pz - oz
            f = _cube_face(vx, vy, vz)
            ma = ma_t[f, 0] * vx + ma_t[f, 1] * vy + ma_t[f, 2] * vz
            if not ma > 0.0:
                for b in range(n_b):
                    out[ku, b] = 1.0
                continue
            sc = sc_t[f, 0] * vx + sc_t[f, 1] * vy + sc_t[f, 2] * vz
            tc = tc_t[f, 0] * vx + tc_t[f, 1] * vy + tc_t[f, 2] * vz
            step = 2.0 * ma / r  # one texel along sc / tc at this point
            for i in range(n_s):
                # The sample's direction: p's, moved in this face by the offset (column
                # +1 → s + 1/R, row +1 → t − 1/R). Its major axis picks its face, and
                # there it is compared with p's own depth in that face — within a face
                # exactly the usual PCF; across a seam the usual PCF of the next face,
                # whose polygon offset matches its own depth slopes (no seam).
                a = sc + offsets[i, 0] * step
                c = tc - offsets[i, 1] * step
                wx = ma_t[f, 0] * ma + sc_t[f, 0] * a + tc_t[f, 0] * c
                wy = ma_t[f, 1] * ma + sc_t[f, 1] * a + tc_t[f, 1] * c
                wz = ma_t[f, 2] * ma + sc_t[f, 2] * a + tc_t[f, 2] * c
                zr, zs = _cube_sample(wx, wy, wz, px, py, pz, depth, vp, sc_t, tc_t, ma_t, scale, r)
                for b in range(n_b):
                    if zr - biases[b] <= zs:
                        out[ku, b] += 1.0
        else:
            cx = vp[0, 0, 0] * px + vp[0, 0, 1] * py + vp[0, 0, 2] * pz + vp[0, 0, 3]
            cy = vp[0, 1, 0] * px + vp[0, 1, 1] * py + vp[0, 1, 2] * pz + vp[0, 1, 3]
            cz = vp[0, 2, 0] * px + vp[0, 2, 1] * py + vp[0, 2, 2] * pz + vp[0, 2, 3]
            cw = vp[0, 3, 0] * px + vp[0, 3, 1] * py + vp[0, 3, 2] * pz + vp[0, 3, 3]
            if not cw > 0.0:
                for b in range(n_b):
                    out[ku, b] = 1.0  # behind a spot light: outside its cone
                continue
            # Window coordinates exactly as the rasterizer's viewport maps them.
            xw = (cx / cw + 1.0) * 0.5 * r
            yw = (1.0 - cy / cw) * 0.5 * r
            zr = _q((cz / cw + 1.0) * 0.5, scale)
            for i in range(n_s):
                col = int(math.floor(xw + offsets[i, 0]))
                row = int(math.floor(yw + offsets[i, 1]))
                if col < 0 or col >= r or row < 0 or row >= r:
                    zs = 1.0  # border: depth 1 (CLAMP_TO_BORDER)
                else:
                    zs = np.float64(depth[0, np.uint64(row), np.uint64(col)])
                for b in range(n_b):
                    if zr - biases[b] <= zs:
                        out[ku, b] += 1.0
        for b in range(n_b):
            out[ku, b] = np.float32(out[ku, b] * inv_s)


def pcf_offsets(pcf: int, poisson: bool = False) -> np.ndarray:
    """(S, 2) float64 sample offsets in texels: the pcf×pcf grid of integer offsets, or
    the 16 Poisson-disc samples (centroid 0) scaled by pcf/2 (pcf = 1: the one centre
    sample). Both are centred: their mean is 0."""
    if pcf < 1 or pcf % 2 == 0:
        raise TechniqueError(f"parameter 'pcf': must be odd and ≥ 1, got {pcf}")
    if pcf == 1:
        return np.zeros((1, 2))
    if poisson:
        return POISSON_16 * (pcf / 2.0)
    h = pcf // 2
    g = np.arange(-h, h + 1, dtype=np.float64)
    return np.stack(np.meshgrid(g, g, indexing="xy"), axis=-1).reshape(-1, 2)


def lookup(sm: ShadowMap, position: np.ndarray, normal: np.ndarray | None = None, bias=0.0,
           normal_offset: float = 0.0, pcf: int = 1, pcf_poisson: bool = False,
           quantize_receiver: bool = False) -> np.ndarray:
    """Shadow factors (1 = lit) of world points `position` (K, 3): (K,) float32 for a
    scalar `bias`, (B, K) float32 for a 1-D array of B biases (one pass: the projection
    and texel fetches are shared, only the compares repeat).

    normal: (K, 3) unit geometric normals, used (flipped towards the light) for the
    normal offset; bias in window-depth units; normal_offset in texels; pcf odd ≥ 1;
    quantize_receiver: round the receiver's depth to the map's format too (else it stays
    float32, as GL's D_ref does)."""
    pos = np.ascontiguousarray(position, np.float64).reshape(-1, 3)
    biases = np.atleast_1d(np.asarray(bias, np.float64))
    if biases.ndim != 1 or not np.all(np.isfinite(biases)):
        raise TechniqueError("bias must be a finite number or a 1-D array of them")
    if normal is None or normal_offset == 0.0:
        nrm = np.zeros_like(pos)
        normal_offset = 0.0
    else:
        nrm = np.asarray(normal, np.float64).reshape(-1, 3)
        if sm.kind == KIND_ORTHO:
            # The ortho view looks along the light's travel direction f: clip z =
            # 2/(far − near)·f·p + c, so towards the light is −(row 2 of view_proj).
            to_light = np.broadcast_to(-sm.view_proj[0, 2, :3], pos.shape)
        else:
            to_light = sm.origin - pos
        side = np.sign(np.einsum("kc,kc->k", nrm, to_light))
        nrm = np.ascontiguousarray(nrm * np.where(side == 0, 1.0, side)[:, None])
    bits = DEPTH_FORMATS[sm.depth_format]
    scale = float(2**bits - 1) if bits and quantize_receiver else 0.0
    out = np.empty((len(pos), len(biases)), np.float32)
    if len(pos):
        _lookup(pos, nrm, sm.kind, sm.view_proj, sm.depth, sm.origin, sm.texel_scale, biases,
                float(normal_offset), pcf_offsets(pcf, pcf_poisson), scale, FACE_SC, FACE_TC, FACE_MA, out)
    if np.ndim(bias) == 0:
        return out[:, 0].copy()
    return np.ascontiguousarray(out.T)


# ----------------------------------------------------------------------------- technique

DEPTH_KEYS = ("resolution", "slope_bias", "depth_format", "cull", "light_near", "light_far")
LOOKUP_KEYS = ("bias", "normal_offset", "pcf", "pcf_poisson", "quantize_receiver")


def _geometric_normals(v: View, s: Surface) -> np.ndarray:
    return np.ascontiguousarray(v.geo.face_normals[s.frags.tri], np.float64)


def _depth_maps(v: View, s: Surface, params: dict, log: PassLog) -> list[ShadowMap]:
    maps = []
    for index, light in enumerate(v.scene.lights):
        with log.run("shadow_depth"):
            sm = render_depth(v.geo, v.scene, index, params["resolution"], params["slope_bias"],
                              params["depth_format"], params["cull"], receivers=s.position,
                              light_near=params["light_near"], light_far=params["light_far"])
        log.passes[-1]["reason"] = f"light {index} ({light.name or type(light).__name__}): {sm.fit}"
        maps.append(sm)
    return maps


def _depth_maps_memo(v: View, s: Surface, params: dict, log: PassLog) -> list[ShadowMap]:
    """_depth_maps, reused from an earlier render of the scene (v.memo) when every input
    of the light's depth pass (DEPTH_KEYS, the camera's receivers) is the same: a sweep
    over lookup parameters (bias, normal_offset, pcf, …) renders each depth map once."""
    if v.memo is None:
        return _depth_maps(v, s, params, log)
    key = (id(s),) + tuple(params[k] for k in DEPTH_KEYS)
    runs: list = []
    maps = v.memo.pass_result(log, "shadow_depth", key, lambda: _depth_maps(v, s, params, _Collect(runs)))
    if runs:  # ran now: replace the memo's single entry by the per-light entries
        log.passes.pop()
        log.passes.extend(runs)
    else:
        log.passes[-1]["reason"] = "; ".join(f"light {sm.light}: {sm.fit}" for sm in maps) + \
            f"; {log.passes[-1]['reason']}"
    return maps


class _Collect(PassLog):
    """A PassLog whose entries are collected into `runs` (timings are the caller's)."""

    def __init__(self, runs: list):
        super().__init__()
        self.passes = runs


def _kernel_text(params: dict) -> str:
    if params["pcf"] == 1:
        return "one compare"
    if params["pcf_poisson"]:
        return f"16-sample Poisson PCF, radius {params['pcf'] / 2:g} texels"
    return f"{params['pcf']}×{params['pcf']} PCF"


def _lookup_reason(sm: ShadowMap, params: dict, bias_text: str) -> str:
    return (f"light {sm.light}: {_KIND_NAMES[sm.kind]} map, {_kernel_text(params)}, bias {bias_text}, "
            f"normal_offset {params['normal_offset']:g} texels"
            + ("" if params["quantize_receiver"] or params["depth_format"] == "float32"
               else ", receiver depth not quantized"))


def _lookups(maps: list[ShadowMap], s: Surface, nrm: np.ndarray, params: dict, log: PassLog) -> np.ndarray:
    """(K, L) float32 shadow factors of one parameter set."""
    shadow = np.ones((len(s.frags), len(maps)), np.float32)
    for sm in maps:
        with log.run("shadow_lookup"):
            shadow[:, sm.light] = lookup(sm, s.position, nrm, params["bias"], params["normal_offset"],
                                         params["pcf"], params["pcf_poisson"], params["quantize_receiver"])
        log.passes[-1]["reason"] = _lookup_reason(sm, params, f"{params['bias']:g}")
    return shadow


def _check(params: dict) -> None:
    if params["pcf"] % 2 == 0:
        raise TechniqueError(f"parameter 'pcf': must be odd, got {params['pcf']}")


def render(scene, params: dict, shading: str, memo=None) -> Frame:
    _check(params)
    log = PassLog()
    v = prepare(scene, log, params["area_samples"], memo)
    fb, vis = camera_pass(v, log)
    s = surface(v, vis, shading, log)  # ambient + emission and unshadowed direct light
    maps = _depth_maps_memo(v, s, params, log)  # find the shadowed pixels: light depth ...
    shadow = _lookups(maps, s, _geometric_normals(v, s), params, log)  # ... and the lookup
    if not maps:
        log.skip("shadow_depth", "scene has no lights")
    bg = background(v, log)
    # ambient + emission everywhere, diffuse + specular where lit
    return assemble(v, s, lit(s, shadow), bg, fb.depth, shadow, TECHNIQUE.name, params, shading, log)


@dataclass(frozen=True, eq=False)
class Sweep:
    """Many parameter sets over one camera pass.

    params[i]: the resolved parameter set i; shadows[i]: its (K, L) float32 shadow
    factors per camera fragment and light; logs[i]: its passes (shared and reused work
    marked "reused"); maps: depth-pass key → [ShadowMap per light]. `frame(i)` assembles
    set i's Frame on demand (the assembly is not part of the sweep's cost)."""

    view: View
    surface: Surface
    depth: np.ndarray
    background: np.ndarray
    shading: str
    params: tuple
    shadows: tuple
    logs: tuple
    maps: dict

    def frame(self, i: int) -> Frame:
        s = self.surface
        return assemble(self.view, s, lit(s, self.shadows[i]), self.background, self.depth, self.shadows[i],
                        TECHNIQUE.name, self.params[i], self.shading, self.logs[i])


def sweep(scene: Scene, variations, shading: str = "phong", base: dict | None = None, memo=None) -> Sweep:
    """Many parameter sets at the cost of few renders: the camera pass runs once, each
    distinct depth map (DEPTH_KEYS) once, and sets that differ only in `bias` share one
    batched lookup (`lookup` with an array of biases). variations: parameter dicts
    overlaid on `base`; area_samples must not vary (it changes the camera pass). memo: a
    PassMemo of the scene shared with earlier sweeps or renders (their camera pass and
    depth maps are reused)."""
    sets = [TECHNIQUE.resolve({**(base or {}), **dict(p)}) for p in variations]
    if not sets:
        raise TechniqueError("sweep needs at least one parameter set")
    for p in sets:
        _check(p)
    if len({p["area_samples"] for p in sets}) > 1:
        raise TechniqueError("parameter 'area_samples' cannot vary within one sweep")
    shared = PassLog()
    v = prepare(scene, shared, sets[0]["area_samples"], memo)
    fb, vis = camera_pass(v, shared)
    s = surface(v, vis, shading, shared)
    bg = background(v, shared)
    nrm = _geometric_normals(v, s)
    logs = []
    for i in range(len(sets)):
        log = PassLog()
        for entry in shared.passes:
            if entry["status"] == "ran" and i > 0:
                log.reuse(entry["name"], "shared by every parameter set of the sweep")
            else:
                log.passes.append(dict(entry))
        if i == 0:
            log.time_s.update(shared.time_s)
        logs.append(log)
    # Depth maps: one per distinct depth key, rendered by the first set that needs it.
    maps: dict = {}
    for i, p in enumerate(sets):
        key = tuple(p[k] for k in DEPTH_KEYS)
        if key in maps:
            for sm in maps[key]:
                logs[i].reuse("shadow_depth", f"light {sm.light}: depth map of an earlier set ({sm.fit})")
        else:
            maps[key] = _depth_maps_memo(v, s, p, logs[i])
    # Lookups: one batched call per group of sets that differ only in the bias.
    groups: dict = {}
    for i, p in enumerate(sets):
        groups.setdefault(tuple(p[k] for k in DEPTH_KEYS + LOOKUP_KEYS if k != "bias"), []).append(i)
    shadows = [np.ones((len(s.frags), len(scene.lights)), np.float32) for _ in sets]
    for members in groups.values():
        first = sets[members[0]]
        biases = np.array([sets[i]["bias"] for i in members], np.float64)
        for sm in maps[tuple(first[k] for k in DEPTH_KEYS)]:
            log = logs[members[0]]
            with log.run("shadow_lookup"):
                factors = lookup(sm, s.position, nrm, biases, first["normal_offset"], first["pcf"],
                                 first["pcf_poisson"], first["quantize_receiver"])
            text = f"{first['bias']:g}" if len(members) == 1 else f"{len(members)} values in one batched lookup"
            log.passes[-1]["reason"] = _lookup_reason(sm, first, text)
            for j, i in enumerate(members):
                shadows[i][:, sm.light] = factors[j]
                if j:
                    logs[i].reuse("shadow_lookup", _lookup_reason(sm, sets[i], f"{sets[i]['bias']:g}")
                                  + f" (in the batched lookup of set {members[0]})")
    return Sweep(v, s, fb.depth, bg, shading, tuple(sets), tuple(shadows), tuple(logs), maps)


TECHNIQUE = Technique(
    name="shadow_map",
    summary="Shadow mapping: light-space depth map, projective lookup, bias, PCF (cube maps for point lights)",
    render=render,
    params={
        "resolution": Param(1024, "shadow-map texels per side (per cube face)", minimum=16, maximum=8192),
        "bias": Param(0.0, "constant depth bias in window-depth units, subtracted at lookup", minimum=-1.0, maximum=1.0),
        "slope_bias": Param(0.0, "slope-scaled bias: polygon offset factor on the light's depth pass",
                            minimum=-1000.0, maximum=1000.0),
        "normal_offset": Param(0.0, "receiver moved along its geometric normal by this many shadow-map texels",
                               minimum=0.0, maximum=1000.0),
        "pcf": Param(1, "percentage-closer filter kernel size (odd; 1 = one plain compare)", minimum=1, maximum=31),
        "pcf_poisson": Param(False, "16 Poisson-disc PCF samples of radius pcf/2 texels instead of the grid"),
        "depth_format": Param("float32", "stored (and compared) depth precision", choices=tuple(DEPTH_FORMATS)),
        "quantize_receiver": Param(False, "also round the receiver's depth to depth_format (default false: "
                                   "it stays float, as GL's D_ref does)"),
        "cull": Param("none", "depth pass culling: none, or front (draw only faces looking away from the light)",
                      choices=("none", "front")),
        "light_near": Param(0.0, "force the near plane of point/spot/area light frusta (0 = fitted to the "
                            "geometry; directional maps ignore it)", minimum=0.0, maximum=1e9),
        "light_far": Param(0.0, "force the far plane of point/spot/area light frusta (0 = fitted)",
                           minimum=0.0, maximum=1e9),
        "area_samples": Param(16, "point samples per rect area light for the unshadowed shading (shadows use its centre)",
                              minimum=1, maximum=4096),
    },
)
