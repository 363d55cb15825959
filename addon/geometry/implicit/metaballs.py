"""Metaball fields: sums of finite-support sources, with analytic gradients and interval bounds.

A source ``i`` has a placement (element space -> scene space: a rotation, translation and any
object scale), a shape, a radius ``R``, a signed stiffness ``s`` and contributes

    ``s * f(|d(p)|^2 / R^2)``,  ``p = M (x - c)``  (``x`` in scene space, ``p`` in element space)

where ``f`` is a force function of :mod:`.forces` and ``d`` the offset of ``p`` from the
element's core, as in Blender's ``densfunc``: the centre for a ball, the segment ``|p_x| <= size_x``
for a capsule, the rectangle for a plane, the box for a cube (``d = p - clip(p, -size, size)``);
an ellipsoid divides ``p`` by its sizes. The field is ``F = sum_i s_i f_i``; the surface is
``F = threshold`` with the inside where ``F > threshold``.

Each source is only evaluated at points its support reaches, through a :class:`.BoxHash`.
With the ``advgfx_native`` library, point evaluation and the gradient-line distance run in C
(:meth:`MetaballField.native_arrays`: the elements and a bucket grid of their support boxes);
the numpy forms here give the same values to rounding.
"""

from __future__ import annotations

import math

import numpy as np

from .. import native
from .forces import FORCES, falloff, support
from .spatial_hash import BoxHash

__all__ = ["metaball_field", "MetaballField", "MetaballSegments", "KINDS"]

KINDS = ("BALL", "CAPSULE", "PLANE", "ELLIPSOID", "CUBE")
_CHUNK = 16384
_NATIVE_BUCKETS = 1 << 21  # cells of the native bucket grid, at most
_NATIVE_REGISTRATIONS = 8_000_000
_NATIVE_BUCKET_SCALE = 1.0  # bucket edge over half the median support (measured: 1/2 to 1/4 best)


def metaball_field(centers=None, radius=2.0, stiffness=2.0, threshold=0.6, force="blender", *,
                   matrices=None, kinds=None, sizes=None, negative=None, clamp_stiffness=None):
    """Build a metaball field.

    Parameters
    ----------
    centers : (k, 3) float, optional
        Element positions, when ``matrices`` is not given (no rotation, no scale).
    radius, stiffness : float or (k,) float
        ``R`` and ``s`` of each element; ``stiffness`` 0 elements contribute nothing.
    threshold : float
        Iso-value of the surface, > 0.
    force : {'blender', 'blinn', 'metaball', 'soft'}
    matrices : (k, 4, 4) float, optional
        Element space -> scene space (Blender: object inverse @ object world @ translation @
        rotation of the element).
    kinds : (k,) sequence of str, optional
        One of :data:`KINDS` each (default: all balls).
    sizes : (k, 3) float, optional
        Blender's ``size_x, size_y, size_z``: half-lengths of the capsule/plane/cube core, axis
        scales of an ellipsoid.
    negative : (k,) bool, optional
        Negative elements subtract their contribution.
    clamp_stiffness : float, optional
        Clamp ``s`` to this value (Blender clamps to 10); default: 10 for ``force='blender'``.

    Returns
    -------
    MetaballField

    Raises
    ------
    ValueError
        Non-finite input, radius <= 0, threshold <= 0, unknown kind or force.

    Examples
    --------
    >>> f = metaball_field([[0, 0, 0]], radius=2.0, stiffness=2.0, threshold=0.6)
    >>> float(f.values(np.zeros((1, 3)))[0])
    2.0
    """
    support(force)  # validates the name
    if matrices is None:
        if centers is None:
            raise ValueError("give element centres or element matrices")
        centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
        k = len(centers)
        matrices = np.tile(np.eye(4), (k, 1, 1))
        matrices[:, :3, 3] = centers
    matrices = np.asarray(matrices, dtype=np.float64).reshape(-1, 4, 4)
    k = len(matrices)
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (k,)).copy()
    stiffness = np.broadcast_to(np.asarray(stiffness, dtype=np.float64), (k,)).copy()
    sizes = (np.ones((k, 3)) if sizes is None
             else np.broadcast_to(np.asarray(sizes, dtype=np.float64), (k, 3)).copy())
    kinds = np.array(["BALL"] * k if kinds is None else list(kinds), dtype=object)
    negative = (np.zeros(k, bool) if negative is None
                else np.broadcast_to(np.asarray(negative, dtype=bool), (k,)).copy())
    threshold = float(threshold)
    for name, arr in (("element transform", matrices), ("radius", radius),
                      ("stiffness", stiffness), ("size", sizes), ("threshold", threshold)):
        bad = ~np.isfinite(np.asarray(arr, dtype=np.float64))
        if bad.any():
            raise ValueError(f"metaball {name} has NaN or infinite values: fix the element or "
                             f"object transform")
    if len(kinds) != k:
        raise ValueError(f"{len(kinds)} element kinds for {k} elements")
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown:
        raise ValueError(f"unknown metaball element type(s) {unknown} (use {', '.join(KINDS)})")
    if (radius <= 0).any():
        raise ValueError(f"{int((radius <= 0).sum())} metaball elements have radius <= 0")
    if threshold <= 0:
        raise ValueError(f"threshold must be > 0 (got {threshold:g}): with threshold <= 0 the "
                         f"whole space outside the elements is inside the surface")
    if clamp_stiffness is None and force == "blender":
        clamp_stiffness = 10.0
    if clamp_stiffness is not None:
        stiffness = np.minimum(stiffness, clamp_stiffness)
    s = np.where(negative, -np.abs(stiffness), stiffness)
    return MetaballField(matrices, kinds, radius, s, sizes, threshold, force)


