"""Distance of a triangle mesh from an implicit surface ``F = T``, measured between vertices.

A polygonizer that puts every vertex on the surface has a vertex residual at rounding, yet its
flat triangles cut the curved surface: what a user means by "how far is the mesh from the
surface" is the distance of the *faces*. This module samples every face (centroid and
edge midpoints: a triangle's largest deviation from a smooth surface is near its centroid for a
small convex patch and near an edge for a sliver) and measures each sample's distance from
``F = T`` along the field's gradient, always inside a bracket:

1. the first-order estimate ``t1 = |F - T| / |grad F|`` is accepted when ``F`` has crossed ``T``
   at ``(1 + delta) t1 <= reach / 10`` along the gradient line (one evaluation without
   gradient): the root is then within ``(0, (1 + delta) t1]``; the maximum takes that upper
   end, the mean ``t1`` (second-order accurate; with ``delta = 0.05`` the maximum is at most
   5 % high). Nearly every sample of a fine enough mesh ends here;
2. otherwise a bracket at ``2 t1`` then at ``reach`` (the cell size) along the line, and a
   safeguarded Newton search inside it;
3. where that line finds no root within ``reach`` (it runs along a valley of the field, near a
   saddle, while the surface is close the other way), a polyline along the gradient *curve*
   (steps of ``t1`` clamped to ``[reach / 32, reach / 8]``) until ``F`` crosses ``T``, the root
   bisected on its last step;
4. after 2 or 3, foot-point steps: the sample projected onto the tangent plane at the surface
   point found, that point's line root the next surface point, while it comes nearer (a
   gradient line that turns ends far from the nearest point: seen 1.6x off near saddles). The
   distance to a surface point bounds the distance.

A sample that still finds no root within ``reach`` counts as ``reach``, never as zero; when the
vertices lie on the surface (``on_surface``), the distance to the face's nearest vertex (half
an edge for a midpoint) bounds it too. Every figure is thus an upper bound of the distance along
some path to the surface, which is at least the Euclidean distance; to first order they agree.
With the ``advgfx_native`` library a metaball field does all of this in one C pass
(:meth:`~.metaballs.MetaballField.face_distance`). There, with ``on_surface``, a sample whose
vertex bound is at most the running maximum cannot raise the maximum, so it skips step 1's
check (one evaluation instead of two; the mean takes its ``t1``, capped by the bound, when
``t1`` is in step 1's range): the maximum is the same, the mean that of step 1 wherever its
check would have passed. Given the vertices' unit ``normals`` (the polygonizer has them), a
sample whose vertices' normals agree within ~26 degrees gets the second-order estimate of a
flat triangle's distance from a quadratic surface through its corners (a midpoint:
``|(w - u).(Nw - Nu)| / 8``, a centroid: ``|sum over the edges| / 18``), and when that is at
most half the running maximum (or its vertex bound is at most the maximum) it is the sample's
figure for the mean, with no evaluation; the samples where the normals turn (the largest
distances) and those with the largest estimates are measured first, so the maximum is the
measured one (on both benchmark scenes the same as with every sample measured, the mean within
0.3 %; 30k evaluations instead of 250k at cell 0.2).
"""

from __future__ import annotations

import numpy as np

from ..mesh.bounds import bounding_box_diagonal

__all__ = ["mesh_distance"]

