"""`shadow_texture`: projective shadow images (the lecture's "shadow texture").

For each light and receiver R, the occluders of R are drawn from the light into a
binary coverage image (`resolution`², 1 where an occluder covers the texel centre),
which is then projected onto R by projective texturing (Segal et al. 1992, "Fast
shadows and lighting effects using texture mapping"): per camera fragment of R, its
world position p goes through the light's view-projection, q = P_l V_l (p, 1), and the
image is looked up at the window position of q/q_w. Shadow factor = 1 − coverage.

Light frustum. Only the occluders' silhouette matters (everything outside it is lit),
so the frustum is fitted to the occluders of R, which spends the whole image on them:
  * point, spot (and area lights, as a point at their centre): a square perspective
    frustum at the light, aimed at the centre of the occluders' bounding box, with the
    half-angle of the cone that holds every occluder vertex (clamped to MAX_HALF_ANGLE;
    a pass reason says when that drops geometry);
  * directional: an orthographic box along the light direction around the occluders.
Receiver fragments outside the image, or behind a point light (q_w ≤ 0), are lit.

Filtering (`filter`): "nearest" reads the texel containing the lookup point;
"bilinear" interpolates the four nearest texel centres (GL_LINEAR, texels outside the
image count as uncovered, a border colour of 0), which gives fractional factors at
the shadow's edge.

Roles (stated inference rule). Receivers: every object whose role is not "occluder";
occluders: every object whose role is not "receiver" ("auto" is both). An occluder O
shadows receiver R when
  * O is not R — no object ever shadows itself, the lecture's stated limitation of the
    technique (the torus of `torus_self_shadow` stays lit where it shadows itself);
  * O is not wholly farther from the light than R (O's nearest vertex is nearer the
    light than R's farthest; distance from a point light, or along the direction of
    a directional one): the image has no depth, so an occluder behind R would
    otherwise darken it;
  * for a planar O (a floor, a wall), R reaches behind O's plane as seen from the
    light; a floor therefore never shadows what stands on it.
Occluders whose depth ranges overlap can still darken each other where one is
actually behind the other (a known limitation of a depth-less shadow image).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from scenes.model import DirectionalLight

from .. import transforms
from ..framebuffer import Framebuffer
from ..lights import homogeneous_position, label
from ..passes import CameraPass
from ..pipeline import draw
from ..state import Cull, DepthState, Func, PipelineState
from ..transforms import up_for
from ..compose import shadow_technique
from ..schema import SHADING_SAMPLES_DOC, Param, area_samples

MAX_HALF_ANGLE = 80.0  # degrees: widest half-angle of a point light's shadow frustum
COVER = PipelineState(depth=DepthState(False, Func.ALWAYS, False), cull=Cull.NONE)
#: transforms.up_for's limit for the light's view: world X from |axis_y| ≥ 0.9 on (the
#: largest double below 0.9, as up_for compares with >). The image's rotation about the
#: axis follows from it, so it stays what this technique has always used.
SHADOW_TEXTURE_UP_LIMIT = float(np.nextafter(0.9, 0.0))


def light_depths(points: np.ndarray, light_h: np.ndarray) -> np.ndarray:
    """(N,) distances of world points (N, 3) from a point light, or along the direction
    of travel of a directional one (light_h[3] == 0)."""
    if light_h[3] == 0.0:
        return -(points @ light_h[:3])
    return np.linalg.norm(points - light_h[:3], axis=1)


def light_frustum(points: np.ndarray, light_h: np.ndarray, resolution: int) -> tuple[np.ndarray, str]:
    """(4, 4) clip-from-world matrix of the light's view of `points` (N, 3) world
    occluder vertices, and a note ('' when every vertex is inside)."""
    margin = 1.0 + 2.0 / resolution  # one texel or so around the silhouette
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2.0
    if light_h[3] == 0.0:  # directional: orthographic box along the light
        travel = -light_h[:3] / np.linalg.norm(light_h[:3])
        radius = float(np.linalg.norm(hi - lo)) / 2.0 + 1.0
        view = transforms.look_at(centre - travel * 2.0 * radius, centre, up_for(travel, SHADOW_TEXTURE_UP_LIMIT))
        e = points @ view[:3, :3].T + view[:3, 3]
        half = float(max(np.abs(e[:, 0]).max(), np.abs(e[:, 1]).max(), 1e-6)) * margin
        near, far = float(-e[:, 2].max()), float(-e[:, 2].min())
        pad = 0.01 * (far - near) + 1e-3
        return transforms.ortho(-half, half, -half, half, near - pad, far + pad) @ view, ""
    eye = light_h[:3]
    axis = centre - eye
    if not np.linalg.norm(axis) > 1e-9 * (1.0 + np.linalg.norm(hi - lo)):
        axis = (points - eye).mean(axis=0)  # the light inside the box: the mean direction
    if not np.linalg.norm(axis) > 0.0:
        axis = np.array([0.0, -1.0, 0.0])
    axis = axis / np.linalg.norm(axis)
    d = points - eye
    dist = np.linalg.norm(d, axis=1)
    along = d @ axis
    ok = dist > 0
    cos = np.clip(along[ok] / dist[ok], -1.0, 1.0)
    half = math.degrees(math.acos(cos.min())) if cos.size else 1.0
    note = ""
    if half > MAX_HALF_ANGLE:
        note = (f"occluders span {half:.0f} degrees around the light: the frustum is clamped to "
                f"{MAX_HALF_ANGLE:.0f} degrees and drops the rest")
        half = MAX_HALF_ANGLE
    half_tan = min(math.tan(math.radians(max(half, 0.05))) * margin, math.tan(math.radians(89.0)))
    front = along[along > 0]
    near = 0.5 * float(front.min()) if front.size else 1e-3
    near = max(near, 1e-6 * float(dist.max()), 1e-9)
    far = 2.0 * float(dist.max()) + near
    view = transforms.look_at(eye, eye + axis, up_for(axis, SHADOW_TEXTURE_UP_LIMIT))
    fov = 2.0 * math.degrees(math.atan(half_tan))
    return transforms.perspective(fov, 1.0, near, far) @ view, note


@nb.njit(cache=True, parallel=True)
def _lookup(coverage, light_vp, points, bilinear, out):
    """out[k] = coverage of the (R, R) float32 image at world point k (see `lookup`)."""
    res_y, res_x = coverage.shape
    for k in nb.prange(points.shape[0]):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        qw = light_vp[3, 0] * px + light_vp[3, 1] * py + light_vp[3, 2] * pz + light_vp[3, 3]
        out[k] = 0.0
        if not qw > 0.0:
            continue  # behind the light
        qx = light_vp[0, 0] * px + light_vp[0, 1] * py + light_vp[0, 2] * pz + light_vp[0, 3]
        qy = light_vp[1, 0] * px + light_vp[1, 1] * py + light_vp[1, 2] * pz + light_vp[1, 3]
        # Window position in texels, row 0 at the top (transforms.viewport).
        x = (qx / qw + 1.0) * 0.5 * res_x
        y = (1.0 - qy / qw) * 0.5 * res_y
        if bilinear:
            fx, fy = x - 0.5, y - 0.5  # texel centres at integer + ½
            if not (fx > -1.0 and fx < res_x and fy > -1.0 and fy < res_y):
                continue
            j0, i0 = int(math.floor(fx)), int(math.floor(fy))
            tx, ty = fx - j0, fy - i0
            acc = 0.0
            for di in range(2):
                for dj in range(2):
                    i, j = i0 + di, j0 + dj
                    if 0 <= i < res_y and 0 <= j < res_x:  # outside: uncovered border
                        acc += coverage[i, j] * (tx if dj else 1.0 - tx) * (ty if di else 1.0 - ty)
            out[k] = acc
        elif x >= 0.0 and x < res_x and y >= 0.0 and y < res_y:
            out[k] = coverage[int(y), int(x)]


def lookup(coverage: np.ndarray, light_vp: np.ndarray, points: np.ndarray, bilinear: bool) -> np.ndarray:
    """(K,) float32 coverage of the shadow image (R, R) bool/float at world points
    (K, 3) float64 through the light's clip-from-world (4, 4); 0 outside the image and
    behind the light."""
    out = np.empty(len(points), np.float32)
    _lookup(np.ascontiguousarray(coverage, np.float32), np.ascontiguousarray(light_vp, np.float64),
            np.ascontiguousarray(points, np.float64), bool(bilinear), out)
    return out


def roles(scene) -> tuple[list[int], list[int]]:
    """(receivers, occluders): object indices by the rule of the module doc."""
    objs = scene.objects
    receivers = [i for i, o in enumerate(objs) if o.role != "occluder"]
    occluders = [i for i, o in enumerate(objs) if o.role != "receiver"]
    return receivers, occluders


def occluders_of(scene, receiver: int, occluders: list[int], light_h: np.ndarray) -> list[int]:
    """Occluders that may shadow `receiver` for this light (the rule of the module doc):
    not itself, not wholly farther from the light, and for a planar occluder, only if
    the receiver reaches behind its plane as seen from the light."""
    pts = scene.objects[receiver].mesh.positions
    far_r = float(light_depths(pts, light_h).max())
    size = float(np.ptp(pts, axis=0).max()) + 1.0
    out = []
    for o in occluders:
        mesh = scene.objects[o].mesh
        if o == receiver or float(light_depths(mesh.positions, light_h).min()) >= far_r:
            continue
        plane = mesh.plane()
        if plane is not None:
            towards = float(plane @ light_h)
            if towards == 0.0:
                continue  # the light in the occluder's plane: it casts no area of shadow
            side = (pts @ plane[:3] + plane[3]) * math.copysign(1.0, towards)
            if not side.min() < -1e-9 * size:
                continue  # the receiver lies wholly on the light's side of the plane
        out.append(o)
    return out


def _skip_non_receivers(c: CameraPass, receivers: list[int]) -> None:
    if not receivers:
        c.log.skip("shadow", "no receivers (every object has role 'occluder')")
    for i, o in enumerate(c.view.scene.objects):
        if i not in receivers:
            c.log.skip(f"receive:{o.name}", "role 'occluder': not shadowed")


def _shadow_image(c: CameraPass, occ: list[int], light, light_h, note: str, res: int):
    """Pass "shadow_image:…": the coverage image (res, res) bool of occluders `occ` from
    the light and its clip-from-world (4, 4)."""
    g = c.view.geo
    tris = g.object_triangles(occ)
    used = g.positions[np.unique(tris)]
    light_vp, frustum_note = light_frustum(used, light_h, res)
    image = Framebuffer.create(res, res, color=False)
    coverage = draw(image, g.positions, tris, light_vp, COVER, work=c.log.work).mask
    return (coverage, light_vp), "; ".join(x for x in (f"{res}x{res} {_kind(light)} coverage image", note,
                                                        frustum_note) if x)


def _kind(light) -> str:
    return "orthographic" if isinstance(light, DirectionalLight) else "perspective"


def shadow_factors(c: CameraPass, params: dict) -> np.ndarray:
    """The shadow provider: (K, L) float32 factors, 1 − the coverage of the receiver's
    occluders' shadow image per light."""
    scene, s, log = c.view.scene, c.surface, c.log
    res = params["resolution"]
    bilinear = params["filter"] == "bilinear"
    shadow = c.unshadowed()
    receivers, occluders = roles(scene)
    _skip_non_receivers(c, receivers)
    for li, light in enumerate(scene.lights):
        lname = label(light, li)
        light_h, note = homogeneous_position(light)
        images = {}  # occluder set → (coverage (res, res) bool, clip-from-world (4, 4))
        for r in receivers:
            obj = scene.objects[r]
            occ = occluders_of(scene, r, occluders, light_h)
            if not occ:
                log.skip(f"shadow:{lname}:{obj.name}",
                         "no occluders between the light and this receiver (an object never shadows itself)")
                continue
            key = tuple(occ)
            names = ", ".join(scene.objects[o].name for o in occ)
            if key in images:
                log.reuse(f"shadow_image:{lname}:{names}", f"same occluders as an earlier receiver ({obj.name})")
            else:
                with log.run(f"shadow_image:{lname}:{names}"):
                    images[key], reason = _shadow_image(c, occ, light, light_h, note, res)
                log.note(reason)
            with log.run(f"shadow:{lname}:{obj.name}"):
                coverage, light_vp = images[key]
                mine = np.flatnonzero(s.object == r)
                shadow[mine, li] = 1.0 - lookup(coverage, light_vp, s.position[mine], bilinear)
                log.work.add(texture_taps=len(mine))
    return shadow


TECHNIQUE = shadow_technique("shadow_texture", "Projective shadow image: occluders' coverage from the light, projected "
                             "onto receivers", shadow_factors, {
    "resolution": Param(512, "shadow image size in texels (square)", minimum=4, maximum=8192),
    "filter": Param("bilinear", "shadow image lookup", choices=("nearest", "bilinear")),
    "area_samples": area_samples(SHADING_SAMPLES_DOC),
})
