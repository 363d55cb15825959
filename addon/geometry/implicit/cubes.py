"""Marching cubes whose ambiguous faces are decided by the field itself.

Why cubes and not the six Kuhn tetrahedra: a tetrahedral split puts a diagonal on every cube
face and through every cube, and the sign pattern along that diagonal decides, arbitrarily,
whether two inside corners that touch only across the face are joined. On a face whose corners
alternate inside/outside (the ambiguous face of Dürst 1988 and Nielson & Hamann 1991) that
choice makes handles and bridges the field does not have, and the tetrahedra's extra edge
crossings (face and body diagonals) cost three times marching cubes' vertices.

Here the surface in each cube is traced as in Bloomenthal's polygonizer (1988; the one Blender's
``mball_tessellate.cc`` uses): every sign-change edge holds a vertex, each cube face pairs its
crossings into segments, and the segments chain into closed polygons. Where a face is ambiguous
the pairing follows the field sampled at the face centre (inside there: the two inside corners
are joined across the face) instead of a fixed convention or the bilinear asymptotic decider:
a real sample of ``F`` sees what the bilinear interpolant of the corners cannot. Both cubes
sharing a face read the same sample, so their segments agree and the mesh stays closed. The
tables (one per corner sign pattern and per choice at each of its ambiguous faces) are built
once by tracing, not typed in.
"""

from __future__ import annotations

import numpy as np

__all__ = ["extract_cubes", "whole_table", "FACE_CORNERS", "AMBIGUOUS"]

_CORNER = np.array([[c & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)], dtype=np.int64)
# the 12 edges as (low corner, axis); the high corner is low | 1 << axis
_EDGES = [(a, k) for k in range(3) for a in range(8) if not a >> k & 1]
_EDGE_ID = {(a, a | 1 << k): i for i, (a, k) in enumerate(_EDGES)}


def _faces():
    """The 6 faces as (axis, side, 4 corners in cyclic order)."""
    faces = []
    for k in range(3):
        i, j = [a for a in range(3) if a != k]
        for s in (0, 1):
            cyc = [(s << k) | (bi << i) | (bj << j) for bi, bj in ((0, 0), (1, 0), (1, 1), (0, 1))]
            faces.append((k, s, cyc))
    return faces


_FACES = _faces()
FACE_CORNERS = np.array([f[2] for f in _FACES], dtype=np.int64)  # (6, 4)


def _ambiguous_faces(config):
    """6-bit mask of the faces whose corners alternate inside/outside for a sign pattern."""
    mask = 0
    for fi, (_, _, cyc) in enumerate(_FACES):
        b = [config >> c & 1 for c in cyc]
        if b[0] == b[2] and b[1] == b[3] and b[0] != b[1]:
            mask |= 1 << fi
    return mask


AMBIGUOUS = np.array([_ambiguous_faces(c) for c in range(256)], dtype=np.int64)


def _edge(a, b):
    return _EDGE_ID[(min(a, b), max(a, b))]


def _trace(config, joined):
    """Triangles (edge ids, counter-clockwise seen from outside) for one cube.

    ``config``: bit c set where corner c is inside; ``joined``: bit f set where ambiguous face f
    joins its inside corners.
    """
    corner = [tuple(float(x) for x in c) for c in _CORNER]
    mid = [tuple((corner[a][d] + corner[a | 1 << k][d]) / 2 for d in range(3)) for a, k in _EDGES]
    nxt = {}
    for fi, (k, s, cyc) in enumerate(_FACES):
        inside = [config >> c & 1 for c in cyc]
        crossing = [i for i in range(4) if inside[i] != inside[(i + 1) % 4]]
        if not crossing:
            continue
        if len(crossing) == 2:
            pairs, cut = [tuple(crossing)], None
        else:
            # corner i touches face edges i-1 and i; cut off the outside corners when joined
            value = 0 if joined >> fi & 1 else 1
            cut = [i for i in range(4) if inside[i] == value]
            pairs = [((i - 1) % 4, i) for i in cut]
        ins = [corner[c] for c, b in zip(cyc, inside) if b]
        for p_i, (ea, eb) in enumerate(pairs):
            P = _edge(cyc[ea], cyc[(ea + 1) % 4])
            Q = _edge(cyc[eb], cyc[(eb + 1) % 4])
            m = [(mid[P][d] + mid[Q][d]) / 2 for d in range(3)]
            if cut is None:
                o = [sum(c[d] for c in ins) / len(ins) for d in range(3)]
                N = [m[d] - o[d] for d in range(3)]  # from the inside corners outwards
            else:
                c = cyc[cut[p_i]]
                sgn = 1.0 if config >> c & 1 else -1.0
                N = [sgn * (m[d] - corner[c][d]) for d in range(3)]
            dq = [mid[Q][d] - mid[P][d] for d in range(3)]
            # (N x dq) . n_f with n_f = +-e_k: keep the polygon on the cube's side of the face
            i, j = (k + 1) % 3, (k + 2) % 3
            crossk = N[i] * dq[j] - N[j] * dq[i]
            if crossk * (1.0 if s else -1.0) > 0:
                P, Q = Q, P
            nxt[P] = Q
    tris, seen = [], set()
    for start in list(nxt):
        if start in seen:
            continue
        cycle, v = [], start
        while v not in seen:
            seen.add(v)
            cycle.append(v)
            v = nxt[v]
        tris += [(cycle[0], cycle[i], cycle[i + 1]) for i in range(1, len(cycle) - 1)]
    return tris


_TRI = np.zeros((256 * 64, 12, 3), dtype=np.int8)  # tri[config * 64 + joined]: edge ids
_COUNT = np.zeros(256 * 64, dtype=np.int64)  # triangles of each entry
_DONE = np.zeros(256 * 64, dtype=bool)
_WHOLE = [None]  # the entries that can occur, once listed


