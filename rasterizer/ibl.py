"""Image-based lighting: the scene's environment as unoccluded light on the diffuse and
Blinn-Phong parts of every surface, as real-time engines precompute it.

Diffuse — irradiance from 9 spherical-harmonic coefficients (Ramamoorthi & Hanrahan,
"An Efficient Representation for Irradiance Environment Maps", SIGGRAPH 2001):

    L_lm = ∫ L(ω) Y_lm(ω) dω           (l ≤ 2, the real basis of their eq. 3)
    E(n) = Σ_lm Â_l L_lm Y_lm(n),       Â0 = π, Â1 = 2π/3, Â2 = π/4 (their eq. 8)
    diffuse radiance = albedo/π · max(E(n), 0)

L is the environment as Mitsuba evaluates it: the bilinear interpolant of the texels
in the `envmap` mapping (scenes.envmaps; directions by `uv_to_direction`, values by
`lookup`, whose arithmetic texture_sampling.sample_equirect repeats). The integral is
a Gauss-Legendre rule (≥ `ORDER`² nodes) on every cell between four texel centres,
where that interpolant is smooth, with the mapping's solid angle
dω = 2π²·sin(πv) du dv (θ = πv, φ = 2πu): a constant environment L
projects to L_00 = 2√π·L and nothing else, so E(n) = πL to float precision.

Specular — a prefiltered environment matched to the normalized Blinn-Phong lobe
ks·(e+8)/(8π)·max(0, n·h)^e (scenes.model.Material), the usual split-sum approximation:

    L_s(v) ≈ ks · A_e(n·v) · P_e'(R),   R = 2(n·v)n − v,   e' = e/4

- P_e' is the environment convolved with the normalized Phong lobe around R,
  (e'+1)/(2π)·max(0, R·ω)^e' (Blinn-Phong's half-vector lobe cos^e θh is close to a
  Phong lobe of exponent e/4 about R, since θh ≈ θr/2), one map per distinct exponent:
  a DOWNSAMPLE_SIZE copy of the environment (solid-angle weighted box filter) convolved
  on its own texel grid (exactly: per pair of rows the sum over columns is a circular
  correlation, by FFT) and normalized by the discrete kernel sum; looked up bilinearly
  along R.
- A_e(μ) = ∫ ks⁻¹ f_s(v, ω) max(0, n·ω) dω is the lobe's directional albedo at
  μ = n·v, tabulated on ALBEDO_NODES values of μ (quadrature over the half vector, exact
  lobe), so a constant environment L gives ks·A_e·L: the BRDF's integral against L.

Both terms are one-sided (zero where the view is below the shading surface, as the
direct light is) and unoccluded: no environment occlusion, no interreflection.
Mirror reflectance is not part of this: the reflection techniques draw it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from scenes.envmaps import texel_directions, uv_to_direction

from . import transforms
from .texture_sampling import sample_equirect

ORDER = 2                    # Gauss-Legendre nodes per cell and axis (SH projection, downsample) …
MIN_NODES = 128              # … at least this many along each axis (small maps: more per cell)
DOWNSAMPLE_SIZE = (64, 128)  # (H, W) of the prefiltered maps and their input (at most the environment's)
ALBEDO_NODES = 65            # μ = n·v nodes of the directional-albedo tables, 0..1
REASON = "unoccluded image-based lighting: SH9 irradiance + prefiltered Blinn-Phong"

# Ramamoorthi & Hanrahan 2001, eq. 3: Y_lm normalizations (exact forms of 0.282095,
# 0.488603, 1.092548, 0.315392, 0.546274), and eq. 8: Â_l of the clamped cosine.
_C0 = 0.5 / math.sqrt(math.pi)
_C1 = math.sqrt(3.0 / (4.0 * math.pi))
_C2 = math.sqrt(15.0 / (4.0 * math.pi))
_C20 = math.sqrt(5.0 / (16.0 * math.pi))
_C22 = math.sqrt(15.0 / (16.0 * math.pi))
A_HAT = np.array([math.pi] + [2.0 * math.pi / 3.0] * 3 + [math.pi / 4.0] * 5)  # (9,) per coefficient


def sh_basis(d: np.ndarray) -> np.ndarray:
    """Real SH l ≤ 2 (R&H 2001 eq. 3, with their (x, y, z) = the world axes) of unit
    directions d (..., 3) → (..., 9) float64, order 00, 1−1, 10, 11, 2−2, 2−1, 20, 21, 22."""
    x, y, z = (np.asarray(d, np.float64)[..., k] for k in range(3))
    one = np.ones_like(x)
    return np.stack([_C0 * one, _C1 * y, _C1 * z, _C1 * x, _C2 * x * y, _C2 * y * z,
                     _C20 * (3.0 * z * z - 1.0), _C2 * x * z, _C22 * (x * x - y * y)], axis=-1)


def _gauss(cells: int, offset: float, order: int):
    """Gauss-Legendre nodes (offset + k + t)/cells and weights on each of `cells` unit
    cells, with max(order, ⌈MIN_NODES/cells⌉) nodes per cell → (n,), (n,) float64."""
    t, g = np.polynomial.legendre.leggauss(max(order, -(-MIN_NODES // cells)))
    t, g = (t + 1.0) / 2.0, g / 2.0  # on [0, 1]
    x = ((np.arange(cells)[:, None] + offset + t) / cells).reshape(-1)
    return x, np.tile(g, cells) / cells


def sphere_quadrature(height: int, width: int, order: int = ORDER):
    """Quadrature of the bilinear interpolant of an (height, width) envmap over the sphere.

    → u (Fu,), v (Fv,) float64 texture coordinates of the nodes (`order` or more per
    cell and axis, see _gauss; u may exceed 1: it wraps), directions (Fv, Fu, 3) float64
    unit world, weights (Fv, Fu) float64 solid angles (sr, Σ = 4π)."""
    v, gv = _gauss(height - 1, 0.0, order)  # cells between rows i and i + 1
    u, gu = _gauss(width, 0.5, order)        # cells between column centres j and j + 1
    weights = 2.0 * math.pi**2 * np.sin(math.pi * v)[:, None] * gv[:, None] * gu[None, :]
    return u, v, uv_to_direction(u[None, :], v[:, None]), weights


def _texel_taps(height: int, width: int, u: np.ndarray, v: np.ndarray):
    """The bilinear taps of nodes at u (Fu,), v (Fv,) in an (height, width) envmap
    (`lookup`'s convention: v align-corners, u on texel centres, wrapping): texel rows
    i0 (Fv,) int64 and i0 + 1 with weight ty (Fv,) on the second; texel columns
    j0, j1 (Fu,) int64 (wrapped) with weight tx (Fu,) on j1."""
    y = v * (height - 1)
    i0 = np.minimum(np.floor(y).astype(np.int64), height - 2)
    x = u * width - 0.5
    j0 = np.floor(x).astype(np.int64)
    return i0, y - i0, j0 % width, (j0 + 1) % width, x - j0


def _target_cells(u: np.ndarray, v: np.ndarray, h: int, w: int):
    """The (h, w) downsample's texel row (Fv,) and column (Fu,) int64 of each node row
    and column: the nearest texel of the same mapping."""
    return np.rint(v * (h - 1)).astype(np.int64), np.floor((u % 1.0) * w).astype(np.int64) % w


def samples(image: np.ndarray, order: int = ORDER):
    """The environment (H, W, 3) at its quadrature nodes (see sphere_quadrature):
    → u, v, directions, weights as there, radiance (Fv, Fu, 3) float64: the bilinear
    interpolant of `lookup` (Mitsuba's), evaluated from the nodes' known texel taps."""
    img = np.asarray(image, np.float64)
    h, w = img.shape[:2]
    u, v, dirs, weights = sphere_quadrature(h, w, order)
    i0, ty, j0, j1, tx = _texel_taps(h, w, u, v)
    ty, tx = ty[:, None, None], tx[None, :, None]
    rows = img[i0] * (1.0 - ty) + img[i0 + 1] * ty  # (Fv, W, 3)
    values = rows[:, j0] * (1.0 - tx) + rows[:, j1] * tx
    return u, v, dirs, weights, values


def project_sh(image: np.ndarray, order: int = ORDER) -> np.ndarray:
    """L_lm (9, 3) float64: the environment (H, W, 3) projected onto SH l ≤ 2."""
    _, _, dirs, weights, values = samples(image, order)
    return _project(dirs, weights, values)


def _project(dirs, weights, values) -> np.ndarray:
    basis = sh_basis(dirs) * weights[..., None]
    return basis.reshape(-1, 9).T @ values.reshape(-1, 3)


def irradiance_sh(image: np.ndarray, order: int = ORDER) -> np.ndarray:
    """E_lm = Â_l·L_lm (9, 3) float64: irradiance coefficients of the environment."""
    return A_HAT[:, None] * project_sh(image, order)


@nb.njit(cache=True, inline="always")
def _sh9(x, y, z):
    """sh_basis of one unit direction (x, y, z), as a 9-tuple in its order."""
    return (_C0, _C1 * y, _C1 * z, _C1 * x, _C2 * x * y, _C2 * y * z, _C20 * (3.0 * z * z - 1.0),
            _C2 * x * z, _C22 * (x * x - y * y))


@nb.njit(cache=True, parallel=True)
def _irradiance(e_lm, normals, out):
    """out (K, 3) ← Σ_lm E_lm·Y_lm(n) per normal, the basis in sh_basis's order."""
    for p in nb.prange(normals.shape[0]):
        x, y, z = normals[p, 0], normals[p, 1], normals[p, 2]
        basis = _sh9(x, y, z)
        for c in range(3):
            acc = 0.0
            for k in range(9):
                acc += basis[k] * e_lm[k, c]
            out[p, c] = acc


def irradiance(e_lm: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """E(n) (K, 3) float64 irradiance (W/m²) on unit normals (K, 3) from E_lm (9, 3):
    sh_basis(normals) @ e_lm, one kernel pass (`_irradiance`) without the (K, 9) basis."""
    n = np.ascontiguousarray(np.asarray(normals, np.float64).reshape(-1, 3))
    out = np.empty((len(n), 3))
    if len(n):
        _irradiance(np.ascontiguousarray(e_lm, np.float64), n, out)
    return out.reshape(np.shape(normals)[:-1] + (3,))


# ----------------------------------------------------------------------------- specular


def blinn_to_phong(exponent: float) -> float:
    """The Phong exponent about R matched to Blinn-Phong's cos^e θh: e/4."""
    return exponent / 4.0


def downsample(image: np.ndarray, size=DOWNSAMPLE_SIZE, order: int = ORDER):
    """Solid-angle weighted box downsample of an envmap to (h, w) texels of the same
    mapping (capped at the source's size): every quadrature node of the source goes to
    the nearest target texel. → radiance (h, w, 3) float64, the mean over the texel's
    region, and that region's solid angle (h, w) float64 (Σ = 4π)."""
    h, w = min(size[0], image.shape[0]), min(size[1], image.shape[1])
    u, v, _, weights, values = samples(image, order)
    return _bin(u, v, weights, values, h, w)


def _bin(u, v, weights, values, h: int, w: int):
    rows, cols = _target_cells(u, v, h, w)
    cell = (rows[:, None] * w + cols[None, :]).reshape(-1)
    area = np.bincount(cell, weights.reshape(-1), h * w)
    weighted = values.reshape(-1, 3) * weights.reshape(-1, 1)
    sums = np.stack([np.bincount(cell, weighted[:, c], h * w) for c in range(3)], axis=-1)
    mean = np.divide(sums, area[:, None], out=np.zeros_like(sums), where=area[:, None] > 0)
    return mean.reshape(h, w, 3), area.reshape(h, w)


def phong_kernel(height: int, width: int, phong_exponent: float) -> np.ndarray:
    """K (H, H, W) float64: max(0, R·ω)^e' between the texel rows r (of R) and i (of ω)
    of an (H, W) envmap at a column offset d = j − m (the mapping is invariant under
    u → u + 1/W, so the kernel between two texels depends on their rows and d only)."""
    d = texel_directions(height, width)
    # R of texel (r, 0) · ω of texel (i, j): the kernel between rows r, i at offset j.
    cos = (d.reshape(-1, 3) @ d[:, 0].T).reshape(height, width, height).transpose(2, 0, 1)
    return np.where(cos > 0, np.maximum(cos, 0.0) ** phong_exponent, 0.0)


def prefilter(radiance: np.ndarray, solid_angle: np.ndarray, phong_exponent: float) -> np.ndarray:
    """(H, W, 3) float32 envmap on the input's texel grid: the input environment
    (radiance (H, W, 3), texel solid angles (H, W)) convolved with the normalized Phong
    lobe about each texel's direction R, Σ_ω w_ω L_ω max(0, R·ω)^e' / Σ_ω w_ω max(0, R·ω)^e'
    (the discrete normalization: a constant environment is returned exactly). Per
    pair of rows the sum over columns is a circular correlation, done by FFT."""
    h, w = solid_angle.shape
    kernel = np.fft.rfft(phong_kernel(h, w, phong_exponent), axis=-1)  # (H, H, W/2+1)
    moments = np.concatenate([radiance * solid_angle[..., None], solid_angle[..., None]], axis=-1)
    spectrum = np.fft.rfft(moments, axis=1)  # (H, W/2+1, 4)
    corr = np.fft.irfft(np.einsum("rik,ikc->rkc", np.conj(kernel), spectrum), n=w, axis=1)  # (H, W, 4)
    return (corr[..., :3] / corr[..., 3:]).astype(np.float32)


def directional_albedo(exponent: float, nodes: int = ALBEDO_NODES, samples: int = 96) -> np.ndarray:
    """A_e(μ) (nodes,) float64 at μ = n·v = linspace(0, 1, nodes): ∫ (e+8)/(8π)·cos^e θh ·
    max(0, n·ω) dω over ω above the surface. Quadrature over the half vector h with the
    density (e+1)/(2π)·cos^e θh (midpoints of samples² strata; dω = 4(v·h) dω_h)."""
    t = (np.arange(samples) + 0.5) / samples
    cos_h = (t ** (1.0 / (exponent + 1.0)))[:, None]
    sin_h = np.sqrt(np.maximum(0.0, 1.0 - cos_h**2))
    phi = (2.0 * math.pi * t)[None, :]
    h = np.stack(np.broadcast_arrays(sin_h * np.cos(phi), sin_h * np.sin(phi), cos_h), axis=-1).reshape(-1, 3)
    mu = np.linspace(0.0, 1.0, nodes)[:, None]
    vh = np.sqrt(1.0 - mu**2) * h[None, :, 0] + mu * h[None, :, 2]  # v = (sin, 0, μ), n = z
    wz = 2.0 * vh * h[None, :, 2] - mu  # (n·ω) of ω = 2(v·h)h − v
    g = np.where((vh > 0) & (wz > 0), vh * wz, 0.0)
    return (exponent + 8.0) / (exponent + 1.0) * g.mean(axis=1)


# ----------------------------------------------------------------------------- the probe


@dataclass(frozen=True, eq=False)
class Probe:
    """An environment's precomputed lighting. irradiance: E_lm (9, 3) float64;
    exponents: the Blinn-Phong exponents (E,) float64 it serves; maps: (E, h, w, 3)
    float32 prefiltered environments; albedo: (E, ALBEDO_NODES) float64 A_e(μ)."""

    irradiance: np.ndarray
    exponents: np.ndarray
    maps: np.ndarray
    albedo: np.ndarray


@nb.njit(cache=True, parallel=True)
def _node_rows(img, i0, ty, row_w, st, ct, j0, j1, tx, gu, sphi, cphi, cols, sh, cells):
    """One pass over the quadrature nodes (sphere_quadrature's, row by row of nodes):
    each node's value (`samples`' bilinear arithmetic), solid angle and direction
    (uv_to_direction's) are made in registers and summed into its node row's SH
    moments sh (Fv, 9, 3) (Σ w·Y_lm·L, `_project`) and binned texels cells (Fv, w, 4)
    (Σ w·L, Σ w: `_bin`; a node row falls into one target row). Per node row:
    img (H, W, 3) float64, i0 (Fv,) int64 / ty (Fv,) the texel rows and weight, row_w
    (Fv,) 2π²·sin θ·g_v, st, ct (Fv,) sin θ, cos θ. Per node column: j0, j1 (Fu,) int64 /
    tx (Fu,) texel columns and weight, gu (Fu,), sphi, cphi (Fu,) sin φ, cos φ, cols (Fu,)
    int64 the target column (of w)."""
    for a in nb.prange(i0.shape[0]):
        r0, r1, wy = i0[a], i0[a] + 1, ty[a]
        for b in range(j0.shape[0]):
            weight = row_w[a] * gu[b]
            x, y, z = sphi[b] * st[a], ct[a], -cphi[b] * st[a]
            basis = _sh9(x, y, z)
            col = cols[b]
            cells[a, col, 3] += weight
            for c in range(3):
                left = img[r0, j0[b], c] * (1.0 - wy) + img[r1, j0[b], c] * wy
                right = img[r0, j1[b], c] * (1.0 - wy) + img[r1, j1[b], c] * wy
                value = left * (1.0 - tx[b]) + right * tx[b]
                cells[a, col, c] += value * weight
                for k in range(9):
                    sh[a, k, c] += basis[k] * weight * value


def _moments(image: np.ndarray, h: int, w: int, order: int = ORDER):
    """The environment's L_lm (9, 3) float64 (project_sh) and its (h, w) downsample:
    radiance (h, w, 3) float64 and solid angles (h, w) (downsample), from one pass over
    the quadrature nodes (`_node_rows`) with no per-node arrays; equal to those numpy
    definitions up to the order of the sums (~1e-15 relative)."""
    img = np.ascontiguousarray(image, np.float64)
    height, width = img.shape[:2]
    v, gv = _gauss(height - 1, 0.0, order)
    u, gu = _gauss(width, 0.5, order)
    theta, phi = np.pi * v, 2 * np.pi * u
    i0, ty, j0, j1, tx = _texel_taps(height, width, u, v)
    rows, cols = _target_cells(u, v, h, w)
    sh, cells = np.zeros((len(v), 9, 3)), np.zeros((len(v), w, 4))
    _node_rows(img, i0, ty, 2.0 * math.pi**2 * np.sin(math.pi * v) * gv, np.sin(theta), np.cos(theta),
               j0, j1, tx, gu, np.sin(phi), np.cos(phi), cols, sh, cells)
    binned = np.zeros((h, w, 4))
    np.add.at(binned, rows, cells)
    area = binned[..., 3]
    mean = np.divide(binned[..., :3], area[..., None], out=np.zeros((h, w, 3)), where=area[..., None] > 0)
    return sh.sum(axis=0), mean, area


def build_probe(image: np.ndarray, exponents) -> Probe:
    """The probe of an environment (H, W, 3) for the given Blinn-Phong exponents."""
    exps = np.unique(np.asarray(list(exponents), np.float64))
    h, w = min(DOWNSAMPLE_SIZE[0], image.shape[0]), min(DOWNSAMPLE_SIZE[1], image.shape[1])
    l_lm, small, area = _moments(image, h, w)
    maps = np.zeros((len(exps), h, w, 3), np.float32)
    albedo = np.zeros((len(exps), ALBEDO_NODES))
    for k, e in enumerate(exps):
        maps[k], albedo[k] = prefilter(small, area, blinn_to_phong(e)), directional_albedo(e)
    return Probe(A_HAT[:, None] * l_lm, exps, maps, albedo)


def specular_exponents(specular: np.ndarray, exponent: np.ndarray) -> np.ndarray:
    """The distinct exponents (E,) of the materials (rows of specular (O, 3), exponent
    (O,)) that have a Blinn-Phong lobe."""
    return np.unique(exponent[specular.max(axis=1) > 0])


def radiance(probe: Probe, pos, nrm, eye, mat, albedo, specular, exponent, work=None, rows=None) -> np.ndarray:
    """(K, 3) float32 image-based radiance towards the eye: diffuse + Blinn-Phong.

    pos, nrm: (K, 3) float64 world position and unit shading normal; eye: (3,) world;
    mat: (K,) int row of each point in the material tables albedo, specular (O, 3)
    and exponent (O,); rows (K,): its row in albedo instead (textured fragments:
    passes.Albedo); work: a frame.Work counting the prefiltered-map lookups."""
    view = np.asarray(eye, np.float64) - pos
    view /= np.maximum(transforms.row_norms(view, keepdims=True), 1e-300)
    mu = np.einsum("kc,kc->k", nrm, view)
    out = albedo[mat if rows is None else rows] / math.pi * np.maximum(irradiance(probe.irradiance, nrm), 0.0)
    glossy = (specular[mat].max(axis=1) > 0) & (mu > 0)
    for e, env, table in zip(probe.exponents, probe.maps, probe.albedo):
        sel = glossy & (exponent[mat] == e)
        if sel.any():
            r = 2.0 * mu[sel, None] * nrm[sel] - view[sel]
            a = np.interp(mu[sel], np.linspace(0.0, 1.0, len(table)), table)
            out[sel] += specular[mat[sel]] * a[:, None] * sample_equirect(env, r)
            if work is not None:
                work.add(texture_taps=len(r))
    return np.where((mu > 0)[:, None], out, 0.0).astype(np.float32)
