"""Many polylines at once: Chaikin refinement as one sparse operator, and edge chains.

Polylines are given CSR-style like faces: ``offsets`` (m + 1,) and a ``cyclic`` flag per
polyline; points are rows of one (P, k) array. One level of Chaikin corner cutting (Chaikin
1974; see :mod:`.chaikin` for the single-curve kernel this agrees with) replaces each segment
``(a, b)`` by ``(1 - r) a + r b`` and ``r a + (1 - r) b``; open polylines keep their end points
when asked (n -> 2n points) or lose them as in Chaikin's paper (n -> 2n - 2).

Example
-------
>>> import numpy as np
>>> S, new_offsets = chaikin_polylines_operator(np.array([0, 2]), np.array([False]), levels=1)
>>> S @ np.array([[0.0], [4.0]])
array([[0.],
       [1.],
       [3.],
       [4.]])
"""

from __future__ import annotations

import numpy as np

from .sparse import CSR, OperatorChain

__all__ = ["chaikin_polylines_operator", "chaikin_limit_error", "edge_chains", "refine_point_flags",
           "refine_loose_chains"]


def _segments(offsets, cyclic):
    """Start and end point of every segment, grouped by polyline (cyclic ones wrap)."""
    sizes = np.diff(offsets)
    nseg = np.where(cyclic, sizes, sizes - 1)
    owner = np.repeat(np.arange(len(sizes)), nseg)
    first_seg = np.concatenate([[0], np.cumsum(nseg)[:-1]]).astype(np.int64)
    local = np.arange(int(nseg.sum())) - first_seg[owner]
    a = offsets[:-1][owner] + local
    b = offsets[:-1][owner] + (local + 1) % sizes[owner]
    return a, b, owner, nseg


def _level(offsets, cyclic, r, keep_endpoints):
    sizes = np.diff(offsets)
    a, b, owner, nseg = _segments(offsets, cyclic)
    keep = ~cyclic & keep_endpoints
    new_sizes = 2 * nseg + 2 * keep
    new_offsets = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(new_sizes, out=new_offsets[1:])
    # row of a segment's first cut point: after the polyline's kept first end point
    seg_first = np.concatenate([[0], np.cumsum(nseg)[:-1]]).astype(np.int64)
    seg_local = np.arange(len(a)) - seg_first[owner]
    row0 = new_offsets[:-1][owner] + keep[owner] + 2 * seg_local
    rows = [row0, row0, row0 + 1, row0 + 1]
    cols = [a, b, a, b]
    vals = [np.full(len(a), 1 - r), np.full(len(a), r), np.full(len(a), r), np.full(len(a), 1 - r)]
    ends = np.flatnonzero(keep)
    rows += [new_offsets[ends], new_offsets[ends + 1] - 1]
    cols += [offsets[ends], offsets[ends + 1] - 1]
    vals += [np.ones(len(ends)), np.ones(len(ends))]
    rows, cols, vals = (np.concatenate(x) for x in (rows, cols, vals))
    order = np.lexsort((cols, rows))
    n_out = int(new_offsets[-1])
    indptr = np.zeros(n_out + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n_out), out=indptr[1:])
    return CSR(indptr, cols[order], vals[order], (n_out, int(offsets[-1]))), new_offsets


