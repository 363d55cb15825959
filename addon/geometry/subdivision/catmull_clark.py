"""Catmull-Clark subdivision with creases, as a cached sparse refinement operator.

The topology step (:func:`catmull_clark_refinement`) sees only faces and creases and returns a
:class:`~.refine.Refinement`; positions (or any per-vertex float attribute) are refined by
``ref.apply(V)``, one sparse product per level. :func:`catmull_clark` is the one-call form.

Rules (OpenSubdiv ``Sdc`` Catmark, creasing method *uniform*, triangle rule Catmark — what
Blender's Subdivision Surface modifier configures):

- sharpness: Blender's crease ``c`` in [0, 1] becomes ``s = 10 c**2`` (:func:`crease_to_sharpness`,
  checked against Blender 5.0 in the tests); ``s >= 10`` is infinitely sharp. Boundary edges and
  non-manifold edges are infinitely sharp; with ``boundary="PRESERVE_CORNERS"`` a vertex with one
  face and two edges is an infinitely sharp corner; a non-manifold vertex is a corner unless it
  lies on exactly two non-manifold edges (it is then a crease). A child edge has ``s - 1``, a child
  vertex ``s - 1`` (clamped at 0; infinity stays).
- face point: the average of the face's vertices.
- edge point: smooth ``(a + b + f0 + f1) / 4``; sharp (``s >= 1``) the midpoint; in between
  ``s`` of the way to the midpoint.
- vertex point by rule (0 or 1 sharp edges: smooth; 2: crease; more or a sharp vertex: corner);
  where the rule of the child is smoother than the parent's, the two masks are blended by the
  average sharpness of the edges (and vertex) whose sharpness decays to 0 (Sdc ``Crease``).

The refined vertices are ordered as Blender orders them: the input vertices, then one per edge
of :attr:`Topology.edges`, then one per face; refined face ``i`` is the quad at corner ``i`` of
the parent (``v, edge point, face point, previous edge point``), so ``face_parent`` composes.

Example
-------
>>> import numpy as np
>>> V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
>>> V1, off, cor, parent = catmull_clark(V, np.array([0, 4]), np.arange(4), levels=1)
>>> V1.shape, off.size - 1
((9, 3), 4)
"""

from __future__ import annotations

import numpy as np

from .. import native
from .refine import (Refinement, check_crease_shapes, check_creases, check_scheme_args, exact_limit_operator,
                     limit_distance, ragged_arange, refine_positions, scheme_refinement)
from .sharpness import (_CORNER, _CREASE, _SMOOTH, INFINITE_SHARPNESS, crease_to_sharpness,  # noqa: F401
                        blend_coefficients, decrement_sharpness, repeated_vertices as _repeated_vertices,
                        sharpen_topological as _sharpen_topological, vertex_rules as _rules,
                        _vertex_fans_by_walking)
from .sparse import CSR, LazyChain, Masks, OperatorChain
from ..mesh.topology import Topology, stable_order

from .quad_stencil import _Stencil
from ..mesh.bounds import bounding_box_diagonal, largest_row_norm


BOUNDARY_MODES = ("ALL", "PRESERVE_CORNERS")


# -- scheme weights (small pure functions) ----------------------------------------------------
def smooth_vertex_weights(n):
    """Catmull-Clark smooth vertex mask for valence ``n`` in face-point form (OpenSubdiv Sdc):
    ``(self, each edge neighbour, each adjacent face point) = ((n - 2)/n, 1/n**2, 1/n**2)``,
    i.e. Catmull & Clark 1978, ``(Q + 2R + (n - 3)S) / n`` with R the edge midpoints."""
    n = np.asarray(n, dtype=np.float64)
    return (n - 2.0) / n, 1.0 / (n * n), 1.0 / (n * n)


def smooth_vertex_weights_quads(n):
    """The same mask on an all-quad neighbourhood in vertex form (the lecture's rule):
    ``(self, each edge neighbour, each diagonal) = ((4n - 7)/(4n), 3/(2n**2), 1/(4n**2))``."""
    n = np.asarray(n, dtype=np.float64)
    return (4.0 * n - 7.0) / (4.0 * n), 3.0 / (2.0 * n * n), 1.0 / (4.0 * n * n)


def smooth_limit_weights(n):
    """Limit-position mask of a smooth vertex of valence ``n`` on quads (Halstead et al. 1993,
    as OpenSubdiv's ``assignSmoothLimitMask``): ``(self, edge neighbour, diagonal) =
    (n/(n+5), 4/(n(n+5)), 1/(n(n+5)))``; (4/9, 1/9, 1/36) on the regular grid."""
    n = np.asarray(n, dtype=np.float64)
    f = 1.0 / (n * (n + 5.0))
    return 1.0 - n * 5.0 * f, 4.0 * f, f


