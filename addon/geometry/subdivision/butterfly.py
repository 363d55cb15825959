"""Butterfly subdivision of triangle meshes (interpolating), as a cached sparse refinement operator.

Each level splits every triangle into four like :mod:`.loop` (same vertex and face order: the
input vertices, one point per edge of :attr:`Topology.edges`; faces ``4f + k``), but the input
vertices are kept exactly (their rows of ``S`` are the identity) and only the edge points are
computed:

- ``rules="CLASSIC"``: the 8-point stencil of Dyn, Gregory and Levin 1990 everywhere,
  ``1/2 (a + b) + 2w (c + d) - w (four wing vertices)`` with tension ``w`` (1/16 by default);
  a boundary edge uses the 4-point curve rule ``9/16 (a + b) - 1/16 (a' + b')``; a wing missing
  behind a boundary edge is replaced by the vertex of the same triangle opposite that edge. This
  is exactly what MeshLab's (vcg ``MidPointButterfly``) Butterfly filter computes.
- ``rules="MODIFIED"`` (default): Zorin, Schröder and Sweldens 1996 at extraordinary interior
  vertices (valence != 6): the edge from such a vertex ``v`` of valence ``k`` gets
  ``3/4 v + sum_j s_j e_j`` over its ring ``e_0`` (the other end), ``e_1``, ... in order, with the
  weights of :func:`zorin_weights`. At boundaries, Zorin's rules (PhD thesis, Caltech 1997;
  SIGGRAPH 2000 course notes "Subdivision for Modeling and Animation", ch. 4): boundary edges
  take the 4-point rule, so the boundary curve is the 4-point curve of the boundary polygon
  whatever the interior; an interior edge at a boundary vertex with ``k != 3`` triangles takes
  the rule of :func:`crease_weights` on that vertex and its ring ``e_0 .. e_k``; one from a
  regular boundary vertex (3 triangles) to a regular interior vertex, the stencil of
  :func:`regular_crease_weights`. An edge with two one-ring ends (extraordinary interior,
  irregular boundary, or two regular boundary vertices) averages their rules. The subdivision
  matrix at a boundary vertex then has eigenvalues ``1, 1/2, 1/2, 1/4, ...`` for every ``k >= 2``
  (the C1 structure; tested up to k = 12, checked to 32). The special rules are fixed (designed
  for ``w = 1/16``); ``tension`` changes the regular 8-point stencil only.

There is no closed-form limit; :func:`level_change` is the error figure: how far the next level
moves the new points away from the current piecewise-linear surface.

Example
-------
>>> import numpy as np
>>> V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
>>> V1, off, cor, parent = butterfly(V, np.array([0, 3]), np.arange(3))
>>> bool((V1[:3] == V).all()), off.size - 1
(True, 4)
"""

from __future__ import annotations

import numpy as np

from .triangles import (_compressed, _corner_slots, _Halves, opposite_vertices, split_topology,
                        triangle_topology)
from .. import native
from .refine import LevelStencil, Refinement, check_scheme_args, refine_positions, scheme_refinement
from .sparse import CSR, OperatorChain
from ..mesh.bounds import bounding_box_diagonal, largest_row_norm

__all__ = ["butterfly", "butterfly_refinement", "level_change", "level_change_estimate","butterfly_weights",
           "boundary_weights", "zorin_weights", "crease_weights", "crease_vertex_weight",
           "regular_crease_weights", "RULES"]

RULES = ("MODIFIED", "CLASSIC")


# -- scheme weights (small pure functions) ----------------------------------------------------
def butterfly_weights(tension=1.0 / 16.0):
    """8-point stencil (Dyn, Gregory, Levin 1990): ``(each end, each opposite vertex, each wing)
    = (1/2, 2w, -w)``; w = 1/16 gives (1/2, 1/8, -1/16). The weights sum to one for any w."""
    w = float(tension)
    return 0.5, 2.0 * w, -w


def boundary_weights():
    """4-point curve rule along a boundary (Dyn, Levin, Gregory 1987): ``(each end, each next
    boundary vertex) = (9/16, -1/16)``."""
    return 9.0 / 16.0, -1.0 / 16.0


