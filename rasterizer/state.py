"""GL-like pipeline state as explicit frozen data, passed to every draw.

Enumerations are small ints (IntEnum) so the numba kernels can take them directly.
Semantics follow the OpenGL 4.6 core specification (§14.6 polygon offset, §17.3
per-fragment operations); differences are stated where they exist.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


class Func(IntEnum):
    """Comparison function for depth and stencil tests: `fragment OP stored`."""

    NEVER = 0
    LESS = 1
    EQUAL = 2
    LEQUAL = 3
    GREATER = 4
    NOTEQUAL = 5
    GEQUAL = 6
    ALWAYS = 7


#: The largest 8-bit stencil value: INCR's saturation, the wrap and INVERT mask.
STENCIL_MAX = 0xFF


class StencilOp(IntEnum):
    KEEP = 0
    ZERO = 1
    REPLACE = 2
    INCR = 3  # saturating at 255
    DECR = 4  # saturating at 0
    INVERT = 5
    INCR_WRAP = 6
    DECR_WRAP = 7


class Cull(IntEnum):
    NONE = 0
    BACK = 1
    FRONT = 2


class Blend(IntEnum):
    """How a draw's shaded colour `src` combines with the framebuffer's `dst`."""

    OFF = 0  # dst = src
    ADD = 1  # dst = dst + src
    ALPHA = 2  # dst = src·a + dst·(1 − a)
    MULTIPLY = 3  # dst = dst·src


@dataclass(frozen=True)
class DepthState:
    test: bool = True
    func: Func = Func.LESS
    write: bool = True


@dataclass(frozen=True)
class StencilFace:
    """Stencil test `(ref & read_mask) func (stored & read_mask)` and the ops applied when
    the stencil test fails (sfail), it passes but depth fails (dpfail), both pass (dppass)."""

    func: Func = Func.ALWAYS
    ref: int = 0
    read_mask: int = STENCIL_MAX
    write_mask: int = STENCIL_MAX
    sfail: StencilOp = StencilOp.KEEP
    dpfail: StencilOp = StencilOp.KEEP
    dppass: StencilOp = StencilOp.KEEP


@dataclass(frozen=True)
class StencilState:
    """Two-sided stencil: `front` applies to front-facing triangles, `back` to back-facing."""

    enabled: bool = False
    front: StencilFace = field(default_factory=StencilFace)
    back: StencilFace = field(default_factory=StencilFace)

    @staticmethod
    def both(face: StencilFace) -> "StencilState":
        return StencilState(True, face, face)


@dataclass(frozen=True)
class PolygonOffset:
    """glPolygonOffset: depth += factor·max(|∂z/∂x|, |∂z/∂y|) + units·r (GL 4.6 §14.6.5);
    for this float32 depth buffer r = 2^(e − 23), e the exponent of the primitive's
    largest |z| (the spec's rule for floating-point depth buffers)."""

    factor: float = 0.0
    units: float = 0.0


@dataclass(frozen=True)
class Viewport:
    """Window rectangle in pixels, x from the left and y from the top row."""

    x: int
    y: int
    width: int
    height: int


@dataclass(frozen=True)
class PipelineState:
    """Everything a draw needs besides geometry.

    clip_planes: up to 2 planes (a, b, c, d) in *world* space; a point p is kept where
    a·x + b·y + c·z + d ≥ 0 (gl_ClipDistance ≥ 0).
    front_ccw: front faces wind counter-clockwise in NDC (glFrontFace(GL_CCW)).
    color_mask: RGBA write mask. A viewport of None covers the whole framebuffer.
    """

    depth: DepthState = field(default_factory=DepthState)
    stencil: StencilState = field(default_factory=StencilState)
    cull: Cull = Cull.BACK
    front_ccw: bool = True
    color_mask: tuple[bool, bool, bool, bool] = (True, True, True, True)
    blend: Blend = Blend.OFF
    offset: PolygonOffset = field(default_factory=PolygonOffset)
    clip_planes: tuple[tuple[float, float, float, float], ...] = ()
    viewport: Viewport | None = None

    def __post_init__(self):
        if len(self.clip_planes) > 2:
            raise ValueError("at most 2 user clip planes")
        for plane in self.clip_planes:
            if len(plane) != 4 or not np.all(np.isfinite(plane)):
                raise ValueError(f"clip plane must be 4 finite numbers, got {plane!r}")

    @property
    def writes_color(self) -> bool:
        return any(self.color_mask)


#: A depth-only pass: depth test and write, no colour.
DEPTH_ONLY = PipelineState(color_mask=(False, False, False, False))
