"""Error-driven adaptive refinement of a polygonized implicit surface (``target_error``).

Velho's scheme ("Simple and efficient polygonization of implicit surfaces", JGT 1(2), 1996): a
uniform base polygonization at a cell where the topology is right, then adaptive subdivision of
its triangles where they are too far from the surface, each new vertex projected onto it. Here
the criterion is not a curvature estimate but the measured distance itself (the same samples
and the same bracketed search as :mod:`.distance`, so what stops the refinement is what the
report says):

1. every face's centroid and every edge's midpoint is measured (points that find no root within
   the base cell count as the cell, so they are refined, never taken as on the surface);
2. an edge whose midpoint is farther than the target is marked, and so is the longest edge of a
   face whose centroid is; then, until nothing changes, the longest edge of every face with a
   marked edge (Rivara's longest-edge bisection, "Mesh refinement processes based on the
   generalized bisection of simplices", SIAM J. Numer. Anal. 21, 1984: the closure keeps the
   mesh conforming, a split edge splits both its faces, and the angles bounded away from 0);
3. each face is cut by its longest edge's midpoint towards the opposite corner, and its other
   marked edges' midpoints cut the two halves (two, three or four triangles, each a part of the
   face with its orientation); every new vertex is the measurement's surface point for its
   midpoint (the gradient line's root, else the gradient curve's, then foot-point steps towards
   the nearest surface point), put on the surface to rounding by the polygonizer's own
   safeguarded Newton on a bracket along its gradient (:func:`.polygonize._edge_roots`), like
   the base vertices;
4. fold-overs: a child folds when its normal turns against the surface normals at its corners
   where the face it cuts agreed with its own. Then the vertex is tried at the root along its
   edge's mean normal (across a concave crease the nearest point is on one wall, this is the
   crease's bottom); then the face is split whole (its other edges too); only then is the edge
   blocked (with every split that needs it as its longest edge, in a fixpoint); a midpoint
   without a bracketed root is treated the same way;
5. the crease flips (:mod:`.flips`) run again on the refined mesh, the changed faces measured
   anew; rounds repeat until no sample is above the target or a cap (rounds, vertices, only
   blocked splits left) stops it, which is reported.

Edge splits and flips keep a closed, oriented 2-manifold closed, oriented and manifold with the
same components and Euler characteristic: the topology is the base mesh's.
"""

from __future__ import annotations

import numpy as np

from ..mesh.bounds import row_norms
from .closed_mesh import closed_topology
from .distance import _ITER, _RTOL, DELTA, _foot_points, _gradient_path, _project
from .flips import flip_creased_edges

__all__ = ["refine_to_error"]

_BRACKET_STEPS = 60


