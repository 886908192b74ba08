"""Error metrics: a rasterizer technique against Mitsuba ground truth.

The names and definitions are those of docs/metrics.md. Every metric
function is pure and returns a `Metric`: the value (NaN when no pixel qualifies;
empty sets never raise or warn), a float32 (H, W) map of each pixel's contribution
(0 where the pixel is not counted) and the number of pixels counted.

Conventions:

- Images are (H, W) or (H, W, 3) float arrays, row 0 at the top; colour is linear
  Rec.709 RGB. Masks are (H, W) arrays read as bool (nonzero = True).
- Distances are Euclidean between pixel centres, in pixels: pixel (i, j) is within
  d of pixel (k, l) when (i - k)^2 + (j - l)^2 <= d^2. The image border is not a
  change of anything.
- A shadow factor is in [0, 1], 1 = lit; a technique "lights" a pixel when its
  shadow factor is >= 0.5 and "darkens" it otherwise.
- Argument order is always (test, reference, ...).

The per-pixel perceptual maps the colour metrics average (CIEDE2000, FLIP) are
harness/perceptual.py's; it is imported by the functions that use it (colour-science and
flip-evaluator take about a second to import, and most callers need neither).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .metric_names import ENV_NAMES, HARD_SHADOW_NAMES, SOFT_SHADOW_NAMES  # noqa: F401 (m.ENV_NAMES, …)

# relMSE regularizer: (t - r)^2 / (r^2 + RELMSE_EPS), so near-black pixels do not dominate.
RELMSE_EPS = 1e-2
# Soft-shadow classes by area-light visibility fraction V.
UMBRA_MAX_V = 0.02  # umbra: V <= 0.02
LIT_MIN_V = 0.98  # fully lit: V >= 0.98; penumbra: 0.02 < V < 0.98


@dataclass(frozen=True, eq=False)
class Metric:
    """One metric's result.

    value: the metric (NaN when no pixel qualifies).
    error_map: float32 (H, W), each pixel's contribution, 0 where not counted.
    count: the number of pixels the metric was computed over.
    """

    value: float
    error_map: np.ndarray
    count: int


# ----------------------------------------------------------------------------- helpers


def _mask(m, shape: tuple[int, int], name: str) -> np.ndarray:
    """`m` as an (H, W) bool array, or all True when None."""
    if m is None:
        return np.ones(shape, bool)
    m = np.asarray(m)
    if m.shape != shape:
        raise ValueError(f"{name} has shape {m.shape}, expected {shape}")
    return m.astype(bool)


def _field(x, name: str) -> np.ndarray:
    """`x` as a float64 (H, W) array."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"{name} must be (H, W), got shape {x.shape}")
    return x


def _per_pixel(x: np.ndarray) -> np.ndarray:
    """(H, W, 3) → (H, W) mean over channels; (H, W) unchanged."""
    return x.mean(axis=2) if x.ndim == 3 else x


def _mean_metric(per_pixel: np.ndarray, counted: np.ndarray, root: bool = False) -> Metric:
    """Mean of `per_pixel` (H, W) over `counted` (sqrt of it when `root`)."""
    count = int(counted.sum())
    error_map = np.where(counted, per_pixel, 0.0).astype(np.float32)
    if count == 0:
        return Metric(math.nan, error_map, 0)
    value = float(per_pixel[counted].mean())
    return Metric(math.sqrt(value) if root else value, error_map, count)


def _offsets(radius: float) -> list[tuple[int, int]]:
    """Nonzero integer offsets (dy, dx) with dy^2 + dx^2 <= radius^2."""
    if not (math.isfinite(radius) and radius >= 0):
        raise ValueError(f"distance must be finite and >= 0, got {radius}")
    r = int(math.floor(radius))
    r2 = radius * radius
    return [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1)
            if (dy or dx) and dy * dy + dx * dx <= r2]


