"""The field's critical points near the threshold, and the lattice laid through them.

Oracles: a brute-force search (the local minima of |grad F| on a fine grid, polished by
Newton) for the points the seeds must find; the gradient at the points; numpy's
finite-difference Hessians against C's analytic ones on every element kind and force; and
the topology of scenes whose thin necks, gaps and rings a uniform lattice gets wrong at some
cell sizes (expected figures: the fine Lewiner reference, as in ``test_topology``)."""

import numpy as np
import pytest
from scipy.ndimage import minimum_filter

from addon.geometry import native
from addon.geometry.implicit import polygonize as poly
from addon.geometry.implicit.critical import critical_points
from addon.geometry.implicit.forces import FORCES
from addon.geometry.implicit.metaballs import metaball_field
from addon.geometry.implicit.polygonize import polygonize
from addon.geometry.mesh.invariants import invariants
from test_native_marching import _both, _mixed

needs_native = pytest.mark.skipif(not native.available(), reason="advgfx_native is not installed here")


def _benchmark():
    return metaball_field(np.random.default_rng(1).uniform(0, 10, (100, 3)), radius=2.0,
                          stiffness=2.0, threshold=0.6)


def _sixty(scale=1.0):
    return metaball_field(np.random.default_rng(1).uniform(0, 8, (60, 3)) * scale, radius=1.5 * scale,
                          stiffness=2.0, threshold=0.6,
                          negative=np.r_[np.ones(6, bool), np.zeros(54, bool)])


def _found(f, h):
    S, scale = f.critical_seeds()
    return critical_points(f, h, S, scale)