def _edge_table(faces, n):
    """Unique edges ``(E, 2)`` (a < b) sorted by key ``a * n + b``, their keys, and each face's
    edge ids ``(F, 3)`` (edge k runs from corner k to corner k + 1): from the closed mesh's
    half-edges (:func:`.closed_mesh.closed_topology`, in C with the library), else a sort."""
    topo = closed_topology(n, faces)
    if topo is not None:
        e = topo.edges
        return e, e[:, 0] * n + e[:, 1], topo.corner_edge.reshape(-1, 3)
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    keys = np.minimum(a, b) * n + np.maximum(a, b)
    uniq, inv = np.unique(keys, return_inverse=True)
    return np.column_stack([uniq // n, uniq % n]), uniq, inv.reshape(-1, 3)


def _measure(field, V, faces, edges, face_ids, edge_ids, on, reach, limit):
    """Distances (upper bounds) of the centroids of ``faces[face_ids]`` and the midpoints of
    ``edges[edge_ids]``, as :func:`.distance.mesh_distance` measures them: a sample whose
    distance to its nearest vertex (on the surface) is at most ``limit`` takes that bound with
    no evaluation; the others the bracketed search with the first-order shortcut (its upper
    end, at most :data:`.distance.DELTA` high)."""
    T3 = V[faces[face_ids]]
    c = T3.mean(axis=1)
    ea, eb = edges[edge_ids, 0], edges[edge_ids, 1]
    P = np.concatenate([c, 0.5 * (V[ea] + V[eb])])
    if not len(P):
        return np.zeros(0), np.zeros(0), 0
    bound = np.concatenate([np.linalg.norm(T3 - c[:, None, :], axis=2).min(axis=1),
                            0.5 * row_norms(V[ea] - V[eb])])
    bound[~np.concatenate([on[faces[face_ids]].all(axis=1), on[ea] & on[eb]])] = np.inf
    d = bound.copy()
    todo = np.flatnonzero(bound > limit)
    spent = 0
    if len(todo):
        d[todo], spent = _first_order_or_search(field, P[todo], float(reach))
        d[todo] = np.minimum(d[todo], bound[todo])
    k = len(face_ids)
    return d[:k], d[k:], int(spent)


def _first_order_or_search(field, P, reach):
    """Upper bounds of the distance from ``P`` to ``F = T``, as :func:`.distance._project`
    with its first-order shortcut: ``(1 + DELTA) t1`` where ``F`` crosses ``T`` there along the
    gradient line (``t1 = |F - T| / |grad F|`` within a tenth of ``reach``), else the full
    bracketed search, in C for a metaball field (``gradient_line_distance``)."""
    T = field.threshold
    F, G = field.values_and_gradients(P)
    g = row_norms(G)
    r = F - T
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(r == 0, 0.0, np.abs(r) / g)
    d = np.where(r == 0, 0.0, np.nan)
    cand = np.flatnonzero((r != 0) & (g > 0) & ((1.0 + DELTA) * t1 <= 0.1 * reach))
    Fq = field.values(P[cand] - (np.sign(r[cand]) / g[cand] * (1.0 + DELTA) * t1[cand])[:, None]
                      * G[cand])
    ok = cand[np.sign(r[cand]) * (Fq - T) <= 0]
    d[ok] = (1.0 + DELTA) * t1[ok]
    spent = len(P) + len(cand)
    rest = np.flatnonzero(np.isnan(d))
    if len(rest):
        fast = getattr(field, "gradient_line_distance", None)
        got = fast(P[rest], reach, _RTOL, _ITER) if fast is not None else None
        if got is not None:
            d[rest], _, n_ev = got
        else:
            _, d[rest], _, n_ev, _ = _project(field, P[rest], reach, 0.0)
        spent += n_ev
    return d, spent


def _line_root(field, X, reach):
    """The root of ``F - T`` along the gradient line from each ``X`` within ``reach``, to
    rounding (a bracket at twice the first-order distance, then at ``reach``; the polygonizer's
    safeguarded Newton inside it, :func:`.polygonize._edge_roots`): ``(Y, ok, evaluations)``,
    ``ok`` False (``Y = X``) where no bracket holds a root."""
    from .polygonize import _edge_roots

    T = field.threshold
    F, G = field.values_and_gradients(X)
    g = row_norms(G)
    r = F - T
    Y = X.copy()
    ok = np.abs(r) <= 4.0 * np.finfo(np.float64).eps * (abs(T) + np.abs(F))  # at rounding
    move = np.flatnonzero(~ok & (g > 0))
    spent = len(X)
    if len(move):
        s = np.sign(r[move])
        d = -(s / g[move])[:, None] * G[move]
        t1 = np.abs(r[move]) / g[move]
        hi = np.full(len(move), np.nan)
        for trial in (np.minimum(2.0 * t1, reach), np.full(len(move), reach)):
            need = np.flatnonzero(np.isnan(hi))
            if not len(need):
                break
            Fq = field.values(X[move[need]] + trial[need, None] * d[need])
            spent += len(need)
            crossed = s[need] * (Fq - T) <= 0
            hi[need[crossed]] = trial[need[crossed]]
        got = np.flatnonzero(~np.isnan(hi))
        k = move[got]
        Yk, n_ev = _edge_roots(field, T, X[k], X[k] + hi[got, None] * d[got], r[k] > 0, None,
                               None, np.clip(t1[got] / hi[got], 0.0, 1.0), _BRACKET_STEPS)
        spent += n_ev
        Y[k] = Yk
        ok[k] = True
    return Y, ok, spent


def _project_midpoints(field, M, reach):
    """Surface points for the midpoints ``M``, the measurement's (:mod:`.distance`): the root
    along the gradient line, else along the gradient curve, then foot-point steps towards the
    nearest surface point, the point reached then put on the surface to rounding by its own
    line root. Returns ``(Y, G, ok, evaluations)``, ``ok`` False where no root is within
    ``reach`` (or the gradient vanishes there)."""
    Y, ok, spent = _line_root(field, M, reach)
    miss = np.flatnonzero(~ok)
    if len(miss):
        F, G = field.values_and_gradients(M[miss])
        g = row_norms(G)
        live = g > 0
        miss, F, G, g = miss[live], F[live], G[live], g[live]
        s = np.sign(F - field.threshold)
        Yp, n_ev = _gradient_path(field, M[miss], s, -(s / g)[:, None] * G,
                                  np.abs(F - field.threshold) / g, reach)
        spent += len(live) + n_ev
        found = ~np.isnan(Yp[:, 0])
        Y[miss[found]] = Yp[found]
        ok[miss[found]] = True
    k = np.flatnonzero(ok)
    best = row_norms(Y[k] - M[k])
    nearer, Z, n_ev = _foot_points(field, M[k], Y[k], best, reach, points=True)
    spent += n_ev
    redo = (nearer < best) | np.isin(k, miss)  # off a line root to rounding: polish
    Y[k] = Z
    if redo.any():
        Yr, ok_r, n_ev = _line_root(field, Y[k[redo]], reach)
        spent += n_ev
        Y[k[redo]] = Yr
        ok[k[redo]] = ok_r
    Fy, Gy = field.values_and_gradients(Y)
    spent += len(Y)
    ok &= row_norms(Gy) > 0
    return Y, Gy, ok, spent


def _rotate_to_longest(V, faces, fe):
    """Faces and their edge ids rotated so that local edge 0 (corners 0 -> 1) is the longest."""
    P = V[faces]
    length = np.stack([np.einsum("ij,ij->i", d, d) for d in (P[:, (k + 1) % 3] - P[:, k]
                                                            for k in range(3))], axis=1)
    L = np.argmax(length, axis=1)
    rot = (L[:, None] + np.arange(3)[None]) % 3
    return np.take_along_axis(faces, rot, axis=1), np.take_along_axis(fe, rot, axis=1)


def _close(marked, fe_rot, blocked):
    """Rivara's closure: the longest edge of every face with a marked edge is marked; blocked
    edges unmarked, and then every face whose longest edge is unmarked unmarks its others."""
    while True:
        has = marked[fe_rot].any(axis=1)
        need = has & ~marked[fe_rot[:, 0]]
        if not need.any():
            break
        marked[fe_rot[need, 0]] = True
    marked &= ~blocked
    while True:
        bad = marked[fe_rot[:, 1:]].any(axis=1) & ~marked[fe_rot[:, 0]]
        if not bad.any():
            return marked
        marked[fe_rot[bad, 1:].ravel()] = False


def _split(faces_rot, fe_rot, new_id):
    """The split of every face whose longest edge (local 0) has a new vertex (``new_id`` >= 0):
    ``(children (k, 3), parent of each child (k,), the split faces (s,))``."""
    split = np.flatnonzero(new_id[fe_rot[:, 0]] >= 0)
    a, b, c = (faces_rot[split, k] for k in range(3))
    m0, m1, m2 = (new_id[fe_rot[split, k]] for k in range(3))
    h1, h2 = m1 >= 0, m2 >= 0
    parts, parents = [], []
    for tri, where in (((a, m0, c), ~h2), ((a, m0, m2), h2), ((m2, m0, c), h2),
                       ((m0, b, c), ~h1), ((m0, b, m1), h1), ((m0, m1, c), h1)):
        parts.append(np.column_stack([t[where] for t in tri]))
        parents.append(split[where])
    return np.concatenate(parts), np.concatenate(parents), split


def _face_normals(V, tri):
    P = V[tri]
    return np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])


