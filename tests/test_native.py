"""The native kernels (the advgfx_native wheel) against their numpy forms.

Catmull-Clark's native level is checked in test_subdivide_speed_paths.py (every shape, both
paths); here: vertex normals and spacing for AO, and Embree packet queries against embreex's own
single-ray queries. Skipped where the wheel is not installed (the numpy forms then run).
"""

import numpy as np
import pytest

from addon.geometry import native
from addon.geometry.occlusion import sampler as ao_sampler, surface as ao_surface
from addon.geometry.occlusion.surface import corner_spacing, vertex_normals, vertex_spacing
from addon.geometry.mesh.topology import Topology

from tests import meshes

pytestmark = pytest.mark.skipif(not native.available(), reason="advgfx_native is not installed here")


def cases():
    rng = np.random.default_rng(2)
    pentagon = (np.array([[np.cos(a), np.sin(a), 0.1 * np.sin(2 * a)] for a in np.linspace(0, 2 * np.pi, 6)[:-1]]),
                np.array([0, 5]), np.arange(5))
    degenerate = (np.array([[0., 0, 0], [1, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]]),
                  np.array([0, 3, 7]), np.array([0, 1, 2, 0, 2, 1, 3]))   # zero-area, a loose vertex
    V, offsets, corners = meshes.icosphere(3)
    out = [meshes.cube(), meshes.prism(40), meshes.grid(5), pentagon, degenerate,
           (V + rng.normal(0, 0.02, V.shape), offsets, corners)]
    for name in ("catmark_nonquads", "catmark_xord_boundary", "catmark_nonman_edges"):
        m = meshes.tagged_shape(name)[0]
        out.append((m.V, m.offsets, m.corners))
    return out


@pytest.mark.parametrize("scale", [1.0, 1e-9, 1e9])
def test_normals_and_spacing_equal_the_numpy_forms(scale):
    for V, offsets, corners in cases():
        V = np.asarray(V, float) * scale
        offsets, corners = np.asarray(offsets), np.asarray(corners)
        N, spacing = native.normals_spacing(V, offsets, corners)
        np.testing.assert_allclose(N, vertex_normals(V, offsets, corners), atol=1e-12, rtol=0)
        np.testing.assert_allclose(spacing, corner_spacing(V, offsets, corners), rtol=1e-12, atol=0)
        none, alone = native.normals_spacing(V, offsets, corners, normals=False)
        assert none is None
        np.testing.assert_allclose(alone, spacing, rtol=1e-12, atol=0)


def test_corner_spacing_is_the_edge_mean_on_closed_meshes():
    for V, offsets, corners in (meshes.cube(), meshes.icosphere(2), meshes.torus(12, 8)):
        edges = Topology(len(V), offsets, corners).edges
        np.testing.assert_allclose(corner_spacing(V, offsets, corners), vertex_spacing(V, edges), rtol=1e-12)


def test_bad_corner_indices_are_refused():
    V, offsets, corners = meshes.cube()
    with pytest.raises(ValueError):
        native.normals_spacing(V, offsets, np.where(corners == 0, len(V), corners))


def test_packet_queries_hit_what_single_rays_hit():
    from addon.geometry.occlusion import raycast as _raycast

    if "embree" not in _raycast.available_engines():
        pytest.skip("embreex is not installed")
    V, offsets, corners = meshes.torus(48, 24)
    T = ao_surface.fan_triangles(offsets, corners)
    engine = _raycast.make_engine(V, T, "embree")
    if engine._packets is None:
        pytest.skip("this embreex is not one the direct Embree path was verified with")
    k = 20_003                                  # not a multiple of 8: a partial last packet
    o, d = (a.astype(np.float32) for a in meshes.random_rays(7, k, half=3.0))
    t = np.random.default_rng(70).uniform(0.1, 6, k).astype(np.float32)
    single = engine._scene.run(o, d, dists=t, query="OCCLUDED") >= 0
    planar_o, planar_d = np.ascontiguousarray(o.T), np.ascontiguousarray(d.T)
    for args in ((o, d, t), (planar_o.T, planar_d.T, t)):            # rows and planar strides
        got = native.occluded8(*engine._packets, *args)
        assert np.array_equal(got, single)
    scalar = engine._scene.run(o, d, dists=np.full(k, 2.5, np.float32), query="OCCLUDED") >= 0
    assert np.array_equal(native.occluded8(*engine._packets, o, d, 2.5), scalar)
    assert 0.1 < single.mean() < 0.9
    was = native.use_native(False)
    try:
        assert np.array_equal(engine.trace(o, d, t), single)          # embreex's path
    finally:
        native.use_native(was)
    assert np.array_equal(engine.trace(o, d, t), single)              # the packet path


