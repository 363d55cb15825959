"""Loop subdivision: scheme weights, the sparse operator, creases and limits, with pymeshlab's
Loop filter, trimesh's ``subdivide_loop`` and ``igl.loop`` as oracles.

Measured here (relative to the bounding-box diagonal, levels 1-3):
- Loop's beta vs pymeshlab (edge threshold 0 %) and trimesh, Warren's beta vs ``igl.loop``: every
  manifold ``loop_*`` shape and every pymeshlab sample agrees to < 3e-15 (the tolerance is 1e-12).
- on open meshes pymeshlab and igl agree with us everywhere; trimesh differs from both (by up to
  9e-2) on loop_triangle_* and loop_xord_boundary (its boundary-vertex rule), so it is compared
  only where it agrees with pymeshlab.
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
igl = pytest.importorskip("igl")
trimesh = pytest.importorskip("trimesh")
from scipy.spatial import cKDTree  # noqa: E402

from addon.geometry.subdivision import triangles  # noqa: E402
from addon.geometry.subdivision.loop import (  # noqa: E402
    limit_chi, limit_error, loop, loop_beta, loop_refinement, warren_beta)
from addon.geometry.subdivision.refine import refine_corner_values  # noqa: E402
from addon.geometry.mesh.topology import Topology, faces_from_lists  # noqa: E402

from tests import meshes  # noqa: E402

SHAPES = str(meshes.OPENSUBDIV)
TOL = 1e-12


def _shape(name):
    return meshes.read_obj(f"{SHAPES}/{name}.obj")


def _classify():
    closed, open_, nonman = [], [], []
    for p in sorted(glob.glob(f"{SHAPES}/loop_*.obj")):
        name = os.path.basename(p)[:-4]
        V, o, c = meshes.read_obj(p)
        if np.any(np.diff(o) != 3):
            continue
        t = Topology(len(V), o, c)
        if not t.is_manifold:
            nonman.append(name)
        elif t.boundary_edge_mask.any():
            open_.append(name)
        else:
            closed.append(name)
    return closed, open_, nonman


CLOSED, OPEN, NONMANIFOLD = _classify()


# -- peers ------------------------------------------------------------------------------------
def pml_loop(V, F, levels):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(V, F))
    ms.meshing_surface_subdivision_loop(loopweight="Loop", iterations=levels,
                                        threshold=pymeshlab.PercentageValue(0))
    return ms.current_mesh().vertex_matrix()


def trimesh_loop(V, F, levels):
    for _ in range(levels):
        V, F = trimesh.remesh.subdivide_loop(V, F, iterations=1)
    return V


def igl_loop(V, F, levels):
    return igl.loop(V, F, levels)[0]


def mismatch(ours, theirs, diag):
    """Largest nearest-neighbour distance both ways (peers order vertices differently)."""
    if len(ours) != len(theirs):
        return np.inf
    d1 = cKDTree(theirs).query(ours)[0].max()
    d2 = cKDTree(ours).query(theirs)[0].max()
    return max(d1, d2) / diag


def diagonal(V):
    return float(np.linalg.norm(V.max(0) - V.min(0)))


def check_peers(V, o, c, levels, use_trimesh=True):
    F = c.reshape(-1, 3)
    d = diagonal(V)
    ours = loop(V, o, c, levels)[0]
    warren = loop(V, o, c, levels, beta="WARREN")[0]
    assert mismatch(ours, pml_loop(V, F, levels), d) < TOL
    if use_trimesh:
        assert mismatch(ours, trimesh_loop(V, F, levels), d) < TOL
    g = igl_loop(V, F, levels)
    # igl keeps the input vertices first, like us: compare those in order, the rest by matching
    np.testing.assert_allclose(warren[: len(V)], g[: len(V)], rtol=0, atol=TOL * d)
    assert mismatch(warren, g, d) < TOL


# -- weights ----------------------------------------------------------------------------------
def test_beta_weights():
    assert loop_beta(6) == pytest.approx(1 / 16, abs=1e-17)
    assert loop_beta(3) == pytest.approx(3 / 16, abs=1e-17) == warren_beta(3)
    assert warren_beta(6) == pytest.approx(1 / 16, abs=1e-17)
    n = np.array([4, 5, 7, 8, 12, 64])
    assert np.all(np.abs(loop_beta(n) - warren_beta(n)) > 1e-4)
    # the difference the issue measured on a unit icosphere comes from valence 5
    assert abs(loop_beta(5) - warren_beta(5)) > 1e-3
    # regular limit mask: 1/2 for the vertex, 1/12 for each of the six neighbours
    assert limit_chi(1 / 16, 6) == pytest.approx(1 / 12, abs=1e-16)
    # the stencils are affine (weights sum to one) for any valence
    for f in (loop_beta, warren_beta):
        b = f(np.arange(3, 100))
        assert np.all((1 - np.arange(3, 100) * b) > 0)


@pytest.mark.parametrize("name", CLOSED + OPEN + NONMANIFOLD)
def test_operator_rows_are_affine(name):
    V, o, c = _shape(name)
    ref = loop_refinement(len(V), o, c, 2, cache=False)
    for S in ref.ops.ops:
        np.testing.assert_allclose(S.row_sums(), 1.0, atol=1e-14)
    assert np.isfinite(ref.apply(V)).all()


# -- oracles ----------------------------------------------------------------------------------
@pytest.mark.parametrize("levels", [1, 2, 3])
@pytest.mark.parametrize("name", CLOSED)
def test_closed_shapes_match_peers(name, levels):
    V, o, c = _shape(name)
    check_peers(V, o, c, levels)


@pytest.mark.parametrize("levels", [1, 2, 3])
@pytest.mark.parametrize("name", OPEN)
def test_open_shapes_match_peers_where_they_agree(name, levels):
    V, o, c = _shape(name)
    F = c.reshape(-1, 3)
    d = diagonal(V)
    pml = pml_loop(V, F, levels)
    tm_agrees = mismatch(pml, trimesh_loop(V, F, levels), d) < TOL
    check_peers(V, o, c, levels, use_trimesh=tm_agrees)


def _samples():
    out = []
    for p in meshes.pymeshlab_sample_paths():
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(str(p))
        m = ms.current_mesh()
        if m.face_number() == 0:
            continue
        V, F = m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)
        # drop unreferenced vertices (trimesh cannot take them)
        used, F = np.unique(F, return_inverse=True)
        out.append((p.name, V[used], F.reshape(-1, 3)))
    return out


def test_pymeshlab_samples_match_peers():
    done = 0
    for name, V, F in _samples():
        o, c = faces_from_lists(F)
        # stop where the output would pass ~200k triangles (keeps the file fast)
        top = max(1, min(3, int(np.log(2e5 / len(F)) / np.log(4))))
        for levels in range(1, top + 1):
            check_peers(V, o, c, levels, use_trimesh=levels < 3)
        done += 1
    assert done >= 5


# -- creases ----------------------------------------------------------------------------------
def _ring_crease(V, o, c, sharpness, vertex=0):
    """Edge creases (Blender values) on the link of ``vertex``: a closed crease loop."""
    topo = Topology(len(V), o, c)
    t = c.reshape(-1, 3)
    star = t[(t == vertex).any(1)]
    link = np.array([[a for a in tri if a != vertex] for tri in star])
    ec = np.zeros(topo.n_edges)
    ec[topo.edge_index(link[:, 0], link[:, 1])] = np.sqrt(min(sharpness, 10.0) / 10.0)
    return ec


def test_semi_sharp_crease_blends_and_decays():
    V, o, c = meshes.icosphere(1)
    sharp = _ring_crease(V, o, c, 10.0)
    half = _ring_crease(V, o, c, 0.5)
    one = _ring_crease(V, o, c, 1.0)
    two = _ring_crease(V, o, c, 2.0)
    smooth = loop(V, o, c, 1)[0]
    crisp = loop(V, o, c, 1, edge_crease=sharp)[0]
    assert np.abs(crisp - smooth).max() > 1e-2
    # s = 1/2 is half way between the smooth and the sharp masks
    np.testing.assert_allclose(loop(V, o, c, 1, edge_crease=half)[0], 0.5 * (smooth + crisp), atol=1e-15)
    # s = 1 (2): sharp for one (two) levels, then smooth
    for ec, k in ((one, 1), (two, 2)):
        V1, o1, c1, _ = loop(V, o, c, k, edge_crease=sharp)
        np.testing.assert_allclose(loop(V, o, c, k, edge_crease=ec)[0], V1, atol=1e-15)
        np.testing.assert_allclose(loop(V, o, c, k + 1, edge_crease=ec)[0], loop(V1, o1, c1, 1)[0], atol=1e-15)


def test_crease_is_the_cubic_bspline_of_the_crease_polygon():
    # a flat hexagon fan creased along its rim behaves like a boundary: the rim is the
    # B-spline of the rim polygon (3/4, 1/8, 1/8 and midpoints) whatever the interior does
    V, o, c = meshes.icosphere(0)
    ec = _ring_crease(V, o, c, 10.0)
    ring = np.unique(np.array([[a for a in tri if a != 0] for tri in c.reshape(-1, 3)
                               if 0 in tri]))
    topo = Topology(len(V), o, c)
    out = loop(V, o, c, 1, edge_crease=ec)[0]
    crease_edges = np.flatnonzero(ec > 0)
    mid = V[topo.edges[crease_edges]].mean(1)
    np.testing.assert_allclose(out[len(V) + crease_edges], mid, atol=1e-15)
    for v in ring:
        nb = topo.edges[crease_edges]
        nb = nb[(nb == v).any(1)].ravel()
        nb = nb[nb != v]
        np.testing.assert_allclose(out[v], 0.75 * V[v] + 0.125 * V[nb].sum(0), atol=1e-15)


def test_corner_vertices_stay():
    V, o, c = meshes.icosphere(1)
    vc = np.zeros(len(V))
    vc[[0, 5]] = 1.0
    out = loop(V, o, c, 3, vertex_crease=vc)[0]
    np.testing.assert_array_equal(out[[0, 5]], V[[0, 5]])
    # boundary corners with PRESERVE_CORNERS: a single triangle keeps its three vertices
    T = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.5]], float)
    out = loop(T, np.array([0, 3]), np.arange(3), 2, boundary="PRESERVE_CORNERS")[0]
    np.testing.assert_array_equal(out[:3], T)
    assert np.abs(loop(T, np.array([0, 3]), np.arange(3), 2)[0][:3] - T).max() > 1e-2


# -- limit --------------------------------------------------------------------------------------
@pytest.mark.parametrize("beta", ["LOOP", "WARREN"])
@pytest.mark.parametrize("name", ["loop_icosahedron", "loop_xord_boundary", "loop_cube_creases1",
                                  "loop_pole8", "loop_nonman_edges"])
def test_limit_positions_do_not_depend_on_level(name, beta):
    """The limit point of a vertex is a left eigenvector of the subdivision matrix: pushing the
    level-1 and the level-3 mesh to the limit must give the same points for the input vertices."""
    V, o, c = _shape(name)
    n = len(V)
    d = diagonal(V)
    L0 = loop(V, o, c, 0, beta=beta, limit=True)[0]
    L1 = loop(V, o, c, 1, beta=beta, limit=True)[0]
    L3 = loop(V, o, c, 3, beta=beta, limit=True)[0]
    np.testing.assert_allclose(L1[:n], L0, atol=1e-12 * d)
    np.testing.assert_allclose(L3[:n], L0, atol=1e-12 * d)
    np.testing.assert_allclose(L3[: len(L1)], L1, atol=1e-12 * d)


def test_limit_with_semi_sharp_creases_is_exact():
    V, o, c = meshes.icosphere(1)
    ec = _ring_crease(V, o, c, 1.5)
    n = len(V)
    L1 = loop(V, o, c, 1, edge_crease=ec, limit=True)[0]
    L4 = loop(V, o, c, 4, edge_crease=ec, limit=True)[0]
    np.testing.assert_allclose(L4[:n], L1[:n], atol=1e-13)


def _limit_errors(V, o, c, levels):
    out = []
    for k in range(1, levels + 1):
        ref = loop_refinement(len(V), o, c, k)
        out.append(limit_error(ref.apply(V), ref))
    return np.array(out)


def test_limit_error_decay():
    # all-regular (valence 6) torus: the distance to the limit is O(h^2), 4x smaller per level
    errs = _limit_errors(*meshes.torus(12, 8, triangles=True), 4)
    ratios = errs[:-1] / errs[1:]
    assert np.all((ratios > 3.8) & (ratios < 4.2)), ratios
    # next to the valence-5 vertices of an icosphere the characteristic map is not affine:
    # the error falls like the subdominant eigenvalue 3/8 + cos(2 pi/5)/4 = 0.452 per level
    errs = _limit_errors(*meshes.icosphere(1), 5)
    ratios = errs[:-1] / errs[1:]
    lam = 3 / 8 + np.cos(2 * np.pi / 5) / 4
    assert np.all(ratios > 1 / lam), ratios
    # the limit surface of an icosphere stays close to the sphere
    V, o, c = meshes.icosphere(1)
    r = np.linalg.norm(loop(V, o, c, 2, limit=True)[0], axis=1)
    assert r.max() - r.min() < 0.05


# -- operator, cache, attributes ---------------------------------------------------------------
def test_cached_refinement_reapplies_to_new_positions():
    V, o, c = meshes.torus(12, 8, triangles=True)
    ref = loop_refinement(len(V), o, c, 2)
    assert loop_refinement(len(V), o, c, 2) is ref
    W = V * [1.0, 2.0, 0.5] + 0.1
    np.testing.assert_allclose(ref.apply(W), loop(W, o, c, 2)[0], atol=1e-14)
    # composed operator = chain
    np.testing.assert_allclose(ref.operator() @ W, ref.apply(W), atol=1e-13)
    assert ref.nbytes > 0 and ref.n_faces == 16 * (len(c) // 3)
    # topology: the refined mesh is a closed manifold with the input's Euler characteristic
    t = Topology(ref.n_verts, ref.offsets, ref.corners)
    assert t.is_manifold and t.is_oriented and not t.boundary_edge_mask.any()
    assert ref.n_verts - t.n_edges + ref.n_faces == 0
    np.testing.assert_array_equal(ref.face_parent, np.repeat(np.arange(len(c) // 3), 16))


def test_cache_hits_only_on_equal_arrays_and_keeps_its_own_copies():
    V, o, c = meshes.torus(12, 8, triangles=True)
    ref = loop_refinement(len(V), o, c, 1)
    assert loop_refinement(len(V), o.copy(), c.copy(), 1) is ref          # equal values: a hit
    flipped = c.reshape(-1, 3)[:, ::-1].ravel().copy()                   # same shapes, other faces
    other = loop_refinement(len(V), o, flipped, 1)
    assert other is not ref
    np.testing.assert_array_equal(other.apply(V), loop_refinement(len(V), o, flipped, 1, cache=False).apply(V))
    assert loop_refinement(len(V), o, c, 1, "WARREN") is not ref          # another scalar
    mine = c.copy()
    fresh = loop_refinement(len(V), o, mine, 2)
    mine[:3] = mine[3:6]                                                  # the caller's array changes
    assert loop_refinement(len(V), o, c, 2) is fresh                      # the cache held a copy
    assert loop_refinement(len(V), o, mine, 2) is not fresh


def test_child_edges_match_a_fresh_topology():
    V, o, c = _shape("loop_xord_boundary")
    topo = Topology(len(V), o, c)
    child = triangles.split_topology(topo)
    fresh = Topology(child.n_verts, child.offsets, child.corners)
    np.testing.assert_array_equal(child.edges, fresh.edges)
    np.testing.assert_array_equal(child.corner_edge, fresh.corner_edge)


def test_uvs_refine_on_their_own_topology():
    V, o, c = meshes.torus(8, 6, triangles=True)
    uv = np.stack([np.arctan2(V[:, 1], V[:, 0]), V[:, 2]], 1)
    # no seams: corner values welded into the vertex values give the vertex refinement
    ref = loop_refinement(len(V), o, c, 1)
    out = refine_corner_values(loop_refinement, o, c, uv[c])
    np.testing.assert_allclose(out, ref.apply(uv)[ref.corners], atol=1e-14)


# -- input checks and stability -----------------------------------------------------------------
def test_non_triangles_are_refused_or_triangulated():
    V, o, c = meshes.cube()
    with pytest.raises(ValueError, match="6 of 6 faces are not triangles"):
        loop(V, o, c)
    V1, o1, c1, parent = loop(V, o, c, 2, triangulate=True)
    tris, tparent = triangles.triangulate_faces(o, c)
    to, tc = faces_from_lists(tris)
    np.testing.assert_array_equal(V1, loop(V, to, tc, 2)[0])
    np.testing.assert_array_equal(parent, np.repeat(tparent, 16))
    # creases given on the polygon edges survive the triangulation
    ec = np.ones(Topology(len(V), o, c).n_edges)
    out = loop(V, o, c, 3, edge_crease=ec, triangulate=True)[0]
    np.testing.assert_array_equal(out[: len(V)], V)  # every cube vertex is a corner


def test_bad_input():
    V, o, c = meshes.icosphere(0)
    W = V.copy()
    W[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        loop(W, o, c)
    with pytest.raises(ValueError, match="beta"):
        loop(V, o, c, beta="Loop")
    with pytest.raises(ValueError, match="levels"):
        loop(V, o, c, levels=-1)
    with pytest.raises(ValueError, match="edge_crease"):
        loop(V, o, c, edge_crease=np.zeros(3))
    with pytest.raises(ValueError, match="vertices outside"):
        loop(V, o, c + 1)


@pytest.mark.parametrize("k", [3, 70])
def test_extreme_valence_matches_peers(k):
    # valence k at the two apexes (k = 3 gives valence-3 apexes and valence-4 equator)
    V, F = meshes.bipyramid(k)
    o, c = faces_from_lists(F)
    for levels in (1, 2):
        check_peers(V, o, c, levels)
        out = loop(V, o, c, levels)[0]
        # Loop's weights are positive: refined points stay inside the input's bounding box
        assert np.all(out >= V.min(0) - 1e-15) and np.all(out <= V.max(0) + 1e-15)


def test_needle_and_zero_area_triangles():
    V, o, c = meshes.icosphere(1)
    W = V.copy()
    t = c.reshape(-1, 3)
    W[t[0, 1]] = W[t[0, 0]] + 1e-13 * (W[t[0, 2]] - W[t[0, 0]])  # a needle
    W[t[5, 2]] = 0.5 * (W[t[5, 0]] + W[t[5, 1]])                # zero area (collinear)
    for levels in (1, 2):
        out = loop(W, o, c, levels)[0]
        assert np.isfinite(out).all()
        np.testing.assert_allclose(loop(W, o, c, levels, beta="WARREN")[0][: len(W)],
                                   igl_loop(W, t, levels)[: len(W)], atol=1e-14)


@pytest.mark.parametrize("scale", [1e-9, 1e9])
def test_scale_invariance(scale):
    V, o, c = _shape("loop_xord_interior")
    ref = loop(V, o, c, 2, limit=True)[0]
    out = loop(V * scale, o, c, 2, limit=True)[0]
    np.testing.assert_allclose(out / scale, ref, rtol=0, atol=1e-14 * diagonal(V))


@pytest.mark.parametrize("name", NONMANIFOLD)
def test_non_manifold_edges_are_sharp(name):
    V, o, c = _shape(name)
    topo = Topology(len(V), o, c)
    out = loop(V, o, c, 2)[0]
    assert np.isfinite(out).all()
    nm = np.flatnonzero(topo.edge_face_count > 2)
    out1 = loop(V, o, c, 1)[0]
    # points of non-manifold (and boundary) edges are midpoints: those edges are creases
    np.testing.assert_allclose(out1[len(V) + nm], V[topo.edges[nm]].mean(1), atol=1e-15)


@pytest.mark.parametrize("name", CLOSED + OPEN + NONMANIFOLD)
def test_local_limit_offsets_equal_the_assembled_masks(name, ring_sums):
    # the error figure's fast path (summed over corners) against the CSR of the same limit masks,
    # its ring sums in C (advgfx_ls_ring_offsets) and in numpy
    from addon.geometry.subdivision.loop import _limit_offsets, _limit_operator
    V, o, c = _shape(name)
    ref = loop_refinement(len(V), o, c, 2, cache=False)
    X = ref.apply(V)
    x = ref.extra
    args = (x["topology"], x["edge_sharpness"], x["vertex_sharpness"], x["beta"])
    want = _limit_operator(*args) @ X - X
    scale = max(float(np.ptp(V, axis=0).max()), 1.0)
    assert np.abs(_limit_offsets(*args, x["manifold"], X) - want).max() <= 1e-12 * scale


@pytest.mark.parametrize("name", CLOSED + OPEN + NONMANIFOLD)
@pytest.mark.parametrize("beta", ["LOOP", "WARREN"])
def test_limit_error_is_the_largest_local_offset_bit_for_bit(name, beta, ring_sums):
    # the error figure (its clean vertices' largest offset in one C pass, the others' rows laid
    # out alone) is the largest row length of the whole local offsets, the same float, with the
    # C library and without
    from addon.geometry.mesh.bounds import largest_row_norm
    from addon.geometry.subdivision.loop import _limit_offsets
    V, o, c = _shape(name)
    ref = loop_refinement(len(V), o, c, 2, beta, cache=False)
    X = ref.apply(V)
    x = ref.extra
    D = _limit_offsets(x["topology"], x["edge_sharpness"], x["vertex_sharpness"], beta, x["manifold"], X)
    assert limit_error(X, ref, 1.0) == largest_row_norm(D)
