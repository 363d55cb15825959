"""The critical-point lattice at 1e-9 and 1e9 scales: the same points laid through, the same
mesh up to the scale, the same topology and the same relative distance as at scale 1 (oracle:
the scene at scale 1, whose topology ``test_critical`` holds against the fine reference)."""

import numpy as np
import pytest

from addon.geometry import native
from addon.geometry.implicit.metaballs import metaball_field
from addon.geometry.implicit.polygonize import polygonize
from addon.geometry.mesh.invariants import invariants


def _sixty(scale):
    return metaball_field(np.random.default_rng(1).uniform(0, 8, (60, 3)) * scale,
                          radius=1.5 * scale, stiffness=2.0, threshold=0.6,
                          negative=np.r_[np.ones(6, bool), np.zeros(54, bool)])


@pytest.mark.parametrize("fast", [True, False], ids=["c", "numpy"])
@pytest.mark.parametrize("scale", [1e-9, 1e9])
def test_the_lattice_through_critical_points_scales_exactly(scale, fast):
    if fast and not native.available():
        pytest.skip("advgfx_native is not installed here")
    old = native.use_native(fast)
    try:
        ref = polygonize(_sixty(1.0), 0.25)  # uniform lattice wrong here: (9, 8) needs the check
        p = polygonize(_sixty(scale), 0.25 * scale)
    finally:
        native.use_native(old)
    assert p.critical_points == ref.critical_points >= 1
    assert len(p.positions) == len(ref.positions)
    inv = invariants(p.positions, p.offsets, p.corners)
    assert inv.manifold and inv.oriented and inv.boundary_loops == 0
    assert (inv.components, inv.euler) == (9, 8)
    np.testing.assert_allclose(p.positions / scale, ref.positions, rtol=1e-9, atol=1e-9)
    assert p.error["max"] == pytest.approx(ref.error["max"], rel=1e-6)
    assert p.vertex_error["max"] < 1e-12
