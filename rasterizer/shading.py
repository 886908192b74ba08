"""Phong illumination (ambient + diffuse + normalized Blinn-Phong specular) in the
physical units of docs/conventions.md, evaluated per fragment, per vertex or per face.

Lights become *emitters*: point-like samples that each belong to one scene light, so
per-light shadow factors can multiply each light's direct term:
  kind 0 point:       E = I·cosθ/r²
  kind 1 spot:        E = I·falloff·cosθ/r², Mitsuba's falloff (linear in angle between
                      beam_width and cutoff_angle; emitters/spot.cpp)
  kind 2 directional: E = E⊥·cosθ
  kind 3 area sample: a one-sided Lambertian patch of a rect light: I = L·(A/n)·cosθ_e
A sphere light is exact as a point light of intensity L·π·r² at its centre (for points
outside it with the whole sphere above the horizon). A rect light is n stratified
samples (`area_samples`, regular grid, deterministic).

BRDF: albedo/π + specular·(e + 8)/(8π)·max(0, n·h)^e; both directions must be above the
shading normal's surface (one-sided, as Mitsuba's BSDFs are).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from scenes.model import DirectionalLight, PointLight, RectLight, SphereLight, SpotLight

from .lights import position, travel_direction

#: Emitter kinds (Emitters.kind, the module doc's list).
KIND_POINT, KIND_SPOT, KIND_DIRECTIONAL, KIND_PATCH = 0, 1, 2, 3


@dataclass(frozen=True, eq=False)
class Emitters:
    """E emitters: light (E,) int32 owning scene light; kind (E,) int32; pos (E, 3)
    position, or for a directional light the unit direction towards it; power (E, 3) intensity or irradiance;
    axis (E, 3) spot axis / patch normal; cone (E, 3) cos_cutoff, cutoff, 1/(cutoff − beam)
    (radians); cos_beam in cone[:, 2] is implied by those."""

    light: np.ndarray
    kind: np.ndarray
    pos: np.ndarray
    power: np.ndarray
    axis: np.ndarray
    cone: np.ndarray
    n_lights: int


def _rect_samples(light: RectLight, n_side: int):
    """Cell centres of an n×n grid over the rect: (n², 3) world positions."""
    c = (np.arange(n_side) + 0.5) / n_side - 0.5
    su, sv = np.meshgrid(c, c, indexing="ij")
    p0 = position(light)
    u, v = np.asarray(light.u, float), np.asarray(light.v, float)
    return p0 + su.reshape(-1, 1) * u + sv.reshape(-1, 1) * v


def build_emitters(lights, area_samples: int = 16) -> Emitters:
    """Scene lights → emitters. area_samples: samples per rect light (rounded to a square)."""
    rows = []
    n_side = max(1, int(round(math.sqrt(area_samples))))
    for index, light in enumerate(lights):
        zero = (0.0, 0.0, 0.0)
        if isinstance(light, PointLight):
            rows.append((index, KIND_POINT, light.position, light.intensity, zero, zero))
        elif isinstance(light, SpotLight):
            cut = math.radians(light.cutoff_angle)
            beam = math.radians(light.beam_width)
            inv = 1.0 / (cut - beam) if cut > beam else 0.0
            rows.append((index, KIND_SPOT, light.position, light.intensity, light.direction,
                         (math.cos(cut), cut, inv)))
        elif isinstance(light, DirectionalLight):
            rows.append((index, KIND_DIRECTIONAL, tuple(-travel_direction(light)), light.irradiance, zero, zero))
        elif isinstance(light, SphereLight):
            power = tuple(np.asarray(light.radiance) * math.pi * light.radius**2)
            rows.append((index, KIND_POINT, light.position, power, zero, zero))
        elif isinstance(light, RectLight):
            share = light.area / n_side**2
            power = tuple(np.asarray(light.radiance) * share)
            for p in _rect_samples(light, n_side):
                rows.append((index, KIND_PATCH, tuple(p), power, tuple(light.normal), zero))
        else:
            raise TypeError(f"unknown light type {type(light).__name__}")
    if not rows:
        empty = np.zeros((0, 3))
        return Emitters(np.zeros(0, np.int32), np.zeros(0, np.int32), empty, empty, empty, empty, len(lights))
    col = list(zip(*rows))
    return Emitters(
        light=np.array(col[0], np.int32),
        kind=np.array(col[1], np.int32),
        pos=np.array(col[2], np.float64),
        power=np.array(col[3], np.float64),
        axis=np.array(col[4], np.float64),
        cone=np.array(col[5], np.float64),
        n_lights=len(lights),
    )


@nb.njit(cache=True, inline="always")
def _direct_at(p, pos, nrm, eye, mat, rows, albedo, spec, expo, e_light, e_kind, e_pos, e_power, e_axis, e_cone,
               out):
    """Add fragment p's direct radiance per light towards the eye to out[p] (L, 3).

    pos, nrm: (K, 3) world position and unit shading normal; eye: (3,) camera origin;
    mat: (K,) material row of each point in spec (O, 3) and expo (O,); rows (K,): its
    row in albedo (R, 3) (the material row, or a texel row: passes.Albedo)."""
    inv_pi = 1.0 / math.pi
    px, py, pz = pos[p, 0], pos[p, 1], pos[p, 2]
    nx, ny, nz = nrm[p, 0], nrm[p, 1], nrm[p, 2]
    vx, vy, vz = eye[0] - px, eye[1] - py, eye[2] - pz
    if nx * vx + ny * vy + nz * vz <= 0.0:
        return  # seen from below the shading surface: one-sided BSDF
    m = np.uint64(mat[p])
    a = np.uint64(rows[p])
    norm_spec = (expo[m] + 8.0) / (8.0 * math.pi)
    has_spec = spec[m, 0] > 0.0 or spec[m, 1] > 0.0 or spec[m, 2] > 0.0
    if has_spec:  # the unit view vector is only needed for the half vector
        inv_vl = 1.0 / math.sqrt(vx * vx + vy * vy + vz * vz)
        vx, vy, vz = vx * inv_vl, vy * inv_vl, vz * inv_vl
    for e in range(e_kind.shape[0]):
        kind = e_kind[e]
        # Direction to the light and irradiance scale along it.
        if kind == KIND_DIRECTIONAL:
            lx, ly, lz = e_pos[e, 0], e_pos[e, 1], e_pos[e, 2]  # unit, towards the light
            scale = 1.0
        else:
            lx, ly, lz = e_pos[e, 0] - px, e_pos[e, 1] - py, e_pos[e, 2] - pz
            r2 = lx * lx + ly * ly + lz * lz
            if r2 == 0.0:
                continue
            inv_l = 1.0 / math.sqrt(r2)
            lx, ly, lz = lx * inv_l, ly * inv_l, lz * inv_l
            scale = inv_l * inv_l
            if kind == KIND_SPOT:
                cos_t = -(lx * e_axis[e, 0] + ly * e_axis[e, 1] + lz * e_axis[e, 2])
                if cos_t <= e_cone[e, 0]:
                    continue
                fall = (e_cone[e, 1] - math.acos(min(cos_t, 1.0))) * e_cone[e, 2]
                scale *= min(fall, 1.0) if e_cone[e, 2] > 0.0 else 1.0
            elif kind == KIND_PATCH:
                cos_e = -(lx * e_axis[e, 0] + ly * e_axis[e, 1] + lz * e_axis[e, 2])
                if cos_e <= 0.0:
                    continue
                scale *= cos_e
        cos_i = nx * lx + ny * ly + nz * lz
        if cos_i <= 0.0:
            continue
        # Normalized Blinn-Phong half vector (skipped for purely diffuse surfaces).
        lobe = 0.0
        if has_spec:
            hx, hy, hz = lx + vx, ly + vy, lz + vz
            hl = math.sqrt(hx * hx + hy * hy + hz * hz)
            cos_h = max(0.0, (nx * hx + ny * hy + nz * hz) / hl) if hl > 0.0 else 0.0
            lobe = norm_spec * cos_h ** expo[m]
        li = np.uint64(e_light[e])
        for c in range(3):
            f = albedo[a, c] * inv_pi + spec[m, c] * lobe
            out[p, li, c] += np.float32(f * e_power[e, c] * scale * cos_i)


@nb.njit(cache=True, inline="always")
def _zero_rows(p, out):
    """out[p] (L, 3) ← 0: a kernel that accumulates into its own output zeroes it as it
    goes, instead of a separate memset pass over the whole array."""
    for li in range(out.shape[1]):
        for c in range(3):
            out[p, li, c] = np.float32(0.0)


@nb.njit(cache=True, parallel=True)
def _direct(pos, nrm, eye, mat, rows, albedo, spec, expo, e_light, e_kind, e_pos, e_power, e_axis, e_cone, out):
    """Per-light direct radiance towards the eye (`_direct_at` for every fragment);
    out: (K, L, 3) float32, every value written (each fragment's rows zeroed first)."""
    for p in nb.prange(pos.shape[0]):
        p = np.uint64(p)
        _zero_rows(p, out)
        _direct_at(p, pos, nrm, eye, mat, rows, albedo, spec, expo, e_light, e_kind, e_pos, e_power, e_axis,
                   e_cone, out)


@nb.njit(cache=True, parallel=True)
def _terms(tri, pos, nrm, eye, mat, rows, face_normals, ambient_light, albedo, spec, expo, emission, ibl, with_direct,
           e_light, e_kind, e_pos, e_power, e_axis, e_cone, ambient, emitted, direct):
    """The unshadowed terms of K fragments in one pass: ambient (K, 3) float32 =
    ambient_light (3,) × albedo + ibl (K, 3) (or nothing when ibl has no rows), emitted
    (K, 3) float32 = emission where the fragment's face (face_normals[tri], (M, 3)) faces
    the eye, else 0; and with `with_direct` `_direct_at` into direct (K, L, 3) float32
    (each fragment's rows zeroed first; without, direct is left alone). Other arguments
    as `_direct_at`."""
    has_ibl = ibl.shape[0] > 0
    for p in nb.prange(pos.shape[0]):
        p = np.uint64(p)
        m = np.uint64(mat[p])
        r = np.uint64(rows[p])
        t = np.uint64(tri[p])
        for c in range(3):
            a = ambient_light[c] * albedo[r, c]
            ambient[p, c] = np.float32(a + ibl[p, c]) if has_ibl else np.float32(a)
        dx, dy, dz = eye[0] - pos[p, 0], eye[1] - pos[p, 1], eye[2] - pos[p, 2]
        facing = face_normals[t, 0] * dx + face_normals[t, 1] * dy + face_normals[t, 2] * dz > 0.0
        for c in range(3):
            emitted[p, c] = np.float32(emission[m, c]) if facing else np.float32(0.0)
        if with_direct:
            _zero_rows(p, direct)
            _direct_at(p, pos, nrm, eye, mat, rows, albedo, spec, expo, e_light, e_kind, e_pos, e_power, e_axis,
                       e_cone, direct)


def _tables(albedo, spec, expo):
    return (np.ascontiguousarray(albedo, np.float64).reshape(-1, 3),
            np.ascontiguousarray(spec, np.float64).reshape(-1, 3),
            np.ascontiguousarray(expo, np.float64).reshape(-1))


def surface_terms(tri, pos, nrm, eye, mat, face_normals, ambient_light, albedo, spec, expo, emission,
                  emitters: "Emitters", ibl=None, with_direct: bool = True, rows=None):
    """The unshadowed terms of K fragments towards `eye` (3,), in one pass (`_terms`):
    ambient (K, 3) float32 (ambient_light (3,) × albedo, + ibl (K, 3) image-based
    radiance if given), emission (K, 3) float32 (zero where the fragment's face turns
    away from the eye) and, with `with_direct`, direct (K, L, 3) float32 per scene light
    (Phong shading: per fragment; else zeros, for the caller to fill per vertex or face).

    tri (K,) triangle of each fragment; pos, nrm (K, 3) world position and unit shading
    normal; mat (K,) material row; face_normals (M, 3); albedo, spec, emission (O, 3)
    and expo (O,) the material tables; rows (K,): each fragment's row in albedo instead
    of its material row (textured fragments: passes.Albedo; albedo then (R, 3))."""
    k = pos.shape[0]
    ambient, emitted = np.empty((k, 3), np.float32), np.empty((k, 3), np.float32)
    with_direct = bool(with_direct) and emitters.kind.shape[0] > 0
    shape = (k, emitters.n_lights, 3)
    direct = np.empty(shape, np.float32) if with_direct else np.zeros(shape, np.float32)
    albedo, spec, expo = _tables(albedo, spec, expo)
    ibl = np.zeros((0, 3), np.float32) if ibl is None else np.ascontiguousarray(ibl, np.float32)
    if k:
        mat = np.ascontiguousarray(mat, np.int32)
        _terms(np.ascontiguousarray(tri, np.int32), np.ascontiguousarray(pos, np.float64),
               np.ascontiguousarray(nrm, np.float64), np.asarray(eye, np.float64),
               mat, mat if rows is None else np.ascontiguousarray(rows, np.int32),
               np.ascontiguousarray(face_normals, np.float64),
               np.asarray(ambient_light, np.float64).reshape(3), albedo, spec, expo,
               np.ascontiguousarray(emission, np.float64).reshape(-1, 3), ibl,
               with_direct, emitters.light, emitters.kind, emitters.pos, emitters.power, emitters.axis, emitters.cone,
               ambient, emitted, direct)
    return ambient, emitted, direct


def direct_radiance(pos, nrm, eye, mat, albedo, spec, expo, emitters: Emitters, rows=None) -> np.ndarray:
    """(K, L, 3) float32 direct radiance from each scene light (unshadowed).

    pos, nrm: (K, 3) world-space position and unit normal; mat: (K,) int row of each
    point in the material tables albedo, spec (O, 3) and expo (O,); rows (K,): its row
    in albedo instead (textured fragments: passes.Albedo; albedo then (R, 3))."""
    lit = pos.shape[0] and emitters.kind.shape[0]
    out = (np.empty if lit else np.zeros)((pos.shape[0], emitters.n_lights, 3), np.float32)
    if lit:
        mat = np.ascontiguousarray(mat, np.int32)
        _direct(
            np.ascontiguousarray(pos), np.ascontiguousarray(nrm),
            np.asarray(eye, np.float64), mat, mat if rows is None else np.ascontiguousarray(rows, np.int32),
            np.ascontiguousarray(albedo, np.float64).reshape(-1, 3),
            np.ascontiguousarray(spec, np.float64).reshape(-1, 3),
            np.ascontiguousarray(expo, np.float64).reshape(-1),
            emitters.light, emitters.kind, emitters.pos, emitters.power, emitters.axis, emitters.cone, out,
        )
    return out


@nb.njit(cache=True, parallel=True)
def _combine(ambient, emission, direct, shadow, out):
    """out (K, 3) float32 = ambient + emission + Σ_l shadow[:, l]·direct[:, l] (shadow
    (K, L), or (0, L) for all lit), summed in float32 in light order."""
    lit = shadow.shape[0] == 0
    for p in nb.prange(out.shape[0]):
        p = np.uint64(p)
        for c in range(3):
            acc = np.float32(0.0)
            for li in range(direct.shape[1]):
                d = direct[p, li, c]
                acc += d if lit else shadow[p, li] * d
            out[p, c] = (ambient[p, c] + emission[p, c]) + acc


def combine(ambient: np.ndarray, direct: np.ndarray, shadow: np.ndarray | None = None,
            emission: np.ndarray | None = None) -> np.ndarray:
    """ambient (K, 3) (+ emission (K, 3)) + Σ_l shadow_l · direct_l → (K, 3) float32, in
    one pass (`_combine`).

    direct: (K, L, 3); shadow: (K, L) factors in [0, 1] (1 = lit), None = all lit."""
    k, n_lights = direct.shape[0], direct.shape[1]
    amb = np.ascontiguousarray(ambient, np.float32)
    emi = np.zeros_like(amb) if emission is None else np.ascontiguousarray(emission, np.float32)
    sh = np.zeros((0, n_lights), np.float32) if shadow is None else np.ascontiguousarray(shadow, np.float32)
    out = np.empty((k, 3), np.float32)
    if k:
        _combine(amb, emi, np.ascontiguousarray(direct, np.float32), sh, out)
    return out
