"""Which pixels a metric counts: the regions of an image, from the oracles.

Every mask here is decided by the ground truth (the Mitsuba oracles at the rasterizer's
pixel centres) and the scene's materials, never by the technique being measured, so a
technique cannot move a pixel out of the region it is judged on. All masks are (H, W)
bool (or (L, H, W) per light), row 0 at the top.

- *emitters*: pixels whose primary hit is an area light's geometry, or, with an
  environment, pixels that see the environment directly. Their radiance is the light's,
  not a technique's, and a bright one would decide PSNR's peak and FLIP's exposure: the
  image metrics (relmse, psnr, flip) leave them out.
- *shows*: per light, the pixels where that light's shadow can show at all: its
  unshadowed direct radiance towards the eye is more than `SHOW_REL` of its typical
  (99th-percentile) value over the image. Zero albedo (a black mirror floor), a surface
  facing away from the light or the eye, a spot light's outside: a shadow there changes
  nothing in the picture, so it counts as neither acne nor leak (nor penumbra error).
- *planar mirrors* and *objects*: pixels whose primary hit is that object.
"""
from __future__ import annotations

import numpy as np

from rasterizer.shading import build_emitters, direct_radiance
from rasterizer.transforms import row_norms
from scenes.model import Scene

#: A light's shadow "shows" where its direct radiance exceeds this fraction of the
#: light's 99th-percentile direct radiance over the visible pixels (luminance).
SHOW_REL = 1e-3
_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def emitter_pixels(scene: Scene, object_id: np.ndarray) -> np.ndarray:
    """(H, W) bool: area-light geometry (ids ≥ len(objects)) and, with an environment,
    the environment seen directly (id −1). object_id: (H, W) int32 of the oracle."""
    out = object_id >= len(scene.objects)
    if scene.environment is not None:
        out |= object_id < 0
    return out


def planar_mirror_pixels(scene: Scene, object_id: np.ndarray) -> np.ndarray:
    """(H, W) bool: the primary hit is a planar object with a mirror material."""
    ids = [i for i, o in enumerate(scene.objects) if scene.material_of(o).is_mirror and o.plane is not None]
    return np.isin(object_id, ids)


def object_pixels(scene: Scene, object_id: np.ndarray) -> dict[str, np.ndarray]:
    """name → (H, W) bool, for every object seen at some pixel centre."""
    out = {}
    for i, obj in enumerate(scene.objects):
        mask = object_id == i
        if mask.any():
            out[obj.name] = mask
    return out


def unshadowed_direct(scene: Scene, object_id: np.ndarray, position: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(L, H, W) float32 luminance of each light's unshadowed direct radiance towards the
    eye at the oracle's primary hits (geometric normals; rect lights as 16 samples), by
    the illumination model both renderers share (rasterizer.shading); 0 off objects."""
    h, w = object_id.shape
    n_lights = len(scene.lights)
    out = np.zeros((n_lights, h * w), np.float32)
    on = (object_id.reshape(-1) >= 0) & (object_id.reshape(-1) < len(scene.objects))
    if not n_lights or not on.any():
        return out.reshape(n_lights, h, w)
    mats = [scene.material_of(o) for o in scene.objects]
    albedo = np.array([m.albedo for m in mats], np.float64)
    spec = np.array([m.specular for m in mats], np.float64)
    expo = np.array([m.exponent for m in mats], np.float64)
    pos = position.reshape(-1, 3)[on].astype(np.float64)
    nrm = normal.reshape(-1, 3)[on].astype(np.float64)
    length = row_norms(nrm, keepdims=True)
    nrm /= np.where(length > 0, length, 1)
    direct = direct_radiance(pos, nrm, np.asarray(scene.camera.origin, np.float64), object_id.reshape(-1)[on],
                             albedo, spec, expo, build_emitters(scene.lights))
    out[:, on] = (direct @ _LUMINANCE).T
    return out.reshape(n_lights, h, w)


def shows(direct: np.ndarray) -> np.ndarray:
    """(L, H, W) bool: where each light's shadow can show (see the module docstring).
    direct: (L, H, W) luminance from `unshadowed_direct`."""
    out = np.zeros(direct.shape, bool)
    for light, plane in enumerate(direct):
        positive = plane[plane > 0]
        if positive.size:
            out[light] = plane > SHOW_REL * float(np.percentile(positive, 99))
    return out


def light_shows_at(scene: Scene, object_id: np.ndarray, position: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(L, H, W) bool `shows` of primary hits: object_id (H, W) int, position and
    geometric normal (H, W, 3) world."""
    return shows(unshadowed_direct(scene, object_id, position, normal))


def light_shows(scene: Scene, orc) -> np.ndarray:
    """`shows` at the oracles' primary hits (orc: harness.reference.Oracles)."""
    return light_shows_at(scene, orc.object_id, orc.position, orc.normal)
