"""Distance of a triangle mesh from an implicit surface ``F = T``, measured between vertices.

A polygonizer that puts every vertex on the surface has a vertex residual at rounding, yet its
flat triangles cut the curved surface: what a user means by "how far is the mesh from the
surface" is the distance of the *faces*. This module samples every face (centroid and
edge midpoints: a triangle's largest deviation from a smooth surface is near its centroid for a
small convex patch and near an edge for a sliver) and projects each sample onto ``F = T`` along the field's gradient by a
safeguarded, bracketed root search. A sample that finds no root within ``reach`` (the cell size)
along its gradient line counts as ``reach``, never as zero: a face that left the surface is
reported, not hidden.

The distance along the gradient line is at least the Euclidean distance to the surface, so the
figure errs on the safe side; to first order the two agree.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mesh_distance"]

# barycentric sample points of a triangle: centroid, 3 edge midpoints, 3 centroid-corner midpoints
_BARY = np.array([[1 / 3, 1 / 3, 1 / 3],
                  [0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.5, 0.0, 0.5],
                  [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])
_ITER = 30
_RTOL = 1e-2  # the last Newton step is below 1e-2 of t: t itself is good to ~1e-4 (quadratic)


def mesh_distance(field, V, triangles, reach, diagonal=None, samples=None, inner=False,
                  closed=False):
    """Distance of the triangles ``V[triangles]`` from ``field = field.threshold``.

    Parameters
    ----------
    field : object with ``threshold`` and ``values_and_gradients(P)``
    V : (n, 3) float64
        Vertex positions.
    triangles : (m, 3) int64
        Vertex ids of each triangle.
    reach : float
        How far a sample searches for the surface along its gradient line (the cell size); a
        sample without a root that near counts as ``reach``.
    diagonal : float, optional
        Length the relative figures are divided by (default: the bounding-box diagonal of ``V``).
    samples : (k, 3) float64, optional
        Barycentric sample points per triangle (default: centroid and edge midpoints, each
        edge midpoint shared by two faces measured once).
    inner : bool
        With the default samples, also the three points half-way from the centroid to the
        corners (more than twice the cost; they change the maximum by a few per cent).
    closed : bool
        The caller guarantees a closed, consistently oriented mesh (every edge once in each
        direction, as the polygonizer's): its ``a < b`` half-edges are its edges, taken without
        the check.

    Returns
    -------
    dict
        ``max``, ``mean`` (relative to ``diagonal``), ``max_abs``, ``mean_abs`` (scene units),
        ``diagonal``, ``samples`` (points measured), ``unbracketed`` (samples without a root
        within ``reach``), ``evaluations`` (field evaluations spent).

    Examples
    --------
    >>> from addon.geometry.implicit.sdf import Sphere, sdf_field
    >>> V = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    >>> d = mesh_distance(sdf_field(Sphere(radius=1.0)), V, np.array([[0, 1, 2]]), 0.5)
    >>> round(d["max_abs"], 6)  # the centroid at 1/sqrt(3) from the centre
    0.42265
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if not len(tri):
        raise ValueError("no triangles to measure")
    if not (np.isfinite(reach) and reach > 0):
        raise ValueError(f"reach must be a finite number > 0 (got {reach})")
    if samples is None:
        P = _default_samples(V, tri, inner, closed)
    else:
        w = np.asarray(samples, dtype=np.float64).reshape(-1, 3)
        P = np.einsum("kj,mjd->mkd", w, V[tri]).reshape(-1, 3)
    dist, unbracketed, spent = _project(field, P, float(reach))
    if diagonal is None:
        diagonal = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    diagonal = diagonal if diagonal > 0 else 1.0
    mx, mean = float(dist.max()), float(dist.mean())
    return {"max": mx / diagonal, "mean": mean / diagonal, "max_abs": mx, "mean_abs": mean,
            "diagonal": float(diagonal), "samples": int(len(P)),
            "unbracketed": int(unbracketed), "evaluations": int(spent)}


def _default_samples(V, tri, inner, closed=False):
    """Centroids, unique edge midpoints (and centroid-corner midpoints) of the triangles."""
    T = V[tri]
    c = T.mean(axis=1)
    if closed:
        a, b = tri.ravel(), tri[:, [1, 2, 0]].ravel()
        mids = 0.5 * (V[a[a < b]] + V[b[a < b]])
    else:
        e = _unique_edges(tri, len(V))
        mids = 0.5 * (V[e // len(V)] + V[e % len(V)])
    if not inner:
        return np.concatenate([c, mids])
    return np.concatenate([c, mids, (0.5 * (T + c[:, None, :])).reshape(-1, 3)])


def _unique_edges(tri, n):
    """Keys ``a * n + b`` (a < b) of the triangles' edges, each once. A closed, consistently
    oriented mesh has every edge once in each direction, so its ``a < b`` half-edges are the
    edges (checked against the ``a > b`` ones: two sorts, no hashing); any other mesh: unique."""
    a = tri.ravel()
    b = tri[:, [1, 2, 0]].ravel()
    up = np.sort(a[a < b] * n + b[a < b])
    down = np.sort(b[a > b] * n + a[a > b])
    if len(up) + len(down) == len(a) and np.array_equal(up, down) and (len(up) < 2 or (np.diff(up) > 0).all()):
        return up
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return np.unique(lo * n + hi)


def _project(field, P, reach):
    """Distance from each point to ``F = T`` along its gradient line, at most ``reach``.

    The line runs from ``p`` towards the surface (down the gradient where ``F > T``, up where
    ``F < T``). A bracket is sought at the first-order estimate ``2 |F - T| / |grad F|`` (capped
    at ``reach``), then at ``reach``; inside it, safeguarded Newton (a Newton step where it stays
    in the bracket, bisection otherwise; Numerical Recipes' rtsafe) converges whatever the
    gradient does. Returns the distances, the number of unbracketed points and the evaluations.
    """
    fast = getattr(field, "gradient_line_distance", None)
    fast = fast(P, reach, _RTOL, _ITER) if fast is not None else None
    if fast is not None:
        return fast  # the same search, point by point in C
    T = field.threshold
    F, G = field.values_and_gradients(P)
    spent = len(P)
    r = F - T
    g = np.linalg.norm(G, axis=1)
    dist = np.zeros(len(P))
    on = r == 0
    todo = np.flatnonzero(~on)
    if not len(todo):
        return dist, 0, spent
    s = np.sign(r[todo])
    with np.errstate(divide="ignore", invalid="ignore"):
        d = -(s / np.where(g[todo] > 0, g[todo], np.inf))[:, None] * G[todo]
    flat = g[todo] == 0
    d[flat] = 0.0
    P0, u0 = P[todo], s * r[todo]  # u = sign * (F - T): > 0 at the start, root where u = 0
    with np.errstate(divide="ignore", invalid="ignore"):
        first = np.where(flat, reach, np.minimum(2.0 * np.abs(r[todo]) / g[todo], reach))
    lo, hi = np.zeros(len(todo)), np.full(len(todo), np.nan)
    ulo = u0.copy()
    for trial in (first, np.full(len(todo), reach)):
        need = np.flatnonzero(np.isnan(hi) & ~flat)
        if not len(need):
            break
        q = P0[need] + trial[need, None] * d[need]
        Fq = field.values(q)
        spent += len(need)
        uq = s[need] * (Fq - T)
        crossed = uq <= 0
        hi[need[crossed]] = trial[need[crossed]]
        grow = need[~crossed]
        lo[grow], ulo[grow] = trial[grow], uq[~crossed]
    ok = ~np.isnan(hi)
    out = np.full(len(todo), reach)
    idx = np.flatnonzero(ok)
    if len(idx):
        a, b = lo[idx], hi[idx]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.abs(r[todo][idx]) / g[todo][idx]  # the first-order estimate: Newton's start
        t = np.where((t > a) & (t < b), t, 0.5 * (a + b))
        act = np.arange(len(idx))
        for _ in range(_ITER):
            if not len(act):
                break
            k = idx[act]
            q = P0[k] + t[act, None] * d[k]
            Fq, Gq = field.values_and_gradients(q)
            spent += len(act)
            u = s[k] * (Fq - T)
            du = s[k] * np.einsum("ij,ij->i", Gq, d[k])
            a[act] = np.where(u > 0, t[act], a[act])
            b[act] = np.where(u <= 0, t[act], b[act])
            with np.errstate(divide="ignore", invalid="ignore"):
                tn = t[act] - u / du
            bad = ~((tn >= a[act]) & (tn <= b[act]))
            tn = np.where(u == 0, t[act], np.where(bad, 0.5 * (a[act] + b[act]), tn))
            step = np.abs(tn - t[act])
            t[act] = tn
            done = (step <= _RTOL * np.maximum(t[act], reach * 1e-6)) | (u == 0)
            act = act[~done]
        out[idx] = np.clip(t, 0.0, reach)
    dist[todo] = out
    return dist, int((~ok).sum()), spent
