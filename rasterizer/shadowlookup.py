"""Shadow-map lookup: projective texturing of the camera fragments into a ShadowMap
(rasterizer.shadowmaps), depth comparison and percentage-closer filtering.

Bias (all 0 by default, so acne can be measured):
- `slope_bias` (the depth pass's polygon offset, see rasterizer.shadowmaps);
- `bias`: a constant in window-depth units, subtracted from the receiver's depth at
  lookup;
- `normal_offset`: the receiver point moves along its geometric normal (flipped to face
  the light) by that many shadow-map texels, measured as the world size of one texel at
  that point (ortho: extent/resolution; perspective: 2·d·tan(fov/2)/resolution at eye
  depth d; cube: 2·|ma|/resolution), before it is projected (Holbert, "Normal Offset
  Shadows", GDC 2010; "Saying Goodbye to Shadow Acne", GDC 2011).
- `receiver_plane`: each off-centre PCF sample compares the depth of the *receiver's
  plane* instead of the centre's depth (receiver-plane depth bias, Isidoro, "Shadow
  Mapping: GPU-based Tips and Techniques", GDC 2006). Isidoro extrapolates the depth
  linearly along its screen-space derivatives to the sample; here the plane through
  the (offset) receiver point with its geometric normal is intersected exactly with the
  light's ray through the centre of the texel the sample reads — where the map stored
  its depth — and that point's depth compared (ortho and perspective maps: the two
  clip-space equations of the texel centre and the plane's, a 3 × 3 solve; cube maps:
  the texel centre's direction in the face the sample falls in, so a kernel crossing a
  seam is corrected there too). The centre sample keeps the fragment's own depth (pcf 1
  is unchanged); a plane seen edge-on from the light keeps the centre's depth. Without
  it a wide kernel compares texels far from the centre with the centre's depth and
  self-shadows a tilted receiver however small the centre's error.
The comparison is GL's LEQUAL compare mode: lit where z_receiver − bias ≤ z_stored; the
reference depth is clamped to [0, 1] (as GL does for fixed-point depth textures);
samples outside the map are lit (CLAMP_TO_BORDER with border depth 1).

Filtering: percentage-closer filtering (Reeves, Salesin & Cook 1987): `pcf` × `pcf`
samples around the lookup, each compared, then averaged (`pcf` = 1: one plain
compare). `pcf_filter` says how a sample reads the map: `nearest`, the texel it falls
in; `bilinear`, a depth-compare sampler with LINEAR filtering as `sampler2DShadow`
reads one (OpenGL 4.6 §8.23.1: each of the 2 × 2 texels around the sample, at
s − ½, t − ½ in texels, is compared first, and the results are weighted bilinearly;
outside the map a texel is the border, depth 1; in a cube map the texels beyond a
face's edge are those of the neighbouring face, as with TEXTURE_CUBE_MAP_SEAMLESS).
With `receiver_plane`, a bilinear sample compares the receiver plane's depth at the
centre of each of its four texels (the centre sample's too: its texels are not at the
fragment); `pcf_poisson` takes 16 Poisson-disc samples of radius pcf/2 texels instead
(the disc of opengl-tutorial.org, tutorial 16). In a cube map every PCF sample is a direction
displaced within the primary face; its face is chosen again by its own major axis
(rasterizer.cubefaces) and the receiver's depth *in that face* is compared there, so a
kernel that crosses a seam does in the next face what it does within one (no
lit/shadow discontinuity at seams).

Depth formats: by default the receiver's depth is compared unrounded, as GL does (D_ref
is only clamped, GL 4.6 §8.23.1): a stored depth rounded down by up to half a step then
shows as extra acne at a just-sufficient bias. `quantize_receiver=true` rounds both
sides; that is monotone and equal codes compare lit, so with bias 0 unorm_n can then only
show *less* acne than float32.

`lookup` with an array of biases shares the projection and texel fetches between them
(a sweep over the bias costs one lookup).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from .cubefaces import direction_st, face_axes, face_point, major_face
from .shadowmaps import DEPTH_FORMATS, KIND_CUBE, KIND_NAMES, KIND_ORTHO, KIND_PERSPECTIVE, ShadowMap
from .schema import TechniqueError

#: The lookup parameters of a shadow-map technique (what `lookup` takes besides the map).
LOOKUP_KEYS = ("bias", "normal_offset", "pcf", "pcf_poisson", "pcf_filter", "quantize_receiver", "receiver_plane")

#: How each PCF sample reads the map: one texel, or OpenGL's LINEAR depth compare.
PCF_FILTERS = ("nearest", "bilinear")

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


@nb.njit(cache=True, inline="always")
def _q(z, scale):
    """Clamp to [0, 1] and quantize (scale = 2ⁿ − 1, or 0 for float32); float64 result."""
    z = min(max(z, 0.0), 1.0)
    if scale > 0.0:
        return np.float64(np.float32(np.rint(z * scale) / scale))
    return np.float64(np.float32(z))


@nb.njit(cache=True, inline="always")
def _cube_sample(wx, wy, wz, px, py, pz, depth, vp, scale, r):
    """(receiver depth, stored depth) of one cube-map sample: the texel is the one
    direction w (from the light, never zero) falls in, in the face of w's major axis;
    the receiver depth is that of the receiver point p in that same face. (0, 1) — lit —
    where p is not in front of that face's light plane."""
    f, s, t = direction_st(wx, wy, wz)
    # Texel (column s·R, row (1 − t)·R: window row 0 is the top, t = 1).
    col = min(max(int(math.floor(s * r)), 0), r - 1)
    row = min(max(int(math.floor((1.0 - t) * r)), 0), r - 1)
    cz = vp[f, 2, 0] * px + vp[f, 2, 1] * py + vp[f, 2, 2] * pz + vp[f, 2, 3]
    cw = vp[f, 3, 0] * px + vp[f, 3, 1] * py + vp[f, 3, 2] * pz + vp[f, 3, 3]
    if not cw > 0.0:
        return 0.0, 1.0
    return _q((cz / cw + 1.0) * 0.5, scale), np.float64(depth[f, np.uint64(row), np.uint64(col)])


