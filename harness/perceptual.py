"""Perceptual difference maps of two images, per pixel: CIEDE2000 (via CIELab from
linear Rec.709, colour-science) and FLIP (flip-evaluator). harness.metrics averages
them over the pixels each metric counts (docs/metrics.md).

Images are (H, W) or (H, W, 3) float arrays, row 0 at the top; colour is linear
Rec.709 RGB; argument order is always (test, reference, ...).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import flip_evaluator
import numpy as np

import colour

_REC709_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
# flip-evaluator exits the process when the reference's peak luminance is below
# float32 epsilon (its start exposure exceeds its stop exposure); below this peak
# luminance an image gives no exposure range (see `hdr_exposure_range`).
_FLIP_MIN_PEAK = 1e-6

#: penumbra's HDR-FLIP tone mapper (FLIP's default; docs/metrics.md, "FLIP's exposure range").
FLIP_TONEMAPPER = "aces"
# HDR-FLIP's tone curves T(x) = (a x² + b x + c) / (d x² + e x + f), as (a, b, c, d, e, f)
# (the HDR-FLIP paper; flip-evaluator's table). ACES carries FLIP's 0.6 pre-exposure.
_TONE_CURVES = {
    "reinhard": (0.0, 1.0, 0.0, 0.0, 1.0, 1.0),
    "aces": (0.6 * 0.6 * 2.51, 0.6 * 0.03, 0.0, 0.6 * 0.6 * 2.43, 0.6 * 0.59, 0.14),
    "hable": (0.231683, 0.013791, 0.0, 0.18, 0.3, 0.018),
}
# The tone-mapped value HDR-FLIP's automatic exposures aim for: the start exposure maps
# the peak luminance to it, the stop exposure the median luminance.
_FLIP_TARGET = 0.85
# flip-evaluator (v1.7) raises a median luminance of 0 to float32 epsilon.
_FLT_EPS = np.float32(np.finfo(np.float32).eps)

_log = logging.getLogger(__name__)

#: FLIP's viewing condition: flip-evaluator's default pixels per degree (a 0.7 m wide 4K
#: monitor seen from 0.7 m), which penumbra keeps.
FLIP_PPD = 67.0209


def flip_reach_px(ppd: float = FLIP_PPD) -> int:
    """How far, in pixels, one pixel's FLIP error sees: the larger radius of FLIP's two
    filters (the FLIP paper, Sections 4.1–4.2; flip-evaluator 1.7): the colour pipeline's
    spatial filter, radius ⌈3·√(b_max / (2π²))·ppd⌉ with its widest Gaussian's b_max =
    0.04 (10 px at 67 ppd), and the feature detectors' Gaussian, σ = ½·0.082·ppd and
    radius ⌈3σ⌉ (9 px)."""
    spatial = math.ceil(3.0 * math.sqrt(0.04 / (2.0 * math.pi**2)) * ppd)
    feature = math.ceil(3.0 * 0.5 * 0.082 * ppd)
    return max(spatial, feature)


def content_window(test: np.ndarray, reference: np.ndarray, reach: int) -> tuple[slice, slice] | None:
    """The rows and columns FLIP has to evaluate for two (H, W, 3) images, or None when
    that is all of them: the bounding box of the pixels that are not black in either,
    grown by `reach`. Outside it both images are black for `reach` pixels around, so
    every filter FLIP applies there sums zeros and the error is exactly 0; inside, every
    tap a pixel's filters take is in the window or is black, as it is beyond the window's
    edge (FLIP clamps to the edge, and the edge pixels are black) — the window's map is
    the whole map's, bit for bit."""
    lit = (test > 0).any(axis=2) | (reference > 0).any(axis=2)
    rows, cols = np.flatnonzero(lit.any(axis=1)), np.flatnonzero(lit.any(axis=0))
    h, w = lit.shape
    if rows.size == 0:
        return slice(0, 0), slice(0, 0)
    y0, y1 = max(0, rows[0] - reach), min(h, rows[-1] + 1 + reach)
    x0, x1 = max(0, cols[0] - reach), min(w, cols[-1] + 1 + reach)
    if (y1 - y0) * (x1 - x0) == h * w:
        return None
    return slice(int(y0), int(y1)), slice(int(x0), int(x1))


@dataclass(frozen=True)
class ExposureRange:
    """An HDR-FLIP exposure range: `count` exposures, log2 steps from `start` to `stop`
    (FLIP's c_start, c_stop). `source` says which pixels it came from: "valid" (the
    reference's valid pixels), "reference" (all of the reference's) or "test" (a black
    reference: the test image's)."""

    start: float
    stop: float
    count: int
    source: str = "valid"

    def parameters(self) -> dict:
        """flip-evaluator's `parameters` entries for this range."""
        return {"startExposure": self.start, "stopExposure": self.stop, "numExposures": self.count}


