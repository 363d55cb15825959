"""Edge flips that bring a polygonized mesh's long creased edges onto the surface.

Marching cubes triangulates each cube's polygon by a fixed table, blind to the field between
the vertices. Where the surface turns sharply inside a cube (the concave crease where two
blobs meet, a thin neck) a table diagonal may cut across the crease while the other diagonal of
the same quad runs along it: the largest distances of a metaball mesh from its surface sit on
such edges (on the 100-ball benchmark at cell 0.2, the 48 edge midpoints farthest off are face
or body diagonals, and 33 of them join vertices whose normals point more than 90 degrees
apart). Flipping such an edge to the quad's other diagonal keeps every vertex and the mesh's
topology (V, E, F, closed, oriented) and lowers the distance there.

Only edges whose end normals disagree (``cos < min_dot``) are candidates. An edge flips when
the first-order distance ``|F - T| / |grad F|`` at the new edge's midpoint and at the two new
triangles' centroids is, at its largest, below ``gain`` times the same figure of the old edge
and triangles; when neither new triangle folds over (its normal agrees with its vertices'
normals) or degenerates; and when the new edge is not an edge already. Flips that would share a
triangle are resolved by the larger improvement; a second round takes the rest (Dyn, Levin and
Rippa's data-dependent triangulation, 1990, with the field as the data). With the
``advgfx_native`` library a metaball field runs the same rounds in C
(``advgfx_mb_flip_creases``).
"""

from __future__ import annotations

import numpy as np

from .. import native
from ..mesh.bounds import row_norms

__all__ = ["flip_creased_edges"]


def _first_order(field, P):
    F, G = field.values_and_gradients(P)
    g = row_norms(G)
    r = np.abs(F - field.threshold)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(r == 0, 0.0, r / g)


def _cross_dot(A, B, C, Nsum):
    """dot(cross(B - A, C - A), Nsum) and |cross(B - A, C - A)|, row by row."""
    u, v = B - A, C - A
    c = np.stack([u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1], u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                  u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]], axis=1)
    return (c * Nsum).sum(axis=1), row_norms(c)


def _sorted_half_edges(tails, heads, n):
    """Sorted keys ``tails * n + heads`` and the order that sorts them."""
    keys = tails * n + heads
    order = np.argsort(keys)
    return keys[order], order


def _find(sorted_keys, query):
    pos = np.minimum(np.searchsorted(sorted_keys, query), max(len(sorted_keys) - 1, 0))
    return pos, (len(sorted_keys) > 0) & (sorted_keys[pos] == query)