def zorin_weights(k, j):
    """Ring weight ``s_j`` of the edge point next to an extraordinary vertex of valence ``k``
    (Zorin, Schröder, Sweldens 1996), ring vertex ``j`` counted from the edge's other end; the
    vertex itself takes 3/4 and ``sum_j s_j = 1/4``:
    k = 3: (5/12, -1/12, -1/12); k = 4: (3/8, 0, -1/8, 0);
    k >= 5: ``(1/4 + cos(2 pi j/k) + 1/2 cos(4 pi j/k)) / k``."""
    k = np.asarray(k, dtype=np.float64)
    j = np.asarray(j, dtype=np.float64)
    general = (0.25 + np.cos(2 * np.pi * j / k) + 0.5 * np.cos(4 * np.pi * j / k)) / np.maximum(k, 1.0)
    k3 = np.where(j == 0, 5.0 / 12.0, -1.0 / 12.0)
    k4 = np.select([j == 0, j == 2], [3.0 / 8.0, -1.0 / 8.0], 0.0)
    return np.where(k == 3, k3, np.where(k == 4, k4, general))


def crease_weights(k, i, j):
    """Ring weight ``c_j`` of the point on the interior edge ``(v, e_i)`` at a boundary vertex
    ``v`` with ``k`` triangles whose ring ``e_0 .. e_k`` runs from one boundary neighbour to
    the other, with ``theta = pi / k``:
    ``c_j = (sin(i theta) sin(j theta) + 1/2 sin(2 i theta) sin(2 j theta)) / k`` for
    ``0 < j < k``, ``c_0 = 1/4 cos(i theta) - sin(2 theta) sin(2 i theta) / (4 k (cos theta -
    cos 2 theta))`` and ``c_k = -c_0``; the vertex takes :func:`crease_vertex_weight`.

    Source: Zorin's modified Butterfly rules for edges at boundary/crease vertices (D. Zorin,
    "Stationary subdivision and multiresolution surface representations", PhD thesis, Caltech
    1997; Zorin and Schröder, SIGGRAPH 2000 course notes "Subdivision for Modeling and
    Animation", ch. 4). Those texts were not at hand: the formula is transcribed from the one
    implementation found, naspert/MESH ``lib3d/src/subdiv_methods.c`` (rev. 1.7 of 2002-02-13
    and later 2002 revisions, ``compute_midpoint_butterfly_crease``, "extr. crease"; dropped
    from its ``subdiv_butterfly.c`` by 2003), which has ``theta = pi / (k - 1)`` (also in the
    vertex weight and ``c_0``; ``c_j`` divides by ``k``) and ``c_k = c_0``. Both slips break
    affine invariance and
    linear precision, which the form above has exactly for every ``k`` and ``i`` (the vertex
    weight then makes ``sum = 1`` identically, ``c_k = -c_0`` is the mirror image ``i -> k - i``
    of ``c_0``); with it the subdivision matrix at such a vertex has the eigenvalues
    ``1, 1/2, 1/2, 1/4`` and the half-disk characteristic map (``test_boundary_eigenvalues``),
    with MESH's literal form it does not."""
    k = np.asarray(k, dtype=np.float64)
    i = np.asarray(i, dtype=np.float64)
    j = np.asarray(j, dtype=np.float64)
    kk = np.maximum(k, 2.0)
    th = np.pi / kk
    inner = (np.sin(i * th) * np.sin(j * th) + 0.5 * np.sin(2 * i * th) * np.sin(2 * j * th)) / kk
    # cos(theta) - cos(2 theta) = 2 sin(3 theta / 2) sin(theta / 2), without the cancellation
    end = 0.25 * np.cos(i * th) - np.sin(2 * th) * np.sin(2 * i * th) / (
        8 * kk * np.sin(1.5 * th) * np.sin(0.5 * th))
    return np.where(j == 0, end, np.where(j == k, -end, inner))


def crease_vertex_weight(k, i):
    """Weight of the boundary vertex itself in :func:`crease_weights`:
    ``1 - sin(theta) sin(i theta) / (k (1 - cos theta))``, ``theta = pi / k``."""
    k = np.maximum(np.asarray(k, dtype=np.float64), 2.0)
    th = np.pi / k
    # 1 - cos(theta) = 2 sin(theta / 2)^2, without the cancellation
    return 1.0 - np.sin(th) * np.sin(np.asarray(i, dtype=np.float64) * th) / (
        2 * k * np.sin(0.5 * th) ** 2)


