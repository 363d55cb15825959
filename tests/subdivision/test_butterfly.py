"""Butterfly subdivision: interpolation, pymeshlab's Butterfly filter as the oracle of the
classic 8-point rules, Zorin's modified rules where (and only where) they apply, and the
``level_change`` error figure.

Measured here: ``rules="CLASSIC"`` agrees with pymeshlab (edge threshold 0 %) to < 3e-16 x
diagonal at levels 1-3 on every manifold ``loop_*`` shape, closed or open, and on the pymeshlab
samples; ``rules="MODIFIED"`` differs from it by up to 1e-1 x diagonal, on edges touching an
extraordinary or boundary vertex only.
"""

import glob
import os

import numpy as np
import pytest

try:  # bpy before pymeshlab in one process (see conftest)
    import bpy  # noqa: F401
except ImportError:
    pass

pymeshlab = pytest.importorskip("pymeshlab")
from scipy.spatial import cKDTree  # noqa: E402

from addon.geometry.subdivision.butterfly import (  # noqa: E402
    _level, boundary_weights, butterfly, butterfly_refinement, butterfly_weights,
    crease_vertex_weight, crease_weights, level_change, level_change_estimate, regular_crease_weights,
    zorin_weights)
from addon.geometry.subdivision.refine import corner_topology, refine_corner_values  # noqa: E402
from addon.geometry.mesh.topology import Topology, faces_from_lists  # noqa: E402

from tests import meshes  # noqa: E402

SHAPES = str(meshes.OPENSUBDIV)
# boundary rules: Zorin's thesis (Caltech 1997) / SIGGRAPH 2000 course notes ch. 4, as
# transcribed by naspert/MESH lib3d/src/subdiv_methods.c (rev. 1.7, 2002) with its two slips
# corrected; see :func:`crease_weights`
TOL = 1e-12


def _manifold_shapes():
    out = []
    for p in sorted(glob.glob(f"{SHAPES}/loop_*.obj")):
        V, o, c = meshes.read_obj(p)
        if np.all(np.diff(o) == 3) and Topology(len(V), o, c).is_manifold:
            out.append(os.path.basename(p)[:-4])
    return out


MANIFOLD = _manifold_shapes()


def _shape(name):
    return meshes.read_obj(f"{SHAPES}/{name}.obj")


def diagonal(V):
    return float(np.linalg.norm(V.max(0) - V.min(0)))


def pml_butterfly(V, F, levels):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(V, F))
    ms.meshing_surface_subdivision_butterfly(iterations=levels, threshold=pymeshlab.PercentageValue(0))
    return ms.current_mesh().vertex_matrix()


def matched(ours, theirs):
    """``theirs`` reordered like ``ours`` (nearest neighbours; counts checked first)."""
    assert len(ours) == len(theirs)
    d, i = cKDTree(theirs).query(ours)
    return theirs[i], d.max()


# -- weights ----------------------------------------------------------------------------------
def test_weights():
    a, b, w = butterfly_weights(1 / 16)
    assert (a, b, w) == (0.5, 0.125, -0.0625)
    for t in (0.0, 1 / 16, 0.1):
        a, b, w = butterfly_weights(t)
        assert 2 * a + 2 * b + 4 * w == pytest.approx(1.0, abs=1e-15)
    e, nb = boundary_weights()
    assert 2 * e + 2 * nb == 1.0
    for k in range(3, 80):
        s = zorin_weights(k, np.arange(k))
        assert s.sum() == pytest.approx(0.25, abs=1e-14)  # with 3/4 on the vertex: affine
        np.testing.assert_allclose(s[1:], s[1:][::-1], atol=1e-15)  # symmetric ring
    np.testing.assert_allclose(zorin_weights(3, np.arange(3)), [5 / 12, -1 / 12, -1 / 12])
    np.testing.assert_allclose(zorin_weights(4, np.arange(4)), [3 / 8, 0, -1 / 8, 0])
    # MeshLab's tabulated valence-5 row (vcg refine.h, MidPointButterfly2)
    np.testing.assert_allclose(zorin_weights(5, np.arange(5)),
                               [0.35, 0.03090169945, -0.08090169945, -0.08090169945, 0.03090169945],
                               atol=1e-11)


