"""Comparisons that cannot measure anything: found, named, and failed loudly.

A light inside a closed box, a light below the floor, a rect light facing away from
everything, a camera inside a closed mesh: each gives a reference and a technique that
agree perfectly (both black where it matters), relMSE 0 "within noise" and a noise
floor of 0 — a CI gate would pass them. `reasons` names each such defect; a record
carries them as `degenerate` and `penumbra check` fails it unless its threshold allows
it (`allow_degenerate = true`).
"""
from __future__ import annotations

import numpy as np

from rasterizer.geometry import camera_rays
from scenes.features import segment_crossings
from scenes.model import Scene

from .oracle import AREA_LIGHTS

#: A reference pixel carries signal when its mean exceeds this many standard errors of
#: the mean (and is above float noise).
SIGNAL_SIGMAS = 2.0
_BLACK = 1e-6
#: Directions of the parity rays that decide whether the camera is inside a closed mesh
#: (irrational-ish, so no ray runs along an axis-aligned edge).
_PARITY_DIRECTIONS = np.array([[0.5377, 0.8339, -0.1237], [-0.7071, 0.1180, 0.6970], [0.2672, -0.5345, 0.8018]])


def black_reference(mean: np.ndarray, variance: np.ndarray) -> str | None:
    """A reason when no pixel of the reference (H, W, 3) carries signal above its noise
    (variance of the mean, same shape)."""
    sigma = np.sqrt(np.maximum(variance, 0.0))
    if np.any((mean > SIGNAL_SIGMAS * sigma) & (mean > _BLACK)):
        return None
    return "the reference is black (or below its noise) everywhere"


def dark_lights(scene: Scene, shows: np.ndarray, hard: np.ndarray, area: np.ndarray) -> list[str]:
    """A reason for each light that lights no visible point: nowhere does its shadow show
    (shows (L, H, W) bool, see harness.regions) where the oracle sees it (hard or area
    visibility (L, H, W), > 0)."""
    out = []
    for index, light in enumerate(scene.lights):
        seen = area[index] if isinstance(light, AREA_LIGHTS) else hard[index]
        if not np.any(shows[index] & (np.nan_to_num(seen) > 0)):
            out.append(f"light {light.name or index!r} reaches no visible point")
    return out


def camera_inside(scene: Scene, object_id: np.ndarray, normal: np.ndarray, direction: np.ndarray) -> str | None:
    """A reason when the camera is inside a closed mesh that it sees from behind: every
    parity ray from the eye crosses the mesh an odd number of times, and most of the
    pixels that see the mesh (oracle object_id (H, W), geometric normal (H, W, 3), ray
    direction (H, W, 3)) see its back faces — which both renderers shade black."""
    eye = np.asarray(scene.camera.origin, np.float64)
    back = np.einsum("hwc,hwc->hw", normal.astype(np.float64), direction) > 0
    for index, obj in enumerate(scene.objects):
        seen = object_id == index
        if not seen.any() or obj.plane is not None:
            continue
        tris = obj.mesh.positions[obj.mesh.triangles]
        if all(segment_crossings(eye, d, tris, eps=1e-9) % 2 for d in _PARITY_DIRECTIONS) and back[seen].mean() > 0.5:
            return f"the camera is inside the closed mesh {obj.name!r} (it sees its back faces)"
    return None


def reasons(scene: Scene, ref_mean, ref_variance, orc, shows: np.ndarray) -> list[str]:
    """Every reason the comparison of `scene` cannot measure anything (empty: it can)."""
    found = [black_reference(ref_mean, ref_variance)]
    found += dark_lights(scene, shows, orc.hard, orc.area)
    found.append(camera_inside(scene, orc.object_id, orc.normal, camera_rays(scene.camera)))
    return [r for r in found if r]
