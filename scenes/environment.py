"""The ``[environment]`` table of a scene file (the format: scenes.loader's docstring):
its spec per type, built from the procedural maps' defaults (scenes.envmaps), and the
`Environment` it describes — a generated map or an EXR file (scenes.files)."""
from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import envmaps, files
from . import validation as v
from .model import Environment

ENVIRONMENT_TYPES = ("sky", "checker", "file")
_COLOR = v.vector(3, 0.0)
_DIRECTION = v.vector(3, nonzero=True)


def _defaults(fn: Callable) -> dict:
    """Keyword defaults of `fn` (the procedural maps' parameter defaults)."""
    return {k: p.default for k, p in inspect.signature(fn).parameters.items()}


def _environment_specs() -> dict:
    """The spec per environment type (built from the envmaps functions' defaults)."""
    sky, chk = _defaults(envmaps.sky), _defaults(envmaps.checker)
    size = {"width": (v.integer(2, v.MAX_PIXELS), 256), "height": (v.integer(3, v.MAX_PIXELS), 128)}
    return {
        "sky": {**size,
                "sun_direction": (_DIRECTION, sky["sun_direction"]),
                "sun_radiance": (_COLOR, sky["sun_radiance"]),
                "sun_angular_radius_deg": (v.real(0.0, 90.0, lo_open=True, hi_open=True), sky["sun_angular_radius_deg"]),
                "zenith": (_COLOR, sky["zenith"]), "horizon": (_COLOR, sky["horizon"]),
                "ground": (_COLOR, sky["ground"])},
        "checker": {**size,
                    "squares_u": (v.integer(1, v.MAX_PIXELS), chk["squares_u"]),
                    "squares_v": (v.integer(1, v.MAX_PIXELS), chk["squares_v"]),
                    "color_a": (_COLOR, chk["color_a"]), "color_b": (_COLOR, chk["color_b"])},
        "file": {"file": (v.text(), v.REQUIRED)},
    }


def parse_environment(table: Any, base_dir: Path) -> Environment:
    """The Environment of an ``[environment]`` table (files relative to `base_dir`);
    raises validation.Invalid."""
    kind = v.table_type(table, "environment", ENVIRONMENT_TYPES)
    spec = {"type": (v.text(), v.REQUIRED), "scale": (v.real(0.0, lo_open=True), 1.0), **_environment_specs()[kind]}
    p = v.parse(table, spec, "environment")
    del p["type"]
    scale = p.pop("scale")
    path = None
    if kind == "file":
        path = str(base_dir / p["file"])
        image = _read_envmap(path)
    else:
        image = (envmaps.sky if kind == "sky" else envmaps.checker)(**p)
    image = np.ascontiguousarray(image * np.float32(scale), dtype=np.float32)
    image.setflags(write=False)
    return Environment(kind=kind, image=image, params=dict(p, scale=scale), path=path)


def _read_envmap(path: str) -> np.ndarray:
    """An EXR environment map, checked: at least 2 × 3 texels, finite, non-negative."""
    try:
        image = files.read_exr(path, rgb=True)
    except (OSError, ValueError) as exc:
        raise v.Invalid("environment.file", str(exc)) from None
    if image.shape[0] < 3 or image.shape[1] < 2:
        raise v.Invalid("environment.file", f"{path}: must be at least 2 × 3 texels, got {image.shape[1]} × {image.shape[0]}")
    if not np.isfinite(image).all() or (image < 0).any():
        raise v.Invalid("environment.file", f"{path}: has non-finite or negative values")
    return image