# The receiver-plane and bilinear helpers below are not numba-inlined: inlined into
# every branch of _lookup they took its compile from 6 s to 38 s (16 s now), and they
# run only for those options; the compare and the cube sample on every path stay inlined.
@nb.njit(cache=True)
def _plane_point(vp, xn, yn, px, py, pz, nx, ny, nz):
    """The world point of the plane through p with normal n that the (ortho or
    perspective) map vp (4, 4) shows at NDC (xn, yn): the solution of
    (row0 − xn·row3)·X̃ = 0, (row1 − yn·row3)·X̃ = 0, n·X = n·p (Cramer's rule).
    ok False where the plane is edge-on to that ray (or the point is behind the light)."""
    a00, a01, a02 = vp[0, 0] - xn * vp[3, 0], vp[0, 1] - xn * vp[3, 1], vp[0, 2] - xn * vp[3, 2]
    a10, a11, a12 = vp[1, 0] - yn * vp[3, 0], vp[1, 1] - yn * vp[3, 1], vp[1, 2] - yn * vp[3, 2]
    b0, b1 = -(vp[0, 3] - xn * vp[3, 3]), -(vp[1, 3] - yn * vp[3, 3])
    b2 = nx * px + ny * py + nz * pz
    det = a00 * (a11 * nz - a12 * ny) - a01 * (a10 * nz - a12 * nx) + a02 * (a10 * ny - a11 * nx)
    scale = (abs(a00) + abs(a01) + abs(a02)) * (abs(a10) + abs(a11) + abs(a12))
    if not abs(det) > 1e-12 * scale:
        return False, px, py, pz
    x = (b0 * (a11 * nz - a12 * ny) - a01 * (b1 * nz - a12 * b2) + a02 * (b1 * ny - a11 * b2)) / det
    y = (a00 * (b1 * nz - a12 * b2) - b0 * (a10 * nz - a12 * nx) + a02 * (a10 * b2 - b1 * nx)) / det
    z = (a00 * (a11 * b2 - b1 * ny) - a01 * (a10 * b2 - b1 * nx) + b0 * (a10 * ny - a11 * nx)) / det
    w = vp[3, 0] * x + vp[3, 1] * y + vp[3, 2] * z + vp[3, 3]
    return w > 0.0, x, y, z


@nb.njit(cache=True, inline="always")
def _flat_texel(depth, r, col, row):
    """Stored depth of texel (col, row) of a single-face map; the border (1) outside."""
    if col < 0 or col >= r or row < 0 or row >= r:
        return 1.0
    return np.float64(depth[0, np.uint64(row), np.uint64(col)])