def flip_creased_edges(field, V, faces, normals, min_dot=0.5, gain=0.8, rounds=3):
    """Flip the creased edges of a closed, oriented triangle mesh towards the surface.

    Parameters
    ----------
    field : object with ``threshold`` and ``values_and_gradients(P)``
    V : (n, 3) float64
        Vertices, on the surface.
    faces : (m, 3) int64
        Triangles, counter-clockwise seen from outside, each edge in two of them.
    normals : (n, 3) float64
        Unit outward normals at the vertices.
    min_dot : float
        Edges whose end normals have a smaller dot product are candidates.
    gain : float
        A flip must bring the largest first-order distance of its samples below ``gain`` times
        the old one.
    rounds : int

    Returns
    -------
    faces : (m, 3) int64
        The triangles after the flips (a new array; the same one when nothing flipped).
    flips : int
        Edges flipped.
    evaluations : int
        Field evaluations spent.
    """
    faces = np.asarray(faces, dtype=np.int64)
    n = len(V)
    packed = field.native_arrays() if hasattr(field, "native_arrays") else None
    if packed is not None:  # the same rounds in C
        return native.mb_flip_creases(packed, V, faces, normals, field.threshold, min_dot, gain,
                                      rounds)
    Nc = [np.ascontiguousarray(normals[:, k]) for k in range(3)]  # 1-D gathers: fast

    def dot(i, j):
        return Nc[0][i] * Nc[0][j] + Nc[1][i] * Nc[1][j] + Nc[2][i] * Nc[2][j]

    total = spent = 0
    for _ in range(rounds):
        # the triangles with a creased edge; an edge's twin triangle is one of them too
        c0, c1, c2 = (np.ascontiguousarray(faces[:, k]) for k in range(3))
        ct = np.flatnonzero(np.minimum(np.minimum(dot(c0, c1), dot(c1, c2)), dot(c2, c0))
                            < min_dot)
        if not len(ct):
            break
        sub = faces[ct]
        a, b, opp = sub.ravel(), sub[:, [1, 2, 0]].ravel(), sub[:, [2, 0, 1]].ravel()
        tri_of = np.repeat(ct, 3)
        keys, order = _sorted_half_edges(a, b, n)
        cand = np.flatnonzero((a < b) & (dot(a, b) < min_dot))
        pos, ok = _find(keys, b[cand] * n + a[cand])
        cand, twin = cand[ok], order[pos[ok]]
        u, w, x, y = a[cand], b[cand], opp[cand], opp[twin]
        t1, t2 = tri_of[cand], tri_of[twin]
        keep = x != y
        # the new edge x - y must not be one already: x's half-edges, wherever they are
        mask = np.zeros(n, bool)
        mask[x] = True
        tails = faces.ravel()
        near = np.flatnonzero(mask[tails])
        heads = faces[:, [1, 2, 0]].ravel()[near]
        xkeys, _ = _sorted_half_edges(tails[near], heads, n)
        keep &= ~_find(xkeys, x * n + y)[1]
        # new triangles (u, y, x) and (y, w, x): neither folded nor degenerate
        d1, s1 = _cross_dot(V[u], V[y], V[x], normals[u] + normals[y] + normals[x])
        d2, s2 = _cross_dot(V[y], V[w], V[x], normals[y] + normals[w] + normals[x])
        scale = row_norms(V[u] - V[w]) ** 2
        keep &= (d1 > 0) & (d2 > 0) & (s1 > 1e-6 * scale) & (s2 > 1e-6 * scale)
        t1, t2, u, w, x, y = (q[keep] for q in (t1, t2, u, w, x, y))
        if not len(u):
            break
        P = np.concatenate([0.5 * (V[u] + V[w]), (V[u] + V[w] + V[x]) / 3, (V[w] + V[u] + V[y]) / 3,
                            0.5 * (V[x] + V[y]), (V[u] + V[y] + V[x]) / 3, (V[y] + V[w] + V[x]) / 3])
        d = _first_order(field, P).reshape(6, -1)
        spent += len(P)
        old, new = np.maximum(np.maximum(d[0], d[1]), d[2]), np.maximum(np.maximum(d[3], d[4]), d[5])
        better = new < gain * old
        t1, t2, u, w, x, y = (q[better] for q in (t1, t2, u, w, x, y))
        improvement = (old - new)[better]
        if not len(u):
            break
        # one flip per triangle: the one with the largest improvement (ties: the first)
        rank = np.empty(len(u), np.int64)
        rank[np.lexsort((np.arange(len(u)), -improvement))] = np.arange(len(u))
        best = np.full(len(faces), len(u), np.int64)
        np.minimum.at(best, t1, rank)
        np.minimum.at(best, t2, rank)
        win = (best[t1] == rank) & (best[t2] == rank)
        # two winners creating the same new edge: the better one only
        wi = np.flatnonzero(win)
        wi = wi[np.argsort(rank[wi])]
        ekey = np.minimum(x, y)[wi] * n + np.maximum(x, y)[wi]
        win[:] = False
        win[wi[np.unique(ekey, return_index=True)[1]]] = True
        faces = faces.copy()
        faces[t1[win]] = np.column_stack([u[win], y[win], x[win]])
        faces[t2[win]] = np.column_stack([y[win], w[win], x[win]])
        total += int(win.sum())
    return faces, total, spent
