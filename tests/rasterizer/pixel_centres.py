"""Camera rays through the rasterizer's pixel centres, from the camera's definition: the
closed forms the rasterizer tests compare against."""
from __future__ import annotations

import numpy as np


def pixel_rays(cam):
    """Eye (3,) and (H, W, 3) unit directions through the pixel centres, from the camera's
    definition (GL look_at and a symmetric frustum of vertical fov_y)."""
    eye = np.asarray(cam.origin, np.float64)
    f = np.asarray(cam.target, np.float64) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, cam.up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    t = np.tan(np.radians(cam.fov_y) / 2)
    xs = ((np.arange(cam.width) + 0.5) / cam.width * 2 - 1) * t * cam.width / cam.height
    ys = (1 - (np.arange(cam.height) + 0.5) / cam.height * 2) * t
    d = f + xs[None, :, None] * r + ys[:, None, None] * u
    return eye, d / np.linalg.norm(d, axis=-1, keepdims=True)
