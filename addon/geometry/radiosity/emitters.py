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

from ..occlusion.sampler import _sampler_of, _square_points

__all__ = ["EmitterSampler"]

SMALL = 0.25  # light sampling when the emitters cover less than this share of the area


class EmitterSampler:
    """Power-proportional sampling of the emissive patches (unit-box coordinates)."""

    def __init__(self, patches, emission):
        self.index = np.flatnonzero(emission.any(axis=1))
        weight = patches.area[self.index] * emission[self.index].sum(axis=1)
        self.cdf = np.cumsum(weight) / weight.sum() if len(weight) else np.zeros(0)
        self.prob = weight / weight.sum() if len(weight) else np.zeros(0)
        self.corners = patches.corners[self.index]
        self.normal = patches.normal[self.index]
        self.area = patches.area[self.index]
        self.emission = emission[self.index]

    def __len__(self):
        return len(self.index)

    @classmethod
    def worth_it(cls, patches, emission):
        """Whether the emitters are small enough for light sampling to pay (else the rays see them)."""
        lit = patches.area[emission.any(axis=1)].sum()
        return 0 < lit < SMALL * patches.area.sum()

    def incident(self, engine, P, N, k, rng, block=1 << 19):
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
        u1, u2 = (_square_points(rng, n, k, _sampler_of("sobol", k)).astype(np.float64) + 1.0) / 2.0
        e = np.minimum(np.searchsorted(self.cdf, u1 * self.cdf[-1], side="right"), len(self.cdf) - 1)
        lo = np.where(e > 0, self.cdf[np.maximum(e - 1, 0)], 0.0)
        u1 = np.clip((u1 * self.cdf[-1] - lo) / np.maximum(self.cdf[e] - lo, 1e-300), 0.0, 1.0)  # reused
        s, v = np.sqrt(u1)[..., None], u2[..., None]
        C = self.corners[e]  # (n, k, 3, 3)
        Q = C[..., 0, :] + s * (1 - v) * (C[..., 1, :] - C[..., 0, :]) + s * v * (C[..., 2, :] - C[..., 0, :])
        o = P + N * 1e-5
        D = Q - o[:, None, :]
        r = np.sqrt(np.einsum("ijk,ijk->ij", D, D))
        D /= np.maximum(r, 1e-300)[..., None]
        cos = np.einsum("ik,ijk->ij", N, D)
        cos_e = np.abs(np.einsum("ijk,ijk->ij", self.normal[e], D))
        f = np.where(cos > 0, cos * cos_e / np.maximum(r, 1e-300) ** 2, 0.0) * self.area[e] / (math.pi * self.prob[e])
        ok = f > 0
        rows = np.broadcast_to(o[:, None, :], D.shape)
        ok[ok] = ~engine.occluded(rows[ok], D[ok], r[ok] * (1 - 1e-4))
        x = np.where(ok, f, 0.0)[..., None] * self.emission[e]  # (n, k, 3)
        mean = x.mean(axis=1)
        var = x.var(axis=1, ddof=1) / k if k > 1 else np.zeros_like(mean)
        return mean, var
