"""What a report shows of a scene besides its records: the reference and, per
technique, the image and the arrays of its shadow pictures (numpy arrays, checked)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np


def _as_optional(a, shape, name, dtype) -> np.ndarray | None:
    if a is None:
        return None
    arr = np.asarray(a, dtype=dtype)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class TechniqueImages:
    """One technique's arrays on one scene (all (H, W) of the scene's reference).

    image:      (H, W, 3) float32, linear Rec.709 RGB (the rendered frame).
    shadow:     (H, W) float32 shadow factor in [0, 1] for one light (1 = lit), or None.
    visibility: (H, W) float32 exact reference visibility for that light (hard: 0/1;
                soft: the area-light visibility fraction in [0, 1]), or None.
    valid:      (H, W) bool valid-pixel mask (metrics' definition), or None (all valid).
    flip:       (H, W) float32 FLIP error map in [0, 1] against the reference, or None.
    band:       (H, W) bool boundary band of that light (the metrics' band of the
                visibility > 0.5 and `valid`, as the producer computes it: reports has
                no band of its own), or None. The shadow-class picture needs shadow,
                visibility and band; the shadow-error picture shadow and visibility.
    """
    image: np.ndarray
    shadow: np.ndarray | None = None
    visibility: np.ndarray | None = None
    valid: np.ndarray | None = None
    flip: np.ndarray | None = None
    band: np.ndarray | None = None

    def __post_init__(self):
        img = np.asarray(self.image, dtype=np.float32)
        if img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"image must be (H, W, 3), got shape {img.shape}")
        hw = img.shape[:2]
        object.__setattr__(self, "image", img)
        object.__setattr__(self, "shadow", _as_optional(self.shadow, hw, "shadow", np.float32))
        object.__setattr__(self, "visibility", _as_optional(self.visibility, hw, "visibility", np.float32))
        object.__setattr__(self, "valid", _as_optional(self.valid, hw, "valid", bool))
        object.__setattr__(self, "flip", _as_optional(self.flip, hw, "flip", np.float32))
        object.__setattr__(self, "band", _as_optional(self.band, hw, "band", bool))


@dataclass(frozen=True, eq=False)
class SceneImages:
    """A scene's images for the report.

    reference:  (H, W, 3) float32 linear Rec.709 ground truth (Mitsuba mean).
    techniques: technique key → TechniqueImages; the key ties the images to a record:
                `records.record_key(record)` (the record's "id", else
                "technique[k=v,...]@shading"). Images whose key matches no record are
                shown under their key.
    band_px:    the boundary band's radius (pixels) the techniques' `band`s were
                computed with, stated in the shadow-class pictures' captions.
    """
    reference: np.ndarray
    techniques: Mapping[str, TechniqueImages] = field(default_factory=dict)
    band_px: float = 2.0

    def __post_init__(self):
        ref = np.asarray(self.reference, dtype=np.float32)
        if ref.ndim != 3 or ref.shape[2] != 3:
            raise ValueError(f"reference must be (H, W, 3), got shape {ref.shape}")
        object.__setattr__(self, "reference", ref)
        techs = {}
        for key, t in dict(self.techniques).items():
            if not isinstance(t, TechniqueImages):
                t = TechniqueImages(**t) if isinstance(t, Mapping) else TechniqueImages(t)
            if t.image.shape != ref.shape:
                raise ValueError(f"technique {key!r}: image shape {t.image.shape} differs from the reference's {ref.shape}")
            techs[str(key)] = t
        object.__setattr__(self, "techniques", techs)
