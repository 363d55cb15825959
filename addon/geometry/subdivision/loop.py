"""Loop subdivision of triangle meshes with creases, as a cached sparse refinement operator.

Each level splits every triangle into four (one new vertex per edge) and is one sparse operator
``S`` (:class:`~.sparse.CSR`) built from the topology alone; ``ref.apply(V)`` refines positions
or any per-vertex float attribute. Rules (Loop 1987; creases as OpenSubdiv ``Sdc`` Loop with
uniform creasing, the same sharpness machinery as :mod:`.catmull_clark`):

- edge point: smooth ``3/8 (a + b) + 1/8 (c + d)`` (c, d opposite the edge), sharp ``(a + b)/2``
  (boundary, non-manifold and creased edges); semi-sharp ``s`` in (0, 1) blends the two by ``s``.
- vertex point: smooth ``(1 - n beta) v + beta * sum(neighbours)`` with Loop's ``beta`` (default)
  or Warren's; crease (two sharp edges) ``3/4 v + 1/8 (two crease neighbours)``; corner (a sharp
  vertex or more than two sharp edges) stays. Semi-sharp creases decay by 1 per level and the
  vertex masks are blended where a rule relaxes, as in :mod:`.catmull_clark`.
- limit (``limit=True``): Loop's limit masks, ``chi = 1 / (3/(8 beta) + n)`` for a smooth vertex,
  ``(2/3, 1/6, 1/6)`` on a crease.

Speed: the topology step sorts only with counting sorts in C where the native library is
there (:func:`..mesh.topology.side_order`), else 16-bit radix passes (:func:`radix_argsort`),
derives each child's edges from its parent's (the last level's on first use), and lays the CSR
out directly in row order, assembling it only for the rows the stencil does not compute (the
whole CSR on first use of ``ref.ops``); ``ref.apply`` runs numpy-only stencils
(:class:`_Stencil`: four gathers and two ``bincount``s per value column), the CSR operators
staying the reference (``ref.apply_operators``).

The refined vertices are ordered: the input vertices, then one per edge of
:attr:`Topology.edges`; refined face ``4f + k`` (k = 0, 1, 2) is the corner triangle at corner
``k`` of face ``f`` and ``4f + 3`` its middle triangle, so ``face_parent`` is ``f`` repeated.

Example
-------
>>> import numpy as np
>>> V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
>>> V1, off, cor, parent = loop(V, np.array([0, 3]), np.arange(3))
>>> V1.shape, off.size - 1, parent.tolist()
((6, 3), 4, [0, 0, 0, 0])
"""

from __future__ import annotations

import numpy as np

from .. import native
from .sharpness import INFINITE_SHARPNESS, blend_coefficients, crease_to_sharpness, decrement_sharpness
from .refine import (LevelStencil, Refinement, check_crease_shapes, check_creases, check_scheme_args, exact_limit_operator,
                     limit_distance, ragged_arange, refine_positions, scheme_refinement)
from .sharpness import _CREASE, _SMOOTH, sharpen_topological as _sharpen_topological
from .sharpness import vertex_rules as _rules
from .sparse import CSR, LazyChain, Masks, OperatorChain
from ..mesh.topology import Topology

from .triangles import _Halves, _compressed, _corner_slots, opposite_vertices, split_topology, triangle_topology
from ..mesh.bounds import bounding_box_diagonal, largest_row_norm


BETAS = ("LOOP", "WARREN")
BOUNDARY_MODES = ("ALL", "PRESERVE_CORNERS")

EDGE_WEIGHTS = (3.0 / 8.0, 1.0 / 8.0)        # (each end, each opposite vertex): Loop 1987
CREASE_VERTEX_WEIGHTS = (0.75, 0.125)        # (self, each crease neighbour): cubic B-spline
CREASE_LIMIT_WEIGHTS = (2.0 / 3.0, 1.0 / 6.0)  # limit of the cubic B-spline curve


# -- scheme weights (small pure functions) ----------------------------------------------------
def loop_beta(n):
    """Loop's vertex weight for valence ``n`` (Loop 1987, eq. 3.1):
    ``beta = (1/n) (5/8 - (3/8 + 1/4 cos(2 pi / n))**2)``; 1/16 at the regular valence 6."""
    n = np.asarray(n, dtype=np.float64)
    return (0.625 - (0.375 + 0.25 * np.cos(2.0 * np.pi / n)) ** 2) / n


