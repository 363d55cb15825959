"""Implicit-surface kernels: force functions, fields and gradients, interval bounds, the spatial
hash, and the polygonizer's topology, orientation, convergence and stability."""

import math

import numpy as np
import pytest

from addon.geometry.implicit.error import surface_error
from addon.geometry.implicit.forces import FORCES, falloff, support
from addon.geometry.implicit.spatial_hash import BoxHash
from addon.geometry.implicit.metaballs import KINDS, metaball_field
from addon.geometry.implicit.sdf import (Box, Cylinder, Difference, Intersection, SmoothUnion,
                                         Sphere, Torus, Union, sdf_field)
from addon.geometry.mesh.invariants import invariants
from addon.geometry.implicit.polygonize import polygonize
from addon.geometry.mesh.topology import Topology

RNG = np.random.default_rng(7)


def _random_rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _mixed_field(force="blender", rng=RNG):
    """Every element kind, rotated and non-uniformly scaled, with one negative element."""
    k = len(KINDS) + 1
    M = np.tile(np.eye(4), (k, 1, 1))
    for i in range(k):
        M[i, :3, :3] = _random_rotation(rng) @ np.diag(rng.uniform(0.7, 1.4, 3))
        M[i, :3, 3] = rng.uniform(-1.5, 1.5, 3)
    return metaball_field(matrices=M, kinds=list(KINDS) + ["BALL"], radius=rng.uniform(1, 2, k),
                          stiffness=rng.uniform(1, 3, k), sizes=rng.uniform(0.3, 0.8, (k, 3)),
                          negative=[False] * len(KINDS) + [True], threshold=0.5, force=force)


def _check(p, euler=None, components=None):
    inv = invariants(p.positions, p.offsets, p.corners)
    assert inv.manifold and inv.oriented and inv.boundary_loops == 0
    if euler is not None:
        assert inv.euler == euler
    if components is not None:
        assert inv.components == components
    return inv


def _signed_volume(p):
    T = p.positions[p.corners.reshape(-1, 3)]
    return np.einsum("ij,ij->i", T[:, 0], np.cross(T[:, 1], T[:, 2])).sum() / 6


# -- kernels -----------------------------------------------------------------------------
@pytest.mark.parametrize("force", FORCES)
def test_falloff_is_one_at_centre_decreasing_and_derivative_matches(force):
    q = np.linspace(0, support(force) * 1.2, 2001)
    f, d = falloff(force, q)
    assert f[0] == pytest.approx(1.0) and f[-1] == 0
    assert (np.diff(f) <= 1e-15).all()
    qi = np.linspace(0.01, support(force) * 0.99, 200)
    eps = 1e-7
    numeric = (falloff(force, qi + eps)[0] - falloff(force, qi - eps)[0]) / (2 * eps)
    np.testing.assert_allclose(falloff(force, qi)[1], numeric, rtol=1e-5, atol=1e-6)
    assert np.all(np.abs(np.diff(f)) < 0.01)  # continuous: no jump at the support edge


@pytest.mark.parametrize("force", FORCES)
def test_metaball_gradient_matches_finite_differences(force):
    f = _mixed_field(force)
    P = RNG.uniform(-3, 3, (400, 3))
    F, G = f.values_and_gradients(P)
    eps = 1e-6
    num = np.stack([(f.values(P + eps * e) - f.values(P - eps * e)) / (2 * eps) for e in np.eye(3)], 1)
    # away from kinks (clamped core edges, the metaball kernel's r = R/3 seam) they agree
    np.testing.assert_allclose(G, num, atol=1e-4 * max(1, np.abs(num).max()))
    np.testing.assert_array_equal(F, f.values(P))


def test_blender_field_formula_and_hash_match_brute_force():
    C = RNG.uniform(0, 10, (300, 3))
    R = RNG.uniform(0.5, 2.0, 300)
    f = metaball_field(C, radius=R, stiffness=2.0, threshold=0.6)
    P = RNG.uniform(-1, 11, (3000, 3))
    q = ((P[:, None, :] - C[None]) ** 2).sum(-1) / R ** 2
    brute = (2.0 * np.clip(1 - q, 0, None) ** 3).sum(1)  # Blender's densfunc, summed
    np.testing.assert_allclose(f.values(P), brute, rtol=1e-12, atol=1e-14)


