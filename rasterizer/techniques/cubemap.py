"""`cubemap`: cube environment mapping (OpenGL's GL_TEXTURE_CUBE_MAP).

A cube map stores the radiance arriving at a point from every direction on the six
faces of a cube. The lookup follows OpenGL 4.6 core, §8.13 "Cube Map Texture
Selection", table 8.19 (rasterizer.cubefaces: the major axis of R picks the face and
gives s, t). A face is stored as an image of N × N texels, texel (i, j) (row i, column
j) at s = (j + ½)/N, t = (i + ½)/N — row 0 is t = 0, GL's first row of texel data. (GL's
t grows with −ry on the side faces, so "t measured upward" as a lecture slide draws it
is 1 − t.) Faces are indexed 0..5 in the table's order.

Filtering is bilinear across face seams without cracks, by GL's seamless cube map rule
(§8.14.1 / ARB_seamless_cube_map): a bilinear tap that falls one texel outside the face
is *fetched by converting its direction back through the face table*: the tap's
texel centre, with the out-of-range coordinate clamped to just beyond the face edge, is
turned into a direction and looked up again, which lands on the neighbouring face's
edge texel at the same place along the shared edge. A corner tap (outside in both
coordinates, where three faces meet) is the mean of the three corner texels, as GL
implementations do (the spec leaves the corner texel's value to the implementation).
So both sides of a seam or corner filter the same texels with the same weights.

Sources (`source`):
- static: the scene's equirect environment resampled at the texel centres'
  directions (rasterizer.texture_sampling.sample_equirect); one cube map shared by all mirrors.
- rendered: "take six photos at the object's position": per reflective object, six
  90° square renders with the `forward` technique from the centre of the object's
  bounding box, of the scene without that object and with the environment as the
  background — nearby objects appear in the reflection. Other mirrors are drawn by
  `forward` (no second bounce), so they appear with their Phong terms only.

Reflection vectors per pixel or per vertex (rasterizer.reflect.reflection_vectors).
"""
from __future__ import annotations

import dataclasses
from typing import Optional

import numba as nb
import numpy as np

from scenes.model import Camera

from ..compose import Shadows, camera_shadows
from ..cubefaces import FACE_MA, FACE_SC, FACE_TC, direction_st, st_direction, texel_directions
from ..frame import WORK_COUNTERS
from ..cubefaces import face_st  # noqa: F401 (tests/stress use cubemap.face_st)
from ..geometry import camera_rays
from ..lights import is_area
from ..passes import CameraPass, close_frame, open_frame
from ..reflect import PER_CHOICES, mirror_fragments, reflection_vectors, with_reflection
from ..texture_sampling import sample_equirect
from ..schema import Param, Technique, area_samples

# How far beyond a face edge (in s or t units) an outside tap is re-looked-up: small
# enough to keep the along-edge coordinate on its texel, large enough to pick the
# neighbour's major axis unambiguously in float64.
_EDGE_NUDGE = 1e-7


# ----------------------------------------------------------------------------- lookup


@nb.njit(cache=True)
def _edge_texel(face, i, j, n):
    """Texel (i, j) of `face` where exactly one of i, j is −1 or n → (face, i, j) of the
    neighbour face's edge texel, found by sending the tap's position, clamped to just
    beyond the edge, through the face table."""
    s = (j + 0.5) / n
    t = (i + 0.5) / n
    if j < 0:
        s = -_EDGE_NUDGE
    elif j >= n:
        s = 1.0 + _EDGE_NUDGE
    if i < 0:
        t = -_EDGE_NUDGE
    elif i >= n:
        t = 1.0 + _EDGE_NUDGE
    x, y, z = st_direction(face, s, t)
    f2, s2, t2 = direction_st(x, y, z)
    return f2, min(max(int(t2 * n), 0), n - 1), min(max(int(s2 * n), 0), n - 1)