def regular_crease_weights():
    """The interior edge ``(b, a)`` from a regular boundary vertex ``b`` (3 triangles) to a
    regular interior vertex ``a`` (valence 6), same sources as :func:`crease_weights`
    (naspert/MESH ``subdiv_methods.c``, "reg. int-crease" case, taken as written; its ring
    orientation fixed by linear precision, which only this one of the two mirror choices has):
    ``(b, a, near opposite, far opposite, wing at a near, wing at a far, wing at b far) =
    (3/8, 5/8, 1/16, 3/16, -1/16, -1/8, -1/16)``; the near triangle ``(b, a, c)`` is the one
    whose side ``b c`` is a boundary edge (its wing at ``b`` does not exist). It reproduces
    quadratics on a regular half-plane (``test_regular_crease_quadratic_precision``)."""
    return 3 / 8, 5 / 8, 1 / 16, 3 / 16, -1 / 16, -1 / 8, -1 / 16


# -- public API -------------------------------------------------------------------------------
def butterfly(V, offsets, corners, levels=1, tension=1.0 / 16.0, rules="MODIFIED", triangulate=False):
    """Butterfly-subdivide a triangle mesh (the input vertices stay exactly where they are).

    Parameters
    ----------
    V, offsets, corners
        The mesh (:mod:`addon.geometry`); ``V`` (n, k) float: positions or any float attribute.
        A manifold, consistently oriented triangle mesh (boundaries allowed).
    levels : int
    tension : float
        ``w`` of the 8-point stencil (1/16: the classic scheme; 0: linear, midpoints).
    rules : {"MODIFIED", "CLASSIC"}
        Zorin's rules at extraordinary and boundary vertices, or the 8-point stencil everywhere.
    triangulate : bool
        Fan-triangulate polygons first (off: non-triangles raise ``ValueError``).

    Returns
    -------
    (V', offsets', corners', face_parent)
        As :func:`.refine.refine_positions`.
    """
    return refine_positions(butterfly_refinement, V, offsets, corners, levels, tension, rules, triangulate)


def butterfly_refinement(n_verts, offsets, corners, levels=1, tension=1.0 / 16.0, rules="MODIFIED",
                         triangulate=False, cache=True, what="the mesh"):
    """Topology step of Butterfly subdivision: refined triangles and per-level operators (cached).

    Parameters are those of :func:`butterfly` (``n_verts`` instead of positions); ``ref.extra``
    holds the last level's ``topology``, ``tension`` and ``rules``. ``what`` names the
    topology in the error raised on a non-manifold one (e.g. "the surface").

    A UV map is refined on its own corner topology, which is pinched where islands touch at a
    point: pass it through :func:`.refine.corner_topology` with ``split_fans=True`` first.
    """
    offsets, corners, levels = check_scheme_args(offsets, corners, levels, rules=(rules, RULES))
    tension = float(tension)
    if not np.isfinite(tension):
        raise ValueError("tension must be a finite number")

    def build():
        return _build(int(n_verts), offsets, corners, levels, tension, rules, bool(triangulate), what)

    return scheme_refinement(build, cache, "butterfly", int(n_verts), offsets, corners, levels, tension, rules,
                             bool(triangulate))


def level_change(V_refined, ref, diagonal=None):
    """Largest displacement of the next level's new points from the current surface: refine the
    level-k mesh ``V_refined`` once more and measure every edge point against its edge's midpoint
    (its position on the level-k piecewise-linear surface), relative to the bounding-box
    diagonal (of ``V_refined`` unless ``diagonal`` is given). The input vertices never move, so
    this is the change from level k to k + 1; it falls about 4x per level on smooth regions.

    Parameters
    ----------
    V_refined : (n', 3) float
        ``ref.apply(V)``.
    ref : Refinement from :func:`butterfly_refinement`.
    """
    V_refined = np.asarray(V_refined, dtype=np.float64)
    topo = ref.extra["topology"]
    moved = _level(topo, ref.extra["tension"], ref.extra["rules"], stencil=False, edge_points_of=V_refined)
    mid = 0.5 * (V_refined[topo.edges[:, 0]] + V_refined[topo.edges[:, 1]])
    if diagonal is None:
        diagonal = bounding_box_diagonal(V_refined)
    d = largest_row_norm(moved - mid)
    return float(d / diagonal) if diagonal > 0 else float(d)


