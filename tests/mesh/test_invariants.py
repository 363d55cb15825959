"""Invariants kernel on solids with known answers, on real shapes, and at extreme scales."""

import math

import numpy as np
import pytest

import meshes
from addon.geometry.mesh.angles import corner_angles
from addon.geometry.mesh.invariants import angle_sums, invariants
from addon.geometry.mesh.topology import Topology, connected_components


def inv(m, **kw):
    return invariants(*m, **kw)


def deficits(V, o, c):
    topo = Topology(len(V), o, c)
    return 2 * np.pi - angle_sums(V, topo)


def test_cube():
    r = inv(meshes.cube())
    assert (r.V, r.E, r.F, r.euler, r.genus, r.boundary_loops) == (8, 12, 6, 2, [0], 0)
    assert r.manifold and r.oriented
    np.testing.assert_allclose(deficits(*meshes.cube()), np.pi / 2, atol=1e-14)


def test_pentagonal_prism():
    r = inv(meshes.prism(5))
    assert (r.V, r.E, r.F, r.euler) == (10, 15, 7, 2)
    assert abs(r.gauss_bonnet_residual) < 1e-12


def test_tetrahedron_deficit_pi_each():
    r = inv(meshes.tetrahedron())
    assert (r.V, r.E, r.F, r.euler, r.genus) == (4, 6, 4, 2, [0])
    np.testing.assert_allclose(deficits(*meshes.tetrahedron()), np.pi, atol=1e-14)


@pytest.mark.parametrize("triangles", [False, True])
def test_torus_genus_one(triangles):
    r = inv(meshes.torus(triangles=triangles))
    assert (r.euler, r.genus, r.boundary_loops, r.components) == (0, [1], 0, 1)
    assert abs(r.angle_deficit_sum) < 1e-12


def test_open_grid_needs_boundary_turning():
    r = inv(meshes.grid())
    assert (r.euler, r.boundary_loops, r.genus) == (1, 1, [])
    assert abs(r.gauss_bonnet_residual) < 1e-12
    # without the boundary turning the identity fails by a lot: the test can tell
    assert abs(r.angle_deficit_sum - 2 * np.pi) > 1


def test_two_components():
    r = inv(meshes.disjoint_union(meshes.cube(), meshes.torus()))
    assert (r.components, r.euler, sorted(r.genus)) == (2, 2, [0, 1])


def test_isolated_vertex_is_a_component():
    V, o, c = meshes.cube()
    r = invariants(np.vstack([V, [[5, 5, 5]]]), o, c)
    assert (r.V, r.components, r.euler) == (9, 2, 3)
    assert abs(r.gauss_bonnet_residual) < 1e-12


def test_loose_edges_count():
    V, o, c = meshes.cube()
    r = invariants(np.vstack([V, [[5, 5, 5]]]), o, c, extra_edges=[[7, 8], [0, 1]])  # 0-1 is a face edge
    assert (r.E, r.euler, r.components) == (13, 2, 1)
    assert not r.manifold and r.genus == []


def test_nonmanifold_edge_and_vertex():
    # three triangles on one edge
    V = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]]
    r = inv(meshes.mesh(V, [[0, 1, 2], [1, 0, 3], [0, 1, 4]]))
    assert not r.manifold and r.nonmanifold_edges == 1
    # two cubes sharing one vertex (bowtie)
    V, o, c = meshes.cube()
    two = meshes.disjoint_union((V, o, c), (V + 1, o, c))
    Vb, ob, cb = two
    cb = np.where(cb == 8, 7, cb)  # vertex 0 of the second cube is vertex 7 of the first
    r = invariants(Vb, ob, cb)
    # vertex 7 now has two fans; vertex 8 is left isolated (its own component)
    assert not r.manifold and r.nonmanifold_vertices == 1 and r.components == 2
    topo = Topology(len(Vb), ob, cb)
    assert topo.vertex_fans[7] == 2 and topo.vertex_fans[8] == 0


def test_orientation_and_orientability():
    V, o, c = meshes.cube()
    flipped = c.copy()
    flipped[o[0]:o[1]] = flipped[o[0]:o[1]][::-1]
    r = invariants(V, o, flipped)
    assert not r.oriented and r.genus == [0]  # orientable, just not consistently oriented
    topo = Topology(len(V), o, flipped)
    flip, orientable = topo.face_orientable_flip
    assert orientable.all()
    fixed = flipped.copy()
    for f in np.flatnonzero(flip):
        fixed[o[f]:o[f + 1]] = fixed[o[f]:o[f + 1]][::-1]
    assert Topology(len(V), o, fixed).is_oriented


