"""Bounds and lengths over point sets, one coordinate column at a time.

Reducing an (n, 3) array along either axis (``V.min(axis=0)``, ``np.linalg.norm(D, axis=1)``,
``np.isfinite(V).all(axis=1)``) runs numpy's inner loop on three elements at a time, 5-40x
slower than the same reduction column by column (393k points, numpy 2.5: 78 ms against 2 ms
for the bounds; 1.6M points: 149 ms against ~10 ms for the row norms). Error figures measure
meshes of millions of vertices, so they use these.

Example
-------
>>> import numpy as np
>>> bounding_box_diagonal(np.array([[0.0, 0, 0], [3, 4, 0]]))
5.0
"""

from __future__ import annotations

import numpy as np

__all__ = ["bounds", "bounding_box_diagonal", "largest_row_norm", "row_norms"]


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


def row_norms(D):
    """The (n,) Euclidean lengths of the rows of the (n, k) array ``D``, as
    ``np.linalg.norm(D, axis=1)``."""
    D = np.asarray(D, dtype=np.float64)
    squares = np.zeros(len(D))
    for k in range(D.shape[1]):
        column = D[:, k]
        squares += column * column
    return np.sqrt(squares)


def largest_row_norm(D):
    """The largest Euclidean length of a row of the (n, k) array ``D`` (0.0 when n is 0), as
    ``np.linalg.norm(D, axis=1).max()``."""
    D = np.asarray(D, dtype=np.float64)
    if not len(D):
        return 0.0
    squares = np.zeros(len(D))
    for k in range(D.shape[1]):
        column = D[:, k]
        squares += column * column
    return float(np.sqrt(squares.max()))