def _tables(index):
    """The triangle table with the entries ``index`` traced (each entry once, on first use)."""
    for i in np.unique(index[~_DONE[index]]):
        t = _trace(int(i) // 64, int(i) % 64)
        _TRI[i, :len(t)] = t
        _COUNT[i] = len(t)
        _DONE[i] = True
    return _TRI, _COUNT


def whole_table():
    """``(AMBIGUOUS, triangles, counts)`` with every entry that can occur traced (the native
    marcher reads the table whole): configs 1..254, each with every choice at its ambiguous
    faces (654 entries, traced once per process, ~0.2 s)."""
    index = _WHOLE[0]
    if index is None:
        index = _WHOLE[0] = np.array([c * 64 + j for c in range(1, 255) for j in range(64)
                                      if not j & ~int(AMBIGUOUS[c])], dtype=np.int64)
    if not _DONE[index].all():
        _tables(index)
    return AMBIGUOUS, _TRI, _COUNT


def extract_cubes(cells, vals, corner_ids, origin, h, T, decide, axes=None):
    """Marching cubes on ``cells`` (M, 3) int64 with corner values ``vals`` (M, 8).

    Parameters
    ----------
    cells : (M, 3) int64
        Cell indices (lattice coordinates of corner 0).
    vals : (M, 8) float64
        Field at the corners, corner ``c`` at offset ``(c & 1, c >> 1 & 1, c >> 2 & 1)``.
    corner_ids : (M, 8) int64
        Lattice ids of the corners (shared corners have one id).
    origin : (3,) float64
    h : float
        Cell edge.
    T : float
        Threshold; inside is ``F > T``.
    decide : callable
        ``decide(P) -> (k,) bool``: is the field inside at the points ``P`` (k, 3)? Called once,
        on the centres of the ambiguous faces.
    axes : list of three (n + 1,) float64, optional
        The lattice's plane coordinates along each axis instead of ``origin + i h`` (the
        polygonizer's lattice through the field's critical points); the cells are the boxes
        between neighbouring planes.

    Returns
    -------
    V : (n, 3) float64
        Linear-interpolation vertices, one per sign-change edge.
    faces : (F, 3) int64
    edge : tuple
        ``(pa, pb, a_inside, fa, fb, t)`` of each vertex's edge, for root refinement.
    face_samples : int
        Field samples spent on ambiguous faces.
    """
    inside = vals > T
    config = (inside * (1 << np.arange(8))).sum(axis=1)
    keep = (config > 0) & (config < 255)
    cells, vals, corner_ids, config = cells[keep], vals[keep], corner_ids[keep], config[keep]
    amb = AMBIGUOUS[config]
    joined = np.zeros(len(cells), dtype=np.int64)
    samples = 0
    has = np.flatnonzero(amb)
    if len(has):
        ci, fi = np.nonzero((amb[has, None] >> np.arange(6)) & 1)
        ci = has[ci]
        # a face is (lattice id of its lowest corner, axis): both cubes sharing it ask once
        low = corner_ids[ci, FACE_CORNERS[fi, 0]]
        key = low * 3 + fi // 2
        uniq, inv = np.unique(key, return_inverse=True)
        first = np.zeros(len(uniq), dtype=np.int64)
        first[inv] = np.arange(len(inv))
        offset = _CORNER[FACE_CORNERS[fi[first]]].mean(axis=1)
        if axes is None:
            centre = origin + (cells[ci[first]] + offset) * h
        else:  # between the planes where the face spans an axis, on its plane elsewhere
            c0 = cells[ci[first]]
            centre = np.stack([np.where(offset[:, a] == 0.5,
                                        0.5 * (axes[a][c0[:, a]] + axes[a][c0[:, a] + 1]),
                                        axes[a][c0[:, a] + offset[:, a].astype(np.int64)])
                               for a in range(3)], axis=1)
        hit = np.asarray(decide(centre), dtype=bool)[inv]
        samples = len(uniq)
        np.bitwise_or.at(joined, ci[hit], 1 << fi[hit])
    index = config * 64 + joined
    tri, count = _tables(index)
    n_tri = count[index]
    owner = np.repeat(np.arange(len(cells)), n_tri)
    slot = np.arange(len(owner)) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri)
    e = tri[index[owner], slot].astype(np.int64)  # (F, 3) cube edge ids
    if not len(e):
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), None, samples
    edges = np.array(_EDGES, dtype=np.int64)
    a = edges[e, 0]
    bit = 1 << edges[e, 1]
    keys = corner_ids[owner[:, None], a] * 8 + bit
    uniq, first, faces = np.unique(keys.ravel(), return_index=True, return_inverse=True)
    cell = np.repeat(owner, 3)[first]
    a = a.ravel()[first]
    b = a | bit.ravel()[first]
    fa, fb = vals[cell, a], vals[cell, b]
    t = np.clip((T - fa) / (fb - fa), 0.0, 1.0)  # fa != fb: one is inside, one is not
    if axes is None:
        pa = origin + (cells[cell] + _CORNER[a]) * h
        pb = origin + (cells[cell] + _CORNER[b]) * h
    else:
        ia, ib = cells[cell] + _CORNER[a], cells[cell] + _CORNER[b]
        pa = np.stack([axes[k][ia[:, k]] for k in range(3)], axis=1)
        pb = np.stack([axes[k][ib[:, k]] for k in range(3)], axis=1)
    V = pa + t[:, None] * (pb - pa)
    return V, faces.reshape(-1, 3).astype(np.int64), (pa, pb, fa > T, fa, fb, t), samples
