"""What the AO bake needs of a polygon mesh: fan triangles, area-and-angle weighted vertex and
corner normals, and the local edge spacing that scales the ray offset.
"""

from __future__ import annotations

import numpy as np

from .. import native
from .texels import corner_triangles


# -- polygon meshes ---------------------------------------------------------------------------
def fan_triangles(offsets, corners):
    """(T, 3) int64 vertex indices of the fan split of every face from its first corner."""
    return np.asarray(corners, dtype=np.int64)[corner_triangles(offsets)]


NORMAL_BLOCK = 1 << 13  # corners per block of vertex_normals: the temporaries stay in cache


def vertex_normals(V, offsets, corners):
    """(n, 3) float64 unit vertex normals, corner-angle weighted (as Blender's); 0 where undefined.

    The corner angles are :func:`.angles.corner_angles`' (the stable ``atan2`` form, measured in
    the face's Newell plane for polygons) and the face normals :func:`.angles.face_normals`'
    Newell normals, computed together in one pass over the corners, in blocks of whole faces
    (coordinate columns; a block's ~40 temporaries fit in cache, which halves the time of one
    pass over the whole mesh), then summed per vertex with ``bincount``.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    n, C = len(V), len(corners)
    if C == 0:
        return np.zeros((n, 3))
    X = [np.ascontiguousarray(V[:, k]) for k in range(3)]
    weighted = np.empty((3, C))  # angle times unit face normal, per corner
    F = len(offsets) - 1
    f0 = 0
    while f0 < F:
        c0 = int(offsets[f0])
        f1 = min(F, max(f0 + 1, int(np.searchsorted(offsets, c0 + NORMAL_BLOCK, side="right")) - 1))
        c1 = int(offsets[f1])
        block = corners[c0:c1]
        weighted[:, c0:c1] = _weighted_corner_normals([x[block] for x in X], offsets[f0:f1 + 1] - c0)
        f0 = f1
    acc = np.empty((n, 3))
    for k in range(3):
        acc[:, k] = np.bincount(corners, weights=weighted[k], minlength=n)
    length = np.sqrt((acc * acc).sum(axis=1))
    return np.divide(acc, length[:, None], out=np.zeros_like(acc), where=length[:, None] > 1e-300)


def _weighted_corner_normals(p, offsets):
    """Corner angle times unit face normal, (3, C), for whole faces: ``p`` the 3 coordinate
    columns of their corners, ``offsets`` (F + 1,) from 0."""
    C = len(p[0])
    starts = offsets[:-1]
    sizes = np.diff(offsets)
    nxt = np.arange(1, C + 1, dtype=np.int64)
    nxt[offsets[1:] - 1] = starts
    prv = np.arange(-1, C - 1, dtype=np.int64)
    prv[starts] = offsets[1:] - 1
    e1 = [q[nxt] - q for q in p]  # to the next corner
    e0 = [q[prv] - q for q in p]  # to the previous corner
    cross = [e1[1] * e0[2] - e1[2] * e0[1], e1[2] * e0[0] - e1[0] * e0[2], e1[0] * e0[1] - e1[1] * e0[0]]
    dot = e1[0] * e0[0] + e1[1] * e0[1] + e1[2] * e0[2]
    dot += 0.0  # -0.0 -> +0.0: a zero-length edge has angle 0, not pi
    theta = np.arctan2(np.sqrt(cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2]), dot)
    # Newell's normal relative to the face's first corner: sum of (p_i - p0) x (p_i+1 - p0)
    first = np.repeat(starts, sizes)
    a = [q - q[first] for q in p]
    b = [ai + e for ai, e in zip(a, e1)]
    FN = np.empty((len(sizes), 3))
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        FN[:, k] = np.add.reduceat(a[i] * b[j] - a[j] * b[i], starts)
    flen = np.sqrt((FN * FN).sum(axis=1))
    FN = np.divide(FN, flen[:, None], out=np.zeros_like(FN), where=flen[:, None] > 0)
    face = np.repeat(np.arange(len(sizes)), sizes)
    nc = [np.ascontiguousarray(FN[:, k])[face] for k in range(3)]
    poly = (sizes > 3) & (flen > 0)
    if poly.any():  # polygons: the angle of the corner projected onto the face's plane
        h1 = e1[0] * nc[0] + e1[1] * nc[1] + e1[2] * nc[2]
        h0 = e0[0] * nc[0] + e0[1] * nc[1] + e0[2] * nc[2]
        projected = np.arctan2(cross[0] * nc[0] + cross[1] * nc[1] + cross[2] * nc[2], dot - h1 * h0)
        projected[projected < 0] += 2 * np.pi
        degenerate = (((e1[0] == 0) & (e1[1] == 0) & (e1[2] == 0))
                      | ((e0[0] == 0) & (e0[1] == 0) & (e0[2] == 0)))
        theta = np.where(poly[face] & ~degenerate, projected, theta)
    return [theta * q for q in nc]


def corner_spacing(V, offsets, corners):
    """(n,) float64 mean length of the edges of each vertex's corners (its two edges in every
    face it is in; 0 for loose vertices). On a closed manifold every edge at a vertex is in two
    of its faces, so this is :func:`vertex_spacing`; it needs no edge list."""
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    n, C = len(V), len(corners)
    if C == 0:
        return np.zeros(n)
    sizes = np.diff(offsets)
    nxt = np.arange(1, C + 1, dtype=np.int64)
    nxt[offsets[1:][sizes > 0] - 1] = offsets[:-1][sizes > 0]
    length = np.linalg.norm(V[corners[nxt]] - V[corners], axis=1)   # the edge each corner leaves by
    total = np.bincount(corners, weights=length, minlength=n)
    total += np.bincount(corners[nxt], weights=length, minlength=n)  # ... and arrives by
    count = 2 * np.bincount(corners, minlength=n)
    return np.divide(total, count, out=np.zeros(n), where=count > 0)


def normals_and_spacing(V, offsets, corners, spacing_of=None):
    """:func:`vertex_normals` of ``V`` and :func:`corner_spacing` of ``spacing_of`` (default
    ``V``; e.g. the same mesh in world space): one pass of the native kernel (:mod:`.native`)
    when both are of ``V``, else one for each; the numpy forms without the kernel."""
    same = spacing_of is None
    if not native.available():
        return vertex_normals(V, offsets, corners), corner_spacing(V if same else spacing_of, offsets, corners)
    N, spacing = native.normals_spacing(V, offsets, corners)
    if not same:
        spacing = native.normals_spacing(spacing_of, offsets, corners, normals=False)[1]
    return N, spacing


def vertex_spacing(V, edges):
    """(n,) float64 mean length of each vertex's edges (0 for loose vertices)."""
    V = np.asarray(V, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    length = np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
    total = np.bincount(edges.ravel(), weights=np.repeat(length, 2), minlength=len(V))
    deg = np.bincount(edges.ravel(), minlength=len(V))
    return np.divide(total, deg, out=np.zeros(len(V)), where=deg > 0)


def corner_normals(V, offsets, corners, sharp_faces=None):
    """(C, 3) float64 shading normals per corner: the vertex normal, or the face normal on
    faces marked sharp (flat shaded), as Blender shades without custom normals or sharp edges."""
    from ..mesh.angles import face_normals

    N = vertex_normals(V, offsets, corners)[np.asarray(corners, dtype=np.int64)]
    if sharp_faces is not None and np.any(sharp_faces):
        FN = face_normals(np.asarray(V, dtype=np.float64), offsets, corners)
        length = np.linalg.norm(FN, axis=1)
        FN = np.divide(FN, length[:, None], out=np.zeros_like(FN), where=length[:, None] > 0)
        flat = np.repeat(np.asarray(sharp_faces, dtype=bool), np.diff(offsets))
        N[flat] = FN[np.repeat(np.arange(len(FN)), np.diff(offsets))[flat]]
    return N


def _mean_edge(V, T):
    if not len(T):
        return 0.0
    e = np.linalg.norm(V[T] - V[np.roll(T, -1, axis=1)], axis=2)
    mean = float(e.mean())
    return mean if mean > 0 else 1e-3
