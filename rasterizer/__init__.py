"""penumbra's CPU rasterizer: GL-like pipeline (numba kernels) and the techniques.

The names below are imported on first use (PEP 562), not with the package: importing a
light module such as `rasterizer.geometry` or `rasterizer.schema` does not load numba and
every technique's kernels (the command line's start-up and error paths need neither).
"""
from __future__ import annotations

__all__ = ["Frame", "render", "TechniqueError", "registry"]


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
    # Bind it as the eager import did; importing the submodule `rasterizer.render` set the
    # package's `render` to that module, and the function must win.
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | {"PassMemo"})
