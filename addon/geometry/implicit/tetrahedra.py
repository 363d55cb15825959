"""Marching tetrahedra: the six Kuhn (Freudenthal) tetrahedra of each cube.

Each cube of the grid is split into the six tetrahedra sharing its main diagonal, which tile
space consistently across all cubes; on a tetrahedron the sign pattern of the four corners
determines the surface piece uniquely, so the pieces of neighbouring tetrahedra always meet on
their shared face and the result is closed. The diagonals decide ambiguous faces by a fixed
convention, though, which can join what the field does not (see :mod:`.cubes`, the default).
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["extract_tetrahedra"]

_CORNER = np.array([[c & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)], dtype=np.int64)


def _kuhn_tets():
    """The six tetrahedra (cube corner ids, in path order) along the (0,0,0)-(1,1,1) diagonal."""
    tets = []
    for perm in itertools.permutations(range(3)):
        c, path = 0, [0]
        for axis in perm:
            c |= 1 << axis
            path.append(c)
        tets.append(path)
    return np.array(tets, dtype=np.int64)


def _tables():
    """For each tet and 4-bit inside mask: up to 2 triangles as (3 edges of (corner a, corner b))."""
    tets = _kuhn_tets()
    tri = np.zeros((6, 16, 2, 3, 2), dtype=np.int64)
    count = np.zeros((6, 16), dtype=np.int64)
    for t, tv in enumerate(tets):
        X = _CORNER[tv].astype(np.float64)
        for case in range(1, 15):
            inside = [j for j in range(4) if case >> j & 1]
            outside = [j for j in range(4) if not case >> j & 1]
            if len(inside) == 1:
                quads = [[(inside[0], o) for o in outside]]
            elif len(inside) == 3:
                quads = [[(i, outside[0]) for i in inside]]
            else:
                (i0, i1), (o0, o1) = inside, outside
                ring = [(i0, o0), (i0, o1), (i1, o1), (i1, o0)]
                quads = [[ring[0], ring[1], ring[2]], [ring[0], ring[2], ring[3]]]
            f = np.array([1.0 if case >> j & 1 else -1.0 for j in range(4)])
            g = np.linalg.solve(X[1:] - X[0], f[1:] - f[0])  # gradient of the linear interpolant
            for k, q in enumerate(quads):
                mids = np.array([(X[a] + X[b]) / 2 for a, b in q])
                n = np.cross(mids[1] - mids[0], mids[2] - mids[0])
                if n @ g > 0:  # normals must point outward, down the gradient
                    q = [q[0], q[2], q[1]]
                for e, (a, b) in enumerate(q):
                    tri[t, case, k, e] = sorted((tv[a], tv[b]))
            count[t, case] = len(quads)
    return tets, tri, count


_TETS, _TRI, _NTRI = _tables()



def extract_tetrahedra(cells, vals, corner_ids, origin, h, T):
    """Marching tetrahedra on ``cells`` (M, 3) with corner values ``vals`` (M, 8)."""
    inside = vals > T
    mixed = inside.any(axis=1) & ~inside.all(axis=1)
    cells, vals, inside, corner_ids = cells[mixed], vals[mixed], inside[mixed], corner_ids[mixed]
    keys, owner, ends = [], [], []
    for t in range(6):
        tv = _TETS[t]
        case = (inside[:, tv] * (1 << np.arange(4))).sum(axis=1)
        for k in range(2):
            sel = np.flatnonzero(_NTRI[t, case] > k)
            if not len(sel):
                continue
            e = _TRI[t, case[sel], k]  # (m, 3, 2) cube corners of each triangle edge
            a, b = e[..., 0], e[..., 1]
            base = corner_ids[sel[:, None], a]
            keys.append(base * 8 + (b - a))  # edge = (lattice point, direction bits)
            owner.append(np.repeat(sel, 3).reshape(-1, 3))
            ends.append(e)
    if not keys:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), None
    keys = np.concatenate(keys)
    owner = np.concatenate(owner)
    ends = np.concatenate(ends)
    uniq, first, faces = np.unique(keys.ravel(), return_index=True, return_inverse=True)
    cell = owner.ravel()[first]
    a, b = ends.reshape(-1, 2)[first].T
    fa, fb = vals[cell, a], vals[cell, b]
    t = np.clip((T - fa) / (fb - fa), 0.0, 1.0)  # fa != fb: one is inside, one is not
    pa = origin + (cells[cell] + _CORNER[a]) * h
    pb = origin + (cells[cell] + _CORNER[b]) * h
    V = pa + t[:, None] * (pb - pa)
    return V, faces.reshape(-1, 3).astype(np.int64), (pa, pb, fa > T, fa, fb, t)
