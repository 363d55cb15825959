"""Point-in-mesh test for closed triangle meshes (ray crossing parity, vectorised).
"""

from __future__ import annotations

import numpy as np

from ..mesh.arrays import ragged_arange


def points_inside(points, V, triangles):
    """Which points lie inside a closed triangle mesh (ray parity along +x).

    Triangles are binned by their (y, z) bounding box in a 2D grid, so each point meets only the
    triangles over its own bin. Edge and vertex hits are decided by a symbolic perturbation of
    the point (by ``(e, e^2)`` in (y, z)), so a ray through a shared edge counts exactly once
    and the test is watertight; only points exactly on the surface are undecided.

    Parameters
    ----------
    points : (m, 3) float
    V : (n, 3) float
    triangles : (T, 3) int
        A closed mesh (any orientation).

    Returns
    -------
    (m,) bool
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    V = np.asarray(V, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    m = len(points)
    if m == 0 or len(triangles) == 0:
        return np.zeros(m, dtype=bool)
    A = V[triangles]  # (T, 3, 3)
    yz_lo, yz_hi = A[:, :, 1:].min(axis=1), A[:, :, 1:].max(axis=1)
    lo, hi = yz_lo.min(axis=0), yz_hi.max(axis=0)
    nb = max(1, int(np.sqrt(len(triangles) / 2)))
    size = np.maximum((hi - lo) / nb, 1e-300)

    def cell(q):
        return np.clip(np.floor((q - lo) / size).astype(np.int64), 0, nb - 1)

    c0, c1 = cell(yz_lo), cell(yz_hi)
    ext = c1 - c0 + 1
    cnt = ext.prod(axis=1)
    t = ragged_arange(np.zeros(len(cnt), np.int64), cnt)
    tri = np.repeat(np.arange(len(triangles)), cnt)
    bins = (c0[tri, 0] + t % ext[tri, 0]) * nb + c0[tri, 1] + t // ext[tri, 0]
    order = np.argsort(bins, kind="stable")
    bin_tri = tri[order]
    bin_start = np.searchsorted(bins[order], np.arange(nb * nb))
    bin_count = np.searchsorted(bins[order], np.arange(nb * nb), side="right") - bin_start
    inside = np.zeros(m, dtype=bool)
    pb = cell(points[:, 1:])
    pbin = pb[:, 0] * nb + pb[:, 1]
    chunk = 1 << 20
    # process points in chunks of about `chunk` (point, triangle) pairs
    per = bin_count[pbin]
    bounds = np.searchsorted(np.cumsum(per), np.arange(chunk, int(per.sum()) + chunk, chunk))
    start = 0
    for stop in list(bounds) + [m]:
        stop = min(max(stop + 1, start + 1), m)
        if start >= m:
            break
        sel = np.arange(start, stop)
        start = stop
        pairs_p = np.repeat(sel, per[sel])
        pairs_t = bin_tri[ragged_arange(bin_start[pbin[sel]], per[sel])]
        crossings = _ray_crossings(points[pairs_p], A[pairs_t])
        inside[sel] = (np.bincount(pairs_p - sel[0], crossings.astype(np.int64), len(sel)) % 2) == 1
    return inside


def _orient_sop(au, av, bu, bv, pu, pv):
    """Sign of orient(a, b, p) in 2D with p perturbed by (e, e^2): never zero for a != b."""
    o = (bu - au) * (pv - av) - (bv - av) * (pu - au)
    tie = np.where(bv != av, -(bv - av), bu - au)
    return np.where(o != 0, np.sign(o), np.sign(tie))


def _ray_crossings(p, tri):
    """(k,) bool: does the +x ray from p[i] cross triangle tri[i] ((k, 3, 3))?"""
    pu, pv = p[:, 1], p[:, 2]
    s = [_orient_sop(tri[:, i, 1], tri[:, i, 2], tri[:, (i + 1) % 3, 1], tri[:, (i + 1) % 3, 2], pu, pv)
         for i in range(3)]
    hit = (s[0] == s[1]) & (s[1] == s[2]) & (s[0] != 0)
    # x of the triangle's plane at (y, z) of the point
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a[:, 0] - (n[:, 1] * (pu - a[:, 1]) + n[:, 2] * (pv - a[:, 2])) / n[:, 0]
    return hit & (n[:, 0] != 0) & (x > p[:, 0])
