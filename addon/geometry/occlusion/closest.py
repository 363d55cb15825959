"""Closest-hit queries on the occlusion engines of :mod:`.raycast`: which triangle a ray meets first.

Occlusion ("does the segment hit anything?") is all ambient occlusion needs; radiosity needs
*which* triangle a ray meets first and how far away, to know whose radiance it brings back.
:func:`closest_hit` answers that on each engine that :func:`.raycast.make_engine` builds:

- ``embree``: Embree's ``rtcIntersect8`` through the native library (``advgfx_native`` ABI 6 on,
  when the scene was built by the direct path), else ``rtcIntersect1`` through embreex
  (``run(query='INTERSECT', output=1)``); both release the GIL, so callers may run batches on
  several threads;
- ``bvhtree``: mathutils' ``BVHTree.ray_cast`` (nearest hit, one call per ray);
- ``numpy``: the engine's own linear BVH, traversed as a wavefront with each ray's ``tfar``
  shrunk to its nearest hit so far (farther boxes are pruned, as in any closest-hit traversal).

The triangle ids index the engine's triangles (``engine.T``): the numpy and BVHTree engines drop
zero-area triangles before their build, so callers who need ids of their own input should not
pass zero-area triangles (:mod:`addon.geometry.radiosity` removes them first). Any face met,
front or back, counts (the engines must be built with ``back_faces=True``).
"""

from __future__ import annotations

import ctypes

import numpy as np

from .. import native
from .raycast import _EMBREE_C

__all__ = ["closest_hit"]

SPLIT = 1 << 12  # rays per thread from which ``closest_hit(split=True)`` uses the engine's threads


def closest_hit(engine, origins, directions, tfar=np.inf, split=False):
    """The first triangle each ray ``origins + t directions``, ``0 < t <= tfar``, meets.

    Parameters
    ----------
    engine : an engine of :func:`addon.geometry.occlusion.raycast.make_engine` (``back_faces=True``)
    origins, directions : (k, 3) float
        Directions of unit length.
    tfar : float or (k,) float
    split : bool
        Split the rays across the engine's tracing threads (native packets only, at least
        ``SPLIT`` rays a thread): for a caller that traces one batch on one thread (a small
        scene's round); callers already running batches on several threads leave it off.

    Returns
    -------
    prim : (k,) int64
        Index into ``engine.T`` of the triangle met first, -1 where the ray meets nothing.
    t : (k,) float64
        Its distance along the ray (``inf`` where nothing is met).

    Examples
    --------
    >>> eng = make_engine(V, T, "embree")            # doctest: +SKIP
    >>> prim, t = closest_hit(eng, o, d)              # doctest: +SKIP
    """
    if not engine.back_faces:
        raise ValueError("closest_hit needs an engine built with back_faces=True")
    k = len(origins)
    prim = np.full(k, -1, dtype=np.int64)
    dist = np.full(k, np.inf)
    if k == 0 or engine.n_triangles == 0:
        return prim, dist
    tf = np.broadcast_to(np.asarray(tfar, dtype=np.float64), (k,))
    kind = engine.name
    if kind == "embree":
        return _embree(engine, origins, directions, tf, split)
    if kind == "bvhtree":
        return _bvhtree(engine, origins, directions, tf)
    if kind == "numpy":
        return _numpy(engine, origins, directions, tf)
    raise ValueError(f"no closest-hit query for the '{kind}' engine")


def _intersect8(engine):
    """(rtcIntersect8, RTCScene) for the native packet path (advgfx_native ABI 6 on), or None."""
    packets = getattr(engine, "_packets", None)
    lib = _EMBREE_C.get("lib")
    if packets is None or lib is None or not native.available():
        return None
    return ctypes.cast(lib.rtcIntersect8, ctypes.c_void_p).value, packets[1]


def _embree(engine, o, d, tf, split=False):
    o = np.ascontiguousarray(o, dtype=np.float32)
    d = np.ascontiguousarray(d, dtype=np.float32)
    t = np.ascontiguousarray(np.minimum(tf, 3.0e38), dtype=np.float32)
    fast = _intersect8(engine) if engine._scene is not None else None
    if fast is not None:
        # 8 rays a packet in one C call (radiosity's rays of a point are consecutive): the same
        # hits as embreex's rtcIntersect1 per ray without its per-ray output arrays; ctypes
        # lets go of the GIL during the call, so parts of one batch run on the engine's threads
        k = len(o)
        parts = min(engine.threads, k // SPLIT) if split else 1
        if parts < 2:
            prim, tfar = native.intersect8(*fast, o, d, t)
        else:
            cuts = np.arange(parts + 1) * (k // 8) // parts * 8  # whole packets in every part
            cuts[-1] = k
            pool = engine.thread_pool()
            jobs = [pool.submit(native.intersect8, *fast, o[a:b], d[a:b], t[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]
            got = [job.result() for job in jobs]
            prim, tfar = np.concatenate([g[0] for g in got]), np.concatenate([g[1] for g in got])
        met = prim >= 0
        return prim, np.where(met, tfar.astype(np.float64), np.inf)
    out = engine._scene.run(o, d, dists=t, query="INTERSECT", output=1)
    prim = out["primID"].astype(np.int64)
    met = prim >= 0
    prim[~met] = -1
    dist = np.where(met, out["tfar"].astype(np.float64), np.inf)
    return prim, dist


def _bvhtree(engine, o, d, tf):
    cast = engine._tree.ray_cast
    k = len(o)
    prim = np.full(k, -1, dtype=np.int64)
    dist = np.full(k, np.inf)
    for i, (a, b, t) in enumerate(zip(np.asarray(o, np.float64).tolist(), np.asarray(d, np.float64).tolist(),
                                      np.minimum(tf, 1e30).tolist())):
        loc, _n, index, length = cast(a, b, t)
        if loc is not None:
            prim[i], dist[i] = index, length
    return prim, dist


def _numpy(eng, origins, directions, tf):
    """The numpy engine's wavefront traversal, keeping every ray's nearest hit."""
    k = len(origins)
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    best = np.array(tf, dtype=np.float64)  # shrinks to the nearest hit: prunes farther boxes
    prim = np.full(k, -1, dtype=np.int64)
    inv = 1.0 / np.where(np.abs(d) < 1e-300, 1e-300, d)
    ok, _ = eng._box_hit(np.zeros(k, dtype=np.int64), o, inv, best)
    ray = np.flatnonzero(ok)
    stack = np.zeros((len(ray), eng.depth + 2), dtype=np.int64)
    sp = np.ones(len(ray), dtype=np.int64)  # the root on every stack
    while len(ray):
        rows = np.arange(len(ray))
        sp -= 1
        node = stack[rows, sp]
        leaf = node >= eng.first_leaf
        li = np.flatnonzero(leaf)
        if len(li):
            r = ray[li]
            t, tri = _leaf_nearest(eng, node[li], o[r], d[r], best[r])
            closer = t < best[r]
            best[r[closer]] = t[closer]
            prim[r[closer]] = tri[closer]
        eng._push_children(np.flatnonzero(~leaf), ray, node, stack, sp, o, inv, best)
        keep = sp > 0
        if not keep.all():
            ray, stack, sp = ray[keep], stack[keep], sp[keep]
    return prim, np.where(prim >= 0, best, np.inf)


def _leaf_nearest(eng, leaf, o, d, tfar):
    """(t, triangle) of the nearest hit of each ray in its leaf (t = inf where none)."""
    t, tri = eng._leaf_t(leaf, o, d, tfar)
    j = np.argmin(t, axis=1)
    rows = np.arange(len(t))
    return t[rows, j], tri[rows, j]