def _brute_force(f, h, step):
    """Critical points narrower than ``h`` from every local minimum of |grad F| on a grid."""
    lo, hi = (np.asarray(b) for b in f.bounds())
    axes = [np.arange(lo[a], hi[a] + step, step) for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    F, G = f.values_and_gradients(grid.reshape(-1, 3))
    g = np.linalg.norm(G, axis=1).reshape(grid.shape[:3])
    near = np.abs(F - f.threshold).reshape(g.shape) < 0.2
    seeds = grid[(g == minimum_filter(g, size=3)) & near]
    _, scale = f.critical_seeds()
    old = native.use_native(False)  # the numpy Newton (finite-difference Hessians)
    try:
        return critical_points(f, h, seeds, scale)
    finally:
        native.use_native(old)


@pytest.mark.parametrize("make, h", [(_sixty, 0.2), (_benchmark, 0.1)], ids=["sixty", "benchmark"])
def test_the_seeds_find_every_point_a_brute_force_search_finds(make, h):
    f = make()
    P, width, _ = _found(f, h)
    Q, wq, _ = _brute_force(f, h, 0.08)
    assert len(Q) >= 3
    d = np.linalg.norm(Q[:, None] - P[None], axis=2).min(axis=1)
    assert d.max() < 1e-6, Q[d >= 1e-6]
    # grad F vanishes there, relative to its size on the surface
    _, G = f.values_and_gradients(P)
    assert np.linalg.norm(G, axis=1).max() < 1e-7 * f.threshold
    assert (width < h).all() and (np.diff(width) >= 0).all()


def test_the_benchmark_gap_that_a_lattice_of_cell_0_1_joins():
    # two blobs 0.045 apart at (8.41, 1.54, 4.38): F - T = -0.0017 there
    P, width, _ = _found(_benchmark(), 0.1)
    i = np.argmin(np.linalg.norm(P - [8.414, 1.538, 4.381], axis=1))
    assert np.linalg.norm(P[i] - [8.414, 1.538, 4.381]) < 2e-3
    assert 0.015 < width[i] < 0.03 and i == 0


@needs_native
@pytest.mark.parametrize("force", FORCES)
def test_analytic_hessians_in_c_agree_with_numpy_differences(force):
    # every element kind, rotated and scaled, one negative: the same points, the same widths
    f = _mixed(force)
    for h in (3.0, 6.0):
        (P, w, _), (P0, w0, _) = _both(lambda: _found(f, h))
        assert len(P) == len(P0) and len(P) >= 1
        d = np.linalg.norm(P[:, None] - P0[None], axis=2)
        assert d.min(axis=1).max() < 1e-8
        np.testing.assert_allclose(np.sort(w), np.sort(w0), rtol=1e-5)


def test_every_point_laid_through_is_a_lattice_point():
    f = _sixty()
    h = 0.25
    lo, hi = (np.asarray(b) for b in f.bounds())
    n = np.ceil((hi - lo) / h).astype(np.int64) + 2
    P, _, _ = _found(f, h)
    assert len(P) >= 5
    axes = poly._lattice_axes(lo - h, n, h, None, P)
    for a in range(3):
        x = axes[a]
        uniform = lo[a] - h + np.arange(n[a] + 1) * h
        assert (np.diff(x) > 1e-3 * h).all() and x[0] == uniform[0] and x[-1] == uniform[-1]
        assert np.abs(P[:, a][:, None] - x[None]).min(axis=1).max() <= 1e-3 * h
        # every uniform plane is still there or moved by at most a quarter cell; the cells
        # between the planes are at most a cell and a quarter
        assert np.abs(uniform[:, None] - x[None]).min(axis=1).max() <= 0.25 * h + 1e-12
        assert np.diff(x).max() <= 1.25 * h + 1e-12


def test_the_side_test_is_the_winding_number():
    import igl

    f = _benchmark()
    h = 0.2
    p = polygonize(f, h, measure=False, flip=False)  # the marched mesh the check sees
    V, faces = p.positions, p.corners.reshape(-1, 3)
    rng = np.random.default_rng(4)
    lo, hi = (np.asarray(b) for b in f.bounds())
    Q = rng.uniform(lo, hi, (300, 3))
    # and points right next to the surface, where the cells are mixed
    Q = np.vstack([Q, V[rng.choice(len(V), 300)] + rng.normal(0, 0.02, (300, 3))])
    w = igl.winding_number(V, faces, Q) > 0.5
    assert 100 < w.sum() < 500
    n = np.ceil((hi - lo) / h).astype(np.int64) + 2
    side, _ = poly._mesh_side(f, V, faces, Q, poly._planes(lo - h, n, h, None))
    assert np.array_equal(side, w)


CASES = [  # (scene, cell) where the uniform lattice gets the topology wrong
    (_benchmark, 0.21, (2, -20)), (_benchmark, 0.19, (2, -20)), (_benchmark, 0.105, (2, -20)),
    (_benchmark, 0.1, (2, -20)), (_sixty, 0.3, (9, 8)), (_sixty, 0.25, (9, 8)),
    (_sixty, 0.21, (9, 8)),
]


@pytest.mark.parametrize("make, h, expected", CASES,
                         ids=[f"{m.__name__[1:]}-{h}" for m, h, _ in CASES])
def test_the_lattice_through_the_critical_points_has_the_fields_topology(make, h, expected,
                                                                        monkeypatch):
    f = make()
    p = polygonize(f, h, measure=False)
    inv = invariants(p.positions, p.offsets, p.corners)
    assert inv.manifold and inv.oriented and inv.boundary_loops == 0
    assert (inv.components, inv.euler) == expected
    assert p.critical_points > 0
    # the same polygonizer on the uniform lattice: wrong at these cells
    monkeypatch.setattr(poly, "_narrow_points",
                        lambda *a: (np.zeros((0, 3)), np.zeros(0, bool), 0))
    u = polygonize(f, h, measure=False)
    iu = invariants(u.positions, u.offsets, u.corners)
    assert (iu.components, iu.euler) != expected


@pytest.mark.parametrize("make, h", [(_sixty, 0.2), (_benchmark, 0.1)], ids=["sixty", "benchmark"])
def test_without_scipy_the_seeds_find_every_point_a_brute_force_search_finds(make, h, monkeypatch):
    # inside Blender (no scipy): the pairs by blocks, the nearest neighbours' simplices instead
    # of Delaunay's; the same points as the brute-force search
    from addon.geometry.implicit import critical

    f = make()
    Q, _, _ = _brute_force(f, h, 0.08)
    monkeypatch.setattr(critical, "_KDTree", None)
    P, width, _ = _found(f, h)
    d = np.linalg.norm(Q[:, None] - P[None], axis=2).min(axis=1)
    assert len(Q) >= 3 and d.max() < 1e-6, Q[d >= 1e-6]


@pytest.mark.parametrize("make, h, expected", CASES,
                         ids=[f"{m.__name__[1:]}-{h}" for m, h, _ in CASES])
def test_without_scipy_the_lattice_has_the_fields_topology(make, h, expected, monkeypatch):
    from addon.geometry.implicit import critical

    monkeypatch.setattr(critical, "_KDTree", None)
    p = polygonize(make(), h, measure=False)
    inv = invariants(p.positions, p.offsets, p.corners)
    assert inv.manifold and inv.oriented and inv.boundary_loops == 0
    assert (inv.components, inv.euler) == expected and p.critical_points > 0


# the lattice through the critical points at 1e-9 and 1e9 scales: the same points laid through,
# the same mesh up to the scale, the same topology and relative distance as at scale 1 (whose
# topology the test above holds against the fine reference)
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
