"""Doo-Sabin subdivision (Doo & Sabin 1978) of polygon meshes, as a sparse refinement operator.

Every face corner becomes a new vertex, a weighted average of its face's vertices with the
Doo-Sabin weights (:func:`doo_sabin_weights`; 9/16, 3/16, 1/16, 3/16 on a quad, the tensor
product of Chaikin's 3/4, 1/4). The new faces are

- an F-face per face (its corner points, same size),
- an E-face per interior edge (a quad of the four corner points at its ends),
- a V-face per interior vertex (its corner points around the vertex, one side per face),

so a closed mesh gets ``F' = F + E + V`` faces, ``V' = sum of face sizes`` vertices and
``E' = 2E + sum of face sizes`` edges, and its Euler characteristic is kept. (A vertex of valence
2 would give a two-sided V-face; it is left out, the two E-faces there share that side, so such
meshes have one face and one edge fewer per valence-2 vertex.) The limit on a
regular quad grid is the biquadratic B-spline surface of the control net.

Boundary rule (ours, documented): the corner points of a corner on a boundary edge ``(v, w)``
are Chaikin points of that edge, ``3/4 v + 1/4 w``; a corner on two boundary edges (a vertex
with one face) gives two such points, one per edge (its F-face grows by one side); boundary
edges get no E-face, and a boundary vertex with three or more faces gets a V-face closing its
fan. The child's boundary polygon is then exactly one Chaikin step of the parent's, so the limit
boundary is the quadratic B-spline of the boundary polygon.

Non-manifold or non-oriented meshes are refused (ValueError).

Face-corner data (UVs): every child vertex is a weighted average of the corners of *one*
parent face (the Doo-Sabin weights over that face, or a Chaikin point of one of its sides), so
each level also has a corner-space operator ``Sc`` with the same rows as ``S`` and parent
*corner* indices as columns (``S = Sc @ P`` with ``P`` the corner-to-vertex incidence). The
child level's corner values are ``(Sc @ parent corner values)[child corners]``;
:func:`doo_sabin_corner_values` composes that over the levels (the refinement keeps the
per-level corner-to-corner operators in ``extra['corner_ops']``). F-faces take their values
from their own parent face only, so a UV island's F-faces stay inside the island. E- and
V-faces join child vertices of several parent faces and each of their corners takes the value
of its own source face: where they straddle a UV seam they span the gap between the islands
(there is no face on the other side of a seam to average with). A seamless map (one value per
vertex) gives exactly the vertex operator's result.

Example
-------
>>> import numpy as np
>>> V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
>>> V1, off, cor, parent = doo_sabin(V, np.array([0, 4]), np.arange(4))
>>> V1.shape
(8, 3)
"""

from __future__ import annotations

import numpy as np

from .refine import Refinement, check_scheme_args, ragged_arange, refine_positions, scheme_refinement
from .sparse import CSR, OperatorChain
from ..mesh.topology import Topology

__all__ = ["doo_sabin", "doo_sabin_refinement", "doo_sabin_weights", "doo_sabin_corner_values"]


def doo_sabin_weights(n):
    """Doo-Sabin 1978 weights of a corner of an n-gon, from the corner itself around the face:
    ``alpha_0 = (n + 5) / (4n)``, ``alpha_i = (3 + 2 cos(2 pi i / n)) / (4n)``; (n,) float64."""
    n = int(n)
    i = np.arange(n)
    w = (3.0 + 2.0 * np.cos(2.0 * np.pi * i / n)) / (4.0 * n)
    w[0] = (n + 5.0) / (4.0 * n)
    return w


def doo_sabin(V, offsets, corners, levels=1):
    """Doo-Sabin subdivide a polygon mesh.

    Parameters
    ----------
    V, offsets, corners
        The mesh (:mod:`addon.geometry`); ``V`` (n, k) float: positions or any float attribute.
    levels : int

    Returns
    -------
    (V', offsets', corners', face_parent)
        As :func:`.refine.refine_positions`; ``face_parent``: for F-faces the face they shrink
        from; E- and V-faces get -1 (they belong to an edge or a vertex of the input, not a
        face).
    """
    return refine_positions(doo_sabin_refinement, V, offsets, corners, levels)