def chaikin_polylines_operator(offsets, cyclic, levels=1, ratio=0.25, keep_endpoints=True):
    """Chaikin refinement of many polylines as one operator chain.

    Parameters
    ----------
    offsets : (m + 1,) int
        Polyline ``i`` owns points ``offsets[i]:offsets[i + 1]``.
    cyclic : (m,) bool
    levels : int
    ratio : float in (0, 1/2]
    keep_endpoints : bool
        Open polylines keep their first and last points.

    Returns
    -------
    S : OperatorChain
        ``S @ points`` refines (P, k) point data (positions, radii, any float attribute).
    offsets : (m + 1,) int64
        Of the refined polylines.

    Raises
    ------
    ValueError
        For a ratio outside (0, 1/2], negative levels, or polylines too short to refine (an open
        one needs 2 points, a closed one 3).
    """
    offsets = np.asarray(offsets, dtype=np.int64)
    cyclic = np.asarray(cyclic, dtype=bool)
    r = float(ratio)
    if not 0.0 < r <= 0.5:
        raise ValueError(f"ratio must lie in (0, 1/2], got {ratio}")
    if int(levels) < 0:
        raise ValueError("levels must be >= 0")
    sizes = np.diff(offsets)
    short = (sizes < np.where(cyclic, 3, 2)).sum()
    if short:
        raise ValueError(f"{int(short)} curves are too short to refine (open ones need 2 points, "
                         f"closed ones 3)")
    ops = []
    for _ in range(int(levels)):
        S, offsets = _level(offsets, cyclic, r, keep_endpoints)
        ops.append(S)
    if not ops:
        ops = [CSR.identity(int(offsets[-1]))]
    return OperatorChain(ops), offsets


def refine_point_flags(S, flags):
    """Edit Mode flags (selection, hidden) through a refinement ``S``: a new point is flagged
    when every point it is made from is (a cut point: both ends of its segment; a kept end
    point: itself), as Blender's own subdivision flags the points it adds.

    Parameters
    ----------
    S : operator with non-negative weights ((P', P), e.g. :func:`chaikin_polylines_operator`)
    flags : (P,) bool

    Returns
    -------
    (P',) bool
    """
    # the weights are positive, so the product with the unflagged points is exactly 0 just then
    return S @ (~np.asarray(flags, dtype=bool)).astype(np.float64) == 0


