"""Critical points of an implicit field near its threshold, for a lattice that gets them right.

A level set ``F = T`` changes topology only where ``F`` has a critical point (``grad F = 0``)
with ``F`` near ``T``: two blobs about to meet at a saddle (a thin neck when ``F > T`` there, a
thin gap when ``F < T``), a ring about to close, a small bump or dimple. Marching cubes sees
the field only at its lattice points and face centres, so a neck or gap narrower than a cell
is joined or split by where the lattice happens to fall (the 100-ball benchmark at cell 0.1:
a gap of 0.045 at ``(8.41, 1.54, 4.38)`` joined into a handle, while Blender's lattice, offset
differently, kept it open). Stander and Hart (1997, "Guaranteeing the topology of an implicit
surface polygonization for interactive modeling") track the critical points for this reason.

Here: Newton's method on ``grad F = 0`` from seeds where a field of blobs has its critical
points (every element's centre, the midpoint of every pair of elements whose supports meet,
the centroids of the Delaunay triangles and tetrahedra of the centres, where rings and cages
close), with the Hessian from central differences of the analytic gradient; each point's
*width* is ``sqrt(2 |F - T| / max |lambda|)``, the distance from it at which the quadratic model
of ``F`` reaches ``T`` along its most curved direction: the half-width of the neck or gap. The
polygonizer moves (or adds) lattice planes through the points whose neck or gap is narrower
than 1.5 cells (``NARROW``), so that
each such point is a lattice point with the field's own sign there (see
``polygonize._lattice_axes``).
"""

from __future__ import annotations

import itertools

import numpy as np

from .. import native

try:  # optional (Blender ships without scipy): the seeds' pair search and Delaunay
    from scipy.spatial import cKDTree as _KDTree, Delaunay as _Delaunay, QhullError as _QhullError
except ImportError:  # pragma: no cover
    _KDTree = None

_NEAREST = 8  # without scipy: the simplices among each centre's nearest meeting neighbours

__all__ = ["critical_points"]

#: a point is *narrow* when its width is below this many cells: its neck or gap, twice the
#: width across, is less than 1.5 cells, so the lattice's planes may all miss it (every scene of
#: the catalogue at 11 cells from 0.4 to 0.1 needs 0.5 here; the rest is margin)
NARROW = 0.75
_ITERATIONS = 16
_BAND = (6.0, 3.0, 1.5)  # widths (in cells) kept after the first, second, later Newton steps


def _hessians(field, X, eps):
    """Symmetric Hessians (m, 3, 3) at ``X`` by central differences of the gradient."""
    m = len(X)
    I = np.eye(3) * eps
    P = np.concatenate([X + I[j] for j in range(3)] + [X - I[j] for j in range(3)])
    _, G = field.values_and_gradients(P)
    H = np.stack([(G[j * m:(j + 1) * m] - G[(3 + j) * m:(4 + j) * m]) / (2.0 * eps)
                  for j in range(3)], axis=-1)
    return 0.5 * (H + np.swapaxes(H, 1, 2))


def _solve3(H, g):
    """``H^-1 g`` for a stack of 3 x 3 matrices by the adjugate; rows of a (near) singular ``H``
    are NaN."""
    a, b, c = H[:, 0, 0], H[:, 0, 1], H[:, 0, 2]
    d, e, f = H[:, 1, 0], H[:, 1, 1], H[:, 1, 2]
    p, q, r = H[:, 2, 0], H[:, 2, 1], H[:, 2, 2]
    A = np.stack([e * r - f * q, c * q - b * r, b * f - c * e,
                  f * p - d * r, a * r - c * p, c * d - a * f,
                  d * q - e * p, b * p - a * q, a * e - b * d], axis=1).reshape(-1, 3, 3)
    det = a * A[:, 0, 0] + b * A[:, 1, 0] + c * A[:, 2, 0]
    scale = np.abs(H).reshape(-1, 9).max(axis=1) ** 3
    ok = np.abs(det) > 1e-12 * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.einsum("mij,mj->mi", A, g) / np.where(ok, det, np.nan)[:, None]
    return x