def _folds(V, normals, faces_rot, fe_rot, marked, n, Ye, Ge):
    """The faces whose split by ``marked`` (new vertices ``Ye``, gradients ``Ge`` per edge)
    folds a kid over, and the marked edges of those kids' new vertices. A kid folds over when
    it turns against the surface normals at its corners where the face it cuts agreed with
    those at its own (a face across a crease may disagree already: not a new fold)."""
    cand = np.flatnonzero(marked)
    new_id = np.full(len(marked), -1, np.int64)
    new_id[cand] = n + np.arange(len(cand))
    kids, parent, _ = _split(faces_rot, fe_rot, new_id)
    W = np.concatenate([V, Ye[cand]])
    Nw = np.concatenate([normals, -Ge[cand] / np.maximum(row_norms(Ge[cand]), 1e-300)[:, None]])
    nk, npar = _face_normals(W, kids), _face_normals(V, faces_rot[parent])
    tol = 1e-6 * row_norms(npar)
    was = np.einsum("ij,ij->i", npar, normals[faces_rot[parent]].sum(axis=1)) > tol
    bad = was & (np.einsum("ij,ij->i", nk, Nw[kids].sum(axis=1)) <= tol)
    ids = kids[bad]
    return np.unique(parent[bad]), cand[np.unique(ids[ids >= n]) - n]