@pytest.mark.parametrize("sampler, samples", [("sobol", 64), ("jitter", 64), ("jitter", 24), ("sobol", 8)])
def test_ambient_occlusion_is_the_same_either_way(sampler, samples):
    # the native kernel makes the rays from the same random words as numpy does: only float
    # rounding differs (a ray grazing an edge may flip)
    from addon.geometry.occlusion.ao import AOSettings
    from addon.geometry.occlusion.targets import vertex_ambient_occlusion

    V, offsets, corners = meshes.torus(32, 16)
    ground = (np.array([[-5., -5, -1], [5, -5, -1], [5, 5, -1], [-5, 5, -1]]), np.array([[0, 1, 2], [0, 2, 3]]))
    M = np.diag([1.0, 2.0, 0.5, 1.0])                 # non-uniform scale: world-space spacing
    settings = AOSettings(samples=samples, seed=3, sampler=sampler)
    fast = vertex_ambient_occlusion(V, offsets, corners, [ground], settings=settings, matrix=M)
    was = native.use_native(False)
    try:
        slow = vertex_ambient_occlusion(V, offsets, corners, [ground], settings=settings, matrix=M)
    finally:
        native.use_native(was)
    assert np.mean(fast.ao == slow.ao) > 0.998 and np.abs(fast.ao - slow.ao).max() <= 1 / samples + 1e-12
    assert np.mean(fast.stderr == slow.stderr) > 0.998
    assert 0.2 < fast.ao.mean() < 0.95


@pytest.mark.parametrize("m, sampler", [(16, "jitter"), (64, "sobol"), (256, "sobol"), (32, "jitter")])
def test_round_stats_equal_the_numpy_variance(m, sampler):
    k1, k2 = ao_sampler._grid(m)
    f = (np.random.default_rng(m).random((500, m)) > 0.4).astype(np.int8)
    hits, var = native.round_stats(f, k1, k2)
    np.testing.assert_array_equal(hits, f.sum(axis=1))
    expect = ao_sampler._round_variance(f, m, "jitter")
    np.testing.assert_allclose(var, expect, rtol=1e-15, atol=0)


# -- the subdivision operator's topology steps (#17): counting sorts and the fan walk ------------
@pytest.mark.parametrize("n, m", [(1, 0), (1, 5), (7, 1), (50, 2000), (3000, 40000)])
def test_side_order_is_numpys_stable_argsort(n, m):
    rng = np.random.default_rng(n + m)
    a, b = rng.integers(0, n, m), rng.integers(0, n, m)
    keys = np.minimum(a, b) * n + np.maximum(a, b)
    assert np.array_equal(native.side_order(n, a, b), np.argsort(keys, kind="stable"))
    assert np.array_equal(native.side_order(n, a), np.argsort(a, kind="stable"))


