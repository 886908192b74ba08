"""Perceptual difference maps of two images, per pixel: CIEDE2000 (via CIELab from
linear Rec.709, colour-science) and FLIP (flip-evaluator). harness.metrics averages
them over the pixels each metric counts (docs/metrics.md).

Images are (H, W) or (H, W, 3) float arrays, row 0 at the top; colour is linear
Rec.709 RGB; argument order is always (test, reference, ...).
"""
from __future__ import annotations

import flip_evaluator
import numpy as np

import colour

_REC709_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
# flip-evaluator exits the process when the reference's peak luminance is below
# float32 epsilon (its start exposure exceeds its stop exposure); below this peak we
# choose the exposure range ourselves (see `flip_map`).
_FLIP_MIN_PEAK = 1e-6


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


def _peak_luminance(x: np.ndarray) -> float:
    return float((x @ _REC709_LUMINANCE).max())


def _hdr_exposures(test: np.ndarray, reference: np.ndarray) -> dict | None:
    """FLIP parameters for HDR: {} (FLIP's own exposures from the reference) unless the
    reference is black (peak luminance < 1e-6), then the exposures FLIP picks for the
    test image; None when both are black (their FLIP error is taken as 0)."""
    if _peak_luminance(reference) >= _FLIP_MIN_PEAK:
        return {}
    if _peak_luminance(test) < _FLIP_MIN_PEAK:
        return None
    _, _, params = flip_evaluator.evaluate(test, test, "HDR", applyMagma=False,
                                           computeMeanError=False, parameters={})
    return {k: params[k] for k in ("startExposure", "stopExposure", "numExposures")}


def flip_map(test, reference, mode: str = "HDR") -> np.ndarray:
    """Per-pixel FLIP error, float32 (H, W), of (H, W[, 3]) images via flip-evaluator.

    mode "HDR": linear RGB, clipped to >= 0; FLIP's default exposure range (from
    the reference) unless the reference is black, see `_hdr_exposures`.
    mode "LDR": sRGB-encoded values, clipped to [0, 1].
    Raises ValueError for mismatched shapes, an unknown mode or non-finite values.
    """
    if mode not in ("HDR", "LDR"):
        raise ValueError(f"FLIP mode must be 'HDR' or 'LDR', got {mode!r}")
    t, r = image_pair(test, reference)
    t, r = _flip_input(t, mode, "test"), _flip_input(r, mode, "reference")
    params = _hdr_exposures(t, r) if mode == "HDR" else {}
    if params is None:
        return np.zeros(t.shape[:2], np.float32)
    emap, _, _ = flip_evaluator.evaluate(r, t, mode, applyMagma=False,
                                         computeMeanError=False, parameters=params)
    return np.asarray(emap, dtype=np.float32).reshape(t.shape[:2])
