"""Interior angles of polygon faces at their corners, computed stably.

The angle at a corner is ``atan2((e1 x e0) . n, e1 . e0)`` with ``e1``/``e0`` the edges to the
next/previous corner and ``n`` the face's unit Newell normal, wrapped to [0, 2*pi): the stable
``atan2`` form (never ``acos``), and reflex corners of non-convex polygons get their true angle
above pi. For a triangle ``n`` is its own normal and the formula is exactly
``atan2(|e1 x e0|, e1 . e0)``. For a non-planar polygon it is the angle of the polygon projected
onto its Newell plane (the ``e1 . e0`` term uses the projected edges), so every simple face's
angles sum to ``(k - 2) * pi`` and discrete Gauss-Bonnet holds exactly on any polygon mesh; on
planar faces this is the ordinary 3-D angle.

Degenerate corners (a zero-length edge, or a face with no normal) get the unsigned 3-D angle,
which is 0 for a zero-length edge.
"""

from __future__ import annotations

import numpy as np

__all__ = ["corner_angles", "face_normals"]


def face_normals(V, offsets, corners, topo=None):
    """Newell normals of polygon faces (length = twice the projected area).

    Parameters
    ----------
    V : (n, 3) float
    offsets : (F + 1,) int
    corners : (C,) int
    topo : Topology, optional
        Reused for ``corner_next`` when given.

    Returns
    -------
    N : (F, 3) float64, not normalized.
    """
    V = np.asarray(V, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    nxt = topo.corner_next if topo is not None else _corner_next(offsets, len(corners))
    # Newell's formula relative to the face's first vertex: sum of (p_i - p0) x (p_{i+1} - p0),
    # which avoids the cancellation of the plain sum p_i x p_{i+1} far from the origin.
    if len(corners) == 0:
        return np.zeros((len(offsets) - 1, 3))
    corners = np.asarray(corners, dtype=np.int64)
    first = corners[np.repeat(offsets[:-1], np.diff(offsets))]
    # coordinate columns (np.cross on (C, 3) rows is several times slower)
    XYZ = [np.ascontiguousarray(V[:, k]) for k in range(3)]
    cn = corners[nxt]
    p0 = [X[first] for X in XYZ]
    a = [X[corners] - q for X, q in zip(XYZ, p0)]
    b = [X[cn] - q for X, q in zip(XYZ, p0)]
    N = np.empty((len(offsets) - 1, 3))
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        N[:, k] = np.add.reduceat(a[i] * b[j] - a[j] * b[i], offsets[:-1])
    return N


def _corner_next(offsets, n_corners):
    nxt = np.arange(1, n_corners + 1, dtype=np.int64)
    nxt[offsets[1:] - 1] = offsets[:-1]
    return nxt


def _corner_prev(offsets, n_corners):
    prv = np.arange(-1, n_corners - 1, dtype=np.int64)
    prv[offsets[:-1]] = offsets[1:] - 1
    return prv


def _triangle_terms(V, tri, with_angles=True):
    """Corner terms of triangles, shared by :func:`corner_angles` and vertex-area kernels.

    Works on coordinate columns (structure of arrays) and one cross product per triangle,
    since ``|e1 x e0|`` is the same at all three corners of a triangle.

    Parameters
    ----------
    V : (n, 3) float64
    tri : (T, 3) int64
        Vertex indices of each triangle.
    with_angles : bool
        Skip the ``atan2`` when only ``dots`` and ``double_area`` are wanted.

    Returns
    -------
    theta : (T, 3) float64 or None
        ``atan2(|e1 x e0|, e1 . e0)`` at each corner, in [0, pi].
    dots : (T, 3) float64
        ``e1 . e0`` at each corner (``e1``/``e0``: edges to the next/previous corner); negative
        exactly at an obtuse corner, and ``dots[:, i] + dots[:, i + 1]`` is the squared length
        of the edge from corner ``i`` to ``i + 1``.
    double_area : (T,) float64
        ``|e1 x e0|``, twice the triangle's area.
    """
    X, Y, Z = (np.ascontiguousarray(V[:, k]) for k in range(3))
    i0, i1, i2 = (np.ascontiguousarray(tri[:, k]) for k in range(3))
    x0, y0, z0 = X[i0], Y[i0], Z[i0]
    x1, y1, z1 = X[i1], Y[i1], Z[i1]
    x2, y2, z2 = X[i2], Y[i2], Z[i2]
    # the three edge vectors a = p1 - p0, b = p2 - p1, c = p0 - p2
    ax, ay, az = x1 - x0, y1 - y0, z1 - z0
    bx, by, bz = x2 - x1, y2 - y1, z2 - z1
    cx, cy, cz = x0 - x2, y0 - y2, z0 - z2
    nx = ay * cz - az * cy
    ny = az * cx - ax * cz
    nz = ax * cy - ay * cx
    double_area = np.sqrt(nx * nx + ny * ny + nz * nz)
    dots = np.empty((len(tri), 3))
    dots[:, 0] = -(ax * cx + ay * cy + az * cz)
    dots[:, 1] = -(ax * bx + ay * by + az * bz)
    dots[:, 2] = -(bx * cx + by * cy + bz * cz)
    # turn -0.0 into +0.0: atan2(0, -0.0) is pi, and a zero-length edge must give angle 0
    dots += 0.0
    theta = np.arctan2(double_area[:, None], dots) if with_angles else None
    return theta, dots, double_area


def corner_angles(V, offsets, corners, topo=None):
    """Interior angle of every face corner.

    Parameters
    ----------
    V : (n, 3) float
    offsets : (F + 1,) int
    corners : (C,) int
    topo : Topology, optional

    Returns
    -------
    theta : (C,) float64 in [0, 2*pi)

    Examples
    --------
    >>> import numpy as np
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> np.round(corner_angles(V, np.array([0, 3]), np.array([0, 1, 2])) / np.pi, 6)
    array([0.5 , 0.25, 0.25])
    """
    V = np.asarray(V, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    C = corners.size
    if topo is not None:
        nxt, prv, sizes = topo.corner_next, topo.corner_prev, topo.face_sizes
    else:
        nxt, prv, sizes = _corner_next(offsets, C), _corner_prev(offsets, C), np.diff(offsets)
    if C == 0:
        return np.zeros(0)
    if sizes.min() == 3 == sizes.max():
        return _triangle_terms(V, corners.reshape(-1, 3))[0].ravel()

    # coordinate columns: several times faster than (C, 3) rows with np.cross / einsum
    XYZ = [np.ascontiguousarray(V[:, k]) for k in range(3)]
    cn, cp = corners[nxt], corners[prv]
    cols = [X[corners] for X in XYZ]
    e1 = [X[cn] - c for X, c in zip(XYZ, cols)]
    e0 = [X[cp] - c for X, c in zip(XYZ, cols)]
    cross = [e1[1] * e0[2] - e1[2] * e0[1],
             e1[2] * e0[0] - e1[0] * e0[2],
             e1[0] * e0[1] - e1[1] * e0[0]]
    dot = e1[0] * e0[0] + e1[1] * e0[1] + e1[2] * e0[2]
    unsigned = np.arctan2(np.sqrt(cross[0] ** 2 + cross[1] ** 2 + cross[2] ** 2), dot)
    if sizes.max() == 3:
        return unsigned

    N = face_normals(V, offsets, corners, topo)
    nlen = np.linalg.norm(N, axis=1)
    poly = (sizes > 3) & (nlen > 0)
    if not poly.any():
        return unsigned
    n_hat = np.zeros_like(N)
    n_hat[poly] = N[poly] / nlen[poly, None]
    face = topo.corner_face if topo is not None else np.repeat(np.arange(len(sizes)), sizes)
    nc = [np.ascontiguousarray(n_hat[:, k])[face] for k in range(3)]
    use = poly[face]
    # components of e1, e0 along the normal; dot of the in-plane projections
    h1 = e1[0] * nc[0] + e1[1] * nc[1] + e1[2] * nc[2]
    h0 = e0[0] * nc[0] + e0[1] * nc[1] + e0[2] * nc[2]
    s = cross[0] * nc[0] + cross[1] * nc[1] + cross[2] * nc[2]
    projected = np.arctan2(s, dot - h1 * h0)
    projected = np.where(projected < 0, projected + 2 * np.pi, projected)
    degenerate = (((e1[0] == 0) & (e1[1] == 0) & (e1[2] == 0))
                  | ((e0[0] == 0) & (e0[1] == 0) & (e0[2] == 0)))
    return np.where(use & ~degenerate, projected, unsigned)