def warren_beta(n):
    """Warren's simplified weight (Warren 1995, as ``igl.loop``): ``3/(8n)``, ``3/16`` for n = 3."""
    n = np.asarray(n, dtype=np.float64)
    return np.where(n == 3, 3.0 / 16.0, 3.0 / (8.0 * n))


def limit_chi(beta, n):
    """Limit-mask neighbour weight of a smooth vertex of valence ``n`` whose vertex mask is
    ``(1 - n beta, beta, ...)``: ``chi = 1 / (3/(8 beta) + n)`` (Loop 1987; the dominant left
    eigenvector of the local subdivision matrix); the vertex keeps ``1 - n chi``."""
    beta = np.asarray(beta, dtype=np.float64)
    return 1.0 / (3.0 / (8.0 * beta) + np.asarray(n, dtype=np.float64))


_BETA_FUNCTIONS = {"LOOP": loop_beta, "WARREN": warren_beta}


# -- public API -------------------------------------------------------------------------------
def loop(V, offsets, corners, levels=1, beta="LOOP", edge_crease=None, vertex_crease=None,
         boundary="ALL", limit=False, triangulate=False):
    """Loop-subdivide a triangle mesh.

    Parameters
    ----------
    V, offsets, corners
        The mesh (:mod:`addon.geometry`); ``V`` (n, k) float: positions or any float attribute.
        Triangles (``offsets = 0, 3, 6, ...``) unless ``triangulate``.
    levels : int
        Number of refinement levels (0 returns the input, or its limit with ``limit``).
    beta : {"LOOP", "WARREN"}
        Vertex weights: Loop's ``beta`` (:func:`loop_beta`, pymeshlab and trimesh) or Warren's
        (:func:`warren_beta`, ``igl.loop``).
    edge_crease : (E,) float in [0, 1], optional
        Blender crease per edge of ``Topology(n, offsets, corners).edges`` (sharpness
        ``10 c**2`` as in :func:`.catmull_clark.crease_to_sharpness`).
    vertex_crease : (n,) float in [0, 1], optional
    boundary : {"ALL", "PRESERVE_CORNERS"}
        As Blender's ``boundary_smooth``: with ``PRESERVE_CORNERS`` a boundary vertex with one
        face stays where it is.
    limit : bool
        Push the result onto the limit surface.
    triangulate : bool
        Fan-triangulate polygons first (off: non-triangles raise ``ValueError``).

    Returns
    -------
    (V', offsets', corners', face_parent)
        As :func:`.refine.refine_positions`; ``face_parent``: input face of every output
        triangle.
    """
    return refine_positions(loop_refinement, V, offsets, corners, levels, beta, edge_crease,
                            vertex_crease, boundary, limit, triangulate)


def loop_refinement(n_verts, offsets, corners, levels=1, beta="LOOP", edge_crease=None,
                    vertex_crease=None, boundary="ALL", limit=False, triangulate=False, cache=True):
    """Topology step of Loop subdivision: refined triangles and the per-level operators (cached).

    Parameters are those of :func:`loop` (``n_verts`` instead of positions).

    Returns
    -------
    Refinement
        ``ref.apply(V)`` refines (n_verts, k) values; ``ref.extra`` holds the last level's
        ``edge_sharpness``, ``vertex_sharpness``, ``topology`` and ``beta``.
    """
    offsets, corners, levels = check_scheme_args(offsets, corners, levels, beta=(beta, BETAS),
                                                 boundary=(boundary, BOUNDARY_MODES))
    ec, vc = check_creases(edge_crease, vertex_crease)

    def build():
        return _build(int(n_verts), offsets, corners, levels, beta, ec, vc, boundary, bool(limit),
                      bool(triangulate))

    return scheme_refinement(build, cache, "loop", int(n_verts), offsets, corners, levels, beta, ec, vc,
                             boundary, bool(limit), bool(triangulate))


