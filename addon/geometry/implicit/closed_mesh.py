"""Edges and topology of a closed, consistently oriented triangle mesh in two sorts' time.

The polygonizer's meshes are closed and oriented by construction, and the general
:class:`~addon.geometry.mesh.topology.Topology` (a ``np.unique`` of every corner's edge, fans
by label propagation) took 3-4 times the polygonization itself in the operator. Here the
half-edges ``a -> b`` with ``a < b`` are the edges (one sort); every ``b -> a`` must find its
twin among them exactly once (one ``searchsorted``), which *verifies* that each edge has exactly
two faces traversing it in opposite directions; a vertex is manifold when its corners form one
cycle of the rotation ``next(twin(c))``. Anything else returns None: the caller falls back to
the general topology.
"""

from __future__ import annotations

import numpy as np

from .. import native
from ..mesh.topology import connected_components

try:  # optional fast path (Blender ships without scipy): its C union of the edge graph
    from scipy.sparse import coo_matrix as _coo
    from scipy.sparse.csgraph import connected_components as _sp_components
except ImportError:  # pragma: no cover
    _coo = None

__all__ = ["ClosedTopology", "closed_topology"]


class ClosedTopology:
    """What :func:`closed_topology` verified: ``edges`` (E, 2) int64 sorted by (min, max) as
    :class:`Topology` orders them, ``corner_edge`` (3F,) int64, ``n_components``, and the mesh
    is closed, edge- and vertex-manifold and consistently oriented."""

    def __init__(self, edges, corner_edge, n_components):
        self.edges, self.corner_edge, self.n_components = edges, corner_edge, int(n_components)
        self.n_edges = len(edges)
        self.is_manifold = self.is_oriented = self.is_closed = True


def closed_topology(n, triangles):
    """The :class:`ClosedTopology` of ``triangles`` (F, 3) int over ``n`` vertices, or None when
    the mesh is not closed, manifold (edges and vertices) and consistently oriented."""
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if not len(tri):
        return None
    if native.available():  # the same checks in linear time (twins from per-vertex lists; the
        got = native.mb_closed_topology(n, tri)  # index range checked there too)
        return None if got is None else ClosedTopology(*got)
    if tri.min() < 0 or tri.max() >= n:
        return None
    a = tri.ravel()
    b = tri[:, [1, 2, 0]].ravel()
    fwd = a < b
    if 2 * int(fwd.sum()) != len(a) or (a == b).any() or not (np.bincount(a, minlength=n) > 0).all():
        return None  # not every vertex on a face: the general topology counts them apart
    f_idx = np.flatnonzero(fwd)
    keys = a[f_idx] * n + b[f_idx]
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    if len(sk) > 1 and not (np.diff(sk) > 0).all():  # an edge traversed twice the same way
        return None
    r_idx = np.flatnonzero(~fwd)
    rkeys = b[r_idx] * n + a[r_idx]
    pos = np.minimum(np.searchsorted(sk, rkeys), len(sk) - 1)
    if not (sk[pos] == rkeys).all() or not (np.bincount(pos, minlength=len(sk)) == 1).all():
        return None
    corner_edge = np.empty(len(a), dtype=np.int64)
    rank = np.empty(len(sk), dtype=np.int64)
    rank[order] = np.arange(len(sk))
    corner_edge[f_idx] = rank
    corner_edge[r_idx] = pos
    # vertex manifoldness: one cycle of the rotation per vertex with faces
    twin = np.empty(len(a), dtype=np.int64)
    mate = f_idx[order[pos]]
    twin[mate] = r_idx
    twin[r_idx] = mate
    ids = np.arange(len(a))
    nxt = ids + 1
    nxt[2::3] -= 3
    sigma = nxt[twin]  # the corner at the same vertex in the next face around it
    label, jump = ids, sigma
    while True:  # the smallest corner of each cycle, by pointer doubling
        new = np.minimum(label, label[jump])
        if np.array_equal(new, label) and np.array_equal(label[sigma], label):
            break
        label, jump = new, jump[jump]
    if int(np.count_nonzero(label == ids)) != n:  # a vertex of two fans: pinched
        return None
    first = f_idx[order]
    edges = np.column_stack([a[first], b[first]])
    if _coo is not None:
        k, _ = _sp_components(_coo((np.ones(len(edges), np.int8), (edges[:, 0], edges[:, 1])),
                                   shape=(n, n)), directed=False)
    else:
        _, k = connected_components(n, edges[:, 0], edges[:, 1])
    return ClosedTopology(edges, corner_edge, k)
