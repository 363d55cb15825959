"""Crease sharpness shared by the subdivision schemes (OpenSubdiv's Sdc conventions).

Sharpness 10 is infinitely sharp; Blender's crease c in [0, 1] maps to ``10 c^2``; a semi-sharp
edge loses 1 per level (uniform creasing). The topological tags (boundaries, non-manifold
elements, repeated vertices) and the per-vertex rule are the same for Catmull-Clark and Loop.
"""

from __future__ import annotations

import numpy as np

from .. import native

__all__ = ["INFINITE_SHARPNESS", "crease_to_sharpness", "decrement_sharpness",
           "sharpen_topological", "repeated_vertices", "vertex_rules"]

INFINITE_SHARPNESS = 10.0  # Sdc::Crease::SHARPNESS_INFINITE
_SMOOTH, _CREASE, _CORNER = 0, 1, 2


def crease_to_sharpness(crease):
    """OpenSubdiv sharpness of Blender crease values: ``10 * c**2`` (Blender's
    ``subdiv::crease_to_sharpness``, ``BKE_subdiv_crease_to_sharpness_f``); c clamped to [0, 1]."""
    c = np.clip(np.asarray(crease, dtype=np.float64), 0.0, 1.0)
    return 10.0 * c * c


def decrement_sharpness(s):
    """Sharpness of a child edge/vertex under uniform creasing: ``s - 1`` clamped at 0, 10 stays 10."""
    s = np.asarray(s, dtype=np.float64)
    return np.where(s >= INFINITE_SHARPNESS, INFINITE_SHARPNESS, np.maximum(s - 1.0, 0.0))


def sharpen_topological(topo, es, vs, boundary):
    """Boundary, corner and non-manifold sharpening (OpenSubdiv's tags, done on every level of
    a non-manifold mesh since splitting a face that repeats a vertex makes new fins).

    Returns new ``(edge_sharpness, vertex_sharpness)`` arrays; the inputs are not changed.
    """
    es = np.array(es, dtype=np.float64)
    vs = np.array(vs, dtype=np.float64)
    n = topo.n_verts
    efc = topo.edge_face_count
    nonman_e = (efc > 2) | (efc == 0) | ~topo.edge_is_consistent
    es[(efc < 2) | nonman_e] = INFINITE_SHARPNESS
    n_faces_at = np.bincount(topo.corners, minlength=n)
    valence = topo.vertex_degree
    if boundary == "PRESERVE_CORNERS":
        vs[(n_faces_at == 1) & (valence == 2)] = INFINITE_SHARPNESS
    nonman_v = topo.nonmanifold_vertex_mask.copy()
    nonman_v[topo.edges[nonman_e].ravel()] = True
    n_nonman_edges = np.bincount(topo.edges[nonman_e].ravel(), minlength=n)
    n_boundary_edges = np.bincount(topo.edges[efc == 1].ravel(), minlength=n)
    # a non-manifold vertex stays smooth only inside a non-manifold crease: two opposing
    # non-manifold edges, no boundary, more faces than edges (one more per extra fin)
    nm_crease = (n_nonman_edges == 2) & (n_boundary_edges == 0) & (n_faces_at > valence)
    vs[nonman_v & ~nm_crease] = INFINITE_SHARPNESS
    vs[repeated_vertices(topo)] = INFINITE_SHARPNESS
    vs[n_faces_at == 0] = INFINITE_SHARPNESS  # loose vertices are kept where they are
    return es, vs


def repeated_vertices(topo):
    """Vertices that occur more than once in one face (pinned, as Blender does); cached."""
    cached = topo.__dict__.get("_cc_repeated")
    if cached is not None:
        return cached
    sizes = topo.face_sizes
    if sizes.size and sizes.min() == sizes.max() and sizes[0] <= 4:
        # faces of one small size: compare the corners pairwise instead of sorting
        k = int(sizes[0])
        fc = topo.corners.reshape(-1, k)
        hit = np.zeros(fc.shape[0], dtype=bool)
        for i in range(k):
            for j in range(i + 1, k):
                hit |= fc[:, i] == fc[:, j]
        if not hit.any():
            out = np.zeros(0, dtype=np.int64)
            topo.__dict__["_cc_repeated"] = out
            return out
    keys = np.sort(topo.corner_face * max(topo.n_verts, 1) + topo.corners)
    out = keys[1:][keys[1:] == keys[:-1]] % max(topo.n_verts, 1)
    topo.__dict__["_cc_repeated"] = out
    return out


