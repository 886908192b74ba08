"""Viewable images from linear float arrays: sRGB PNGs, false-colour error maps,
colour bars and shadow-classification maps.

All inputs are numpy arrays; nothing here knows about scenes or renderers.
Shapes: images (H, W, 3) float (linear Rec.709), scalar fields (H, W) float,
masks (H, W) bool. Outputs of the colour functions are (H, W, 3) uint8 sRGB.
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
from PIL import Image, PngImagePlugin

from .files import write_atomic

#: How PNGs are made from linear values (stated in the report).
TONE_MAPPING = ("linear Rec.709 RGB clipped to [0, 1], then encoded with the sRGB OETF "
                "(IEC 61966-2-1); no exposure change and no tone curve; +Inf shown as white, "
                "NaN as black")

#: Rec.709 luminance weights (linear RGB).
LUMINANCE_WEIGHTS = np.array([0.2126, 0.7152, 0.0722], np.float64)

#: false_colour's colour map (matplotlib name) and its colour for NaN pixels.
COLOUR_MAP = "inferno"
NAN_COLOUR = (0, 160, 160)

#: shadow_classes palette (uint8 sRGB).
INVALID = (0, 0, 0)            # not a valid pixel (mask False)
LIT = (255, 255, 255)          # reference lit, technique lit, outside the band
SHADOWED = (72, 72, 72)        # reference shadowed, technique shadowed, outside the band
ACNE = (230, 25, 25)           # reference lit, technique dark (shadow < 0.5), outside the band
LEAK = (30, 90, 235)           # reference shadowed, technique lit, outside the band
BAND = (160, 160, 160)         # inside the boundary band, classified correctly
BAND_WRONG = (255, 170, 0)     # inside the boundary band, misclassified (edge_error)

SHADOW_LEGEND = (("acne (lit in the reference, dark here)", ACNE),
                 ("leak (shadowed in the reference, lit here)", LEAK),
                 ("boundary band, correct", BAND),
                 ("boundary band, wrong (edge error)", BAND_WRONG),
                 ("lit, correct", LIT),
                 ("shadowed, correct", SHADOWED),
                 ("not a valid pixel", INVALID))


# ----------------------------------------------------------------------------- sRGB


def srgb_encode(linear) -> np.ndarray:
    """Linear values (any shape) → sRGB-encoded uint8 of the same shape: clip to [0, 1]
    (so +Inf → 1, white, and −Inf → 0), NaN → 0 (black: an undefined value is shown as
    nothing, not as a light), sRGB OETF, round half to even. The one sRGB encoding of
    penumbra: the report's PNGs and `penumbra render --out x.png` (harness.images)."""
    x = np.nan_to_num(np.asarray(linear, dtype=np.float64), nan=0.0, posinf=1.0, neginf=0.0)
    x = np.clip(x, 0.0, 1.0)
    v = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.clip(np.rint(v * 255.0), 0, 255).astype(np.uint8)


def _check_image(a: np.ndarray, name: str) -> np.ndarray:
    if a.ndim == 2:
        return a
    if a.ndim == 3 and a.shape[2] in (3, 4):
        return a
    raise ValueError(f"{name} must be (H, W), (H, W, 3) or (H, W, 4), got shape {a.shape}")


def write_png(path, rgb, srgb_chunk: bool = False) -> Path:
    """Write an already display-encoded uint8 (H, W) / (H, W, 3) / (H, W, 4) array,
    atomically (the folder is made). `srgb_chunk` tags the file as sRGB (an sRGB chunk,
    rendering intent 0: perceptual). The one PNG writer of penumbra."""
    a = _check_image(np.asarray(rgb), "rgb")
    if a.dtype != np.uint8:
        raise ValueError(f"write_png wants uint8, got {a.dtype}")
    info = PngImagePlugin.PngInfo()
    if srgb_chunk:
        info.add(b"sRGB", b"\x00")
    image = Image.fromarray(np.ascontiguousarray(a))
    # zlib level 3: half the time of PIL's default 6, files ~3 % larger (a report's ~600 pictures)
    return write_atomic(path, lambda tmp: image.save(tmp, format="PNG", pnginfo=info, compress_level=3))


def srgb_png(path, linear) -> Path:
    """Write a linear (H, W, 3) (or (H, W) grey) float image as an sRGB PNG
    (see TONE_MAPPING). Returns the path."""
    a = _check_image(np.asarray(linear), "linear")
    if a.ndim == 3 and a.shape[2] == 4:
        a = a[..., :3]
    return write_png(path, srgb_encode(a))


def luminance(rgb) -> np.ndarray:
    """(H, W, 3) linear RGB → (H, W) float64 Rec.709 luminance; (H, W) passes through."""
    a = np.asarray(rgb, dtype=np.float64)
    if a.ndim == 2:
        return a
    if a.ndim != 3 or a.shape[2] < 3:
        raise ValueError(f"expected (H, W, 3), got shape {a.shape}")
    return a[..., :3] @ LUMINANCE_WEIGHTS