def _normal_root(field, M, Nsum, reach):
    """The root of ``F - T`` from each midpoint ``M`` along its ends' mean normal ``Nsum``
    (inwards from outside, outwards from inside: across a crease, where the nearest surface
    point is on one side, this is its bottom, between the two), bracketed within ``reach`` and
    refined to rounding: ``(Y, G, ok, evaluations)``."""
    from .polygonize import _edge_roots

    T = field.threshold
    F = field.values(M)
    length = row_norms(Nsum)
    ok = (length > 1e-3) & (F != T)
    d = np.sign(F - T)[:, None] * Nsum / np.where(length > 0, length, 1.0)[:, None]
    hi = np.full(len(M), np.nan)
    spent = len(M)
    for frac in (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0):
        need = np.flatnonzero(ok & np.isnan(hi))
        if not len(need):
            break
        Fq = field.values(M[need] + frac * reach * d[need])
        spent += len(need)
        crossed = np.sign(F[need] - T) * (Fq - T) <= 0
        hi[need[crossed]] = frac * reach
    ok &= ~np.isnan(hi)
    k = np.flatnonzero(ok)
    Y = M.copy()
    if len(k):
        Y[k], n_ev = _edge_roots(field, T, M[k], M[k] + hi[k, None] * d[k], F[k] > T, None, None,
                                 np.full(len(k), 0.5), _BRACKET_STEPS)
        spent += n_ev
    Fy, G = field.values_and_gradients(Y)
    spent += len(Y)
    ok &= row_norms(G) > 0
    return Y, G, ok, spent


