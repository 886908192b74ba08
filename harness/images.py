"""`penumbra render --out`'s image files: linear EXR or an sRGB PNG for viewing, chosen by
the suffix, written atomically.

What is the harness's here is the exposure and the choice of format; the encoding and
the writers are shared: the sRGB encoding and the PNG writer are reports.images' (PNG
tone mapping: linear radiance × 2^exposure, then `reports.images.srgb_encode` — clipped
to [0, 1], +Inf white, NaN black, the sRGB transfer function (IEC 61966-2-1); no other
operator), the EXR writer and the atomic write scenes.files'.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

IMAGE_SUFFIXES = (".png", ".exr")


def exposed(linear: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """(H, W, 3) linear float → (H, W, 3) uint8 sRGB after scaling by 2^exposure (stops)."""
    from reports.images import srgb_encode  # (the reports package loads matplotlib with it)

    return srgb_encode(np.asarray(linear) * (2.0**exposure))


def write_png(path, linear: np.ndarray, exposure: float = 0.0) -> None:
    """8-bit sRGB PNG of `linear` at `exposure`, tagged as sRGB (an sRGB chunk, rendering
    intent 0: perceptual)."""
    from reports.images import write_png as write_srgb_png

    write_srgb_png(path, exposed(linear, exposure), srgb_chunk=True)


def write_image(path, linear: np.ndarray, exposure: float = 0.0) -> None:
    """By suffix: .exr (linear float32) or .png (sRGB, exposure in stops); makes the
    folder."""
    suffix = Path(path).suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise ValueError(f"{path}: output must end in .png or .exr")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".exr":
        from scenes.files import write_exr

        write_exr(path, linear)
    else:
        write_png(path, linear, exposure)


def statistics(linear: np.ndarray) -> dict:
    """Numbers of a linear (H, W, 3) image: size, per-channel and luminance (Rec.709)
    min / mean / median / max over the finite values, and how many values are NaN, ±Inf
    or negative. JSON-ready."""
    a = np.asarray(linear, np.float64)
    finite = np.isfinite(a)

    def summary(x: np.ndarray) -> dict:
        x = x[np.isfinite(x)]
        if not x.size:
            return {"min": None, "mean": None, "median": None, "max": None}
        return {"min": float(x.min()), "mean": float(x.mean()), "median": float(np.median(x)), "max": float(x.max())}

    lum = a @ np.array([0.2126, 0.7152, 0.0722])
    return {
        "width": int(a.shape[1]), "height": int(a.shape[0]),
        "channels": {c: summary(a[..., k]) for k, c in enumerate("RGB")},
        "luminance": summary(lum),
        "nan": int(np.isnan(a).sum()), "inf": int(np.isinf(a).sum()), "negative": int((a[finite] < 0).sum()),
    }