def level_change_estimate(V_refined, ref, diagonal=None):
    """:func:`level_change` (what the next level would move) estimated from the levels already
    refined, without building the next level: nearly free (two gathers per level looked at).

    Butterfly interpolates, so the level-j vertices are the first rows of ``V_refined`` and
    the move ``d_j`` of level j's new points off their edges' midpoints is read off the
    result, the edges' ends being the columns of the level's stencil. The next level's move is
    ``d_k / rate``: the rate is the one the last two levels show (``d_{k-1} / d_k``) held to
    ``[2, 4]``, 2 at level 1. The largest moves sit at extraordinary vertices, where the
    scheme's subdominant eigenvalue 1/2 makes them halve per level; on regular regions they
    fall 4x. Measured, the true ratio ``d_k / d_{k+1}`` runs 1.4-3.7 (tests/subdivision:
    spheres, tori, open meshes, irregular fans; the estimate is held within 2x of
    :func:`level_change` there). Where the last level moved nothing (a flat mesh, or a
    symmetric one whose first edge points all land on their midpoints) the exact
    :func:`level_change` is computed instead, so 0 is reported only when it is 0."""
    X = np.asarray(V_refined, dtype=np.float64)
    stencils = ref.stencils or []
    if diagonal is None:
        diagonal = bounding_box_diagonal(X)
    if native.available() and X.ndim == 2:   # the same numbers without the temporaries
        last = stencils[-2:]
        found = [native.midpoint_moves(X, st.n, st.cols[0], st.cols[1], st is last[-1]) for st in last]
        moves = [move for move, _ in found]
        top = found[-1][1] if found else float(np.abs(X).max(initial=0.0))
    else:
        moves = [largest_row_norm(X[st.n:st.n + st.E] - 0.5 * (X[st.cols[0]] + X[st.cols[1]]))
                 for st in stencils[-2:]]
        top = float(np.abs(X).max(initial=0.0))
    scale = max(float(diagonal), top)
    if not moves or moves[-1] <= 1e-12 * scale:
        return level_change(X, ref, diagonal)
    rate = 2.0 if len(moves) < 2 else min(max(moves[0] / moves[1], 2.0), 4.0)
    d = moves[-1] / rate
    return float(d / diagonal) if diagonal > 0 else float(d)


# -- construction -----------------------------------------------------------------------------
def _check_manifold(topo, tri_parent, what):
    """ValueError naming what is wrong with ``topo`` and where (first few vertex or face indices,
    counted as :func:`.invariants.invariants` counts them), unless it is a manifold,
    consistently oriented triangle mesh without repeated vertices."""
    t = topo.corners.reshape(-1, 3)
    rep = np.flatnonzero((t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 2] == t[:, 0]))
    if tri_parent is not None:
        rep = np.unique(tri_parent[rep])
    problems = [(np.flatnonzero(topo.edge_face_count > 2), "edges with more than two faces", "vertex pairs"),
                (np.flatnonzero(~topo.edge_is_consistent), "edges whose two faces disagree in orientation",
                 "vertex pairs"),
                (np.flatnonzero(topo.nonmanifold_vertex_mask), "non-manifold vertices (where sheets of "
                 "faces meet at a point or an edge)", "vertices"),
                (rep, "faces repeating a vertex", "faces")]
    found = []
    for idx, text, unit in problems:
        if idx.size:
            first = ([f"{u}-{v}" for u, v in topo.edges[idx[:3]]] if unit == "vertex pairs"
                     else [str(i) for i in idx[:5]])
            found.append(f"{idx.size} {text} (first {unit}: {', '.join(first)})")
    if found:
        raise ValueError(f"Butterfly subdivision needs a manifold, consistently oriented triangle mesh, "
                         f"but {what} has {'; '.join(found)}: split or delete them, or use Loop, "
                         "which handles them")


