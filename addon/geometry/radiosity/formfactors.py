"""Form factors by ray casting: cosine-weighted rays from every patch, counted per patch they meet.

For a ray leaving a uniformly chosen point of patch ``i`` in a cosine-weighted direction, the
probability that the first surface it meets is the front of patch ``j`` is the form factor
``F_ij = (1/A_i) ∫_i ∫_j V cos θ_i cos θ_j / (π r²) dA_j dA_i``. So ``c_ij / N`` over ``N`` rays is
an unbiased estimate, and the misses and the back faces met are the rest of the row: every
row sums to 1 exactly (:class:`Links`). The rays are the occlusion engine's
(:mod:`addon.geometry.occlusion.sampler`: Owen-scrambled Sobol directions about the normal,
turned at random per patch) and :func:`addon.geometry.occlusion.closest.closest_hit` says
which patch each meets.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..occlusion.closest import closest_hit
from ..occlusion.sampler import _directions

__all__ = ["Links", "cast_rays", "form_factors", "form_factor_steps", "patch_points", "relink_backs", "merge_links"]

BATCH = 1 << 17  # rays per batch (each batch has its own random stream: thread-order free)


@dataclass
class Links:
    """The estimated form factors, as a sparse list of ``(src, dst)`` links.

    Attributes
    ----------
    src, dst : (k,) int64
        Links from patch ``src`` to the patch ``dst`` its rays met (front side), each pair once.
    weight : (k,) float64
        ``c / N``: the estimate of ``F_src,dst``.
    count : (k,) int64
        ``c``: rays of the link (for the Poisson variance of what travels along it).
    miss, back : (p,) float64
        Fraction of each patch's rays that met nothing / a back face.
    back_src, back_dst, back_weight : (b,) arrays
        The back faces met, as links (for two-sided emitters).
    near_src, near_dst, near_point : (q,), (q,), (q, 3) arrays
        With ``near > 0``: every ray (not link) that met a front closer than ``near`` sizes of
        the patch met, and where (to re-light the hit point, :mod:`.bake`).
    rays : int
    """

    src: np.ndarray
    dst: np.ndarray
    weight: np.ndarray
    count: np.ndarray
    miss: np.ndarray
    back: np.ndarray
    rays: int
    samples: int
    back_src: np.ndarray = None
    back_dst: np.ndarray = None
    back_weight: np.ndarray = None
    near_src: np.ndarray = None
    near_dst: np.ndarray = None
    near_point: np.ndarray = None

    def row_sums(self, n):
        """(n,) float64: the sum of every row of F, misses and back faces included (1)."""
        return np.bincount(self.src, self.weight, minlength=n) + self.miss + self.back


def patch_points(rng, corners, m):
    """(p, m, 3) float64 uniform points on each triangle (stratified along the first coordinate,
    in random order: the directions are stratified by their index, and a point's place must not
    depend on its direction's)."""
    p = len(corners)
    u = rng.permuted((np.arange(m) + rng.random((p, m))) / m, axis=1)
    v = rng.random((p, m))
    s = np.sqrt(u)
    b1, b2 = s * (1 - v), s * v  # uniform on the triangle (Osada et al. 2002)
    # A + b1 (B - A) + b2 (C - A) a coordinate at a time: the same operations, 2.4x faster
    # than broadcasting (p, 1, 3) against (p, m, 1) (0.4 ms of a 16-ray Cornell box bake)
    A = corners[:, 0]
    E1, E2 = corners[:, 1] - A, corners[:, 2] - A
    out = np.empty((p, m, 3))
    for k in range(3):
        out[:, :, k] = A[:, k, None] + b1 * E1[:, k, None] + b2 * E2[:, k, None]
    return out


def cast_rays(engine, points, normals, m, seed, offset, tag=0, distances=False):
    """``m`` cosine-weighted rays from each point about its normal; the patch each meets.

    Parameters
    ----------
    engine : an occlusion engine over the patches (triangle id = patch id)
    points : (n, m, 3) or (n, 3) float64
        Ray origins (one per ray, or one per point shared by its ``m`` rays).
    normals : (n, 3) float64
        Unit normals (the hemisphere's axis).
    m : int
    seed : int
    tag : int or tuple of int
        The random stream of batch ``b`` is ``(seed, *tag, b)``.
    offset : (n,) or float
        How far along the normal the origins are moved off their surface.
    distances : bool
        Also return ``t`` (n, m) float64, the distance to the hit (inf: none).

    Returns
    -------
    prim : (n, m) int64
        Patch met (-1: nothing).
    front : (n, m) bool
        Whether its front face was met.
    d : (n, m, 3) float32
        The directions.
    """
    n = len(normals)
    prim = np.full((n, m), -1, dtype=np.int64)
    front = np.zeros((n, m), dtype=bool)
    dirs = np.empty((n, m, 3), dtype=np.float32)
    dist = np.full((n, m), np.inf) if distances else None
    per = max(1, BATCH // m)
    off = np.broadcast_to(np.asarray(offset, dtype=np.float64), (n,))

    def batch(b):
        a, z = b * per, min(n, (b + 1) * per)
        rng = np.random.default_rng([seed, *np.atleast_1d(tag).tolist(), b])
        dirs[a:z] = _directions(rng, normals[a:z].astype(np.float32), m, "sobol").T.reshape(z - a, m, 3)
        d = dirs[a:z]
        # the origins P + offset n rounded to float32 (the engine's), a coordinate at a time
        # (broadcasting (k, m, 3) against (k, 1, 3) in float64 and then casting costs 3x)
        lift = off[a:z, None] * normals[a:z]
        o = np.empty((z - a, m, 3), dtype=np.float32)
        for k in range(3):
            P = points[a:z, :, k] if points.ndim == 3 else points[a:z, k, None]
            np.add(P, lift[:, k, None], out=o[:, :, k])
        hit, t = closest_hit(engine, o.reshape(-1, 3), d.reshape(-1, 3), split=single)
        hit = hit.reshape(z - a, m)
        if dist is not None:
            dist[a:z] = t.reshape(z - a, m)
        prim[a:z] = hit
        met = hit >= 0
        face = np.einsum("ijk,ijk->ij", engine.normal[np.where(met, hit, 0)], d)
        front[a:z] = met & (face < 0)

    jobs = range((n + per - 1) // per)
    single = len(jobs) == 1  # one batch on this thread: its hits may use the engine's threads
    if engine.parallel and engine.threads > 1 and len(jobs) > 1:
        with ThreadPoolExecutor(max_workers=engine.threads, thread_name_prefix="advgfx-radiosity") as pool:
            list(pool.map(batch, jobs))
    else:
        for b in jobs:
            batch(b)
    return (prim, front, dirs, dist) if distances else (prim, front, dirs)


def form_factors(engine, patches, samples, seed=0, offset=1e-5, side=1.0, tag=0):
    """:class:`Links` of ``samples`` rays from every patch (``side=-1``: from its back)."""
    steps = form_factor_steps(engine, patches, samples, seed, offset, side, tag)
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            return stop.value


def form_factor_steps(engine, patches, samples, seed=0, offset=1e-5, side=1.0, tag=0, rows=None, near=0.0,
                      back_of=None):
    """Generator form of :func:`form_factors` over the patches ``rows`` (default: all): yields
    the fraction done after every ~``4 BATCH`` rays, returns the :class:`Links` (with the near
    hits when ``near > 0``). ``back_of`` ((q,) int64, the engine's triangles): the patch that
    is the back side of each (-1: none); a ray meeting that back links to it."""
    p, m = len(patches), int(samples)
    rows = np.arange(p) if rows is None else np.asarray(rows, dtype=np.int64)
    off = np.broadcast_to(np.asarray(offset, dtype=np.float64), (p,))
    keys, bkeys, miss, back = [], [], np.zeros(p), np.zeros(p)
    near_parts = []
    size = np.sqrt(patches.area)
    per = max(1, 4 * BATCH // m)
    for c, a in enumerate(range(0, len(rows), per)):
        r = rows[a:a + per]
        rng = np.random.default_rng([seed, tag, 1 << 30, c])
        points = patch_points(rng, patches.corners[r], m)
        got = cast_rays(engine, points, patches.normal[r] * side, m, seed, off[r], (tag, c), distances=near > 0)
        prim, front = got[0], got[1]
        met = prim >= 0
        src = np.repeat(r, m).reshape(len(r), m)
        if near > 0:
            d, t = got[2], got[3]
            close = front & (t < near * size[np.where(met, prim, 0)])
            o = points + (off[r, None] * patches.normal[r] * side)[:, None, :]
            near_parts.append((src[close], prim[close], o[close] + t[close][:, None] * d[close]))
        keys.append(src[front] * p + prim[front])
        onback = met & ~front
        if back_of is not None:
            bid = back_of[np.where(onback, prim, 0)]
            to_back = onback & (bid >= 0)
            keys.append(src[to_back] * p + bid[to_back])
            onback &= ~to_back
        bkeys.append(src[onback] * p + prim[onback])
        miss[r] = (~met).sum(axis=1) / m
        back[r] = onback.sum(axis=1) / m
        yield min(1.0, (a + len(r)) / max(1, len(rows)))
    key, count = np.unique(np.concatenate(keys) if keys else np.zeros(0, np.int64), return_counts=True)
    bkey, bcount = np.unique(np.concatenate(bkeys) if bkeys else np.zeros(0, np.int64), return_counts=True)
    links = Links(src=key // p, dst=key % p, weight=count / m, count=count, miss=miss, back=back,
                  rays=len(rows) * m, samples=m, back_src=bkey // p, back_dst=bkey % p, back_weight=bcount / m)
    if near > 0:
        links.near_src, links.near_dst, links.near_point = (
            np.concatenate(x) if near_parts else np.zeros((0,) + shape)
            for x, shape in zip(zip(*near_parts) if near_parts else ((), (), ()), ((), (), (3,))))
    return links


def relink_backs(links, back_of, p):
    """``links`` (of the front patches) over ``p`` patches, the back sides ``back_of`` maps to
    added: a ray that met a mapped back face becomes a link to that back side."""
    n = len(links.miss)
    bid = back_of[links.back_dst]
    to = bid >= 0
    src = np.concatenate([links.src, links.back_src[to]])
    dst = np.concatenate([links.dst, bid[to]])
    count = np.concatenate([links.count, np.rint(links.back_weight[to] * links.samples).astype(np.int64)])
    back = links.back.copy()
    np.subtract.at(back, links.back_src[to], links.back_weight[to])
    pad = np.zeros(p - n)
    out = Links(src=src, dst=dst, weight=count / links.samples, count=count, miss=np.concatenate([links.miss, pad]),
                back=np.concatenate([np.maximum(back, 0.0), pad]), rays=links.rays, samples=links.samples,
                back_src=links.back_src[~to], back_dst=links.back_dst[~to], back_weight=links.back_weight[~to],
                near_src=links.near_src, near_dst=links.near_dst, near_point=links.near_point)
    return out


def merge_links(a, b):
    """The links of two passes over disjoint source patches (the same patch count)."""
    cat = lambda x, y: None if x is None or y is None else np.concatenate([x, y])  # noqa: E731
    return Links(src=cat(a.src, b.src), dst=cat(a.dst, b.dst), weight=cat(a.weight, b.weight),
                 count=cat(a.count, b.count), miss=a.miss + b.miss, back=a.back + b.back, rays=a.rays + b.rays,
                 samples=a.samples, back_src=cat(a.back_src, b.back_src), back_dst=cat(a.back_dst, b.back_dst),
                 back_weight=cat(a.back_weight, b.back_weight), near_src=cat(a.near_src, b.near_src),
                 near_dst=cat(a.near_dst, b.near_dst), near_point=cat(a.near_point, b.near_point))