CREASE_VERTEX_WEIGHTS = (0.75, 0.125)      # (self, each crease neighbour): cubic B-spline
CREASE_LIMIT_WEIGHTS = (2.0 / 3.0, 1.0 / 6.0)


# -- public API -------------------------------------------------------------------------------
def catmull_clark(V, offsets, corners, levels=1, edge_crease=None, vertex_crease=None,
                  boundary="ALL", limit=False):
    """Catmull-Clark subdivide a polygon mesh.

    Parameters
    ----------
    V, offsets, corners
        The mesh (:mod:`addon.geometry`); ``V`` (n, k) float: positions or any float attribute.
    levels : int
        Number of refinement levels (0 returns the input, or its limit with ``limit``).
    edge_crease : (E,) float in [0, 1], optional
        Blender crease per edge of ``Topology(n, offsets, corners).edges``.
    vertex_crease : (n,) float in [0, 1], optional
        Blender crease per vertex.
    boundary : {"ALL", "PRESERVE_CORNERS"}
        Blender's ``boundary_smooth``.
    limit : bool
        Push the result onto the limit surface (needs ``levels >= 1``).

    Returns
    -------
    (V', offsets', corners', face_parent)
        As :func:`.refine.refine_positions`; ``face_parent``: input face of every output face.
    """
    return refine_positions(catmull_clark_refinement, V, offsets, corners, levels, edge_crease,
                            vertex_crease, boundary, limit)


def catmull_clark_refinement(n_verts, offsets, corners, levels=1, edge_crease=None,
                             vertex_crease=None, boundary="ALL", limit=False, cache=True,
                             topology=None, child_edges=True):
    """Topology step of Catmull-Clark: refined faces and the per-level operators (cached).

    Parameters are those of :func:`catmull_clark` (``n_verts`` instead of positions), and:

    topology : Topology, optional
        The input faces' topology when the caller has built it already (shared, not rebuilt).
    child_edges : bool
        False when only the refined faces and values are wanted (face-corner data): the last
        level's edges are then derived only if someone asks ``ref.extra['topology']``.

    Returns
    -------
    Refinement
        ``ref.apply(V)`` refines (n_verts, k) values; ``ref.offsets``/``ref.corners`` are the
        refined quads, ``ref.face_parent`` their input faces; ``ref.extra`` holds the last
        level's ``edge_sharpness`` and ``vertex_sharpness``.
    """
    offsets, corners, levels = check_scheme_args(offsets, corners, levels,
                                                 boundary=(boundary, BOUNDARY_MODES))
    if limit and levels < 1:
        raise ValueError("the limit masks need quads: use levels >= 1 with limit=True")
    ec, vc = check_creases(edge_crease, vertex_crease)

    def build():
        return _build(int(n_verts), offsets, corners, levels, ec, vc, boundary, limit,
                      topology=topology, child_edges=child_edges)

    return scheme_refinement(build, cache, "catmull_clark", int(n_verts), offsets, corners, levels,
                             ec, vc, boundary, bool(limit))


def limit_error(V_refined, ref, diagonal=None):
    """Largest distance between a refined vertex and its limit position, relative to the
    bounding-box diagonal (of ``V_refined`` unless ``diagonal`` is given).

    Parameters
    ----------
    V_refined : (n', 3) float
        ``ref.apply(V, limit=False)``.
    ref : Refinement from :func:`catmull_clark_refinement` with ``levels >= 1``.
    """
    if ref.limit_op is not None:
        return limit_distance(ref.limit_op, V_refined, diagonal)
    V = np.asarray(V_refined, dtype=np.float64)
    if diagonal is None:
        diagonal = bounding_box_diagonal(V)
    d = largest_row_norm(_limit_offsets(ref, V))
    return float(d / diagonal) if diagonal > 0 else float(d)