def _build(n, offsets, corners, levels, tension, rules, triangulate, what="the mesh"):
    topo, tri_parent = triangle_topology(n, offsets, corners, triangulate, who="Butterfly subdivision")
    _check_manifold(topo, tri_parent, what)
    face_parent = tri_parent if tri_parent is not None else np.arange(topo.n_faces, dtype=np.int64)
    # the last level's child edges are derived on demand unless a closed two-face fan (whose
    # split repeats edges) is present
    pillow = (topo.vertex_degree == 2) & (np.bincount(topo.corners, minlength=n) == 2)
    ops, stencils = [], []
    for level in range(levels):
        S, topo, st = _level(topo, tension, rules, child=True,
                             lazy=level == levels - 1 and not pillow.any())
        ops.append(S)
        stencils.append(st)
        face_parent = np.repeat(face_parent, 4)
    return Refinement(n, topo.offsets, topo.corners, face_parent, OperatorChain(ops),
                      extra={"topology": topo, "tension": tension, "rules": rules},
                      stencils=stencils)


def _boundary_next(topo, be):
    """(n,) the other boundary neighbour across each vertex, per boundary edge end:
    returns ``nxt`` of shape (E, 2): for edge e = (a, b), the boundary neighbour of a other than b
    (column 0) and of b other than a (column 1); -1 unless that vertex has exactly two boundary
    edges."""
    n = topo.n_verts
    edges = topo.edges
    ids = np.flatnonzero(be)
    ends = edges[ids].ravel()
    cnt = np.bincount(ends, minlength=n)
    # for a vertex with exactly two boundary edges, xor of the two neighbours recovers the other
    nb_xor = np.zeros(n, dtype=np.int64)
    np.bitwise_xor.at(nb_xor, ends, edges[ids][:, ::-1].ravel())
    nxt = np.full((len(edges), 2), -1, dtype=np.int64)
    a, b = edges[ids, 0], edges[ids, 1]
    nxt[ids, 0] = np.where(cnt[a] == 2, nb_xor[a] ^ b, -1)
    nxt[ids, 1] = np.where(cnt[b] == 2, nb_xor[b] ^ a, -1)
    return nxt


