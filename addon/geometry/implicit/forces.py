"""Force (falloff) functions of metaball sources, as functions of ``q = r^2 / R^2``.

Every kernel is 1 at the centre, decreases monotonically in ``q`` (which the interval bound of
:mod:`.metaballs` relies on) and is 0 from ``q = support`` on:

- ``blender``: Blender's own ``(1 - q)^3`` (``densfunc`` in Blender's ``mball_tessellate.cc``).
- ``blinn``: Blinn's blobby molecules ``exp(-b r^2)`` with ``b = 3 / R^2`` (the same curvature
  at the centre as Blender's kernel), truncated where it falls below ``1e-6`` and shifted by that
  value so it stays continuous: the support becomes finite (``r < 2.146 R``).
- ``metaball``: Blinn's piecewise-quadratic "metaballs" (Nishimura et al. 1985):
  ``1 - 3 r^2/R^2`` for ``r <= R/3``, ``1.5 (1 - r/R)^2`` for ``R/3 <= r <= R``.
- ``soft``: Wyvill's soft objects (Wyvill, McPheeters, Wyvill 1986):
  ``1 - 4/9 q^3 + 17/9 q^2 - 22/9 q``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["falloff", "FORCES", "support"]

FORCES = ("blender", "blinn", "metaball", "soft")
_BLINN_EPS = 1e-6
_BLINN_B = 3.0
_BLINN_Q = math.log(1.0 / _BLINN_EPS) / _BLINN_B


def support(force):
    """The ``q`` from which the kernel ``force`` is 0 (its support radius is ``R * sqrt(q)``)."""
    if force not in FORCES:
        raise ValueError(f"unknown force function '{force}' (use one of {', '.join(FORCES)})")
    return _BLINN_Q if force == "blinn" else 1.0


def falloff(force, q):
    """Kernel value and derivative with respect to ``q``.

    Parameters
    ----------
    force : {'blender', 'blinn', 'metaball', 'soft'}
    q : (m,) float64
        Squared distance over squared radius, ``>= 0``.

    Returns
    -------
    f, dfdq : (m,) float64
        Both 0 where ``q >= support(force)``.

    Examples
    --------
    >>> falloff("blender", np.array([0.0, 0.5, 2.0]))[0]
    array([1.   , 0.125, 0.   ])
    """
    q = np.asarray(q, dtype=np.float64)
    inside = q < support(force)
    qi = np.where(inside, q, 0.0)
    if force == "blender":
        u = 1.0 - qi
        f, d = u * u * u, -3.0 * u * u
    elif force == "blinn":
        e = np.exp(-_BLINN_B * qi)
        scale = 1.0 / (1.0 - _BLINN_EPS)
        f, d = (e - _BLINN_EPS) * scale, -_BLINN_B * e * scale
    elif force == "metaball":
        rho = np.sqrt(qi)
        near = rho <= 1.0 / 3.0
        safe = np.where(near, 1.0, rho)
        f = np.where(near, 1.0 - 3.0 * qi, 1.5 * (1.0 - rho) ** 2)
        d = np.where(near, -3.0, -1.5 * (1.0 - rho) / safe)
    else:  # soft
        f = 1.0 + qi * (-22.0 / 9.0 + qi * (17.0 / 9.0 - 4.0 / 9.0 * qi))
        d = -22.0 / 9.0 + qi * (34.0 / 9.0 - 4.0 / 3.0 * qi)
    return np.where(inside, f, 0.0), np.where(inside, d, 0.0)