def refine_to_error(field, V, faces, normals, reach, target, *, flip=True, max_rounds=40,
                    max_vertices=4_000_000):
    """Refine a closed, oriented triangle mesh on ``F = T`` until its measured distance from the
    surface is at most ``target`` (scene units) at every sample, or a cap.

    Parameters
    ----------
    field : object with ``threshold``, ``values``, ``values_and_gradients``
    V : (n, 3) float64
        Vertices on the surface (edge roots).
    faces : (m, 3) int64
        Triangles, counter-clockwise seen from outside, closed and manifold.
    normals : (n, 3) float64
        Unit outward normals at the vertices.
    reach : float
        How far a sample or a new vertex searches for the surface (the base cell).
    target : float
        The largest distance allowed, in scene units, as :func:`.distance.mesh_distance`
        measures it (the same samples, bounds and first-order margin).
    flip : bool
        The crease flips after every round.
    max_rounds, max_vertices : int
        Caps.

    Returns
    -------
    V, faces, normals : the refined mesh
    stats : dict
        ``rounds``, ``splits`` (edges split: new vertices), ``refined_faces`` (faces cut),
        ``blocked`` (splits not taken: fold-overs or no root), ``flips``, ``evaluations``,
        ``capped`` (None, ``'rounds'``, ``'vertices'`` or ``'blocked'``: why it stopped with
        samples above the target), ``sample_max`` (the largest sample distance at the end).
    """
    V = np.asarray(V, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    normals = np.asarray(normals, dtype=np.float64)
    T = field.threshold
    F0, G0 = field.values_and_gradients(V)
    g0 = row_norms(G0)
    # on the surface to rounding (as ``_result`` decides it for the whole mesh)
    diagonal = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) if len(V) else 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        on = (F0 == T) | (np.abs(F0 - T) / g0 <= 1e-12 * diagonal)
    limit = target
    stats = dict(rounds=0, splits=0, refined_faces=0, blocked=0, flips=0,
                 evaluations=len(V), capped=None, sample_max=0.0)
    n = len(V)
    edges, keys, fe = _edge_table(faces, n)
    d_face = np.full(len(faces), np.nan)
    d_edge = np.full(len(edges), np.nan)
    blocked_keys = np.zeros(0, np.int64)  # key a * N + b with a fixed N: vertex ids only grow
    N = np.int64(1) << 31
    while True:
        fresh_f, fresh_e = np.flatnonzero(np.isnan(d_face)), np.flatnonzero(np.isnan(d_edge))
        df, de, spent = _measure(field, V, faces, edges, fresh_f, fresh_e, on, reach, limit)
        d_face[fresh_f], d_edge[fresh_e] = df, de
        stats["evaluations"] += spent
        stats["sample_max"] = float(max(d_face.max(), d_edge.max()))
        if stats["sample_max"] <= limit:
            break
        if stats["rounds"] >= max_rounds:
            stats["capped"] = "rounds"
            break
        faces_rot, fe_rot = _rotate_to_longest(V, faces, fe)
        seeds = d_edge > limit
        seeds[fe_rot[d_face > limit, 0]] = True
        ekey = edges[:, 0] * N + edges[:, 1]
        blocked = np.isin(ekey, blocked_keys)
        if not (seeds & ~blocked).any():
            stats["capped"] = "blocked"
            break
        marked = _close(seeds.copy(), fe_rot, blocked)
        # new vertices, per edge once: the measurement's surface point; where a kid folds
        # over, the root along the ends' mean normal; then the whole split of the face; then
        # the edge is blocked
        Ye = np.zeros((len(edges), 3))
        Ge = np.zeros((len(edges), 3))
        oke = np.zeros(len(edges), bool)
        placed = np.zeros(len(edges), bool)
        tried = np.zeros(len(edges), bool)  # the mean-normal root tried
        for _ in range(12):
            cand = np.flatnonzero(marked)
            if not len(cand):
                break
            todo = cand[~placed[cand]]
            if len(todo):
                M = 0.5 * (V[edges[todo, 0]] + V[edges[todo, 1]])
                Ye[todo], Ge[todo], oke[todo], spent = _project_midpoints(field, M, reach)
                placed[todo] = True
                stats["evaluations"] += spent
            bad = _folds(V, normals, faces_rot, fe_rot, marked, n, Ye, Ge)
            culprits = np.union1d(bad[1], cand[~oke[cand]])
            if not len(culprits):
                break
            retry = culprits[~tried[culprits]]
            if len(retry):
                a, b = edges[retry, 0], edges[retry, 1]
                Y, G, ok, spent = _normal_root(field, 0.5 * (V[a] + V[b]), normals[a] + normals[b],
                                               reach)
                stats["evaluations"] += spent
                Ye[retry[ok]], Ge[retry[ok]], oke[retry[ok]] = Y[ok], G[ok], True
                tried[retry] = True
                continue
            whole = fe_rot[bad[0]]
            grow = ~marked[whole].all(axis=1)
            if grow.any():
                marked[whole[grow].ravel()] = True
                marked = _close(marked, fe_rot, blocked)
                continue
            blocked_keys = np.union1d(blocked_keys, ekey[culprits])
            stats["blocked"] += len(culprits)
            blocked = np.isin(ekey, blocked_keys)
            marked = _close(marked, fe_rot, blocked)
        else:
            stats["capped"] = "blocked"
            break
        cand = np.flatnonzero(marked)
        if not len(cand):
            stats["capped"] = "blocked"
            break
        if n + len(cand) > max_vertices:
            stats["capped"] = "vertices"
            break
        new_id = np.full(len(edges), -1, np.int64)
        new_id[cand] = n + np.arange(len(cand))
        kids, parent, split = _split(faces_rot, fe_rot, new_id)
        Y, G = Ye[cand], Ge[cand]
        W = np.concatenate([V, Y])
        gy = row_norms(G)[:, None]
        keep = np.ones(len(faces), bool)
        keep[split] = False
        V, n = W, n + len(cand)
        normals = np.concatenate([normals, -G / gy])
        on = np.concatenate([on, np.ones(len(cand), bool)])
        faces = np.concatenate([faces[keep], kids])
        d_face = np.concatenate([d_face[keep], np.full(len(kids), np.nan)])
        stats["rounds"] += 1
        stats["splits"] += len(cand)
        stats["refined_faces"] += len(split)
        if flip:
            before = faces
            faces, flips, spent = flip_creased_edges(field, V, faces, normals)
            stats["flips"] += flips
            stats["evaluations"] += spent
            if flips:
                d_face[(faces != before).any(axis=1)] = np.nan
        # carry the edges still there (same ends, same midpoint, same distance)
        old_keys, old_d = keys, d_edge
        edges, keys, fe = _edge_table(faces, n)
        old_keys = (old_keys // (n - len(cand))) * n + old_keys % (n - len(cand))
        pos = np.minimum(np.searchsorted(old_keys, keys), len(old_keys) - 1)
        found = old_keys[pos] == keys
        d_edge = np.where(found, old_d[pos], np.nan)
    return V, faces, normals, stats