def _level(topo, tension, rules, child=False, lazy=False, stencil=True, edge_points_of=None):
    """One Butterfly level: (operator, child topology or None, stencil or None); with
    ``edge_points_of`` (n, k) values, only the (E, k) edge points of those values (no operator,
    stencil or child topology is built).

    Rows are laid out without a sort: the identity for the input vertices and a fixed block of
    at most 14 entries per edge (two ends, then per side the opposite vertex and two wings),
    zeros dropped; the one-ring rows (Zorin's k-point rule, the boundary rule of
    :func:`crease_weights`), of variable length, are merged in afterwards. The regular
    8-point rows (all four wings present) also give the numpy fast path (:class:`_Stencil`).
    """
    n, E = topo.n_verts, topo.n_edges
    edges = topo.edges
    efc = topo.edge_face_count
    w_end, w_opp, w_wing = butterfly_weights(tension)
    a, b = edges[:, 0], edges[:, 1]
    zero = np.zeros(E)
    cols = [a, b] + [a] * 6   # ends, then per side: opposite vertex, wing at q, wing at p
    vals = [zero] * 8
    cor = topo.corners

    boundary_v = np.zeros(n, dtype=bool)
    boundary_v[edges[efc == 1].ravel()] = True
    modified = rules == "MODIFIED"
    interior = efc == 2
    if modified:
        # Zorin's rules: an interior vertex of valence != 6 and a boundary vertex with other
        # than 3 triangles take their one-ring rule (averaged over such ends); an edge between
        # two regular boundary vertices too (no regular stencil fits); a regular boundary end
        # facing a regular interior one, the regular crease stencil
        n_tri = np.bincount(cor, minlength=n)
        extraordinary = ~boundary_v & (topo.vertex_degree != 6)
        crease_v = boundary_v & (n_tri != 3)
        reg_b = boundary_v & (n_tri == 3)
        special = extraordinary | crease_v
        ring_ends = interior[:, None] & (special[edges] | (reg_b[a] & reg_b[b])[:, None])
        one_ring = ring_ends.any(axis=1)
        reg_crease = interior & ~one_ring & (reg_b[a] | reg_b[b])
    else:
        one_ring = reg_crease = np.zeros(E, dtype=bool)
    eight = interior & ~one_ring & ~reg_crease

    # boundary edges: the 4-point rule (midpoint where a boundary vertex is non-manifold)
    be = efc == 1
    nxt = _boundary_next(topo, be)
    ok = be & (nxt >= 0).all(axis=1)
    bw_end, bw_next = boundary_weights()
    end_w = np.where(eight, w_end, np.where(ok, bw_end, np.where(be, 0.5, 0.0)))
    vals[0] = vals[1] = end_w
    # the corner whose outgoing side lies on the edge, lo->hi (slot 0) and hi->lo (slot 1)
    nxt_c, prv_c, ce = topo.corner_next, topo.corner_prev, topo.corner_edge
    slots = _corner_slots(topo)
    side_corner = np.zeros(2 * E, dtype=np.int64)
    side_corner[slots[0].ravel()] = np.arange(cor.size)
    side_corner = side_corner.reshape(E, 2)
    opp = opposite_vertices(topo, slots)
    all_wings = np.ones(E, dtype=bool)
    has = {}
    for slot in (0, 1):
        sc = side_corner[:, slot]
        p, q, r = cor[sc], cor[nxt_c[sc]], cor[prv_c[sc]]
        base = 2 + 3 * slot
        cols[base], vals[base] = r, np.where(eight, w_opp, 0.0)
        # wings behind the sides q -> r (g = 0, at q) and r -> p (g = 1, at p) of the
        # triangle (p, q, r); a missing one is MeshLab's substitute, the triangle's own vertex
        for g, (c_wing, u, v, own) in enumerate(((nxt_c[sc], q, r, p), (prv_c[sc], r, p, q))):
            wing = opp[ce[c_wing], (v > u).astype(np.int64)]
            has[slot, g] = wing >= 0
            all_wings &= has[slot, g]
            cols[base + 1 + g] = np.where(has[slot, g], wing, own)
            vals[base + 1 + g] = np.where(eight, w_wing, 0.0)
    if reg_crease.any():
        # slot 0 runs lo -> hi, so the boundary end b is q there when it is the hi end
        wb, wa, w_near, w_far, wa_near, wa_far, wb_far = regular_crease_weights()
        b_hi = reg_b[b]
        vals[0] = np.where(reg_crease, np.where(b_hi, wa, wb), vals[0])
        vals[1] = np.where(reg_crease, np.where(b_hi, wb, wa), vals[1])
        g_b = {0: np.where(b_hi, 0, 1), 1: np.where(b_hi, 1, 0)}      # the wing at b per slot
        near0 = ~np.where(g_b[0] == 0, has[0, 0], has[0, 1])         # slot 0 is the near side
        for slot in (0, 1):
            near = near0 if slot == 0 else ~near0
            base = 2 + 3 * slot
            vals[base] = np.where(reg_crease, np.where(near, w_near, w_far), vals[base])
            for g in (0, 1):
                at_b = g_b[slot] == g
                w = np.where(at_b, np.where(near, 0.0, wb_far), np.where(near, wa_near, wa_far))
                vals[base + 1 + g] = np.where(reg_crease, w, vals[base + 1 + g])
    if stencil:   # the regular rows' columns, before the boundary rows take over 2 and 3
        st_cols = [np.ascontiguousarray(cols[k]) for k in (0, 1, 2, 5, 3, 4, 6, 7)]
        clean = eight & all_wings
    # boundary rows reuse columns 2 and 3 (their interior weights are zero)
    for k in (0, 1):
        cols[2 + k] = np.where(ok, nxt[:, k], cols[2 + k])
        vals[2 + k] = np.where(ok, bw_next, vals[2 + k])
    active = [k for k in range(8) if np.any(vals[k])]
    h = _Halves(topo) if one_ring.any() else None
    Z = _one_ring_rows(topo, ring_ends, boundary_v, n_tri, h, slots, (n + E, n)) if h is not None else None
    if edge_points_of is not None:   # the edge points alone, column by column (nothing assembled)
        X = np.asarray(edge_points_of, dtype=np.float64)
        moved = np.empty((E, X.shape[1]))
        for j in range(X.shape[1]):
            x = np.ascontiguousarray(X[:, j])
            column = np.zeros(E)
            for k in active:
                column += vals[k] * x[cols[k]]
            moved[:, j] = column
        if Z is not None:
            moved += (Z @ X)[n:]
        return moved
    # lay out only the columns with a weight somewhere, in their order: the rows, once their
    # zeros are dropped, are the same
    width = len(active)
    ind = np.empty(n + width * E, dtype=np.int64)
    dat = np.empty(n + width * E)
    ind[:n] = np.arange(n)
    dat[:n] = 1.0
    eb, ed = ind[n:].reshape(E, width), dat[n:].reshape(E, width)
    for i, k in enumerate(active):
        eb[:, i] = cols[k]
        ed[:, i] = vals[k]
    row_len = np.concatenate([np.ones(n, dtype=np.int64), np.full(E, width, dtype=np.int64)])
    S = _compressed(row_len, ind, dat, (n + E, n))
    if Z is not None:
        S = _merge_rows(S, Z)
    st = None
    if stencil:
        fix = n + np.flatnonzero(~clean)
        st = _Stencil(n, E, st_cols, (w_end, w_opp, w_wing), fix, S.take_rows(fix))
    child_topo = split_topology(topo, h, slots, lazy=lazy) if child else None
    return S, child_topo, st


