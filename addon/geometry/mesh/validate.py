"""Input checks shared by the kernels, with messages a user can act on."""

from __future__ import annotations

import numpy as np

__all__ = ["finite_positions"]


def finite_positions(V, name="positions"):
    """``V`` as an (n, 3) float64 array; ValueError if the shape is wrong or a coordinate is
    NaN or infinite (naming how many vertices and the first one)."""
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {V.shape}")
    if np.isfinite(V).all():   # (one flat pass; the per-vertex count only when it fails)
        return V
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise ValueError(f"{int(bad.sum())} vertices have NaN or infinite coordinates "
                         f"(first: vertex {int(np.flatnonzero(bad)[0])})")
    return V