@nb.njit(cache=True)
def _flat_plane_depth(vp, r, col, row, zr, px, py, pz, nx, ny, nz, scale):
    """The receiver plane's window depth at the centre of texel (col, row) (zr where
    the plane is edge-on there)."""
    ok, qx, qy, qz = _plane_point(vp[0], 2.0 * (col + 0.5) / r - 1.0, 1.0 - 2.0 * (row + 0.5) / r,
                                  px, py, pz, nx, ny, nz)
    if not ok:
        return zr
    qz_clip = vp[0, 2, 0] * qx + vp[0, 2, 1] * qy + vp[0, 2, 2] * qz + vp[0, 2, 3]
    qw_clip = vp[0, 3, 0] * qx + vp[0, 3, 1] * qy + vp[0, 3, 2] * qz + vp[0, 3, 3]
    return _q((qz_clip / qw_clip + 1.0) * 0.5, scale)


@nb.njit(cache=True)
def _cube_texel(f, col, row, r, px, py, pz, ox, oy, oz, nx, ny, nz, plane, depth, vp, scale):
    """(receiver depth, stored depth) of texel (col, row) of face f — indices beyond the
    face's edge reach into the neighbouring face through the texel centre's direction —
    for the receiver point p, or with `plane` the receiver plane's point towards that
    texel centre (_cube_sample)."""
    wx, wy, wz = face_point(f, 1.0, 2.0 * (col + 0.5) / r - 1.0, 1.0 - 2.0 * (row + 0.5) / r)
    if col < 0 or col >= r or row < 0 or row >= r:  # in the next face: the centre of the texel it falls in
        f2, s2, t2 = direction_st(wx, wy, wz)
        c2 = min(max(math.floor(s2 * r), 0), r - 1)
        r2 = min(max(math.floor((1.0 - t2) * r), 0), r - 1)
        wx, wy, wz = face_point(f2, 1.0, 2.0 * (c2 + 0.5) / r - 1.0, 1.0 - 2.0 * (r2 + 0.5) / r)
    qx, qy, qz = px, py, pz
    if plane:
        nw = nx * wx + ny * wy + nz * wz
        if nw != 0.0:
            t = (nx * (px - ox) + ny * (py - oy) + nz * (pz - oz)) / nw
            if t > 0.0:
                qx, qy, qz = ox + t * wx, oy + t * wy, oz + t * wz
    return _cube_sample(wx, wy, wz, qx, qy, qz, depth, vp, scale, r)


@nb.njit(cache=True)
def _add_face_quad(out, ku, biases, f, j0, i0, fx, fy, px, py, pz, depth, vp, scale):
    """The weighted LINEAR compare of texels (j0 … j0 + 1, i0 … i0 + 1), all inside face
    f, for the receiver point p: what `_cube_texel` gives for each (there a texel
    centre's direction selects face f and that texel again, and the receiver depth is
    p's in face f, the same for the four), with the projection done once."""
    cz = vp[f, 2, 0] * px + vp[f, 2, 1] * py + vp[f, 2, 2] * pz + vp[f, 2, 3]
    cw = vp[f, 3, 0] * px + vp[f, 3, 1] * py + vp[f, 3, 2] * pz + vp[f, 3, 3]
    lit = not cw > 0.0  # p behind face f's light plane: (0, 1), lit, as _cube_sample
    zr = 0.0 if lit else _q((cz / cw + 1.0) * 0.5, scale)
    fu = np.uint64(f)
    for di in range(2):
        for dj in range(2):
            wgt = (fx if dj else 1.0 - fx) * (fy if di else 1.0 - fy)
            if wgt > 0.0:
                zs = 1.0 if lit else np.float64(depth[fu, np.uint64(i0 + di), np.uint64(j0 + dj)])
                _add_compares(out, ku, biases, zr, zs, wgt)


@nb.njit(cache=True, inline="always")
def _add_compares(out, ku, biases, zr, zs, weight):
    """out[ku, b] += weight where receiver depth zr − biases[b] ≤ stored depth zs (LEQUAL)."""
    for b in range(biases.shape[0]):
        if zr - biases[b] <= zs:
            out[ku, b] += weight


