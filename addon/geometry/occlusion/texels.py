"""Texels of a UV map for texture bakes: scanline rasterization and margin dilation, in numpy.

:func:`rasterize_uv` finds, for every texel whose centre lies in a UV triangle, the triangle and
the barycentric coordinates of the centre, so any per-corner quantity (world position, normal)
can be interpolated at the texel. It is a *vectorized scanline*: every (triangle, texel row)
pair gives one interval of texel centres, computed from the triangle's three edges at the row's
height, so only covered texels are ever generated (no bounding-box candidates), in batches of
rows to bound the memory.

:func:`dilate` extends the baked values outward from the UV islands by a margin of texels, as
Blender's "Extend" bake margin does, so that bilinear filtering and mip-maps at island borders
(seams) mix in baked values rather than the background.

Conventions: the image is ``size x size`` texels, row ``j`` at ``v = (j + 0.5) / size`` (Blender
stores image rows bottom-up, so row 0 is ``v`` near 0 and no flip is needed), column ``i`` at
``u = (i + 0.5) / size``; texel index ``j * size + i``. UVs outside [0, 1] are not wrapped: the
parts of triangles outside the image are not baked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Texels", "rasterize_uv", "dilate", "corner_triangles"]

BATCH_TEXELS = 1 << 21  # texels produced per batch of rows (memory bound, not a limit)


@dataclass
class Texels:
    """Covered texels of one UV layout.

    Attributes
    ----------
    size : int
        The image is ``size x size``.
    index : (k,) int64
        Texel index ``row * size + column``, each covered texel once, ascending.
    triangle : (k,) int64
        The UV triangle the texel centre lies in (the first one when UV islands overlap).
    bary : (k, 3) float64
        Barycentric coordinates of the texel centre in that triangle (>= 0, summing to 1).
    overlapping : int
        Texels whose centre lies in more than one triangle (not counting shared edges):
        overlapping or mirrored islands, which bake only one of the surfaces.
    """

    size: int
    index: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    overlapping: int = 0

    def mask(self):
        """(size, size) bool: the covered texels."""
        m = np.zeros(self.size * self.size, dtype=bool)
        m[self.index] = True
        return m.reshape(self.size, self.size)

    def image(self, values, fill=0.0):
        """(size, size, ...) float64: ``values`` (k, ...) at the covered texels, ``fill`` elsewhere."""
        values = np.asarray(values, dtype=np.float64)
        out = np.full((self.size * self.size,) + values.shape[1:], fill, dtype=np.float64)
        out[self.index] = values
        return out.reshape((self.size, self.size) + values.shape[1:])


def corner_triangles(offsets):
    """(T, 3) int64 *corner* indices of the fan split of every face from its first corner."""
    offsets = np.asarray(offsets, dtype=np.int64)
    sizes = np.diff(offsets)
    per_face = np.maximum(sizes - 2, 0)
    face = np.repeat(np.arange(len(sizes), dtype=np.int64), per_face)
    starts = np.zeros(len(sizes), dtype=np.int64)
    np.cumsum(per_face[:-1], out=starts[1:])
    local = np.arange(len(face), dtype=np.int64) - starts[face] + 1
    first = offsets[:-1][face]
    return np.stack([first, first + local, first + local + 1], axis=1)


def rasterize_uv(uv, triangles, size):
    """The texels whose centres lie in the UV triangles ``uv[triangles]``.

    Parameters
    ----------
    uv : (C, 2) float64
        UV coordinates (per corner).
    triangles : (T, 3) int64
        Indices into ``uv``.
    size : int
        Image width and height in texels.

    Returns
    -------
    Texels

    Examples
    --------
    >>> t = rasterize_uv([[0, 0], [1, 0], [1, 1], [0, 1]], [[0, 1, 2], [0, 2, 3]], 4)
    >>> len(t.index)  # every texel centre of the unit square, each once
    16
    """
    size = int(size)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if not np.isfinite(uv).all():
        raise ValueError("the UV map has NaN or infinite coordinates")
    Q = uv[triangles] * size - 0.5  # (T, 3, 2): texel (i, j) has its centre at (i, j) here
    area2 = ((Q[:, 1, 0] - Q[:, 0, 0]) * (Q[:, 2, 1] - Q[:, 0, 1])
             - (Q[:, 2, 0] - Q[:, 0, 0]) * (Q[:, 1, 1] - Q[:, 0, 1]))
    # zero-area UV triangles cover no texel centre reliably: leave them to the dilation
    keep = np.flatnonzero(np.abs(area2) > 1e-12)
    y = Q[keep, :, 1]
    j0 = np.clip(np.ceil(y.min(axis=1)), 0, size).astype(np.int64)
    j1 = np.clip(np.floor(y.max(axis=1)), -1, size - 1).astype(np.int64)
    rows = np.maximum(j1 - j0 + 1, 0)
    idx, tri, bary = [], [], []
    # (triangle, row) pairs in batches; a row yields at most ``size`` texels
    per_batch = max(1, BATCH_TEXELS // max(1, size))
    pair_tri = np.repeat(np.arange(len(keep)), rows)
    pair_row = (np.arange(len(pair_tri)) - np.repeat(np.cumsum(rows) - rows, rows)) + j0[pair_tri]
    for s in range(0, len(pair_tri), per_batch):
        t_local, j = pair_tri[s:s + per_batch], pair_row[s:s + per_batch]
        i0, i1 = _row_span(Q[keep[t_local]], j.astype(np.float64), size)
        count = np.maximum(i1 - i0 + 1, 0)
        rep_t = np.repeat(t_local, count)
        col = (np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)) + np.repeat(i0, count)
        row = np.repeat(j, count)
        t_global = keep[rep_t]
        b = _barycentric(Q[t_global], col.astype(np.float64), row.astype(np.float64), area2[t_global])
        idx.append(row * size + col)
        tri.append(t_global)
        bary.append(b)
    if idx:
        idx, tri, bary = np.concatenate(idx), np.concatenate(tri), np.concatenate(bary)
    else:
        idx, tri, bary = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))
    # a centre on a shared edge is found by both triangles; overlapping islands by several
    order = np.argsort(idx, kind="stable")
    idx, tri, bary = idx[order], tri[order], bary[order]
    first = np.ones(len(idx), dtype=bool)
    first[1:] = idx[1:] != idx[:-1]
    strict = (bary > 1e-9).all(axis=1)  # interior: not merely on an edge
    dup_interior = np.bincount(idx[strict], minlength=size * size) if len(idx) else np.zeros(0)
    overlapping = int((dup_interior > 1).sum()) if len(dup_interior) else 0
    return Texels(size=size, index=idx[first], triangle=tri[first], bary=bary[first], overlapping=overlapping)


def _row_span(Qt, yc, size):
    """First and last texel column whose centre lies in each triangle at row height ``yc``."""
    x0, y0 = Qt[:, :, 0], Qt[:, :, 1]
    x1, y1 = np.roll(x0, -1, axis=1), np.roll(y0, -1, axis=1)
    c = yc[:, None]
    lo, hi = np.minimum(y0, y1), np.maximum(y0, y1)
    spans = (lo <= c) & (c <= hi)
    dy = y1 - y0
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(dy != 0, x0 + (c - y0) / dy * (x1 - x0), x0)
    # a horizontal edge at the row's height contributes both its ends
    flat = spans & (dy == 0)
    xl = np.where(spans, np.where(flat, np.minimum(x0, x1), x), np.inf).min(axis=1)
    xr = np.where(spans, np.where(flat, np.maximum(x0, x1), x), -np.inf).max(axis=1)
    eps = 1e-9 * max(1, size)  # centres on an edge count (duplicates are removed later)
    i0 = np.clip(np.ceil(xl - eps), 0, size).astype(np.int64)
    i1 = np.clip(np.floor(xr + eps), -1, size - 1).astype(np.int64)
    empty = ~np.isfinite(xl)
    i1[empty] = i0[empty] - 1
    return i0, i1


def _barycentric(Qt, x, y, area2):
    a, b, c = Qt[:, 0], Qt[:, 1], Qt[:, 2]
    w0 = ((b[:, 0] - x) * (c[:, 1] - y) - (c[:, 0] - x) * (b[:, 1] - y)) / area2
    w1 = ((c[:, 0] - x) * (a[:, 1] - y) - (a[:, 0] - x) * (c[:, 1] - y)) / area2
    w = np.stack([w0, w1, 1.0 - w0 - w1], axis=1)
    w = np.clip(w, 0.0, 1.0)  # centres on an edge, within rounding
    return w / w.sum(axis=1, keepdims=True)


def dilate(values, covered, margin):
    """Extend ``values`` from the ``covered`` texels outward by ``margin`` texels.

    Each pass gives every uncovered texel that touches (8-neighbourhood) a filled texel the mean
    of its filled neighbours, and marks it filled; covered texels are never changed.

    Parameters
    ----------
    values : (H, W) or (H, W, k) float64
    covered : (H, W) bool
    margin : int
        Passes (texels of margin); 0 returns a copy.

    Returns
    -------
    values : like ``values``
    filled : (H, W) bool
        ``covered`` plus the texels reached within the margin.
    """
    margin = int(margin)
    if margin < 0:
        raise ValueError(f"margin must be >= 0 texels (got {margin})")
    out = np.array(values, dtype=np.float64)
    filled = np.array(covered, dtype=bool)
    if out.shape[:2] != filled.shape:
        raise ValueError(f"values {out.shape} and mask {filled.shape} differ in size")
    vec = out if out.ndim == 3 else out[..., None]
    H, W = filled.shape
    for _ in range(margin):
        if filled.all() or not filled.any():
            break
        w = np.pad(filled, 1).astype(np.float64)
        v = np.pad(np.where(filled[..., None], vec, 0.0), ((1, 1), (1, 1), (0, 0)))  # NaN-safe
        total = np.zeros_like(vec)
        count = np.zeros((H, W))
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dy or dx:
                    total += v[1 + dy:1 + dy + H, 1 + dx:1 + dx + W]
                    count += w[1 + dy:1 + dy + H, 1 + dx:1 + dx + W]
        new = ~filled & (count > 0)
        if not new.any():
            break
        vec[new] = total[new] / count[new, None]
        filled |= new
    return (vec if out.ndim == 3 else vec[..., 0]), filled