def test_crease_weights():
    # affine invariance and linear precision on the half-disk fan e_j = (cos j pi/k, sin j pi/k)
    # for every k and edge i, exactly; naspert/MESH's literal form (theta = pi/(k-1), c_k = c_0)
    # has neither, which is what this test would catch
    for k in range(2, 40):
        j = np.arange(k + 1)
        P = np.stack([np.cos(j * np.pi / k), np.sin(j * np.pi / k)], 1)
        for i in range(1, k):
            c = crease_weights(k, i, j)
            assert crease_vertex_weight(k, i) + c.sum() == pytest.approx(1.0, abs=1e-14)
            np.testing.assert_allclose(c @ P, 0.5 * P[i], atol=1e-14)
            np.testing.assert_allclose(c, crease_weights(k, k - i, j)[::-1], atol=1e-15)  # mirror
    # k = 2: the midpoint; k = 3, i = 1: (1/2; 1/16, 3/8, 1/8, -1/16)
    np.testing.assert_allclose(crease_weights(2, 1, np.arange(3)), [0, 0.5, 0], atol=1e-16)
    assert crease_vertex_weight(2, 1) == pytest.approx(0.5)
    np.testing.assert_allclose(crease_weights(3, 1, np.arange(4)), [1 / 16, 3 / 8, 1 / 8, -1 / 16])
    assert crease_vertex_weight(3, 1) == pytest.approx(0.5)
    assert sum(regular_crease_weights()) == pytest.approx(1.0, abs=1e-15)


def test_regular_crease_quadratic_precision():
    # lattice coordinates (u, v), boundary v = 0: the edge from b = (0, 0) to a = (0, 1); near
    # opposite (1, 0) (a boundary neighbour of b), far opposite (-1, 1), wings at a (1, 1) and
    # (-1, 2), wing at b (-1, 0); every polynomial of degree <= 2 comes out exact at (0, 1/2)
    wb, wa, wn, wf, wan, waf, wbf = regular_crease_weights()
    pts = np.array([[0, 0], [0, 1], [1, 0], [-1, 1], [1, 1], [-1, 2], [-1, 0]], float)
    w = np.array([wb, wa, wn, wf, wan, waf, wbf])
    u, v = pts.T
    for f, exact in ((u ** 0, 1.0), (u, 0.0), (v, 0.5), (u * u, 0.0), (u * v, 0.0), (v * v, 0.25)):
        assert w @ f == pytest.approx(exact, abs=1e-15)
    assert w @ v ** 3 != pytest.approx(0.125)  # not cubic (the 8-point stencil is)


# -- interpolation ----------------------------------------------------------------------------
@pytest.mark.parametrize("rules", ["MODIFIED", "CLASSIC"])
@pytest.mark.parametrize("name", ["loop_xord_interior", "loop_xord_boundary", "loop_pole64",
                                  "loop_tetrahedron"])
def test_interpolating_bitwise(name, rules):
    V, o, c = _shape(name)
    V = V + np.sin(7 * V)  # arbitrary non-grid coordinates
    prev = V
    for levels in (1, 2, 3):
        out = butterfly(V, o, c, levels, rules=rules)[0]
        np.testing.assert_array_equal(out[: len(V)], V)
        np.testing.assert_array_equal(out[: len(prev)], prev)  # every level's vertices stay
        prev = out


# -- oracle -----------------------------------------------------------------------------------
@pytest.mark.parametrize("levels", [1, 2, 3])
@pytest.mark.parametrize("name", MANIFOLD)
def test_classic_matches_pymeshlab(name, levels):
    V, o, c = _shape(name)
    ours = butterfly(V, o, c, levels, rules="CLASSIC")[0]
    theirs, d = matched(ours, pml_butterfly(V, c.reshape(-1, 3), levels))
    assert d < TOL * diagonal(V)