class _Stencil(LevelStencil):
    """One Butterfly level applied from its structure, numpy only (``apply_columns``): the
    input vertices are copied (bit for bit), a regular edge point is
    ``1/2 (a + b) + 2w (c + d) - w (four wings)`` from eight gathers; the other edge rows
    (boundaries, Zorin's interior and boundary rules) come from the exact CSR rows (``fix``)."""

    def __init__(self, n, E, cols, weights, fix_rows, fix):
        self.n, self.E = n, E
        self.shape = (n + E, n)
        self.cols = cols            # a, b, c, d, then the four wings
        self.w_end, self.w_opp, self.w_wing = weights
        self.fix_rows, self.fix = fix_rows, fix

    @property
    def nbytes(self):
        return sum(c.nbytes for c in self.cols) + self.fix_rows.nbytes + self.fix.nbytes

    @property
    def work_size(self):
        return 2 * self.E

    def apply_columns(self, XT, out=None, work=None):
        """(k, n) float64 -> (k, n + E) float64 (``out`` may be a strided view)."""
        k = XT.shape[0]
        n, E = self.n, self.E
        out, work = self._buffers(XT, out, work)
        g, acc = work[:E], work[E:2 * E]
        a, b, c, d, w0, w1, w2, w3 = self.cols
        for j in range(k):
            x = XT[j]
            out[j, :n] = x
            ep = out[j, n:]                             # may be strided: only ufuncs write it
            np.take(x, a, out=acc, mode="clip")         # indices are valid: skip the checks
            np.take(x, b, out=g, mode="clip")
            np.add(acc, g, out=ep)
            ep *= self.w_end
            np.take(x, c, out=acc, mode="clip")
            np.take(x, d, out=g, mode="clip")
            acc += g
            acc *= self.w_opp
            ep += acc
            np.take(x, w0, out=acc, mode="clip")
            for w in (w1, w2, w3):
                np.take(x, w, out=g, mode="clip")
                acc += g
            acc *= self.w_wing
            ep += acc
        return self._fixed_rows(XT, out)





def _one_ring_rows(topo, ring_ends, boundary_v, n_tri, h, slots, shape):
    """The one-ring rows of :func:`_add_one_ring` as a CSR of ``shape`` (the others empty)."""
    rows_z, cols_z, vals_z = [], [], []

    def add(r, c, w):
        rows_z.append(np.asarray(r, dtype=np.int64))
        cols_z.append(np.asarray(c, dtype=np.int64))
        vals_z.append(np.broadcast_to(np.asarray(w, dtype=np.float64), np.shape(r)))

    _add_one_ring(topo, ring_ends, boundary_v, n_tri, add, h, slots)
    return CSR.from_coo(np.concatenate(rows_z), np.concatenate(cols_z), np.concatenate(vals_z), shape)


