"""Pareto front of (time, error) points: lower is better on both axes."""
from __future__ import annotations

import numpy as np


def pareto_front(points) -> list[int]:
    """Indices of the non-dominated points, ordered by increasing x (then y, then index).

    points: sequence of (x, y) pairs (e.g. (time, error)); lower is better on both.
    A point is dominated when another has x' <= x and y' <= y with at least one strict.
    Points with a non-finite (or None) coordinate are never on the front and dominate
    nothing. Identical points do not dominate each other: all copies are kept."""
    pts = [(np.nan if p[0] is None else float(p[0]), np.nan if p[1] is None else float(p[1]))
           for p in points]
    if not pts:
        return []
    a = np.array(pts, dtype=np.float64).reshape(-1, 2)
    finite = np.isfinite(a).all(axis=1)
    idx = np.flatnonzero(finite)
    f = a[idx]
    x, y = f[:, 0], f[:, 1]
    le = (x[None, :] <= x[:, None]) & (y[None, :] <= y[:, None])
    lt = (x[None, :] < x[:, None]) | (y[None, :] < y[:, None])
    dominated = (le & lt).any(axis=1)
    front = idx[~dominated]
    return sorted(front.tolist(), key=lambda i: (a[i, 0], a[i, 1], i))