def limit_error(V_refined, ref, diagonal=None):
    """Largest distance between a refined vertex and its limit position, relative to the
    bounding-box diagonal (of ``V_refined`` unless ``diagonal`` is given); it falls about 4x
    per level on smooth regions (the distance to the limit is O(h**2)).

    Parameters
    ----------
    V_refined : (n', 3) float
        ``ref.apply(V, limit=False)``.
    ref : Refinement from :func:`loop_refinement`.
    """
    L = ref.limit_op
    if L is None:
        x = ref.extra
        es, vs = x["edge_sharpness"], x["vertex_sharpness"]
        if _semi_sharp(es, vs):
            L = _exact_limit_operator(x["topology"], es, vs, x["beta"], x["boundary"], x["manifold"])
        else:  # the last level's masks are exact: apply them locally, no operator
            V = np.asarray(V_refined, dtype=np.float64)
            if diagonal is None:
                diagonal = bounding_box_diagonal(V)
            d = _largest_limit_offset(x["topology"], es, vs, x["beta"], x["manifold"], V)
            return float(d / diagonal) if diagonal > 0 else float(d)
    return limit_distance(L, V_refined, diagonal)


def _largest_limit_offset(topo, es, vs, beta, manifold, V):
    """``largest_row_norm(_limit_offsets(...))``, the same float; where the native library is
    there one C pass weighs the vertices and returns the clean ones' largest offset without
    storing any, and only the others' rows are laid out (when there are any)."""
    if not native.available() or (topo.n_faces and np.any(topo.face_sizes != 3)):
        return largest_row_norm(_limit_offsets(topo, es, vs, beta, manifold, V))
    degree = topo.vertex_degree
    d, special = native.loop_limit_norm(topo.n_verts, topo.corners, V, degree, topo.vertex_corner_count,
                                        _eligible(topo, es, vs, manifold), _chi_of(beta, degree))
    if special:   # (their rows count 0 above: chi is 0 there)
        clean = _ring_weights(topo, es, vs, beta, manifold)[0]
        d = max(d, largest_row_norm(_special_rows(topo, es, vs, beta, clean, V, np.flatnonzero(~clean))))
    return d


def _eligible(topo, es, vs, manifold):
    """(n,) bool: the vertices whose rule is smooth and whose edges each have one face on
    either side (the mesh need not be manifold), or None when that is every vertex."""
    eligible = None
    if es.any() or vs.any():   # (no sharpness: every rule is smooth)
        eligible = _rules(topo, es, vs) == _SMOOTH
    if not manifold:
        corners, edges, ce = topo.corners, topo.edges, topo.corner_edge
        side = np.bincount(2 * ce + (corners != edges[ce, 0]), minlength=2 * topo.n_edges).reshape(-1, 2)
        if eligible is None:
            eligible = np.ones(topo.n_verts, dtype=bool)
        eligible[edges[(side[:, 0] != 1) | (side[:, 1] != 1)].ravel()] = False
    return eligible


def _chi_of(beta, degree):
    """Loop's limit weight ``chi`` per valence ``0..max(degree)`` (valence 0 counted as 1):
    elementwise of the valence alone, so a table gives the same floats as every vertex's."""
    table = np.arange(int(degree.max(initial=1)) + 1, dtype=np.float64)
    table[0] = 1.0
    return limit_chi(_BETA_FUNCTIONS[beta](table), table)


def _ring_weights(topo, es, vs, beta, manifold):
    """``(clean, val, chi)``, (n,) each: the vertices whose limit is their ring's (smooth, faces
    closing consistently around them), their valence (float, at least 1) and their ring
    weight ``chi`` (0 elsewhere), from one value per valence."""
    clean = topo.vertex_corner_count == topo.vertex_degree
    eligible = _eligible(topo, es, vs, manifold)
    if eligible is not None:
        clean &= eligible
    degree = np.maximum(topo.vertex_degree, 1)
    val = degree.astype(np.float64)
    chi = np.where(clean, _chi_of(beta, degree)[degree], 0.0)
    return clean, val, chi


def _special_rows(topo, es, vs, beta, clean, V, sp):
    """``L @ V - V`` on the rows ``sp`` (the vertices not ``clean``) through their mask rows."""
    return (_limit_operator(topo, es, vs, beta, local=True, only=~clean) @ V)[sp] - V[sp]