def test_classic_matches_pymeshlab_on_samples():
    done = 0
    for p in meshes.pymeshlab_sample_paths():
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(str(p))
        m = ms.current_mesh()
        if m.face_number() == 0:
            continue
        V, F = m.vertex_matrix(), m.face_matrix()
        o, c = faces_from_lists(F)
        top = 2 if len(F) < 12000 else 1
        for levels in range(1, top + 1):
            ours = butterfly(V, o, c, levels, rules="CLASSIC")[0]
            # loose vertices stay put in both; match everything
            theirs, d = matched(ours, pml_butterfly(V, F, levels))
            assert d < TOL * diagonal(V), p.name
        done += 1
    assert done >= 5


@pytest.mark.parametrize("name", MANIFOLD)
def test_modified_differs_only_at_extraordinary_and_boundary_edges(name):
    V, o, c = _shape(name)
    topo = Topology(len(V), o, c)
    n = len(V)
    classic = butterfly(V, o, c, 1, rules="CLASSIC")[0]
    theirs, _ = matched(classic, pml_butterfly(V, c.reshape(-1, 3), 1))
    mod = butterfly(V, o, c, 1, rules="MODIFIED")[0]
    differs = np.linalg.norm(mod - theirs, axis=1) > TOL * diagonal(V)
    boundary_v = np.zeros(n, bool)
    boundary_v[topo.edges[topo.boundary_edge_mask].ravel()] = True
    special = boundary_v | (topo.vertex_degree != 6)
    touched = special[topo.edges].any(1) & ~topo.boundary_edge_mask  # boundary edges: 4-point in both
    assert not differs[:n].any()
    np.testing.assert_array_equal(differs[n:] & ~touched, False)
    # and the rules do act there: the operator rows of every touched edge differ
    Sm = butterfly_refinement(n, o, c, 1, rules="MODIFIED").ops.ops[0].toarray()
    Sc = butterfly_refinement(n, o, c, 1, rules="CLASSIC").ops.ops[0].toarray()
    row_differs = np.abs(Sm[n:] - Sc[n:]).max(1) > 1e-15
    np.testing.assert_array_equal(row_differs, touched)
    if touched.any():
        assert differs[n:].sum() >= 0.5 * touched.sum()


# -- error figure -------------------------------------------------------------------------------
@pytest.mark.parametrize("rules", ["MODIFIED", "CLASSIC"])
def test_level_change_falls_with_level(rules):
    for V, o, c in (meshes.torus(12, 8, triangles=True), meshes.icosphere(1)):
        figs = []
        for levels in range(0, 5):
            ref = butterfly_refinement(len(V), o, c, levels, rules=rules)
            figs.append(level_change(ref.apply(V), ref, diagonal(V)))
        figs = np.array(figs)
        assert np.all(figs[1:] < figs[:-1]), figs
        assert figs[-1] < figs[0] / 20, figs


def _tri_grid(N):
    """(N+1)^2-vertex regular triangle grid (interior valence 6) as an affine image."""
    i, j = np.meshgrid(np.arange(N + 1), np.arange(N + 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    V = np.stack([i + 0.5 * j, 0.866 * j, 0.3 * i - 0.2 * j], 1).astype(float)
    a = (np.arange(N)[:, None] * (N + 1) + np.arange(N)[None, :]).ravel()
    F = np.concatenate([np.stack([a, a + N + 1, a + N + 2], 1), np.stack([a, a + N + 2, a + 1], 1)])
    return V, F


@pytest.mark.parametrize("rules", ["MODIFIED", "CLASSIC"])
def test_linear_precision_on_a_regular_grid(rules):
    # the stencils reproduce linear data: on an affine image of the regular grid every edge
    # point whose stencil is complete is the midpoint; the modified rules' boundary stencils
    # make that hold up to the boundary (corners: k = 1, 2; sides: the regular crease rule)
    V, F = _tri_grid(8)
    o, c = faces_from_lists(F)
    topo = Topology(len(V), o, c)
    out = butterfly(V, o, c, 1, rules=rules)[0][len(V):]
    mid = V[topo.edges].mean(1)
    boundary_v = np.zeros(len(V), bool)
    boundary_v[topo.edges[topo.boundary_edge_mask].ravel()] = True
    if rules == "MODIFIED":
        check = ~topo.boundary_edge_mask
    else:
        check = ~boundary_v[topo.edges].any(1)
    np.testing.assert_allclose(out[check], mid[check], atol=1e-13)
    if rules == "CLASSIC":  # MeshLab's substitution is not linear-exact next to the boundary
        assert np.abs(out - mid)[~check & ~topo.boundary_edge_mask].max() > 1e-3


def _fan(k, angle=np.pi):
    t = angle * np.arange(k + 1) / k
    V = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([np.cos(t), np.sin(t), 0 * t], 1)])
    F = np.array([[0, j + 1, j + 2] for j in range(k)])
    return V, F