def vertex_rules(topo, es, vs):
    """Per-vertex rule: corner (sharp vertex or more than two sharp edges), crease (two), smooth."""
    sharp_count = np.bincount(topo.edges[es > 0].ravel(), minlength=topo.n_verts)
    return np.where((vs > 0) | (sharp_count > 2), _CORNER,
                    np.where(sharp_count == 2, _CREASE, _SMOOTH))


def _vertex_fans_by_walking(topo):
    """Fill ``topo.vertex_fans`` (faces fans around each vertex) by walking around vertices.

    On an edge-manifold, consistently oriented mesh every corner ``c`` has at most one
    successor around its vertex, the corner of the next face across its incoming side
    (``mate(prev(c))``); a fan is a chain (ended by a boundary) or a cycle of this map.
    Pointer doubling labels each corner with its chain's end or its cycle's smallest corner
    in ``log2(valence)`` rounds, which is cheaper than Topology's general connected
    components; other meshes keep the general computation.
    """
    if "vertex_fans" in topo.__dict__ or topo.n_corners == 0:
        return
    efc = topo.edge_face_count
    if efc.max(initial=0) > 2 or repeated_vertices(topo).size:
        return
    eoffs, eorder = topo.edge_corners
    two = np.flatnonzero(efc == 2)
    a, b = eorder[eoffs[two]], eorder[eoffs[two] + 1]
    corners = topo.corners
    if np.any(corners[a] == corners[b]):        # a side pair running the same way
        return
    C = topo.n_corners
    mate = np.full(C, -1, dtype=np.int64)
    mate[a] = b
    mate[b] = a
    succ = mate[topo.corner_prev]
    if native.available():   # one walk in C (the same counts)
        topo.__dict__["vertex_fans"] = native.vertex_fans(topo.n_verts, corners, succ)
        return
    ar = np.arange(C, dtype=np.int64)
    nxt = np.where(succ >= 0, succ, ar)
    label = ar.copy()
    rounds = int(np.ceil(np.log2(max(int(np.bincount(corners).max()), 1)))) + 1
    for _ in range(rounds):
        np.minimum(label, label[nxt], out=label)
        nxt = nxt[nxt]
    key = np.where(succ[nxt] < 0, nxt, label)
    topo.__dict__["vertex_fans"] = np.bincount(corners[key == ar], minlength=topo.n_verts)


def blend_coefficients(topo, es, vs, ces, cvs):
    """Per vertex, the shares ``(a_s, a_c, a_k)`` of the smooth, crease and corner masks and
    the parent's rule (Sdc ``Crease``): where the child's rule (from the decremented sharpness
    ``ces``, ``cvs``) is smoother than the parent's, blend by the average sharpness of the
    edges and vertex decaying to 0. Catmull-Clark and Loop share it."""
    n = topo.n_verts
    p_rule = vertex_rules(topo, es, vs)
    c_rule = vertex_rules(topo, ces, cvs)
    ends = topo.edges.ravel()
    semi = (es > 0) & (es <= 1.0)
    vdec = (vs > 0) & (cvs <= 0)
    t_sum = np.where(vdec, vs, 0.0) + np.bincount(ends, weights=np.repeat(np.where(semi, es, 0.0), 2), minlength=n)
    t_cnt = vdec.astype(np.float64) + np.bincount(ends, weights=np.repeat(semi.astype(np.float64), 2), minlength=n)
    p_w = np.minimum(np.divide(t_sum, t_cnt, out=np.zeros(n), where=t_cnt > 0), 1.0)
    a_s, a_c, a_k = np.zeros(n), np.zeros(n), np.zeros(n)
    a_s[p_rule == _SMOOTH] = 1.0
    blend = p_rule != c_rule
    for rule, coef in ((_CREASE, a_c), (_CORNER, a_k)):
        sel = p_rule == rule
        coef[sel & ~blend] = 1.0
        coef[sel & blend] = p_w[sel & blend]
    for rule, coef in ((_SMOOTH, a_s), (_CREASE, a_c)):
        sel = blend & (c_rule == rule)
        coef[sel] += 1.0 - p_w[sel]
    return a_s, a_c, a_k, p_rule

