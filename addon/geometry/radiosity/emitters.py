"""Light sampling of emissive patches (next-event estimation) for the gathers.

A small emitter (a ceiling lamp) is met by few of a point's cosine-weighted rays (~3% for the
Cornell box's lamp), so the gathered direct light is noisy. Instead each point sends shadow
rays to points chosen on the emitters, an emitter ``e`` with probability ∝ its power
``A_e |E_e|``, a point uniformly on it: the incident radiance ``(1/π) ∫ E cos θ cos θ' / r² dA``
(emission two-sided, as Cycles': ``|cos θ'|``) is estimated by the mean of
``E_e cos θ cos θ' A_e / (π r² P_e)`` over the samples, unbiased, with its own spread. The
gathers then see the emitters' reflected light only (no light counted twice).

A point's ``k`` samples are stratified: the two uniforms behind each sample (the first picks
the emitter through the power CDF and, rescaled, the radial coordinate on it; the second the
other coordinate) are the first ``k`` points of the occlusion sampler's Owen-scrambled Sobol
net (``k`` a power of two; else jittered strata), scrambled anew for every point. So the
samples spread over the emitters in proportion to their power, every emitter gets its share
to within one sample, and the estimate stays unbiased (each sample is exactly uniform). On
the Cornell box at 64 samples this cuts the spread of the direct light at a vertex ~4x.
"""

from __future__ import annotations

import math

import numpy as np

from .. import native
from ..occlusion.raycast import MIN_SPLIT, _morton_order
from ..occlusion.sampler import _grid, _sampler_of, _square_points

__all__ = ["EmitterSampler", "net_variance", "strata_variance", "sample_mean"]

SMALL = 0.25  # light sampling when the emitters cover less than this share of the area


def sample_mean(x):
    """(n, c): ``x.mean(axis=1)`` of ``x`` (n, m, c), the same numbers at a quarter of the time
    (``mean`` walks the (n, m, 3) array three values at a time: 0.36 ms at 845 x 16 x 3). Both
    sum a middle axis in order, one sample after the other (``einsum``'s one-operand sum
    always; ``mean`` when that axis is not the contiguous one: c = 1 or another layout would
    take its pairwise sum, so those go to ``mean``)."""
    if x.ndim != 3 or x.shape[2] < 2 or not x.flags.c_contiguous:
        return x.mean(axis=1)
    return np.einsum("ijk->ik", x) / x.shape[1]


