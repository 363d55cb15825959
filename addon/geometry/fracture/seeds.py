"""Fracture seeds: uniform or impact-weighted inside a closed mesh, merged and checked.
"""

from __future__ import annotations

import numpy as np

from .cells import _MERGE_REL
from .inside import points_inside


def random_seeds(V, triangles, count, seed=0, max_rounds=64):
    """``count`` points uniformly distributed inside a closed mesh (rejection sampling).

    Reproducible: the same ``seed`` gives the same points.

    Returns
    -------
    (count, 3) float64
    """
    rng = np.random.default_rng(seed)
    lo, hi = V.min(axis=0), V.max(axis=0)
    found = []
    have = 0
    batch = max(64, 2 * int(count))
    for _ in range(max_rounds):
        p = rng.uniform(lo, hi, size=(batch, 3))
        p = p[points_inside(p, V, triangles)]
        found.append(p)
        have += len(p)
        if have >= count:
            break
    points = np.concatenate(found)[:count] if found else np.zeros((0, 3))
    if len(points) < count:
        raise ValueError(f"could only place {len(points)} of {count} seeds inside the mesh "
                         f"(is it closed, with nonzero volume?)")
    return points


def impact_seeds(V, triangles, count, center, radius, falloff=2.0, seed=0, max_rounds=64):
    """``count`` points inside a closed mesh clustered around an impact point.

    The distance from ``center`` is ``radius * u ** falloff`` with ``u`` uniform, in a uniform
    direction: ``falloff = 1/3`` is uniform in the ball, larger values pack the points towards
    the centre (density ~ r^(1/falloff - 3)).
    """
    rng = np.random.default_rng(seed)
    center = np.asarray(center, dtype=np.float64)
    if radius <= 0 or falloff <= 0:
        raise ValueError("impact radius and falloff must be positive")
    found, have = [], 0
    batch = max(64, 2 * int(count))
    for _ in range(max_rounds):
        d = rng.normal(size=(batch, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        p = center + d * (radius * rng.uniform(size=(batch, 1)) ** falloff)
        p = p[points_inside(p, V, triangles)]
        found.append(p)
        have += len(p)
        if have >= count:
            break
    points = np.concatenate(found)[:count]
    if len(points) < count:
        raise ValueError(f"could only place {len(points)} of {count} seeds inside the mesh near the "
                         f"impact point: move it onto the object or enlarge the radius")
    return points


def prepare_seeds(seeds, V, triangles):
    """Drop the seeds outside the mesh and merge coincident ones.

    Returns
    -------
    kept : (k, 3) float64
    outside : int
        How many seeds were outside the mesh (ignored).
    merged : int
        How many were within 1e-8 of the mesh size of an earlier seed (merged into it).
    """
    seeds = np.asarray(seeds, dtype=np.float64).reshape(-1, 3)
    if not np.isfinite(seeds).all():
        raise ValueError("seed points must be finite")
    inside = points_inside(seeds, V, triangles)
    outside = int((~inside).sum())
    seeds = seeds[inside]
    if len(seeds) < 2:
        return seeds, outside, 0
    tol = _MERGE_REL * float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    # sort along a generic direction: merge partners are neighbours within tol in that order
    key = seeds @ np.array([0.5773502691896258, 0.5773502691896257, 0.5773502691896259])
    order = np.argsort(key, kind="stable")
    dup = np.zeros(len(seeds), dtype=bool)
    s = seeds[order]
    for lag in range(1, len(s)):
        close_key = key[order][lag:] - key[order][:-lag] <= tol
        if not close_key.any():
            break
        near = close_key & (np.linalg.norm(s[lag:] - s[:-lag], axis=1) <= tol) & ~dup[order][:-lag]
        dup[order[lag:][near]] = True
    return seeds[~dup], outside, int(dup.sum())