def _near_change(labels: np.ndarray, radius: float, consider: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: pixels p with a pixel q, |p - q| <= radius, where labels differ.

    With `consider`, both p and q must be considered. Cost O(radius^2 * H * W)."""
    h, w = labels.shape
    ok = np.ones((h, w), bool) if consider is None else consider
    out = np.zeros((h, w), bool)
    for dy, dx in _offsets(radius):
        if abs(dy) >= h or abs(dx) >= w:
            continue
        p = (slice(max(0, -dy), h - max(0, dy)), slice(max(0, -dx), w - max(0, dx)))
        q = (slice(max(0, dy), h + min(0, dy)), slice(max(0, dx), w + min(0, dx)))
        out[p] |= (labels[p] != labels[q]) & ok[p] & ok[q]
    return out


# ----------------------------------------------------------------------------- masks


def valid_mask(raster_object_id, oracle_object_id, facing=None, edge_px: int = 1) -> np.ndarray:
    """Valid pixels: (H, W) bool.

    raster_object_id, oracle_object_id: (H, W) int, the object seen at each pixel
    centre by the rasterizer and by the Mitsuba oracle (< 0: nothing).
    facing: optional (H, W) bool, the surface faces the light.
    A pixel is valid when both ids agree and are >= 0, it faces the light (where
    `facing` is given), and no pixel within `edge_px` (Euclidean) has a different
    object id in either id image (a geometric edge). edge_px=0 keeps edges.
    """
    rid = np.asarray(raster_object_id)
    oid = np.asarray(oracle_object_id)
    if rid.ndim != 2 or rid.shape != oid.shape:
        raise ValueError(f"object id images must be (H, W) of one shape, got {rid.shape} and {oid.shape}")
    valid = (rid == oid) & (rid >= 0) & _mask(facing, rid.shape, "facing")
    edge = _near_change(rid, edge_px) | _near_change(oid, edge_px)
    return valid & ~edge


#: The boundary band's width (pixels) the records' metrics use.
BAND_PX = 2.0


def picture_band(visibility, valid=None, band_px: float = BAND_PX) -> np.ndarray:
    """`boundary_band` of a visibility picture as the report and `compare --out` read it:
    (H, W) float, > 0.5 lit, NaN shadowed."""
    return boundary_band(np.nan_to_num(visibility, nan=0.0) > 0.5, band_px, valid)


def boundary_band(reference_lit, band_px: float = BAND_PX, valid=None) -> np.ndarray:
    """Boundary band: (H, W) bool.

    reference_lit: (H, W) bool reference visibility. A pixel is in the band when a
    pixel with the other visibility lies within `band_px` (Euclidean, pixel centres).
    With `valid` ((H, W) bool), only changes between two valid pixels count, so
    the band holds valid pixels only. A vertical boundary with band_px=2 gives two
    columns on each side.
    """
    lit = np.asarray(reference_lit).astype(bool)
    if lit.ndim != 2:
        raise ValueError(f"reference_lit must be (H, W), got shape {lit.shape}")
    consider = None if valid is None else _mask(valid, lit.shape, "valid")
    return _near_change(lit, band_px, consider)


# ----------------------------------------------------------------------------- hard shadows


def _misclassified(shadow: np.ndarray, lit: np.ndarray) -> np.ndarray:
    """(H, W) bool: technique's class (shadow >= 0.5 = lit) differs from the reference.

    A non-finite shadow factor is always misclassified."""
    with np.errstate(invalid="ignore"):
        return ((shadow >= 0.5) != lit) | ~np.isfinite(shadow)


def _hard_inputs(shadow, reference_lit, valid, band_px):
    s = _field(shadow, "shadow")
    lit = _mask(reference_lit, s.shape, "reference_lit")
    ok = _mask(valid, s.shape, "valid")
    band = boundary_band(lit, band_px, ok)
    return _misclassified(s, lit), lit, ok, band


def _rate(wrong: np.ndarray, counted: np.ndarray) -> Metric:
    return _mean_metric(wrong.astype(np.float64), counted)


def acne_rate(shadow, reference_lit, valid=None, band_px: float = 2.0) -> Metric:
    """`acne_rate`: share of reference-lit valid pixels outside the band that the
    technique darkens (shadow < 0.5).

    shadow: (H, W) float technique shadow factor; reference_lit: (H, W) bool exact
    oracle visibility; valid: (H, W) bool (None: every pixel). Error map: 1 where acne.
    """
    wrong, lit, ok, band = _hard_inputs(shadow, reference_lit, valid, band_px)
    return _rate(wrong, ok & ~band & lit)


def leak_rate(shadow, reference_lit, valid=None, band_px: float = 2.0) -> Metric:
    """`leak_rate`: share of reference-shadowed valid pixels outside the band that the
    technique lights (shadow >= 0.5). Arguments as `acne_rate`."""
    wrong, lit, ok, band = _hard_inputs(shadow, reference_lit, valid, band_px)
    return _rate(wrong, ok & ~band & ~lit)


def edge_error(shadow, reference_lit, valid=None, band_px: float = 2.0) -> Metric:
    """`edge_error`: share of valid pixels inside the band whose class (shadow >= 0.5
    = lit) differs from the reference. Arguments as `acne_rate`."""
    wrong, _, ok, band = _hard_inputs(shadow, reference_lit, valid, band_px)
    return _rate(wrong, ok & band)


def acne_mae(shadow, reference_lit, valid=None, band_px: float = 2.0) -> Metric:
    """`acne_mae`: mean darkening 1 − s over the pixels `acne_rate` counts (reference-lit,
    valid, outside the band). Unlike the rate it sees partial darkening (a PCF or
    filtered map's 0.7 on a lit floor). Arguments as `acne_rate`; error map: 1 − s."""
    s = _field(shadow, "shadow")
    _, lit, ok, band = _hard_inputs(s, reference_lit, valid, band_px)
    return _mean_metric(np.clip(1.0 - s, 0.0, 1.0), ok & ~band & lit)


def leak_mae(shadow, reference_lit, valid=None, band_px: float = 2.0) -> Metric:
    """`leak_mae`: mean light s over the pixels `leak_rate` counts (reference-shadowed,
    valid, outside the band). Arguments as `acne_rate`; error map: s."""
    s = _field(shadow, "shadow")
    _, lit, ok, band = _hard_inputs(s, reference_lit, valid, band_px)
    return _mean_metric(np.clip(s, 0.0, 1.0), ok & ~band & ~lit)


def hard_shadow_metrics(shadow, reference_lit, valid=None, band_px: float = 2.0) -> dict[str, Metric]:
    """`acne_rate`, `leak_rate`, `acne_mae`, `leak_mae`, `edge_error` with one band
    computation."""
    s = _field(shadow, "shadow")
    wrong, lit, ok, band = _hard_inputs(s, reference_lit, valid, band_px)
    lit_out, dark_out = ok & ~band & lit, ok & ~band & ~lit
    return {
        "acne_rate": _rate(wrong, lit_out),
        "leak_rate": _rate(wrong, dark_out),
        "acne_mae": _mean_metric(np.clip(1.0 - s, 0.0, 1.0), lit_out),
        "leak_mae": _mean_metric(np.clip(s, 0.0, 1.0), dark_out),
        "edge_error": _rate(wrong, ok & band),
    }


# ----------------------------------------------------------------------------- soft shadows


def _soft_inputs(shadow, visibility, valid):
    s = _field(shadow, "shadow")
    v = _field(visibility, "visibility")
    if v.shape != s.shape:
        raise ValueError(f"shadow has shape {s.shape}, visibility has shape {v.shape}")
    return s, v, _mask(valid, s.shape, "valid")


def _penumbra(v: np.ndarray) -> np.ndarray:
    return (v > UMBRA_MAX_V) & (v < LIT_MIN_V)


def penumbra_mae(shadow, visibility, valid=None) -> Metric:
    """`penumbra_mae`: mean |s - V| over valid pixels with 0.02 < V < 0.98.

    shadow: (H, W) float technique shadow factor; visibility: (H, W) float area-light
    visibility fraction V in [0, 1]; valid: (H, W) bool (None: every pixel).
    Error map: |s - V|. A NaN input in a counted pixel makes the value NaN.
    """
    s, v, ok = _soft_inputs(shadow, visibility, valid)
    return _mean_metric(np.abs(s - v), ok & _penumbra(v))


def penumbra_rmse(shadow, visibility, valid=None) -> Metric:
    """`penumbra_rmse`: sqrt of mean (s - V)^2 over valid 0.02 < V < 0.98.
    Error map: (s - V)^2 (the value is the sqrt of its mean)."""
    s, v, ok = _soft_inputs(shadow, visibility, valid)
    return _mean_metric((s - v) ** 2, ok & _penumbra(v), root=True)


def umbra_error(shadow, visibility, valid=None) -> Metric:
    """`umbra_error`: mean |s - V| over valid pixels with V <= 0.02."""
    s, v, ok = _soft_inputs(shadow, visibility, valid)
    return _mean_metric(np.abs(s - v), ok & (v <= UMBRA_MAX_V))


def lit_error(shadow, visibility, valid=None) -> Metric:
    """`lit_error`: mean |s - V| over valid pixels with V >= 0.98."""
    s, v, ok = _soft_inputs(shadow, visibility, valid)
    return _mean_metric(np.abs(s - v), ok & (v >= LIT_MIN_V))


def soft_shadow_metrics(shadow, visibility, valid=None) -> dict[str, Metric]:
    """`penumbra_mae`, `penumbra_rmse`, `umbra_error`, `lit_error`."""
    return {name: fn(shadow, visibility, valid) for name, fn in
            zip(SOFT_SHADOW_NAMES, (penumbra_mae, penumbra_rmse, umbra_error, lit_error))}


# ----------------------------------------------------------------------------- environment maps


def _env_inputs(test, reference, mask):
    from .perceptual import image_pair

    t, r = image_pair(test, reference)
    return t, r, _mask(mask, t.shape[:2], "mask")


def _relmse_map(t: np.ndarray, r: np.ndarray, eps: float) -> np.ndarray:
    return _per_pixel((t - r) ** 2 / (r * r + eps))


def env_rmse(test, reference, mask=None) -> Metric:
    """`env_rmse`: RMSE of linear RGB over the reflective pixels and their channels.

    test, reference: (H, W, 3) linear RGB; mask: (H, W) bool reflective pixels.
    Error map: per-pixel mean over channels of (t - r)^2 (value = sqrt of its mean).
    """
    t, r, m = _env_inputs(test, reference, mask)
    return _mean_metric(_per_pixel((t - r) ** 2), m, root=True)


def env_relmse(test, reference, mask=None) -> Metric:
    """`env_relmse`: mean over reflective pixels and channels of (t - r)^2 / (r^2 + 1e-2)
    (epsilon = RELMSE_EPS = 1e-2). Error map: per-pixel channel mean of that ratio."""
    t, r, m = _env_inputs(test, reference, mask)
    return _mean_metric(_relmse_map(t, r, RELMSE_EPS), m)


def env_de2000_mean(test, reference, mask=None) -> Metric:
    """`env_de2000_mean`: mean CIEDE2000 over reflective pixels (CIELab from linear
    Rec.709, D65, Y = 1 → L* = 100; see `perceptual.lab_from_linear`). Error map: ΔE00."""
    from .perceptual import de2000_map

    t, r, m = _env_inputs(test, reference, mask)
    return _mean_metric(de2000_map(t, r, m), m)


def _p95(de: np.ndarray, counted: np.ndarray) -> Metric:
    count = int(counted.sum())
    value = float(np.percentile(de[counted], 95)) if count else math.nan
    return Metric(value, de.astype(np.float32), count)


def env_de2000_p95(test, reference, mask=None) -> Metric:
    """`env_de2000_p95`: 95th percentile (numpy's linear interpolation) of CIEDE2000
    over reflective pixels. Error map: ΔE00."""
    from .perceptual import de2000_map

    t, r, m = _env_inputs(test, reference, mask)
    return _p95(de2000_map(t, r, m), m)


def env_flip(test, reference, mask=None, precomputed: np.ndarray | None = None) -> Metric:
    """`env_flip`: the HDR-FLIP map of the whole images, averaged over reflective pixels
    (FLIP is spatial, so unmasked neighbours still shape each pixel's error).
    precomputed: that map (H, W) float32 when the caller has it (a cache)."""
    from .perceptual import flip_map

    t, r, m = _env_inputs(test, reference, mask)
    fmap = flip_map(t, r, "HDR") if precomputed is None else precomputed
    return _mean_metric(np.asarray(fmap, np.float64), m)


def env_metrics(test, reference, mask=None, flip_precomputed: np.ndarray | None = None) -> dict[str, Metric]:
    """`env_rmse`, `env_relmse`, `env_de2000_mean`, `env_de2000_p95`, `env_flip`
    (flip_precomputed: the HDR-FLIP map of test against reference, if known)."""
    from .perceptual import de2000_map

    t, r, m = _env_inputs(test, reference, mask)
    de = de2000_map(t, r, m)
    return {
        "env_rmse": env_rmse(t, r, m),
        "env_relmse": env_relmse(t, r, m),
        "env_de2000_mean": _mean_metric(de, m),
        "env_de2000_p95": _p95(de, m),
        "env_flip": env_flip(t, r, m, flip_precomputed),
    }


# ----------------------------------------------------------------------------- whole image


def relmse(test, reference, mask=None, eps: float = RELMSE_EPS) -> Metric:
    """`relmse`: mean over pixels and channels of (t - r)^2 / (r^2 + eps), eps = 1e-2.

    test, reference: (H, W[, 3]) linear RGB; mask: optional (H, W) bool.
    Error map: per-pixel channel mean of that ratio.
    """
    t, r, m = _env_inputs(test, reference, mask)
    return _mean_metric(_relmse_map(t, r, eps), m)


def relmse_regions(test, reference, masks, eps: float = RELMSE_EPS) -> dict[str, Metric]:
    """name → `relmse` over each (H, W) bool mask of `masks` (a mapping), of one image
    pair: the per-pixel map is computed once, so each equals relmse(test, reference,
    mask) bit for bit (a record's relMSE by object: one map, not one per object)."""
    t, r, _ = _env_inputs(test, reference, None)
    per_pixel = _relmse_map(t, r, eps)
    return {name: _mean_metric(per_pixel, _mask(mask, per_pixel.shape, name)) for name, mask in masks.items()}


def psnr(test, reference, mask=None, peak: float | None = None) -> Metric:
    """`psnr` in dB: 10 log10(peak^2 / MSE), both images clipped to [0, peak].

    peak defaults to the reference's maximum over the counted pixels. MSE over
    pixels and channels. +inf when the clipped images agree; NaN when no pixel is
    counted or peak is not > 0. Error map: per-pixel channel mean squared error.
    """
    t, r, m = _env_inputs(test, reference, mask)
    if not m.any():
        return Metric(math.nan, np.zeros(m.shape, np.float32), 0)
    peak = float(r[m].max()) if peak is None else float(peak)
    if not (math.isfinite(peak) and peak > 0):
        return Metric(math.nan, np.zeros(m.shape, np.float32), int(m.sum()))
    se = _mean_metric(_per_pixel((np.clip(t, 0, peak) - np.clip(r, 0, peak)) ** 2), m)
    value = math.inf if se.value == 0 else 10.0 * math.log10(peak * peak / se.value)
    return Metric(value, se.error_map, se.count)


def flip(test, reference, mask=None, mode: str = "HDR", precomputed: np.ndarray | None = None) -> Metric:
    """`flip`: mean FLIP error (flip-evaluator) over the image, or over `mask`.

    test, reference: (H, W[, 3]); mode "HDR" for linear radiance, "LDR" for
    sRGB-encoded [0, 1] images (see `flip_map`). Error map: the FLIP map.
    precomputed: flip_map(test, reference, mode) when the caller has it (a cache).
    """
    from .perceptual import flip_map

    t, r, m = _env_inputs(test, reference, mask)
    fmap = flip_map(t, r, mode) if precomputed is None else precomputed
    return _mean_metric(np.asarray(fmap, np.float64), m)


# ----------------------------------------------------------------------------- noise


def noise_floor(mean_image, variance_image, mask=None, eps: float = RELMSE_EPS) -> float:
    """`noise_floor` of `relmse`: the reference's own expected relMSE.

    mean_image: (H, W[, 3]) the reference (mean of its estimates).
    variance_image: same shape, the variance *of that mean* per pixel and channel,
    i.e. already divided by the number of independent estimates (for k seeds:
    the unbiased sample variance across seeds / k).
    Returns mean over (masked) pixels and channels of variance / (mean^2 + eps);
    NaN when the mask is empty.
    """
    mean = np.asarray(mean_image, dtype=np.float64)
    var = np.asarray(variance_image, dtype=np.float64)
    if var.shape != mean.shape or mean.ndim not in (2, 3):
        raise ValueError(f"mean_image {mean.shape} and variance_image {var.shape} must be one (H, W[, 3]) shape")
    m = _mask(mask, mean.shape[:2], "mask")
    return _mean_metric(_per_pixel(var / (mean * mean + eps)), m).value


def within_noise(value, noise_floor: float, factor: float = 2.0) -> bool:
    """True when an error metric (lower is better) is <= factor × its noise floor.

    False when either number is None or NaN. Not meaningful for `psnr`."""
    if value is None or noise_floor is None:
        return False
    return bool(value <= factor * noise_floor)  # NaN compares False


def with_noise_flags(metrics: dict, noise_floors: dict, factor: float = 2.0) -> dict:
    """A copy of `metrics` (name → number) plus "within_noise": {name: bool} for each
    name that has a noise floor, e.g. {"relmse": 0.01, "within_noise": {"relmse": True}}."""
    out = dict(metrics)
    out["within_noise"] = {name: within_noise(metrics[name], floor, factor)
                           for name, floor in noise_floors.items() if name in metrics}
    return out


def summarize(metrics: dict[str, Metric]) -> dict[str, float | None]:
    """name → value for records; a non-finite value (NaN, or psnr's +inf) becomes
    None so the record is valid JSON."""
    return {name: (float(m.value) if math.isfinite(m.value) else None) for name, m in metrics.items()}
