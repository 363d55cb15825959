"""Texel AO through its neighbours: a local quadratic fit over a window of the same surface.

A texel's AO is a smooth function of its position almost everywhere, and its neighbours were
sampled independently, so the value of a local fit of the neighbourhood at the texel has less
noise than the texel alone (Savitzky and Golay's filter, here on the 2-D image with an
arbitrary mask; the sparse-sampling-plus-interpolation idea of irradiance caching with every
texel a sample). For each texel:

- the window: the texels within ``radius`` (default 3: 7 x 7) that are baked and lie on the same
  *patch* of surface as the texel (:func:`surface_patches`: triangles joined across edges whose
  two sides have the same UVs, where the shading normal is continuous - both faces smooth, or
  one polygon's triangles), so neither another island mapped beside it nor a flat-shaded
  crease is smoothed over;
- an ordinary least-squares fit ``a + b x + c y + d x^2 + e xy + f y^2`` over the window, its
  value at the texel ``a = sum_j w_j y_j``. A quadratic fits the texel *means* (docs: texel
  convention) exactly where the AO is quadratic: the footprint mean of a quadratic is the
  quadratic plus a constant ``h^2/24 (d + f)``, so fitting the means keeps the convention, and
  the bias is of fourth order in the window, not second (a box filter's ``h^2/3 Laplacian``);
- it is kept only where it is *better* and *fits*: its variance ``sum_j w_j^2 s_j^2`` (the
  texels' own reported variances; they are independent) is below the texel's own, and the
  residuals are no larger than the noise explains: ``RSS <= (1 + 3 sqrt(2 / dof)) sum_j
  (1 - H_jj) s_j^2`` (``H`` the hat matrix, ``dof`` = window size - 6; about 3 standard
  deviations of the chi-square ratio), so a kink or a step in the AO (a contact crease, a
  shadow's edge at a coarse size) leaves the texel alone. Else the texel's own value is kept.

The reported standard error of a smoothed texel is ``sqrt(sum_j w_j^2 s_j^2)``: the spread over
seeds of the fitted value (the decision to smooth depends on the data too; measured by the
bench's ``--honesty``). A full 7 x 7 window has ``sum w^2 = 0.075`` (5 x 5: 0.154): 0.27x the
standard error of the texel alone, i.e. about a thirteenth of the rays for the same noise.
"""

from __future__ import annotations

import numpy as np

from .. import native

__all__ = ["smooth_texels", "surface_patches", "fit_kept"]

CHUNK = 1 << 15  # texels per batch (their windows are gathered: (CHUNK, 25) arrays)
RIDGE = 1e-9
RADIUS = 3  # the window is (2 RADIUS + 1)^2 texels


def surface_patches(offsets, corners, uv, triangles, sharp_faces=None):
    """(T,) int64 patch label of every triangle (corner indices ``triangles``, as
    :func:`.texels.corner_triangles`): triangles are joined across an edge when both sides give
    its two vertices the same UVs and the shading normal is continuous there (both faces
    smooth, or the same face). Labels are the smallest triangle index of the patch."""
    offsets, corners = np.asarray(offsets, dtype=np.int64), np.asarray(corners, dtype=np.int64)
    triangles = np.asarray(triangles, dtype=np.int64)
    T = len(triangles)
    face = np.searchsorted(offsets, triangles[:, 0], side="right") - 1
    flat = np.zeros(T, dtype=bool) if sharp_faces is None else np.asarray(sharp_faces, dtype=bool)[face]
    a = triangles.reshape(-1)
    b = np.roll(triangles, -1, axis=1).reshape(-1)
    va, vb = corners[a], corners[b]
    swap = va > vb
    lo, hi = np.where(swap, b, a), np.where(swap, a, b)  # corners, ordered by vertex
    uvs = np.asarray(uv, dtype=np.float64)
    key = np.column_stack([corners[lo], corners[hi], uvs[lo], uvs[hi]])
    order = np.lexsort(key.T[::-1])
    key = key[order]
    same = (key[1:] == key[:-1]).all(axis=1)
    e0, e1 = order[:-1][same] // 3, order[1:][same] // 3  # triangles on both sides
    join = (face[e0] == face[e1]) | ~(flat[e0] | flat[e1])
    e0, e1 = e0[join], e1[join]
    label = np.arange(T, dtype=np.int64)
    while len(e0):
        low = np.minimum(label[e0], label[e1])
        before = label.copy()
        np.minimum.at(label, e0, low)
        np.minimum.at(label, e1, low)
        label = label[label]  # pointer jumping
        if np.array_equal(label, before):
            break
    return label


def _basis(radius):
    """(W, 2) window offsets (dx, dy) and (W, 6) their monomials 1, x, y, x^2, xy, y^2."""
    r = np.arange(-radius, radius + 1)
    dy, dx = np.meshgrid(r, r, indexing="ij")
    o = np.stack([dx.ravel(), dy.ravel()], axis=1).astype(np.int64)
    x, y = o[:, 0].astype(np.float64), o[:, 1].astype(np.float64)
    return o, np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)


def fit_kept(var, fvar, rss, expected, dof, wsum):
    """Where a local fit replaces the sample (texel, vertex): better (its variance ``fvar`` below
    the sample's ``var``), fits (the residual sum of squares ``rss`` within ~3 standard
    deviations of the chi-square ratio of what the noise gives, ``expected`` = sum (1 - h_jj)
    s_j), enough neighbours (``dof`` = window - 6 >= 4), weights that sum to 1. Also the
    radiosity vertex fit's rule (:mod:`..radiosity.smoothing`)."""
    fits = rss <= (1.0 + 3.0 * np.sqrt(2.0 / np.maximum(dof, 1))) * expected
    return (dof >= 4) & fits & (fvar < var) & (np.abs(wsum - 1.0) < 1e-6)


