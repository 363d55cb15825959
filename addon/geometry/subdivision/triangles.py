"""Triangle-mesh machinery shared by Loop and Butterfly subdivision.

Validation and fan triangulation of the input (:func:`triangle_topology`), edges by a radix
sort of their keys (:func:`triangle_edges`; two counting sorts in C where the native library is
there), the half-edge slots of every corner, and the 1-to-4 split of a triangle mesh into its
child triangles and edges (:func:`split_topology`), derived lazily for the last level where the
split cannot repeat an edge.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from .sharpness import _vertex_fans_by_walking
from .sparse import CSR
from ..mesh.topology import Topology, side_order, _native_sort
from .. import native


def triangulate_faces(offsets, corners):
    """Fan triangulation ``(c0, ci, ci+1)`` of every face.

    Returns
    -------
    tris : (T, 3) int64
        Vertex indices.
    parent : (T,) int64
        Face of every triangle.
    """
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    sizes = np.diff(offsets)
    parent = np.repeat(np.arange(sizes.size, dtype=np.int64), np.maximum(sizes - 2, 0))
    first = np.repeat(offsets[:-1], np.maximum(sizes - 2, 0))
    # i-th triangle of its face: 0, 1, ...
    start = np.zeros(sizes.size + 1, dtype=np.int64)
    np.cumsum(np.maximum(sizes - 2, 0), out=start[1:])
    i = np.arange(parent.size, dtype=np.int64) - start[parent]
    tris = np.stack([corners[first], corners[first + i + 1], corners[first + i + 2]], axis=1)
    return tris, parent


# -- validation and set-up --------------------------------------------------------------------
def triangle_topology(n, offsets, corners, triangulate=False, who="Loop subdivision"):
    """Checked triangle :class:`Topology` (and the input face of each triangle).

    Its edges, ``corner_edge``, ``edge_face_count`` and ``edge_corners`` come from one radix
    sort of the corners' edge keys (:func:`triangle_edges`), and its ``vertex_fans`` from a walk
    around the vertices where the mesh allows it (exactly what the general properties compute).
    """
    sizes = np.diff(offsets)
    parent = None
    if sizes.size and np.any(sizes != 3):
        bad = int((sizes != 3).sum())
        if not triangulate:
            raise ValueError(f"{who} needs triangles: {bad} of {sizes.size} faces are not "
                             "triangles (triangulate the mesh first, or pass triangulate=True)")
        Topology(n, offsets, corners)  # the polygon mesh's own checks (indices, sizes)
        tris, parent = triangulate_faces(offsets, corners)
        offsets = np.arange(0, 3 * len(tris) + 1, 3, dtype=np.int64)
        corners = tris.ravel()
    topo = Topology(n, offsets, corners)   # checks the indices
    edges, corner_edge, efc, order = triangle_edges(n, topo.corners)
    topo.__dict__["_edges_and_corner_edge"] = (edges, corner_edge)
    topo.__dict__["edge_face_count"] = efc
    offs = np.zeros(len(edges) + 1, dtype=np.int64)
    np.cumsum(efc, out=offs[1:])
    topo.__dict__["edge_corners"] = (offs, order)
    _vertex_fans_by_walking(topo)
    return topo, parent


def radix_argsort(keys, bound):
    """Stable argsort of non-negative integer ``keys < bound``: least-significant-digit radix
    passes on 16-bit digits (numpy's stable sort of ``uint16`` is a counting sort, O(N) per
    pass and about ten times faster than its timsort of ``int64``).

    Parameters
    ----------
    keys : (N,) int64
    bound : int
        An upper bound of the keys (``keys < bound``).

    Returns
    -------
    (N,) int64 permutation, equal to ``np.argsort(keys, kind="stable")``.
    """
    keys = np.ascontiguousarray(keys, dtype=np.int64)
    bits = max(int(bound) - 1, 1).bit_length()
    if keys.size < 2:
        return np.arange(keys.size, dtype=np.int64)
    if _native_sort(keys.size, bound):   # one counting sort in C (the same permutation)
        return native.side_order(int(bound), keys)
    little = keys.dtype.byteorder == "=" and np.little_endian
    digits = keys.view(np.uint16).reshape(-1, 4) if little else None
    order = None
    for d in range((bits + 15) // 16):
        if digits is not None:
            digit = digits[:, d] if order is None else digits[order, d]
        else:
            k = keys if order is None else keys[order]
            digit = ((k >> (16 * d)) & 0xFFFF).astype(np.uint16)
        step = np.argsort(digit, kind="stable")
        order = step if order is None else order[step]
    return order.astype(np.int64, copy=False)


def triangle_edges(n, corners):
    """Edges of triangles ``corners`` (C,) as :class:`Topology` derives them, by a radix sort.

    Returns
    -------
    edges : (E, 2) int64 sorted unique ``(lo, hi)``
    corner_edge : (C,) int64 edge of each corner's outgoing side
    edge_face_count : (E,) int64
    order : (C,) int64 corners sorted by edge (stably: ``Topology.edge_corners``)
    """
    C = corners.size
    if _native_sort(C, n):   # the same arrays in one C call
        return native.side_edges(n, corners)
    t = corners.reshape(-1, 3)
    a = corners
    b = t[:, [1, 2, 0]].ravel()
    keys = np.minimum(a, b) * n + np.maximum(a, b)
    order = side_order(n, a, b) if _native_sort(C, n) else radix_argsort(keys, n * n)
    sk = keys[order]
    first = np.ones(C, dtype=bool)
    first[1:] = sk[1:] != sk[:-1]
    starts = np.flatnonzero(first)
    corner_edge = np.empty(C, dtype=np.int64)
    corner_edge[order] = np.cumsum(first) - 1
    uk = sk[starts]
    edges = np.empty((uk.size, 2), dtype=np.int64)
    np.floor_divide(uk, n, out=edges[:, 0])
    np.remainder(uk, n, out=edges[:, 1])
    efc = np.diff(np.append(starts, C)).astype(np.int64)
    return edges, corner_edge, efc, order


# -- one level --------------------------------------------------------------------------------
def _half_positions(edges, n):
    """Rank of every edge end among the 2E ends sorted by (vertex, edge), without a sort of
    the ends: at vertex ``v`` the ends of edges ``(u, v)``, ``u < v``, come first (their
    indices are smaller, the edges being sorted by their lo end), then those of ``(v, w)``,
    contiguous in the edge list; only the ranks among equal hi ends need a (radix) sort.

    Returns ``(pos_lo, pos_hi, start)``: (E,) int64 ranks of the lo and hi end of every edge,
    and (n + 1,) int64 with vertex ``v``'s ends at ``start[v]:start[v + 1]``.
    """
    E = len(edges)
    lo, hi = edges[:, 0], edges[:, 1]
    cnt_lo = np.bincount(lo, minlength=n)
    cnt_hi = np.bincount(hi, minlength=n)
    start = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(cnt_lo + cnt_hi, out=start[1:])
    first_lo = start[:-1] - np.concatenate([[0], np.cumsum(cnt_hi)[:-1]])  # = cumsum(cnt_lo) before v
    ar = np.arange(E, dtype=np.int64)
    pos_lo = start[lo] + cnt_hi[lo] + ar - first_lo[lo]
    by_hi = radix_argsort(hi, n)
    first_hi = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(cnt_hi, out=first_hi[1:])
    pos_hi = np.empty(E, dtype=np.int64)
    pos_hi[by_hi] = start[hi[by_hi]] + ar - first_hi[hi[by_hi]]
    loops = np.flatnonzero(lo == hi)
    if loops.size:  # an edge (v, v): its lo end first, as a stable sort of (v, e) would
        pos_lo[loops], pos_hi[loops] = pos_hi[loops], pos_lo[loops].copy()
    return pos_lo, pos_hi, start


class _Halves:
    """The 2E edge ends sorted by (vertex, edge): row layout of the vertex masks and the first
    2E child edges ``(v, n + e)``. Raw end ids: ``e`` is the lo end of edge ``e``, ``E + e``
    its hi end."""

    def __init__(self, topo):
        edges = topo.edges
        E = len(edges)
        n = topo.n_verts
        ar = np.arange(E, dtype=np.int64)
        self.pos_lo, self.pos_hi, self.start = _half_positions(edges, n)
        self.valence = np.diff(self.start)
        self.edges = edges
        self._E = E
        # in sorted order: the vertex, the other end and the edge of every end
        self.own_sorted = np.repeat(np.arange(n, dtype=np.int64), self.valence)
        self.pos_by_slot = np.empty(2 * E, dtype=np.int64)   # indexed by 2 e + (end is hi)
        self.pos_by_slot[0::2] = self.pos_lo
        self.pos_by_slot[1::2] = self.pos_hi
        self.edge_sorted = np.empty(2 * E, dtype=np.int64)
        self.edge_sorted[self.pos_lo] = ar
        self.edge_sorted[self.pos_hi] = ar

    # raw-id views (used by Butterfly's ring walk), built on first use
    @cached_property
    def own(self):
        return np.concatenate([self.edges[:, 0], self.edges[:, 1]])

    @cached_property
    def other(self):
        return np.concatenate([self.edges[:, 1], self.edges[:, 0]])

    @cached_property
    def edge(self):
        ar = np.arange(self._E, dtype=np.int64)
        return np.concatenate([ar, ar])

    @cached_property
    def order(self):
        order = np.empty(2 * self._E, dtype=np.int64)
        ar = np.arange(self._E, dtype=np.int64)
        order[self.pos_lo] = ar
        order[self.pos_hi] = ar + self._E
        return order

    def raw(self, v, e):
        """Unsorted id (into ``own``/``other``/``edge``) of the end ``v`` of edge ``e``."""
        return np.where(self.edges[e, 0] == v, e, e + len(self.edges))

    def index(self, v, e):
        """Position among the sorted halves of the end ``v`` of edge ``e``."""
        return np.where(self.edges[e, 0] == v, self.pos_lo[e], self.pos_hi[e])


def _corner_slots(topo):
    """Per corner of the triangles (F, 3): the half-edge id ``2 e + (corner is e's hi end)`` of
    its outgoing side (``slot_out``) and of its incoming side (``slot_in``), and the vertex
    opposite the outgoing side (the previous corner's)."""
    t = topo.corners.reshape(-1, 3)
    ce = topo.corner_edge.reshape(-1, 3)
    tn = t[:, [1, 2, 0]]
    tp = t[:, [2, 0, 1]]
    slot_out = 2 * ce + (t > tn)
    slot_in = 2 * ce[:, [2, 0, 1]] + (t > tp)
    return slot_out, slot_in, tp


# (F, 12) child triangles from (F, 6) [t0, t1, t2, m0, m1, m2] (m_k the point of the edge
# leaving corner k): corner triangles (t_k, m_k, m_k-1), then the middle one (m0, m1, m2)
_CHILD_TRIS = np.array([0, 3, 5, 1, 4, 3, 2, 5, 4, 3, 4, 5])
# (F, 12) child corner edges from (F, 9) [out half_k, inner_k, in half_k]: corner triangle k
# (half of its outgoing edge, interior edge k, half of its incoming edge), then the middle
# triangle, whose side m_k -> m_k+1 is the interior edge of corner k + 1
_CHILD_EDGES = np.array([0, 3, 6, 1, 4, 7, 2, 5, 8, 4, 5, 3])


def split_topology(topo, halves=None, slots=None, lazy=False):
    """The 1-to-4 split of a triangle mesh, its edges derived from the parent's (no sort of the
    child's corners): child vertices ``[0, n)`` are the parent's, ``n + e`` the edge points.

    Child edges, already sorted: the halves ``(v, n + e)`` ordered by (v, e), then the interior
    edges ``(n + e, n + e')`` of the corner triangles ordered by their end points (one radix
    sort of 3F keys). ``halves`` and ``slots`` (:func:`_corner_slots`) may be passed in when
    already computed. ``lazy``: derive the child's edges only when first asked for (the caller
    guarantees that no two corners at a vertex span the same two edges, which holds on a
    manifold mesh without valence-2 vertices).
    """
    n, E, F = topo.n_verts, topo.n_edges, topo.n_faces
    h = halves if halves is not None else _Halves(topo)
    slot_out, slot_in, _ = slots if slots is not None else _corner_slots(topo)
    t = topo.corners.reshape(F, 3)
    ce = topo.corner_edge.reshape(F, 3)          # ce[:, k]: edge from corner k to k + 1
    tris = np.empty((F, 12), dtype=np.int64)     # _CHILD_TRIS, column block by column block
    tris[:, 0:9:3] = t
    np.add(ce, n, out=tris[:, 1:9:3])
    tris[:, 2:9:3] = tris[:, 1:9:3][:, [2, 0, 1]]
    tris[:, 9:] = tris[:, 1:9:3]
    tris = tris.ravel()
    offsets = np.arange(0, 12 * F + 1, 3, dtype=np.int64)
    derive = _ChildEdges(n, E, ce, h, slot_out, slot_in)
    if lazy:
        # (the parent's counts, not the parent: a cached refinement holds its last level only)
        return _SplitTopology(n + E, offsets, tris, derive,
                              (h.valence, topo.__dict__.get("vertex_corner_count"), topo.edge_face_count))
    edges = derive()
    if edges is None:
        # two faces sharing two edges at one vertex: derive those rare meshes' edges by sorting
        return Topology(n + E, offsets, tris)
    return Topology.from_edges(n + E, offsets, tris, *edges)


class _ChildEdges:
    """Edges and corner edges of a 1-to-4 split from the parent's (see :func:`split_topology`);
    ``None`` when the split would repeat an edge."""

    def __init__(self, n, E, ce, h, slot_out, slot_in):
        self.n, self.E, self.ce = n, E, ce
        self.own_sorted, self.edge_sorted, self.pos = h.own_sorted, h.edge_sorted, h.pos_by_slot
        self.slot_out, self.slot_in = slot_out, slot_in
        self.loops = bool(np.any(h.edges[:, 0] == h.edges[:, 1]))

    def __call__(self):
        n, E, ce = self.n, self.E, self.ce
        F = ce.shape[0]
        if self.loops:
            return None
        if native.available():   # the same arrays in one C call
            return native.split_edges(n, E, ce, self.own_sorted, self.edge_sorted, self.pos, self.slot_out,
                                      self.slot_in)
        cin = ce[:, [2, 0, 1]]                         # edge into corner k
        # interior edge of corner k joins the points of its outgoing and incoming edges
        lo_e = np.minimum(ce, cin).ravel()
        hi_e = np.maximum(ce, cin).ravel()
        keys = lo_e * max(E, 1) + hi_e
        order = (side_order(E, lo_e, hi_e) if _native_sort(keys.size, E)
                 else radix_argsort(keys, max(E, 1) ** 2))
        sk = keys[order]
        if sk.size > 1 and np.any(sk[1:] == sk[:-1]):
            return None
        child_edges = np.empty((2 * E + 3 * F, 2), dtype=np.int64)
        child_edges[:2 * E, 0] = self.own_sorted
        np.add(self.edge_sorted, n, out=child_edges[:2 * E, 1])
        np.add(lo_e[order], n, out=child_edges[2 * E:, 0])
        np.add(hi_e[order], n, out=child_edges[2 * E:, 1])
        inner = np.empty(3 * F, dtype=np.int64)
        inner[order] = 2 * E + np.arange(3 * F, dtype=np.int64)
        # (F, 12) as _CHILD_EDGES lays them out, column block by column block (no (F, 9) stack
        # and fancy index of it): corner triangle k is (out half_k, inner_k, in half_k)
        cedge = np.empty((F, 12), dtype=np.int64)
        inner = inner.reshape(F, 3)
        cedge[:, 0:9:3] = np.take(self.pos, self.slot_out, mode="clip")   # (valid indices)
        cedge[:, 1:9:3] = inner
        cedge[:, 2:9:3] = np.take(self.pos, self.slot_in, mode="clip")
        cedge[:, 9:11] = inner[:, 1:]
        cedge[:, 11] = inner[:, 0]
        return child_edges, cedge.ravel()


class _SplitTopology(Topology):
    """A split's :class:`Topology` whose edges are derived from the parent's on first use, and
    whose vertex degrees and corner counts are known from the parent's ``counts`` (its vertex
    degrees, corner counts or None, edge face counts): a parent vertex keeps one half of each
    of its edges and one corner per parent corner; an edge point has its two halves and, per
    face on the edge, two face-interior edges and three corners."""

    def __init__(self, n_verts, offsets, corners, derive, counts):
        super().__init__(n_verts, offsets, corners)
        self._derive = derive
        self._counts = counts

    @cached_property
    def _edges_and_corner_edge(self):
        derived, self._derive = self._derive(), None
        if derived is None:   # not reachable under split_topology's ``lazy`` precondition
            self._counts = None
            return Topology(self.n_verts, self.offsets, self.corners)._edges_and_corner_edge
        return derived

    @cached_property
    def vertex_degree(self):
        if self._counts is None:
            return np.bincount(self.edges.ravel(), minlength=self.n_verts)
        degree, _, efc = self._counts
        return np.concatenate([degree, 2 + 2 * efc])

    @cached_property
    def vertex_corner_count(self):
        if self._counts is None or self._counts[1] is None:
            return np.bincount(self.corners, minlength=self.n_verts)
        _, count, efc = self._counts
        return np.concatenate([count, 3 * efc])

    @property
    def n_edges(self):
        # known without deriving them: the halves and the face-interior edges
        if "_edges_and_corner_edge" in self.__dict__ or self._derive is None:
            return len(self.edges)
        return 2 * self._derive.E + 3 * self._derive.ce.shape[0]


def opposite_vertices(topo, slots=None):
    """(E, 2) int64 vertex opposite each edge in the face traversing it lo->hi (column 0) and
    hi->lo (column 1); -1 where there is no such face (or more than one: non-manifold)."""
    E = topo.n_edges
    slot_out, _, tp = slots if slots is not None else _corner_slots(topo)
    key = slot_out.ravel()
    count = np.bincount(key, minlength=2 * E)
    opp = np.full(2 * E, -1, dtype=np.int64)
    opp[key] = tp.ravel()
    opp[count != 1] = -1
    return opp.reshape(E, 2)


def _compressed(row_len, cols, vals, shape):
    """CSR from row blocks of ``row_len`` entries laid out in row order, dropping zero weights
    (rows and the order within them stay)."""
    indptr = np.zeros(shape[0] + 1, dtype=np.int64)
    np.cumsum(row_len, out=indptr[1:])
    zero = vals == 0.0
    n_zero = int(np.count_nonzero(zero))
    if n_zero:
        keep = ~zero
        if n_zero * 16 < vals.size:   # few: count them per row
            row_of_zero = np.searchsorted(indptr, np.flatnonzero(zero), side="right") - 1
            np.cumsum(row_len - np.bincount(row_of_zero, minlength=shape[0]), out=indptr[1:])
        else:                         # many: a running count of the kept entries
            kept = np.zeros(vals.size + 1, dtype=np.int64)
            np.cumsum(keep, out=kept[1:])
            indptr = kept[indptr]
        cols, vals = cols[keep], vals[keep]
    return CSR(indptr, cols, vals, shape)
