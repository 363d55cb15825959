"""The radiosity system ``B_i = E_i + ρ_i Σ_j F_ij B_j`` solved by gathering (Jacobi) sweeps.

Each sweep gathers ``H = F B`` along the ray-cast links (one ``bincount`` per channel, over
the links) and sets ``B = E + ρ H``. Which and why: gathering rather than shooting, because
with ray-cast form factors a patch's gathered radiance is the mean of what *its own* rays met,
so (a) every row sums to 1 exactly and a furnace (uniform ρ, E) comes out exact at every patch,
and (b) each patch's standard error follows from its own rays' spread. Shooting the same
links (the progressive refinement of Cohen et al. 1988, all patches at once, tried first)
conserves energy exactly but estimates a patch from the rays *others* happened to land on it:
in a furnace at ρ = 0.5 with 64 rays per patch its patches ranged from 1.67 to 2.39 (exact 2).
All patches sweep at once (Jacobi) rather than one at a time: vectorized.

The residual is the radiosity added by the last sweep in power, ``Σ π A ΔB / Σ π A E`` (what
progressive refinement calls unshot power over emitted power); it falls as ``ρ^k`` in a
furnace, ~180 sweeps at ρ = 0.95 for 1e-4. Energy is then accounted as gathered:
absorbed ``π A (1 - ρ) H``, escaped ``π A B`` times the row's misses, lost ``π A B`` times its
back-face hits (back sides are not solved); in a closed scene ``emitted - absorbed`` equals
the residual up to the Monte Carlo reciprocity error of the links (``A_i F_ij ≠ A_j F_ji`` by
noise), which falls as the rays grow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

try:  # optional fast path for the sweeps (Blender ships without scipy)
    import scipy.sparse as _sp
except ImportError:  # pragma: no cover
    _sp = None

__all__ = ["Solution", "gather"]


@dataclass
class Solution:
    """Patch radiance and the energy bookkeeping of :func:`gather` (power per RGB channel).

    Attributes
    ----------
    radiance : (p, 3) float64
    incident : (p, 3) float64
        ``H = F B`` (plus the direct term), the gathered radiance.
    stderr : (p, 3) float64
        ``ρ`` times the spread of the radiance the patch's rays met, over ``sqrt(N)``.
    emitted, absorbed, escaped, lost : (3,) float64
    iterations : int
    residual : float
    history : list of float
    """

    radiance: np.ndarray
    incident: np.ndarray
    stderr: np.ndarray
    emitted: np.ndarray
    absorbed: np.ndarray
    escaped: np.ndarray
    lost: np.ndarray
    iterations: int
    residual: float
    history: list = field(default_factory=list)

    @property
    def energy_balance(self):
        """(emitted - absorbed - escaped - lost) / emitted, summed over the channels."""
        e = self.emitted.sum()
        return float((e - self.absorbed.sum() - self.escaped.sum() - self.lost.sum()) / e) if e > 0 else 0.0


def _gather_links(links, B, p, square=False):
    """(p, 3): ``Σ_j F_ij B_j`` (or ``B_j²``) along the links, one contiguous channel at a time
    (for millions of links 25% faster than one row gather and one ``bincount`` over (link,
    channel) slots, which saves calls only on small scenes)."""
    out = np.empty((p, 3))
    for c in range(3):
        b = np.ascontiguousarray(B[:, c])[links.dst]
        out[:, c] = np.bincount(links.src, links.weight * (b * b if square else b), minlength=p)
    return out


def _link_operator(links, p):
    """callable(X (p, 3)) -> (p, 3): :func:`_gather_links` of ``X``, through scipy's CSR product
    when there is scipy (else that function). Why: the sweeps of a small scene are mostly
    call overhead (three gathers and ``bincount`` per sweep: 2 ms of the Cornell box's 16-ray
    bake); the CSR product does the three channels in one call. The same numbers: each row
    sums its links in the links' order (a stable sort by source keeps it), from 0, the
    products ``weight * X[dst]`` as ``bincount``'s weights."""
    if _sp is None:
        return lambda X: _gather_links(links, X, p)
    src, dst, weight = links.src, links.dst, links.weight
    if len(src) > 1 and (np.diff(src) < 0).any():
        order = np.argsort(src, kind="stable")
        src, dst, weight = src[order], dst[order], weight[order]
    indptr = np.zeros(p + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=p), out=indptr[1:])
    F = _sp.csr_matrix((np.asarray(weight, dtype=np.float64), dst, indptr), shape=(p, p))
    return lambda X: F @ np.ascontiguousarray(X, dtype=np.float64)


