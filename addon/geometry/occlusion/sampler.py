"""Ray directions for the AO estimator and the standard error of one round.

Sampling (one *round* of ``m`` rays per point):

- ``m = k1 * k2`` strata of the unit square, one sample in each (stratified sampling, which
  beats independent samples: the error of a visibility edge falls as ``m^-3/4`` instead of
  ``m^-1/2``): for ``m`` a power of two (``sampler='sobol'``, the default) an Owen-scrambled
  2-D Sobol net, which is stratified in every elementary box and has ~20% less error per ray
  here; otherwise (or ``sampler='jitter'``) one jittered sample per stratum. The square is
  mapped to the disk by Shirley and Chiu's concentric map (1997), which keeps strata compact,
  and lifted to the cosine-weighted hemisphere (Malley's method); the pattern is turned by a
  random angle about the normal at every point and round.
- The standard error of a round is a *block contrast* of its strata (a refinement of Cochran's
  collapsed strata, Sampling Techniques 5A.12): strata grouped in 2 x 2 blocks, ``var = sum
  c^2 / m^2`` with ``c = f_00 - f_01 - f_10 + f_11`` per block, never below the true variance
  in expectation for jittered strata (an independent-sample formula would overstate it 1.5-4x);
  for the Sobol net, whose samples are negatively correlated across strata, divided by the
  net's least gain over a family of visibility edges (:func:`_round_variance`). Measured on
  the benchmark scene: 1.1-1.2x the actual spread over seeds (1.4x for Sobol at 16 rays).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .. import native


# -- sampling ---------------------------------------------------------------------------------
def _grid(m):
    """Strata ``k1 x k2 = m`` with ``k1`` the largest divisor of ``m`` not above ``sqrt(m)``."""
    k1 = int(math.isqrt(m))
    while m % k1:
        k1 -= 1
    return k1, m // k1


@lru_cache(maxsize=64)
def _strata(m):
    """Per-sample constants of a round of ``m``: sample ``s`` lies in stratum ``(s // k2, s % k2)``
    of the ``k1 x k2`` grid; returned as ``2u - 1 = a0[s] + sa * jitter`` (and ``b`` alike)."""
    k1, k2 = _grid(m)
    s = np.arange(m)
    return ((2.0 * (s // k2) / k1 - 1.0).astype(np.float32), (2.0 * (s % k2) / k2 - 1.0).astype(np.float32),
            np.float32(2.0 / k1), np.float32(2.0 / k2))


def _concentric_disk(a, b, out):
    """Shirley & Chiu (1997): ``[-1, 1]^2`` onto the unit disk, strata kept compact.

    Branch-free: with ``f = [|a| > |b|]``, ``r = b + f (a - b)`` is the coordinate of larger
    magnitude, ``a + b - r`` the other, ``t`` their ratio, and the point is
    ``r (cos(pi t / 4), sin(pi t / 4))`` when ``f``, ``r (sin, cos)`` otherwise. ``a``, ``b``
    (float32, any shape) are overwritten; ``out`` (2, ...) receives x and y.
    """
    f = np.empty_like(a)
    r = np.abs(b)
    np.greater(np.abs(a), r, out=f)
    np.subtract(a, b, out=r)
    r *= f
    r += b
    t = np.add(a, b, out=a)
    t -= r
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(t, r, out=t)
    t[r == 0] = 0  # the centre
    t *= np.float32(np.pi / 4)
    c = np.cos(t)
    s = np.sin(t, out=t)
    g = np.subtract(c, s, out=b)  # g = s + f (c - s): the x factor
    g *= f
    g += s
    c += s  # x factor + y factor
    x, y = out
    np.multiply(g, r, out=x)
    np.multiply(c, r, out=y)
    y -= x


def _frames(N):
    """Tangent and bitangent of unit normals, branch-free (Duff et al. 2017, JCGT 6(1))."""
    x, y, z = N[:, 0], N[:, 1], N[:, 2]
    sign = np.where(z >= 0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    T = np.stack([1.0 + sign * x * x * a, sign * b, -sign * x], axis=1)
    B = np.stack([b, sign + y * y * a, -y], axis=1)
    return T, B


DIRECTION_BLOCK = 1 << 16  # rays made at a time by _directions: the temporaries stay in cache
SAMPLERS = ("sobol", "jitter")


def _sampler_of(sampler, m):
    """The sampler a round of ``m`` rays uses: Sobol nets exist for powers of two only."""
    return "sobol" if sampler == "sobol" and m >= 2 and not m & (m - 1) else "jitter"


def _directions(rng, N, m, sampler="jitter"):
    """(3, n * m) float32 cosine-weighted stratified directions around unit normals ``N``.

    Planar (one row per coordinate; ``.T`` is the (n * m, 3) view the engines read), ray
    ``i * m + s`` is sample ``s`` of point ``i``, in stratum ``(s // k2, s % k2)`` (what the
    block contrast of :func:`_round_variance` reads). float32
    throughout: the engines trace in float32, and it halves the memory traffic. Made
    ``DIRECTION_BLOCK`` rays at a time (1.5x faster than all at once: the dozen temporaries
    stay in cache). ``sampler``: see :func:`_square_points`.
    """
    n = len(N)
    out = np.empty((3, n * m), dtype=np.float32)
    step = max(1, DIRECTION_BLOCK // m)
    kind = _sampler_of(sampler, m)
    for i in range(0, n, step):
        j = min(n, i + step)
        _direction_block(rng, N[i:j], m, out[:, i * m:j * m].reshape(3, j - i, m), kind)
    return out


def _square_points(rng, n, m, sampler):
    """(2, n, m) float32 points of ``[-1, 1]^2``, ``m`` per point, independent between points.

    - ``"jitter"``: one uniform point in each of the ``k1 x k2`` strata, sample ``s`` in stratum
      ``(s // k2, s % k2)``.
    - ``"sobol"`` (``m = 2^k``): the first ``m`` points of the 2-D Sobol sequence (van der
      Corput and the Pascal-matrix dimension: a (0, k, 2)-net, one point in every elementary box
      ``2^-a x 2^(a-k)``, so in every stratum of the ``k1 x k2`` grid and every row and column
      of the ``m x m`` grid too), Owen-scrambled per point by Burley's hash (2020, "Practical
      Hash-based Owen Scrambling", JCGT 9(4)) and then digitally shifted by a uniform random
      word (Matousek 1998), which makes every sample exactly uniform and the estimate unbiased,
      and keeps the net. The base points are in the order of their unscrambled strata; nested
      scrambling maps boxes to boxes, so every sample stays in its stratum.
    """
    if sampler == "jitter":
        a0, b0, sa, sb = _strata(m)
        ab = rng.random((2, n, m), dtype=np.float32)  # the jitter within each stratum
        a, b = ab
        a *= sa
        a += a0
        b *= sb
        b += b0
        return ab
    base = _sobol_net(m)
    words = rng.integers(0, 1 << 32, size=(2, 2, n, 1), dtype=np.uint32)  # (seed, shift) x axis
    ab = np.empty((2, n, m), dtype=np.float32)
    with np.errstate(over="ignore"):  # the hash wraps around on purpose
        for axis in range(2):
            seed, shift = words[:, axis]
            x = np.add(base[axis], seed)  # (n, m) by broadcasting
            x *= (seed >> np.uint32(16)) | np.uint32(1)
            x ^= x * np.uint32(0x05526C56)
            x ^= x * np.uint32(0x53A22864)
            x ^= shift
            x = _reverse_bits(x)
            x >>= np.uint32(8)  # 24 bits: exact in float32
            out = ab[axis]
            out[...] = x
            out *= np.float32(2.0 ** -23)
            out -= np.float32(1.0 - 2.0 ** -24)  # the centre of the 2^-24 cell, in [-1, 1]
    return ab


def _reverse_bits(x):
    """Bit reversal of a uint32 array (in place when it is contiguous): the bytes in reverse
    order, then every byte's bits reversed, two bytes at a time through a table (two passes
    where the shift-and-mask network takes 25: 77 -> 41 us on the radiosity bake's 13k
    gather rays, 5.3 -> 1.9 ms on 0.5 M)."""
    x = np.ascontiguousarray(x, dtype=np.uint32)
    x.byteswap(inplace=True)
    halves = x.view(np.uint16)
    np.take(_reversed_halves(), halves, out=halves)
    return x


@lru_cache(maxsize=1)
def _reversed_halves():
    """(65536,) uint16: every 16-bit value with the bits of each of its two bytes reversed."""
    v = np.arange(256, dtype=np.uint16)
    byte = np.zeros(256, dtype=np.uint16)
    for bit in range(8):
        byte |= ((v >> np.uint16(bit)) & np.uint16(1)) << np.uint16(7 - bit)
    h = np.arange(1 << 16, dtype=np.uint32)
    return (byte[h & 255] | (byte[h >> 8] << np.uint16(8))).astype(np.uint16)


@lru_cache(maxsize=32)
def _sobol_net(m):
    """(2, m) uint32: the 2-D Sobol points ``0..m-1`` (``m = 2^k``) in bit-reversed form (what
    the Owen hash reads), ordered by their stratum of the ``k1 x k2`` grid, with the hash's
    first, seed-free step ``x ^= x * 0x3d20adea`` already applied."""
    k = m.bit_length() - 1
    i = np.arange(m, dtype=np.uint32)
    # Sobol's second dimension: primitive polynomial x + 1, direction numbers v_j = v_(j-1) ^ (v_(j-1) >> 1)
    v, y = np.uint32(1 << 31), np.zeros(m, dtype=np.uint32)
    for j in range(k):
        y ^= np.where((i >> np.uint32(j)) & np.uint32(1), v, np.uint32(0)).astype(np.uint32)
        v = np.uint32(v ^ (v >> np.uint32(1)))
    x = _reverse_bits(i.copy())  # van der Corput
    k1, k2 = _grid(m)
    row = x >> np.uint32(32 - (k1.bit_length() - 1)) if k1 > 1 else np.zeros(m, dtype=np.uint32)
    col = y >> np.uint32(32 - (k2.bit_length() - 1)) if k2 > 1 else np.zeros(m, dtype=np.uint32)
    order = np.argsort(row.astype(np.int64) * k2 + col, kind="stable")
    net = np.stack([i[order], _reverse_bits(y[order].copy())])
    with np.errstate(over="ignore"):
        net ^= net * np.uint32(0x3D20ADEA)
    net.setflags(write=False)
    return net


def _direction_block(rng, N, m, d, sampler="jitter"):
    """Directions of the points ``N`` into ``d`` (3, n, m): stratified points of the square
    (:func:`_square_points`), the concentric disk, Malley's lift, then each point's frame
    turned by a random angle about its normal, as one 3 x 3 matrix per point (a batched
    ``matmul``)."""
    n = len(N)
    a, b = _square_points(rng, n, m, sampler)
    local = np.empty((n, 3, m), dtype=np.float32)  # (x, y, z) in each point's frame
    x, y, z = local[:, 0], local[:, 1], local[:, 2]
    _concentric_disk(a, b, (x, y))
    # Malley: lift the disk to the hemisphere, z = sqrt(1 - x^2 - y^2)
    np.multiply(x, x, out=a)
    np.multiply(y, y, out=b)
    a += b
    np.subtract(np.float32(1), a, out=a)
    np.maximum(a, 0, out=a)
    np.sqrt(a, out=z)
    turn = rng.random(n) * (2 * np.pi)
    c, s = np.cos(turn)[:, None], np.sin(turn)[:, None]
    Tg, Bg = _frames(N)
    # (c x - s y) T + (s x + c y) B = x (c T + s B) + y (c B - s T)
    frame = np.stack([c * Tg + s * Bg, c * Bg - s * Tg, N], axis=2).astype(np.float32)  # (n, 3, 3)
    np.matmul(frame, local, out=d.transpose(1, 0, 2))


def _chunk(engine, seed, round_, chunk, N, O, m, tfar, sampler="jitter", footprint=None):
    """Trace one batch: ``m`` rays from each origin ``O`` about its normal ``N``.

    Each batch has its own random stream, so results do not depend on the order (or the
    thread) the batches are made in. Returns the unoccluded count and the round variance of
    every point. ``footprint``: ``(D, B)`` of these points (:func:`_footprint_offsets`): every
    ray then starts at its own point of the point's texel.
    """
    rng = np.random.default_rng([seed, round_, chunk])
    kind = _sampler_of(sampler, m)
    # the origins' spread over a texel is independent of the net: the net's gain (which only the
    # directions have) is taken at its square root there (measured: docs/occlusion.md)
    gain = (_sobol_gain(m) ** (1.0 if footprint is None else 0.5)) if kind == "sobol" else 1.0
    packets = getattr(engine, "_packets", None)
    if packets is not None and engine.back_faces and native.available():
        f = _native_chunk(rng, packets, N, O, m, tfar, kind, footprint)
        k1, k2 = _grid(m)
        if k1 % 2 == 0 and k2 % 2 == 0:
            ok, var = native.round_stats(f, k1, k2)
            return ok, var / gain ** 2
    else:
        if footprint is None:
            d = _directions(rng, N, m, sampler)
            o = np.empty_like(d)
            o.reshape(3, len(N), m)[...] = O.T.astype(np.float32)[:, :, None]
        else:
            o, d = _footprint_rays(rng, N, O, m, kind, *footprint)
        occluded = engine.trace(o.T, d.T, tfar)
        f = np.logical_not(occluded).view(np.int8).reshape(len(N), m)
    return f.sum(axis=1), _round_variance(f, m) / gain ** 2


def _native_chunk(rng, packets, N, O, m, tfar, kind, footprint=None):
    """:func:`_chunk`'s rays made and traced by the native kernel (:func:`.native.ao_trace`),
    from the same random words, drawn block by block as :func:`_directions` (and
    :func:`_footprint_rays`) draw them."""
    n = len(N)
    step = max(1, DIRECTION_BLOCK // m)
    words, jitter, turns, fwords = [], [], [], []
    for i in range(0, n, step):
        nb = min(n, i + step) - i
        if kind == "sobol":
            words.append(rng.integers(0, 1 << 32, size=(2, 2, nb, 1), dtype=np.uint32)[..., 0])
        else:
            jitter.append(rng.random((2, nb, m), dtype=np.float32))
        turns.append(rng.random(nb) * (2 * np.pi))
        if footprint is not None:
            fwords.append(rng.integers(0, 1 << 32, size=nb, dtype=np.uint32))
    turn = np.concatenate(turns)
    foot = None if footprint is None else (footprint[0], footprint[1], np.concatenate(fwords))
    if kind == "sobol":
        return native.ao_trace(*packets, m, N, O, tfar, turn, net=_sobol_net(m),
                               words=np.concatenate(words, axis=2), footprint=foot)
    a0, b0, sa, sb = _strata(m)
    strata = np.concatenate([a0, b0, np.array([sa, sb], dtype=np.float32)])
    return native.ao_trace(*packets, m, N, O, tfar, turn, jitter=np.concatenate(jitter, axis=1), strata=strata,
                           footprint=foot)


# -- texel footprints (the image target) -------------------------------------------------------
def _lowbias32(x):
    """C. Wellons' "lowbias32" integer hash of a uint32 array (the native kernel's, bit for bit)."""
    x = x ^ (x >> np.uint32(16))
    x *= np.uint32(0x7FEB352D)
    x ^= x >> np.uint32(15)
    x *= np.uint32(0x846CA68B)
    x ^= x >> np.uint32(16)
    return x


FOOTPRINT_TRIES = 10  # as Cycles' bake_jitter_barycentric, then the texel's centre


def _footprint_offsets(B, fwords, m):
    """(2, n, m) float64 offsets in texels of every ray's origin from its texel's centre.

    As Cycles bakes a texel (``integrator_init_from_bake``): a uniform point of the texel
    ``[-1/2, 1/2)^2``, drawn again (up to 10 tries, then the centre) while it falls outside the
    texel's triangle, i.e. while some barycentric coordinate ``b + ox db/dx + oy db/dy`` is not
    positive. ``B`` (n, 3, 3): rows ``b``, ``db/dx``, ``db/dy``; ``fwords`` (n,) uint32 seeds;
    try ``t`` of ray ``j`` hashes ``fwords + j + m t``: its low and high 16 bits are ``ox``, ``oy``.
    """
    n = len(B)
    j = np.arange(m, dtype=np.int64)
    out = np.zeros((2, n, m))
    done = np.zeros((n, m), dtype=bool)
    b, bx, by = (B[:, r, :, None] for r in range(3))  # (n, 3, 1)
    with np.errstate(over="ignore"):
        for t in range(FOOTPRINT_TRIES):
            h = _lowbias32(fwords[:, None] + (j + m * t).astype(np.uint32)[None, :])
            x = (h & np.uint32(0xFFFF)).astype(np.float64) * (1.0 / 65536.0) - 0.5  # 16 bits an axis
            y = (h >> np.uint32(16)).astype(np.float64) * (1.0 / 65536.0) - 0.5
            inside = np.ones((n, m), dtype=bool)
            for k in range(3):
                inside &= b[:, k] + x * bx[:, k] + y * by[:, k] > 0.0
            take = inside & ~done
            out[0][take], out[1][take] = x[take], y[take]
            done |= inside
            if done.all():
                break
    return out


def _footprint_rays(rng, N, O, m, kind, D, B):
    """(3, n * m) float32 origins and directions of :func:`_chunk`'s rays jittered over each
    point's texel (the numpy twin of the native kernel's footprint rays, same random words):
    ray ``j`` of point ``i`` starts at ``O + ox dP/dx + oy dP/dy`` about the normal
    ``N + ox dN/dx + oy dN/dy`` (normalised), ``(ox, oy)`` from :func:`_footprint_offsets`.
    ``D`` (n, 4, 3): dP/dx, dP/dy, dN/dx, dN/dy; ``B`` (n, 3, 3)."""
    n = len(N)
    org = np.empty((3, n * m), dtype=np.float32)
    out = np.empty((3, n * m), dtype=np.float32)
    step = max(1, DIRECTION_BLOCK // m)
    for i in range(0, n, step):
        j = min(n, i + step)
        a, b = _square_points(rng, j - i, m, kind)
        turn = rng.random(j - i) * (2 * np.pi)
        fw = rng.integers(0, 1 << 32, size=j - i, dtype=np.uint32)
        ox, oy = _footprint_offsets(B[i:j], fw, m)
        Dl = D[i:j, :, None, :]  # (nb, 4, 1, 3)
        Ob = O[i:j, None, :]
        org[:, i * m:j * m] = (Ob + ox[..., None] * Dl[:, 0] + oy[..., None] * Dl[:, 1]).reshape(-1, 3).T
        q = N[i:j, None, :] + ox[..., None] * Dl[:, 2] + oy[..., None] * Dl[:, 3]  # (nb, m, 3)
        length = np.sqrt(q[..., 0] * q[..., 0] + q[..., 1] * q[..., 1] + q[..., 2] * q[..., 2])
        bend = (D[i:j, 2:] != 0).any(axis=(1, 2))  # else (a flat texel) the centre's frame
        good = (length > 1e-300) & bend[:, None]
        q = np.where(good[..., None], q * (1.0 / np.where(good, length, 1.0))[..., None],
                     np.broadcast_to(N[i:j, None, :], q.shape))
        Tg, Bg = _frames(q.reshape(-1, 3))
        c, s = (np.repeat(f(turn), m)[:, None] for f in (np.cos, np.sin))
        e0 = (c * Tg + s * Bg).astype(np.float32)
        e1 = (c * Bg - s * Tg).astype(np.float32)
        e2 = q.reshape(-1, 3).astype(np.float32)
        x, y = np.empty((2, j - i, m), dtype=np.float32)
        _concentric_disk(a, b, (x, y))
        z = np.sqrt(np.maximum(np.float32(1) - (x * x + y * y), np.float32(0)))
        x, y, z = (v.reshape(-1, 1) for v in (x, y, z))
        d = e0 * x
        d += e1 * y
        d += e2 * z
        out[:, i * m:j * m] = d.T
    return org, out


# Sobol rounds: how much smaller the net's standard error is than the block contrast says (its
# strata are negatively correlated), per round size; the smallest ratio of the contrast to the
# actual spread found over a family of visibility edges (straight edges at 12 offsets, disks in
# and out, seen through the concentric map with the random turn; docs/occlusion.md), rounded
# down, so that the reported error stays an upper estimate on every edge of the family.
SOBOL_GAIN = {16: 1.05, 32: 1.1, 64: 1.25}  # 128 and more: 1.35; 8 and fewer: 1 (no gain assumed)


def _sobol_gain(m):
    return 1.0 if m < 16 else SOBOL_GAIN.get(m, 1.35)


def _round_variance(f, m, sampler="jitter"):
    """Variance of the mean of one stratified round, from the round's own samples.

    ``f`` (n, m) int8 in {0, 1}, sample ``s`` in stratum ``(s // k2, s % k2)`` of the
    ``k1 x k2`` grid. The strata are grouped in 2 x 2 blocks and each block's interaction
    contrast ``c = f_00 - f_01 - f_10 + f_11`` gives ``var = sum c^2 / m^2``: with one
    independent sample per stratum, ``E[c^2] = sum of the 4 strata's variances + (the same
    contrast of their means)^2``, so the estimate is never below the true variance in
    expectation, and the bias (the interaction of neighbouring strata's means) vanishes where
    the means vary linearly across a block (a pair contrast ``f_a - f_b`` keeps the whole
    difference of means: ~1.4x the spread instead of ~1.1x). A grid side of odd length: the
    pair contrasts along the other side; ``m`` odd: the independent-sample formula; ``m = 1``:
    the largest variance a {0, 1} variable can have. ``sampler='sobol'``: divided by
    :func:`_sobol_gain` squared.
    """
    if m == 1:
        return np.full(len(f), 0.25)  # the largest a {0,1} variable can have: unknown, so worst
    k1, k2 = _grid(m)
    if k1 % 2 == 0 and k2 % 2 == 0:
        q = f.reshape(len(f), k1 // 2, 2, k2 // 2, 2)
        d = q[:, :, 0, :, 0] - q[:, :, 0, :, 1]
        d -= q[:, :, 1, :, 0]
        d += q[:, :, 1, :, 1]
    elif k2 % 2 == 0:  # pair strata (i, 2q) with (i, 2q + 1)
        pairs = f.reshape(len(f), k1, k2 // 2, 2)
        d = pairs[..., 0] - pairs[..., 1]
    elif k1 % 2 == 0:  # pair (2q, j) with (2q + 1, j)
        pairs = f.reshape(len(f), k1 // 2, 2, k2)
        d = pairs[:, :, 0] - pairs[:, :, 1]
    else:  # m odd: no pairing, the independent-sample estimate
        p = f.mean(axis=1)
        return p * (1 - p) / (m - 1)
    d *= d  # |c| <= 2: int8 is enough
    var = d.reshape(len(f), -1).sum(axis=1, dtype=np.int64) / (m * m)
    if sampler == "sobol":
        var /= _sobol_gain(m) ** 2
    return var
