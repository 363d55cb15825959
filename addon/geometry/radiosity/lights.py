"""Blender's lights as direct sources: irradiance at surface points, with shadow rays.

Conventions checked against Cycles' Combined bake of a 0.5-grey diffuse plane 1 m under each
light (bounces 0; ours/Cycles 0.9997-1.0000, the residual Cycles' own noise):

- point and spot of power ``P`` (W): intensity ``P / (4π)`` W/sr, irradiance
  ``P cos θ / (4π r²)``; a spot multiplies by ``smoothstep((cos α - cos(size/2)) / ((1 -
  cos(size/2)) blend))`` (1 inside a hard cone); a radius (soft shadows) is taken as 0;
- sun of strength ``S`` (W/m²): irradiance ``S cos θ`` (its angular size taken as 0);
- area of power ``P`` and area ``A``: a one-sided Lambertian emitter of radiance ``P / (π A)``
  on its local -Z side, sampled at stratified points of its square, rectangle, disk or ellipse.

A diffuse surface of reflectance ρ then sends ``ρ E / π`` of radiance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .emitters import strata_variance

__all__ = ["Light", "irradiance"]


@dataclass
class Light:
    """One light, in world space.

    kind : {'POINT', 'SPOT', 'SUN', 'AREA'}
    color : (3,) float, times ``energy`` (W, or W/m² for a sun)
    matrix : (4, 4) float64, the light object's world matrix (position; -Z is where it points)
    spot_size, spot_blend : float (SPOT)
    shape, size, size_y : AREA: 'SQUARE', 'RECTANGLE', 'DISK' or 'ELLIPSE' and its sizes
    """

    kind: str
    color: tuple
    energy: float
    matrix: np.ndarray
    spot_size: float = math.pi / 4
    spot_blend: float = 0.15
    shape: str = "SQUARE"
    size: float = 1.0
    size_y: float = 1.0

    @property
    def position(self):
        return np.asarray(self.matrix, dtype=np.float64)[:3, 3]

    @property
    def axis(self):
        """Unit direction the light points to (its local -Z)."""
        z = -np.asarray(self.matrix, dtype=np.float64)[:3, 2]
        return z / np.linalg.norm(z)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def irradiance(lights, P, N, visible, samples=16, seed=0, with_variance=False):
    """(k, 3) float64 irradiance (W/m², RGB) of the lights at points ``P`` with normals ``N``
    (with ``with_variance``: and the variance of that estimate, (k, 3); only area lights are
    sampled, the others are exact).

    Parameters
    ----------
    lights : sequence of :class:`Light`
    P, N : (k, 3) float64
        World-space points and unit normals.
    visible : callable(P, D, dist) -> (k,) bool
        Whether the segment from ``P`` along unit ``D`` is free up to ``dist`` (the shadow rays).
    samples : int
        Points per area light.
    """
    P = np.asarray(P, dtype=np.float64)
    N = np.asarray(N, dtype=np.float64)
    E = np.zeros((len(P), 3))
    var = np.zeros((len(P), 3))
    rng = np.random.default_rng([seed, 77])
    for light in lights:
        colour = np.asarray(light.color, dtype=np.float64)[:3] * light.energy
        if light.kind == "SUN":
            D = np.broadcast_to(-light.axis, P.shape)
            cos = N @ -light.axis
            ok = cos > 0
            ok[ok] = visible(P[ok], D[ok], np.full(ok.sum(), np.inf))
            E += np.where(ok, cos, 0.0)[:, None] * colour
        elif light.kind in ("POINT", "SPOT"):
            D = light.position - P
            r = np.linalg.norm(D, axis=1)
            D = D / np.where(r > 0, r, 1)[:, None]
            cos = np.einsum("ij,ij->i", N, D)
            f = np.where(cos > 0, cos / np.maximum(r, 1e-12) ** 2, 0.0) / (4 * math.pi)
            if light.kind == "SPOT":
                half = math.cos(light.spot_size / 2)
                c = -D @ light.axis
                smooth = (1 - half) * light.spot_blend
                f *= _smoothstep((c - half) / smooth) if smooth > 0 else (c > half)
            ok = f > 0
            ok[ok] = visible(P[ok], D[ok], r[ok])
            E += np.where(ok, f, 0.0)[:, None] * colour
        elif light.kind == "AREA":
            mean, v = _area(light, P, N, visible, samples, rng)
            E += mean[:, None] * colour
            var += v[:, None] * colour**2  # the lights' samples are independent of each other
        else:
            raise ValueError(f"unknown light type '{light.kind}'")
    return (E, var) if with_variance else E


def _area(light, P, N, visible, samples, rng):
    """Irradiance per watt of an area light, by ``samples`` stratified points of it per point,
    and the variance of that mean (the strata's, :func:`.emitters.strata_variance`): (k,) each."""
    M = np.asarray(light.matrix, dtype=np.float64)
    sx = light.size
    sy = light.size if light.shape in ("SQUARE", "DISK") else light.size_y
    k1 = max(1, int(round(math.sqrt(samples))))
    out = np.zeros((len(P), k1 * k1))  # stratum (a, b) in column a k1 + b
    ex, ey = M[:3, 0] * sx, M[:3, 1] * sy  # the light's edges in world space (object scale included)
    area = np.linalg.norm(np.cross(ex, ey))
    disk = light.shape in ("DISK", "ELLIPSE")
    if disk:
        area *= math.pi / 4
    if area <= 0:
        return np.zeros(len(P)), np.zeros(len(P))
    radiance = 1.0 / (math.pi * area)  # per watt
    for a in range(k1):
        for b in range(k1):
            u = (a + rng.random(len(P))) / k1
            v = (b + rng.random(len(P))) / k1
            if disk:  # polar map of the stratum to the ellipse
                rr, th = np.sqrt(u), 2 * math.pi * v
                u, v = 0.5 + 0.5 * rr * np.cos(th), 0.5 + 0.5 * rr * np.sin(th)
            Q = light.position + (u - 0.5)[:, None] * ex + (v - 0.5)[:, None] * ey
            D = Q - P
            r = np.linalg.norm(D, axis=1)
            D = D / np.where(r > 0, r, 1)[:, None]
            cos = np.einsum("ij,ij->i", N, D)
            cos_l = -D @ light.axis  # the light emits towards its -Z
            f = np.where((cos > 0) & (cos_l > 0), cos * cos_l / np.maximum(r, 1e-12) ** 2, 0.0)
            ok = f > 0
            ok[ok] = visible(P[ok], D[ok], r[ok] * (1 - 1e-6))
            out[:, a * k1 + b] = np.where(ok, f, 0.0)
    out *= radiance * area
    return out.mean(axis=1), strata_variance(out[:, :, None])[:, 0]