def chaikin_limit_error(points, offsets, cyclic, diagonal=None):
    """Largest distance of a control point from the uniform quadratic B-spline of its polyline,
    relative to the bounding-box diagonal; the limit of Chaikin's ratio-1/4 scheme.

    The curve point of control point ``i`` (at its Greville abscissa) is
    ``(p[i-1] + 6 p[i] + p[i+1]) / 8``; end points of open polylines are skipped (with kept end
    points they lie on the limit, without them their curve point is not defined).

    Parameters
    ----------
    points : (P, k) float
    offsets : (m + 1,) int
    cyclic : (m,) bool
    diagonal : float, optional
        Defaults to the diagonal of ``points``.
    """
    P = np.asarray(points, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    cyclic = np.asarray(cyclic, dtype=bool)
    sizes = np.diff(offsets)
    owner = np.repeat(np.arange(len(sizes)), sizes)
    local = np.arange(len(P)) - offsets[:-1][owner]
    n = sizes[owner]
    inner = cyclic[owner] | ((local > 0) & (local < n - 1))
    prv = offsets[:-1][owner] + (local - 1) % n
    nxt = offsets[:-1][owner] + (local + 1) % n
    i = np.flatnonzero(inner)
    if not i.size:
        return 0.0
    d = np.linalg.norm(P[i] - (P[prv[i]] + 6 * P[i] + P[nxt[i]]) / 8, axis=1).max()
    if diagonal is None:
        diagonal = float(np.linalg.norm(np.ptp(P, axis=0)))
    return float(d / diagonal) if diagonal > 0 else float(d)


def edge_chains(n_verts, edges):
    """Order the edges of a graph into chains: maximal paths through vertices of degree 2.

    Parameters
    ----------
    n_verts : int
    edges : (E, 2) int

    Returns
    -------
    offsets : (m + 1,) int64
    points : (P,) int64
        Vertex indices of each chain in order; a closed loop lists each vertex once.
    cyclic : (m,) bool

    Notes
    -----
    Chains start at vertices whose degree is not 2 (end points and branch points, which then
    begin several chains); what remains are closed loops. The walk is a Python loop over chain
    vertices, fine for the loose-edge curves users draw, not meant for millions of edges.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    E = len(edges)
    deg = np.bincount(edges.ravel(), minlength=n_verts)
    ends = np.concatenate([edges[:, 0], edges[:, 1]])
    other = np.concatenate([edges[:, 1], edges[:, 0]])
    eid = np.concatenate([np.arange(E), np.arange(E)])
    order = np.argsort(ends, kind="stable")
    adj_start = np.zeros(n_verts + 1, dtype=np.int64)
    np.cumsum(deg, out=adj_start[1:])
    adj_other, adj_edge = other[order].tolist(), eid[order].tolist()
    adj_start = adj_start.tolist()
    used = [False] * E
    chains, cyclic = [], []

    def walk(v, e):
        path = [v]
        while True:
            used[e] = True
            lo = adj_start[v]
            w = adj_other[lo + adj_edge[lo:adj_start[v + 1]].index(e)]
            path.append(w)
            if deg[w] != 2:
                return path, False
            lo, hi = adj_start[w], adj_start[w + 1]
            nxt = [adj_edge[i] for i in range(lo, hi) if not used[adj_edge[i]]]
            if not nxt:  # back at the start of a loop
                return path[:-1], True
            v, e = w, nxt[0]

    for v in np.flatnonzero((deg > 0) & (deg != 2)).tolist():
        for i in range(adj_start[v], adj_start[v + 1]):
            if not used[adj_edge[i]]:
                path, closed = walk(v, adj_edge[i])
                chains.append(path)
                cyclic.append(closed)
    for e in range(E):
        if not used[e]:
            path, closed = walk(int(edges[e, 0]), e)
            chains.append(path)
            cyclic.append(closed)
    offsets = np.zeros(len(chains) + 1, dtype=np.int64)
    np.cumsum([len(c) for c in chains], out=offsets[1:])
    points = np.fromiter((v for c in chains for v in c), dtype=np.int64, count=int(offsets[-1]))
    return offsets, points, np.array(cyclic, dtype=bool)


def refine_loose_chains(arrays, levels=1, ratio=0.25, keep_endpoints=True):
    """Chaikin-refine the loose-edge curves of a mesh; faces and their vertices stay as they are.

    Parameters
    ----------
    arrays : MeshArrays
    levels, ratio, keep_endpoints : see :func:`chaikin_polylines_operator`

    Returns
    -------
    refined : MeshArrays
        Face vertices first (same order), then the new curve points; loose edges rebuilt. Float
        point attributes are refined along the curves, other point attributes keep their values
        on kept vertices (0 on new points); face and corner attributes are unchanged.
    dropped : list of str
        Edge attributes (the edges are new).
    curves : (offsets, cyclic, positions)
        The refined polylines, for the report's error figure.
    """
    from ..mesh.arrays import Attribute, MeshArrays
    from .transfer import FLOAT_TYPES

    topo = arrays.topology()
    idx = topo.edge_index(arrays.edges[:, 0], arrays.edges[:, 1])
    loose = arrays.edges[topo.edge_face_count[idx] == 0]
    if not len(loose):
        raise ValueError("the mesh has no loose edges to refine (Chaikin works on curves, "
                         "loose edge chains and curve objects)")
    offsets, chain_points, cyclic = edge_chains(arrays.n_verts, loose)
    S, new_offsets = chaikin_polylines_operator(offsets, cyclic, levels, ratio, keep_endpoints)
    n = arrays.n_verts
    # kept vertices: those of faces, and kept end points of open chains
    keep = np.zeros(n, dtype=bool)
    keep[arrays.corners] = True
    open_chain = ~cyclic
    first, last = offsets[:-1], offsets[1:] - 1
    end_vertex = np.zeros(int(new_offsets[-1]), dtype=np.int64) - 1
    if keep_endpoints and open_chain.any():
        heads, tails = chain_points[first[open_chain]], chain_points[last[open_chain]]
        keep[heads] = keep[tails] = True
        end_vertex[new_offsets[:-1][open_chain]] = heads
        end_vertex[new_offsets[1:][open_chain] - 1] = tails
    old_to_new = np.full(n, -1, dtype=np.int64)
    old_to_new[keep] = np.arange(int(keep.sum()))
    is_new = end_vertex < 0
    new_index = np.where(is_new, int(keep.sum()) + np.cumsum(is_new) - 1, old_to_new[np.maximum(end_vertex, 0)])
    curve_positions = S @ arrays.positions[chain_points]
    positions = np.concatenate([arrays.positions[keep], curve_positions[is_new]])
    # new loose edges: consecutive refined points, wrapping on closed curves
    sizes = np.diff(new_offsets)
    owner = np.repeat(np.arange(len(sizes)), sizes)
    local = np.arange(len(owner)) - new_offsets[:-1][owner]
    has_next = cyclic[owner] | (local < sizes[owner] - 1)
    nxt = new_offsets[:-1][owner] + (local + 1) % sizes[owner]
    curve_edges_local = np.stack([np.flatnonzero(has_next), nxt[has_next]], axis=1)   # refined curve points
    curve_edges = new_index[curve_edges_local]
    face_rows = np.flatnonzero(topo.edge_face_count[idx] > 0)   # the face edges, in the mesh's order
    edges = np.concatenate([old_to_new[arrays.edges[face_rows]], curve_edges])
    flags = _chain_flags(arrays.flags, keep, chain_points, S, is_new, face_rows, curve_edges_local)
    attributes, dropped = {}, []
    for name, attr in arrays.attributes.items():
        if attr.domain == "EDGE":
            dropped.append(name)
        elif attr.domain == "POINT":
            kept = attr.values[keep]
            if attr.data_type in FLOAT_TYPES:
                flat = attr.values[chain_points].reshape(len(chain_points), -1)
                extra = (S @ flat).reshape((-1,) + attr.values.shape[1:])[is_new].astype(attr.values.dtype)
            else:
                extra = np.zeros((int(is_new.sum()),) + attr.values.shape[1:], dtype=attr.values.dtype)
            attributes[name] = Attribute("POINT", attr.data_type, np.concatenate([kept, extra]))
        else:
            attributes[name] = attr
    refined = MeshArrays(positions=positions, offsets=arrays.offsets, corners=old_to_new[arrays.corners],
                         edges=edges, attributes=attributes, uv_maps=arrays.uv_maps,
                         active_uv=arrays.active_uv, color_attributes=arrays.color_attributes,
                         active_color=arrays.active_color, name=arrays.name, flags=flags)
    return refined, sorted(dropped), (new_offsets, cyclic, curve_positions)


def _chain_flags(flags, keep, chain_points, S, is_new, face_rows, curve_edges):
    """Edit Mode flags of :func:`refine_loose_chains`' result: kept vertices, face edges and faces
    keep theirs; a new curve point is flagged when both points it is cut from are
    (:func:`refine_point_flags`); a new curve edge is selected when both its ends are and hidden
    when one is (as Blender hides a vertex's edges with it). ``curve_edges``: their ends as rows
    of the refined curve points ``S @ chain_points``."""
    from ..mesh.arrays import FLAGS

    out = {}
    for kind in ("select", "hide"):
        vert = flags.get(f"{kind}_vert")
        curve = None
        if vert is not None:
            vert = np.asarray(vert, dtype=bool)
            curve = refine_point_flags(S, vert[chain_points])
            out[f"{kind}_vert"] = np.concatenate([vert[keep], curve[is_new]])
        edge = flags.get(f"{kind}_edge")
        if edge is not None:
            ends = curve[curve_edges] if curve is not None else np.zeros(curve_edges.shape, dtype=bool)
            new = ends.all(axis=1) if kind == "select" else ends.any(axis=1)
            out[f"{kind}_edge"] = np.concatenate([np.asarray(edge, dtype=bool)[face_rows], new])
    out.update({flag: values for flag, values in flags.items() if FLAGS[flag] == "FACE"})
    return out