def _limit_offsets(topo, es, vs, beta, manifold, V):
    """``L @ V - V`` for the limit masks ``L`` of :func:`_limit_operator`, applied locally: a
    smooth vertex whose faces close consistently around it is ``chi`` times the sum over its
    corners of the next corner (each edge neighbour once) less ``n`` times itself; the others
    (creases, corners, boundaries, odd fans) through their mask rows."""
    n, corners = topo.n_verts, topo.corners
    if topo.n_faces and np.any(topo.face_sizes != 3):   # (refined levels are triangles)
        return _limit_operator(topo, es, vs, beta, local=True) @ V - V
    clean, val, chi = _ring_weights(topo, es, vs, beta, manifold)
    if native.available():   # the ring sums in one pass over the corners, all columns at once
        out = native.ls_ring_offsets(n, corners, 3, V, 1.0, 0.0, val, chi)   # chi (ring - val V)
    else:   # corner slot by slot (whole contiguous rows; the next corner of slot j is slot j + 1)
        slots = np.ascontiguousarray(corners.reshape(-1, 3).T)
        nxt = np.ascontiguousarray(slots[[1, 2, 0]]).ravel()
        flat = slots.ravel()
        out = np.empty((n, V.shape[1]))
        for k in range(V.shape[1]):
            x = np.ascontiguousarray(V[:, k])
            out[:, k] = chi * (np.bincount(flat, weights=x[nxt], minlength=n) - val * x)
    sp = np.flatnonzero(~clean)
    if sp.size:
        out[sp] = _special_rows(topo, es, vs, beta, clean, V, sp)
    return out


def _semi_sharp(es, vs):
    return any(bool(s.any() and np.any((s > 0) & (s < INFINITE_SHARPNESS))) for s in (es, vs))


def _build(n, offsets, corners, levels, beta, ec, vc, boundary, limit, triangulate, csr=False):
    """The refinement; without ``csr`` its CSR levels are a :class:`.sparse.LazyChain`
    (assembled by running this again with ``csr=True`` the first time they are asked for),
    and a level's CSR is built only for the rows its stencil does not compute."""
    topo, tri_parent = triangle_topology(n, offsets, corners, triangulate)
    topo0 = None if ec is None else (topo if tri_parent is None else Topology(n, offsets, corners))
    E = topo.n_edges
    check_crease_shapes(ec, vc, None if topo0 is None else topo0.n_edges, n)
    es = np.zeros(E)
    if ec is not None:
        # creases are given per edge of the input faces; diagonals of a triangulation are smooth
        if topo0 is topo:
            es = crease_to_sharpness(ec)
        else:
            es[topo.edge_index(topo0.edges[:, 0], topo0.edges[:, 1])] = crease_to_sharpness(ec)
    vs = crease_to_sharpness(vc) if vc is not None else np.zeros(n)
    # a closed fan of two faces (a "pillow" vertex) splits into non-manifold children: re-tag
    # every level there, as for non-manifold input
    pillow = (topo.vertex_degree == 2) & (np.bincount(topo.corners, minlength=n) == 2)
    manifold = topo.is_manifold and topo.is_oriented and not pillow.any()
    es, vs = _sharpen_topological(topo, es, vs, boundary)
    face_parent = tri_parent if tri_parent is not None else np.arange(topo.n_faces, dtype=np.int64)
    ops, stencils = [], []
    # the last level's child edges are derived on demand where the split cannot repeat an edge
    lazy = manifold and not limit and not np.any(topo.edges[:, 0] == topo.edges[:, 1])
    for level in range(levels):
        if level and not manifold:
            es, vs = _sharpen_topological(topo, es, vs, boundary)
        S, topo, es, vs, st = _refine_level(topo, es, vs, beta, lazy=lazy and level == levels - 1, csr=csr)
        ops.append(S)
        stencils.append(st)
        face_parent = np.repeat(face_parent, 4)
    if csr:
        chain = OperatorChain(ops)
    else:
        chain = LazyChain(lambda: _build(n, offsets, corners, levels, beta, ec, vc, boundary, False, triangulate,
                                         csr=True).ops.ops, [st.shape for st in stencils])
    ref = Refinement(n, topo.offsets, topo.corners, face_parent, chain,
                     extra={"edge_sharpness": es, "vertex_sharpness": vs, "topology": topo,
                            "beta": beta, "boundary": boundary, "manifold": manifold,
                            "limit": limit}, stencils=stencils)
    if limit:
        ref.limit_op = _exact_limit_operator(topo, es, vs, beta, boundary, manifold)
    return ref


