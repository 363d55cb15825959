"""Ambient occlusion by Monte Carlo with an error estimate, stratified and adaptive.

  AO(p) = (1/pi) * integral over the hemisphere of V(p, w) (n . w) dw,

1 where the hemisphere is open, 0 where it is closed; ``V(p, w)`` is 1 when the ray from ``p``
along ``w`` meets no occluder within ``max_distance``. Sampling ``w`` with the cosine density
``(n . w) / pi`` cancels the cosine, so the estimator is the fraction of unoccluded rays.

Sampling and the per-round standard error: :mod:`.sampler`.

Adaptive sampling: with ``tolerance > 0`` a first round of ``min_samples`` is followed by
rounds that double a point's sample count while its standard error is above the tolerance and
its count below ``samples``. Rounds are independent, so the estimate is their size-weighted mean
and the variance the sum of the weighted round variances. A point whose samples all agree has
an estimated error of 0; it stops only once half a sample, ``0.5 / n``, is below the tolerance
too, so a sliver of occlusion is not missed after the first round.

Ray origins are offset along the normal by ``bias`` times the local edge length (scale-aware,
against self-intersection acne), and every computation runs on the scene mapped to the unit box,
so the same seed gives the same answer at 1e-6 and 1e6. The rays go to one of the engines of
:mod:`._raycast` (Embree when ``embreex`` is importable, else Blender's BVHTree, else numpy),
in batches; with Embree, worker threads each make, trace and reduce whole batches, and the
built scene is kept for a re-bake of the same occluders (``make_engine(cache=True)``).
"""

from __future__ import annotations

import math
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .raycast import ENGINES, default_threads, make_engine
from .sampler import SAMPLERS, _chunk
from .surface import _mean_edge


IMAGE_SIZES = (1, 16384)  # accepted texture sizes (texels per side)


class BakeCancelled(Exception):
    """The progress callback asked to stop; nothing was computed for the caller to keep."""


@dataclass
class AOSettings:
    """What to compute and how hard to try.

    Attributes
    ----------
    samples : int
        Rays per point (the cap when ``tolerance > 0``).
    tolerance : float
        Target standard error per point; 0 turns adaptive sampling off (every point gets
        ``samples`` rays).
    max_distance : float
        Occluders farther than this do not count (``inf``: all of them), in scene units.
    min_samples : int
        First round of adaptive sampling.
    seed : int
    bias : float
        Ray origins are pushed off the surface by ``bias`` times the local edge length.
    back_faces : bool
        Whether triangles seen from behind occlude (Cycles: yes).
    engine : {'auto', 'embree', 'bvhtree', 'numpy'}
    batch_rays : int
        Rays per batch (memory and progress granularity); a round is split into equal batches
        of at most this many. The result depends on it (each batch has its own random
        stream), never on ``threads``.
    threads : int
        Worker threads that make, trace and reduce batches (embree only, which releases the
        GIL; the other engines run on the calling thread); 0: one per core.
    sampler : {'sobol', 'jitter'}
        The stratified pattern of a round (see :func:`_square_points`): ``sobol``, an
        Owen-scrambled Sobol net, for rounds of a power of two (others are jittered), has
        ~20% less error per ray than ``jitter``; both report a standard error that is an
        upper estimate, 1.1-1.2x the actual spread here (Sobol at 16 rays: 1.4x).
    """

    samples: int = 64
    tolerance: float = 0.0
    max_distance: float = math.inf
    min_samples: int = 16
    seed: int = 0
    bias: float = 1e-4
    back_faces: bool = True
    engine: str = "auto"
    batch_rays: int = 1 << 18
    threads: int = 0
    sampler: str = "sobol"

    def validate(self):
        if int(self.samples) < 1:
            raise ValueError(f"samples must be at least 1 (got {self.samples})")
        if not (self.tolerance >= 0) or not math.isfinite(self.tolerance):
            raise ValueError(f"tolerance must be a finite number >= 0 (got {self.tolerance})")
        if not (self.max_distance > 0):
            raise ValueError(f"max distance must be > 0 (got {self.max_distance}); use inf for no limit")
        if int(self.min_samples) < 1:
            raise ValueError(f"min_samples must be at least 1 (got {self.min_samples})")
        if not (self.bias >= 0) or not math.isfinite(self.bias):
            raise ValueError(f"bias must be a finite number >= 0 (got {self.bias})")
        if int(self.threads) < 0:
            raise ValueError(f"threads must be >= 0 (0: one per core; got {self.threads})")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler '{self.sampler}' (use one of {', '.join(SAMPLERS)})")
        if self.engine not in ENGINES:
            raise ValueError(f"unknown ray engine '{self.engine}' (use one of {', '.join(ENGINES)})")
        return self