def _merge_rows(A, B):
    """``A + B`` for operators of one shape, entries of A first in every row (no sort)."""
    indptr = A.indptr + B.indptr
    indices = np.empty(A.nnz + B.nnz, dtype=np.int64)
    data = np.empty(A.nnz + B.nnz)
    pa = np.arange(A.nnz) + np.repeat(B.indptr[:-1], np.diff(A.indptr))
    pb = np.arange(B.nnz) + np.repeat(A.indptr[1:], np.diff(B.indptr))
    indices[pa], data[pa] = A.indices, A.data
    indices[pb], data[pb] = B.indices, B.data
    return CSR(indptr, indices, data, A.shape)


def _add_one_ring(topo, ring_ends, boundary_v, n_tri, add, h=None, slots=None):
    """Edge rows by the one-ring rules of the ends marked in ``ring_ends`` (E, 2): Zorin's
    k-point rule at an interior end, :func:`crease_weights` at a boundary end; an edge with two
    such ends averages them."""
    n = topo.n_verts
    edges = topo.edges
    E = len(edges)
    h = h if h is not None else _Halves(topo)
    # rotation around a vertex: in the triangle (v, x, y) the ring neighbour after x is y;
    # the raw end id of slot 2e + (v is e's hi end) is e + E (v is e's hi end)
    slot_out, slot_in, _ = slots if slots is not None else _corner_slots(topo)
    from_half = ((slot_out >> 1) + E * (slot_out & 1)).ravel()   # side v -> x, at v
    to_half = ((slot_in >> 1) + E * (slot_in & 1)).ravel()       # side y -> v, at v
    succ = np.full(2 * E, -1, dtype=np.int64)
    succ[from_half] = to_half
    e_rows, start, scale = [], [], []
    per_edge = ring_ends.sum(axis=1)
    for col in (0, 1):
        e = np.flatnonzero(ring_ends[:, col])
        e_rows.append(e)
        start.append(h.raw(edges[e, col], e))
        scale.append(1.0 / per_edge[e])
    e_rows, start, scale = np.concatenate(e_rows), np.concatenate(start), np.concatenate(scale)
    row = n + e_rows
    v = h.own[start]
    on_b = boundary_v[v]

    # interior ends: 3/4 on the vertex, s_j on the ring from the edge's other end on
    iz = ~on_b
    if iz.any():
        rz, vz, cur, sz = row[iz], v[iz], start[iz], scale[iz]
        k = topo.vertex_degree[vz]
        add(rz, vz, 0.75 * sz)
        for j in range(int(k.max())):
            act = k > j
            add(rz[act], h.other[cur[act]], sz[act] * zorin_weights(k[act], j))
            cur[act] = succ[cur[act]]

    # boundary ends: the ring e_0 .. e_k from the boundary neighbour whose side v -> e_0 is
    # in a triangle; i = the position of the edge's other end in it
    if on_b.any():
        rb, vb, sb, half = row[on_b], v[on_b], scale[on_b], start[on_b]
        bnd = (topo.edge_face_count == 1)[topo.corner_edge]           # corner's outgoing side
        first = np.full(n, -1, dtype=np.int64)
        first[topo.corners[bnd]] = from_half[bnd]
        verts = np.flatnonzero(boundary_v & (first >= 0))
        pos = np.full(2 * E, -1, dtype=np.int64)
        cur = first[verts]
        kv = n_tri[verts]
        for j in range(int(kv.max()) + 1 if kv.size else 0):
            act = kv >= j
            pos[cur[act]] = j
            if j < kv.max():
                nxt = act & (kv > j)
                cur[nxt] = succ[cur[nxt]]
        k = n_tri[vb]
        i = pos[half]
        add(rb, vb, sb * crease_vertex_weight(k, i))
        cur = first[vb]
        for j in range(int(k.max()) + 1):
            act = k >= j
            add(rb[act], h.other[cur[act]], sb[act] * crease_weights(k[act], i[act], j))
            more = act & (k > j)
            cur[more] = succ[cur[more]]