def _vertex_coefficients(topo, es, vs, ces, cvs, valence):
    """Per vertex, the shares ``(a_s, a_c, a_k)`` of the smooth, crease and corner masks and
    the parent's rule (Sdc ``Crease``: where the child's rule is smoother than the parent's,
    blend by the average sharpness of the edges and vertex decaying to 0)."""
    n = topo.n_verts
    if not (es.any() or vs.any()):               # smooth everywhere (closed, no creases)
        return np.ones(n), np.zeros(n), np.zeros(n), np.full(n, _SMOOTH)
    return blend_coefficients(topo, es, vs, ces, cvs)


def _refine_level(topo, es, vs, beta, stencil=True, lazy=False, csr=True):
    """One Loop level: (operator, child topology, child edge/vertex sharpness, stencil or None).
    Without ``csr`` (and with the stencil) the operator is None where the stencil computes
    every row itself (no rows to fix: a closed smooth mesh).

    The CSR is laid out directly in row order: vertex row ``v`` is itself then its edge ends in
    (v, e) order (:func:`_half_positions`, no sort of the entries), edge row ``e`` its two ends
    and its two opposite vertices; zero weights (crease and corner masks, sharp edges) are
    dropped. The same layout gives the numpy fast path (:class:`_Stencil`).
    """
    n, E = topo.n_verts, topo.n_edges
    edges = topo.edges
    lo, hi = edges[:, 0], edges[:, 1]
    h = _Halves(topo)
    valence = h.valence
    slots = _corner_slots(topo)

    # edge points: smooth 3/8, 3/8, 1/8, 1/8; sharp 1/2, 1/2; semi-sharp s blends by s
    t = np.clip(es, 0.0, 1.0)
    opp = opposite_vertices(topo, slots)
    has_opp = (opp >= 0).all(axis=1) & (t < 1.0)
    w_end = np.where(has_opp, EDGE_WEIGHTS[0] + (0.5 - EDGE_WEIGHTS[0]) * t, 0.5)
    w_opp = np.where(has_opp, EDGE_WEIGHTS[1] * (1.0 - t), 0.0)
    opp_c = np.maximum(opp, 0)

    # vertex points by rule, blended where the rule of the child is smoother (Sdc Crease)
    ces = decrement_sharpness(es)
    cvs = decrement_sharpness(vs)
    a_s, a_c, a_k, p_rule = _vertex_coefficients(topo, es, vs, ces, cvs, valence)
    n_faces_at = topo.vertex_corner_count
    if np.any((a_s > 0) & (n_faces_at != valence)):
        raise RuntimeError("internal: smooth rule on a boundary or non-manifold vertex")
    val = np.maximum(valence, 1).astype(np.float64)
    b = _BETA_FUNCTIONS[beta](val)
    self_w = a_s * (1.0 - val * b) + a_c * CREASE_VERTEX_WEIGHTS[0] + a_k

    fix = None
    if stencil:
        # rows the stencil computes: purely smooth vertices, smooth edges with two faces
        clean_v = (a_s == 1.0) & (a_c == 0.0) & (a_k == 0.0)
        clean_e = has_opp & (t == 0.0)
        fix = np.concatenate([np.flatnonzero(~clean_v), n + np.flatnonzero(~clean_e)])
    S = None
    creased = a_c.any()

    def end_weights(own, e):
        # vertex-row weight of the edge end at ``own`` of edges ``e``
        w = a_s[own] * b[own]
        if creased:
            # the crease mask follows the parent's sharp edges where the parent is a crease, else the child's
            sharp = np.where(p_rule[own] == _CREASE, es[e] > 0, ces[e] > 0)
            w = w + a_c[own] * CREASE_VERTEX_WEIGHTS[1] * sharp
        return w

    if csr or fix is None:
        # rows: vertex v at vstart[v] (self, then its ends), edge e at n + 2E + 4e
        nnz = n + 6 * E
        ind = np.empty(nnz, dtype=np.int64)
        dat = np.empty(nnz)
        vstart = h.start[:-1] + np.arange(n, dtype=np.int64)
        ind[vstart] = np.arange(n, dtype=np.int64)
        dat[vstart] = self_w
        every = np.arange(E, dtype=np.int64)
        for own, other, pos in ((lo, hi, h.pos_lo), (hi, lo, h.pos_hi)):
            slot = pos + own + 1
            ind[slot] = other
            dat[slot] = end_weights(own, every)
        eb = ind[n + 2 * E:].reshape(E, 4)
        ed = dat[n + 2 * E:].reshape(E, 4)
        eb[:, 0], eb[:, 1], eb[:, 2], eb[:, 3] = lo, hi, opp_c[:, 0], opp_c[:, 1]
        ed[:, 0] = ed[:, 1] = w_end
        ed[:, 2] = ed[:, 3] = w_opp
        row_len = np.empty(n + E, dtype=np.int64)
        np.add(valence, 1, out=row_len[:n])
        row_len[n:] = 4
        S = _compressed(row_len, ind, dat, (n + E, n))

    st = None
    if stencil:
        if S is not None:
            fix_csr = S.take_rows(fix)
        else:   # the same rows laid out alone (no operator assembled)
            fix_csr = _fix_rows(h, lo, hi, opp_c, self_w, w_end, w_opp, end_weights, fix[fix < n],
                                fix[fix >= n] - n, n)
        st = _Stencil(n, E, lo, hi, opp_c, np.where(clean_v, 1.0 - val * b, 0.0),
                      np.where(clean_v, 8.0 * b, 0.0), fix, fix_csr)

    child = split_topology(topo, h, slots, lazy=lazy)
    # child sharpness: halves of a parent edge inherit s - 1; face-interior edges are smooth
    child_es = np.zeros(child.n_edges)
    if child_es.size == 2 * E + 3 * topo.n_faces:    # derived edges: the 2E halves come first
        if ces.any():
            child_es[:2 * E] = ces[h.edge_sorted]
    elif ces.any():
        cedges = child.edges
        is_half = cedges[:, 0] < n
        child_es[is_half] = ces[cedges[is_half, 1] - n]
    child_vs = np.zeros(n + E)
    child_vs[:n] = cvs
    # the point of an edge from a vertex to itself coincides with that vertex: pin it too
    child_vs[n + np.flatnonzero(lo == hi)] = INFINITE_SHARPNESS
    return S, child, child_es, child_vs, st


