"""Signed-distance primitives and CSG, as fields for the same polygonizer as the metaballs.

A node has ``distance(P) -> d`` and ``distance_and_gradient(P) -> (d, g)`` (negative inside),
``bounds()`` (a box holding the solid) and a Lipschitz constant (1 for exact distances; min, max
and the polynomial smooth minimum of Quilez keep it, since their gradients are convex
combinations of their operands'). :func:`sdf_field` wraps a node as a field with ``F = -d``
and threshold 0, so "inside" is ``F > 0`` as for the metaballs.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["sdf_field", "Sphere", "Box", "Cylinder", "Torus", "Union", "Intersection",
           "Difference", "SmoothUnion"]


def _vec(v):
    v = np.asarray(v, dtype=np.float64).reshape(3)
    if not np.isfinite(v).all():
        raise ValueError("SDF primitive parameters must be finite")
    return v


def _positive(x, name):
    x = float(x)
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a finite number > 0 (got {x})")
    return x


def _safe_unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0), n[..., 0]


class _Node:
    lipschitz = 1.0

    def distance(self, P):
        return self.distance_and_gradient(P)[0]


class Sphere(_Node):
    """Sphere of ``radius`` around ``center``."""

    def __init__(self, center=(0, 0, 0), radius=1.0):
        self.c, self.r = _vec(center), _positive(radius, "sphere radius")

    def distance_and_gradient(self, P):
        u, n = _safe_unit(P - self.c)
        return n - self.r, u

    def bounds(self):
        return self.c - self.r, self.c + self.r


class Box(_Node):
    """Axis-aligned box of half-extents ``half`` around ``center``."""

    def __init__(self, center=(0, 0, 0), half=(1, 1, 1)):
        self.c, self.h = _vec(center), _vec(half)
        if (self.h <= 0).any():
            raise ValueError("box half-extents must be > 0")

    def distance_and_gradient(self, P):
        x = P - self.c
        q = np.abs(x) - self.h
        outer = np.maximum(q, 0.0)
        u, n = _safe_unit(outer)
        inner = np.minimum(q.max(axis=1), 0.0)
        g_in = np.zeros_like(q)
        g_in[np.arange(len(q)), q.argmax(axis=1)] = 1.0
        g = np.where((n > 0)[:, None], u, g_in) * np.where(x < 0, -1.0, 1.0)
        return n + inner, g

    def bounds(self):
        return self.c - self.h, self.c + self.h


class Cylinder(_Node):
    """Capped cylinder along z: ``radius``, half-height ``half_height``."""

    def __init__(self, center=(0, 0, 0), radius=1.0, half_height=1.0):
        self.c = _vec(center)
        self.r, self.hh = _positive(radius, "cylinder radius"), _positive(half_height, "half-height")

    def distance_and_gradient(self, P):
        x = P - self.c
        radial, rn = _safe_unit(np.column_stack([x[:, 0], x[:, 1], np.zeros(len(x))]))
        axial = np.zeros_like(x)
        axial[:, 2] = np.where(x[:, 2] < 0, -1.0, 1.0)
        a, b = rn - self.r, np.abs(x[:, 2]) - self.hh
        oa, ob = np.maximum(a, 0), np.maximum(b, 0)
        n = np.hypot(oa, ob)
        d = np.minimum(np.maximum(a, b), 0.0) + n
        nn = np.where(n > 0, n, 1.0)
        g_out = (oa / nn)[:, None] * radial + (ob / nn)[:, None] * axial
        g_in = np.where((a > b)[:, None], radial, axial)
        return d, np.where((n > 0)[:, None], g_out, g_in)

    def bounds(self):
        e = np.array([self.r, self.r, self.hh])
        return self.c - e, self.c + e


class Torus(_Node):
    """Torus in the xy plane: ``major`` radius of the centre circle, ``minor`` of the tube."""

    def __init__(self, center=(0, 0, 0), major=1.0, minor=0.25):
        self.c = _vec(center)
        self.R, self.r = _positive(major, "major radius"), _positive(minor, "minor radius")

    def distance_and_gradient(self, P):
        x = P - self.c
        radial, rn = _safe_unit(np.column_stack([x[:, 0], x[:, 1], np.zeros(len(x))]))
        q0, q1 = rn - self.R, x[:, 2]
        n = np.hypot(q0, q1)
        nn = np.where(n > 0, n, 1.0)
        g = (q0 / nn)[:, None] * radial
        g[:, 2] += q1 / nn
        return n - self.r, g

    def bounds(self):
        e = np.array([self.R + self.r, self.R + self.r, self.r])
        return self.c - e, self.c + e


class _Binary(_Node):
    def __init__(self, a, b):
        self.a, self.b = a, b
        self.lipschitz = max(a.lipschitz, b.lipschitz)


class Union(_Binary):
    def distance_and_gradient(self, P):
        (da, ga), (db, gb) = self.a.distance_and_gradient(P), self.b.distance_and_gradient(P)
        pick = da <= db
        return np.where(pick, da, db), np.where(pick[:, None], ga, gb)

    def bounds(self):
        (la, ha), (lb, hb) = self.a.bounds(), self.b.bounds()
        return np.minimum(la, lb), np.maximum(ha, hb)


class Intersection(_Binary):
    def distance_and_gradient(self, P):
        (da, ga), (db, gb) = self.a.distance_and_gradient(P), self.b.distance_and_gradient(P)
        pick = da >= db
        return np.where(pick, da, db), np.where(pick[:, None], ga, gb)

    def bounds(self):
        (la, ha), (lb, hb) = self.a.bounds(), self.b.bounds()
        return np.maximum(la, lb), np.minimum(ha, hb)


class Difference(_Binary):
    """``a`` minus ``b``."""

    def distance_and_gradient(self, P):
        (da, ga), (db, gb) = self.a.distance_and_gradient(P), self.b.distance_and_gradient(P)
        pick = da >= -db
        return np.where(pick, da, -db), np.where(pick[:, None], ga, -gb)

    def bounds(self):
        return self.a.bounds()


class SmoothUnion(_Binary):
    """Polynomial smooth minimum with blend width ``k`` (Quilez): ``min - k h^2 / 4``."""

    def __init__(self, a, b, k=0.25):
        super().__init__(a, b)
        self.k = _positive(k, "blend width")

    def distance_and_gradient(self, P):
        (da, ga), (db, gb) = self.a.distance_and_gradient(P), self.b.distance_and_gradient(P)
        k = self.k
        h = np.maximum(k - np.abs(da - db), 0.0) / k
        d = np.minimum(da, db) - 0.25 * k * h * h
        # d/da of the blend: weight in [0, 1] of the nearer operand's gradient
        wa = np.where(da <= db, 1.0 - 0.5 * h, 0.5 * h)
        return d, wa[:, None] * ga + (1.0 - wa)[:, None] * gb

    def bounds(self):
        (la, ha), (lb, hb) = self.a.bounds(), self.b.bounds()
        return np.minimum(la, lb) - self.k, np.maximum(ha, hb) + self.k


class SDFField:
    """A signed-distance tree as a field: ``F = -d``, threshold 0 (see :func:`sdf_field`)."""

    threshold = 0.0
    interval_cost = 1.2  # one value at the centre and a Lipschitz spread, in point evaluations

    def __init__(self, node):
        self.node = node

    def values(self, P):
        return -self.node.distance(np.asarray(P, dtype=np.float64).reshape(-1, 3))

    def values_and_gradients(self, P):
        d, g = self.node.distance_and_gradient(np.asarray(P, dtype=np.float64).reshape(-1, 3))
        return -d, -g

    def bounds(self):
        lo, hi = self.node.bounds()
        return (lo, hi) if (hi > lo).all() else None

    def feature_size(self):
        lo, hi = self.node.bounds()
        return float(np.min(hi - lo)) / 8.0

    def interval(self, C, half):
        """``F(c) -+ L * half * sqrt(3)``: the Lipschitz bound over each cube."""
        v = self.values(C)
        spread = self.node.lipschitz * float(half) * math.sqrt(3.0)
        return v - spread, v + spread


def sdf_field(node):
    """Wrap an SDF node tree as a field for :func:`~.polygonize.polygonize`.

    Parameters
    ----------
    node : Sphere, Box, Cylinder, Torus, Union, Intersection, Difference or SmoothUnion

    Returns
    -------
    SDFField
        ``values(P)``, ``values_and_gradients(P)``, ``interval(C, half)``, ``bounds()``.

    Examples
    --------
    >>> f = sdf_field(Difference(Box(half=(1, 1, 1)), Sphere(radius=1.2)))
    >>> float(f.values(np.zeros((1, 3)))[0]) < 0
    True
    """
    return SDFField(node)
