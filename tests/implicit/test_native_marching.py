"""The metaball kernels in C (advgfx_native ABI 7) against their numpy forms: the field and its
gradient, the marching cubes mesh, the gradient-line distance; and the shortcuts of the fast
path (interval culling of blocks, the closed mesh's edges) against the full computation."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from addon.geometry import native
from addon.geometry.implicit import distance
from addon.geometry.implicit.forces import FORCES
from addon.geometry.implicit.metaballs import KINDS, metaball_field
from addon.geometry.implicit.polygonize import polygonize
from addon.geometry.mesh.invariants import invariants

pytestmark = pytest.mark.skipif(not native.available(), reason="advgfx_native is not installed here")


def _rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _mixed(force, seed=3):
    """Every element kind, rotated and non-uniformly scaled, one negative; and one similarity
    ball (the C fast path without the matrix)."""
    rng = np.random.default_rng(seed)
    k = len(KINDS) + 2
    M = np.tile(np.eye(4), (k, 1, 1))
    for i in range(k - 1):
        M[i, :3, :3] = _rotation(rng) @ np.diag(rng.uniform(0.7, 1.4, 3))
    M[-1, :3, :3] = 1.3 * _rotation(rng)
    M[:, :3, 3] = rng.uniform(-1.5, 1.5, (k, 3))
    return metaball_field(matrices=M, kinds=list(KINDS) + ["BALL", "BALL"],
                          radius=rng.uniform(1, 2, k), stiffness=rng.uniform(1, 3, k),
                          sizes=rng.uniform(0.3, 0.8, (k, 3)), negative=[False] * len(KINDS) + [True, False],
                          threshold=0.5, force=force)


def _both(run):
    """``run()`` with the C kernels, then with numpy."""
    fast = run()
    old = native.use_native(False)
    try:
        slow = run()
    finally:
        native.use_native(old)
    return fast, slow


@pytest.mark.parametrize("force", FORCES)
def test_field_and_gradient_match_numpy(force):
    f = _mixed(force)
    P = np.random.default_rng(1).uniform(-3, 3, (3000, 3))
    (F, G), (F0, G0) = _both(lambda: f.values_and_gradients(P))
    scale = np.abs(f.s).sum()
    np.testing.assert_allclose(F, F0, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(G, G0, rtol=0, atol=1e-12 * scale)
    assert (F0 != 0).sum() > 700  # the points do reach the elements


def _same_mesh(a, b, h):
    assert len(a.positions) == len(b.positions) and len(a.corners) == len(b.corners)
    d, idx = cKDTree(b.positions).query(a.positions)
    assert d.max() < 1e-9 * h and len(np.unique(idx)) == len(idx)
    # the same triangles once the vertices are matched
    ta = np.sort(idx[a.corners.reshape(-1, 3)], axis=1)
    tb = np.sort(b.corners.reshape(-1, 3), axis=1)
    assert np.array_equal(np.unique(ta, axis=0), np.unique(tb, axis=0))
    # C takes a vertex's normal from its last Newton evaluation, at most 1e-8 of the edge away:
    # agreement below float32's rounding (Blender stores the normals as float32)
    np.testing.assert_allclose(a.normals, b.normals[idx], atol=5e-8)


@pytest.mark.parametrize("force", FORCES)
def test_marching_cubes_in_c_is_the_numpy_mesh(force):
    f = _mixed(force)
    a, b = _both(lambda: polygonize(f, 0.15))
    _same_mesh(a, b, 0.15)
    inv = invariants(a.positions, a.offsets, a.corners)
    assert inv.manifold and inv.oriented and inv.boundary_loops == 0
    # the maximum is the same; the mean differs where C takes the normals' second-order
    # estimate for a sample that cannot raise the maximum (numpy measures every sample)
    assert a.error["max_abs"] == pytest.approx(b.error["max_abs"], rel=1e-6)
    assert a.error["mean_abs"] == pytest.approx(b.error["mean_abs"], rel=0.02)
    assert a.error["second_order"] > 0.5 * a.error["samples"]
    assert a.vertex_error["max_abs"] < 1e-12 and b.vertex_error["max_abs"] < 1e-12


def test_negative_elements_and_linear_vertices_match_numpy():
    rng = np.random.default_rng(5)
    neg = np.zeros(40, bool)
    neg[:5] = True
    f = metaball_field(rng.uniform(0, 6, (40, 3)), radius=1.4, stiffness=2.0, threshold=0.6,
                       negative=neg)
    for steps in (0, 1):  # linear interpolation, edge roots
        a, b = _both(lambda: polygonize(f, 0.2, newton_steps=steps))
        _same_mesh(a, b, 0.2)


def test_block_culling_changes_nothing():
    f = _mixed("blender")
    culled = polygonize(f, 0.12)
    full = polygonize(f, 0.12, adaptive=False)
    _same_mesh(culled, full, 0.12)
    assert culled.field_evaluations < 0.6 * full.field_evaluations


def test_gradient_line_distance_in_c_matches_numpy():
    f = _mixed("blender")
    p = polygonize(f, 0.2, measure=False)
    P, _ = distance._default_samples(p.positions, p.corners.reshape(-1, 3), True)
    P = P + np.random.default_rng(2).normal(scale=0.05, size=P.shape)  # off the surface too
    (d, _, unb, _, _), (d0, _, unb0, _, _) = _both(lambda: distance._project(f, P, 0.2))
    assert unb == unb0
    np.testing.assert_allclose(d, d0, rtol=1e-9, atol=1e-12)
    assert d.max() > 0.05


@pytest.mark.parametrize("closed", [True, False])
def test_face_distance_in_one_c_pass_matches_numpy(closed):
    # the whole measurement (first-order shortcut, line roots, gradient paths, foot points,
    # vertex bounds) in C against the numpy steps, on a mesh of every element kind
    f = _mixed("blender")
    p = polygonize(f, 0.2, measure=False)
    tri = p.corners.reshape(-1, 3)
    fast, slow = _both(lambda: distance.mesh_distance(f, p.positions, tri, 0.2, closed=closed,
                                                      on_surface=True))
    assert fast["samples"] == slow["samples"] == len(tri) + 3 * len(tri) // 2
    # samples on the plane and cube elements' flat faces sit on the surface to rounding: which
    # side their check point falls is rounding (C and numpy sum the terms in another order)
    assert abs(fast["first_order"] - slow["first_order"]) <= 1e-2 * fast["samples"]
    assert fast["first_order"] > 0.9 * fast["samples"]
    assert fast["unbracketed"] == slow["unbracketed"]
    assert fast["max_abs"] == pytest.approx(slow["max_abs"], rel=1e-9)
    assert fast["mean_abs"] == pytest.approx(slow["mean_abs"], rel=1e-6)


def test_closed_mesh_edges_are_the_unique_edges():
    f = _mixed("soft")
    p = polygonize(f, 0.2, measure=False)
    tri = p.corners.reshape(-1, 3)
    fast = distance.mesh_distance(f, p.positions, tri, 0.2, closed=True)
    full = distance.mesh_distance(f, p.positions, tri, 0.2)
    assert fast["samples"] == full["samples"] == len(tri) + 3 * len(tri) // 2
    assert fast["mean_abs"] == pytest.approx(full["mean_abs"], rel=1e-12)
    assert fast["max_abs"] == full["max_abs"]


def test_crease_flips_in_c_are_the_numpy_flips():
    from addon.geometry.implicit.flips import flip_creased_edges

    rng = np.random.default_rng(1)
    f = metaball_field(rng.uniform(0, 5, (14, 3)), radius=1.5, stiffness=2.0, threshold=0.6,
                       negative=[True, True] + [False] * 12)
    p = polygonize(f, 0.2, measure=False, flip=False)
    fast, slow = _both(lambda: flip_creased_edges(f, p.positions, p.corners.reshape(-1, 3),
                                                  p.normals))
    assert fast[1] == slow[1] > 0 and fast[2] == slow[2]
    np.testing.assert_array_equal(fast[0], slow[0])


def test_segment_crossings_in_c_are_the_numpy_counts():
    from addon.geometry.implicit.polygonize import _crossings

    rng = np.random.default_rng(2)
    f = metaball_field(rng.uniform(0, 5, (14, 3)), radius=1.5, stiffness=2.0, threshold=0.6,
                       negative=[True, True] + [False] * 12)
    p = polygonize(f, 0.2, measure=False)  # flipped: triangles no longer in slab order
    V, tri = p.positions, p.corners.reshape(-1, 3)
    P = V[rng.integers(0, len(V), 400)] + rng.normal(0, 0.15, (400, 3))
    Q = P + rng.normal(0, 0.2, (400, 3))
    Q[:5] = P[:5]  # empty segments
    P[5:10], Q[5:10] = -50.0, -49.0  # far below the mesh
    P[10:30], Q[10:30] = rng.uniform(-2, 7, (20, 3)), rng.uniform(-2, 7, (20, 3))  # long ones
    fast, slow = _both(lambda: _crossings(V, tri, P, Q))
    np.testing.assert_array_equal(fast, slow)
    assert (slow > 0).sum() > 50 and (slow > 1).any() and (slow[:10] == 0).all()


@pytest.mark.parametrize("jitter", [False, True])
def test_two_thread_marching_is_the_one_thread_mesh(jitter):
    from addon.geometry.implicit.cubes import whole_table

    rng = np.random.default_rng(4)
    f = metaball_field(rng.uniform(0, 5, (30, 3)), radius=1.2, stiffness=2.0, threshold=0.6,
                       negative=[True] * 3 + [False] * 27)
    lo, hi = (np.asarray(b) for b in f.bounds())
    h = 0.1
    n = np.ceil((hi - lo) / h).astype(np.int64) + 2
    axes = None
    if jitter:  # planes moved as through critical points, and one added
        axes = [lo[a] - h + np.arange(n[a] + 1) * h for a in range(3)]
        for a in range(3):
            axes[a][1:-1] += rng.uniform(-0.2, 0.2, n[a] - 1) * h
        axes[2] = np.sort(np.r_[axes[2], axes[2][n[2] // 2] + 0.4 * h])
        n = np.array([len(x) - 1 for x in axes], dtype=np.int64)
    runs = []
    for threads in (1, 2):
        old = native.set_threads(threads)
        try:
            runs.append(native.mb_polygonize(f.native_arrays(), lo - h, h, f.threshold, n, 4, 60,
                                             *whole_table(), axes))
        finally:
            native.set_threads(old)
    assert np.prod(n) >= native._TWO_THREAD_CELLS and len(runs[0][0]) > 10_000
    for one, two in zip(*runs):
        np.testing.assert_array_equal(one, two)  # vertices, F, gradients, triangles, counts


@pytest.mark.parametrize("scene", ["mixed", "flat", "layers"])
def test_two_thread_polygonization_is_the_one_thread_one(scene, monkeypatch):
    # the whole call (critical points, re-marching, flips, distance figure) on both thread
    # counts: every element kind; a scene a few cells thick in z; two layers far apart in z, so
    # that one part of the split has most of the surface
    rng = np.random.default_rng(7)
    if scene == "mixed":
        f, h = _mixed("blender", 5), 0.06
    else:
        C = rng.uniform(0, 6, (25, 3))
        C[:, 2] = C[:, 2] * 0.05 if scene == "flat" else np.where(rng.random(25) < 0.5, 0.0, 6.0)
        f, h = metaball_field(C, radius=1.2, stiffness=2.0, threshold=0.6,
                              negative=[True] * 3 + [False] * 22), 0.05
    calls, beside = [], native.beside
    monkeypatch.setattr(native, "beside", lambda *a: calls.append(1) or beside(*a))
    runs = []
    for threads in (1, 2):
        old = native.set_threads(threads)
        try:
            runs.append(polygonize(f, h))
        finally:
            native.set_threads(old)
        assert bool(calls) == (threads == 2)  # the split marcher ran on two threads only
    one, two = runs
    assert len(one.positions) > 15_000
    for name in ("positions", "offsets", "corners"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))
    assert one.error == two.error and one.critical_points == two.critical_points