def _limit_offsets(ref, V):
    """``L @ V - V`` for the last level's limit masks ``L`` (:func:`_limit_operator`), applied
    locally: a smooth vertex whose faces close consistently around it is summed over its
    corners (its edge neighbour is the next corner, its diagonal the one after), the others
    (creases, corners, boundaries, odd fans; few after one level) through their mask rows."""
    topo, es, vs = ref.extra["topology"], ref.extra["edge_sharpness"], ref.extra["vertex_sharpness"]
    n, corners = topo.n_verts, topo.corners
    if topo.n_faces and np.any(topo.face_sizes != 4):
        raise ValueError("limit masks need an all-quad mesh (refine at least one level)")
    rules = _limit_rules(topo, es, vs)
    clean = rules[0] & (np.bincount(corners, minlength=n) == topo.vertex_degree)
    if not ref.extra.get("manifold"):   # (refining keeps a manifold, oriented mesh one)
        edges, ce = topo.edges, topo.corner_edge
        side = np.bincount(2 * ce + (corners != edges[ce, 0]), minlength=2 * topo.n_edges).reshape(-1, 2)
        clean[edges[(side[:, 0] != 1) | (side[:, 1] != 1)].ravel()] = False
    val = np.maximum(topo.vertex_degree, 1).astype(np.float64)
    # the smooth mask is (1 - 5 n f, 4 f per edge neighbour, f per diagonal), f = 1/(n (n + 5))
    # (smooth_limit_weights): per corner of a clean vertex 4 x[next] + x[opposite], summed
    # over its corners and scaled once per vertex; on all quads a corner's edge neighbour is
    # the next corner of its face and its diagonal the one after, so one gather of the quads'
    # values serves both (laid out corner slot by corner slot: every operation runs on whole
    # contiguous rows, not on rows of four)
    f = np.where(clean, 1.0 / (val * (val + 5.0)), 0.0)
    if native.available():   # the ring sums in one pass over the corners, all columns at once
        out = native.ls_ring_offsets(n, corners, 4, V, 4.0, 1.0, 5.0 * val, f)   # f (ring - 5 val V)
    else:
        slots = np.ascontiguousarray(corners.reshape(-1, 4).T)
        flat = slots.ravel()
        out = np.empty((n, V.shape[1]))
        part = np.empty(slots.shape)
        for k in range(V.shape[1]):
            x = np.ascontiguousarray(V[:, k])
            xq = x[slots]
            for j in range(4):
                np.multiply(xq[(j + 1) % 4], 4.0, out=part[j])
                part[j] += xq[(j + 2) % 4]
            out[:, k] = f * (np.bincount(flat, weights=part.ravel(), minlength=n) - 5.0 * val * x)
    sp = np.flatnonzero(~clean)
    if sp.size:
        out[sp] = (_limit_operator(topo, es, vs, local=True, only=~clean, rules=rules) @ V)[sp] - V[sp]
    return out


# -- construction -----------------------------------------------------------------------------
def _build(n, offsets, corners, levels, ec, vc, boundary, limit, csr=False, topology=None, child_edges=True):
    """The refinement; without ``csr`` its CSR levels are a :class:`LazyChain` (assembled by
    running this again with ``csr=True`` the first time they are asked for)."""
    topo = topology
    if topo is None or topo.n_verts != n or topo.n_corners != corners.size:
        topo = Topology(n, offsets, corners)
    _vertex_fans_by_walking(topo)
    E = topo.n_edges
    check_crease_shapes(ec, vc, E, n)
    es = crease_to_sharpness(ec) if ec is not None else np.zeros(E)
    vs = crease_to_sharpness(vc) if vc is not None else np.zeros(n)
    es, vs = _sharpen_base(topo, es, vs, boundary)

    ops, stencils = [], []
    face_parent = np.arange(topo.n_faces, dtype=np.int64)
    # a face that repeats a vertex splits into fins: re-tag every level as for non-manifold input
    manifold = topo.is_manifold and topo.is_oriented and not _repeated_vertices(topo).size
    for level in range(levels):
        if level and not manifold:
            es, vs = _sharpen_topological(topo, es, vs, boundary)
        S, child, es, vs, st = _refine_level(topo, es, vs, csr=csr,
                                             lazy=not child_edges and level == levels - 1)
        ops.append(S)
        stencils.append(st)
        face_parent = face_parent[topo.corner_face]
        topo = child
    if csr:
        chain = OperatorChain(ops)
    else:
        chain = LazyChain(lambda: _build(n, offsets, corners, levels, ec, vc, boundary, False,
                                         csr=True).ops.ops, [st.shape for st in stencils])
    ref = Refinement(n, topo.offsets, topo.corners, face_parent, chain,
                     extra={"edge_sharpness": es, "vertex_sharpness": vs, "topology": topo,
                            "limit": bool(limit), "manifold": manifold}, stencils=stencils, nonnegative=True)
    if limit:
        ref.limit_op = _exact_limit_operator(topo, es, vs, boundary, manifold)
    return ref


def _exact_limit_operator(topo, es, vs, boundary, manifold):
    """Limit masks, exact also where semi-sharp creases remain (:func:`.refine.exact_limit_operator`)."""
    return exact_limit_operator(topo, es, vs, boundary, manifold, lambda t, e, v: _refine_level(t, e, v)[:4],
                                _limit_operator, _sharpen_topological)


