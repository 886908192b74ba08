"""`penumbra compare --out DIR`: a record's pictures, PNG for viewing and EXR for numbers.

    image.exr / .png       the technique's image (linear; sRGB as `render` writes it)
    reference.exr / .png   the path-traced reference
    abs_error.exr / .png   |test − reference| luminance (Rec.709); the PNG in false colour
                           up to its 99th percentile (reports.images.error_vmax)
    flip.exr / .png        the HDR-FLIP map the record's `flip` averages; PNG 0…1
    shadow.exr             the technique's shadow factor of the first light (1 = lit)
    visibility.exr         the oracle's visibility of that light
    shadow_classes.png     acne / leak / band classes as the report draws them

The arrays are the report's (harness.compare.record_images); each file is written
atomically.
"""
from __future__ import annotations

from pathlib import Path


def write_comparison(out: Path, images: dict) -> dict:
    """Write `images` (compare.record_images) into `out` (made); returns {"files": [names],
    "abs_error_vmax": the PNG's scale}."""
    from reports import images as im
    from scenes.files import write_exr

    from .images import write_png
    from .metrics import picture_band

    out.mkdir(parents=True, exist_ok=True)
    err = im.abs_error(images["image"], images["reference"])
    vmax = im.error_vmax([err])
    files = {
        "image.exr": lambda p: write_exr(p, images["image"]), "image.png": lambda p: write_png(p, images["image"]),
        "reference.exr": lambda p: write_exr(p, images["reference"]),
        "reference.png": lambda p: write_png(p, images["reference"]),
        "abs_error.exr": lambda p: write_exr(p, err),
        "abs_error.png": lambda p: im.write_png(p, im.false_colour(err, vmax)),
        "flip.exr": lambda p: write_exr(p, images["flip"]),
        "flip.png": lambda p: im.write_png(p, im.false_colour(images["flip"], 1.0)),
    }
    if "shadow" in images:
        vis, valid = images["visibility"], images["valid"]
        band = picture_band(vis, valid)  # the metrics' band
        files.update({
            "shadow.exr": lambda p: write_exr(p, images["shadow"]),
            "visibility.exr": lambda p: write_exr(p, vis),
            "shadow_classes.png": lambda p: im.write_png(p, im.shadow_classes(images["shadow"], vis, band, valid)),
        })
    for name, write in files.items():
        write(out / name)
    return {"files": sorted(files), "abs_error_vmax": float(vmax)}
