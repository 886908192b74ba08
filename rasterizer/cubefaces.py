"""OpenGL's cube-map face table and face selection, shared by the cube environment map
(techniques/cubemap.py) and the cube shadow maps (rasterizer.shadowmaps).

OpenGL 4.6 core, §8.13 "Cube Map Texture Selection", table 8.19: the major axis of the
direction R = (rx, ry, rz) picks the face and gives (sc, tc, ma), and

    s = (sc/|ma| + 1)/2,   t = (tc/|ma| + 1)/2

    face  major   sc    tc    ma
    +X    +rx    −rz   −ry    rx
    −X    −rx    +rz   −ry    rx
    +Y    +ry    +rx   +rz    ry
    −Y    −ry    +rx   −rz    ry
    +Z    +rz    +rx   −ry    rz
    −Z    −rz    −rx   −ry    rz

Faces are indexed 0..5 in the table's order (FACE_NAMES). The table is stored as three
(6, 3) rows per face: sc = FACE_SC[f]·R, tc = FACE_TC[f]·R, ma = FACE_MA[f]·R (= |major
component|); read backwards, the point of face f at (sc, tc) on the ma = 1 cube is
FACE_MA[f] + sc·FACE_SC[f] + tc·FACE_TC[f]. Ties between axes go to X, then Y (the
spec leaves them to the implementation).
"""
from __future__ import annotations

import numba as nb
import numpy as np

from . import transforms

FACE_NAMES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")


def _table(rows) -> np.ndarray:
    t = np.array(rows, np.float64)
    t.flags.writeable = False
    return t