def _fix_rows(h, lo, hi, opp, self_w, w_end, w_opp, end_weights, vrows, erows, n):
    """Rows ``vrows`` (vertices) then ``n + erows`` (edges) of a level's CSR, as
    :func:`_refine_level` lays the whole operator out and ``take_rows`` takes them from it (the
    same entries, weights and order), without laying out the others: a vertex row is itself,
    then its edge ends in (vertex, edge) order; an edge row its two ends and two opposite
    vertices; zero weights dropped."""
    deg = h.valence[vrows]
    ends = ragged_arange(h.start[vrows], deg)        # (vertex, edge)-sorted end positions
    e = h.edge_sorted[ends]
    own = h.own_sorted[ends]
    row_of_end = np.repeat(np.arange(vrows.size, dtype=np.int64), deg)
    nv = vrows.size + ends.size
    ind = np.empty(nv + 4 * erows.size, dtype=np.int64)
    dat = np.empty(ind.size)
    first = np.cumsum(deg) - deg + np.arange(vrows.size, dtype=np.int64)
    ind[first] = vrows
    dat[first] = self_w[vrows]
    slot = np.arange(ends.size, dtype=np.int64) + row_of_end + 1
    ind[slot] = lo[e] + hi[e] - own                  # the other end
    dat[slot] = end_weights(own, e)
    eb, ed = ind[nv:].reshape(-1, 4), dat[nv:].reshape(-1, 4)
    eb[:, 0], eb[:, 1], eb[:, 2], eb[:, 3] = lo[erows], hi[erows], opp[erows, 0], opp[erows, 1]
    ed[:, 0] = ed[:, 1] = w_end[erows]
    ed[:, 2] = ed[:, 3] = w_opp[erows]
    row_len = np.concatenate([deg + 1, np.full(erows.size, 4, dtype=np.int64)])
    return _compressed(row_len, ind, dat, (vrows.size + erows.size, n))