def doo_sabin_refinement(n_verts, offsets, corners, levels=1, cache=True):
    """Topology step of Doo-Sabin (cached): see :func:`doo_sabin`; returns a Refinement whose
    ``extra['corner_ops']`` is an OperatorChain mapping (C, k) corner values to (C', k) (see
    :func:`doo_sabin_corner_values`)."""
    offsets, corners, levels = check_scheme_args(offsets, corners, levels)

    def build():
        topo = Topology(int(n_verts), offsets, corners)
        ops, corner_ops = [], []
        parent = np.arange(topo.n_faces, dtype=np.int64)
        for _ in range(int(levels)):
            S, Sc, topo, fp = _level(topo)
            ops.append(S)
            corner_ops.append(Sc.take_rows(topo.corners))  # parent corners -> child corners
            parent = np.where(fp >= 0, parent[np.maximum(fp, 0)], -1)
        return Refinement(int(n_verts), topo.offsets, topo.corners, parent, OperatorChain(ops),
                          extra={"corner_ops": OperatorChain(corner_ops), "topology": topo})

    return scheme_refinement(build, cache, "doo_sabin", int(n_verts), offsets, corners, levels)


def doo_sabin_corner_values(offsets, corners, values, levels=1, n_verts=None):
    """Refine face-corner data (UVs, corner colours) along with Doo-Sabin's faces.

    Each child vertex is an average over one parent face, so its value is that average of the
    face's corner values; the child corners then read their vertex's value (see the module
    notes for what happens at UV seams).

    Parameters
    ----------
    offsets : (F + 1,) int
    corners : (C,) int
    values : (C,) or (C, k) float
        One value per face corner.
    levels : int
    n_verts : int, optional
        Vertex count of the mesh (default ``corners.max() + 1``); pass it to share the cached
        refinement with the positions' one.

    Returns
    -------
    (C', ...) float64, one value per corner of the refined faces (same order as
    :func:`doo_sabin`'s corners).

    Example
    -------
    >>> import numpy as np
    >>> uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    >>> doo_sabin_corner_values(np.array([0, 4]), np.arange(4), uv)[:2]  # Chaikin points
    array([[0.  , 0.25],
           [0.25, 0.  ]])
    """
    corners = np.asarray(corners, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    if values.shape[0] != corners.size:
        raise ValueError(f"expected one value per corner ({corners.size}), got {values.shape[0]}")
    if not np.isfinite(values).all():
        raise ValueError("corner values contain NaN or infinite numbers")
    if n_verts is None:
        n_verts = int(corners.max()) + 1 if corners.size else 0
    ref = doo_sabin_refinement(n_verts, offsets, corners, levels)
    chain = ref.extra["corner_ops"]
    return chain @ values if chain.ops else values.copy()


def _level(topo):
    n, C, F = topo.n_verts, topo.n_corners, topo.n_faces
    if not topo.is_manifold:
        raise ValueError("Doo-Sabin needs a manifold mesh: found non-manifold edges or vertices")
    if not topo.is_oriented:
        raise ValueError("Doo-Sabin needs consistently oriented faces")
    corners, cf, ce = topo.corners, topo.corner_face, topo.corner_edge
    nxt, prv = topo.corner_next, topo.corner_prev
    sizes = topo.face_sizes
    boundary_e = topo.boundary_edge_mask
    out_b = boundary_e[ce]           # outgoing side on the boundary
    in_b = boundary_e[ce[prv]]       # incoming side on the boundary
    # child vertices: one per corner, a second one for corners on two boundary edges
    two = out_b & in_b
    count = 1 + two
    first = np.zeros(C + 1, dtype=np.int64)
    np.cumsum(count, out=first[1:])
    n_child = int(first[-1])

    # -- weights -----------------------------------------------------------------------
    # columns are parent *corners* (every row averages corners of one face): Sc over corners,
    # S over their vertices
    rows, cols, vals = [], [], []
    interior = ~(out_b | in_b)
    ci = np.flatnonzero(interior)
    if ci.size:
        m = sizes[cf[ci]]
        local = ci - topo.offsets[cf[ci]]
        k = ragged_arange(np.zeros(ci.size, np.int64), m)      # 0..m-1 around the face
        owner = np.repeat(np.arange(ci.size), m)
        mm = m[owner]
        target = topo.offsets[cf[ci]][owner] + (local[owner] + k) % mm
        w = (3.0 + 2.0 * np.cos(2.0 * np.pi * k / mm)) / (4.0 * mm)
        w[k == 0] = (mm[k == 0] + 5.0) / (4.0 * mm[k == 0])
        rows.append(first[ci][owner])
        cols.append(target)
        vals.append(w)
    # Chaikin points on boundary sides: the outgoing side's for corners on it, and the
    # incoming side's for corners on the incoming one only (second point of a lone corner)
    co = np.flatnonzero(out_b)
    rows += [first[co], first[co]]
    cols += [co, nxt[co]]
    vals += [np.full(co.size, 0.75), np.full(co.size, 0.25)]
    cin = np.flatnonzero(in_b)
    slot = first[cin] + two[cin]     # a lone corner's incoming point comes second
    rows += [slot, slot]
    cols += [cin, prv[cin]]
    vals += [np.full(cin.size, 0.75), np.full(cin.size, 0.25)]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    S = CSR.from_coo(rows, corners[cols], vals, (n_child, n))
    Sc = CSR.from_coo(rows, cols, vals, (n_child, C))

    # -- faces -------------------------------------------------------------------------
    # F-faces: corner points in order; a lone boundary corner contributes (incoming, outgoing)
    # so that the boundary runs prev-edge point -> next-edge point
    f_sizes = np.add.reduceat(count, topo.offsets[:-1]) if F else np.zeros(0, np.int64)
    f_corn = np.empty(n_child, dtype=np.int64)
    f_corn[first[:-1]] = np.where(two, first[:-1] + 1, first[:-1])
    f_corn[first[:-1][two] + 1] = first[:-1][two]
    # E-faces over interior edges: (c_b', c_a', d_a', d_b') with c on side a->b, d on b->a
    eoffs, eorder = topo.edge_corners
    inner = np.flatnonzero(topo.edge_face_count == 2)
    c1, c2 = eorder[eoffs[inner]], eorder[eoffs[inner] + 1]
    # (the corners at an interior edge have an interior side, so one point each)
    e_quads = np.stack([first[nxt[c1]], first[c1], first[nxt[c2]], first[c2]], 1)
    # V-faces: walk around each vertex, x -> mate(prev(x)) (the corner whose outgoing side is
    # x's incoming one); interior vertices close a cycle, boundary ones with >= 3 faces a fan
    mate = np.full(C, -1, dtype=np.int64)
    mate[c1], mate[c2] = c2, c1
    around = np.where(in_b, -1, mate[prv])
    v_faces, v_sizes = _vertex_faces(topo, around, out_b, first)
    offsets = np.zeros(F + len(inner) + len(v_sizes) + 1, dtype=np.int64)
    np.cumsum(np.concatenate([f_sizes, np.full(len(inner), 4), v_sizes]), out=offsets[1:])
    child_corners = np.concatenate([f_corn, e_quads.ravel(), v_faces])
    parent = np.concatenate([np.arange(F), np.full(len(inner) + len(v_sizes), -1)]).astype(np.int64)
    return S, Sc, Topology(n_child, offsets, child_corners), parent


def _vertex_faces(topo, around, out_b, first):
    """Corner points of each V-face, listed in walking order; (corners, sizes)."""
    C = topo.n_corners
    v = topo.corners
    has_succ = around >= 0
    k_faces = np.bincount(v, minlength=topo.n_verts)
    is_bnd_v = np.zeros(topo.n_verts, dtype=bool)
    is_bnd_v[v[out_b]] = True
    # a valence-2 vertex would make a two-sided V-face: it collapses to the edge its two
    # E-faces already share, so it is left out
    keep = k_faces[v] >= 3
    # rank every corner by its distance to the end of its walk (pointer doubling); an interior
    # vertex's cycle is cut at its smallest corner
    root = np.full(topo.n_verts, C, dtype=np.int64)
    np.minimum.at(root, v, np.arange(C))
    succ = np.where(has_succ, around, np.arange(C))
    cut = (~is_bnd_v[v]) & (succ == root[v])
    succ = np.where(cut, np.arange(C), succ)
    dist = (succ != np.arange(C)).astype(np.int64)
    while True:
        nxt_s = succ[succ]
        if np.array_equal(nxt_s, succ):
            break
        dist = dist + dist[succ]
        succ = nxt_s
    # walk order: larger distance to the end first
    sel = np.flatnonzero(keep)
    order = sel[np.lexsort((-dist[sel], v[sel]))]
    pts = first[order]  # V-faces never hold a lone boundary corner (its vertex has one face)
    sizes = np.bincount(v[order], minlength=topo.n_verts)
    sizes = sizes[sizes > 0]
    return pts, sizes