def _tone_target(tonemapper: str) -> np.float32:
    """x* > 0 with T(x*) = 0.85 for the tone curve T: the larger root of
    (a − 0.85 d) x² + (b − 0.85 e) x + (c − 0.85 f) = 0 (float32, as flip-evaluator)."""
    a, b, c, d, e, f = (np.float32(v) for v in _TONE_CURVES[tonemapper])
    t = np.float32(_FLIP_TARGET)
    qa, qb, qc = a - t * d, b - t * e, c - t * f
    if qa == 0:
        return -qc / qb
    half = np.float32(-0.5) * (qb / qa)
    return half + np.sqrt(half * half - qc / qa)


def _luminance32(x: np.ndarray) -> np.ndarray:
    """Rec.709 luminance (H, W) of a float32 (H, W, 3) image, in float32 as FLIP sums it."""
    w = _REC709_LUMINANCE.astype(np.float32)
    return x[..., 0] * w[0] + x[..., 1] * w[1] + x[..., 2] * w[2]


def exposure_range_of(luminance, tonemapper: str = FLIP_TONEMAPPER, source: str = "valid") -> ExposureRange | None:
    """HDR-FLIP's automatic exposure range for these luminances (any shape), or None
    when there are none or their peak is below 1e-6:

        x*    = the input luminance the tone curve maps to 0.85
        start = log2(x* / Y_max),  stop = log2(x* / max(Y_median, float32 eps)),
        count = max(2, ceil(stop − start)),

    Y_median the ⌊n/2⌋-th smallest (0-based) of the n values — flip-evaluator's formula
    (v1.7), which it applies to every pixel of the reference."""
    y = np.asarray(luminance, np.float32).ravel()
    if y.size == 0 or not float(y.max()) >= _FLIP_MIN_PEAK:
        return None
    x_star = _tone_target(tonemapper)
    peak = y.max()
    median = max(np.partition(y, y.size // 2)[y.size // 2], _FLT_EPS)
    start, stop = np.log2(x_star / peak), np.log2(x_star / median)
    count = max(2, int(np.ceil(stop - start)))
    return ExposureRange(float(start), float(stop), count, source)


def hdr_exposure_range(reference, valid=None, test=None, tonemapper: str = FLIP_TONEMAPPER) -> ExposureRange | None:
    """penumbra's HDR-FLIP exposure range for a reference (H, W[, 3]): FLIP's own formula
    (`exposure_range_of`) over the reference's `valid` pixels ((H, W) bool) that are not
    black (luminance > 0); None: every pixel, which is FLIP's automatic choice. It depends on the reference and the mask
    alone, so every test image against one reference gets the same range — except when
    the reference is black on them: then all of the reference's pixels, and when it is
    black everywhere, the test image's (when given). None: no range (all black)."""
    r = _as_rgb(np.clip(np.asarray(reference, np.float32), 0.0, None))
    lum = _luminance32(r)
    if valid is not None:
        valid = np.asarray(valid, bool)
        if valid.shape != lum.shape:
            raise ValueError(f"valid has shape {valid.shape}, the images are {lum.shape}")
        # black pixels (hard shadows lit by no other light) look the same at every
        # exposure: the median is of those that are not, as the background is left out
        found = exposure_range_of(lum[valid & (lum > 0)], tonemapper, "valid")
        if found is not None:
            return found
    found = exposure_range_of(lum, tonemapper, "reference")
    if found is not None or test is None:
        return found
    t = _as_rgb(np.clip(np.asarray(test, np.float32), 0.0, None))
    return exposure_range_of(_luminance32(t), tonemapper, "test")


def image_pair(test, reference) -> tuple[np.ndarray, np.ndarray]:
    """Two float64 images of the same (H, W) or (H, W, 3) shape."""
    t = np.asarray(test, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    if t.shape != r.shape:
        raise ValueError(f"test has shape {t.shape}, reference has shape {r.shape}")
    if not (t.ndim == 2 or (t.ndim == 3 and t.shape[2] == 3)):
        raise ValueError(f"images must be (H, W) or (H, W, 3), got shape {t.shape}")
    return t, r


def _as_rgb(x: np.ndarray) -> np.ndarray:
    """(H, W) → (H, W, 3) grey; (H, W, 3) unchanged."""
    return np.repeat(x[:, :, None], 3, axis=2) if x.ndim == 2 else x


def lab_from_linear(rgb) -> np.ndarray:
    """CIELab (..., 3) of linear Rec.709 RGB (..., 3), via colour-science.

    Negative values are clipped to 0. White point D65 (the Rec.709 white); RGB is
    taken as relative colorimetry, so luminance Y = 1.0 maps to L* = 100 (HDR
    values above 1 give L* > 100). No chromatic adaptation.
    """
    cs = colour.RGB_COLOURSPACES["ITU-R BT.709"]
    rgb = np.clip(np.asarray(rgb, dtype=np.float64), 0.0, None)
    with colour.domain_range_scale("reference"):
        xyz = colour.RGB_to_XYZ(rgb, cs, apply_cctf_decoding=False)
        return colour.XYZ_to_Lab(xyz, cs.whitepoint)


def de2000_map(test: np.ndarray, reference: np.ndarray, counted: np.ndarray) -> np.ndarray:
    """(H, W) CIEDE2000 (colour.difference.delta_E_CIE2000) at counted pixels, 0 elsewhere."""
    out = np.zeros(counted.shape)
    if counted.any():
        t, r = _as_rgb(test)[counted], _as_rgb(reference)[counted]
        out[counted] = colour.difference.delta_E_CIE2000(lab_from_linear(t), lab_from_linear(r))
    return out


def _flip_input(x: np.ndarray, mode: str, name: str) -> np.ndarray:
    """A contiguous float32 (H, W, 3) array flip-evaluator accepts (it exits the
    process on bad input): finite, clipped to >= 0 (HDR) or to [0, 1] (LDR)."""
    x = _as_rgb(x).astype(np.float32)
    if x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"FLIP needs a non-empty image, {name} has shape {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"FLIP needs finite values; {name} has NaN or inf (or exceeds float32)")
    return np.ascontiguousarray(np.clip(x, 0.0, 1.0 if mode == "LDR" else None))


def flip_evaluate(test, reference, mode: str = "HDR", valid=None) -> tuple[np.ndarray, ExposureRange | None]:
    """(per-pixel FLIP error, float32 (H, W); the HDR exposure range it used, None in
    LDR mode or when both images are black) of (H, W[, 3]) images via flip-evaluator.

    mode "HDR": linear RGB, clipped to >= 0; the exposure range is penumbra's
    (`hdr_exposure_range`: FLIP's formula over the reference's `valid` pixels, (H, W)
    bool; None: every pixel), passed to FLIP explicitly. Two black images: error 0.
    mode "LDR": sRGB-encoded values, clipped to [0, 1]; `valid` is not used.
    Raises ValueError for mismatched shapes, an unknown mode or non-finite values.
    """
    if mode not in ("HDR", "LDR"):
        raise ValueError(f"FLIP mode must be 'HDR' or 'LDR', got {mode!r}")
    t, r = image_pair(test, reference)
    t, r = _flip_input(t, mode, "test"), _flip_input(r, mode, "reference")
    exposures, params = None, {}
    if mode == "HDR":
        exposures = hdr_exposure_range(r, valid, test=t)
        if exposures is None:
            return np.zeros(t.shape[:2], np.float32), None
        params = exposures.parameters()
        _log.debug("HDR-FLIP: %d exposures, %.3f to %.3f (from the %s pixels)",
                   exposures.count, exposures.start, exposures.stop, exposures.source)
    return _evaluate_window(t, r, mode, params), exposures


def _evaluate_window(t: np.ndarray, r: np.ndarray, mode: str, params: dict) -> np.ndarray:
    """flip-evaluator's map (H, W) float32 of float32 (H, W, 3) images, evaluated on
    their `content_window` only (the rest of the map is 0: the images are black there)."""
    window = content_window(t, r, flip_reach_px())
    if window is None:
        return _flip_call(t, r, mode, params)
    out = np.zeros(t.shape[:2], np.float32)
    rows, cols = window
    if out[rows, cols].size:
        out[rows, cols] = _flip_call(np.ascontiguousarray(t[rows, cols]), np.ascontiguousarray(r[rows, cols]),
                                     mode, params)
    return out


def _flip_call(t: np.ndarray, r: np.ndarray, mode: str, params: dict) -> np.ndarray:
    emap, _, _ = flip_evaluator.evaluate(r, t, mode, applyMagma=False, computeMeanError=False, parameters=params)
    return np.asarray(emap, dtype=np.float32).reshape(t.shape[:2])


def flip_map(test, reference, mode: str = "HDR", valid=None) -> np.ndarray:
    """Per-pixel FLIP error, float32 (H, W): `flip_evaluate` without the range."""
    return flip_evaluate(test, reference, mode, valid)[0]
