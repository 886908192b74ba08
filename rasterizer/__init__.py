"""penumbra's CPU rasterizer: GL-like pipeline (numba kernels) and the techniques."""
from .frame import Frame, PassMemo
from .render import render
from .schema import TechniqueError
from .techniques import registry

__all__ = ["Frame", "render", "TechniqueError", "registry"]