def smooth_texels(index, size, ao, var, patch, radius=None, samples=None):
    """Fitted AO of every texel from its window (module docstring), where it is better and fits.

    Parameters
    ----------
    index : (k,) int64
        Texel indices ``row * size + column`` (as :class:`.texels.Texels`).
    size : int
    ao, var : (k,) float64
        The texels' estimates and their variances (standard error squared).
    patch : (k,) int64
        The surface patch of every texel (:func:`surface_patches` of its triangle).
    radius : int
        The window is ``(2 radius + 1)^2`` texels (default ``RADIUS``).
    samples : (k,) int, optional
        Rays per texel: a texel that reports no spread (all its rays agreed) then counts with
        the variance of half a ray, ``(0.5 / n)^2``.

    Returns
    -------
    ao, var : (k,) float64
        Fitted where ``smoothed``, else the input.
    smoothed : (k,) bool

    Texels whose whole window is on their patch take the fixed Savitzky-Golay weights (one
    matrix product per batch); the others a least-squares fit of their own mask.
    """
    radius = RADIUS if radius is None else int(radius)
    index = np.asarray(index, dtype=np.int64)
    ao, var = np.asarray(ao, dtype=np.float64), np.asarray(var, dtype=np.float64)
    k = len(index)
    out_ao, out_var, smoothed = ao.copy(), var.copy(), np.zeros(k, dtype=bool)
    if k == 0 or radius < 1:
        return out_ao, out_var, smoothed
    offsets, X = _basis(radius)
    n = len(X)
    G = np.linalg.inv(X.T @ X)
    wc = X @ G[:, 0]  # the full window's centre weights
    hat = (X @ G * X).sum(axis=1)
    # per window variance: sum w^2 s, and the residual's expectation sum (1 - h) s
    KS = np.column_stack([wc * wc, 1.0 - hat])
    XX = (X[:, :, None] * X[:, None, :]).reshape(n, 36)
    # a texel whose rays all agreed reports 0, which says nothing of its spread: it counts as
    # half a ray's worth, (0.5 / n)^2 (the adaptive rule), in the window and against the fit
    floor = np.maximum(var, 1e-12) if samples is None else np.where(
        var > 0, var, (0.5 / np.maximum(np.asarray(samples, dtype=np.float64), 1.0)) ** 2)
    images = [_grid(index, size, v, f) for v, f in ((np.asarray(patch, dtype=np.int64), -1), (ao, 0.0), (floor, 0.0))]
    if native.available():  # the same steps in C, one texel at a time (~100x faster)
        fit, fvar, smoothed = native.sm_smooth(size, radius, index, *images, floor, G, RIDGE)
        return fit, np.where(smoothed, fvar, var), smoothed
    views = [np.lib.stride_tricks.sliding_window_view(np.pad(im, radius, constant_values=f),
                                                      (2 * radius + 1,) * 2)
             for im, f in zip(images, (-1, 0.0, 0.0))]
    row, col = index // size, index % size
    for s in range(0, k, CHUNK):  # (timed)
        i = np.arange(s, min(k, s + CHUNK))
        Pw, Yw, Sw = (v[row[i], col[i]].reshape(len(i), n) for v in views)
        M = Pw == Pw[:, n // 2, None]
        full = M.all(axis=1)
        est, fvar, rss, expected = (np.empty(len(i)) for _ in range(4))
        dof, wsum = np.full(len(i), n - 6.0), np.full(len(i), wc.sum())
        # whole windows on the patch: the fixed weights; RSS = y.y - (X^T y)^T G (X^T y)
        f = np.flatnonzero(full)
        m = Yw[f] @ X  # the moments X^T y
        est[f] = m @ G[:, 0]
        rss[f] = np.einsum("cj,cj->c", Yw[f], Yw[f]) - np.einsum("ck,kl,cl->c", m, G, m)
        fvar[f], expected[f] = (Sw[f] @ KS).T
        # the others: a least-squares fit of the window's own mask
        p = np.flatnonzero(~full)
        if len(p):
            Mf = M[p].astype(np.float64)
            Yp, Sp = Yw[p] * Mf, Sw[p] * Mf
            Ainv = np.linalg.inv((Mf @ XX).reshape(-1, 6, 6) + RIDGE * np.eye(6))
            w = Mf * (X @ Ainv[:, :, 0].T).T
            beta = np.matmul(Ainv, (Yp @ X)[:, :, None])[:, :, 0]
            resid = Mf * (Yp - beta @ X.T)
            h = Mf * (np.matmul(X[None], Ainv) * X[None]).sum(axis=2)
            est[p], fvar[p] = beta[:, 0], (w * w * Sp).sum(axis=1)
            rss[p], expected[p] = (resid * resid).sum(axis=1), ((1.0 - h) * Sp).sum(axis=1)
            dof[p], wsum[p] = Mf.sum(axis=1) - 6, w.sum(axis=1)
        good = fit_kept(floor[i], fvar, rss, expected, dof, wsum)
        out_ao[i[good]], out_var[i[good]], smoothed[i[good]] = np.clip(est[good], 0, 1), fvar[good], True
    return out_ao, out_var, smoothed


def _grid(index, size, values, fill):
    out = np.full(size * size, fill, dtype=np.asarray(values).dtype)
    out[index] = values
    return out.reshape(size, size)