@dataclass
class Occlusion:
    """Per-point ambient occlusion and its Monte Carlo error.

    Attributes
    ----------
    ao : (n,) float64 in [0, 1]
        1 = fully open. Points without a usable normal get 1.
    stderr : (n,) float64
        Estimated standard error of ``ao``.
    samples : (n,) int64
        Rays cast from each point (0 for points without a normal).
    rays : int
    engine : str
    time_s : float
    smoothed : (n,) bool or None
        The image target: the texels whose value and error are a fit of their neighbourhood
        (:mod:`.smoothing`).
    """

    ao: np.ndarray
    stderr: np.ndarray
    samples: np.ndarray
    rays: int
    engine: str
    time_s: float
    unshaded: int = 0
    settings: AOSettings = field(default_factory=AOSettings)
    smoothed: np.ndarray | None = None  # (n,) bool: texels whose value is their window's fit

    def summary(self):
        """The report figures: ``ao_mean``, ``stderr_mean``, ``stderr_max``, ``rays``, ``engine``..."""
        shaded = self.samples > 0
        pick = lambda a, f: float(f(a[shaded])) if shaded.any() else 0.0  # noqa: E731
        return {
            "ao_mean": pick(self.ao, np.mean),
            "stderr_mean": pick(self.stderr, np.mean),
            "stderr_max": pick(self.stderr, np.max),
            "rays": int(self.rays),
            "samples_mean": pick(self.samples, np.mean),
            "engine": self.engine,
            "unshaded": int(self.unshaded),
        }


# -- the estimator ----------------------------------------------------------------------------
def _unit_box(P, V):
    """(centre, extent, 1 / extent) of the box around the points and the occluders."""
    parts = [X for X in (P, V) if len(X)]
    if not parts:
        return np.zeros(3), 1.0, 1.0
    lo = np.min([X.min(axis=0) for X in parts], axis=0)
    hi = np.max([X.max(axis=0) for X in parts], axis=0)
    centre = (lo + hi) / 2
    extent = float((hi - lo).max())
    return centre, extent, 1.0 / extent if extent > 0 else 1.0


def _warm_engine(P, V, T, settings):
    """The unit box and the engine :func:`ambient_occlusion_steps` will use (built ahead, e.g.
    while the normals are computed), as its ``prepared`` argument; None when the input is bad
    (the steps then report it)."""
    P = np.asarray(P, dtype=np.float64)
    V = np.asarray(V, dtype=np.float64)
    if not len(T) or not np.isfinite(P).all() or not np.isfinite(V).all() or T.min() < 0 or T.max() >= len(V):
        return None
    box = _unit_box(P, V)
    centre, _, scale = box
    engine = make_engine((V - centre) * scale, T, settings.engine, back_faces=settings.back_faces,
                         threads=settings.threads, cache=True)
    return box, engine


class _Footprints:
    """Texel footprints (see :func:`ambient_occlusion`) kept per triangle, gathered per batch."""

    def __init__(self, D, dB, which, bary, scale, length, n):
        D, dB = np.asarray(D, dtype=np.float64), np.asarray(dB, dtype=np.float64)
        self.which = np.asarray(which, dtype=np.int64)
        self.bary = np.asarray(bary, dtype=np.float64)
        if D.shape[1:] != (4, 3) or dB.shape != (len(D), 2, 3) or self.which.shape != (n,) \
                or self.bary.shape != (n, 3) or (n and not 0 <= self.which.min() <= self.which.max() < len(D)):
            raise ValueError(f"texel footprints do not fit {n} points")
        self.D = np.concatenate([D[:, :2] * scale, D[:, 2:]], axis=1)  # positions into the unit box
        self.dB, self.length = dB, length

    def of(self, idx):
        """``(D, B)`` of the points ``idx``: (k, 4, 3) with dN relative to |N|, (k, 3, 3)."""
        t = self.which[idx]
        D = self.D[t]
        D[:, 2:] /= self.length[idx, None, None]
        return D, np.concatenate([self.bary[idx, None], self.dB[t]], axis=1)