def test_box_hash_finds_every_box_within_reach():
    lo = RNG.uniform(0, 10, (200, 3))
    hi = lo + RNG.uniform(0.1, 1.5, (200, 3))
    reach = 0.4
    h = BoxHash(lo, hi, bucket=0.7, reach=reach)
    P = RNG.uniform(-1, 12, (2000, 3))
    pt, box = h.candidates(P)
    found = set(zip(pt.tolist(), box.tolist()))
    assert len(found) == len(pt)  # no repeats
    gap = np.maximum(np.maximum(lo[None] - P[:, None], P[:, None] - hi[None]), 0).max(-1)
    for i, j in zip(*np.nonzero(gap <= reach)):
        assert (i, j) in found


@pytest.mark.parametrize("field", ["metaballs", "sdf"])
def test_interval_bounds_the_field_over_each_cube(field):
    f = _mixed_field() if field == "metaballs" else sdf_field(
        SmoothUnion(Torus(major=1.2, minor=0.3), Box(half=(0.5, 0.5, 0.9)), k=0.3))
    half = 0.15
    C = RNG.uniform(-3, 3, (300, 3))
    lo, hi = f.interval(C, half)
    samples = C[:, None, :] + RNG.uniform(-half, half, (300, 64, 3))
    v = f.values(samples.reshape(-1, 3)).reshape(300, 64)
    assert (v.min(1) >= lo - 1e-12).all() and (v.max(1) <= hi + 1e-12).all()


@pytest.mark.parametrize("node", [Sphere((0.1, 0, 0), 1.0), Box((0, 0.2, 0), (0.6, 0.8, 1.0)),
                                  Cylinder((0, 0, 0.1), 0.7, 0.9), Torus((0, 0, 0), 1.0, 0.3),
                                  Difference(Box(half=(1, 1, 1)), Sphere(radius=1.2)),
                                  Intersection(Sphere(radius=1.0), Box(half=(0.7, 0.7, 2.0)))])
def test_sdf_gradient_matches_finite_differences(node):
    P = RNG.uniform(-2, 2, (500, 3))
    d, g = node.distance_and_gradient(P)
    eps = 1e-6
    num = np.stack([(node.distance(P + eps * e) - node.distance(P - eps * e)) / (2 * eps)
                    for e in np.eye(3)], 1)
    good = np.linalg.norm(num - g, axis=1) < 1e-4
    assert good.mean() > 0.97  # all but points on medial seams (where the gradient jumps)


# -- topology and orientation -------------------------------------------------------------
def test_one_ball_is_a_sphere_with_outward_orientation():
    f = metaball_field([[0, 0, 0]], radius=2.0, stiffness=2.0, threshold=0.6)
    p = polygonize(f, 0.1, newton_steps=2)
    _check(p, euler=2, components=1)
    r = 2.0 * math.sqrt(1 - (0.6 / 2.0) ** (1 / 3))  # 2 (1 - r^2/4)^3 = 0.6
    np.testing.assert_allclose(np.linalg.norm(p.positions, axis=1), r, rtol=1e-9)
    assert _signed_volume(p) == pytest.approx(4 / 3 * math.pi * r ** 3, rel=0.01)
    # analytic normals point outward and agree with the face winding
    T = p.positions[p.corners.reshape(-1, 3)]
    fn = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    assert (np.einsum("ij,ij->i", fn, p.normals[p.corners.reshape(-1, 3)[:, 0]]) > 0).mean() > 0.99
    assert p.vertex_error["max"] < 1e-9


def test_ring_of_balls_is_a_torus_and_far_balls_are_two_spheres():
    a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = metaball_field(np.column_stack([3 * np.cos(a), 3 * np.sin(a), 0 * a]), radius=1.6,
                          stiffness=2.0, threshold=0.6)
    inv = _check(polygonize(ring, 0.15), euler=0, components=1)
    assert inv.genus == [1]
    far = metaball_field([[0, 0, 0], [20, 0, 0]], radius=2.0, stiffness=2.0, threshold=0.6)
    inv = _check(polygonize(far, 0.2), euler=4, components=2)
    assert inv.genus == [0, 0]


@pytest.mark.parametrize("force", FORCES)
def test_every_force_and_element_kind_gives_a_closed_oriented_manifold(force):
    p = polygonize(_mixed_field(force), 0.12, newton_steps=3)
    _check(p)
    assert _signed_volume(p) > 0
    linear = polygonize(_mixed_field(force), 0.12, newton_steps=0)
    assert p.vertex_error["max"] < 1e-2 * linear.vertex_error["max"]


