"""Crease flips (implicit/flips.py): the same vertices and topology, nearer the surface."""

import numpy as np
import pytest

from addon.geometry.implicit.closed_mesh import closed_topology
from addon.geometry.implicit.distance import mesh_distance
from addon.geometry.implicit.metaballs import metaball_field
from addon.geometry.implicit.polygonize import polygonize
from addon.geometry.mesh.invariants import invariants


def _inv(p):
    return invariants(p.positions, p.offsets, p.corners)


@pytest.mark.parametrize("seed, negative", [(1, 2), (4, 0)])
def test_flips_keep_the_topology_and_lower_the_largest_distance(seed, negative):
    rng = np.random.default_rng(seed)
    f = metaball_field(rng.uniform(0, 5, (14, 3)), radius=1.5, stiffness=2.0, threshold=0.6,
                       negative=[True] * negative + [False] * (14 - negative))
    flipped, table = polygonize(f, 0.2, measure=False), polygonize(f, 0.2, measure=False, flip=False)
    assert flipped.flips > 0 and table.flips == 0
    np.testing.assert_array_equal(flipped.positions, table.positions)
    a, b = _inv(flipped), _inv(table)
    assert (a.euler, a.components, a.boundary_loops) == (b.euler, b.components, 0)
    assert a.manifold and a.oriented
    assert closed_topology(len(flipped.positions), flipped.corners.reshape(-1, 3)) is not None
    # the full bracketed search at every sample (no shortcut): an independent measure of both
    d_flip, d_table = (mesh_distance(f, p.positions, p.corners.reshape(-1, 3), 0.2, delta=0)
                       for p in (flipped, table))
    assert d_flip["max_abs"] < d_table["max_abs"]
    assert d_flip["mean_abs"] <= d_table["mean_abs"] * 1.001


def test_a_sphere_has_no_crease_to_flip():
    f = metaball_field([[0.0, 0, 0]], radius=2.0, stiffness=2.0, threshold=0.6)
    assert polygonize(f, 0.2, measure=False).flips == 0
