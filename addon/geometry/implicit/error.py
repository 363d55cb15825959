"""First-order distance of mesh vertices to an implicit surface."""

from __future__ import annotations

import numpy as np

from ..mesh.bounds import bounding_box_diagonal, row_norms

__all__ = ["surface_error"]


def surface_error(field, V, diagonal=None):
    """``|F(v) - T| / |grad F(v)|`` over vertices: the first-order distance to ``F = T``.

    Parameters
    ----------
    field : object with ``threshold`` and ``values_and_gradients(P)``
    V : (n, 3) float64
        Vertex positions in the field's space.
    diagonal : float, optional
        Length the errors are divided by (default: the bounding-box diagonal of ``V``).

    Returns
    -------
    dict
        ``max``, ``mean`` (relative to ``diagonal``), ``max_abs``, ``mean_abs`` (scene units),
        ``diagonal``. A vertex where the gradient vanishes off the surface counts as infinite.

    Examples
    --------
    >>> from addon.geometry.implicit.sdf import Sphere, sdf_field
    >>> e = surface_error(sdf_field(Sphere(radius=1.0)), np.array([[1.1, 0, 0], [0, -1, 0]]))
    >>> round(e["max_abs"], 12), round(e["mean_abs"], 12)
    (0.1, 0.05)
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    if not len(V):
        raise ValueError("no vertices to measure")
    F, G = field.values_and_gradients(V)
    g = row_norms(G)
    r = np.abs(F - field.threshold)
    with np.errstate(divide="ignore", invalid="ignore"):
        dist = np.where(r == 0, 0.0, r / g)
    if diagonal is None:
        diagonal = bounding_box_diagonal(V)  # column by column: 25x the axis-0 reduction
    diagonal = diagonal if diagonal > 0 else 1.0
    mx, mean = float(dist.max()), float(dist.mean())
    return {"max": mx / diagonal, "mean": mean / diagonal, "max_abs": mx, "mean_abs": mean,
            "diagonal": float(diagonal)}