# barycentric sample points of a triangle: centroid, 3 edge midpoints, 3 centroid-corner midpoints
_BARY = np.array([[1 / 3, 1 / 3, 1 / 3],
                  [0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.5, 0.0, 0.5],
                  [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])
_ITER = 30
_RTOL = 1e-2  # the last Newton step is below 1e-2 of t: t itself is good to ~1e-4 (quadratic)
DELTA = 0.05  # the first-order estimate is accepted when F crosses T at (1 + DELTA) times it
_BISECT = 6  # halvings of the polyline's last step
_FIRST_ORDER_REACH = 0.1  # farther off, the surface may be nearer in another direction: search


def mesh_distance(field, V, triangles, reach, diagonal=None, samples=None, inner=False,
                  closed=False, on_surface=False, delta=DELTA, normals=None):
    """Distance of the triangles ``V[triangles]`` from ``field = field.threshold``.

    Parameters
    ----------
    field : object with ``threshold`` and ``values_and_gradients(P)``
    V : (n, 3) float64
        Vertex positions.
    triangles : (m, 3) int64
        Vertex ids of each triangle.
    reach : float
        How far a sample searches for the surface (the cell size); a sample without a root that
        near counts as ``reach``.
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
    on_surface : bool
        The caller guarantees the vertices lie on ``F = T`` (to rounding, as the polygonizer's
        edge roots): a default sample's distance is then also bounded by its nearest vertex's.
    delta : float
        Margin of the first-order shortcut (0: off, every sample searched in full).
    normals : (n, 3) float64, optional
        Unit surface normals at the vertices (with ``on_surface``): in the C pass, a sample that
        cannot raise the maximum and whose vertices' normals agree within ~26 degrees adds the
        second-order estimate from them to the mean, without evaluating the field (see the
        module docstring). The maximum does not depend on them.

    Returns
    -------
    dict
        ``max``, ``mean`` (relative to ``diagonal``), ``max_abs``, ``mean_abs`` (scene units),
        ``diagonal``, ``samples`` (points measured), ``unbracketed`` (samples without a root
        within ``reach``), ``evaluations`` (field evaluations spent), ``first_order`` (samples
        whose first-order estimate the bracket accepted), ``second_order`` (samples whose mean
        figure is the normals' estimate).

    Examples
    --------
    >>> from addon.geometry.implicit.sdf import Sphere, sdf_field
    >>> V = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    >>> d = mesh_distance(sdf_field(Sphere(radius=1.0)), V, np.array([[0, 1, 2]]), 0.5, delta=0)
    >>> round(d["max_abs"], 6)  # the centroid at 1/sqrt(3) from the centre
    0.42265
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if not len(tri):
        raise ValueError("no triangles to measure")
    if not (np.isfinite(reach) and reach > 0):
        raise ValueError(f"reach must be a finite number > 0 (got {reach})")
    if not (np.isfinite(delta) and delta >= 0):
        raise ValueError(f"delta must be a finite number >= 0 (got {delta})")
    if diagonal is None:
        diagonal = bounding_box_diagonal(V)  # column by column: 25x the axis-0 reduction
    diagonal = diagonal if diagonal > 0 else 1.0
    fast = getattr(field, "face_distance", None) if samples is None and not inner else None
    if fast is not None:
        edges = None
        if not closed and not _half_edges_are_edges(tri, len(V)):
            e = _unique_edges(tri, len(V))
            edges = np.column_stack([e // len(V), e % len(V)])
        got = fast(V, tri, edges, float(reach), float(delta), _RTOL, _ITER, on_surface,
                   normals if on_surface else None)
        if got is not None:
            mx, total, n, unbracketed, spent, first, second = got
            return _figures(mx, total / n, diagonal, n, unbracketed, spent, first, second)
    bound = None
    if samples is None:
        P, bound = _default_samples(V, tri, inner, closed)
        if not on_surface:
            bound = None
    else:
        w = np.asarray(samples, dtype=np.float64).reshape(-1, 3)
        P = np.einsum("kj,mjd->mkd", w, V[tri]).reshape(-1, 3)
    est, up, unbracketed, spent, first = _project(field, P, float(reach), float(delta))
    if bound is not None:
        est, up = np.minimum(est, bound), np.minimum(up, bound)
    return _figures(float(up.max()), float(est.mean()), diagonal, len(P), unbracketed, spent,
                    first)


def _figures(mx, mean, diagonal, n, unbracketed, spent, first, second=0):
    return {"max": mx / diagonal, "mean": mean / diagonal, "max_abs": mx, "mean_abs": mean,
            "diagonal": float(diagonal), "samples": int(n), "unbracketed": int(unbracketed),
            "evaluations": int(spent), "first_order": int(first), "second_order": int(second)}


def _half_edges_are_edges(tri, n):
    """Whether the ``a < b`` half-edges of ``tri`` are its edges in the order the C pass meets
    them (closed and consistently oriented: each edge once each way)."""
    a, b = tri.ravel(), tri[:, [1, 2, 0]].ravel()
    up = np.sort(a[a < b] * n + b[a < b])
    down = np.sort(b[a > b] * n + a[a > b])
    return len(up) == len(down) and np.array_equal(up, down) and (len(up) < 2 or (np.diff(up) > 0).all())


def _default_samples(V, tri, inner, closed=False):
    """Centroids, unique edge midpoints (and centroid-corner midpoints) of the triangles, and
    each one's distance to its nearest vertex (a bound when the vertices are on the surface)."""
    T = V[tri]
    c = T.mean(axis=1)
    if closed:
        a, b = tri.ravel(), tri[:, [1, 2, 0]].ravel()
        ea, eb = a[a < b], b[a < b]
    else:
        e = _unique_edges(tri, len(V))
        ea, eb = e // len(V), e % len(V)
    mids = 0.5 * (V[ea] + V[eb])
    points = [c, mids]
    bounds = [np.linalg.norm(T - c[:, None, :], axis=2).min(axis=1),
              0.5 * np.linalg.norm(V[ea] - V[eb], axis=1)]
    if inner:
        q = 0.5 * (T + c[:, None, :])
        points.append(q.reshape(-1, 3))
        bounds.append(np.linalg.norm(q - T, axis=2).ravel())
    return np.concatenate(points), np.concatenate(bounds)


def _unique_edges(tri, n):
    """Keys ``a * n + b`` (a < b) of the triangles' edges, each once: the ``a < b`` half-edges of
    a closed, consistently oriented mesh (two sorts, no hashing), else np.unique."""
    a = tri.ravel()
    b = tri[:, [1, 2, 0]].ravel()
    if _half_edges_are_edges(tri, n):
        return np.sort(a[a < b] * n + b[a < b])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return np.unique(lo * n + hi)


def _project(field, P, reach, delta=0.0):
    """Distance from each point to ``F = T`` along the gradient (the module's steps).

    Returns ``est`` (n,) (the mean's figures), ``up`` (n,) (upper bounds: the maximum's), the
    number of unbracketed points, the evaluations and the number of first-order estimates
    accepted. Without ``delta``, a field with ``gradient_line_distance`` does it in C.
    """
    fast = getattr(field, "gradient_line_distance", None) if delta == 0 else None
    fast = fast(P, reach, _RTOL, _ITER) if fast is not None else None
    if fast is not None:
        d, unbracketed, spent = fast  # the same search, point by point in C
        return d, d, unbracketed, spent, 0
    T = field.threshold
    F, G = field.values_and_gradients(P)
    spent = len(P)
    r = F - T
    g = np.linalg.norm(G, axis=1)
    est, up = np.full(len(P), reach), np.full(len(P), reach)
    on = r == 0
    est[on] = up[on] = 0.0
    todo = np.flatnonzero(~on & (g > 0))  # a flat point off the surface: unbracketed
    s = np.sign(r[todo])
    t1 = np.abs(r[todo]) / g[todo]
    first = 0
    if delta > 0:
        cand = np.flatnonzero((1.0 + delta) * t1 <= _FIRST_ORDER_REACH * reach)
        k = todo[cand]
        Fq = field.values(P[k] - (s[cand] / g[k] * (1.0 + delta) * t1[cand])[:, None] * G[k])
        spent += len(cand)
        ok = cand[s[cand] * (Fq - T) <= 0]
        est[todo[ok]], up[todo[ok]] = t1[ok], (1.0 + delta) * t1[ok]
        first = len(ok)
        keep = np.ones(len(todo), bool)
        keep[ok] = False
        todo, s, t1 = todo[keep], s[keep], t1[keep]
    t, d, n = _line_roots(field, P[todo], r[todo], G[todo], reach)
    spent += n
    Y = P[todo] + np.where(np.isnan(t), 0.0, t)[:, None] * d
    best = t.copy()
    miss = np.flatnonzero(np.isnan(t))
    k = todo[miss]
    Yp, n = _gradient_path(field, P[k], s[miss], -(s[miss] / g[k])[:, None] * G[k], t1[miss],
                           reach)
    spent += n
    Y[miss] = Yp
    best[miss] = np.linalg.norm(Yp - P[k], axis=1)  # nan where the path found no root
    found = np.flatnonzero(~np.isnan(best))
    best[found], n = _foot_points(field, P[todo[found]], Y[found], best[found], reach)
    spent += n
    est[todo[found]] = up[todo[found]] = best[found]
    unbracketed = int((~on & (g == 0)).sum() + np.isnan(best).sum())
    return est, up, unbracketed, spent, first


def _line_roots(field, X, r, G, reach):
    """The root of ``F - T`` along the gradient line from each ``X`` (``r = F - T`` != 0 there,
    ``G`` its gradient, not 0): a bracket at ``2 |r| / |G|`` (capped at ``reach``), then at
    ``reach``, and safeguarded Newton inside it (a Newton step where it stays in the bracket,
    bisection otherwise; Numerical Recipes' rtsafe). Returns ``t`` (nan: no bracket), the unit
    directions ``d`` and the evaluations."""
    T = field.threshold
    g = np.linalg.norm(G, axis=1)
    s = np.sign(r)
    d = -(s / g)[:, None] * G
    t1 = np.abs(r) / g
    spent = 0
    lo, hi = np.zeros(len(X)), np.full(len(X), np.nan)
    for trial in (np.minimum(2.0 * t1, reach), np.full(len(X), reach)):
        need = np.flatnonzero(np.isnan(hi) & (lo < reach))  # a first trial at reach: not twice
        if not len(need):
            break
        Fq = field.values(X[need] + trial[need, None] * d[need])
        spent += len(need)
        crossed = s[need] * (Fq - T) <= 0
        hi[need[crossed]] = trial[need[crossed]]
        lo[need[~crossed]] = trial[need[~crossed]]
    out = np.full(len(X), np.nan)
    idx = np.flatnonzero(~np.isnan(hi))
    if len(idx):
        a, b = lo[idx], hi[idx]
        t = np.where((t1[idx] > a) & (t1[idx] < b), t1[idx], 0.5 * (a + b))
        act = np.arange(len(idx))
        for _ in range(_ITER):
            if not len(act):
                break
            k = idx[act]
            Fq, Gq = field.values_and_gradients(X[k] + t[act, None] * d[k])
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
    return out, d, spent


def _gradient_path(field, X, s, d, tk, reach):
    """A polyline along the gradient curve from each ``X`` until ``F`` crosses ``T`` (steps of
    ``tk`` clamped to ``[reach / 32, reach / 8]``, the root bisected on the last step, its upper
    end kept): the surface points reached (nan where none within ``reach``) and the
    evaluations."""
    T = field.threshold
    X, d, tk = X.copy(), d.copy(), tk.copy()
    path = np.zeros(len(X))
    out = np.full((len(X), 3), np.nan)
    act = np.arange(len(X))
    spent = 0
    while len(act):
        step = np.minimum(np.clip(tk[act], reach / 32.0, reach / 8.0), reach - path[act])
        Q = X[act] + step[:, None] * d[act]
        Fn, Gn = field.values_and_gradients(Q)
        spent += len(act)
        rn = Fn - T
        cross = s[act] * rn <= 0
        c = act[cross]
        if len(c):
            a0, b0 = np.zeros(len(c)), step[cross]
            for _ in range(_BISECT):
                m = 0.5 * (a0 + b0)
                inside = s[c] * (field.values(X[c] + m[:, None] * d[c]) - T) <= 0
                spent += len(c)
                b0, a0 = np.where(inside, m, b0), np.where(inside, a0, m)
            out[c] = X[c] + b0[:, None] * d[c]
        o, keep = act[~cross], ~cross
        X[o] = Q[keep]
        path[o] += step[keep]
        g = np.linalg.norm(Gn[keep], axis=1)
        alive = (g > 0) & (path[o] < reach * (1.0 - 1e-12))
        o, g, Gk, rk = o[alive], g[alive], Gn[keep][alive], rn[keep][alive]
        d[o] = -(s[o] / g)[:, None] * Gk
        tk[o] = np.abs(rk) / g
        act = o
    return out, spent


def _foot_points(field, P, Y, best, reach, steps=4, points=False):
    """Up to ``steps`` foot-point steps from the surface points ``Y`` found for ``P``: ``P``
    projected onto the tangent plane at ``Y``, that point's line root the next ``Y``, kept while
    it is nearer (by 1e-3). Returns the distances to the last ``Y`` (surface points: upper
    bounds), with ``points`` those ``Y`` too, and the evaluations."""
    T = field.threshold
    Y, best = Y.copy(), best.copy()
    act = np.arange(len(P))
    spent = 0
    for _ in range(steps):
        if not len(act):
            break
        _, Gy = field.values_and_gradients(Y[act])
        spent += len(act)
        gy = np.linalg.norm(Gy, axis=1)
        ok = gy > 0
        act, Gy, gy = act[ok], Gy[ok], gy[ok]
        n = Gy / gy[:, None]
        w = np.einsum("ij,ij->i", P[act] - Y[act], n)
        Q = P[act] - w[:, None] * n
        ok = np.linalg.norm(Q - Y[act], axis=1) > 1e-3 * best[act]
        act, Q = act[ok], Q[ok]
        if not len(act):
            break
        Fq, Gq = field.values_and_gradients(Q)
        spent += len(act)
        rq = Fq - T
        flat = (rq != 0) & ~Gq.any(axis=1)
        act, Q, rq, Gq = act[~flat], Q[~flat], rq[~flat], Gq[~flat]
        Z = Q.copy()
        moving = np.flatnonzero(rq != 0)
        t, dq, n_ev = _line_roots(field, Q[moving], rq[moving], Gq[moving], reach)
        spent += n_ev
        Z[moving] = Q[moving] + np.where(np.isnan(t), 0.0, t)[:, None] * dq
        good = np.ones(len(act), bool)
        good[moving[np.isnan(t)]] = False
        dz = np.linalg.norm(Z - P[act], axis=1)
        good &= dz < best[act] * (1.0 - 1e-3)
        act, Z, dz = act[good], Z[good], dz[good]
        best[act], Y[act] = dz, Z
    return (best, Y, spent) if points else (best, spent)