def test_sdf_csg_topology():
    _check(polygonize(sdf_field(Torus(major=1.0, minor=0.3)), 0.08), euler=0)
    # a cube with a sphere carved out through its six faces: genus 5
    _check(polygonize(sdf_field(Difference(Box(half=(1, 1, 1)), Sphere(radius=1.2))), 0.08), euler=-8)
    two = Union(Sphere((-1.1, 0, 0), 1.0), Sphere((1.1, 0, 0), 1.0))
    _check(polygonize(sdf_field(two), 0.08), euler=4, components=2)
    _check(polygonize(sdf_field(SmoothUnion(two.a, two.b, k=0.5)), 0.08), euler=2, components=1)


def test_adaptive_equals_uniform_marching_and_spends_fewer_cells():
    f = _mixed_field()
    a = polygonize(f, 0.1, adaptive=True, newton_steps=0)
    u = polygonize(f, 0.1, adaptive=False, newton_steps=0)
    assert len(a.positions) == len(u.positions) and len(a.corners) == len(u.corners)
    np.testing.assert_allclose(np.sort(a.positions, axis=0), np.sort(u.positions, axis=0), atol=1e-12)
    assert a.cells < u.cells / 3


def test_thin_feature_is_not_skipped_by_the_octree():
    # a small ball far from the big one: the coarse levels must keep its cells
    f = metaball_field([[0, 0, 0], [7, 0, 0]], radius=[2.0, 0.4], stiffness=2.0, threshold=0.6)
    _check(polygonize(f, 0.05, newton_steps=1), components=2)


# -- error figures -------------------------------------------------------------------------
def test_error_falls_with_resolution_and_newton_buys_orders_of_magnitude():
    f = metaball_field([[0, 0, 0], [1.8, 0.3, 0], [0.5, 1.5, 0.4]], radius=1.5, stiffness=2.0,
                       threshold=0.6)
    errs = [polygonize(f, h, newton_steps=0).vertex_error["mean"] for h in (0.2, 0.1, 0.05)]
    assert errs[0] > 2.5 * errs[1] > 2.5 ** 2 * errs[2]  # second order: ~4x per halving
    refined = polygonize(f, 0.2, newton_steps=3).vertex_error
    assert refined["max"] < 1e-3 * polygonize(f, 0.2, newton_steps=0).vertex_error["max"]


def test_uniform_target_error_search_picks_a_resolution_that_meets_it():
    f = metaball_field([[0, 0, 0], [1.8, 0.3, 0]], radius=1.5, stiffness=2.0, threshold=0.6)
    p = polygonize(f, target_error=1e-4, newton_steps=0, refine=False)
    assert p.error["max"] <= 1e-4 and not p.refine
    assert polygonize(f, 2 * p.cell_size, newton_steps=0).error["max"] > 1e-4 or p.cell_size >= 0.1


def test_surface_error_is_the_distance_for_a_distance_field():
    f = sdf_field(Sphere(radius=2.0))
    V = RNG.normal(size=(100, 3))
    V *= (2.0 + RNG.uniform(-0.1, 0.1, 100) / 1)[:, None] / np.linalg.norm(V, axis=1, keepdims=True)
    e = surface_error(f, V, diagonal=1.0)
    assert e["max"] == pytest.approx(np.abs(np.linalg.norm(V, axis=1) - 2).max(), rel=1e-12)


# -- stability -----------------------------------------------------------------------------
def test_thousand_balls():
    C = RNG.uniform(0, 30, (1000, 3))
    p = polygonize(metaball_field(C, radius=1.0, stiffness=2.0, threshold=0.6), 0.15, newton_steps=1)
    _check(p)


def test_coincident_balls_add_up():
    one = polygonize(metaball_field([[0, 0, 0]], stiffness=4.0, threshold=0.6), 0.1)
    two = polygonize(metaball_field([[0, 0, 0]] * 2, stiffness=2.0, threshold=0.6), 0.1)
    _check(two, euler=2, components=1)
    np.testing.assert_allclose(np.sort(one.positions, axis=0), np.sort(two.positions, axis=0), atol=1e-9)


