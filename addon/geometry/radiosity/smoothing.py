"""Vertex radiosity through its neighbours: a local quadratic fit over a patch of the same sheet.

The AO image target's idea (:mod:`..occlusion.smoothing`, Savitzky and Golay's filter with a
chi-square check) on a mesh instead of an image. A vertex's gathered radiance is Monte Carlo
noise over a field that is smooth almost everywhere, and its neighbours were gathered with rays
of their own, so the value at the vertex of a least-squares fit of its neighbourhood has less
noise than the vertex alone. For each vertex:

- what is fitted is the *incident* light ``(L - E) / ρ`` per channel (the gather's ``L = E + ρ
  (...)``): the emission is exact and has steps (a lamp's border), the reflectance has steps
  (a texture, a material boundary), the light arriving is continuous across both;
- the neighbourhood: the vertices within ``rings`` face rings (vertices sharing a face), reached
  through pairs of a face whose vertex normals agree within ``JOIN_ANGLE`` (one sheet: a crease
  of a single mesh, whose vertices carry a mean normal and a different hemisphere, cuts it; other
  objects are never reached), and whose normals are within 60 degrees of the vertex's (a curved
  sheet does not fold into the window); vertices with a black channel take no part;
- the fit: ``a + b u + c v + d u^2 + e uv + f v^2`` by ordinary least squares in the vertex's
  tangent plane (coordinates scaled to the window's size), the estimate ``a = sum_j w_j y_j``;
  kept per channel by :func:`..occlusion.smoothing.fit_kept` (less variance than the vertex,
  residuals within about three standard deviations of the chi-square the noise explains, enough
  degrees of freedom), so a step or a kink (a shadow's edge) keeps the vertex's own value;
  its variance is scaled by Birge's ratio ``RSS / sum (1 - h_jj) s_j`` where that is above 1
  (the misfit the check let through counts in the reported error);
- a vertex whose window lies on one side of it (its mean farther than ``MAX_OFFSET`` of the
  window's radius: a sheet's border, e.g. a wall's edge along a room's crease) keeps its own
  value: the fit would extrapolate there, where the light into a corner bends fastest and
  not as a quadratic. Before this rule the Cornell box's border vertices came out biased
  beyond their reported error against Cycles (``z^2`` 1.51 at 64 rays, 3% over 9; after,
  1.11 and 1.1%; unsmoothed 0.92 and 0.6%).

Why equal weights, not the inverse of each vertex's variance: at 16-64 rays those variances are
estimates with a spread of their own that grows with the value (a brighter vertex reports more
noise), so inverse-variance weights pull the fit towards the darker neighbours (a bias), while
the variances still enter where they are exact to first order: the fit's own variance
``sum_j w_j^2 s_j`` (the reported standard error of a smoothed vertex) and the chi-square check.
On a quad grid the 2-ring window is 5 x 5 vertices (``sum w^2 = 0.154``: the standard error
0.39x the vertex's). Wider windows fit worse on the bench's Cornell box (13 x 13 vertices a
wall; measured before the one-sided rule): 3 rings (7 x 7) are kept at fewer vertices and leave
more error (0.0034 against 0.0032 at 16 rays, 0.0017 against 0.0015 at 64), 3 rings where they
fit and 2 elsewhere no better at 16 rays and worse above (a window that passes the check by
chance carries its bias). On that box (4 seeds, against a 2,048-sample Cycles bake) the error
falls 0.0056 -> 0.0036 at 16 rays, 0.0034 -> 0.0024 at 32, 0.0021 -> 0.0016 at 64 (600 / 579 /
478 of the 845 vertices smoothed); 2.5 ms at 845 vertices with the C kernel, linear (0.35 s at
102k).

What it leaves in the error: the noise of the patches the gathers read is shared by neighbours
and not averaged out, and is not in the vertices' reported error either (it was not before:
the gather's stratified estimate overstates its own part, ~1.4x on the Cornell box, which
covers it; counting it apart over-reported the smoothed vertices, median 1.8x).
"""

