"""A uniform spatial hash of axis-aligned boxes, queried by points with a reach.

Used so that each finite-support source is only evaluated where it can reach: a source is
registered in every bucket its box (grown by the query reach ``r``) overlaps, so every box that
comes within ``r`` of a point is listed in that point's bucket. Built once per reach and reused.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BoxHash"]

_MAX_REGISTRATIONS = 4_000_000


class BoxHash:
    """Buckets of boxes ``[lo[i], hi[i]]``.

    Parameters
    ----------
    lo, hi : (k, 3) float64
        Box corners.
    bucket : float
        Preferred bucket edge; grown (doubled) until the registrations fit in memory.
    reach : float
        Queries find every box within this distance (max norm) of the query point.

    Examples
    --------
    >>> h = BoxHash(np.zeros((1, 3)), np.ones((1, 3)), bucket=0.5, reach=0.0)
    >>> h.candidates(np.array([[0.2, 0.2, 0.2], [3.0, 3.0, 3.0]]))
    (array([0]), array([0]))
    """

    def __init__(self, lo, hi, bucket, reach=0.0):
        lo = np.asarray(lo, dtype=np.float64) - reach
        hi = np.asarray(hi, dtype=np.float64) + reach
        self.k = len(lo)
        self.origin = lo.min(axis=0) if self.k else np.zeros(3)
        extent = (hi.max(axis=0) - self.origin) if self.k else np.ones(3)
        bucket = max(float(bucket), float(extent.max()) / 2 ** 20, 1e-300)
        while True:
            self.dims = np.floor(extent / bucket).astype(np.int64) + 1
            i0 = np.floor((lo - self.origin) / bucket).astype(np.int64)
            i1 = np.floor((hi - self.origin) / bucket).astype(np.int64)
            counts = np.prod(i1 - i0 + 1, axis=1)
            if counts.sum() <= _MAX_REGISTRATIONS:
                break
            bucket *= 2.0
        self.bucket = bucket
        src = np.repeat(np.arange(self.k), counts)
        # local offsets of each registration inside its source's bucket range
        start = np.repeat(np.cumsum(counts) - counts, counts)
        local = np.arange(counts.sum()) - start
        span = (i1 - i0 + 1)[src]
        ix = i0[src, 0] + local % span[:, 0]
        iy = i0[src, 1] + (local // span[:, 0]) % span[:, 1]
        iz = i0[src, 2] + local // (span[:, 0] * span[:, 1])
        keys = self._key(ix, iy, iz)
        order = np.argsort(keys, kind="stable")
        self.keys = keys[order]
        self.sources = src[order]

    def _key(self, ix, iy, iz):
        return ix + self.dims[0] * (iy + self.dims[1] * iz)

    def candidates(self, P):
        """Pairs ``(point, box)`` for every box registered in each point's bucket.

        Parameters
        ----------
        P : (n, 3) float64

        Returns
        -------
        point, box : (m,) int64
            A superset of the boxes within ``reach`` of each point; no pair repeats.
        """
        P = np.asarray(P, dtype=np.float64)
        idx = np.floor((P - self.origin) / self.bucket).astype(np.int64)
        ok = ((idx >= 0) & (idx < self.dims)).all(axis=1)
        keys = np.where(ok, self._key(idx[:, 0], idx[:, 1], idx[:, 2]), -1)
        a = np.searchsorted(self.keys, keys, "left")
        b = np.searchsorted(self.keys, keys, "right")
        counts = np.where(ok, b - a, 0)
        total = int(counts.sum())
        point = np.repeat(np.arange(len(P)), counts)
        first = np.repeat(a - (np.cumsum(counts) - counts), counts)
        return point, self.sources[first + np.arange(total)]