@pytest.mark.parametrize("scale", [1e-6, 1e6])
def test_tiny_and_huge_radius_scale_exactly(scale):
    C = np.array([[0, 0, 0], [1.5, 0, 0], [0.4, 1.2, 0]])
    ref = polygonize(metaball_field(C, radius=1.0, threshold=0.6), 0.1, newton_steps=1)
    p = polygonize(metaball_field(C * scale, radius=scale, threshold=0.6), 0.1 * scale, newton_steps=1)
    assert len(p.positions) == len(ref.positions)
    _check(p, euler=_check(ref).euler)
    assert p.vertex_error["max"] == pytest.approx(ref.vertex_error["max"], rel=1e-3, abs=1e-12)


def test_stiffness_extremes():
    with pytest.raises(ValueError, match="never reaches"):
        polygonize(metaball_field([[0, 0, 0]], stiffness=0.0))
    stiff = polygonize(metaball_field([[0, 0, 0]], stiffness=10.0, threshold=0.6), 0.1)
    _check(stiff, euler=2)
    clamped = polygonize(metaball_field([[0, 0, 0]], stiffness=50.0, threshold=0.6), 0.1)
    assert len(clamped.positions) == len(stiff.positions)  # Blender clamps stiffness to 10


def test_threshold_near_zero_and_near_the_maximum():
    low = polygonize(metaball_field([[0, 0, 0]], radius=1.0, stiffness=2.0, threshold=1e-6), 0.05)
    _check(low, euler=2)
    assert np.linalg.norm(low.positions, axis=1).max() <= 1.0 + 1e-9
    assert np.isfinite(low.vertex_error["max"])
    high = polygonize(metaball_field([[0, 0, 0]], radius=1.0, stiffness=2.0, threshold=1.999), 0.002)
    _check(high, euler=2)
    with pytest.raises(ValueError, match="empty"):
        polygonize(metaball_field([[0, 0, 0]], radius=1.0, stiffness=2.0, threshold=2.0), 0.05)
    with pytest.raises(ValueError, match="threshold must be > 0"):
        metaball_field([[0, 0, 0]], threshold=0.0)


def test_negative_elements_cancelling_everything_say_so():
    f = metaball_field([[0, 0, 0], [0, 0, 0]], radius=[1.0, 1.5], stiffness=2.0,
                       negative=[False, True], threshold=0.6)
    with pytest.raises(ValueError, match="empty"):
        polygonize(f, 0.1)