@nb.njit(cache=True)
def _add_tap(faces, face, i, j, n, w, out, k):
    """out[k] += w · texel (i, j) of `face`, i, j in −1..n (seamless, see module doc)."""
    if w == 0.0:
        return
    i_in = 0 <= i < n
    j_in = 0 <= j < n
    if i_in and j_in:
        for c in range(3):
            out[k, c] += w * faces[face, i, j, c]
    elif i_in or j_in:
        f2, i2, j2 = _edge_texel(face, i, j, n)
        for c in range(3):
            out[k, c] += w * faces[f2, i2, j2, c]
    else:  # a corner: the mean of the three faces' corner texels
        ic = min(max(i, 0), n - 1)
        jc = min(max(j, 0), n - 1)
        fa, ia, ja = _edge_texel(face, i, jc, n)
        fb, ib, jb = _edge_texel(face, ic, j, n)
        w3 = w / 3.0
        for c in range(3):
            out[k, c] += w3 * (faces[face, ic, jc, c] + faces[fa, ia, ja, c] + faces[fb, ib, jb, c])


@nb.njit(cache=True, parallel=True)
def _lookup(faces, dirs, out):
    n = faces.shape[1]
    for k in nb.prange(dirs.shape[0]):
        face, s, t = direction_st(dirs[k, 0], dirs[k, 1], dirs[k, 2])
        u = s * n - 0.5  # texel j's centre at u = j
        v = t * n - 0.5
        j0 = int(np.floor(u))
        i0 = int(np.floor(v))
        wu = u - j0
        wv = v - i0
        for c in range(3):
            out[k, c] = 0.0
        _add_tap(faces, face, i0, j0, n, (1.0 - wu) * (1.0 - wv), out, k)
        _add_tap(faces, face, i0, j0 + 1, n, wu * (1.0 - wv), out, k)
        _add_tap(faces, face, i0 + 1, j0, n, (1.0 - wu) * wv, out, k)
        _add_tap(faces, face, i0 + 1, j0 + 1, n, wu * wv, out, k)


