"""Axis-aligned bounds of point sets, one coordinate column at a time.

``V.min(axis=0)`` on an (n, 3) array reduces rows of three, which numpy runs as one short inner
loop per row: ~40x slower than reducing each (strided) column on its own (78 ms against 2 ms
on 393k points, numpy 2.5). Error figures measure against the bounding-box diagonal of meshes
of millions of vertices, so they use these.

Example
-------
>>> import numpy as np
>>> bounding_box_diagonal(np.array([[0.0, 0, 0], [3, 4, 0]]))
5.0
"""

from __future__ import annotations

import numpy as np

__all__ = ["bounds", "bounding_box_diagonal"]


def bounds(V):
    """``(lo, hi)``: the (k,) float64 smallest and largest coordinate of the (n, k) points ``V``
    (as ``V.min(axis=0), V.max(axis=0)``; n must be at least 1)."""
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or not len(V):
        raise ValueError(f"bounds need an (n, k) array with n >= 1, got shape {V.shape}")
    lo = np.array([V[:, k].min() for k in range(V.shape[1])])
    hi = np.array([V[:, k].max() for k in range(V.shape[1])])
    return lo, hi


def bounding_box_diagonal(V):
    """Length of the bounding-box diagonal of the (n, k) points ``V`` (0.0 when there are none)."""
    V = np.asarray(V, dtype=np.float64)
    if not len(V):
        return 0.0
    lo, hi = bounds(V)
    return float(np.linalg.norm(hi - lo))