@pytest.mark.parametrize("k", [2, 4, 5, 9, 17])
def test_linear_precision_at_an_irregular_boundary_vertex(k):
    # the half-disk fan of k equal sectors: every spoke's new point is its midpoint (the
    # former reflected wings were off by 0.04 to 0.12 here, k = 4 to 17)
    V, F = _fan(k)
    o, c = faces_from_lists(F)
    topo = Topology(len(V), o, c)
    out = butterfly(V, o, c, 1)[0][len(V):]
    spoke = (topo.edges == 0).any(1) & ~topo.boundary_edge_mask
    np.testing.assert_allclose(out[spoke], V[topo.edges[spoke]].mean(1), atol=1e-15)


def _hemisphere():
    V, o, c = meshes.icosphere(2)
    t = c.reshape(-1, 3)
    F = t[V[t].mean(1)[:, 2] > -0.15]
    used = np.unique(F)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def _boundary_loop(topo):
    """The boundary vertices of a mesh with one boundary loop, in order."""
    be = topo.edges[topo.boundary_edge_mask]
    nb = {}
    for a, b in be:
        nb.setdefault(a, []).append(b)
        nb.setdefault(b, []).append(a)
    loop = [be[0, 0], be[0, 1]]
    while len(loop) < len(be):
        x, y = nb[loop[-1]]
        loop.append(x if x != loop[-2] else y)
    return np.array(loop)


def test_boundary_is_the_four_point_curve_of_the_boundary_polygon():
    V, F = _hemisphere()
    o, c = faces_from_lists(F)
    topo = Topology(len(V), o, c)
    loop = _boundary_loop(topo)
    P = V[loop]
    for _ in range(3):   # the closed 4-point curve (Dyn, Levin, Gregory 1987), directly
        Q = np.empty((2 * len(P), 3))
        Q[0::2] = P
        Q[1::2] = 9 / 16 * (P + np.roll(P, -1, 0)) - 1 / 16 * (np.roll(P, 1, 0) + np.roll(P, -2, 0))
        P = Q
    rng = np.random.default_rng(1)
    W = V.copy()
    inner = np.setdiff1d(np.arange(len(V)), loop)
    W[inner] += rng.normal(size=(len(inner), 3))   # the interior must not matter
    for X in (V, W):
        out, o3, c3, _ = butterfly(X, o, c, 3)
        bnd3 = _boundary_loop(Topology(len(out), o3, c3))
        assert len(bnd3) == len(P)
        d, _ = cKDTree(out[bnd3]).query(P)
        assert d.max() < 1e-14


def test_level_change_falls_on_an_open_mesh():
    # a hemisphere cut from an icosphere: boundary vertices with 1 to 5 triangles
    V, F = _hemisphere()
    o, c = faces_from_lists(F)
    figs = []
    for levels in range(0, 5):
        ref = butterfly_refinement(len(V), o, c, levels)
        figs.append(level_change(ref.apply(V), ref, diagonal(V)))
    figs = np.array(figs)
    assert np.all(figs[1:] < figs[:-1] / 1.8), figs
    assert figs[-1] < figs[0] / 30, figs