def _channel_slots(index, c=3):
    return (np.asarray(index, dtype=np.int64)[:, None] * c + np.arange(c)).ravel()


def channel_sums(index, values, n):
    """(n, c) float64: the rows of ``values`` (k, c) summed per ``index`` (k,), one ``bincount``."""
    values = np.asarray(values, dtype=np.float64)
    c = values.shape[1]
    return np.bincount(_channel_slots(index, c), values.ravel(), minlength=c * n).reshape(n, c)


def gather(links, area, rho, emission, direct=None, tolerance=1e-4, max_iterations=1000, progress=None,
           seen_emission=None):
    """Sweep ``B = E + ρ (F B + D)`` until the residual is below ``tolerance``.

    Parameters
    ----------
    links : :class:`.formfactors.Links`
    area : (p,) float64
    rho : (p, 3) float64
        Reflectance in [0, 1).
    emission : (p, 3) float64
        Emitted radiance.
    direct : (p, 3) float64, optional
        Incident radiance from outside the links (lights' irradiance / π, emitters' backs).
    tolerance : float
    max_iterations : int
    progress : callable(fraction), optional
    seen_emission : (p, 3) float64, optional
        The emission the links' rays see (default ``emission``; 0 where the emitters' light
        reaches the patches through ``direct`` instead, by light sampling): the sweeps gather
        ``F (B - E + seen_emission)``.

    Returns
    -------
    Solution
    """
    p = len(area)
    rho = np.asarray(rho, dtype=np.float64)
    if (rho < 0).any() or (rho >= 1).any():
        raise ValueError("reflectance must lie in [0, 1) (a reflectance of 1 never converges)")
    E = np.asarray(emission, dtype=np.float64)
    D = np.zeros((p, 3)) if direct is None else np.asarray(direct, dtype=np.float64)
    w = math.pi * np.asarray(area, dtype=np.float64)[:, None]
    seen = E if seen_emission is None else np.asarray(seen_emission, dtype=np.float64)
    # the light that enters the system, in W: what leaves the emitters along the links, and the
    # direct light (with light sampling, the emitters' power that reaches a patch directly)
    emitted = (w * (seen + D)).sum(axis=0)
    scale = emitted.sum()
    B = E + rho * D
    H = D.copy()
    history = []
    residual = float((w * rho * D).sum() / scale) if scale > 0 else 0.0
    it = 0
    F = _link_operator(links, p)
    while it < max_iterations and scale > 0 and (residual > tolerance or it == 0):
        H = F(B - E + seen) + D
        new = E + rho * H
        residual = float((w * np.abs(new - B)).sum() / scale)
        B = new
        it += 1
        history.append(residual)
        if progress is not None and len(history) > 1 and history[-2] > residual > 0 and tolerance > 0:
            left = math.log(tolerance / residual) / math.log(residual / history[-2])
            progress(min(1.0, it / (it + max(0.0, left))))
    X = B - E + seen
    second = F(X * X)
    N = max(links.samples, 2)
    spread = np.maximum(second - (H - D) ** 2, 0.0) * N / (N - 1)
    stderr = rho * np.sqrt(spread / N)
    absorbed = (w * (1 - rho) * H).sum(axis=0)
    out = w * (B - E + seen)  # what leaves along the links
    escaped = (out * links.miss[:, None]).sum(axis=0)
    lost = (out * links.back[:, None]).sum(axis=0)
    return Solution(B, H, stderr, emitted, absorbed, escaped, lost, it, residual, history)