def lookup(faces: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Seamless bilinear cube map lookup. faces: (6, N, N, 3) float32 (cubefaces order,
    row i at t = (i + ½)/N); directions (..., 3) any length → (..., 3) float32."""
    d = np.ascontiguousarray(np.asarray(directions, np.float64).reshape(-1, 3))
    out = np.empty((len(d), 3), np.float32)
    if len(d):
        _lookup(np.ascontiguousarray(faces, np.float32), d, out)
    return out.reshape(np.shape(directions)[:-1] + (3,))


# ----------------------------------------------------------------------------- sources


def static_faces(image: np.ndarray, resolution: int) -> np.ndarray:
    """(6, N, N, 3) float32: the equirect `image` resampled at the texel centres."""
    return sample_equirect(image, texel_directions(resolution))


def face_camera(face: int, origin, resolution: int, near: float, far: float) -> tuple[Camera, bool]:
    """The 90° square camera at `origin` that sees `face`, and whether its image must be
    mirrored left–right to become the face (GL's faces are seen from inside the cube, so
    the camera's right vector is −S on every face). Camera row i is face row i: the
    camera's up is −T."""
    f, s_axis, t_axis = FACE_MA[face], FACE_SC[face], FACE_TC[face]
    origin = np.asarray(origin, np.float64)
    up = -t_axis
    right = np.cross(f, up)  # look_at's s vector (f, up orthonormal here)
    flip = bool(np.dot(right, s_axis) < 0)
    cam = Camera(origin=tuple(origin), target=tuple(origin + f), up=tuple(up), fov_y=90.0,
                 near=near, far=far, width=resolution, height=resolution)
    return cam, flip


def rendered_faces(scene, skip_object: int, center, resolution: int, area_samples: int, shading: str,
                   work=None) -> np.ndarray:
    """(6, N, N, 3) float32: six `forward` renders from `center` of `scene` without
    object `skip_object`, environment as the background; their work counts into `work`
    (a frame.Work) when given."""
    from . import forward  # the technique registry module imports this one

    others = tuple(o for k, o in enumerate(scene.objects) if k != skip_object)
    params = forward.TECHNIQUE.resolve({"area_samples": area_samples})
    near = min(scene.camera.near, 0.01)
    # Nothing else to draw (no other object, no area-light emitter): the faces are the
    # background alone, drawn as `forward` draws it (passes.background's camera rays).
    empty = not others and not any(is_area(light) for light in scene.lights)
    out = np.zeros((6, resolution, resolution, 3), np.float32)
    for face in range(6):
        cam, flip = face_camera(face, center, resolution, near, scene.camera.far)
        if not empty:
            frame = forward.render(dataclasses.replace(scene, objects=others, camera=cam), params, shading)
            color = frame.color
            if work is not None:
                work.add(**{name: frame.work[name] for name in WORK_COUNTERS})
        elif scene.environment is not None:
            color = sample_equirect(scene.environment.image, camera_rays(cam))
            if work is not None:
                work.add(texture_taps=resolution * resolution)
        else:
            continue
        out[face] = color[:, ::-1] if flip else color
    return out


def object_center(obj) -> np.ndarray:
    """(3,) float64 centre of the object's world-space bounding box."""
    p = obj.mesh.positions
    return (p.min(axis=0) + p.max(axis=0)) / 2


# ----------------------------------------------------------------------------- technique


def reflections(c: CameraPass, params: dict, shading: str) -> tuple[np.ndarray, np.ndarray]:
    """The reflection provider: env (K, 3) float32 radiance of the cube map(s) along R
    on the mirror fragments, and their mask (K,) bool (mirror_fragments)."""
    scene, s, log, n = c.view.scene, c.surface, c.log, params["resolution"]
    mask = mirror_fragments(c.view, s)
    env = np.zeros((len(s.frags), 3), np.float32)
    visible = np.unique(s.object[mask])
    if scene.environment is None and params["source"] == "static":
        log.skip("cube_map", "scene has no environment to resample")
        log.skip("env_lookup", "no cube map")
        return env, mask
    if not len(visible):
        log.skip("cube_map", "no mirror surface faces the camera")
        log.skip("env_lookup", "no mirror surface faces the camera")
        return env, mask
    with log.run("reflect"):
        r = reflection_vectors(c.view, s, params["per"])
    if params["source"] == "static":
        with log.run("cube_map"):
            faces = static_faces(scene.environment.image, n)
            log.work.add(texture_taps=faces.shape[0] * n * n)
        with log.run("env_lookup"):
            env[mask] = lookup(faces, r[mask])
            log.work.add(texture_taps=int(mask.sum()))
        return env, mask
    for o in visible:
        if o >= len(scene.objects):
            continue  # emitters are never mirrors
        with log.run("cube_map"):
            faces = rendered_faces(scene, int(o), object_center(scene.objects[o]), n, params["area_samples"], shading,
                                   log.work)
        with log.run("env_lookup"):
            sel = mask & (s.object == o)
            env[sel] = lookup(faces, r[sel])
            log.work.add(texture_taps=int(sel.sum()))
    return env, mask


def render(scene, params: dict, shading: str, memo=None, shadows: Optional[Shadows] = None):
    c = open_frame(scene, shading, params["area_samples"], memo, None if shadows is None else shadows.adapt)
    shadow, depth = camera_shadows(c, shadows, "cubemap draws no shadows (lights reach every surface that faces them)")
    radiance, reflected = with_reflection(c, shadow, *reflections(c, params, shading))
    return close_frame(c, TECHNIQUE.name, params, shading, shadow, radiance, reflected=reflected, depth=depth)


TECHNIQUE = Technique("cubemap", "cube environment map (OpenGL face table, seamless bilinear), static or rendered at "
                      "the object", render, {
    "resolution": Param(256, "texels per cube face edge", minimum=1, maximum=4096),
    "per": Param("pixel", "reflection vector per pixel or per vertex (interpolated)", choices=PER_CHOICES),
    "source": Param("static", "static: resample the environment; rendered: six 90° forward renders "
                    "from each mirror's centre without it", choices=("static", "rendered")),
    "area_samples": area_samples(),
}, reflection=render)
