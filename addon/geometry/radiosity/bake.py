"""The radiosity bake: patches, form factors, lights, the shooting solve, and a final gather.

``radiosity_steps`` runs the phases as a generator (yielding the fraction done, so a UI can
show progress and stop it), returning a :class:`Radiosity`:

1. *patches*: receiver and reflector triangles split to the patch size; occluders are single
   patches that absorb (ρ = 0) but still emit;
2. *form factors*: ``samples`` cosine-weighted rays from every patch, their first hits
   (:mod:`.formfactors`); a ray meeting the back of an emitter sees its emission (Cycles'
   emission is two-sided, so is ours), any other back face is black (back sides are not solved);
3. *direct light*: emitters covering under a quarter of the area are light-sampled
   (:mod:`.emitters`: shadow rays to points on them, as Cycles does for its mesh lights), at
   every patch and output point; larger ones (a furnace) are met by the rays; Blender's lights
   by shadow rays (:mod:`.lights`);
4. *solve*: :func:`.solve.gather` to the tolerance, at most ``max_iterations`` sweeps;
5. *gather* (at the output points: vertices or texels): ``samples`` rays from each point,
   ``L = E + ρ (mean of the radiance met + E_lights / π)``, so the output is not piecewise
   constant; a hit closer than ``near`` patch sizes is re-lit at the hit point
   (:class:`_NearHits`); the standard error is the stratified one of the radiance met
   (:func:`.emitters.strata_variance`).

Back sides (``two_sided``): the reflecting patches whose backs the form-factor rays met get a
patch of their own facing the other way, which casts its own rays and is solved with the rest.

Threads: the gather's first round of rays and its emitter light samples do not depend on the
solve, so with a parallel engine they run on a thread of their own from the end of phase 1
(:class:`_GatherAhead`) while phases 2-4 run; the phases' times then overlap (``gather`` is
what is left of it after the solve).

Everything runs on the scene mapped to the unit box (as the AO bake), in float64 except the
rays (float32, the engines').
"""

from __future__ import annotations

import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..occlusion.ao import BakeCancelled, drive
from ..occlusion.closest import closest_hit
from ..occlusion.raycast import ENGINES, make_engine
from .emitters import EmitterSampler, sample_mean, strata_variance
from .formfactors import cast_rays, form_factor_steps, merge_links, patch_points, relink_backs
from .lights import irradiance
from .patches import split_patches
from .solve import channel_sums, gather

__all__ = ["RadiositySettings", "Radiosity", "radiosity", "radiosity_steps", "BakeCancelled"]