@pytest.mark.parametrize("rules", ["MODIFIED", "CLASSIC"])
def test_level_change_edge_points_equal_the_assembled_level(rules):
    # the error figure's edge points (gathered column by column, nothing assembled) against the
    # next level's operator rows, on a closed mesh with valence-5 vertices and an open one
    from addon.geometry.subdivision.butterfly import _level
    V1, F = _hemisphere()
    for V, o, c in (meshes.icosphere(1), (V1, *faces_from_lists(F))):
        ref = butterfly_refinement(len(V), o, c, 1, rules=rules, cache=False)
        X = ref.apply(V)
        topo = ref.extra["topology"]
        S, _, _ = _level(topo, ref.extra["tension"], rules, stencil=False)
        got = _level(topo, ref.extra["tension"], rules, stencil=False, edge_points_of=X)
        assert np.abs(got - (S @ X)[topo.n_verts:]).max() <= 1e-13 * diagonal(V)

@pytest.mark.parametrize("rules", ["MODIFIED", "CLASSIC"])
def test_level_change_estimate_is_within_2x_of_the_next_level(rules):
    # the operator's figure (read off the levels already refined) against what one more level,
    # refined from scratch, moves the new points off their level-k edges' midpoints; measured
    # 0.55-1.84x on these (closed, open, valence 3 to 9, noisy), falling to ~1 by level 3
    rng = np.random.default_rng(0)
    V, o, c = meshes.icosphere(2)
    hemi, fan = _hemisphere(), _fan(9, 1.5 * np.pi)
    cases = [meshes.icosphere(1), meshes.torus(12, 8, triangles=True), meshes.tetrahedron(),
             (V + 0.05 * rng.normal(size=V.shape), o, c), (hemi[0], *faces_from_lists(hemi[1])),
             (fan[0], *faces_from_lists(fan[1])), (lambda P, F: (P, *faces_from_lists(F)))(*meshes.bipyramid(3))]
    for V, o, c in cases:
        for levels in (1, 2, 3):
            ref = butterfly_refinement(len(V), o, c, levels, rules=rules)
            X = ref.apply(V)
            new = butterfly(V, o, c, levels + 1, rules=rules)[0][len(X):]
            edges = Topology(len(X), ref.offsets, ref.corners).edges
            moved = np.linalg.norm(new - X[edges].mean(axis=1), axis=1).max() / diagonal(X)
            assert moved > 1e-6
            assert 0.5 < level_change_estimate(X, ref) / moved < 2.0, (levels, rules)


def test_level_change_estimate_is_exact_where_the_last_level_moved_nothing():
    # the tetrahedron under the classic rules: its first edge points are the midpoints, the
    # next ones are not; the figure is then the exact one, not 0
    V, o, c = meshes.tetrahedron()
    ref = butterfly_refinement(len(V), o, c, 1, rules="CLASSIC")
    X = ref.apply(V)
    assert level_change(X, ref) > 1e-3
    assert level_change_estimate(X, ref) == level_change(X, ref)


def _local_subdivision_matrix(k, L=4, rho_h=8):
    """The subdivision matrix of the ``rho_h``-edge neighbourhood of the boundary vertex of a
    k-sector fan refined L times, rows and columns matched by the midpoint parametrisation
    (a vertex at level L + 1 stands for the one at twice its position at level L)."""
    V, F = _fan(k, 0.8 * np.pi)
    o, c = faces_from_lists(F)
    P = V[:, :2]
    for level in range(L):
        topo = butterfly_refinement(len(V), o, c, level).extra["topology"]
        P = np.concatenate([P, P[topo.edges].mean(1)])
    topo = butterfly_refinement(len(V), o, c, L).extra["topology"]
    S = _level(topo, 1 / 16, "MODIFIED", stencil=False)[0]
    Pn = np.concatenate([P, P[topo.edges].mean(1)])
    rho = rho_h * 2.0 ** -L
    R = np.flatnonzero(np.linalg.norm(P, axis=1) <= rho + 1e-9)
    Rn = np.flatnonzero(np.linalg.norm(Pn, axis=1) <= rho / 2 + 1e-9)
    d, i = cKDTree(P[R]).query(2 * Pn[Rn])
    assert d.max() < 1e-12 and len(np.unique(i)) == len(R) == len(Rn)
    rows = S.take_rows(Rn).toarray()
    outside = np.ones(S.shape[1], bool)
    outside[R] = False
    assert not rows[:, outside].any()    # the neighbourhood is invariant
    return rows[:, R[i]], P[R]