def strata_variance(x):
    """(n, c) variance of the mean of each row of ``x`` (n, m, c): one stratified round of ``m``
    samples, sample ``s`` in stratum ``(s // k2, s % k2)`` of the ``k1 x k2`` grid (the order of
    the occlusion sampler's jittered and Sobol points).

    The i.i.d. formula ``var / m`` ignores the stratification and overstates the error (4.5x
    on a lamp at 64 light samples, 13x at 256). Instead, as the AO bake's ``_round_variance``
    for hit counts: the strata in 2 x 2 blocks, each block's interaction contrast
    ``c = x_00 - x_01 - x_10 + x_11`` (pairs ``x_a - x_b`` when one side of the grid is odd), and
    ``var = sum c^2 / m^2``: never below the true variance in expectation (it adds the contrast
    of the strata means, which vanishes where they vary linearly across a block).
    """
    n, m = x.shape[:2]
    if m == 1:
        return np.zeros((n,) + x.shape[2:])
    k1, k2 = _grid(m)
    if k1 % 2 == 0 and k2 % 2 == 0:
        q = x.reshape((n, k1 // 2, 2, k2 // 2, 2) + x.shape[2:])
        d = q[:, :, 0, :, 0] - q[:, :, 0, :, 1] - q[:, :, 1, :, 0] + q[:, :, 1, :, 1]
    elif k2 % 2 == 0:
        q = x.reshape((n, k1, k2 // 2, 2) + x.shape[2:])
        d = q[:, :, :, 0] - q[:, :, :, 1]
    elif k1 % 2 == 0:
        q = x.reshape((n, k1 // 2, 2, k2) + x.shape[2:])
        d = q[:, :, 0] - q[:, :, 1]
    else:  # m odd: no pairing, the independent-sample formula
        return x.var(axis=1, ddof=1) / m
    return (d * d).reshape((n, -1) + x.shape[2:]).sum(axis=1) / (m * m)


def net_variance(x, u, v):
    """(n, c) variance of the mean of each row of ``x`` (n, m, c): one Owen-scrambled Sobol net
    of ``m`` samples at the points ``(u, v)`` (n, m) of the unit square, in the order of
    :func:`strata_variance` (sample ``s`` in stratum ``(s // k2, s % k2)``).

    :func:`strata_variance` is right for jittered strata, where a sample's place inside its
    stratum is independent of the others' and the integrand's slope across the stratum is
    noise. A net places them together (one per row and column of the ``m x m`` grid too), so
    the linear part of the integrand inside a 2 x 2 block of strata integrates almost exactly
    (Owen 1997: ``O(m^-3)`` for smooth integrands against jitter's ``O(m^-2)``), and the block
    contrast overstates the variance: 5x on a floor under a lamp at 64 samples. Here each
    block's four values are fitted by a plane ``a + b u + c v`` at their *actual* points and
    only the residual (one degree of freedom) counts: ``4 (w·x)² / |w|²`` per block with ``w``
    the null vector of ``[1; u; v]`` (``w = (1, -1, -1, 1)`` at the strata centres, where this
    is the block contrast again), summed over the blocks over ``m²``. Curvature and edges
    (shadows, emitter borders), which the net does not integrate better than jitter, stay.
    Grids with an odd side: :func:`strata_variance`.

    The fit needs coordinates the integrand is near linear in: :class:`EmitterSampler` passes
    where each sample fell on the emitters (in their main plane), not the net's own ``(u1,
    u2)``. In ``u1`` the integrand is bent by the triangle's square-root map (its slope is
    infinite where each emitter's share of the CDF starts) and jumps from emitter to emitter
    along their Morton order (a 2 x 2 block spans a quarter of the emitters at 64 samples),
    none of which the plane fits, though the net integrates it well. Measured against the
    spread over seeds (reported / actual), mean and worst vertex: a floor under a unit lamp
    (32 seeds) 1.29 / 1.78 / 2.45 -> 1.00 / 1.33 / 1.59 at 16 / 64 / 256 samples, worst 2.1 /
    3.6 / 5.0 -> 1.9 / 2.8 / 3.7; the Cornell box's 32-triangle lamp (16 seeds, light and
    gather) 1.49 / 1.59 -> 1.37 / 1.43 at 16 / 64 rays, worst 4.1 / 5.4 -> 3.1 / 3.4 (the walls
    under the ceiling, lit at grazing angles). Tried and dropped: ``(e + sqrt(u1'), u2)`` (fixes
    the bend, not the Morton jumps: the Cornell box unchanged), the direction to the sample in
    the point's frame (vertices under the lamp at 0.3x), a quadratic over 4 x 4 blocks (0.6x in
    the median at 256).
    """
    n, m = x.shape[:2]
    k1, k2 = _grid(m)
    if m < 4 or k1 % 2 or k2 % 2:
        return strata_variance(x)

    def corners(a):  # the four samples of every block, (0, 0), (0, 1), (1, 0), (1, 1): views
        q = a.reshape((n, k1 // 2, 2, k2 // 2, 2) + a.shape[2:])
        return q[:, :, 0, :, 0], q[:, :, 0, :, 1], q[:, :, 1, :, 0], q[:, :, 1, :, 1]

    U, W = corners(u), corners(v)

    def det(a, b, c):
        return (U[b] - U[a]) * (W[c] - W[a]) - (U[c] - U[a]) * (W[b] - W[a])

    w = det(1, 2, 3), -det(0, 2, 3), det(0, 1, 3), -det(0, 1, 2)
    ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2] + w[3] * w[3]
    flat = ww <= 1e-30  # four points on a line: the contrast at the strata centres
    if flat.any():
        w = tuple(np.where(flat, s, x) for s, x in zip((1.0, -1.0, -1.0, 1.0), w))
        ww = np.where(flat, 4.0, ww)
    X = corners(x)
    extra = (slice(None), slice(None), slice(None)) + (None,) * (x.ndim - 2)
    r = sum(wi[extra] * xi for wi, xi in zip(w, X))
    g = (4.0 / ww)[extra]
    return (g * r * r).reshape((n, -1) + x.shape[2:]).sum(axis=1) / (m * m)


def _native_samples(engine, packets, e, u1, u2, table, o, N):
    """:func:`.native.rad_light8` over the points, split across the engine's tracing threads for
    large blocks as its own ``occluded`` is (ctypes lets go of the GIL during the call)."""
    n, k = e.shape
    parts = min(getattr(engine, "threads", 1), (n * k) // MIN_SPLIT, n)
    if parts < 2:
        return native.rad_light8(*packets, e, u1, u2, table, o, N)
    pool = engine.thread_pool()
    cuts = np.linspace(0, n, parts + 1).astype(np.int64)
    jobs = [pool.submit(native.rad_light8, *packets, e[a:b], u1[a:b], u2[a:b], table, o[a:b], N[a:b])
            for a, b in zip(cuts[:-1], cuts[1:])]
    return np.concatenate([job.result() for job in jobs])


class EmitterSampler:
    """Power-proportional sampling of the emissive patches (unit-box coordinates)."""

    def __init__(self, patches, emission):
        index = np.flatnonzero(emission.any(axis=1))
        # along a Morton curve: neighbouring strata of the first uniform land on neighbouring
        # emitters, so the samples spread over the lamp and the strata contrasts stay small
        self.index = index[_morton_order(patches.corners[index].mean(axis=1))] if len(index) else index
        weight = patches.area[self.index] * emission[self.index].sum(axis=1)
        self.cdf = np.cumsum(weight) / weight.sum() if len(weight) else np.zeros(0)
        self.prob = weight / weight.sum() if len(weight) else np.zeros(0)
        self.corners = patches.corners[self.index]
        self.normal = patches.normal[self.index]
        self.area = patches.area[self.index]
        self.emission = emission[self.index]
        # one contiguous row per quantity a sample reads (corner A, edges AB and AC, normal,
        # area / (π P_e), emission): gathered column by column, no (n, k, 3, 3) temporaries
        C = self.corners
        w = self.area / (math.pi * np.maximum(self.prob, 1e-300))
        self._table = np.ascontiguousarray(np.concatenate(
            [C[:, 0].T, (C[:, 1] - C[:, 0]).T, (C[:, 2] - C[:, 0]).T, self.normal.T, w[None], self.emission.T]))

        # every emitter's corner A and edges AB, AC in the two main axes of the emitters'
        # corners (the lamp's plane when they lie in one): where a sample falls, for the
        # variance's fit (net_variance)
        X = C.reshape(-1, 3)
        axes = np.linalg.svd(X - X.mean(axis=0), full_matrices=False)[2][:2] if len(X) else np.eye(3)[:2]
        self._plane = np.concatenate([(C[:, 0] @ axes.T).T, ((C[:, 1] - C[:, 0]) @ axes.T).T,
                                      ((C[:, 2] - C[:, 0]) @ axes.T).T])  # (6, ne)

    def __len__(self):
        return len(self.index)

    @classmethod
    def worth_it(cls, patches, emission):
        """Whether the emitters are small enough for light sampling to pay (else the rays see them)."""
        lit = patches.area[emission.any(axis=1)].sum()
        return 0 < lit < SMALL * patches.area.sum()

    def incident(self, engine, P, N, k, rng, block=1 << 17):
        """(mean, variance of the mean) (n, 3) of the emitters' incident radiance at ``P`` (n, 3)
        with normals ``N``, from ``k`` shadow rays each (made and traced ``block`` at a time)."""
        n = len(P)
        mean = np.zeros((n, 3))
        var = np.zeros((n, 3))
        per = max(1, block // k)
        for a in range(0, n, per):
            z = min(n, a + per)
            mean[a:z], var[a:z] = self._block(engine, P[a:z], N[a:z], k, rng)
        return mean, var

    def _block(self, engine, P, N, k, rng):
        n = len(P)
        kind = _sampler_of("sobol", k)
        u1, u2 = (_square_points(rng, n, k, kind).astype(np.float64) + 1.0) / 2.0
        u1 *= self.cdf[-1]
        e = np.minimum(np.searchsorted(self.cdf, u1, side="right"), len(self.cdf) - 1)
        lo = np.where(e > 0, self.cdf[np.maximum(e - 1, 0)], 0.0)
        u1 -= lo
        u1 /= np.maximum(self.cdf[e] - lo, 1e-300)  # reused: uniform in [0, 1) again
        # the samples' places for the net's variance, where the integrand is smooth: on the
        # emitters (their main plane), not in the net's (u1, u2) (see net_variance)
        where = self._on_plane(e, u1, u2) if kind == "sobol" else None
        o = P + N * 1e-5
        packets = getattr(engine, "_packets", None)
        if packets is not None and getattr(engine, "back_faces", False) and native.available():
            # the same samples made and traced in C, 8 shadow rays a packet (at 16 samples the
            # numpy below is ~20 operations on (n, k) arrays for every block)
            x = _native_samples(engine, packets, e, u1, u2, self._table, o, N)
        else:
            x = self._numpy_samples(engine, o, N, e, u1, u2)
        return sample_mean(x), strata_variance(x) if where is None else net_variance(x, *where)

    def _on_plane(self, e, u1, u2):
        """(x, y) (n, k) each: the samples' points on their emitters, in the emitters' main axes."""
        s = np.sqrt(np.clip(u1, 0.0, 1.0))
        b2 = s * u2
        b1 = s - b2
        F = self._plane
        return tuple(np.take(F[i], e) + b1 * np.take(F[2 + i], e) + b2 * np.take(F[4 + i], e) for i in range(2))

    def _numpy_samples(self, engine, o, N, e, u1, u2):
        """(n, k, 3): the samples' ``f`` times emission, 0 where blocked (numpy form)."""
        n, k = e.shape
        s = np.sqrt(np.clip(u1, 0.0, 1.0))
        b2 = s * u2
        b1 = s - b2
        G = np.take(self._table, e, axis=1)  # (16, n, k): every quantity of every sample's emitter, one gather
        D = G[0:3] + b1 * G[3:6] + b2 * G[6:9] - o.T[:, :, None]  # (3, n, k): to the sample
        r2 = np.maximum(np.einsum("cnk,cnk->nk", D, D), 1e-300)
        cos = np.einsum("cn,cnk->nk", N.T, D)  # times r
        cos_e = np.abs(np.einsum("cnk,cnk->nk", G[9:12], D))  # times r
        f = np.where(cos > 0, cos * cos_e / (r2 * r2), 0.0) * G[12]
        ok = f > 0
        r = np.sqrt(r2[ok])
        dirs = (D[:, ok] / r).T
        origins = np.broadcast_to(o[:, None, :], (n, k, 3))[ok]
        ok[ok] = ~engine.occluded(origins, dirs, r * (1 - 1e-4))
        return np.moveaxis(np.where(ok, f, 0.0) * G[13:16], 0, 2)  # (n, k, 3)