@dataclass
class RadiositySettings:
    """Options of the bake.

    patch_size : float
        Largest patch edge in scene units (0: the triangles as they are).
    samples : int
        Rays per output point for the final gather (and per patch when there is no gather).
    patch_samples : int
        Rays per patch for the form factors (0: a quarter of ``samples``, at least 8 and at
        most ``samples``; ``samples`` when there is no final gather). Why fewer: a patch's
        noise reaches an output point only through the few of its gather rays that meet that
        patch, averaged with the rest, while the gather's own noise reaches it whole. On the
        Cornell box (845 vertices, 1,440 patches; error against a 2,048-ray bake, 3 seeds): at
        64 gather rays 16 patch rays give 0.00193 against 0.00186 with 64, at 55% of the CPU
        time; at 256, 64 patch rays 0.00072 against 0.00071, at 68%; at 32, 4 patch rays
        0.00357 against 0.00339 with 8 (hence the floor of 8).
    tolerance : float
        Stop when unshot / emitted power is below this.
    max_iterations : int
        Sweeps at most.
    bounces : int
        0: no limit; else at most this many sweeps (the gather adds the last reflection, so the
        output carries light reflected up to ``bounces + 1`` times: Cycles' bounce count).
    gather : bool
        Final gather at the output points (else their patches' radiance, interpolated).
    light_samples : int
        Points per area light.
    two_sided : bool
        Solve the back sides the rays meet as patches of their own (else they are black and
        their light is counted in ``lost_on_backs``).
    near : float
        Final gather: hits nearer than this many patch sizes are lit by a light sample at the
        hit point instead of their patch's flat direct term (0: never; inf: every hit).
    seed : int
    engine : str
    threads : int
        0: one per core.
    smoothing : bool
        The scene's outputs (:func:`.scene.scene_steps`: vertices, texels) each from a local fit
        of its neighbours on the same sheet where that has less noise and fits
        (:mod:`.smoothing`); the bare kernel has no mesh and never smooths.
    """

    patch_size: float = 0.0
    samples: int = 64
    patch_samples: int = 0
    tolerance: float = 1e-4
    max_iterations: int = 1000
    bounces: int = 0
    gather: bool = True
    light_samples: int = 16
    near: float = 2.0
    two_sided: bool = True
    seed: int = 0
    engine: str = "auto"
    threads: int = 0
    smoothing: bool = True

    def validate(self):
        checks = ((np.isfinite(self.patch_size) and self.patch_size >= 0, "patch size must be >= 0", self.patch_size),
                  (int(self.samples) >= 1, "samples must be >= 1", self.samples),
                  (int(self.patch_samples) >= 0, "patch samples must be >= 0 (0: a quarter of the samples)",
                   self.patch_samples),
                  (self.tolerance >= 0, "tolerance must be >= 0", self.tolerance),
                  (int(self.max_iterations) >= 1, "max iterations must be >= 1", self.max_iterations),
                  (int(self.bounces) >= 0, "bounces must be >= 0 (0: no limit)", self.bounces),
                  (int(self.light_samples) >= 1, "light samples must be >= 1", self.light_samples),
                  (self.near >= 0, "near must be >= 0 (0: never re-light the gather's near hits)", self.near),
                  (self.engine in ENGINES, f"ray engine must be one of {', '.join(ENGINES)}", self.engine))
        for ok, message, value in checks:
            if not ok:
                raise ValueError(f"{message} (got {value!r})")
        return self

    def patch_rays(self, gathered=True):
        """Rays per patch: ``patch_samples``, or by default a quarter of ``samples`` (at least 8,
        at most ``samples``) when a final gather follows (``gathered``), else ``samples``."""
        if int(self.patch_samples):
            return int(self.patch_samples)
        m = int(self.samples)
        return min(m, max(8, m // 4)) if gathered and self.gather else m


@dataclass
class Radiosity:
    """The result.

    patch_radiance, patch_stderr : (p, 3) float64
        Outgoing radiance (scene-linear RGB) of every patch and its standard error.
    radiance, stderr : (k, 3) float64
        At the output points (empty when none were given).
    patches : :class:`.patches.Patches`
    solution : :class:`.solve.Solution`
    rays : int
    engine : str
    phases : dict of float, seconds per phase
    """

    patch_radiance: np.ndarray
    patch_stderr: np.ndarray
    radiance: np.ndarray
    stderr: np.ndarray
    patches: object
    solution: object
    rays: int
    engine: str
    settings: RadiositySettings
    phases: dict = field(default_factory=dict)
    time_s: float = 0.0
    back_patches: int = 0

    def summary(self):
        s = self.solution
        err = self.stderr if len(self.stderr) else self.patch_stderr
        return {"patches": len(self.patches), "back_patches": int(self.back_patches), "rays": int(self.rays), "iterations": int(s.iterations),
                "residual": float(s.residual), "energy_balance": s.energy_balance,
                "emitted": float(s.emitted.sum()), "absorbed": float(s.absorbed.sum()),
                "escaped": float(s.escaped.sum()), "lost_on_backs": float(s.lost.sum()),
                "radiance_mean": float(self.radiance.mean()) if len(self.radiance) else float(
                    self.patch_radiance.mean()),
                "stderr_mean": float(err.mean()) if len(err) else 0.0,
                "stderr_max": float(err.max()) if len(err) else 0.0,
                "engine": self.engine, "phases_s": {k: round(v, 4) for k, v in self.phases.items()},
                "time_s": self.time_s}


def radiosity(*args, progress=None, **kwargs):
    """:func:`radiosity_steps` run to the end; ``progress(fraction) -> False`` cancels
    (:class:`BakeCancelled`)."""
    return drive(radiosity_steps(*args, **kwargs), progress)


def radiosity_steps(V, T, rho, emission, settings=None, reflects=None, lights=(), points=None, reflectance=None):
    """Generator: yields the fraction done, returns a :class:`Radiosity`.

    Parameters
    ----------
    V : (n, 3) float64
        World-space vertices of every triangle of the scene.
    T : (m, 3) int64
    rho : (m, 3) float64
        Diffuse reflectance (linear RGB in [0, 1)) per triangle.
    emission : (m, 3) float64
        Emitted radiance per triangle (colour x strength).
    settings : RadiositySettings
    reflects : (m,) bool, optional
        Triangles solved as patches (receivers and reflectors); the others are occluders (one
        patch each, ρ = 0). Default: all.
    lights : sequence of :class:`.lights.Light`
    points : tuple (P, N, rho_p, emission_p), optional
        Output points ((k, 3) world positions, unit normals, reflectance, emitted radiance) for
        the final gather.
    reflectance : callable(triangle (q,), bary (q, 3)) -> (q, 3), optional
        The reflectance at a point of a triangle (textures), read at every patch's centroid;
        default ``rho`` of the patch's triangle.
    """
    settings = (settings or RadiositySettings()).validate()
    start = time.perf_counter()
    phases = {}
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T, dtype=np.int64).reshape(-1, 3)
    rho = np.broadcast_to(np.asarray(rho, dtype=np.float64), (len(T), 3))
    emission = np.broadcast_to(np.asarray(emission, dtype=np.float64), (len(T), 3))
    if not len(T) or not np.isfinite(V).all():
        raise ValueError("the scene has no triangles or non-finite coordinates")
    if (rho < 0).any() or (rho >= 1).any():
        raise ValueError("reflectance must lie in [0, 1): a base colour of 1 reflects everything and never converges")
    if (emission < 0).any():
        raise ValueError("emission must be >= 0")
    reflects = np.ones(len(T), bool) if reflects is None else np.asarray(reflects, bool)
    lo, hi = V.min(axis=0), V.max(axis=0)
    centre, scale = (lo + hi) / 2, 1.0 / max(float((hi - lo).max()), 1e-300)
    U = (V - centre) * scale

    # 1. patches: the reflecting triangles split, the occluders whole
    t0 = time.perf_counter()
    refl = np.flatnonzero(reflects)
    occl = np.flatnonzero(~reflects)
    a = split_patches(U, T[refl], settings.patch_size * scale)
    b = split_patches(U, T[occl], 0.0)
    patches = type(a)(*(np.concatenate([x, y]) for x, y in zip(
        (a.corners, refl[a.triangle], a.bary, a.area, a.normal),
        (b.corners, occl[b.triangle], b.bary, b.area, b.normal))))
    p = len(patches)
    p_rho = (rho[patches.triangle] if reflectance is None else
             np.clip(reflectance(patches.triangle, patches.bary), 0.0, 0.999)).copy()
    p_rho[len(a):] = 0.0
    p_emit = emission[patches.triangle]
    soup = patches.corners.reshape(-1, 3)
    engine = make_engine(soup, np.arange(3 * p).reshape(p, 3), settings.engine, back_faces=True,
                         threads=settings.threads)
    # origins off their patch by 1e-4 of its size (at least 1e-7 of the scene box)
    offset = np.maximum(1e-4 * np.sqrt(patches.area), 1e-7)
    # the emitters sampled once (a back side is the same surface, and the sampling is two-sided)
    sampler = EmitterSampler(patches, p_emit) if EmitterSampler.worth_it(patches, p_emit) else None
    gathered = points is not None and settings.gather
    if points is not None:
        P, N, rho_p, emit_p = (np.asarray(x, dtype=np.float64) for x in points)
        N = N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)
        Pu = (P - centre) * scale
    relight = settings.near > 0 and (sampler is not None or len(lights) > 0)
    ahead = _GatherAhead(engine, Pu, N, sampler, settings, relight) if gathered else None
    phases["patches"] = time.perf_counter() - t0
    yield 0.02

    # 2. form factors
    t0 = time.perf_counter()
    m = settings.patch_rays(points is not None)
    links = yield from _scaled(form_factor_steps(engine, patches, m, settings.seed, offset, near=settings.near),
                               0.02, 0.65)
    rays = links.rays
    # back sides: the reflecting patches whose backs the rays met get a back side of their own
    # (a patch facing the other way, the same reflectance and emission), which casts its rays
    # too; a ray meeting their back then sees it (Cycles shades both sides of every face)
    back_of = None
    if settings.two_sided and len(links.back_dst):
        seen = np.unique(links.back_dst)
        seen = seen[(p_rho[seen] > 0).any(axis=1)]
        if len(seen):
            back_of = np.full(p, -1, dtype=np.int64)
            back_of[seen] = p + np.arange(len(seen))
            patches = type(patches)(np.concatenate([patches.corners, patches.corners[seen, ::-1]]),
                                    np.concatenate([patches.triangle, patches.triangle[seen]]),
                                    np.concatenate([patches.bary, patches.bary[seen]]),
                                    np.concatenate([patches.area, patches.area[seen]]),
                                    np.concatenate([patches.normal, -patches.normal[seen]]))
            p_rho, p_emit = np.concatenate([p_rho, p_rho[seen]]), np.concatenate([p_emit, p_emit[seen]])
            offset = np.concatenate([offset, offset[seen]])
            links = relink_backs(links, back_of, len(patches))
            more = yield from _scaled(form_factor_steps(engine, patches, m, settings.seed, offset, tag=1,
                                                        rows=np.arange(p, len(patches)), near=settings.near,
                                                        back_of=back_of), 0.65, 0.7)
            links = merge_links(links, more)
            rays += more.rays
            p = len(patches)
    phases["form_factors"] = time.perf_counter() - t0

    # 3. direct terms: light sampling of small emitters, else the emitters' backs seen by the
    # rays (Cycles' emission is two-sided); Blender's lights
    t0 = time.perf_counter()
    area_w = patches.area / scale**2
    direct = np.zeros((p, 3))
    direct_var = np.zeros((p, 3))
    rng = np.random.default_rng([settings.seed, 3])
    if sampler is not None:
        on_patch = patch_points(rng, patches.corners, 1)[:, 0]
        # a quarter of the patch rays: the patches' direct light reaches the output only through
        # far gather hits (the near ones are re-lit at the hit point), where it averages out
        # (on the Cornell box 4 instead of 16 at 16 patch rays: the same error, 20% less time)
        k_light = min(m, max(4, m // 4))
        direct, direct_var = sampler.incident(engine, on_patch + patches.normal * offset[:, None], patches.normal,
                                              k_light, rng)
        rays += p * k_light
    elif len(links.back_src) and p_emit.any():
        w = links.back_weight[:, None] * p_emit[links.back_dst]
        direct += channel_sums(links.back_src, w, p)
    seen_emit = p_emit if sampler is None else np.zeros_like(p_emit)
    if len(lights):
        visible = _visibility(engine, centre, scale)
        Ppts = patches.centroid / scale + centre
        E_l = irradiance(lights, Ppts + patches.normal * (1e-5 / scale), patches.normal, visible,
                         settings.light_samples, settings.seed)
        direct += E_l / math.pi
        rays += p * len(lights) * settings.light_samples
    # the rays that met a patch close by see the direct light at their hit point, not the
    # patch's flat mean (see _gather): a correction of the gathered radiance, fixed through
    # the sweeps, so it joins the direct term (and the energy bookkeeping with it)
    direct_at = _direct_at(engine, sampler, lights, centre, scale, settings)
    flat_direct = direct
    if direct_at is not None and links.near_src is not None and len(links.near_src):
        q = links.near_dst
        n_q = patches.normal[q]
        here = direct_at(links.near_point, n_q, np.random.default_rng([settings.seed, 6]))
        x = p_rho[q] * (here - flat_direct[q]) / m
        direct = flat_direct + channel_sums(links.near_src, x, p)
        rays += len(q) * (1 if sampler is not None else 0) + len(q) * len(lights) * settings.light_samples
    phases["lights"] = time.perf_counter() - t0
    yield 0.72

    # 4. solve: gathering sweeps
    t0 = time.perf_counter()
    limit = int(settings.max_iterations) if not settings.bounces else min(int(settings.max_iterations),
                                                                          int(settings.bounces))
    solution = gather(links, area_w, p_rho, p_emit, direct, tolerance=settings.tolerance, max_iterations=limit,
                      seen_emission=seen_emit)
    B = solution.radiance
    B_err = np.sqrt(solution.stderr**2 + p_rho**2 * direct_var)
    phases["solve"] = time.perf_counter() - t0
    yield 0.75

    # 5. gather at the output points
    t0 = time.perf_counter()
    m = int(settings.samples)
    radiance = stderr = np.zeros((0, 3))
    if points is not None:
        if settings.gather:
            near = _NearHits(np.sqrt(patches.area), p_rho, flat_direct, solution.incident, direct_at, settings.near,
                             back_of=back_of, normal=patches.normal)
            radiance, stderr, g_rays = yield from _gather(engine, Pu, N, rho_p, emit_p, B - p_emit + seen_emit,
                                                          seen_emit, m, settings.seed, 0.75, 0.97, near, back_of,
                                                          first=ahead.rays)
            rays += g_rays
            if sampler is not None:
                d, dv = ahead.light()
                radiance = radiance + rho_p * d
                stderr = np.sqrt(stderr**2 + rho_p**2 * dv)
                rays += len(P) * m
        else:
            radiance, stderr = _nearest_patch(engine, (P - centre) * scale, N, B, B_err)
        if len(lights):
            visible = _visibility(engine, centre, scale)
            lift = N * (1e-5 / scale)
            E_l, E_var = irradiance(lights, P + lift, N, visible, settings.light_samples, settings.seed + 1,
                                    with_variance=True)
            radiance = radiance + rho_p * E_l / math.pi
            stderr = np.sqrt(stderr**2 + rho_p**2 * E_var / math.pi**2)
            rays += len(P) * len(lights) * settings.light_samples
    phases["gather"] = time.perf_counter() - t0
    yield 1.0
    return Radiosity(B, B_err, radiance, stderr, patches, solution, rays, engine.name, settings, phases,
                     time.perf_counter() - start, 0 if back_of is None else int((back_of >= 0).sum()))


def _scaled(steps, lo, hi):
    """Run a sub-generator, yielding its fractions mapped to [lo, hi]; return its value."""
    while True:
        try:
            f = next(steps)
        except StopIteration as stop:
            return stop.value
        yield lo + (hi - lo) * f


def _visibility(engine, centre, scale):
    """Shadow rays in world units on the unit-box engine."""
    def visible(P, D, dist):
        if not len(P):
            return np.zeros(0, bool)
        o = (P - centre) * scale + D * 1e-6
        t = np.minimum(dist * scale - 2e-6, 1e30)
        return ~engine.occluded(o, D, np.maximum(t, 0))
    return visible


@dataclass
class _NearHits:
    """What the final gather needs to re-light the patches its rays meet close by.

    size : (p,) patch sizes (sqrt of the area); rho, direct, incident : (p, 3) the patches'
    reflectance, flat direct incident radiance, and whole incident radiance (direct plus
    gathered); direct_at : callable(X (q, 3), n (q, 3), rng) -> (q, 3), the direct incident
    radiance at points; factor : a hit nearer than ``factor`` patch sizes is re-lit (0: none,
    inf: every hit); depth : how many bounces from a re-lit point are traced before the flat
    patches are read.
    """

    size: np.ndarray
    rho: np.ndarray
    direct: np.ndarray
    incident: np.ndarray
    direct_at: object
    factor: float
    depth: int = 1
    back_of: np.ndarray = None
    normal: np.ndarray = None

    def close(self, met, front, t, idx):
        return met & front & (t < self.factor * self.size[idx])

    def radiance(self, engine, X, q, B, p_emit, rng, depth=1):
        """(k, 3): the outgoing radiance (as the gathers see it, ``B``) of patch ``q`` at its points
        ``X``: its emission seen, plus ``ρ`` times the direct light at ``X`` (one light sample)
        and, ``depth`` > 0, the indirect light at ``X`` from one cosine-weighted ray (whose own
        near hit is re-lit for its direct light only); ``depth`` 0: the patch's flat indirect."""
        n = self.normal[q]
        rho = self.rho[q]
        here = self.direct_at(X, n, rng)
        if depth <= 0:
            return B[q] - rho * self.direct[q] + rho * here
        prim, front, d, t = cast_rays(engine, X, n, 1, int(rng.integers(1 << 30)), 1e-5, 7, distances=True)
        prim, front, d, t = prim[:, 0], front[:, 0], d[:, 0], t[:, 0]
        met = prim >= 0
        idx = np.where(met, prim, 0)
        ind = _seen(met, front, idx, B, p_emit, self.back_of)
        close = self.close(met, front, t, idx)
        if close.any():
            Y = X[close] + 1e-5 * n[close] + t[close, None] * d[close]
            ind[close] = self.radiance(engine, Y, idx[close], B, p_emit, rng, depth - 1)
        return B[q] - rho * self.incident[q] + rho * (here + ind)


def _direct_at(engine, sampler, lights, centre, scale, settings):
    """callable(X, n, rng) -> (q, 3): the direct incident radiance at unit-box points X with
    normals n, by one light sample of the emitters and ``light_samples`` per light (the same
    estimators as the patches' direct term), or None when there is no direct light."""
    if sampler is None and not len(lights):
        return None

    def direct_at(X, n, rng):
        out = np.zeros((len(X), 3))
        if sampler is not None:
            out += sampler.incident(engine, X, n, 1, rng)[0]
        if len(lights):
            out += irradiance(lights, X / scale + centre + n * (1e-5 / scale), n, _visibility(engine, centre, scale),
                              settings.light_samples, int(rng.integers(1 << 30))) / math.pi
        return out
    return direct_at


def _seen(met, front, idx, B, p_emit, back_of):
    """(..., 3): what rays see: ``B`` of the patch met on its front; on a back, its back side's
    ``B`` when it has one, else the emission (two-sided emitters, as Cycles), else black.

    One row gather from the table ``[B; p_emit; 0]`` (the row each ray reads picked first, on
    the integer index): three gathers and three ``where`` over (..., 3) before, a fifth of the
    16-ray gather's numpy."""
    p = len(B)
    table = np.concatenate([B, p_emit, np.zeros((1, 3))])
    row = np.where(met, idx + p, 2 * p)  # a back without a back side: the emission; a miss: black
    row = np.where(met & front, idx, row)
    if back_of is not None:
        bid = back_of[idx]
        row = np.where(met & ~front & (bid >= 0), bid, row)
    return np.take(table, row, axis=0)


class _GatherAhead:
    """The final gather's work that does not depend on the solve, started on a thread of its own
    while the form factors, the patches' light and the solve run: the first round of gather rays
    (all of them on a small scene: one round) and the emitters' light samples at the output
    points. Why: at 16-32 rays on the bench's box every phase is one round of ~10k rays, too few
    to split across the engine's threads with profit, and the call ran on one core while Cycles'
    bake uses both; the two halves are independent, so they overlap (the GIL is let go in
    Embree's and the C light sampler's calls and in numpy's loops). The results are the same
    numbers (each round keeps its own random stream): only the order of the work changes."""

    def __init__(self, engine, P, N, sampler, settings, relight):
        m, seed = int(settings.samples), settings.seed
        self._relight = relight
        per = _gather_round(m)
        self._jobs = (lambda: _gather_rays(engine, P[:per], N[:per], m, seed, 0, self._relight),
                      None if sampler is None else
                      lambda: sampler.incident(engine, P + N * 1e-5, N, m, np.random.default_rng([seed, 4])))
        self._futures = None
        if engine.parallel and engine.threads > 1:
            # its own thread, not the engine's tracing pool: these jobs wait on the leaf
            # queries they split onto that pool (tracing_pool); kept for the next bake
            pool = _ahead_pool()
            self._futures = [None if job is None else pool.submit(job) for job in self._jobs]

    def _get(self, i):
        if self._futures is None:
            return self._jobs[i]()
        return self._futures[i].result()

    def rays(self, relight):
        """The first round's :func:`_gather_rays` (``relight`` must be what it was made with)."""
        if relight != self._relight:
            raise RuntimeError("the gather's first round was cast without the distances it needs")
        return self._get(0)

    def light(self):
        """(mean, variance) of the emitters' light samples at the output points."""
        return self._get(1)


_AHEAD = []
_AHEAD_LOCK = threading.Lock()


def _ahead_pool():
    """The one thread that runs :class:`_GatherAhead`'s jobs, made on first use and kept
    (starting a thread costs 0.1-0.7 ms here, a share of a 16-ray bake)."""
    with _AHEAD_LOCK:
        if not _AHEAD:
            _AHEAD.append(ThreadPoolExecutor(max_workers=1, thread_name_prefix="advgfx-radiosity-gather"))
        return _AHEAD[0]


def _gather_round(m):
    """Output points per round of the final gather (``m`` rays each): ~0.5 M rays a round."""
    return max(1, (1 << 19) // m)


def _gather_rays(engine, P, N, m, seed, c, relight):
    """Round ``c`` of the final gather's rays from the points ``P`` (:func:`.cast_rays`)."""
    return cast_rays(engine, P, N, m, seed, 1e-5, (2, c), distances=relight)


def _gather(engine, P, N, rho_p, emit_p, B, p_emit, m, seed, lo, hi, near=None, back_of=None, first=None):
    """Final gather: ``m`` rays per point seeing ``B`` on fronts and ``p_emit`` on backs; returns
    (radiance, stderr, rays).

    ``near`` (:class:`_NearHits`): a front hit closer than ``near.factor`` patch sizes sees its
    patch's radiance with the patch's flat direct term replaced by the direct light at the hit
    point itself (one light sample there). Why: a point on a crease (a ceiling vertex on the
    back wall) sends half its rays into the neighbouring wall within a hair of the crease, where
    that wall's direct light goes to 0 (the lamp is edge-on), but the flat patch reads its mean:
    at 1,024 rays this made the Cornell box's crease vertices 0.005 too bright on average (up to
    0.055), the error floor of the bench; far hits average a patch's variation out.
    """
    k = len(P)
    L = np.zeros((k, 3))
    err = np.zeros((k, 3))
    per = _gather_round(m)
    relight = near is not None and near.direct_at is not None and near.factor > 0
    for c, a in enumerate(range(0, k, per)):
        z = min(k, a + per)
        got = first(relight) if c == 0 and first is not None else _gather_rays(engine, P[a:z], N[a:z], m, seed, c,
                                                                              relight)
        prim, front = got[0], got[1]
        met = prim >= 0
        idx = np.where(met, prim, 0)
        seen = _seen(met, front, idx, B, p_emit, back_of)
        if relight:
            d, t = got[2], got[3]
            close = near.close(met, front, t, idx)
            if close.any():
                o = (P[a:z] + 1e-5 * N[a:z])[:, None, :]
                X = np.broadcast_to(o, d.shape)[close] + t[close][:, None] * d[close]
                seen[close] = near.radiance(engine, X, idx[close], B, p_emit, np.random.default_rng([seed, 5, c]),
                                            near.depth)
        mean = sample_mean(seen)
        L[a:z] = emit_p[a:z] + rho_p[a:z] * mean
        err[a:z] = rho_p[a:z] * np.sqrt(strata_variance(seen))
        yield lo + (hi - lo) * z / k
    return L, err, k * m


def _nearest_patch(engine, P, N, B, B_err):
    """The radiance of the patch just under each point (a short ray back along the normal)."""
    o = P + N * 1e-5
    prim, _t = closest_hit(engine, o, -N, np.full(len(P), 1e-3))
    prim = np.where(prim >= 0, prim, 0)
    return B[prim], B_err[prim]