def _sharpen_base(topo, es, vs, boundary):
    """Base-level tags (Far::TopologyRefinerFactoryBase::prepareComponentTagsAndSharpness)."""
    es = es.copy()
    vs = vs.copy()
    n = topo.n_verts
    # Blender, not OpenSubdiv: a vertex with exactly two edges also takes the smaller of their
    # (user) sharpnesses, so a plane with four creased border edges gets sharp corners
    # (intern/opensubdiv topology_refiner_factory.cc, assignComponentTags)
    two = np.flatnonzero(topo.vertex_degree == 2)
    if two.size:
        ends = topo.edges.ravel()
        order = stable_order(ends, n)
        start = np.searchsorted(ends[order], two)
        e0, e1 = order[start] // 2, order[start + 1] // 2
        vs[two] = np.minimum(vs[two] + np.minimum(es[e0], es[e1]), INFINITE_SHARPNESS)
    return _sharpen_topological(topo, es, vs, boundary)


def _half_positions(topo):
    """Where the child edge ``(v, n + e)`` of each edge end lands among the sorted child edges.

    Returns ``(pos, start)``: ``pos`` (2E,) int64 indexed by ``2e + (end is hi)``, ``start``
    (n + 1,) int64 with the halves at vertex ``v`` at ``start[v]:start[v + 1]``. At vertex
    ``v`` the halves of edges ``(u, v)``, ``u < v``, come first (their indices are smaller),
    then those of edges ``(v, w)``, contiguous in the sorted edge list.
    """
    n, E = topo.n_verts, topo.n_edges
    lo, hi = topo.edges[:, 0], topo.edges[:, 1]
    cnt_lo = np.bincount(lo, minlength=n)
    cnt_hi = np.bincount(hi, minlength=n)
    start = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(cnt_lo + cnt_hi, out=start[1:])
    first_lo = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(cnt_lo, out=first_lo[1:])
    first_hi = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(cnt_hi, out=first_hi[1:])
    ar = np.arange(E, dtype=np.int64)
    pos = np.empty((E, 2), dtype=np.int64)
    pos[:, 0] = start[lo] + cnt_hi[lo] + ar - first_lo[lo]
    by_hi = stable_order(hi, n)        # edges come sorted by lo: ties keep that order
    rank_hi = np.empty(E, dtype=np.int64)
    rank_hi[by_hi] = ar - first_hi[hi[by_hi]]
    pos[:, 1] = start[hi] + rank_hi
    return pos.ravel(), start


def _child_quads(topo):
    """(offsets, (C, 4) quads, child vertex count) of one Catmull-Clark split."""
    n, E, C = topo.n_verts, topo.n_edges, topo.n_corners
    quads = np.empty((C, 4), dtype=np.int64)
    quads[:, 0] = topo.corners
    quads[:, 1] = n + topo.corner_edge
    quads[:, 2] = n + E + topo.corner_face
    quads[:, 3] = quads[topo.corner_prev, 1]
    return np.arange(0, 4 * C + 1, 4, dtype=np.int64), quads, n + E + topo.n_faces


def _child_topology(topo, slot_out=None, slot_in=None, halves=None, dup=None):
    """Quads of one Catmull-Clark split and their edges, derived from the parent's edges.

    Child vertices: parent vertices [0, n), edge points [n, n + E), face points [n + E, ...).
    Child edges, already sorted: the halves (v, n + e) of every parent edge, ordered by
    (v, e), then the face-interior edges (n + e, n + E + f) ordered by (e, f). The child
    corner ``4c + i`` is corner ``i`` of the quad at parent corner ``c``. The optional
    arguments are shared with :func:`_refine_level` (computed here when missing).
    """
    n, E, C = topo.n_verts, topo.n_edges, topo.n_corners
    ce, cf, prv = topo.corner_edge, topo.corner_face, topo.corner_prev
    v = topo.corners
    offsets, quads, n_child = _child_quads(topo)
    edges = topo.edges
    eoffs, eorder = topo.edge_corners
    efc = topo.edge_face_count
    # a face that uses one edge twice (or a degenerate edge) would make duplicate child
    # edges: derive those rare meshes' edges by sorting instead
    if dup is None:
        if efc.size and efc.max() <= 2:
            two = np.flatnonzero(efc == 2)
            dup = bool(np.any(cf[eorder[eoffs[two]]] == cf[eorder[eoffs[two] + 1]]))
        else:
            dup = bool(np.any((ce[eorder[1:]] == ce[eorder[:-1]]) & (cf[eorder[1:]] == cf[eorder[:-1]])))
    if dup or np.any(edges[:, 0] == edges[:, 1]):
        return Topology(n_child, offsets, quads.ravel())
    lo, hi = edges[:, 0], edges[:, 1]
    pos, _ = _half_positions(topo) if halves is None else halves
    ar = np.arange(E, dtype=np.int64)
    inner_pos = np.empty(C, dtype=np.int64)
    inner_pos[eorder] = np.arange(C, dtype=np.int64)
    child_edges = np.empty((2 * E + C, 2), dtype=np.int64)
    child_edges[pos[0::2], 0] = lo
    child_edges[pos[1::2], 0] = hi
    child_edges[pos[0::2], 1] = n + ar
    child_edges[pos[1::2], 1] = n + ar
    child_edges[2 * E:, 0] = n + ce[eorder]
    child_edges[2 * E:, 1] = n + E + cf[eorder]
    if slot_out is None:  # the halves of the outgoing and incoming sides at every corner
        slot_out = 2 * ce + (v != lo[ce])
        slot_in = 2 * ce[prv] + (v != lo[ce[prv]])
    cedge = np.empty((C, 4), dtype=np.int64)
    cedge[:, 0] = pos[slot_out]
    cedge[:, 1] = 2 * E + inner_pos
    cedge[:, 2] = cedge[prv, 1]
    cedge[:, 3] = pos[slot_in]
    return Topology.from_edges(n_child, offsets, quads.ravel(), child_edges, cedge.ravel())


