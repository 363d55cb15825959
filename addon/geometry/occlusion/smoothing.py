"""Texel AO through its neighbours: a local quadratic fit over a window of the same surface.

A texel's AO is a smooth function of its position almost everywhere, and its neighbours were
sampled independently, so the value of a local fit of the neighbourhood at the texel has less
noise than the texel alone (Savitzky and Golay's filter, here on the 2-D image with an
arbitrary mask; the sparse-sampling-plus-interpolation idea of irradiance caching with every
texel a sample). For each texel:

- the window: the texels within ``radius`` (default 2: 5 x 5) that are baked, lie on the same
  piece of surface (their world position where the texel's footprint ``dP/dx, dP/dy`` predicts
  it, within half a texel step per step: another island mapped beside it is far away in 3-D),
  and whose normals agree (``cos >= 0.95``: flat-shaded creases are not smoothed over);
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
bench's ``--honesty``). A full 5 x 5 window has ``sum w^2 = 27/175 = 0.154``: 0.39x the
standard error of the texel alone, i.e. a sixth of the rays for the same noise.
"""

from __future__ import annotations

import numpy as np

__all__ = ["smooth_texels"]

CHUNK = 1 << 16  # texels per batch (the window arrays are (CHUNK, (2r+1)^2))
NORMAL_COS = 0.95
RIDGE = 1e-9


def _basis(radius):
    """(W, 2) window offsets (dx, dy) and (W, 6) their monomials 1, x, y, x^2, xy, y^2."""
    r = np.arange(-radius, radius + 1)
    dy, dx = np.meshgrid(r, r, indexing="ij")
    o = np.stack([dx.ravel(), dy.ravel()], axis=1).astype(np.int64)
    x, y = o[:, 0].astype(np.float64), o[:, 1].astype(np.float64)
    return o, np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)


def smooth_texels(index, size, ao, var, P, N, dP, radius=2):
    """Fitted AO of every texel from its window (module docstring), where it is better and fits.

    Parameters
    ----------
    index : (k,) int64
        Texel indices ``row * size + column`` (as :class:`.texels.Texels`).
    size : int
    ao, var : (k,) float64
        The texels' estimates and their variances (standard error squared).
    P, N : (k, 3) float64
        World position and unit shading normal of every texel centre.
    dP : (k, 2, 3) float64
        dP/dx, dP/dy per texel (a step of one texel in the image).
    radius : int

    Returns
    -------
    ao, var : (k,) float64
        Fitted where ``smoothed``, else the input.
    smoothed : (k,) bool
    """
    index = np.asarray(index, dtype=np.int64)
    ao, var = np.asarray(ao, dtype=np.float64), np.asarray(var, dtype=np.float64)
    k = len(index)
    out_ao, out_var, smoothed = ao.copy(), var.copy(), np.zeros(k, dtype=bool)
    if k == 0 or radius < 1:
        return out_ao, out_var, smoothed
    lookup = np.full(size * size, -1, dtype=np.int64)
    lookup[index] = np.arange(k)
    offsets, X = _basis(radius)
    full_inv = np.linalg.inv(X.T @ X)
    # a texel whose rays all agreed reports 0: a small floor keeps the residual test defined
    floor = np.maximum(var, 1e-8)
    row, col = index // size, index % size
    for s in range(0, k, CHUNK):
        i = np.arange(s, min(k, s + CHUNK))
        r, c = row[i, None] + offsets[None, :, 1], col[i, None] + offsets[None, :, 0]
        inside = (r >= 0) & (r < size) & (c >= 0) & (c < size)
        j = np.where(inside, lookup[np.clip(r, 0, size - 1) * size + np.clip(c, 0, size - 1)], -1)
        M = j >= 0
        jj = np.where(M, j, 0)
        # the same surface: where the footprint predicts the neighbour, within half a step per step
        pred = offsets[None, :, 0, None] * dP[i, None, 0] + offsets[None, :, 1, None] * dP[i, None, 1]
        miss = np.linalg.norm(P[jj] - P[i, None] - pred, axis=2)
        step = np.linalg.norm(dP[i], axis=2).max(axis=1)  # (c,)
        reach = np.abs(offsets).max(axis=1)[None, :] * step[:, None]
        M &= (miss <= 0.5 * reach + 1e-12) & ((N[jj] * N[i, None]).sum(axis=2) >= NORMAL_COS)
        Mf = M.astype(np.float64)
        Y, S = np.where(M, ao[jj], 0.0), np.where(M, floor[jj], 0.0)
        full = M.all(axis=1)
        Ainv = np.empty((len(i), 6, 6))
        Ainv[full] = full_inv
        part = ~full
        if part.any():
            A = np.einsum("cj,jk,jl->ckl", Mf[part], X, X)
            A += RIDGE * np.eye(6)
            Ainv[part] = np.linalg.inv(A)
        # centre weights w_j = m_j x_j . A^-1 e0; coefficients beta = A^-1 X^T M y
        w = Mf * (X @ Ainv[:, :, 0].T).T
        beta = np.einsum("ckl,jl,cj->ck", Ainv, X, Mf * Y)
        est = beta[:, 0]
        fvar = (w * w * S).sum(axis=1)
        resid = Mf * (Y - beta @ X.T)
        rss = (resid * resid).sum(axis=1)
        hat = Mf * np.einsum("jk,ckl,jl->cj", X, Ainv, X)
        expected = (Mf * (1.0 - hat) * S).sum(axis=1)
        dof = Mf.sum(axis=1) - 6
        fits = rss <= (1.0 + 3.0 * np.sqrt(2.0 / np.maximum(dof, 1))) * expected
        good = (dof >= 4) & fits & (fvar < var[i]) & (np.abs(w.sum(axis=1) - 1.0) < 1e-6)
        out_ao[i[good]] = np.clip(est[good], 0.0, 1.0)
        out_var[i[good]] = fvar[good]
        smoothed[i[good]] = True
    return out_ao, out_var, smoothed
