"""Topology of a polygon mesh: edges, incidence, boundaries, manifoldness, components.

Everything is derived once from the face list (``offsets``, ``corners``) by sorting and
``bincount`` (O(C log C) for C face corners) and cached on a :class:`Topology` object, so the
many kernels that need edges or boundaries share one computation.

Example
-------
>>> import numpy as np
>>> topo = Topology(4, np.array([0, 3, 6]), np.array([0, 1, 2, 0, 2, 3]))
>>> topo.n_edges, int(topo.boundary_edge_mask.sum())
(5, 4)
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from .. import native

__all__ = ["Topology", "connected_components", "faces_from_lists", "side_order"]


def _native_sort(size, bound):
    """Whether the C counting sort (:func:`..native.side_order`) should sort ``size`` keys below
    ``bound``: it is O(size + bound), so only where the bound is not far above the count."""
    return size >= 2 and bound <= 4 * size + 4096 and native.available()


def side_order(n, a, b=None):
    """``np.argsort(np.minimum(a, b) * n + np.maximum(a, b), kind="stable")`` of sides with ends
    in ``[0, n)`` (without ``b``: the stable argsort of ``a``): two counting sorts in C when the
    native library is there, else :func:`stable_order` of the keys (the same permutation)."""
    a = np.asarray(a, dtype=np.int64)
    if _native_sort(a.size, n):
        return native.side_order(n, a, b)
    if b is None:
        return stable_order(a, n)
    b = np.asarray(b, dtype=np.int64)
    return stable_order(np.minimum(a, b) * n + np.maximum(a, b), n * n if n else 1)


def stable_order(keys, bound=None):
    """``np.argsort(keys, kind="stable")`` of non-negative int keys below ``bound`` (their max
    + 1 when not given), sorted as the unique keys ``key * len(keys) + index`` with numpy's
    default sort when those fit in int64: it is the vectorised quicksort, several times faster
    than the stable merge sort on int64, and ties keep their index order all the same."""
    keys = np.asarray(keys, dtype=np.int64)
    if keys.size < 2:
        return np.arange(keys.size, dtype=np.int64)
    bound = int(keys.max()) + 1 if bound is None else int(bound)
    if _native_sort(keys.size, bound):   # a counting sort in C (the same permutation)
        return native.side_order(bound, keys)
    if bound * keys.size < 2 ** 62:
        return np.argsort(keys * keys.size + np.arange(keys.size, dtype=np.int64))
    return np.argsort(keys, kind="stable")


def faces_from_lists(faces):
    """Offsets and corners from a sequence of vertex-index sequences.

    Parameters
    ----------
    faces : sequence of sequences of int, or (F, k) int array

    Returns
    -------
    offsets : (F + 1,) int64
    corners : (C,) int64
    """
    if isinstance(faces, np.ndarray) and faces.ndim == 2:
        F, k = faces.shape
        return np.arange(0, F * k + 1, k, dtype=np.int64), faces.astype(np.int64).ravel()
    sizes = np.fromiter((len(f) for f in faces), dtype=np.int64, count=len(faces))
    offsets = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    corners = np.fromiter((i for f in faces for i in f), dtype=np.int64, count=int(offsets[-1]))
    return offsets, corners


def connected_components(n, a, b):
    """Label the connected components of an undirected graph.

    Parameters
    ----------
    n : int
        Number of nodes.
    a, b : (m,) int arrays
        Edge end points.

    Returns
    -------
    labels : (n,) int64
        Component index of each node, numbered 0..k-1 in order of first appearance.
    k : int
        Number of components.

    Notes
    -----
    Hook-and-compress label propagation (Shiloach-Vishkin style): each round hooks every
    root onto the smallest root it touches, then compresses paths by pointer jumping;
    O(log n) rounds of vectorized work.
    """
    label = np.arange(n, dtype=np.int64)
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    while a.size:
        la, lb = label[a], label[b]
        diff = la != lb
        if not diff.any():
            break
        la, lb = la[diff], lb[diff]
        lo, hi = np.minimum(la, lb), np.maximum(la, lb)
        np.minimum.at(label, hi, lo)
        while True:
            jumped = label[label]
            if np.array_equal(jumped, label):
                break
            label = jumped
        a, b = a[diff], b[diff]
    roots, labels = np.unique(label, return_inverse=True)
    return labels.astype(np.int64), len(roots)


class Topology:
    """Derived connectivity of a polygon mesh, computed lazily and cached.

    Parameters
    ----------
    n_verts : int
        Number of vertices (isolated vertices count).
    offsets : (F + 1,) int
        Face ``f`` owns corners ``offsets[f]:offsets[f + 1]``.
    corners : (C,) int
        Vertex index of every face corner.
    extra_edges : (k, 2) int, optional
        Edges that exist besides the face edges (Blender's loose edges); duplicates of face
        edges are merged.

    Attributes (cached)
    -------------------
    edges : (E, 2) int64, sorted unique pairs ``(lo, hi)``.
    corner_edge : (C,) int64, the edge from each corner to the next corner of its face.
    edge_face_count : (E,) int64, number of face sides on each edge (0 = loose edge).
    """

    def __init__(self, n_verts, offsets, corners, extra_edges=None):
        self.n_verts = int(n_verts)
        self.offsets = np.asarray(offsets, dtype=np.int64)
        self.corners = np.asarray(corners, dtype=np.int64)
        self.extra_edges = (np.zeros((0, 2), dtype=np.int64) if extra_edges is None
                            else np.asarray(extra_edges, dtype=np.int64).reshape(-1, 2))
        if self.offsets.ndim != 1 or self.offsets.size < 1 or self.offsets[0] != 0:
            raise ValueError("offsets must be a 1-D array starting at 0")
        if self.offsets[-1] != self.corners.size:
            raise ValueError(f"offsets end at {self.offsets[-1]} but there are {self.corners.size} corners")
        sizes = np.diff(self.offsets)
        if sizes.size and sizes.min() < 3:
            raise ValueError(f"{int((sizes < 3).sum())} faces have fewer than 3 corners")
        for name, idx in (("corners", self.corners), ("extra_edges", self.extra_edges)):
            if idx.size and (idx.min() < 0 or idx.max() >= self.n_verts):
                raise ValueError(f"{name} refer to vertices outside 0..{self.n_verts - 1}")

    @classmethod
    def from_edges(cls, n_verts, offsets, corners, edges, corner_edge):
        """A topology whose edges are already known (e.g. derived from a parent by refinement).

        ``edges`` must be what :attr:`edges` would compute: sorted unique ``(lo, hi)`` pairs of
        the face sides, and ``corner_edge`` the edge of each corner's outgoing side; they are
        trusted, not re-derived, which saves the O(C log C) sort.
        """
        topo = cls(n_verts, offsets, corners)
        edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        corner_edge = np.asarray(corner_edge, dtype=np.int64)
        if corner_edge.shape != topo.corners.shape:
            raise ValueError("corner_edge must give one edge per corner")
        topo.__dict__["_edges_and_corner_edge"] = (edges, corner_edge)
        return topo

    # -- faces and corners -------------------------------------------------------------
    @property
    def n_faces(self):
        return self.offsets.size - 1

    @property
    def n_corners(self):
        return self.corners.size

    @cached_property
    def face_sizes(self):
        return np.diff(self.offsets)

    @cached_property
    def corner_face(self):
        """(C,) int64 face of each corner."""
        return np.repeat(np.arange(self.n_faces, dtype=np.int64), self.face_sizes)

    @cached_property
    def corner_next(self):
        """(C,) int64 index of the next corner in the same face (cyclic)."""
        nxt = np.arange(1, self.n_corners + 1, dtype=np.int64)
        nxt[self.offsets[1:] - 1] = self.offsets[:-1]
        return nxt

    @cached_property
    def corner_prev(self):
        """(C,) int64 index of the previous corner in the same face (cyclic)."""
        prv = np.arange(-1, self.n_corners - 1, dtype=np.int64)
        prv[self.offsets[:-1]] = self.offsets[1:] - 1
        return prv

    # -- edges ---------------------------------------------------------------------------
    def _edge_keys(self, a, b):
        return np.minimum(a, b) * self.n_verts + np.maximum(a, b)

    @cached_property
    def _edges_and_corner_edge(self):
        a = self.corners
        b = self.corners[self.corner_next]
        if not self.extra_edges.size and _native_sort(a.size, self.n_verts):
            # the same arrays in one C call
            edges, corner_edge, count, order = native.side_edges(self.n_verts, a, b)
            self.__dict__.setdefault("edge_face_count", count)
            if "edge_corners" not in self.__dict__:
                offs = np.zeros(len(edges) + 1, dtype=np.int64)
                np.cumsum(count, out=offs[1:])
                self.__dict__["edge_corners"] = (offs, order)
            return edges, corner_edge
        if self.extra_edges.size:
            a = np.concatenate([a, self.extra_edges[:, 0]])
            b = np.concatenate([b, self.extra_edges[:, 1]])
        keys = self._edge_keys(a, b)
        # one stable sort of the side keys gives the unique edges, every side's edge and, as a
        # by-product, the corners grouped by edge in corner order (:attr:`edge_corners`, which
        # would otherwise sort the corners' edges again)
        order = side_order(self.n_verts, a, b)
        sorted_keys = keys[order]
        first = np.empty(keys.size, dtype=bool)
        first[:1] = True
        np.not_equal(sorted_keys[1:], sorted_keys[:-1], out=first[1:])
        uniq = sorted_keys[first]
        inverse = np.empty(keys.size, dtype=np.int64)
        inverse[order] = np.cumsum(first) - 1
        corner_edge = inverse[: self.n_corners]
        if "edge_corners" not in self.__dict__:
            by_edge = order[order < self.n_corners] if self.extra_edges.size else order
            count = np.bincount(corner_edge, minlength=uniq.size).astype(np.int64)
            self.__dict__.setdefault("edge_face_count", count)
            offs = np.zeros(uniq.size + 1, dtype=np.int64)
            np.cumsum(count, out=offs[1:])
            self.__dict__["edge_corners"] = (offs, by_edge.astype(np.int64, copy=False))
        edges = np.stack([uniq // self.n_verts, uniq % self.n_verts], axis=1) if uniq.size else np.zeros((0, 2), np.int64)
        return edges.astype(np.int64), corner_edge

    @property
    def edges(self):
        return self._edges_and_corner_edge[0]

    @property
    def corner_edge(self):
        return self._edges_and_corner_edge[1]

    @property
    def n_edges(self):
        return len(self.edges)

    def edge_index(self, a, b):
        """Index into :attr:`edges` of the edges ``(a[i], b[i])`` (either direction); -1 if absent."""
        keys = self._edge_keys(np.asarray(a, np.int64), np.asarray(b, np.int64))
        table = self.edges[:, 0] * self.n_verts + self.edges[:, 1]
        pos = np.searchsorted(table, keys)
        pos = np.minimum(pos, max(len(table) - 1, 0))
        found = table[pos] == keys if len(table) else np.zeros(keys.shape, bool)
        return np.where(found, pos, -1)

    @cached_property
    def edge_face_count(self):
        """(E,) int64 number of face sides on each edge: 0 loose, 1 boundary, 2 manifold, >2 non-manifold."""
        return np.bincount(self.corner_edge, minlength=self.n_edges).astype(np.int64)

    @cached_property
    def edge_corners(self):
        """CSR of the corners whose outgoing side lies on each edge: ``(offsets (E+1,), corners)``."""
        order = stable_order(self.corner_edge, self.n_edges)
        offs = np.zeros(self.n_edges + 1, dtype=np.int64)
        np.cumsum(self.edge_face_count, out=offs[1:])
        return offs, order

    @cached_property
    def boundary_edge_mask(self):
        return self.edge_face_count == 1

    @cached_property
    def loose_edge_mask(self):
        return self.edge_face_count == 0

    @cached_property
    def nonmanifold_edge_mask(self):
        """Edges shared by more than two faces, or loose (wire) edges, as Blender's Select Non-Manifold."""
        return (self.edge_face_count > 2) | (self.edge_face_count == 0)

    @cached_property
    def vertex_degree(self):
        """(n,) number of edges at each vertex."""
        return np.bincount(self.edges.ravel(), minlength=self.n_verts)

    @cached_property
    def vertex_corner_count(self):
        """(n,) number of corners at each vertex (its faces, counted with repeats)."""
        return np.bincount(self.corners, minlength=self.n_verts)

    # -- manifold pairs and orientation -------------------------------------------------
    @cached_property
    def _manifold_pairs(self):
        """Corner pairs (c1, c2) whose sides share an edge with exactly two sides."""
        offs, order = self.edge_corners
        two = np.flatnonzero(self.edge_face_count == 2)
        return order[offs[two]], order[offs[two] + 1]

    @cached_property
    def edge_is_consistent(self):
        """(E,) bool: False on two-sided edges whose two faces traverse it in the same direction."""
        c1, c2 = self._manifold_pairs
        ok = np.ones(self.n_edges, dtype=bool)
        same_dir = self.corners[c1] == self.corners[c2]
        ok[self.corner_edge[c1[same_dir]]] = False
        return ok

    @cached_property
    def is_oriented(self):
        """Every two-sided edge is traversed in opposite directions by its faces."""
        return bool(self.edge_is_consistent.all())

    @cached_property
    def corner_fan(self):
        """(C,) int64 fan of each corner, numbered 0..k-1: the corners at one vertex whose faces
        are connected across two-sided edges around it share a label (so every label belongs to
        one vertex, and a vertex with several labels is pinched, e.g. a bow tie)."""
        c1, c2 = self._manifold_pairs
        nxt = self.corner_next
        same_dir = self.corners[c1] == self.corners[c2]
        # side c1 runs a->b; the corner of face 2 at a is c2 if it runs the same way, else next(c2)
        at_a = np.where(same_dir, c2, nxt[c2])
        at_b = np.where(same_dir, nxt[c2], c2)
        labels, _ = connected_components(self.n_corners, np.concatenate([c1, nxt[c1]]),
                                         np.concatenate([at_a, at_b]))
        return labels

    @cached_property
    def vertex_fans(self):
        """(n,) number of edge-connected fans of faces around each vertex (0 if no face)."""
        pairs = np.unique(self.corners * self.n_corners + self.corner_fan)
        return np.bincount(pairs // self.n_corners, minlength=self.n_verts)

    @cached_property
    def nonmanifold_vertex_mask(self):
        """Vertices with more than one fan of faces, or on a non-manifold or loose edge."""
        bad = self.vertex_fans > 1
        bad[self.edges[self.nonmanifold_edge_mask].ravel()] = True
        return bad

    @cached_property
    def is_manifold(self):
        return not (self.nonmanifold_edge_mask.any() or self.nonmanifold_vertex_mask.any())

    # -- components and boundaries ------------------------------------------------------
    @cached_property
    def _vertex_components(self):
        return connected_components(self.n_verts, self.edges[:, 0], self.edges[:, 1])

    @property
    def vertex_component(self):
        """(n,) int64 component of each vertex (isolated vertices are components of their own)."""
        return self._vertex_components[0]

    @property
    def n_components(self):
        return self._vertex_components[1]

    @cached_property
    def boundary_loop_of_vertex(self):
        """(n,) int64 boundary loop index of boundary vertices, -1 elsewhere.

        Loops are the connected components of the boundary-edge graph (at a vertex where two
        boundary loops touch, they count as one)."""
        be = self.edges[self.boundary_edge_mask]
        out = np.full(self.n_verts, -1, dtype=np.int64)
        if be.size:
            verts, local = np.unique(be.ravel(), return_inverse=True)
            labels, _ = connected_components(len(verts), local[0::2], local[1::2])
            out[verts] = labels
        return out

    @cached_property
    def n_boundary_loops(self):
        lv = self.boundary_loop_of_vertex
        return int(lv.max() + 1) if lv.size and lv.max() >= 0 else 0

    @cached_property
    def face_orientable_flip(self):
        """Orientability per component, via a two-colouring of faces.

        Returns
        -------
        flip : (F,) bool
            Faces to reverse so that every two-sided edge becomes consistent, where possible.
        orientable : (n_components,) bool
            False for components containing a Moebius-like twist.
        """
        F = self.n_faces
        c1, c2 = self._manifold_pairs
        f1, f2 = self.corner_face[c1], self.corner_face[c2]
        same_dir = self.corners[c1] == self.corners[c2]
        # node f = "face kept", node f + F = "face flipped"
        # opposite directions: same state on both sides; same direction: opposite states
        a = np.concatenate([f1, f1 + F])
        b = np.concatenate([np.where(same_dir, f2 + F, f2), np.where(same_dir, f2, f2 + F)])
        labels, _ = connected_components(2 * F, a, b)
        face_comp = self.vertex_component[self.corners[self.offsets[:-1]]] if F else np.zeros(0, np.int64)
        twisted = labels[:F] == labels[F:]
        orientable = np.ones(self.n_components, dtype=bool)
        orientable[face_comp[twisted]] = False
        # flip the faces whose "flipped" node carries the smaller label of the pair
        flip = labels[F:] < labels[:F]
        return flip, orientable
