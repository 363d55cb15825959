"""Chaikin corner cutting of polylines (Chaikin 1974), as a sparse refinement operator.

Every segment ``(p_i, p_i+1)`` is replaced by the two points ``(1 - r) p_i + r p_i+1`` and
``r p_i + (1 - r) p_i+1``; with the classic ratio ``r = 1/4`` the polygons converge to the
uniform quadratic B-spline of the control polygon (each level is exactly quadratic knot
insertion), their distance to it falling about 4x per level. A closed polygon of n points has 2n
points after one level; an open one keeps its end points (n points -> 2n), so its limit is the
quadratic B-spline of the polygon with both end points doubled (straight from p_0 to the middle
of the first segment, likewise at the other end).

Example
-------
>>> import numpy as np
>>> chaikin(np.array([[0.0, 0.0], [4.0, 0.0]]), levels=1)
array([[0., 0.],
       [1., 0.],
       [3., 0.],
       [4., 0.]])
"""

from __future__ import annotations

import numpy as np

from .refine import check_positions
from .sparse import CSR, OperatorChain

__all__ = ["chaikin", "chaikin_operator", "chaikin_weights"]


def chaikin_weights(ratio=0.25):
    """The two cut points of a segment (a, b): ``((1 - r, r), (r, 1 - r))`` (Chaikin 1974)."""
    r = float(ratio)
    return (1.0 - r, r), (r, 1.0 - r)


def chaikin(points, levels=1, closed=False, ratio=0.25):
    """Refine a polyline by Chaikin's corner cutting.

    Parameters
    ----------
    points : (n, k) float
        Control polygon (any dimension k).
    levels : int
    closed : bool
        Wrap around (n -> 2n points per level) or keep the two end points (n -> 2n as well).
    ratio : float in (0, 1/2]
        Cut ratio r; 1/4 gives the quadratic B-spline.

    Returns
    -------
    (n * 2**levels, k) float64
    """
    P = check_positions(points)
    out = chaikin_operator(len(P), levels, closed, ratio) @ P
    return out if np.ndim(points) > 1 else out[:, 0]


def chaikin_operator(n, levels=1, closed=False, ratio=0.25):
    """Operator chain of ``levels`` Chaikin steps for ``n`` points (see :func:`chaikin`)."""
    r = float(ratio)
    if not 0.0 < r <= 0.5:
        raise ValueError(f"ratio must lie in (0, 1/2], got {ratio}")
    if int(levels) < 0:
        raise ValueError("levels must be >= 0")
    if n < (3 if closed else 2):
        raise ValueError(f"a {'closed' if closed else 'open'} polyline needs at least "
                         f"{3 if closed else 2} points, got {n}")
    ops = []
    for _ in range(int(levels)):
        ops.append(_level(n, closed, r))
        n = ops[-1].shape[0]
    return OperatorChain(ops) if ops else OperatorChain([CSR.identity(n)])


def _level(n, closed, r):
    (a0, b0), (a1, b1) = chaikin_weights(r)
    seg = np.arange(n if closed else n - 1, dtype=np.int64)
    i, j = seg, (seg + 1) % n
    rows = np.stack([2 * seg, 2 * seg + 1], 1)
    r_rows = np.concatenate([rows[:, 0], rows[:, 0], rows[:, 1], rows[:, 1]])
    r_cols = np.concatenate([i, j, i, j])
    r_vals = np.concatenate([np.full(seg.size, a0), np.full(seg.size, b0),
                             np.full(seg.size, a1), np.full(seg.size, b1)])
    m = 2 * seg.size
    if not closed:  # keep the end points: rows 0 and 2n - 1
        r_rows = np.concatenate([r_rows + 1, [0, m + 1]])
        r_cols = np.concatenate([r_cols, [0, n - 1]])
        r_vals = np.concatenate([r_vals, [1.0, 1.0]])
        m += 2
    return CSR.from_coo(r_rows, r_cols, r_vals, (m, n))