from __future__ import annotations

import math

import numpy as np

from .. import native
from ..occlusion.smoothing import RIDGE, fit_kept

__all__ = ["smooth_vertices", "smooth_texel_radiance", "sheet_pairs", "RINGS"]

RINGS = 2  # face rings: 5 x 5 vertices on a quad grid (module docstring: why not wider)
JOIN_ANGLE = 30.0  # degrees: the largest angle between the normals of two vertices of a sheet
WINDOW_ANGLE = 60.0  # degrees: the largest angle between a vertex's normal and its window's
# the largest distance of a window's mean from its vertex, in the window's RMS radius: beyond it
# the window lies on one side (a sheet's border: a room's crease, where the light bends fastest)
MAX_OFFSET = 0.5


def sheet_pairs(offsets, corners, normals, usable=None):
    """CSR ``(indptr, indices)`` of the one-step neighbours of every vertex on its sheet: the
    pairs of a face (consecutive corners and the ones after them: a quad's diagonals, so a face
    ring of a quad grid is 3 x 3) whose vertex normals agree within ``JOIN_ANGLE``, both
    ``usable``.

    offsets : (F + 1,) int64, corners : (C,) int64 -- the polygons; normals : (n, 3) unit vertex
    normals; usable : (n,) bool, the vertices that take part (default all)."""
    offsets, corners = np.asarray(offsets, dtype=np.int64), np.asarray(corners, dtype=np.int64)
    N = np.asarray(normals, dtype=np.float64)
    n = len(N)
    usable = np.ones(n, bool) if usable is None else np.asarray(usable, bool)
    size = np.diff(offsets)
    face = np.repeat(np.arange(len(size)), size)
    nxt = np.arange(len(corners)) + 1
    nxt = np.where(nxt == offsets[face + 1], offsets[face], nxt)  # the next corner of the face
    a = np.concatenate([corners, corners])
    b = np.concatenate([corners[nxt], corners[nxt[nxt]]])
    keep = (a != b) & usable[a] & usable[b] & ((N[a] * N[b]).sum(axis=1) >= math.cos(math.radians(JOIN_ANGLE)))
    key = np.sort(np.concatenate([a[keep] * n + b[keep], b[keep] * n + a[keep]]))  # both ways
    key = key[np.concatenate([[True], key[1:] != key[:-1]])] if len(key) else key  # once (np.unique: 5x slower)
    return np.concatenate([[0], np.cumsum(np.bincount(key // n, minlength=n))]).astype(np.int64), key % n


def _windows(indptr, adj, N, usable, rings):
    """CSR ``(indptr, indices)`` of every usable vertex's window (itself included): the usable
    vertices within ``rings`` steps through the sheet's pairs whose normals are within
    ``WINDOW_ANGLE`` of its own (the numpy form of the C kernel's breadth-first walk)."""
    n = len(N)
    # the step's structure (numpy only: Blender ships without scipy): the sheet's pairs and each
    # usable vertex itself, as sorted keys i * n + j; a ring more is every key (i, m) joined
    # with the step's row m, reachability (each (i, j) once), not path counts
    rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
    diag = np.flatnonzero(usable).astype(np.int64)
    reach = np.unique(np.concatenate([rows * n + np.asarray(adj, dtype=np.int64), diag * n + diag]))
    s_ptr = np.concatenate([[0], np.cumsum(np.bincount(reach // n, minlength=n))]).astype(np.int64)
    s_col = reach % n
    for _ in range(int(rings) - 1):
        m = reach % n
        cnt = s_ptr[m + 1] - s_ptr[m]
        at = np.repeat(s_ptr[m] - (np.cumsum(cnt) - cnt), cnt) + np.arange(int(cnt.sum()), dtype=np.int64)
        reach = np.unique(np.repeat(reach - m, cnt) + s_col[at])
    i, j = reach // n, reach % n
    keep = usable[i] & ((N[i] * N[j]).sum(axis=1) >= math.cos(math.radians(WINDOW_ANGLE)))
    i, j = i[keep], j[keep]
    order = np.lexsort((j, i))
    return np.concatenate([[0], np.cumsum(np.bincount(i[order], minlength=n))]).astype(np.int64), j[order]


def _fit(indptr, j, V, N, y, s):
    """numpy form of ``advgfx_rs_smooth`` over the windows ``(indptr, j)``: (est, fvar, kept)."""
    n = len(V)
    count = np.diff(indptr)
    i = np.repeat(np.arange(n), count)
    # tangent coordinates of each neighbour in its centre's frame, scaled to the window's size
    t1 = np.cross(N, np.where(np.abs(N[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]]))
    t1 /= np.maximum(np.linalg.norm(t1, axis=1, keepdims=True), 1e-300)
    t2 = np.cross(N, t1)
    d = V[j] - V[i]
    u, v = (d * t1[i]).sum(axis=1), (d * t2[i]).sum(axis=1)
    h = np.sqrt(np.bincount(i, weights=u * u + v * v, minlength=n) / np.maximum(count, 1))
    h = np.where(h > 0, h, 1.0)[i]
    u, v = u / h, v / h
    X = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=1)  # (nnz, 6)
    rows = count > 0
    start = indptr[:-1][rows]

    def per_vertex(values):  # sums over each vertex's window
        out = np.zeros((n,) + values.shape[1:])
        if len(start):
            out[rows] = np.add.reduceat(values, start, axis=0)
        return out

    A = per_vertex((X[:, :, None] * X[:, None, :]).reshape(-1, 36)).reshape(n, 6, 6) + RIDGE * np.eye(6)
    off = np.hypot(np.bincount(i, weights=u, minlength=n), np.bincount(i, weights=v, minlength=n))
    fit = (count >= 10) & (off <= MAX_OFFSET * count)  # one-sided windows would extrapolate
    Ainv = np.zeros((n, 6, 6))
    Ainv[fit] = np.linalg.inv(A[fit])
    Ai = Ainv[i]
    w = np.einsum("ck,ck->c", X, Ai[:, :, 0])  # the centre's weights: e0^T A^-1 x_j
    lev = np.einsum("ck,ckl,cl->c", X, Ai, X)  # the hat matrix's diagonal
    beta = np.einsum("vkl,vlc->vkc", Ainv, per_vertex(X[:, :, None] * y[j][:, None, :]))  # (n, 6, 3)
    resid = y[j] - np.einsum("ck,ckm->cm", X, beta[i])
    rss, expected = per_vertex(resid * resid), per_vertex((1.0 - lev)[:, None] * s[j])
    # the fit's variance, scaled by its residuals' excess over the noise (Birge's ratio)
    fvar = per_vertex(w[:, None] ** 2 * s[j]) * np.maximum(np.divide(rss, expected, out=np.ones_like(rss),
                                                                     where=expected > 0), 1.0)
    kept = fit[:, None] & fit_kept(s, fvar, rss, expected, (count - 6.0)[:, None], per_vertex(w)[:, None])
    return beta[:, 0, :], fvar, kept


def smooth_vertices(V, offsets, corners, normals, radiance, stderr, rho, emission, rings=RINGS):
    """The fitted radiance of every vertex (module docstring), per channel where it is kept.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    offsets, corners : the polygons ((F + 1,), (C,) int64).
    normals : (n, 3) float64
        The vertex normals the gather used.
    radiance, stderr : (n, 3) float64
        The gathered outgoing radiance and its standard error.
    rho, emission : (n, 3) float64
        The vertex's reflectance and emitted radiance (as the gather's ``L = E + ρ (...)``).
    rings : int

    Returns
    -------
    radiance, stderr : (n, 3) float64
        Fitted (its spread ``sqrt(sum w^2 s)``, scaled by Birge's ratio where the residuals exceed
        the noise) where ``smoothed``, else the input.
    smoothed : (n, 3) bool

    The native kernel (``advgfx_rs_smooth``) walks the windows and fits them one vertex at a
    time (~0.1 ms at 845 vertices); the numpy form builds them as sparse matrix powers.
    """
    V = np.asarray(V, dtype=np.float64)
    L, err = np.asarray(radiance, dtype=np.float64), np.asarray(stderr, dtype=np.float64)
    rho, E = np.asarray(rho, dtype=np.float64), np.asarray(emission, dtype=np.float64)
    out_L, out_err, smoothed = L.copy(), err.copy(), np.zeros(L.shape, bool)
    usable = (rho > 1e-6).all(axis=1) & np.isfinite(L).all(axis=1) & np.isfinite(err).all(axis=1)
    if len(V) == 0 or int(rings) < 1 or not usable.any():
        return out_L, out_err, smoothed
    N = np.asarray(normals, dtype=np.float64)
    N = N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)
    indptr, adj = sheet_pairs(offsets, corners, N, usable)
    rho_safe = np.where(usable[:, None], rho, 1.0)
    y, s = (L - E) / rho_safe, (err / rho_safe) ** 2  # the incident light and its variance
    if native.available():
        est, fvar, kept = native.rs_smooth(indptr, adj, int(rings), math.cos(math.radians(WINDOW_ANGLE)), MAX_OFFSET,
                                           V, N, usable, y, s, RIDGE)
    else:
        est, fvar, kept = _fit(*_windows(indptr, adj, N, usable, int(rings)), V, N, y, s)
    kept &= usable[:, None]
    fitted = E + rho * np.maximum(est, 0.0)
    out_L[kept] = fitted[kept]
    out_err[kept] = (rho * np.sqrt(np.maximum(fvar, 0.0)))[kept]
    smoothed[kept] = True
    return out_L, out_err, smoothed


def smooth_texel_radiance(texels, patch, radiance, stderr, rho, emission):
    """The image target's texels through the AO image target's fit (:func:`..occlusion.smoothing.
    smooth_texels`: a 7 x 7 window of the same surface patch, its C kernel), per channel on the
    incident light ``(L - E) / ρ`` as :func:`smooth_vertices`; returns (radiance, stderr,
    smoothed (k, 3) bool).

    That fit clips its value to [0, 1] (AO), so each channel goes in divided by its largest
    texel (the fit is linear and its checks are scale free: the same fit, clipped to [0, max]);
    a texel with a black channel is a patch of its own (never in a window)."""
    from ..occlusion.smoothing import smooth_texels

    L, err = np.asarray(radiance, dtype=np.float64), np.asarray(stderr, dtype=np.float64)
    rho, E = np.asarray(rho, dtype=np.float64), np.asarray(emission, dtype=np.float64)
    out_L, out_err, smoothed = L.copy(), err.copy(), np.zeros(L.shape, bool)
    usable = (rho > 1e-6).all(axis=1) & np.isfinite(L).all(axis=1) & np.isfinite(err).all(axis=1)
    if not usable.any():
        return out_L, out_err, smoothed
    label = np.where(usable, np.asarray(patch, dtype=np.int64), -2 - np.arange(len(L)))  # -1: not baked
    rho_safe = np.where(usable[:, None], rho, 1.0)
    y, s = (L - E) / rho_safe, (err / rho_safe) ** 2
    for c in range(L.shape[1]):
        top = float(np.abs(y[usable, c]).max())
        if not top > 0:
            continue
        fit, fvar, kept = smooth_texels(texels.index, texels.size, y[:, c] / top, s[:, c] / top**2, label)
        kept &= usable
        out_L[kept, c] = E[kept, c] + rho[kept, c] * fit[kept] * top
        out_err[kept, c] = rho[kept, c] * np.sqrt(fvar[kept]) * top
        smoothed[kept, c] = True
    return out_L, out_err, smoothed