def _refine_level(topo, es, vs, csr=True, lazy=False):
    """One Catmull-Clark level: (operator, child topology, child edge/vertex sharpness, stencil).

    With ``csr=False`` the operator is not assembled (None is returned in its place): the
    stencil then carries only the exact rows of its special vertices and edges. With ``lazy``
    the child topology derives its edges only when asked (the same edges).

    The CSR is assembled directly in row order (vertex points, edge points, face points),
    each row's structure being known: a face point's row is its corners; an edge point's row
    its two ends plus, when soft, the other corners of its two faces; a smooth vertex's row
    itself plus, per corner at it, the next corner (its edge neighbour, carrying the edge
    weight and both adjacent faces' share) and the face's remaining corners (on all-quad
    levels: [self, edge neighbours, opposite corners], placed without sorting). Only vertices
    on other rules (crease, corner, blends, boundaries, non-manifold fans) go through the
    generic triplet assembly. No global sort of the entries: rows list their columns in this
    structural order, and a degenerate mesh (two faces sharing more than an edge) may repeat a
    column in a row, which products sum (:meth:`CSR.sum_duplicates` gives the canonical form).
    The same split gives the numpy fast path (:class:`_Stencil`).
    """
    n, E, F, C = topo.n_verts, topo.n_edges, topo.n_faces, topo.n_corners
    n_child = n + E + F
    corners, cf, ce = topo.corners, topo.corner_face, topo.corner_edge
    prv = topo.corner_prev
    ce_prev = ce[prv]
    sizes = topo.face_sizes
    m = sizes.astype(np.float64)
    fstart = topo.offsets[:-1]
    edges = topo.edges
    eoffs, eorder = topo.edge_corners
    efc = topo.edge_face_count

    # -- edge points: smooth (a + b + f0 + f1)/4, crease (a + b)/2, blended by s in (0, 1)
    t = np.clip(es, 0.0, 1.0)
    w_end = 0.25 + 0.25 * t
    soft = t < 1.0
    if np.any(soft & (efc != 2)):
        raise RuntimeError("internal: a soft edge without exactly two faces")
    last = max(C - 1, 0)
    c1 = eorder[np.minimum(eoffs[:-1], last)] if C else np.zeros(E, np.int64)
    c2 = eorder[np.minimum(eoffs[:-1] + 1, last)] if C else np.zeros(E, np.int64)
    c2 = np.where(efc >= 2, c2, c1)

    # -- vertex points: rule masks and their blend coefficients (Sdc Crease)
    ces = decrement_sharpness(es)
    cvs = decrement_sharpness(vs)
    a_s, a_c, a_k, p_rule = blend_coefficients(topo, es, vs, ces, cvs)
    ends = edges.ravel()
    valence = topo.vertex_degree.astype(np.float64)
    n_faces_at = np.bincount(corners, minlength=n)
    if np.any((a_s > 0) & (n_faces_at != topo.vertex_degree)):
        raise RuntimeError("internal: smooth rule on a boundary or non-manifold vertex")
    val = np.maximum(valence, 1.0)
    w_self, w_edge, w_face = smooth_vertex_weights(val)
    # the crease mask uses the parent's sharp edges where the parent is a crease, else the child's
    own = ends                       # (2E,) vertex at this end; the other end is own[i ^ 1]

    # "clean" vertices: purely smooth, and every edge at them is the outgoing side of exactly
    # one of their corners (a closed, consistently oriented fan), so that the sum over their
    # corners of (next corner + face point) is the sum over edge neighbours and faces
    out_hi = corners != edges[ce, 0]          # the side of corner c leaves the edge's hi end
    slot_out = 2 * ce + out_hi                 # half of the outgoing side
    side_count = np.bincount(slot_out, minlength=2 * E).reshape(E, 2)
    bad = np.zeros(n, dtype=bool)
    two_way = (side_count[:, 0] == 1) & (side_count[:, 1] == 1)   # one side each way
    bad[edges[~two_way].ravel()] = True
    clean = (a_s == 1.0) & (a_c == 0.0) & (a_k == 0.0) & ~bad
    sp = np.flatnonzero(~clean)

    # -- special vertex rows: generic triplets
    loc = np.full(n, -1, dtype=np.int64)
    loc[sp] = np.arange(sp.size)
    rows, cols, vals = [loc[sp]], [sp], [(a_s * w_self + a_c * CREASE_VERTEX_WEIGHTS[0] + a_k)[sp]]
    sel = np.flatnonzero(~clean[own])
    own_s = own[sel]
    rows.append(loc[own_s])
    cols.append(own[sel ^ 1])
    e_s = sel // 2
    is_end = np.where(p_rule[own_s] == _CREASE, es[e_s] > 0, ces[e_s] > 0)
    vals.append(a_s[own_s] * w_edge[own_s] + a_c[own_s] * CREASE_VERTEX_WEIGHTS[1] * is_end)
    sc = np.flatnonzero((a_s[corners] > 0) & ~clean[corners])
    if sc.size:
        vsc, fsc = corners[sc], cf[sc]
        k = sizes[fsc]
        rows.append(np.repeat(loc[vsc], k))
        cols.append(corners[ragged_arange(fstart[fsc], k)])
        vals.append(np.repeat(a_s[vsc] * w_face[vsc] / m[fsc], k))
    sub = CSR.from_coo(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), (sp.size, n))

    quads = bool(F) and bool(np.all(sizes == 4))
    f1, f2 = cf[c1], cf[c2]
    face_w = np.where(soft, 0.25 * (1.0 - t), 0.0)
    slot_in = 2 * ce_prev + (corners != edges[ce_prev, 0])  # half of the incoming side
    halves = _half_positions(topo) if quads else None
    fix = np.concatenate([sp, n + np.flatnonzero(t > 0)])
    if csr:
        S = _assemble(topo, n_child, quads, clean, sp, sub, w_self, w_edge, w_face, n_faces_at,
                      own, slot_out, slot_in, halves, m, sizes, fstart, c1, c2, f1, f2, soft,
                      face_w, w_end)
        fix_rows = S.take_rows(fix)
    else:
        S = None
        fix_rows = CSR.vstack([sub, _edge_rows(topo, np.flatnonzero(t > 0), soft, face_w, w_end,
                                               c1, c2, f1, f2, m)])
    # the side leaving each edge's lo end and the one leaving its hi end (where both exist)
    lo_first = corners[c1] == edges[:, 0]
    c_lo = np.where(two_way, np.where(lo_first, c1, c2), 0)
    c_hi = np.where(two_way, np.where(lo_first, c2, c1), 0)
    stencil = _Stencil(n, E, F, corners, edges, fstart, sizes,
                       np.where(clean, (val - 2.0) / val, 0.0), np.where(clean, 1.0 / (val * val), 0.0),
                       c_lo, c_hi, fix, fix_rows, ce)

    dup = bool(np.any((efc == 2) & (f1 == f2))) if efc.max(initial=0) <= 2 else None
    if lazy and halves is not None and dup is False and not np.any(edges[:, 0] == edges[:, 1]):
        # the edges _child_topology would derive are the sorted unique face sides: leave them
        # to the child's own (lazy) topology, for refinements whose last level only needs faces
        offsets, quads, _ = _child_quads(topo)
        child = Topology(n_child, offsets, quads.ravel())
        n_child_edges = 2 * E + C
    else:
        child = _child_topology(topo, slot_out, slot_in, halves, dup)
        n_child_edges = child.n_edges
    # child sharpness: halves of a parent edge inherit s - 1; face-interior edges are smooth
    child_es = np.zeros(n_child_edges)
    if halves is not None and n_child_edges == 2 * E + C:
        child_es[halves[0]] = np.repeat(ces, 2)      # the halves (v, n + e) of every edge e
    else:
        cedges = child.edges
        is_half = cedges[:, 0] < n
        child_es[is_half] = ces[cedges[is_half, 1] - n]
    child_vs = np.zeros(n_child)
    child_vs[:n] = cvs
    # the point of an edge from a vertex to itself coincides with that vertex: pin it too
    child_vs[n + np.flatnonzero(edges[:, 0] == edges[:, 1])] = INFINITE_SHARPNESS
    return S, child, child_es, child_vs, stencil