#: (6, 3) float64 read-only: per face the direction of its centre (the major axis), and
#: the world axes along which sc and tc grow (table 8.19, see the module doc).
FACE_MA = _table([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
FACE_SC = _table([[0, 0, -1], [0, 0, 1], [1, 0, 0], [1, 0, 0], [1, 0, 0], [-1, 0, 0]])
FACE_TC = _table([[0, -1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [0, -1, 0], [0, -1, 0]])

#: The face a zero-length (or NaN) direction falls in; its s, t are the face centre.
ZERO_FACE = 4


# ----------------------------------------------------------------------------- kernels


@nb.njit(cache=True, inline="always")
def major_face(x, y, z):
    """Face (0..5) of direction (x, y, z) by its major axis; ties go to X, then Y; the
    zero vector (and NaN) to ZERO_FACE."""
    ax, ay, az = abs(x), abs(y), abs(z)
    if ax >= ay and ax >= az and ax > 0.0:
        return 0 if x > 0.0 else 1
    if ay >= az and ay > 0.0:
        return 2 if y > 0.0 else 3
    if az > 0.0:
        return 4 if z > 0.0 else 5
    return ZERO_FACE


@nb.njit(cache=True, inline="always")
def face_axes(face, x, y, z):
    """(ma, sc, tc) of direction (x, y, z) in `face`: the face's table rows dotted with
    it (ma > 0 in the face of the major axis, any length)."""
    ma = FACE_MA[face, 0] * x + FACE_MA[face, 1] * y + FACE_MA[face, 2] * z
    sc = FACE_SC[face, 0] * x + FACE_SC[face, 1] * y + FACE_SC[face, 2] * z
    tc = FACE_TC[face, 0] * x + FACE_TC[face, 1] * y + FACE_TC[face, 2] * z
    return ma, sc, tc


@nb.njit(cache=True, inline="always")
def direction_st(x, y, z):
    """Direction (any length) → (face, s, t) by table 8.19; the zero vector maps to the
    centre of ZERO_FACE."""
    face = major_face(x, y, z)
    ma, sc, tc = face_axes(face, x, y, z)
    if not ma > 0.0:
        return face, 0.5, 0.5
    return face, 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0)


@nb.njit(cache=True, inline="always")
def _term(m, s, t, ma, sc, tc):
    """m·ma + s·sc + t·tc for one world axis, where the table is a signed permutation
    (exactly one of m, s, t is ±1): that one product, without adding the zero ones (which
    would turn a −0 into +0; environment lookups take atan2 of these components)."""
    if m != 0.0:
        return m * ma
    if s != 0.0:
        return s * sc
    return t * tc


@nb.njit(cache=True, inline="always")
def face_point(face, ma, sc, tc):
    """The direction FACE_MA·ma + FACE_SC·sc + FACE_TC·tc of `face` (not unit): the
    inverse of face_axes."""
    x = _term(FACE_MA[face, 0], FACE_SC[face, 0], FACE_TC[face, 0], ma, sc, tc)
    y = _term(FACE_MA[face, 1], FACE_SC[face, 1], FACE_TC[face, 1], ma, sc, tc)
    z = _term(FACE_MA[face, 2], FACE_SC[face, 2], FACE_TC[face, 2], ma, sc, tc)
    return x, y, z


@nb.njit(cache=True, inline="always")
def st_direction(face, s, t):
    """(face, s, t) → direction on the ma = 1 cube (not unit): the inverse of direction_st."""
    return face_point(face, 1.0, 2.0 * s - 1.0, 2.0 * t - 1.0)


@nb.njit(cache=True, parallel=True)
def _direction_st_many(d, face, s, t):
    for k in nb.prange(d.shape[0]):
        face[k], s[k], t[k] = direction_st(d[k, 0], d[k, 1], d[k, 2])


@nb.njit(cache=True, parallel=True)
def _st_direction_many(face, s, t, out):
    for k in nb.prange(face.shape[0]):
        out[k, 0], out[k, 1], out[k, 2] = st_direction(face[k], s[k], t[k])


# ----------------------------------------------------------------------------- arrays


def face_st(directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """directions (..., 3) → face (...,) int64 in 0..5 (FACE_NAMES order), s, t (...,)
    float64 in [0, 1] (GL's s, t: t = 0 is the face's first texel row)."""
    d = np.ascontiguousarray(np.asarray(directions, np.float64).reshape(-1, 3))
    face = np.empty(len(d), np.int64)
    s, t = np.empty(len(d)), np.empty(len(d))
    _direction_st_many(d, face, s, t)
    shape = np.shape(directions)[:-1]
    return face.reshape(shape), s.reshape(shape), t.reshape(shape)


def face_direction(face, s, t) -> np.ndarray:
    """(face, s, t) (...,) → (..., 3) float64 unit direction: the inverse of face_st."""
    face, s, t = np.broadcast_arrays(np.asarray(face, np.int64), np.asarray(s, np.float64), np.asarray(t, np.float64))
    out = np.empty((face.size, 3))
    _st_direction_many(np.ascontiguousarray(face.ravel()), np.ascontiguousarray(s.ravel()),
                       np.ascontiguousarray(t.ravel()), out)
    out /= transforms.row_norms(out, keepdims=True)
    return out.reshape(face.shape + (3,))


def texel_directions(resolution: int) -> np.ndarray:
    """(6, N, N, 3) float64 unit directions of every texel centre: texel (i, j) (row i,
    column j) of a face at s = (j + ½)/N, t = (i + ½)/N."""
    c = (np.arange(resolution) + 0.5) / resolution
    face, t, s = np.meshgrid(np.arange(6), c, c, indexing="ij")
    return face_direction(face, s, t)


def cube_views(origin) -> np.ndarray:
    """(6, 4, 4) float64 view matrices of the faces at `origin` (3,): eye x = sc, eye
    y = tc, eye −z = ma, so a 90° perspective maps the face to s, t of the table (NDC
    x = 2s − 1, y = 2t − 1)."""
    o = np.asarray(origin, np.float64)
    views = np.zeros((6, 4, 4))
    for f in range(6):
        rot = np.stack([FACE_SC[f], FACE_TC[f], -FACE_MA[f]])
        views[f, :3, :3] = rot
        views[f, :3, 3] = -rot @ o
        views[f, 3, 3] = 1.0
    return views