def ambient_occlusion_steps(P, N, V, T, settings=None, spacing=None, prepared=None, footprint=None):
    """Generator form of :func:`ambient_occlusion`: yields the fraction done, returns the result.

    Drive it with ``next`` (a modal operator does one step per timer event); the
    :class:`Occlusion` is the ``StopIteration.value``. Nothing is shared with the caller until
    then, so abandoning the generator leaves no trace. ``prepared``: what :func:`_warm_engine`
    returned for these ``P``, ``V``, ``T`` and settings.
    """
    settings = (settings or AOSettings()).validate()
    start = time.perf_counter()
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    N = np.asarray(N, dtype=np.float64).reshape(-1, 3)
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T, dtype=np.int64).reshape(-1, 3)
    n = len(P)
    if len(N) != n:
        raise ValueError(f"{len(N)} normals for {n} points")
    if not np.isfinite(P).all() or not np.isfinite(V).all():
        raise ValueError("points or occluder vertices have NaN or infinite coordinates")
    if len(T) and (T.min() < 0 or T.max() >= len(V)):
        raise ValueError(f"occluder triangles index vertices outside 0..{len(V) - 1}")

    # the unit box: every length below is in its units
    centre, extent, scale = prepared[0] if prepared is not None else _unit_box(P, V)
    Pn = (P - centre) * scale
    Vn = (V - centre) * scale if prepared is None else None   # (else only for a mean edge)
    tfar = settings.max_distance * scale if math.isfinite(settings.max_distance) else np.inf

    length = np.linalg.norm(N, axis=1)
    shaded = np.isfinite(length) & (length > 0)
    Nn = np.zeros_like(N)
    Nn[shaded] = N[shaded] / length[shaded, None]
    if spacing is None:
        spacing = np.full(n, _mean_edge((V - centre) * scale, T) / scale if len(T) else extent * 1e-3)
    spacing = np.asarray(spacing, dtype=np.float64) * scale
    if footprint is not None:
        footprint = _Footprints(*footprint, scale=scale, length=np.where(shaded, length, 1.0), n=n)
    usable = np.isfinite(spacing) & (spacing > 0)
    if not usable.all():  # (the mean edge costs a pass over every triangle: only when needed)
        spacing = np.where(usable, spacing, _mean_edge((V - centre) * scale, T) if len(T) else 1e-3)
    # at least 16 float32 ulps at the unit box's scale: Embree traces in float32
    offset = np.maximum(settings.bias * spacing, 1e-6)

    if prepared is not None:
        engine = prepared[1]
    else:
        engine = make_engine(Vn, T, settings.engine, back_faces=settings.back_faces,
                             threads=settings.threads, cache=True)
    cap = int(settings.samples)
    adaptive = settings.tolerance > 0
    first = min(cap, int(settings.min_samples)) if adaptive else cap

    hits = np.zeros(n)  # unoccluded rays
    wvar = np.zeros(n)  # sum over rounds of m_r^2 var_r
    count = np.zeros(n, dtype=np.int64)
    budget = max(1, int(shaded.sum()) * cap)
    rays = 0
    todo = np.flatnonzero(shaded)
    m = first
    round_ = 0
    # Batches are independent (own random stream, own points), so with an engine that releases
    # the GIL each worker thread makes, traces and reduces whole batches: the result does not
    # depend on the number of threads, only on ``batch_rays``.
    workers = (int(settings.threads) or default_threads()) if engine.parallel else 1
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="advgfx-ao") if workers > 1 else None
    try:
        while len(todo):
            # equal batches of at most batch_rays rays
            n_chunks = -(-len(todo) * m // max(1, int(settings.batch_rays)))
            per_batch = -(-len(todo) // n_chunks)
            chunks = [todo[i:i + per_batch] for i in range(0, len(todo), per_batch)]
            job = lambda c: (_chunk, engine, settings.seed, round_, c, Nn[chunks[c]],  # noqa: E731
                             Pn[chunks[c]] + offset[chunks[c], None] * Nn[chunks[c]], m, tfar, settings.sampler,
                             None if footprint is None else footprint.of(chunks[c]))
            pending = deque()
            ahead = 2 * workers if pool is not None and len(chunks) > 1 else 0
            for c, idx in enumerate(chunks):
                while len(pending) < min(ahead, len(chunks) - c):
                    pending.append(pool.submit(*job(c + len(pending))))
                if pending:
                    ok, var = pending.popleft().result()
                else:
                    fn, *args = job(c)
                    ok, var = fn(*args)
                hits[idx] += ok
                wvar[idx] += (m * m) * var
                count[idx] += m
                rays += len(idx) * m
                yield min(1.0, rays / budget)
            if not adaptive:
                break
            round_ += 1
            est = hits[todo] / count[todo]
            err = np.sqrt(wvar[todo]) / count[todo]
            # no visible spread: all rays agreed, or every 2 x 2 block of strata varied along
            # one axis only (a visibility edge along the strata) - the block contrasts then
            # say 0 whatever the true spread, so such a point goes on until 0.5 / count is
            # below the tolerance too (stopping on a lucky 0 made 12% of the points of an
            # edge-heavy scene stop at 16-32 rays, their error 0.04 against a reported 0)
            weak = err == 0
            err = np.where(weak, np.maximum(err, 0.5 / count[todo]), err)
            todo = todo[(err > settings.tolerance) & (count[todo] < cap)]
            if len(todo):
                # every continuing point has had the same rounds: double its count, up to the cap
                m = int(min(count[todo[0]], cap - count[todo[0]]))
    finally:  # also when the caller abandons the generator: drop the queued batches
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    engine.close()
    ao = np.ones(n)
    stderr = np.zeros(n)
    ok = count > 0
    ao[ok] = hits[ok] / count[ok]
    stderr[ok] = np.sqrt(wvar[ok]) / count[ok]
    return Occlusion(ao=ao, stderr=stderr, samples=count, rays=rays, engine=engine.name,
                     time_s=time.perf_counter() - start, unshaded=int((~shaded).sum()),
                     settings=settings)


def ambient_occlusion(P, N, V, T, settings=None, spacing=None, progress=None, prepared=None, footprint=None):
    """Ambient occlusion at points ``P`` with normals ``N`` under the triangles ``V[T]``.

    Parameters
    ----------
    P : (n, 3) float64
        Where to evaluate (mesh vertices, texel positions).
    N : (n, 3) float64
        Normals (any length; zero or non-finite rows are left unshaded: AO 1, 0 samples).
    V : (k, 3) float64
    T : (m, 3) int64
        Occluder triangles, in the same space as ``P``.
    settings : AOSettings, optional
    spacing : (n,) float64, optional
        Local edge length at each point, for the origin offset (default: the occluders' mean
        edge length).
    progress : callable, optional
        ``progress(fraction) -> bool``, called after every batch of rays; returning False stops
        the bake with :class:`BakeCancelled`.
    prepared : optional
        The unit box and engine built ahead by :func:`_warm_engine` for these arguments.
    footprint : tuple, optional
        Texel footprints (the image target): ``(D, dB, which, bary)``, per triangle ``D``
        (T, 4, 3) float64 dP/dx, dP/dy, dN/dx, dN/dy (x, y in texels; ``dN`` in the units of
        ``N``) and ``dB`` (T, 2, 3) db/dx, db/dy; per point ``which`` (n,) int64 its triangle and
        ``bary`` (n, 3) its barycentric coordinates there. Each ray then starts at its own uniform
        point of the texel within the triangle, as Cycles bakes a texel
        (:func:`.sampler._footprint_offsets`), so the estimate is the texel's mean AO rather than
        its centre's.

    Returns
    -------
    Occlusion

    Examples
    --------
    >>> import numpy as np
    >>> V = np.array([[-1., -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]])  # a square at height 1
    >>> T = np.array([[0, 1, 2], [0, 2, 3]])
    >>> res = ambient_occlusion([[0., 0, 0]], [[0., 0, 1]], V, T, AOSettings(samples=4096))
    >>> bool(abs(res.ao[0] - 0.445) < 4 * res.stderr[0] + 1e-3)  # open sky minus the square
    True
    """
    return drive(ambient_occlusion_steps(P, N, V, T, settings, spacing, prepared, footprint), progress)


def drive(steps, progress=None):
    """Run a bake generator (:func:`ambient_occlusion_steps`) to its result, reporting each
    fraction to ``progress``; a False from it closes the generator and raises
    :class:`BakeCancelled`."""
    while True:
        try:
            fraction = next(steps)
        except StopIteration as stop:
            return stop.value
        if progress is not None and progress(fraction) is False:
            steps.close()
            raise BakeCancelled("ambient occlusion bake cancelled")