def _assemble(topo, n_child, quads, clean, sp, sub, w_self, w_edge, w_face, n_faces_at, own,
              slot_out, slot_in, halves, m, sizes, fstart, c1, c2, f1, f2, soft, face_w, w_end):
    """The CSR of one level, assembled directly in row order (see :func:`_refine_level`)."""
    n, E, C = topo.n_verts, topo.n_edges, topo.n_corners
    corners, cf = topo.corners, topo.corner_face
    edges = topo.edges

    # -- row lengths and pointers of the three blocks (vertex, edge, face rows)
    vlen = np.zeros(n, dtype=np.int64)
    if quads:
        self_w = w_self + 0.25 * w_face * n_faces_at
        vlen[clean] = 1 + 2 * n_faces_at[clean]
    else:
        w_fc = w_face[corners] / m[cf]                   # (C,) share of a face point
        self_w = w_self + np.bincount(corners, weights=w_fc, minlength=n)
        vlen[clean] = 1 + np.bincount(corners, weights=sizes[cf] - 2, minlength=n)[clean].astype(np.int64)
    vlen[sp] = np.diff(sub.indptr)
    extra1 = np.where(soft, sizes[f1] - 2, 0)
    extra2 = np.where(soft, sizes[f2] - 2, 0)
    indptr = np.empty(n_child + 1, dtype=np.int64)
    indptr[0] = 0
    np.cumsum(np.concatenate([vlen, 2 + extra1 + extra2, sizes]), out=indptr[1:])
    vptr, eptr = indptr[:n + 1], indptr[n:n + E + 1]
    ind = np.empty(indptr[-1], dtype=np.int64)
    dat = np.empty(indptr[-1])

    # -- vertex block: clean rows = [self, per corner: next corner, remaining corners]
    cv = np.flatnonzero(clean)
    ind[vptr[cv]] = cv
    dat[vptr[cv]] = self_w[cv]
    if quads:
        # a clean vertex's corners and edges match one to one (each edge leaves it once), so
        # the rank of a corner's outgoing half among the vertex's halves orders its row:
        # [self, edge neighbours, opposite corners]; all faces are quads, so an edge
        # neighbour's weight is w_edge + 2 w_face / 4 and an opposite corner's w_face / 4
        pos_h, start = halves
        cc = np.flatnonzero(clean[corners])
        if cc.size:
            g = corners[cc]
            deg = topo.vertex_degree[g]
            slot = vptr[g] + 1 + pos_h[slot_out[cc]] - start[g]
            nx = topo.corner_next[cc]
            ind[slot] = corners[nx]
            dat[slot] = (w_edge + 0.5 * w_face)[g]
            ind[slot + deg] = corners[topo.corner_next[nx]]
            dat[slot + deg] = 0.25 * w_face[g]
    else:
        ew = w_edge[own] + np.bincount(np.concatenate([slot_out, slot_in]),
                                       weights=np.concatenate([w_fc, w_fc]), minlength=2 * E)
        order = stable_order(corners, n)
        cc = order[clean[corners[order]]]                   # corners at clean vertices, by vertex
        if cc.size:
            g = corners[cc]
            first = np.ones(cc.size, dtype=bool)
            first[1:] = g[1:] != g[:-1]
            L = sizes[cf[cc]] - 2
            cs = np.cumsum(L) - L
            base = np.maximum.accumulate(np.where(first, cs, 0))
            bstart = vptr[g] + 1 + cs - base
            kk = ragged_arange(np.ones(cc.size, np.int64), L)         # 1 .. m - 2
            owner = np.repeat(np.arange(cc.size), L)
            co = cc[owner]
            fo = cf[co]
            pos = bstart[owner] + kk - 1
            ind[pos] = corners[fstart[fo] + (co - fstart[fo] + kk) % sizes[fo]]
            dat[pos] = np.where(kk == 1, ew[slot_out[co]], w_fc[co])
    pos = ragged_arange(vptr[sp], vlen[sp])
    ind[pos] = sub.indices
    dat[pos] = sub.data

    # -- edge block: [a, b, (soft) other corners of face 1, of face 2]
    if E:
        rows = _edge_rows(topo, None, soft, face_w, w_end, c1, c2, f1, f2, m)
        ind[eptr[0]:eptr[-1]] = rows.indices
        dat[eptr[0]:eptr[-1]] = rows.data

    # -- face block: the corners, 1/m each
    fb = indptr[n + E]
    ind[fb:] = corners
    dat[fb:] = np.repeat(1.0 / m, sizes)
    return CSR(indptr, ind, dat, (n_child, n))