@nb.njit(cache=True, parallel=True)
def _lookup(pos, nrm, kind, vp, depth, origin, texel_scale, biases, normal_offset, offsets, scale, plane,
            bilinear, out):
    """Shadow factors of each fragment for each bias.

    pos (K, 3) float64 world positions; nrm (K, 3) float64 unit geometric normals facing
    the light (zero: no normal offset); vp (F, 4, 4); depth (F, R, R) float32; origin
    (3,) light position; biases (B,) float64; offsets (S, 2) float64 PCF sample offsets
    in texels (column, row); plane: compare each sample's receiver-plane depth (module
    notes); bilinear: each sample is a LINEAR depth compare of 2 × 2 texels; out (K, B)
    float32 ← mean over the S samples of [z_receiver − bias ≤ z_stored] (bilinear: its
    weighted four). Projection and fetch are shared by the biases."""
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
            f = major_face(vx, vy, vz)
            ma, sc, tc = face_axes(f, vx, vy, vz)
            if not ma > 0.0:
                for b in range(n_b):
                    out[ku, b] = 1.0
                continue
            step = 2.0 * ma / r  # one texel along sc / tc at this point
            for i in range(n_s):
                # The sample's direction: p's, moved in this face by the offset (column
                # +1 → s + 1/R, row +1 → t − 1/R). Its major axis picks its face, and
                # there it is compared with p's own depth in that face — within a face
                # exactly the usual PCF; across a seam the usual PCF of the next face,
                # whose polygon offset matches its own depth slopes (no seam).
                a = sc + offsets[i, 0] * step
                c = tc - offsets[i, 1] * step
                wx, wy, wz = face_point(f, ma, a, c)
                if bilinear:  # the 2 × 2 texels around the sample in its face, compared, weighted
                    f2, s2, t2 = direction_st(wx, wy, wz)
                    xs, ys = s2 * r - 0.5, (1.0 - t2) * r - 0.5
                    j0, i0 = math.floor(xs), math.floor(ys)
                    fx, fy = xs - j0, ys - i0
                    if not plane and 0 <= j0 and j0 + 1 < r and 0 <= i0 and i0 + 1 < r:
                        _add_face_quad(out, ku, biases, f2, int(j0), int(i0), fx, fy, px, py, pz, depth, vp, scale)
                        continue
                    for di in range(2):
                        for dj in range(2):
                            wgt = (fx if dj else 1.0 - fx) * (fy if di else 1.0 - fy)
                            if wgt > 0.0:
                                zr, zs = _cube_texel(f2, int(j0) + dj, int(i0) + di, r, px, py, pz, ox, oy, oz,
                                                     nrm[ku, 0], nrm[ku, 1], nrm[ku, 2], plane, depth, vp, scale)
                                _add_compares(out, ku, biases, zr, zs, wgt)
                    continue
                if plane and (offsets[i, 0] != 0.0 or offsets[i, 1] != 0.0):
                    # the receiver plane's point towards the centre of the texel w reads
                    f2, s2, t2 = direction_st(wx, wy, wz)
                    col = min(max(int(math.floor(s2 * r)), 0), r - 1)
                    row = min(max(int(math.floor((1.0 - t2) * r)), 0), r - 1)
                    zr, zs = _cube_texel(f2, col, row, r, px, py, pz, ox, oy, oz, nrm[ku, 0], nrm[ku, 1],
                                         nrm[ku, 2], True, depth, vp, scale)
                else:
                    zr, zs = _cube_sample(wx, wy, wz, px, py, pz, depth, vp, scale, r)
                _add_compares(out, ku, biases, zr, zs, 1.0)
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
                sx, sy = xw + offsets[i, 0], yw + offsets[i, 1]
                if bilinear:  # LINEAR compare: the 2 × 2 texels around (sx − ½, sy − ½)
                    j0, i0 = math.floor(sx - 0.5), math.floor(sy - 0.5)
                    fx, fy = sx - 0.5 - j0, sy - 0.5 - i0
                    for di in range(2):
                        for dj in range(2):
                            wgt = (fx if dj else 1.0 - fx) * (fy if di else 1.0 - fy)
                            if wgt > 0.0:
                                col, row = int(j0) + dj, int(i0) + di
                                zi = _flat_plane_depth(vp, r, col, row, zr, px, py, pz, nrm[ku, 0], nrm[ku, 1],
                                                       nrm[ku, 2], scale) if plane else zr
                                _add_compares(out, ku, biases, zi, _flat_texel(depth, r, col, row), wgt)
                    continue
                col = int(math.floor(sx))
                row = int(math.floor(sy))
                zi = zr
                if plane and (offsets[i, 0] != 0.0 or offsets[i, 1] != 0.0):
                    # the receiver plane's depth at the centre of the texel read
                    zi = _flat_plane_depth(vp, r, col, row, zr, px, py, pz, nrm[ku, 0], nrm[ku, 1], nrm[ku, 2], scale)
                # outside the map: the border, depth 1 (CLAMP_TO_BORDER)
                _add_compares(out, ku, biases, zi, _flat_texel(depth, r, col, row), 1.0)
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
           quantize_receiver: bool = False, work=None, receiver_plane: bool = False,
           pcf_filter: str = "nearest") -> np.ndarray:
    """Shadow factors (1 = lit) of world points `position` (K, 3): (K,) float32 for a
    scalar `bias`, (B, K) float32 for a 1-D array of B biases (one pass: the projection
    and texel fetches are shared, only the compares repeat).

    normal: (K, 3) unit geometric normals, used (flipped towards the light) for the
    normal offset and the receiver plane; bias in window-depth units; normal_offset in
    texels; pcf odd ≥ 1; receiver_plane: each sample compares the receiver plane's depth
    there (module notes; needs `normal`); pcf_filter: "nearest" or "bilinear" (each
    sample a LINEAR depth compare of 2 × 2 texels, one tap);
    quantize_receiver: round the receiver's depth to the map's format too (else it stays
    float32, as GL's D_ref does); work: a frame.Work that counts the texture taps (one
    per PCF sample and point, docs/work.md; the B compares of one tap count once)."""
    pos = np.ascontiguousarray(position, np.float64).reshape(-1, 3)
    biases = np.atleast_1d(np.asarray(bias, np.float64))
    if biases.ndim != 1 or not np.all(np.isfinite(biases)):
        raise TechniqueError("bias must be a finite number or a 1-D array of them")
    if pcf_filter not in PCF_FILTERS:
        raise TechniqueError(f"pcf_filter must be one of {', '.join(PCF_FILTERS)}, got {pcf_filter!r}")
    bilinear = pcf_filter == "bilinear"
    if receiver_plane and normal is None:
        raise TechniqueError("receiver_plane needs the receivers' normals")
    if normal is None or (normal_offset == 0.0 and not receiver_plane):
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
    offsets = pcf_offsets(pcf, pcf_poisson)
    if work is not None:
        work.add(texture_taps=len(pos) * len(offsets))
    if len(pos):
        _lookup(pos, nrm, sm.kind, sm.view_proj, sm.depth, sm.origin, sm.texel_scale, biases,
                float(normal_offset), offsets, scale, bool(receiver_plane) and (len(offsets) > 1 or bilinear),
                bilinear, out)
    if np.ndim(bias) == 0:
        return out[:, 0].copy()
    return np.ascontiguousarray(out.T)