@pytest.mark.parametrize("n, F", [(1, 0), (3, 1), (7, 1000), (50, 700), (3000, 9000)])
def test_side_edges_are_numpys_unique_sides(n, F):
    # the oracle: numpy's stable argsort and unique of the sides' (min, max) keys (repeated
    # vertices, repeated and non-manifold edges included at the small vertex counts)
    rng = np.random.default_rng(n + F)
    corners = rng.integers(0, n, 3 * F)
    a, b = corners, corners.reshape(-1, 3)[:, [1, 2, 0]].ravel()
    keys = np.minimum(a, b) * n + np.maximum(a, b)
    uniq, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    edges, corner_edge, efc, order = native.side_edges(n, corners)
    assert np.array_equal(order, np.argsort(keys, kind="stable"))
    assert np.array_equal(edges, np.stack([uniq // n, uniq % n], axis=1).reshape(-1, 2))
    assert np.array_equal(corner_edge, inverse) and np.array_equal(efc, counts)
    # the same sides given as two arrays
    assert all(np.array_equal(x, y) for x, y in zip(native.side_edges(n, a, b), (edges, corner_edge, efc, order)))


@pytest.mark.parametrize("n, m, k", [(1, 0, 3), (5, 3, 1), (200, 150, 3), (40, 30, 5)])
def test_midpoint_moves_are_the_numpy_expressions_bit_for_bit(n, m, k):
    from addon.geometry.mesh.bounds import largest_row_norm

    rng = np.random.default_rng(n + m + k)
    X = rng.normal(size=(n, k)) * 10.0 ** rng.integers(-9, 10, (n, 1))    # 1e-9 .. 1e9 scales
    a, b = rng.integers(0, n, m), rng.integers(0, n, m)
    first = n - m
    move, top = native.midpoint_moves(X, first, a, b)
    assert move == largest_row_norm(X[first:first + m] - 0.5 * (X[a] + X[b]))
    assert top == np.abs(X).max(initial=0.0)
    assert native.midpoint_moves(X, first, a, b, largest=False) == (move, 0.0)
    if m:
        X[first] = np.nan
        assert np.isnan(native.midpoint_moves(X, first, a, b)).all()


def _topology_fields(V, offsets, corners, fans=True):
    from addon.geometry.subdivision.sharpness import _vertex_fans_by_walking

    topo = Topology(len(V), offsets, corners)
    out = [topo.edges, topo.corner_edge, topo.edge_face_count, *topo.edge_corners]
    if fans:
        _vertex_fans_by_walking(topo)
        out.append(topo.vertex_fans)
    return out


def _uv_charts():
    """A grid with a seam (its right half's corners on their own value vertices) and two
    triangles touching at one vertex: chains, cycles and a pinched vertex."""
    V, offsets, corners = meshes.grid(6)
    corners = corners.copy()
    faces = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    right = faces % 6 >= 3
    corners[right] += len(V)
    bow = (np.zeros((5, 3)), np.array([0, 3, 6]), np.array([0, 1, 2, 0, 3, 4]))
    return [(np.zeros((2 * len(V), 3)), offsets, corners), bow]


@pytest.mark.parametrize("case", range(len(cases()) + 2))
def test_topology_is_the_same_through_the_c_sorts_and_walk(case):
    V, offsets, corners = (cases() + _uv_charts())[case]
    native_fields = _topology_fields(V, offsets, corners)
    old = native.use_native(False)
    try:
        numpy_fields = _topology_fields(V, offsets, corners)
    finally:
        native.use_native(old)
    for got, want in zip(native_fields, numpy_fields):
        assert np.array_equal(got, want)


@pytest.mark.parametrize("scheme", ["catmull_clark", "loop"])
def test_refined_uvs_are_bit_identical_through_the_c_topology(scheme):
    from addon.geometry.subdivision import catmull_clark, loop
    from addon.geometry.subdivision.refine import corner_topology

    V, offsets, corners = meshes.icosphere(3) if scheme == "loop" else meshes.grid(8)
    rng = np.random.default_rng(3)
    uv = rng.random((corners.size, 2))
    uv[corners % 3 != 0] = V[corners[corners % 3 != 0], :2]   # welded away from a third of the corners
    build = catmull_clark.catmull_clark_refinement if scheme == "catmull_clark" else loop.loop_refinement

    def refinements():
        vertex_values, value_index, _ = corner_topology(offsets, corners, uv)
        return (build(len(V), offsets, corners, 2, cache=False), vertex_values,
                build(len(vertex_values), offsets, value_index, 2, boundary="PRESERVE_CORNERS", cache=False))

    got = refinements()
    old = native.use_native(False)
    try:
        want = refinements()   # topology steps in numpy, applied below as the others (in C)
    finally:
        native.use_native(old)
    for ref, values, uv_ref in (got, want):
        assert np.array_equal(ref.corners, got[0].corners)
        assert np.array_equal(ref.apply(V), got[0].apply(V))
        assert np.array_equal(uv_ref.apply(values)[uv_ref.corners], got[2].apply(got[1])[got[2].corners])


def _through_numpy(fn):
    """``fn()`` with the native kernels switched off."""
    old = native.use_native(False)
    try:
        return fn()
    finally:
        native.use_native(old)


def _split_cases():
    """Triangle meshes: closed, open with a boundary, noisy, and a two-triangle pillow whose
    corners at each vertex span the same two edges (the split would repeat an edge)."""
    from addon.geometry.subdivision.triangles import triangulate_faces

    V, offsets, corners = meshes.grid(5)
    tris, _ = triangulate_faces(offsets, corners)
    out = [meshes.icosphere(3), (V, np.arange(0, tris.size + 1, 3), tris.ravel()),
           (np.zeros((3, 3)), np.array([0, 3, 6]), np.array([0, 1, 2, 0, 2, 1]))]
    m = meshes.tagged_shape("catmark_nonman_edges")[0]
    tris, _ = triangulate_faces(m.offsets, m.corners)
    return out + [(m.V, np.arange(0, tris.size + 1, 3), tris.ravel())]


@pytest.mark.parametrize("case", range(4))
def test_split_edges_are_the_sorted_child_topology_through_c_and_numpy(case):
    """The 1-to-4 split's edges and corner edges derived from the parent's (in C, and in
    numpy) equal those of a :class:`Topology` that sorts the child's own corners."""
    from addon.geometry.subdivision.triangles import split_topology, triangle_topology

    V, offsets, corners = _split_cases()[case]

    def split():
        topo, _ = triangle_topology(len(V), offsets, corners)
        child = split_topology(topo)
        return child.edges, child.corner_edge, child

    got, want = split(), _through_numpy(split)
    child = got[2]
    oracle = Topology(child.n_verts, child.offsets, child.corners)
    for e, ce, _ in (got, want):
        assert np.array_equal(e, oracle.edges) and np.array_equal(ce, oracle.corner_edge)


@pytest.mark.parametrize("size, w_opp", [(3, 0.0), (4, 1.0)])
def test_ring_offsets_are_the_ring_sums_then_the_numpy_passes_bit_for_bit(size, w_opp):
    rng = np.random.default_rng(size)
    n, F = 500, 900
    corners = rng.integers(0, n, size * F)
    X, w_self, scale = rng.normal(size=(n, 3)), rng.random(n) * 6, rng.random(n)
    want = native.ls_ring_sums(n, corners, size, X, 4.0, w_opp)
    want -= w_self[:, None] * X
    want *= scale[:, None]
    assert np.array_equal(native.ls_ring_offsets(n, corners, size, X, 4.0, w_opp, w_self, scale), want)


def test_loop_limit_norm_is_the_largest_ring_offset_bit_for_bit():
    # Loop's limit error in one call: weights per vertex from its degree and corner count,
    # then the largest row length of ls_ring_offsets' (the numpy passes') rows, the same float
    from addon.geometry.mesh.bounds import largest_row_norm
    rng = np.random.default_rng(3)
    n, F = 500, 900
    corners = rng.integers(0, n, 3 * F)
    X = rng.normal(size=(n, 3))
    degree = np.bincount(corners, minlength=n)
    count = degree.copy()
    count[::7] += 1                          # not clean: corner count and degree differ
    eligible = rng.random(n) < 0.9
    chi_of = rng.random(int(degree.max()) + 1)
    for elig in (None, eligible):
        clean = (count == degree) & (True if elig is None else elig)
        val = np.maximum(degree, 1).astype(np.float64)
        chi = np.where(clean, chi_of[np.maximum(degree, 1)], 0.0)
        want = largest_row_norm(native.ls_ring_offsets(n, corners, 3, X, 1.0, 0.0, val, chi))
        assert native.loop_limit_norm(n, corners, X, degree, count, elig, chi_of) == (want, int((~clean).sum()))
    assert native.loop_limit_norm(0, corners[:0], X[:0], degree[:0], count[:0], None, chi_of) == (0.0, 0)
    X[7, 1] = np.nan   # NaN propagates, as numpy's max
    assert np.isnan(native.loop_limit_norm(n, corners, X, degree, count, None, chi_of)[0])