class MetaballField:
    """A metaball field (see :func:`metaball_field`); ``values``, gradients, bounds, intervals."""

    #: cost of one ``interval`` test in point evaluations (measured: the wider reach of a cell
    #: finds several times the sources of a point), for the polygonizer's octree
    interval_cost = 5.0

    def __init__(self, matrices, kinds, radius, s, sizes, threshold, force):
        self.threshold = threshold
        self.force = force
        self.q_support = support(force)
        lin = matrices[:, :3, :3]
        det = np.linalg.det(lin)
        scale = np.abs(lin).max(axis=(1, 2))
        # Blender leaves out elements of zero-scale objects; so do we (their support is empty)
        keep = (np.abs(det) > 1e-300) & (np.abs(det) > (1e-12 * scale) ** 3) & (s != 0)
        matrices, kinds, radius, s, sizes = (matrices[keep], kinds[keep], radius[keep], s[keep],
                                             sizes[keep])
        self.k = k = len(s)
        self.c = matrices[:, :3, 3].copy()
        M = np.linalg.inv(matrices[:, :3, :3]) if k else np.zeros((0, 3, 3))
        ell = kinds == "ELLIPSOID"
        if ell.any():
            if (sizes[ell] <= 0).any():
                raise ValueError("ellipsoid elements need sizes > 0")
            M[ell] = M[ell] / sizes[ell][:, :, None]
        ext = np.zeros((k, 3))
        for kind, axes in (("CAPSULE", 1), ("PLANE", 2), ("CUBE", 3)):
            sel = kinds == kind
            ext[sel, :axes] = np.abs(sizes[sel, :axes])
        self.M, self.ext, self.R, self.s = M, ext, radius, s
        self.sigma = np.linalg.norm(M, ord=2, axis=(1, 2)) if k else np.zeros(0)
        # balls under a similarity: |M (x - c)| = alpha |x - c|, a cheaper evaluation path
        MMt = np.einsum("kij,klj->kil", M, M)
        alpha2 = np.trace(MMt, axis1=1, axis2=2) / 3.0
        iso = (ext == 0).all(axis=1) & np.all(
            np.abs(MMt - alpha2[:, None, None] * np.eye(3)) <= 1e-12 * alpha2[:, None, None], axis=(1, 2))
        self.iso = iso
        self.Riso2 = np.where(iso, radius ** 2 / np.where(alpha2 > 0, alpha2, 1.0), 0.0)
        # scene-space boxes of the supports: the local rounded box grown by R * sqrt(q_support)
        reach_local = ext + (radius * math.sqrt(self.q_support))[:, None]
        Minv = matrices[:, :3, :3].copy()
        if ell.any():
            Minv[ell] = Minv[ell] * sizes[ell][:, None, :]
        half = np.einsum("kij,kj->ki", np.abs(Minv), reach_local)
        self.box_lo, self.box_hi = self.c - half, self.c + half
        self._bucket = float(np.median(half.max(axis=1))) / 2.0 if k else 1.0
        self._hashes = {}
        self._native = None

    # -- structure -------------------------------------------------------------------------
    def bounds(self):
        """``(lo, hi)`` (3,) float64 box holding every point where ``F > threshold`` could hold,
        or None when no element adds to the field (nothing can reach the threshold)."""
        pos = self.s > 0
        if not pos.any():
            return None
        return self.box_lo[pos].min(axis=0), self.box_hi[pos].max(axis=0)

    def feature_size(self):
        """Smallest scene-space radius of a positive element (for default resolutions)."""
        pos = self.s > 0
        return float((self.R[pos] / self.sigma[pos]).min()) if pos.any() else 0.0

    def critical_seeds(self):
        """Starting points for the field's critical points (:mod:`.critical`) and the length
        scale of its features (the median element radius in scene units)."""
        from .critical import seeds_of_centres

        if not self.k:
            return np.zeros((0, 3)), 1.0
        reach = 0.5 * (self.box_hi - self.box_lo).max(axis=1)
        return seeds_of_centres(self.c, reach), float(np.median(self.R / self.sigma))

    def lipschitz_scale(self):
        return float(np.abs(self.s).sum())

    def _hash(self, reach):
        key = float(reach)
        h = self._hashes.get(key)
        if h is None:
            h = BoxHash(self.box_lo, self.box_hi, bucket=max(self._bucket, reach), reach=reach)
            if len(self._hashes) > 40:
                self._hashes.clear()
            self._hashes[key] = h
        return h

    def _chunks(self, n):
        for start in range(0, n, _CHUNK):
            yield slice(start, min(n, start + _CHUNK))

    def _offsets(self, X, src):
        """Core offset ``d`` (m, 3) in element space and the squared-radius divisor (m,)."""
        M = self.M[src]
        p = np.einsum("mij,mj->mi", M, X - self.c[src])
        e = self.ext[src]
        return p - np.clip(p, -e, e), M

    # -- evaluation ------------------------------------------------------------------------
    def native_arrays(self):
        """The field for the C kernels (``native.mb_*``), or None without the library.

        A tuple ``(ipar, fpar, elements, start, items)``: ``ipar`` = (k, force index, bucket
        grid dims), ``fpar`` = (q support, grid origin, bucket edge), ``elements`` (k, 26): M
        row-major, centre, core half-extents, 1 / R^2, signed stiffness, ||M||_2, support box,
        ball-under-a-similarity flag and its 1 / R'^2; and
        the bucket grid as CSR (bucket ``b`` lists ``items[start[b]:start[b + 1]]``, every
        element whose support box overlaps it). Built once per field.
        """
        if not native.available():
            return None
        if self._native is None:
            k = self.k
            el = np.zeros((k, 26))
            el[:, :9] = self.M.reshape(k, 9)
            el[:, 9:12], el[:, 12:15] = self.c, self.ext
            el[:, 15], el[:, 16], el[:, 17] = 1.0 / self.R ** 2, self.s, self.sigma
            el[:, 18:21], el[:, 21:24] = self.box_lo, self.box_hi
            el[:, 24] = self.iso
            el[self.iso, 25] = 1.0 / self.Riso2[self.iso]
            origin = self.box_lo.min(axis=0) if k else np.zeros(3)
            extent = (self.box_hi.max(axis=0) - origin) if k else np.ones(3)
            bucket = max(self._bucket * _NATIVE_BUCKET_SCALE, float(extent.max()) / 256.0, 1e-300)
            while True:
                dims = np.floor(extent / bucket).astype(np.int64) + 1
                i0 = np.clip(np.floor((self.box_lo - origin) / bucket).astype(np.int64), 0, dims - 1)
                i1 = np.clip(np.floor((self.box_hi - origin) / bucket).astype(np.int64), 0, dims - 1)
                counts = np.prod(i1 - i0 + 1, axis=1)
                if np.prod(dims) <= _NATIVE_BUCKETS and counts.sum() <= _NATIVE_REGISTRATIONS:
                    break
                bucket *= 2.0
            src = np.repeat(np.arange(k), counts)
            local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            span = (i1 - i0 + 1)[src]
            key = (i0[src, 0] + local % span[:, 0]) + dims[0] * (
                (i0[src, 1] + (local // span[:, 0]) % span[:, 1])
                + dims[1] * (i0[src, 2] + local // (span[:, 0] * span[:, 1])))
            order = np.argsort(key, kind="stable")
            start = np.zeros(int(np.prod(dims)) + 1, np.int64)
            start[1:] = np.cumsum(np.bincount(key, minlength=int(np.prod(dims))))
            ipar = np.array([k, FORCES.index(self.force), *dims], dtype=np.int64)
            fpar = np.array([self.q_support, *origin, bucket], dtype=np.float64)
            self._native = (ipar, fpar, np.ascontiguousarray(el), start,
                            np.ascontiguousarray(src[order], dtype=np.int64))
        return self._native

    def values(self, P):
        """F at points ``P`` (n, 3) -> (n,) float64."""
        packed = self.native_arrays()
        if packed is not None:
            return native.mb_eval(packed, P, grad=False)[0]
        return self._evaluate(P, False)[0]

    def values_and_gradients(self, P):
        """F and its analytic gradient at ``P`` (n, 3): ((n,), (n, 3)) float64."""
        packed = self.native_arrays()
        if packed is not None:
            return native.mb_eval(packed, P, grad=True)
        return self._evaluate(P, True)

    def gradient_line_distance(self, P, reach, rtol, iters):
        """:func:`~.distance.mesh_distance`'s search in C, or None without the library:
        (distances (n,), unbracketed count, evaluations)."""
        packed = self.native_arrays()
        if packed is None:
            return None
        return native.mb_project(packed, P, self.threshold, reach, rtol, iters)

    def face_distance(self, V, triangles, edges, reach, delta, rtol, iters, on_surface,
                      normals=None):
        """:func:`~.distance.mesh_distance` with its default samples in C, or None without the
        library: (max upper bound, sum of estimates, samples, unbracketed, evaluations,
        first-order estimates accepted, second-order estimates from ``normals``)."""
        packed = self.native_arrays()
        if packed is None:
            return None
        return native.mb_mesh_distance(packed, V, triangles, edges, self.threshold, reach, delta,
                                       rtol, iters, on_surface, normals)

    def _evaluate(self, P, grad):
        P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
        n = len(P)
        F = np.zeros(n)
        G = np.zeros((n, 3)) if grad else None
        if not self.k:
            return F, G
        h = self._hash(0.0)
        for sl in self._chunks(n):
            Pc = P[sl]
            pt, src = h.candidates(Pc)
            iso = self.iso[src]
            for is_iso in (True, False):
                sel = iso if is_iso else ~iso
                if not sel.any():
                    continue
                ps, ss = (pt, src) if sel.all() else (pt[sel], src[sel])
                if is_iso:
                    # q itself is the exact cut (cheaper than the support box first)
                    d = Pc[ps] - self.c[ss]
                    R2 = self.Riso2[ss]
                else:
                    X = Pc[ps]
                    inbox = ((X >= self.box_lo[ss]) & (X <= self.box_hi[ss])).all(axis=1)
                    ps, ss = ps[inbox], ss[inbox]
                    d, M = self._offsets(X[inbox], ss)
                    R2 = self.R[ss] ** 2
                q = np.einsum("mi,mi->m", d, d) / R2
                live = q < self.q_support
                if not live.all():
                    ps, ss, d, q, R2 = ps[live], ss[live], d[live], q[live], R2[live]
                    if not is_iso:
                        M = M[live]
                f, dfdq = falloff(self.force, q)
                s = self.s[ss]
                F[sl] += np.bincount(ps, weights=s * f, minlength=len(Pc))
                if grad:
                    w = (2.0 * s * dfdq / R2)[:, None] * d
                    if not is_iso:
                        w = np.einsum("mji,mj->mi", M, w)  # M^T (2 d / R^2)
                    for a in range(3):
                        G[sl, a] += np.bincount(ps, weights=w[:, a], minlength=len(Pc))
        return F, G

    def interval(self, C, half):
        """Conservative range of F over cubes of half-width ``half`` centred at ``C``.

        Each source's contribution is a decreasing function of ``|d|``, and ``|d|`` changes by
        at most ``||M||_2 * half * sqrt(3)`` over the cube (``d`` is 1-Lipschitz in ``p``), so
        the sum of the per-source extreme values bounds F: thin features are never skipped.

        Returns
        -------
        lo, hi : (m,) float64
        """
        C = np.asarray(C, dtype=np.float64).reshape(-1, 3)
        m = len(C)
        lo, hi = np.zeros(m), np.zeros(m)
        if not self.k:
            return lo, hi
        rho = float(half) * math.sqrt(3.0)
        h = self._hash(rho)
        for sl in self._chunks(m):
            Cc = C[sl]
            pt, src = h.candidates(Cc)
            X = Cc[pt]
            near = ((X >= self.box_lo[src] - rho) & (X <= self.box_hi[src] + rho)).all(axis=1)
            pt, src, X = pt[near], src[near], X[near]
            d, _ = self._offsets(X, src)
            r = np.sqrt(np.einsum("mi,mi->m", d, d))
            spread = self.sigma[src] * rho
            R2 = self.R[src] ** 2
            q_near = np.maximum(r - spread, 0.0) ** 2 / R2
            q_far = (r + spread) ** 2 / R2
            f_max = falloff(self.force, q_near)[0]
            f_min = falloff(self.force, q_far)[0]
            s = self.s[src]
            lo[sl] += np.bincount(pt, weights=np.where(s > 0, s * f_min, s * f_max), minlength=len(Cc))
            hi[sl] += np.bincount(pt, weights=np.where(s > 0, s * f_max, s * f_min), minlength=len(Cc))
        return lo, hi

    def segments(self, pa, pb):
        """F and dF/dt along the segments ``pa + t (pb - pa)``, for root finding on cell edges.

        The sources that can reach each segment are found once (the spatial hash queried at
        the midpoints with the half-extent as reach, then an exact cut), so each evaluation
        costs only the live (segment, source) pairs. For sources without a clamped core
        (balls, ellipsoids) ``q(t)`` is the quadratic ``A + 2 B t + C t^2``.

        Parameters
        ----------
        pa, pb : (n, 3) float64

        Returns
        -------
        MetaballSegments
        """
        pa = np.asarray(pa, dtype=np.float64).reshape(-1, 3)
        e = np.asarray(pb, dtype=np.float64).reshape(-1, 3) - pa
        n = len(pa)
        quad = [[] for _ in range(5)]  # seg, s, A, B, C
        clipped = [[] for _ in range(6)]  # seg, s, p0, dp, ext, R2
        if self.k and n:
            mid = pa + 0.5 * e
            half = 0.5 * np.abs(e)
            h = self._hash(float(half.max()))
            for sl in self._chunks(n):
                pt, src = h.candidates(mid[sl])
                seg = pt + sl.start
                iso = self.iso[src]
                # balls under a similarity: q = |pa - c + t e|^2 / R'^2, no matrix product
                si, ss = seg[iso], src[iso]
                d0, de, R2 = pa[si] - self.c[ss], e[si], self.Riso2[ss]
                parts = [(si, ss, d0, de, R2)]
                other = ~iso
                if other.any():
                    so, ss = seg[other], src[other]
                    near = ((mid[so] + half[so] >= self.box_lo[ss])
                            & (mid[so] - half[so] <= self.box_hi[ss])).all(axis=1)
                    so, ss = so[near], ss[near]
                    M = self.M[ss]
                    p0 = np.einsum("mij,mj->mi", M, pa[so] - self.c[ss])
                    dp = np.einsum("mij,mj->mi", M, e[so])
                    R2 = self.R[ss] ** 2
                    clip = (self.ext[ss] > 0).any(axis=1)
                    for acc, arr in zip(clipped, (so[clip], self.s[ss[clip]], p0[clip], dp[clip],
                                                  self.ext[ss[clip]], R2[clip])):
                        acc.append(arr)
                    keep = ~clip
                    parts.append((so[keep], ss[keep], p0[keep], dp[keep], R2[keep]))
                for sg, sc, d0, de, R2 in parts:
                    A = np.einsum("mi,mi->m", d0, d0) / R2
                    B = np.einsum("mi,mi->m", d0, de) / R2
                    C = np.einsum("mi,mi->m", de, de) / R2
                    tmin = np.clip(-B / np.where(C > 0, C, 1.0), 0.0, 1.0)
                    live = A + tmin * (2.0 * B + tmin * C) < self.q_support  # q's minimum on [0, 1]
                    for acc, arr in zip(quad, (sg[live], self.s[sc[live]], A[live], B[live],
                                               C[live])):
                        acc.append(arr)

        def join(lists, shapes):  # the first array of each group holds segment ids
            return tuple(np.concatenate(a) if a else np.zeros(s, np.int64 if i == 0 else np.float64)
                         for i, (a, s) in enumerate(zip(lists, shapes)))

        return MetaballSegments(self.force, n, join(quad, [(0,)] * 5),
                                join(clipped, [(0,), (0,), (0, 3), (0, 3), (0, 3), (0,)]))


class MetaballSegments:
    """Evaluator of a metaball field along fixed segments (see :meth:`MetaballField.segments`)."""

    def __init__(self, force, n, quad, clipped):
        self.force, self.n, self.quad, self.clipped = force, n, quad, clipped

    def subset(self, keep):
        """The evaluator restricted to the segments ``keep`` (sorted int64), renumbered 0..k-1."""
        remap = np.full(self.n, -1, np.int64)
        remap[keep] = np.arange(len(keep))
        parts = []
        for arrays in (self.quad, self.clipped):
            new = remap[arrays[0]]
            sel = new >= 0
            parts.append((new[sel],) + tuple(a[sel] for a in arrays[1:]))
        return MetaballSegments(self.force, len(keep), *parts)

    def evaluate(self, t):
        """``F``, ``dF/dt`` and ``sum |s f|`` (the size of F's rounding) at parameters ``t`` (n,)."""
        F, dF, S = np.zeros(self.n), np.zeros(self.n), np.zeros(self.n)
        seg, s, A, B, C = self.quad
        if len(seg):
            ts = t[seg]
            dq = 2.0 * (B + ts * C)
            f, dfdq = falloff(self.force, A + ts * (2.0 * B + ts * C))
            F += np.bincount(seg, weights=s * f, minlength=self.n)
            dF += np.bincount(seg, weights=s * dfdq * dq, minlength=self.n)
            S += np.bincount(seg, weights=np.abs(s * f), minlength=self.n)
        seg, s, p0, dp, ext, R2 = self.clipped
        if len(seg):
            ts = t[seg][:, None]
            p = p0 + ts * dp
            d = p - np.clip(p, -ext, ext)
            dd = np.where(d != 0, dp, 0.0)
            f, dfdq = falloff(self.force, np.einsum("mi,mi->m", d, d) / R2)
            F += np.bincount(seg, weights=s * f, minlength=self.n)
            dF += np.bincount(seg, weights=s * dfdq * 2.0 * np.einsum("mi,mi->m", d, dd) / R2,
                              minlength=self.n)
            S += np.bincount(seg, weights=np.abs(s * f), minlength=self.n)
        return F, dF, S