@pytest.mark.parametrize("k", [2, 3, 4, 5, 7, 12])
def test_boundary_eigenvalues(k):
    # C1 at a boundary vertex with k triangles: 1 > lambda_1 = lambda_2 > |lambda_3|, here the
    # designed 1, 1/2, 1/2, 1/4 (the former reflected wings gave e.g. 0.507 / 0.5 / 0.43 at
    # k = 5); the 1/2-eigenvectors on the 1-ring are the half-disk map (cos, sin)(j pi / k)
    M, P = _local_subdivision_matrix(k)
    ev, vec = np.linalg.eig(M)
    order = np.argsort(-np.abs(ev))
    ev, vec = ev[order], vec[:, order]
    np.testing.assert_allclose(ev[:3], [1, 0.5, 0.5], atol=1e-9)
    assert np.abs(ev[3]) < 0.25 + 1e-6   # 1/4 is a multiple (defective) eigenvalue
    # ring 1 in angular order: the k + 1 nearest vertices after the centre
    r = np.linalg.norm(P, axis=1)
    ring = np.flatnonzero(np.abs(r - r[r > 0].min()) < 1e-9)
    ring = ring[np.argsort(np.arctan2(P[ring, 1], P[ring, 0]))]
    centre = np.flatnonzero(r == 0)
    assert len(ring) == k + 1
    U = np.real(vec[:, 1:3])
    U = U - U[centre]                  # eigenvectors up to the constant one
    t = np.pi * np.arange(k + 1) / k
    C = np.stack([np.cos(t), np.sin(t)], 1)
    A, *_ = np.linalg.lstsq(C, U[ring], rcond=None)
    np.testing.assert_allclose(C @ A, U[ring], atol=1e-9)
    assert abs(np.linalg.det(A)) > 1e-6


# -- stability and input checks ---------------------------------------------------------------
@pytest.mark.parametrize("k", [3, 70])
def test_extreme_valence(k):
    V, F = meshes.bipyramid(k)
    o, c = faces_from_lists(F)
    for levels in (1, 2):
        classic = butterfly(V, o, c, levels, rules="CLASSIC")[0]
        assert matched(classic, pml_butterfly(V, F, levels))[1] < TOL * diagonal(V)
        mod = butterfly(V, o, c, levels)[0]
        assert np.isfinite(mod).all()
        assert np.abs(mod).max() < 2.0
    # the modified rules keep the apex's ring symmetric: new spoke points share one height
    mod = butterfly(V, o, c, 1)[0]
    topo = Topology(len(V), o, c)
    spokes = np.flatnonzero((topo.edges == k).any(1))
    np.testing.assert_allclose(mod[len(V) + spokes, 2], mod[len(V) + spokes[0], 2], atol=1e-14)


def test_needle_zero_area_and_scale():
    V, o, c = meshes.icosphere(1)
    t = c.reshape(-1, 3)
    W = V.copy()
    W[t[0, 1]] = W[t[0, 0]] + 1e-13 * (W[t[0, 2]] - W[t[0, 0]])
    W[t[5, 2]] = 0.5 * (W[t[5, 0]] + W[t[5, 1]])
    for rules in ("MODIFIED", "CLASSIC"):
        out = butterfly(W, o, c, 2, rules=rules)[0]
        assert np.isfinite(out).all()
        for s in (1e-9, 1e9):
            np.testing.assert_allclose(butterfly(W * s, o, c, 2, rules=rules)[0] / s, out,
                                       rtol=0, atol=1e-14)


