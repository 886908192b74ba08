"""penumbra's CPU rasterizer: GL-like pipeline (numba kernels) and the techniques.

The names below are imported on first use (PEP 562), not with the package: importing a
light module such as `rasterizer.geometry` or `rasterizer.schema` does not load numba and
every technique's kernels (the command line's start-up and error paths need neither).
"""
from __future__ import annotations

import sys as _sys
import types as _types

__all__ = ["Frame", "render", "TechniqueError", "registry"]


class _Package(_types.ModuleType):
    """The package's module type: importing the submodule `rasterizer.render` (which sets
    the package's attribute of that name to the submodule) leaves `rasterizer.render` the
    function, as the eager `from .render import render` did."""

    def __setattr__(self, name, value):
        if name == "render" and isinstance(value, _types.ModuleType):
            value = value.render
        super().__setattr__(name, value)


_sys.modules[__name__].__class__ = _Package


def __getattr__(name: str):
    if name in ("Frame", "PassMemo"):
        from . import frame

        value = getattr(frame, name)
    elif name == "render":
        from .render import render as value
    elif name == "TechniqueError":
        from .schema import TechniqueError as value
    elif name == "registry":
        from .techniques import registry as value
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value  # bound as the eager import bound it: found without this hook from now on
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | {"PassMemo"})
