"""Albedo textures of a scene file: a material's ``texture = {...}`` table (the format:
scenes.loader's docstring, docs/scenes.md) and the `Texture` it describes — a bitmap
file (8-bit PNG / JPEG, sRGB-decoded as Mitsuba decodes them; EXR, linear) or a
generated checkerboard.

Images are (H, W, 3) float32 linear Rec.709 RGB, row 0 the top of the picture;
texture coordinates and filters: `scenes.model.Texture`.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from . import files
from . import validation as v
from .model import TEXTURE_FILTERS, TEXTURE_WRAPS, Texture

TEXTURE_KINDS = ("file", "checker")
_COLOR = v.vector(3, 0.0, 1.0)

_COMMON = {
    "type": (v.text(TEXTURE_KINDS), v.REQUIRED),
    "filter": (v.text(TEXTURE_FILTERS), "trilinear"),
    "wrap": (v.text(TEXTURE_WRAPS), "repeat"),
}
_SPECS = {
    "file": {"file": (v.text(), v.REQUIRED)},
    "checker": {
        "size": (v.integer(1, v.MAX_PIXELS), 256),
        "squares": (v.integer(1, v.MAX_PIXELS), 8),
        "color_a": (_COLOR, (0.8, 0.8, 0.8)),
        "color_b": (_COLOR, (0.1, 0.1, 0.1)),
    },
}


def parse_texture(table: Any, where: str, base_dir: Path) -> Texture:
    """The Texture of a material's ``texture`` table at key `where` (a file relative to
    `base_dir`); raises validation.Invalid."""
    kind = v.table_type(table, where, TEXTURE_KINDS)
    p = v.parse(table, {**_COMMON, **_SPECS[kind]}, where)
    del p["type"]
    filt, wrap = p.pop("filter"), p.pop("wrap")
    if kind == "file":
        try:
            return file_texture(os.fspath(Path(base_dir) / p["file"]), filt, wrap, p)
        except ValueError as exc:
            raise v.Invalid(f"{where}.file", str(exc)) from None
    if p["size"] < p["squares"]:
        raise v.Invalid(f"{where}.size", f"must be at least squares ({p['squares']}): a square needs a texel")
    return Texture(kind=kind, image=_frozen(checker(**p)), filter=filt, wrap=wrap, params=dict(p))


def file_texture(path: str, filt: str = "trilinear", wrap: str = "repeat", params=None) -> Texture:
    """The texture of a file (read_texture: raises ValueError naming it), read-only;
    params: how the scene named it (default {"file": path})."""
    return Texture(kind="file", image=_frozen(read_texture(path)), filter=filt, wrap=wrap,
                   params=dict(params if params is not None else {"file": path}), path=path)


def _frozen(image: np.ndarray) -> np.ndarray:
    image = np.ascontiguousarray(image, np.float32)
    image.setflags(write=False)
    return image


def checker(size: int = 256, squares: int = 8, color_a=(0.8, 0.8, 0.8), color_b=(0.1, 0.1, 0.1)) -> np.ndarray:
    """(size, size, 3) float32 checkerboard of squares × squares cells, color_a in the
    top-left cell; texel i belongs to cell ⌊(i + ½)·squares/size⌋."""
    cell = np.minimum(np.floor((np.arange(size) + 0.5) * squares / size).astype(np.int64), squares - 1)
    odd = (cell[:, None] + cell[None, :]) % 2 == 1
    out = np.where(odd[..., None], np.asarray(color_b, np.float32), np.asarray(color_a, np.float32))
    return np.ascontiguousarray(out, np.float32)


def srgb_to_linear(encoded: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1's sRGB decoding of values in [0, 1] (float64 in, float64 out): the
    curve Mitsuba applies to 8-bit bitmaps (mitsuba/core/spectrum.h, srgb_to_linear)."""
    c = np.asarray(encoded, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def read_texture(path: str) -> np.ndarray:
    """A texture file's (H, W, 3) float32 linear RGB: EXR as stored (alpha dropped, Y
    repeated), 8-bit PNG / JPEG / BMP / TGA sRGB-decoded (grey repeated, alpha dropped).
    Raises ValueError naming the file for anything unreadable, 16-bit, negative or
    not finite, and for values above 1 (an albedo cannot reflect more than it gets)."""
    if not os.path.isfile(path):
        raise ValueError(f"no such texture file: {path}")
    if path.lower().endswith(".exr"):
        try:
            image = files.read_exr(path, rgb=True)
        except (OSError, ValueError) as exc:
            raise ValueError(str(exc)) from None
    else:
        image = _read_8bit(path)
    if image.ndim != 3 or image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f"{path}: not an image")
    if not np.isfinite(image).all() or image.min() < 0:
        raise ValueError(f"{path}: has non-finite or negative values")
    if image.max() > 1:
        raise ValueError(f"{path}: has values above 1 ({float(image.max()):g}); an albedo is at most 1")
    return image


def _read_8bit(path: str) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError  # lazy: only texture files need it

    if _png_bit_depth(path) == 16:
        raise ValueError(f"{path}: 16-bit PNGs are not supported (use an 8-bit PNG or an EXR)")
    try:
        with Image.open(path) as img:
            if img.mode not in ("L", "LA", "RGB", "RGBA", "P", "1"):
                raise ValueError(f"{path}: unsupported image mode {img.mode} (use 8-bit RGB or an EXR)")
            rgb = np.asarray(img.convert("RGB"), np.uint8)
    except (OSError, UnidentifiedImageError) as exc:
        raise ValueError(f"cannot read texture {path}: {exc}") from None
    # Decode through a 256-entry table in float32, as Mitsuba converts 8-bit data.
    table = srgb_to_linear(np.arange(256) / 255.0).astype(np.float32)
    return np.ascontiguousarray(table[rgb], np.float32)


def _png_bit_depth(path: str) -> int:
    """A PNG's bit depth from its IHDR chunk (0 for other files)."""
    with open(path, "rb") as f:
        head = f.read(25)
    if head[:8] != b"\x89PNG\r\n\x1a\n" or len(head) < 25:
        return 0
    return head[24]


def texture_mean(texture: Texture) -> tuple[float, float, float]:
    """The texture's mean albedo (RGB)."""
    return tuple(float(c) for c in texture.image.reshape(-1, 3).mean(axis=0, dtype=np.float64))