def _pinched_uv_grid(n=7):
    """A triangulated n x n grid whose UV map is the plane but for the faces of one quadrant,
    scaled by 2 about the centre vertex p: two UV islands touching at p only (the surface is a
    disk, p an interior vertex of it)."""
    V, o, c = meshes.grid(n)
    quads = c.reshape(-1, 4)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    o, c = faces_from_lists(tris)
    p = (n // 2) * n + n // 2
    xy = V[:, :2]
    quadrant = (xy[tris] >= xy[p]).all(axis=(1, 2))
    uv = xy[c].copy()
    in_q = np.repeat(quadrant, 3)
    uv[in_q] = xy[p] + 2 * (uv[in_q] - xy[p])
    return V, o, c, uv, quadrant, p


@pytest.mark.parametrize("rules", ["MODIFIED", "CLASSIC"])
def test_uv_islands_touching_at_a_point_are_refined_apart(rules):
    # issue #15: the UV map's corner topology is pinched where the surface is not
    V, o, c, uv, quadrant, p = _pinched_uv_grid()
    values, index, split = corner_topology(o, c, uv)
    assert split == 0 and Topology(len(values), o, index).nonmanifold_vertex_mask.sum() == 1
    with pytest.raises(ValueError, match=r"the UV map has 1 non-manifold vertices \(where sheets"):
        butterfly_refinement(len(values), o, index, rules=rules, what="the UV map")
    assert corner_topology(o, c, uv, split_fans=True)[2] == 1
    out = refine_corner_values(butterfly_refinement, o, c, uv, split_fans=True, rules=rules)
    # the same as each island refined as a mesh of its own (child k of face f is face 4f + k)
    for island in (quadrant, ~quadrant):
        faces = np.flatnonzero(island)
        cs = (3 * faces[:, None] + np.arange(3)).ravel()
        verts, local = np.unique(c[cs], return_inverse=True)
        ref = butterfly_refinement(len(verts), o[:faces.size + 1], local.ravel(), rules=rules, cache=False)
        first_uv = np.zeros((len(verts), 2))
        first_uv[local.ravel()] = uv[cs]
        expected = ref.apply(first_uv)[ref.corners]
        children = (3 * (4 * faces[:, None] + np.arange(4)).ravel()[:, None] + np.arange(3)).ravel()
        np.testing.assert_allclose(out[children], expected, rtol=0, atol=1e-14)
    # the surface itself was never pinched; p keeps its UV in both islands
    surface = butterfly_refinement(len(V), o, c, rules=rules)
    np.testing.assert_array_equal(out[surface.corners == p], np.tile(V[p, :2], (6, 1)))


def test_bad_input():
    V, o, c = meshes.icosphere(0)
    W = V.copy()
    W[2, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        butterfly(W, o, c)
    with pytest.raises(ValueError, match="rules"):
        butterfly(V, o, c, rules="ZORIN")
    Vq, oq, cq = meshes.cube()
    with pytest.raises(ValueError, match="6 of 6 faces are not triangles"):
        butterfly(Vq, oq, cq)
    out = butterfly(Vq, oq, cq, 1, triangulate=True)[0]
    np.testing.assert_array_equal(out[:8], Vq)
    Vn, on, cn = _shape("loop_nonman_edges")
    with pytest.raises(ValueError, match="non-manifold"):
        butterfly(Vn, on, cn)


def test_cached_reapplication():
    V, o, c = meshes.torus(12, 8, triangles=True)
    ref = butterfly_refinement(len(V), o, c, 2)
    assert butterfly_refinement(len(V), o, c, 2) is ref
    W = V * 1.5 - 0.2
    np.testing.assert_allclose(ref.apply(W), butterfly(W, o, c, 2)[0], atol=1e-14)
    np.testing.assert_array_equal(ref.face_parent, np.repeat(np.arange(len(c) // 3), 16))