def seeds_of_centres(c, reach):
    """Starting points for the critical points of a field of blobs centred at ``c`` (k, 3)
    whose supports reach ``reach`` (k,) from their centres: the centres, the midpoints of the
    pairs whose supports meet, the centroids of the Delaunay triangles and tetrahedra."""
    c = np.asarray(c, dtype=np.float64).reshape(-1, 3)
    reach = np.asarray(reach, dtype=np.float64).reshape(-1)
    k = len(c)
    out = [c]
    if _KDTree is None:
        return _seeds_without_scipy(c, reach, out)
    if k >= 2:
        pairs = _KDTree(c).query_pairs(2.0 * float(np.max(reach)), output_type="ndarray")
        if len(pairs):
            meet = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1) < (
                reach[pairs[:, 0]] + reach[pairs[:, 1]])
            pairs = pairs[meet]
            out.append(0.5 * (c[pairs[:, 0]] + c[pairs[:, 1]]))
    if k >= 3:
        simplices = None
        if k >= 5:
            try:  # joggled: also for coplanar centres (a ring, a slab)
                simplices = _Delaunay(c, qhull_options="QJ").simplices
            except _QhullError:
                simplices = None
        if simplices is None:
            tris, tets = _all_simplices(k)
        else:
            tris = np.sort(simplices[:, [0, 1, 2, 0, 1, 3, 0, 2, 3, 1, 2, 3]].reshape(-1, 3), axis=1)
            key = (tris[:, 0] * k + tris[:, 1]) * k + tris[:, 2]
            tris = tris[np.unique(key, return_index=True)[1]]  # a face of two tetrahedra once
            tets = simplices
        out.append(c[tris].mean(axis=1))
        if len(tets):
            out.append(c[tets].mean(axis=1))
    return np.concatenate(out)


def _all_simplices(k):
    tris = np.array(list(itertools.combinations(range(k), 3)), dtype=np.int64).reshape(-1, 3)
    tets = np.array(list(itertools.combinations(range(k), 4)), dtype=np.int64).reshape(-1, 4)
    return tris, tets


def _seeds_without_scipy(c, reach, out):
    """:func:`seeds_of_centres` in numpy alone (inside Blender): the same pairs (every pair
    whose supports meet, by blocks of rows); in place of the Delaunay simplices, the
    triangles and tetrahedra whose every pair is among the ``_NEAREST`` nearest meeting
    neighbours of its lower end (all of them up to 4 centres)."""
    k = len(c)
    if k < 2:
        return np.concatenate(out)
    lo, hi, dist = [], [], []
    for start in range(0, k, 512):
        rows = np.arange(start, min(k, start + 512))
        d = np.linalg.norm(c[rows, None] - c[None], axis=2)
        i, j = np.nonzero((d < reach[rows, None] + reach[None]) & (np.arange(k)[None] > rows[:, None]))
        lo.append(rows[i]), hi.append(j), dist.append(d[i, j])
    lo, hi, dist = np.concatenate(lo), np.concatenate(hi), np.concatenate(dist)
    out.append(0.5 * (c[lo] + c[hi]))
    if k < 3:
        return np.concatenate(out)
    if k <= 4:
        tris, tets = _all_simplices(k)
    else:
        # each centre's nearest meeting neighbours (either way), as sorted keys a * k + b, a < b
        a, b, d = np.concatenate([lo, hi]), np.concatenate([hi, lo]), np.concatenate([dist, dist])
        order = np.lexsort((d, a))
        a, b = a[order], b[order]
        first = np.searchsorted(a, a, side="left")
        near = (np.arange(len(a)) - first) < _NEAREST
        key = np.unique(np.minimum(a[near], b[near]) * k + np.maximum(a[near], b[near]))
        e0, e1 = key // k, key % k
        start = np.searchsorted(e0, np.arange(k + 1))  # e0 sorted: row starts

        def extend(simplex, last):
            # (m, s) simplices whose ends are sorted -> (m', s + 1) with a larger last vertex
            # joined to every vertex of the simplex
            i = simplex[:, 0]
            pos = np.searchsorted(key, i * k + last, side="right")
            cnt = np.maximum(start[i + 1] - pos, 0)
            at = np.repeat(pos - (np.cumsum(cnt) - cnt), cnt) + np.arange(int(cnt.sum()), dtype=np.int64)
            grown = np.column_stack([np.repeat(simplex, cnt, axis=0), e1[at]])
            ok = np.ones(len(grown), bool)
            for col in range(1, grown.shape[1] - 1):
                want = grown[:, col] * k + grown[:, -1]
                where = np.minimum(np.searchsorted(key, want), len(key) - 1)
                ok &= key[where] == want
            return grown[ok]

        tris = extend(np.column_stack([e0, e1]), e1)
        tets = extend(tris, tris[:, 2])
    out.append(c[tris].mean(axis=1))
    if len(tets):
        out.append(c[tets].mean(axis=1))
    return np.concatenate(out)