def check_pcf(params: dict) -> None:
    """TechniqueError (parameter 'pcf') unless the PCF kernel side is odd: the schema's
    bounds cannot say so (a technique's `check`)."""
    if params["pcf"] % 2 == 0:
        raise TechniqueError(f"parameter 'pcf': must be odd, got {params['pcf']}", "pcf")


def kernel_text(params: dict) -> str:
    """The filter of a parameter set (pcf, pcf_poisson), for pass reasons."""
    linear = params.get("pcf_filter") == "bilinear"
    if params["pcf"] == 1:
        return "one bilinear (2×2) compare" if linear else "one compare"
    each = ", bilinear compares" if linear else ""
    if params["pcf_poisson"]:
        return f"16-sample Poisson PCF, radius {params['pcf'] / 2:g} texels{each}"
    return f"{params['pcf']}×{params['pcf']} PCF{each}"


def lookup_reason(sm: ShadowMap, params: dict, bias_text: str) -> str:
    """The pass reason of a lookup in `sm` with the lookup parameters of `params`
    (LOOKUP_KEYS and depth_format); bias_text: how the bias is shown."""
    return (f"light {sm.light}: {KIND_NAMES[sm.kind]} map, {kernel_text(params)}"
            f"{' at receiver-plane depths' if params.get('receiver_plane') and params['pcf'] > 1 else ''}, "
            f"bias {bias_text}, normal_offset {params['normal_offset']:g} texels"
            + ("" if params["quantize_receiver"] or params["depth_format"] == "float32"
               else ", receiver depth not quantized"))
