"""Image files: linear EXR (OpenEXR) and sRGB PNG for viewing (Pillow), written atomically.

PNG tone mapping: linear radiance × 2^exposure, clipped to [0, 1], then the sRGB
transfer function (IEC 61966-2-1). No other operator is applied.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

IMAGE_SUFFIXES = (".png", ".exr")


def srgb_encode(linear: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """(H, W, 3) linear float → (H, W, 3) uint8 sRGB."""
    x = np.clip(np.nan_to_num(linear * (2.0**exposure), nan=0.0, posinf=1.0), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def _default_mode() -> int:
    """The mode `open()` would give a new file (0o666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _atomic(path: Path, write) -> None:
    """Write through a temporary file in the same folder, then rename over `path`.

    mkstemp creates the temporary file 0o600; it gets the mode an ordinary new file
    would have before it is renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_png(path, linear: np.ndarray, exposure: float = 0.0) -> None:
    """8-bit sRGB PNG, tagged as sRGB (an sRGB chunk, rendering intent 0: perceptual)."""
    from PIL import Image, PngImagePlugin

    info = PngImagePlugin.PngInfo()
    info.add(b"sRGB", b"\x00")
    image = Image.fromarray(srgb_encode(linear, exposure), "RGB")
    _atomic(Path(path), lambda tmp: image.save(tmp, format="PNG", pnginfo=info))


def write_exr(path, linear: np.ndarray) -> None:
    import OpenEXR

    rgb = np.ascontiguousarray(linear, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    _atomic(Path(path), lambda tmp: OpenEXR.File(header, {"RGB": rgb}).write(tmp))


def write_image(path, linear: np.ndarray, exposure: float = 0.0) -> None:
    """By suffix: .exr (linear float32) or .png (sRGB, exposure in stops)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".exr":
        write_exr(path, linear)
    elif suffix == ".png":
        write_png(path, linear, exposure)
    else:
        raise ValueError(f"{path}: output must end in .png or .exr")