def critical_points(field, h, seeds, scale):
    """The critical points of ``field`` whose width (module docstring) is below ``NARROW * h``.

    Parameters
    ----------
    field
        ``values_and_gradients`` and ``threshold``.
    h : float
        Cell size of the lattice.
    seeds : (m, 3) float64
        Starting points (``seeds_of_centres``).
    scale : float
        Length scale of the features (a typical element radius): Newton steps are capped at
        half of it and points closer than ``1e-7 scale`` are one point.

    Returns
    -------
    points : (p, 3) float64
        Sorted by width, narrowest first.
    width : (p,) float64
    evaluations : int
        Field evaluations spent (a Hessian is six gradients).
    """
    T = float(field.threshold)
    x = np.asarray(seeds, dtype=np.float64).reshape(-1, 3)
    eps = 1e-5 * scale
    cap = 0.5 * scale
    packed = field.native_arrays() if hasattr(field, "native_arrays") else None
    if packed is not None:  # the same Newton in C, with the analytic Hessian
        out, spent = native.mb_critical(packed, x, T, h, scale, cap, _BAND, _ITERATIONS)
        out = _distinct(out[np.isfinite(out[:, 0])], scale)
        return _narrow(out[:, :3], out[:, 3], out[:, 4], h, T, spent)
    F, G = field.values_and_gradients(x)
    spent = len(x)
    x = x[F != 0]  # outside every support: no feature there
    found = []
    for it in range(_ITERATIONS):
        if not len(x):
            break
        F, G = field.values_and_gradients(x)
        H = _hessians(field, x, eps)
        spent += 7 * len(x)
        step = -_solve3(H, G)
        length = np.linalg.norm(step, axis=1)
        ok = np.isfinite(length) & (F != 0)  # F = 0: outside every support, no feature
        curv = np.abs(H).reshape(-1, 9).max(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            width = np.sqrt(2.0 * np.abs(F - T) / curv)
        # on the way in, keep only what could still end narrower than a cell (a loose band
        # first: a seed's own F is not yet its critical point's)
        ok &= width < _BAND[min(it, len(_BAND) - 1)] * h
        done = ok & (length <= 1e-9 * scale)
        found.append(x[done] + step[done])  # the last step taken: Newton's error is its square
        go = ok & ~done
        s = step[go] * np.minimum(1.0, cap / length[go])[:, None]
        x = x[go] + s
        x = _distinct(x, scale, 1e-4)  # seeds running into one point go on as one
    P = np.concatenate(found) if found else np.zeros((0, 3))
    if not len(P):
        return np.zeros((0, 3)), np.zeros(0), spent
    P = _distinct(P, scale)
    F, _ = field.values_and_gradients(P)
    H = _hessians(field, P, eps)
    spent += 7 * len(P)
    lam = np.abs(np.linalg.eigvalsh(H)).max(axis=1)
    return _narrow(P, F - T, lam, h, T, spent)


def _distinct(rows, scale, tol=1e-7):
    """``rows`` whose points (the first 3 columns) are more than ~``tol scale`` apart, in order."""
    key = np.round(rows[:, :3] / (tol * scale)).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return rows[np.sort(first)]


def _narrow(P, excess, lam, h, T, spent):
    """The points narrower than ``h``, narrowest first (see :func:`critical_points`)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        width = np.sqrt(2.0 * np.abs(excess) / lam)
    # a point at T itself (to rounding) is a singular point of the surface (two blobs touching
    # at a pinch): no lattice decides its sign, and a lattice point there would put a vertex
    # where the surface has no normal, so it is left to the lattice as it falls
    keep = np.isfinite(width) & (width < NARROW * h) & (np.abs(excess) > 1e-12 * max(abs(T), 1e-300))
    order = np.argsort(width[keep], kind="stable")
    return P[keep][order], width[keep][order], spent
