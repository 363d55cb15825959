"""Volume and centre of mass of a closed polygon mesh, by the divergence theorem.

Each face is fanned into triangles ``(p0, p_k, p_k+1)`` and every triangle closes a signed
tetrahedron with a reference point ``o``; the signed volumes add up to the enclosed volume for
any closed, consistently oriented mesh, whatever ``o`` is. Taking ``o`` at the vertex centroid
keeps the terms small (the cancellation error is relative to the mesh size, not to its distance
from the origin), so the sum is good to ~1e-15 relative in float64.

Example
-------
>>> import numpy as np
>>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
>>> offsets, corners = np.array([0, 3, 6, 9, 12]), np.array([0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3])
>>> round(volume(V, offsets, corners) * 6, 12)
1.0
"""

from __future__ import annotations

import numpy as np

__all__ = ["volume", "volume_centroid"]


def _fan(V, offsets, corners):
    """(T, 3, 3) float64 triangles of the fan of every face, relative to the vertex centroid."""
    V = np.asarray(V, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    if len(V) == 0 or len(offsets) < 2:
        return np.zeros((0, 3, 3)), np.zeros(3)
    origin = V.mean(axis=0)
    sizes = np.diff(offsets)
    first = np.repeat(offsets[:-1], sizes - 2)
    # k-th fan triangle of a face uses corners first + 1 + k and first + 2 + k
    k = np.arange(len(first)) - np.repeat(np.cumsum(sizes - 2) - (sizes - 2), sizes - 2)
    tri = np.stack([corners[first], corners[first + 1 + k], corners[first + 2 + k]], axis=1)
    return V[tri] - origin, origin


def volume(V, offsets, corners):
    """Signed volume enclosed by a closed, outward-oriented polygon mesh.

    Parameters
    ----------
    V : (n, 3) float
    offsets : (F + 1,) int
    corners : (C,) int

    Returns
    -------
    float
        Positive for outward-facing normals; meaningless for an open mesh.
    """
    P, _ = _fan(V, offsets, corners)
    return float(np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2])).sum() / 6.0)


def volume_centroid(V, offsets, corners):
    """Volume and centre of mass (uniform density) of a closed polygon mesh.

    Returns
    -------
    volume : float
    centroid : (3,) float64
        The volume-weighted mean of the tetrahedra's centroids; the vertex centroid if the
        volume is zero.
    """
    P, origin = _fan(V, offsets, corners)
    vol6 = np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2]))
    total = vol6.sum()
    if total == 0:
        return 0.0, origin
    # tetra (o, a, b, c) has centroid (a + b + c) / 4 relative to o
    centroid = origin + (vol6[:, None] * P.sum(axis=1)).sum(axis=0) / (4.0 * total)
    return float(total / 6.0), centroid
