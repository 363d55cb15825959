"""``target_error``: error-driven adaptive refinement (addon/geometry/implicit/refine.py).

The measured maximum distance meets the target on every catalogue scene with the catalogue's
reference topology (skimage's Lewiner marching cubes on a fine grid, test_topology.py), the
mesh stays closed, oriented and manifold with its vertices on the surface, the reported figure
agrees with independent measures (analytic distance, a fine reference mesh), and it takes fewer
vertices than the uniform grid that meets the same target."""

import numpy as np
import pytest

from addon.geometry.implicit.metaballs import metaball_field
from addon.geometry.implicit.polygonize import polygonize
from addon.geometry.implicit.sdf import Torus, sdf_field
from addon.geometry.mesh.invariants import invariants
from test_distance import _dense_points, _reference_distance, _within_2x, near_saddles
from test_native_marching import _both
from test_topology import CATALOGUE

TARGET = 1e-3


def _closed(p):
    inv = invariants(p.positions, p.offsets, p.corners)
    assert inv.manifold and inv.oriented and inv.boundary_loops == 0
    return inv.components, inv.euler


def _folded(p):
    tri = p.corners.reshape(-1, 3)
    P = p.positions[tri]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    return int((np.einsum("ij,ij->i", n, p.normals[tri].sum(axis=1)) <= 0).sum())


@pytest.mark.parametrize("name, make, components, euler", CATALOGUE, ids=[c[0] for c in CATALOGUE])
def test_target_error_is_met_with_the_reference_topology(name, make, components, euler):
    f = make()
    p = polygonize(f, target_error=TARGET)
    assert p.error["max"] <= TARGET and p.refine["capped"] is None
    assert _closed(p) == (components, euler)
    assert p.refine["splits"] == len(p.positions) - p.refine["base_vertices"] > 0
    assert p.vertex_error["max"] < 1e-12  # new vertices on the surface too, to rounding
    assert p.error["unbracketed"] == 0
    # no fold-overs: no more triangles turned against their corners' surface normals than
    # the base had (the marching-cubes base has a few across creases)
    assert _folded(p) <= _folded(polygonize(f, p.cell_size, measure=False))
    # the uniform grid that meets the same target needs more vertices
    uniform = polygonize(f, target_error=TARGET, refine=False)
    assert uniform.error["max"] <= TARGET
    assert len(p.positions) < 0.8 * len(uniform.positions)


def test_benchmark_scene_meets_the_target_where_splits_are_blocked():
    # at its default base (0.2) a slot narrower than a cell folds every split across it: the
    # base cell shrinks until the splits can follow the surface; the topology stays right
    f = metaball_field(np.random.default_rng(1).uniform(0, 10, (100, 3)), radius=2.0,
                       stiffness=2.0, threshold=0.6)
    p = polygonize(f, target_error=TARGET)
    assert p.error["max"] <= TARGET and p.refine["capped"] is None
    assert p.refine["bases"] >= 1 and p.cell_size <= 0.2
    assert _closed(p) == (2, -20)  # skimage at 0.025 (README)


def test_reported_distance_against_the_analytic_torus():
    R, r = 1.0, 0.3
    p = polygonize(sdf_field(Torus(major=R, minor=r)), 0.1, target_error=2e-4)
    assert p.error["max"] <= 2e-4 and p.refine["splits"] > 0
    assert _closed(p) == (1, 0)
    d = np.abs(np.hypot(np.hypot(*_dense_points(p).T[:2]) - R, _dense_points(p)[:, 2]) - r)
    _within_2x(p.error["max_abs"], d.max())
    _within_2x(p.error["mean_abs"], d.mean())


@near_saddles
def test_reported_distance_against_a_fine_reference_mesh(centers, negative):
    f = metaball_field(centers, radius=1.5, stiffness=2.0, negative=negative, threshold=0.6)
    p = polygonize(f, target_error=TARGET)
    d = _reference_distance(f, 0.035)(_dense_points(p, order=4))
    _within_2x(p.error["max_abs"], d.max())
    _within_2x(p.error["mean_abs"], d.mean())
    assert d.max() <= 1.25 * TARGET * p.error["diagonal"]


def test_a_cap_that_stops_the_refinement_is_reported():
    f = metaball_field([[x, y, 0] for x in (0, 2.0) for y in (0, 2.0)], radius=1.5,
                       stiffness=2.0, threshold=0.6)
    base = polygonize(f, 0.15)
    p = polygonize(f, target_error=1e-4, max_vertices=len(base.positions) + 100)
    assert p.refine["capped"] == "vertices"
    assert p.error["max"] > 1e-4  # the figure says it was not met
    assert len(p.positions) <= len(base.positions) + 100
    assert _closed(p) == (1, 0)


def test_the_resolution_path_does_not_refine():
    f = metaball_field([[0, 0, 0], [2.04, 0, 0]], radius=1.5, stiffness=2.0, threshold=0.6)
    p = polygonize(f, 0.15)
    assert p.refine == {}
    q = polygonize(f, 0.15, target_error=1.0)  # a target the base meets: the base itself
    assert np.array_equal(q.positions, p.positions) and np.array_equal(q.corners, p.corners)
    assert q.refine["splits"] == 0 and q.refine["rounds"] == 0


def test_the_numpy_fallback_refines_the_same_mesh():
    fast, slow = _both(lambda: polygonize(metaball_field(
        [[x, y, 0] for x in (0, 2.0) for y in (0, 2.0)], radius=1.5, stiffness=2.0,
        threshold=0.6), target_error=TARGET))
    assert slow.error["max"] <= TARGET and slow.refine["capped"] is None
    # the same base (up to its vertices' order); the longest edges of the refinement may tie
    # between two edges of one face to rounding, which C's and numpy's vertices break apart
    assert _closed(slow) == _closed(fast) == (1, 0)
    assert slow.refine["base_vertices"] == fast.refine["base_vertices"]
    assert abs(len(slow.positions) - len(fast.positions)) <= 0.05 * len(fast.positions)