def test_moebius_strip_is_not_orientable():
    n = 12
    t = 2 * np.pi * np.arange(n) / n
    V = np.concatenate([np.stack([np.cos(t) * (1 + 0.3 * np.cos(t / 2)), np.sin(t) * (1 + 0.3 * np.cos(t / 2)),
                                  0.3 * np.sin(t / 2)], 1),
                        np.stack([np.cos(t) * (1 - 0.3 * np.cos(t / 2)), np.sin(t) * (1 - 0.3 * np.cos(t / 2)),
                                  -0.3 * np.sin(t / 2)], 1)])
    faces = [[i, i + 1, n + i + 1, n + i] for i in range(n - 1)] + [[n - 1, n, 0, 2 * n - 1]]
    V, o, c = meshes.mesh(V, faces)
    r = invariants(V, o, c)
    _, orientable = Topology(len(V), o, c).face_orientable_flip
    assert not orientable[0] and r.euler == 0 and r.boundary_loops == 1 and not r.oriented


def test_reflex_and_nonplanar_polygons_keep_gauss_bonnet():
    # an L-shaped (non-convex) hexagon prism
    L = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    n = len(L)
    V = np.concatenate([np.c_[L, np.zeros(n)], np.c_[L, np.ones(n)]])
    faces = [[i, (i + 1) % n, n + (i + 1) % n, n + i] for i in range(n)]
    faces += [list(range(n))[::-1], list(range(n, 2 * n))]
    V, o, c = meshes.mesh(V, faces)
    theta = corner_angles(V, o, c)
    top = theta[o[-2]:o[-1]]
    np.testing.assert_allclose(top, [np.pi / 2] * 3 + [1.5 * np.pi] + [np.pi / 2] * 2, atol=1e-14)
    assert abs(invariants(V, o, c).gauss_bonnet_residual) < 1e-12
    # a twisted (non-planar) quad face on a closed mesh
    V2, o2, c2 = meshes.cube()
    V2 = V2.copy()
    V2[7] += [0.2, -0.1, 0.3]
    assert abs(invariants(V2, o2, c2).gauss_bonnet_residual) < 1e-12


@pytest.mark.parametrize("scale", [1e-9, 1.0, 1e9])
def test_scale_invariance(scale):
    for m in (meshes.cube(), meshes.torus(), meshes.grid(), meshes.icosphere(2)):
        ref = inv(m)
        V, o, c = m
        r = invariants(V * scale, o, c)
        assert (r.V, r.E, r.F, r.euler, r.genus, r.boundary_loops) == \
               (ref.V, ref.E, ref.F, ref.euler, ref.genus, ref.boundary_loops)
        assert abs(r.gauss_bonnet_residual) < 1e-9
        assert abs(r.angle_deficit_sum - ref.angle_deficit_sum) < 1e-9


def test_needle_and_zero_area_faces():
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1e-12, 0], [0.5, 0, 0]], float)
    theta = corner_angles(V, np.array([0, 3, 6]), np.array([0, 1, 2, 0, 3, 1]))
    assert np.isfinite(theta).all()
    np.testing.assert_allclose(theta[3:].sum(), np.pi, atol=1e-12)  # collinear: 0, pi, 0


def test_bad_input_messages():
    V, o, c = meshes.cube()
    Vn = V.copy()
    Vn[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        invariants(Vn, o, c)
    with pytest.raises(ValueError, match="outside"):
        invariants(V[:5], o, c)


@pytest.mark.parametrize("path", meshes.shared_obj_paths(), ids=lambda p: p.stem)
def test_shared_shapes_gauss_bonnet_and_igl(path):
    V, o, c = meshes.read_obj(path)
    r = invariants(V, o, c)
    assert r.euler == r.V - r.E + r.F
    if r.manifold and r.boundary_loops == 0:
        assert abs(r.gauss_bonnet_residual) < 1e-9
        assert len(r.genus) == r.components
    for scale in (1e-9, 1e9):
        s = invariants(V * scale, o, c)
        assert (s.euler, s.genus, s.boundary_loops, s.manifold, s.oriented, s.components) == \
               (r.euler, r.genus, r.boundary_loops, r.manifold, r.oriented, r.components)
        assert abs(s.gauss_bonnet_residual - r.gauss_bonnet_residual) < 1e-9
    sizes = np.diff(o)
    if (sizes == 3).all() and r.manifold:
        igl = pytest.importorskip("igl")
        assert r.euler == igl.euler_characteristic(c.reshape(-1, 3).astype(np.int64))


def test_connected_components_long_path():
    n = 100_000
    perm = np.random.default_rng(1).permutation(n)
    labels, k = connected_components(n, perm[:-1], perm[1:])
    assert k == 1
    labels, k = connected_components(n, perm[: n // 2 - 1], perm[1: n // 2])
    assert k == 1 + (n - n // 2)


def test_million_face_speed_is_reasonable():
    # not a benchmark: a guard against an accidental O(n^2) (1M quads take ~2-4 s here)
    V, o, c = meshes.torus(1000, 1000)
    import time

    t = time.perf_counter()
    r = invariants(V, o, c)
    assert r.genus == [1] and time.perf_counter() - t < 30
    assert math.isfinite(r.gauss_bonnet_residual)