def test_nan_transform_is_refused():
    M = np.tile(np.eye(4), (2, 1, 1))
    M[1, 0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        metaball_field(matrices=M)
    with pytest.raises(ValueError, match="radius"):
        metaball_field([[0, 0, 0]], radius=0.0)


# -- vertex placement: the root on each vertex's edge ---------------------------------------
_EPS = np.finfo(np.float64).eps


def _residual_tolerance(f):
    """Rounding level of a metaball F: a few ulps of the threshold plus every contribution."""
    return 32 * _EPS * (abs(f.threshold) + np.abs(f.s).sum())


@pytest.mark.parametrize("force", FORCES)
def test_segment_evaluator_matches_the_field_along_each_segment(force):
    f = _mixed_field(force)
    pa = RNG.uniform(-2.5, 2.5, (600, 3))
    pb = pa + RNG.uniform(-0.2, 0.2, (600, 3))
    t = RNG.uniform(0, 1, 600)
    F, dF, S = f.segments(pa, pb).evaluate(t)
    X = pa + t[:, None] * (pb - pa)
    Fx, Gx = f.values_and_gradients(X)
    np.testing.assert_allclose(F, Fx, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(dF, np.einsum("ij,ij->i", Gx, pb - pa), rtol=1e-9, atol=1e-12)
    assert (S >= np.abs(F) - 1e-12).all()
    keep = np.arange(0, 600, 7)
    sub = f.segments(pa, pb).subset(keep).evaluate(t[keep])
    np.testing.assert_allclose(sub[0], F[keep], rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("gap", [1.0, 0.999, 1.001])
def test_two_balls_touching_at_a_pinch_point_have_every_vertex_on_the_surface(gap):
    # 2 s (1 - d^2 / R^2)^3 = T at the midpoint: |grad F| = 0 there (gap 1), a thin neck
    # (0.999) or a near-touching gap (1.001); the grid is offset so nothing is symmetric
    R, s, T = 2.0, 2.0, 0.6
    half = gap * R * math.sqrt(1 - (T / (2 * s)) ** (1 / 3))
    pinch = np.array([0.013, 0.007, 0.003])
    f = metaball_field(np.array([[-half, 0, 0], [half, 0, 0]]) + pinch, radius=R, stiffness=s,
                       threshold=T)
    p = polygonize(f, 0.1, newton_steps=1)
    _check(p, euler=4 if gap > 1 else 2, components=2 if gap > 1 else 1)
    F, G = f.values_and_gradients(p.positions)
    near = np.linalg.norm(p.positions - pinch, axis=1) < 0.2
    assert near.sum() > 20
    tol = _residual_tolerance(f)
    assert np.abs(F - T).max() <= tol
    # the first-order error is then rounding over |grad F|, near the pinch as well
    assert p.vertex_error["max_abs"] <= tol / np.linalg.norm(G, axis=1).min()
    assert p.vertex_error["max_abs"] < 1e-12
    # the gradient-only refinement of the linear interpolation stalls at the pinch
    old = polygonize(f, 0.1, newton_steps=3, edge_steps=0, method="tetrahedra")
    Fo = f.values(old.positions)
    assert np.abs(Fo - T)[np.linalg.norm(old.positions - pinch, axis=1) < 0.2].max() > 1e3 * tol


@pytest.mark.parametrize("force", FORCES)
def test_edge_roots_reach_rounding_for_every_force_and_element_kind(force):
    f = _mixed_field(force)
    p = polygonize(f, 0.12, newton_steps=1)
    _check(p)
    assert np.abs(f.values(p.positions) - f.threshold).max() <= _residual_tolerance(f)
    # each vertex stays on the edge it came from: the same table mesh as linear interpolation
    # (the crease flips depend on where the vertices are)
    lin = polygonize(f, 0.12, newton_steps=0, flip=False)
    np.testing.assert_array_equal(polygonize(f, 0.12, newton_steps=1, flip=False).corners,
                                  lin.corners)
    assert np.abs(p.positions - lin.positions).max() <= 0.12 * math.sqrt(3)


def test_edge_roots_on_sdf_fields_use_the_point_evaluator():
    node = SmoothUnion(Torus(major=1.0, minor=0.3), Box((0, 0, 0.4), (0.4, 0.4, 0.4)), k=0.3)
    f = sdf_field(node)
    p = polygonize(f, 0.07, newton_steps=1)
    _check(p, components=1)
    assert np.abs(node.distance(p.positions)).max() < 1e-12
    assert p.vertex_error["max_abs"] < 1e-12


def test_edge_roots_buy_more_error_per_second_than_gradient_newton():
    # at a coarser cell and in less time, the edge roots beat linear interpolation + 3 gradient
    # Newton steps (the previous placement) by orders of magnitude in max first-order error
    C = np.random.default_rng(3).uniform(0, 6, (30, 3))
    f = metaball_field(C, radius=1.5, stiffness=2.0, threshold=0.6)

    def best(**kw):
        runs = [polygonize(f, method="tetrahedra", measure=False, **kw) for _ in range(3)]
        return min(r.time_s for r in runs), runs[0].vertex_error["max_abs"]

    t_new, e_new = best(cell_size=0.2, newton_steps=1)
    t_old, e_old = best(cell_size=0.1, newton_steps=3, edge_steps=0)
    assert e_new < 1e-6 * e_old
    assert t_new < t_old
    assert e_new < 1e-12


def test_adaptive_is_not_much_slower_than_uniform_on_a_dense_scene():
    # 100 balls filling their box: the bound barely pays, so the octree hands over to the grid.
    # A guard against a regression, not a benchmark (scripts/bench_metaballs.py measures it):
    # the margin is wide because the machines are shared.
    C = np.random.default_rng(1).uniform(0, 10, (100, 3))
    f = metaball_field(C, radius=2.0, stiffness=2.0, threshold=0.6)
    # CPU time, best of 5 rounds of 10 calls each, the two methods alternated within a round: one
    # 5 ms call's CPU time doubles when another session evicts the caches (it failed a full 4.5 run so)
    import time

    for h in (0.4, 0.25):
        t = {True: [], False: []}
        for _ in range(5):
            for adaptive in (True, False):
                start = time.process_time()
                for _ in range(10):
                    run = polygonize(f, h, adaptive=adaptive, newton_steps=0, measure=False)
                t[adaptive].append(time.process_time() - start)
                assert run.vertex_error["max"] > 0
        t = {adaptive: min(times) for adaptive, times in t.items()}
        assert t[True] <= 2.0 * t[False]
