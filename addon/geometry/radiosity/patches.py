"""Patches: the triangles of a scene split to a patch size, each one unknown of the radiosity system."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Patches", "split_patches"]


@dataclass
class Patches:
    """Flat triangular patches.

    Attributes
    ----------
    corners : (p, 3, 3) float64
        The three corners of every patch.
    triangle : (p,) int64
        The input triangle each patch was cut from.
    bary : (p, 3) float64
        Barycentric coordinates of the patch centroid in that triangle (for per-triangle data
        such as UVs).
    area : (p,) float64
    normal : (p, 3) float64
        Unit normals (right-hand rule on the input triangle's order).
    """

    corners: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    area: np.ndarray
    normal: np.ndarray

    def __len__(self):
        return len(self.area)

    @property
    def centroid(self):
        return self.corners.mean(axis=1)


def _template(n):
    """(n^2, 3, 3) barycentric corners of the n x n regular split of a triangle."""
    out = []
    for i in range(n):
        for j in range(n - i):
            out.append([(i, j), (i + 1, j), (i, j + 1)])  # upright
            if i + j < n - 1:
                out.append([(i + 1, j), (i + 1, j + 1), (i, j + 1)])  # upside down
    ij = np.array(out, dtype=np.float64) / n  # (n^2, 3, 2) in (b1, b2)
    return np.concatenate([1 - ij.sum(axis=2, keepdims=True), ij], axis=2)


def _edge_cross(C):
    """(m, 3): ``(B - A) x (C - A)`` of the triangles ``C`` (m, 3, 3), a column at a time (the
    same products and differences as ``np.cross``, a quarter of its time on these rows)."""
    e, f = C[:, 1] - C[:, 0], C[:, 2] - C[:, 0]
    out = np.empty_like(e)
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        out[:, k] = e[:, i] * f[:, j] - e[:, j] * f[:, i]
    return out


def split_patches(V, T, patch_size=0.0):
    """Split every triangle into ``n^2`` congruent patches, ``n = ceil(longest edge / patch_size)``.

    Parameters
    ----------
    V : (n, 3) float64
    T : (m, 3) int64
        Zero-area triangles are dropped (they neither receive nor emit).
    patch_size : float
        Largest patch edge wanted; 0 keeps the triangles as they are.

    Returns
    -------
    Patches

    Examples
    --------
    >>> P = split_patches(np.eye(3), np.array([[0, 1, 2]]), 0.5)
    >>> len(P)  # edge sqrt(2): n = 3
    9
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T, dtype=np.int64).reshape(-1, 3)
    if patch_size < 0 or not np.isfinite(patch_size):
        raise ValueError(f"patch size must be >= 0 (0: one patch per triangle; got {patch_size})")
    C = np.take(V, T, axis=0)  # (m, 3, 3)
    cross = _edge_cross(C)
    twice = np.linalg.norm(cross, axis=1)
    keep = np.flatnonzero(twice > 0)
    if len(keep) < len(C):
        C, cross, twice = C[keep], cross[keep], twice[keep]
    if patch_size > 0:
        edge = np.linalg.norm(C - np.roll(C, 1, axis=1), axis=2).max(axis=1)
        n = np.maximum(1, np.ceil(edge / patch_size - 1e-9)).astype(np.int64)
    else:
        n = np.ones(len(C), dtype=np.int64)
    if (n * n).sum() > 50_000_000:
        raise ValueError(f"patch size {patch_size} gives {(n * n).sum():,} patches: use a larger one")
    parts = []
    levels = np.unique(n) if patch_size > 0 else np.ones(1, np.int64)
    for level in levels:
        rows = np.flatnonzero(n == level) if len(levels) > 1 else slice(None)  # one level: every row
        B = _template(int(level))  # (q, 3, 3): patch, patch corner, weight of input corner
        # one patch per triangle (patch size 0, or triangles under it): the triangle itself, the
        # same numbers as the identity template's sums without its einsum (a third of the call)
        corners = (C[rows] if level == 1 else np.einsum("qab,mbx->mqax", B, C[rows])).reshape(-1, 3, 3)
        parts.append((corners, np.repeat(keep[rows], len(B)), np.tile(B.mean(axis=1), (len(keep[rows]), 1)),
                      np.repeat(twice[rows] / 2 / level**2, len(B)),
                      np.repeat(cross[rows] / twice[rows, None], len(B), axis=0)))
    if not parts:
        empty = np.zeros((0, 3))
        return Patches(np.zeros((0, 3, 3)), np.zeros(0, np.int64), empty, np.zeros(0), empty)
    return Patches(*(parts[0] if len(parts) == 1 else (np.concatenate(a) for a in zip(*parts))))
