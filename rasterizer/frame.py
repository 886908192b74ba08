"""A rendered frame: the image plus the buffers the harness's metrics read."""
from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Optional

import numpy as np


@dataclass(frozen=True, eq=False)
class Frame:
    """All arrays are (H, W, ...) with row 0 at the top.

    color:     (H, W, 3) float32 linear Rec.709 radiance.
    depth:     (H, W) float32 window depth in [0, 1] (1 = background).
    object_id: (H, W) int32 index into scene.objects; ids ≥ len(objects) are area-light
               emitters (len(objects) + light index); −1 is background.
    position:  (H, W, 3) float32 world position (0 on background).
    normal:    (H, W, 3) float32 world unit shading normal (0 on background).
    shadow:    (L, H, W) float32 per-light shadow factor in [0, 1], 1 = lit.
    reflected: (H, W, 3) float32 radiance reflected by mirror surfaces, or None.
    time_s:    seconds per pass plus "total".
    passes:    [{name, status: ran | reused | skipped, reason}] in execution order.
    """

    color: np.ndarray
    depth: np.ndarray
    object_id: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    shadow: np.ndarray
    technique: str
    params: dict
    shading: str
    time_s: dict
    passes: list
    reflected: Optional[np.ndarray] = None


@dataclass
class PassLog:
    """Timings and statuses of one render's passes (local to one call)."""

    time_s: dict = field(default_factory=dict)
    passes: list = field(default_factory=list)

    @contextmanager
    def run(self, name: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.time_s[name] = self.time_s.get(name, 0.0) + time.perf_counter() - start
            self.passes.append({"name": name, "status": "ran", "reason": ""})

    def skip(self, name: str, reason: str) -> None:
        self.passes.append({"name": name, "status": "skipped", "reason": reason})

    def reuse(self, name: str, reason: str) -> None:
        self.passes.append({"name": name, "status": "reused", "reason": reason})

    def totals(self) -> dict:
        out = dict(self.time_s)
        out["total"] = float(sum(self.time_s.values()))
        return out