class _Stencil(LevelStencil):
    """One Loop level applied from its structure, numpy only (``apply_columns``).

    Per value column ``x``, with ``y = x / 8`` (exact):

    - smooth edge point: ``3 (y[a] + y[b]) + y[c] + y[d]`` (ends a, b; opposite vertices c, d);
    - smooth vertex point: ``(1 - n beta) x + 8 beta S`` with ``S`` the sum of ``y`` over the
      vertex's neighbours, two ``bincount``s over the edges (of the gathered ends above).

    Rows on other rules (creases, corners, boundaries, blends, semi-sharp edges, non-manifold
    edges) are recomputed from the exact CSR rows (``fix``).
    """

    def __init__(self, n, E, lo, hi, opp, a, b8, fix_rows, fix):
        self.n, self.E = n, E
        self.shape = (n + E, n)
        self.lo = np.ascontiguousarray(lo)
        self.hi = np.ascontiguousarray(hi)
        self.c = np.ascontiguousarray(opp[:, 0])
        self.d = np.ascontiguousarray(opp[:, 1])
        self.a, self.b8 = a, b8
        self.fix_rows, self.fix = fix_rows, fix

    @property
    def nbytes(self):
        arrays = (self.lo, self.hi, self.c, self.d, self.a, self.b8, self.fix_rows)
        return sum(a.nbytes for a in arrays) + self.fix.nbytes

    @property
    def work_size(self):
        """float64 scratch values :meth:`apply_columns` needs (``work``)."""
        return 3 * self.E + self.n

    def apply_columns(self, XT, out=None, work=None):
        """(k, n) float64 -> (k, n + E) float64; ``out`` may be a strided view, ``work`` a
        reusable float64 scratch buffer of at least :attr:`work_size` values."""
        k = XT.shape[0]
        n, E = self.n, self.E
        out, work = self._buffers(XT, out, work)
        ya, yb, yc, y = work[:E], work[E:2 * E], work[2 * E:3 * E], work[3 * E:3 * E + n]
        for j in range(k):
            x = XT[j]
            np.multiply(x, 0.125, out=y)
            np.take(y, self.lo, out=ya, mode="clip")   # indices are valid: skip the checks
            np.take(y, self.hi, out=yb, mode="clip")
            ep = out[j, n:]
            np.add(ya, yb, out=ep)
            ep *= 3.0
            np.take(y, self.c, out=yc, mode="clip")
            ep += yc
            np.take(y, self.d, out=yc, mode="clip")
            ep += yc                                      # edge points
            s = np.bincount(self.lo, weights=yb, minlength=n)
            s += np.bincount(self.hi, weights=ya, minlength=n)
            s *= self.b8
            self._vertex_points(out[j, :n], x, s)                  # vertex points
        return self._fixed_rows(XT, out)


# -- limit --------------------------------------------------------------------------------------
def _limit_operator(topo, es, vs, beta, local=False, only=None):
    """Loop's limit masks of every vertex (all sharpness 0 or infinite): a CSR, or with ``local``
    the unassembled :class:`.sparse.Masks`; with ``only`` (n,) bool the rows of those vertices
    alone (the others empty)."""
    n = topo.n_verts
    rule = _rules(topo, es, vs)
    valence = topo.vertex_degree
    n_faces_at = np.bincount(topo.corners, minlength=n)
    smooth = (rule == _SMOOTH) & (n_faces_at > 0)
    crease = rule == _CREASE
    val = np.maximum(valence, 1).astype(np.float64)
    chi = limit_chi(_BETA_FUNCTIONS[beta](val), val)
    self_w = np.where(smooth, 1.0 - val * chi, np.where(crease, CREASE_LIMIT_WEIGHTS[0], 1.0))
    own = topo.edges.ravel()
    other = topo.edges[:, ::-1].ravel()
    is_sharp = np.repeat(es > 0, 2)
    edge_w = np.where(smooth[own], chi[own], 0.0) + np.where(crease[own] & is_sharp, CREASE_LIMIT_WEIGHTS[1], 0.0)
    rows_self = np.arange(n)
    if only is not None:
        rows_self = np.flatnonzero(only)
        keep = only[own]
        own, other, edge_w, self_w = own[keep], other[keep], edge_w[keep], self_w[rows_self]
    masks = Masks(np.concatenate([rows_self, own]), np.concatenate([rows_self, other]),
                  np.concatenate([self_w, edge_w]), (n, n))
    return masks if local else masks.csr()


def _exact_limit_operator(topo, es, vs, beta, boundary, manifold):
    """Limit masks, exact also where semi-sharp creases remain (:func:`.refine.exact_limit_operator`)."""
    return exact_limit_operator(topo, es, vs, boundary, manifold,
                                lambda t, e, v: _refine_level(t, e, v, beta, stencil=False)[:4],
                                lambda t, e, v: _limit_operator(t, e, v, beta), _sharpen_topological)