def _edge_rows(topo, sel, soft, face_w, w_end, c1, c2, f1, f2, m):
    """CSR rows of the edge points of edges ``sel`` (all when None), in that order:
    ``[a, b, (soft) the other corners of face 1, then of face 2]``."""
    edges, corners, cf = topo.edges, topo.corners, topo.corner_face
    sizes, fstart = topo.face_sizes, topo.offsets[:-1]
    if sel is None:
        sel = np.arange(topo.n_edges, dtype=np.int64)
    k = sel.size
    sf = soft[sel]
    extra1 = np.where(sf, sizes[f1[sel]] - 2, 0)
    extra2 = np.where(sf, sizes[f2[sel]] - 2, 0)
    indptr = np.zeros(k + 1, dtype=np.int64)
    np.cumsum(2 + extra1 + extra2, out=indptr[1:])
    ind = np.empty(indptr[-1], dtype=np.int64)
    dat = np.empty(indptr[-1])
    fw = face_w[sel]
    w_ab = w_end[sel] + np.where(sf, fw * (1.0 / m[f1[sel]] + 1.0 / m[f2[sel]]), 0.0)
    ind[indptr[:-1]] = edges[sel, 0]
    ind[indptr[:-1] + 1] = edges[sel, 1]
    dat[indptr[:-1]] = w_ab
    dat[indptr[:-1] + 1] = w_ab
    se = np.flatnonzero(sf)
    sides = np.concatenate([c1[sel[se]], c2[sel[se]]])
    sstart = np.concatenate([indptr[se] + 2, indptr[se] + 2 + extra1[se]])
    sw = np.concatenate([fw[se], fw[se]])
    L = sizes[cf[sides]] - 2
    if L.size and np.all(L == 2):                 # quads: the two far corners
        far = topo.corner_next[topo.corner_next[sides]]
        ind[sstart] = corners[far]
        ind[sstart + 1] = corners[topo.corner_next[far]]
        dat[sstart] = sw * 0.25
        dat[sstart + 1] = sw * 0.25
    elif L.size:
        kk = ragged_arange(np.full(sides.size, 2, np.int64), L)   # 2 .. m - 1
        owner = np.repeat(np.arange(sides.size), L)
        co = sides[owner]
        fo = cf[co]
        ind[sstart[owner] + kk - 2] = corners[fstart[fo] + (co - fstart[fo] + kk) % sizes[fo]]
        dat[sstart[owner] + kk - 2] = sw[owner] / m[fo]
    return CSR(indptr, ind, dat, (k, topo.n_verts))