def abs_error(test, reference) -> np.ndarray:
    """(H, W) float64: luminance of the per-channel absolute difference |test − ref|."""
    t = np.asarray(test, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    if t.shape != r.shape:
        raise ValueError(f"test and reference differ in shape: {t.shape} vs {r.shape}")
    return luminance(np.abs(t - r))


# ----------------------------------------------------------------------------- false colour


@functools.lru_cache(maxsize=8)
def _lut(name: str = COLOUR_MAP) -> np.ndarray:
    """(256, 3) uint8 colour table of a matplotlib colour map (read-only: it is shared)."""
    from matplotlib import colormaps
    rgba = colormaps[name](np.linspace(0.0, 1.0, 256))
    lut = np.clip(np.rint(rgba[:, :3] * 255.0), 0, 255).astype(np.uint8)
    lut.flags.writeable = False
    return lut


def false_colour(err, vmax: float, cmap: str = COLOUR_MAP) -> np.ndarray:
    """False colour of a non-negative error field: (H, W) (any shape) → (..., 3) uint8.

    0 maps to the first colour of the map, values >= vmax to the last (the map is
    perceptually uniform, dark → bright, so brighter means larger); values are clipped
    to [0, vmax]; NaN → NAN_COLOUR; +Inf → the last colour. vmax must be > 0."""
    if not (isinstance(vmax, (int, float, np.floating, np.integer)) and math.isfinite(vmax) and vmax > 0):
        raise ValueError(f"vmax must be a finite number > 0, got {vmax!r}")
    e = np.asarray(err, dtype=np.float64)
    nan = np.isnan(e)
    t = np.clip(np.where(nan, 0.0, e) / float(vmax), 0.0, 1.0)
    idx = np.rint(t * 255.0).astype(np.intp)
    out = _lut(cmap)[idx]
    out[nan] = NAN_COLOUR
    return out


def colour_bar(width: int = 256, height: int = 12, cmap: str = COLOUR_MAP) -> np.ndarray:
    """(height, width, 3) uint8 horizontal colour bar, 0 on the left, vmax on the right."""
    ramp = np.broadcast_to(np.linspace(0.0, 1.0, width), (height, width))
    return false_colour(ramp, 1.0, cmap)


def error_vmax(errors, percentile: float = 99.0) -> float:
    """A shared scale for several error maps: the given percentile of their finite
    values (so a few outliers do not wash the maps out); 1e-6 at least."""
    finite = [np.asarray(e, np.float64)[np.isfinite(e)] for e in errors]
    finite = [f for f in finite if f.size]
    if not finite:
        return 1.0
    v = float(np.percentile(np.concatenate(finite), percentile))
    if not (v > 0):
        v = float(max(f.max() for f in finite))
    return v if v > 1e-6 else 1e-6


# ----------------------------------------------------------------------------- shadows


def _field(x, shape, name) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def _mask(x, shape, name) -> np.ndarray:
    """(H, W) bool of `x`; None: all True."""
    if x is None:
        return np.ones(shape, bool)
    a = np.asarray(x).astype(bool)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def shadow_classes(shadow, visibility, band, valid=None) -> np.ndarray:
    """Shadow-classification map, (H, W, 3) uint8.

    shadow: (H, W) float, the technique's shadow factor (>= 0.5 counts as lit; NaN/Inf
    always misclassified). visibility: (H, W) exact reference visibility, bool or float
    (> 0.5 counts as lit; NaN as shadowed). band: (H, W) bool, the boundary band — the
    metrics' (harness.metrics.boundary_band of that lit mask and `valid`), which the
    caller computes: this package defines no band of its own. valid: (H, W) bool or
    None (all valid).
    Colours: ACNE red, LEAK blue, BAND grey (BAND_WRONG orange where misclassified in
    the band), LIT white, SHADOWED dark grey, INVALID black — the same classes as the
    acne_rate / leak_rate / edge_error metrics."""
    s = np.asarray(shadow, dtype=np.float64)
    if s.ndim != 2:
        raise ValueError(f"shadow must be (H, W), got shape {s.shape}")
    vis = _field(visibility, s.shape, "visibility")
    lit = np.nan_to_num(vis, nan=0.0) > 0.5
    ok = _mask(valid, s.shape, "valid")
    with np.errstate(invalid="ignore"):
        wrong = ((s >= 0.5) != lit) | ~np.isfinite(s)
    if band is None:
        raise ValueError("band is required: the metrics' boundary band (harness.metrics.boundary_band)")
    band = _mask(band, s.shape, "band")
    out = np.empty(s.shape + (3,), np.uint8)
    out[:] = INVALID
    inside = ok & band
    outside = ok & ~band
    out[outside & lit & ~wrong] = LIT
    out[outside & ~lit & ~wrong] = SHADOWED
    out[outside & lit & wrong] = ACNE
    out[outside & ~lit & wrong] = LEAK
    out[inside & ~wrong] = BAND
    out[inside & wrong] = BAND_WRONG
    return out


def shadow_error(shadow, visibility, valid=None) -> np.ndarray:
    """(H, W) float64 |shadow − visibility| on valid pixels, NaN elsewhere (for soft
    shadows against the area-light visibility fraction)."""
    s = np.asarray(shadow, dtype=np.float64)
    vis = _field(visibility, s.shape, "visibility")
    err = np.abs(s - vis)
    if valid is not None:
        err = np.where(np.asarray(valid).astype(bool), err, np.nan)
    return err