def _limit_rules(topo, es, vs):
    """(smooth, crease) vertex masks of the limit rules (:func:`_limit_operator`)."""
    rule = _rules(topo, es, vs)
    n_faces_at = np.bincount(topo.corners, minlength=topo.n_verts)
    smooth = (rule == _SMOOTH) & (topo.vertex_degree != 2) & (n_faces_at > 0)
    return smooth, rule == _CREASE


def _limit_operator(topo, es, vs, local=False, only=None, rules=None):
    """Limit-position masks of every vertex of a quad mesh (OpenSubdiv PrimvarRefiner::Limit):
    a CSR, or with ``local`` the unassembled :class:`.sparse.Masks`; with ``only`` (n,) bool
    the rows of those vertices alone (the others empty; only their edges and corners are
    visited). ``rules``: :func:`_limit_rules` when the caller has them."""
    if topo.n_faces and np.any(topo.face_sizes != 4):
        raise ValueError("limit masks need an all-quad mesh (refine at least one level)")
    n = topo.n_verts
    smooth, crease = _limit_rules(topo, es, vs) if rules is None else rules
    valence = topo.vertex_degree.astype(np.float64)
    val = np.maximum(valence, 1.0)
    w_self, w_edge, w_diag = smooth_limit_weights(val)
    self_w = np.where(smooth, w_self, np.where(crease, CREASE_LIMIT_WEIGHTS[0], 1.0))
    ends = topo.edges.ravel()
    if only is None:
        rows_self = np.arange(n)
        half = np.arange(ends.size)
        c = np.flatnonzero(smooth[topo.corners])
    else:
        rows_self = np.flatnonzero(only)
        self_w = self_w[rows_self]
        half = np.flatnonzero(only[ends])
        c = np.flatnonzero(only[topo.corners] & smooth[topo.corners])
    own, other = ends[half], ends[half ^ 1]
    is_end = es[half // 2] > 0
    edge_w = np.where(smooth[own], w_edge[own], 0.0) + np.where(crease[own] & is_end, CREASE_LIMIT_WEIGHTS[1], 0.0)
    vc = topo.corners[c]
    diag = topo.corners[topo.corner_next[topo.corner_next[c]]]
    rows = np.concatenate([rows_self, own, vc])
    cols = np.concatenate([rows_self, other, diag])
    vals = np.concatenate([self_w, edge_w, w_diag[vc]])
    masks = Masks(rows, cols, vals, (n, n))
    return masks if local else masks.csr()
