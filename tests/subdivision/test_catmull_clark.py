"""Catmull-Clark: scheme weights, the sparse operator, and Blender's Subdivision Surface modifier
as the oracle on the OpenSubdiv regression shapes and pymeshlab's sample meshes.

Measured against Blender 5.0.1 (float32 output):
- refined positions (use_limit_surface=False), levels 1-3, both boundary modes, with the shapes'
  creases: every catmark_* shape, manifold or not, agrees to < 1e-6 x bbox diagonal (typically
  2e-8..8e-7, the float32 rounding of Blender's result); the tolerance is 1e-5.
- crease mapping: OpenSubdiv sharpness = 10 * crease**2 (a linear 10 * crease fails by 5e-2).
- limit option vs use_limit_surface=True: Blender's result stops changing at quality 10; there the
  agreement is < 2e-7 x diagonal on regular, extraordinary (valence 3, 5, 8), boundary and
  semi-sharp shapes (at quality 3 extraordinary and creased regions differ by up to 2e-2).
"""

import importlib.util
import glob
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")  # bpy before anything that may load pymeshlab

from scipy.spatial import cKDTree  # noqa: E402

from addon.geometry.subdivision import sparse  # noqa: E402
from addon.geometry.subdivision.catmull_clark import (  # noqa: E402
    catmull_clark, catmull_clark_refinement, crease_to_sharpness, limit_error,
    smooth_limit_weights, smooth_vertex_weights, smooth_vertex_weights_quads, _child_topology)
from addon.geometry.subdivision.refine import refine_corner_values  # noqa: E402
from addon.geometry.subdivision.sparse import CSR, OperatorChain  # noqa: E402
from addon.geometry.mesh.topology import Topology, faces_from_lists  # noqa: E402

from tests import meshes  # noqa: E402
from tests.objio import read_obj  # noqa: E402

SHAPES = str(meshes.OPENSUBDIV)
ALL_SHAPES = sorted(os.path.basename(p)[:-4] for p in glob.glob(f"{SHAPES}/catmark_*.obj"))
LEVEL3_SHAPES = ["catmark_cube_creases1", "catmark_pole64", "catmark_nonman_edges",
                 "catmark_val2_interior", "catmark_edgenone", "catmark_xord_boundary",
                 "catmark_hole_test3", "catmark_nonquads", "catmark_nonman_quadpole8",
                 "catmark_torus_creases1"]
TOL = 1e-5


# -- fixtures ---------------------------------------------------------------------------------
def load_shape(name):
    """Shape with Blender crease values: sharpness s -> crease sqrt(s / 10) (inverse mapping)."""
    return meshes.tagged_shape(name)


def grid(nx, ny, z=None):
    """(nx x ny)-quad grid on [0, nx] x [0, ny]; z(x, y) optional height."""
    x, y = np.meshgrid(np.arange(nx + 1.0), np.arange(ny + 1.0), indexing="xy")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size) if z is None else z(x, y).ravel()], 1)
    i = np.arange(nx)[None, :] + (nx + 1) * np.arange(ny)[:, None]
    quads = np.stack([i, i + 1, i + nx + 2, i + nx + 1], -1).reshape(-1, 4)
    return V, *faces_from_lists(quads)


_BL = {"ready": False}


def blender_subsurf(V, offsets, corners, levels, edge_crease=None, vertex_crease=None,
                    boundary="ALL", limit=False, quality=3):
    """Blender's Subdivision Surface modifier; returns (float64 positions, face count)."""
    if not _BL["ready"]:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        _BL["ready"] = True
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob)
    for me in list(bpy.data.meshes):
        bpy.data.meshes.remove(me)
    faces = np.split(np.asarray(corners), np.asarray(offsets)[1:-1])
    mesh = bpy.data.meshes.new("m")
    mesh.from_pydata(np.asarray(V, dtype=np.float64).tolist(), [], [f.tolist() for f in faces])
    if edge_crease is not None:
        topo = Topology(len(V), offsets, corners)
        bl_edges = np.zeros(2 * len(mesh.edges), dtype=np.int32)
        mesh.edges.foreach_get("vertices", bl_edges)
        bl_edges = bl_edges.reshape(-1, 2)
        ours = topo.edge_index(bl_edges[:, 0], bl_edges[:, 1])
        attr = mesh.attributes.new("crease_edge", "FLOAT", "EDGE")
        attr.data.foreach_set("value", np.asarray(edge_crease, np.float32)[ours])
    if vertex_crease is not None:
        attr = mesh.attributes.new("crease_vert", "FLOAT", "POINT")
        attr.data.foreach_set("value", np.asarray(vertex_crease, np.float32))
    ob = bpy.data.objects.new("o", mesh)
    bpy.context.scene.collection.objects.link(ob)
    mod = ob.modifiers.new("subsurf", "SUBSURF")
    mod.subdivision_type = "CATMULL_CLARK"
    mod.levels = mod.render_levels = levels
    mod.use_limit_surface = limit
    mod.quality = quality
    mod.boundary_smooth = boundary
    mod.use_creases = True
    ev = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = ev.to_mesh()
    co = np.zeros(3 * len(me.vertices), dtype=np.float32)
    me.vertices.foreach_get("co", co)
    n_faces = len(me.polygons)
    ev.to_mesh_clear()
    return co.reshape(-1, 3).astype(np.float64), n_faces


def hausdorff(A, B):
    """Symmetric nearest-neighbour distance between two point sets."""
    return max(cKDTree(B).query(A)[0].max(), cKDTree(A).query(B)[0].max())


def diagonal(V):
    return float(np.linalg.norm(V.max(0) - V.min(0)))


# -- scheme weights ---------------------------------------------------------------------------
@pytest.mark.parametrize("n", [2, 3, 4, 5, 8, 64, 360])
def test_weights_are_affine_and_match_the_lecture_form(n):
    s, e, f = smooth_vertex_weights(n)
    assert s + n * e + n * f == pytest.approx(1.0)
    # on quads a face point is (v + two neighbours + diagonal) / 4
    qs, qe, qd = smooth_vertex_weights_quads(n)
    assert qs == pytest.approx(s + n * f / 4)
    assert qe == pytest.approx(e + 2 * f / 4)
    assert qd == pytest.approx(f / 4)
    assert (qs, qe, qd) == pytest.approx(((4 * n - 7) / (4 * n), 3 / (2 * n * n), 1 / (4 * n * n)))
    ls, le, ld = smooth_limit_weights(n)
    assert ls + n * (le + ld) == pytest.approx(1.0)


def test_regular_limit_weights_and_crease_mapping():
    assert smooth_limit_weights(4) == pytest.approx((4 / 9, 1 / 9, 1 / 36))
    assert crease_to_sharpness([0.0, 0.5, 1.0, 2.0]) == pytest.approx([0.0, 2.5, 10.0, 10.0])


# -- the sparse operator ----------------------------------------------------------------------
def test_csr_products_compose_and_agree_with_dense():
    rng = np.random.default_rng(1)
    A = CSR.from_coo(rng.integers(0, 7, 40), rng.integers(0, 5, 40), rng.normal(size=40), (7, 5))
    B = CSR.from_coo(rng.integers(0, 5, 30), rng.integers(0, 4, 30), rng.normal(size=30), (5, 4))
    X = rng.normal(size=(4, 3))
    old = sparse.use_scipy(False)
    try:
        np.testing.assert_allclose(A @ (B @ X), A.toarray() @ B.toarray() @ X, atol=1e-12)
        np.testing.assert_allclose((A @ B).toarray(), A.toarray() @ B.toarray(), atol=1e-12)
        np.testing.assert_allclose(OperatorChain([B, A]) @ X, (A @ B) @ X, atol=1e-12)
        np.testing.assert_allclose(A @ (B @ X[:, 0]), (A @ B).toarray() @ X[:, 0], atol=1e-12)
        empty_rows = CSR.from_coo([0], [0], [2.0], (3, 1))
        np.testing.assert_array_equal(empty_rows @ np.ones((1, 2)), [[2, 2], [0, 0], [0, 0]])
    finally:
        sparse.use_scipy(old)
    np.testing.assert_allclose(A @ (B @ X), A.toarray() @ B.toarray() @ X, atol=1e-12)


def test_operator_is_affine_cached_and_reusable():
    m, topo, ec, vc = load_shape("catmark_cube_creases1")
    ref = catmull_clark_refinement(len(m.V), m.offsets, m.corners, 3, ec, vc)
    for op in ref.ops.ops:
        np.testing.assert_allclose(op.row_sums(), 1.0, atol=1e-12)
    assert catmull_clark_refinement(len(m.V), m.offsets, m.corners, 3, ec, vc) is ref
    shift = np.array([1.0, -2.0, 3.0])
    np.testing.assert_allclose(ref.apply(m.V + shift), ref.apply(m.V) + shift, atol=1e-12)
    np.testing.assert_allclose(ref.operator() @ m.V, ref.apply(m.V), atol=1e-12)
    # colours / weights: any (n, k) float attribute uses the same operator
    W = np.random.default_rng(0).random((len(m.V), 5))
    np.testing.assert_allclose(ref.apply(W)[:, 2], ref.apply(W[:, 2]), atol=1e-12)


@pytest.mark.parametrize("name", ["catmark_nonquads", "catmark_pole64", "catmark_fan",
                                  "catmark_nonman_edges", "catmark_flap"])
def test_child_edges_derived_from_parent_equal_sorting(name):
    m, topo, _, _ = load_shape(name)
    child = _child_topology(topo)
    slow = Topology(child.n_verts, child.offsets, child.corners)
    np.testing.assert_array_equal(child.edges, slow.edges)
    np.testing.assert_array_equal(child.corner_edge, slow.corner_edge)


def test_face_parent_and_counts():
    m, topo, _, _ = load_shape("catmark_nonquads")
    V1, off, cor, parent = catmull_clark(m.V, m.offsets, m.corners, levels=2)
    sizes = np.diff(m.offsets)
    np.testing.assert_array_equal(np.bincount(parent, minlength=len(sizes)), 4 * sizes)
    n1 = len(m.V) + topo.n_edges + topo.n_faces             # V' = V + E + F
    e1, f1 = 2 * topo.n_edges + topo.n_corners, topo.n_corners  # E' = 2E + C, F' = C
    assert len(V1) == n1 + e1 + f1
    assert np.all(np.diff(off) == 4)


# -- Blender oracle ---------------------------------------------------------------------------
def _compare(name, levels, boundary):
    m, topo, ec, vc = load_shape(name)
    B, n_faces = blender_subsurf(m.V, m.offsets, m.corners, levels, ec, vc, boundary)
    ref = catmull_clark_refinement(len(m.V), m.offsets, m.corners, levels, ec, vc, boundary)
    A = ref.apply(m.V)
    assert np.isfinite(A).all()
    assert ref.n_faces == n_faces
    if topo.is_manifold or name == "catmark_nonman_verts":
        assert len(A) == len(B)
    # Blender's result keeps coincident duplicates where a face repeats a vertex; compare the
    # point sets
    return hausdorff(A, B) / diagonal(m.V)


@pytest.mark.parametrize("boundary", ["ALL", "PRESERVE_CORNERS"])
@pytest.mark.parametrize("name", ALL_SHAPES)
def test_matches_blender_levels_1_2(name, boundary):
    for levels in (1, 2):
        assert _compare(name, levels, boundary) < TOL


@pytest.mark.parametrize("boundary", ["ALL", "PRESERVE_CORNERS"])
@pytest.mark.parametrize("name", LEVEL3_SHAPES)
def test_matches_blender_level_3(name, boundary):
    assert _compare(name, 3, boundary) < TOL


def test_level_1_vertex_order_is_blenders():
    """Blender orders input vertices, then its edges, then faces; ours uses Topology.edges."""
    m, topo, ec, vc = load_shape("catmark_xord_boundary")
    B, _ = blender_subsurf(m.V, m.offsets, m.corners, 1, ec, vc)
    A = catmull_clark(m.V, m.offsets, m.corners, 1, ec, vc)[0]
    me = bpy.data.objects["o"].data
    be = np.zeros(2 * len(me.edges), dtype=np.int32)
    me.edges.foreach_get("vertices", be)
    be = be.reshape(-1, 2)
    n, E = len(m.V), topo.n_edges
    order = np.concatenate([np.arange(n), n + topo.edge_index(be[:, 0], be[:, 1]),
                            n + E + np.arange(topo.n_faces)])
    assert np.abs(A[order] - B).max() / diagonal(m.V) < TOL


def _sample_mesh(name):
    root = os.path.dirname(importlib.util.find_spec("pymeshlab").origin)
    m = read_obj(os.path.join(root, "tests", "sample_meshes", name))
    keep = np.diff(m.offsets) >= 3
    if not keep.all():  # drop malformed faces, if any
        faces = [m.corners[a:b] for a, b, k in zip(m.offsets[:-1], m.offsets[1:], keep) if k]
        m.offsets, m.corners = faces_from_lists(faces)
    return m


@pytest.mark.parametrize("name,levels", [("cube.obj", 3), ("cow.obj", 2), ("airplane.obj", 1),
                                         ("bunny10k_textured.obj", 1)])
def test_pymeshlab_samples_match_blender(name, levels):
    m = _sample_mesh(name)
    for boundary in ("ALL", "PRESERVE_CORNERS"):
        B, n_faces = blender_subsurf(m.V, m.offsets, m.corners, levels, boundary=boundary)
        ref = catmull_clark_refinement(len(m.V), m.offsets, m.corners, levels, boundary=boundary)
        A = ref.apply(m.V)
        assert ref.n_faces == n_faces
        assert hausdorff(A, B) / diagonal(m.V) < TOL


def test_crease_mapping_is_ten_crease_squared():
    """A linear mapping (sharpness 10 c) would make c = 0.5 sharp for 5 levels, not 2.5."""
    m, topo, _, _ = load_shape("catmark_cube")
    ec = np.zeros(topo.n_edges)
    ec[[0, 3, 5]] = 0.5
    vc = np.zeros(len(m.V))
    vc[[0, 4]] = 0.3
    B, _ = blender_subsurf(m.V, m.offsets, m.corners, 3, ec, vc)
    ours = catmull_clark(m.V, m.offsets, m.corners, 3, ec, vc)[0]
    linear = catmull_clark(m.V, m.offsets, m.corners, 3, np.sqrt(ec), np.sqrt(vc))[0]
    assert hausdorff(ours, B) / diagonal(m.V) < TOL
    assert hausdorff(linear, B) / diagonal(m.V) > 1e-2


# -- limit surface ----------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["catmark_torus", "catmark_pole8", "catmark_xord_interior",
                                  "catmark_edgeonly", "catmark_cube_creases1"])
def test_limit_matches_blender_limit_mode(name):
    m, topo, ec, vc = load_shape(name)
    ref = catmull_clark_refinement(len(m.V), m.offsets, m.corners, 2, ec, vc, limit=True)
    # quality 10: Blender's result has stopped changing (quality 6 still differs by 7e-6
    # near extraordinary vertices)
    B, _ = blender_subsurf(m.V, m.offsets, m.corners, 2, ec, vc, limit=True, quality=10)
    assert hausdorff(ref.apply(m.V), B) / diagonal(m.V) < 1e-6


def test_limit_error_decays_four_times_per_level():
    m, _, _, _ = load_shape("catmark_torus")  # all vertices regular
    errs = []
    for levels in (1, 2, 3, 4):
        ref = catmull_clark_refinement(len(m.V), m.offsets, m.corners, levels)
        errs.append(limit_error(ref.apply(m.V), ref, diagonal(m.V)))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 3.5) & (ratios < 4.5)), ratios
    with pytest.raises(ValueError):
        catmull_clark_refinement(len(m.V), m.offsets, m.corners, 0, limit=True)


# -- face-corner data -------------------------------------------------------------------------
def test_uvs_refine_on_their_own_topology():
    V, off, cor = grid(4, 3)
    uv = V[cor, :2] / 4.0
    # cut the map along x = 2: the right island moves to u + 1, a seam
    face_right = np.add.reduceat(V[cor, 0], off[:-1]) / 4 > 2
    uv[np.repeat(face_right, 4), 0] += 1.0
    ref = catmull_clark_refinement(len(V), off, cor, 2)
    # island corners pinned (PRESERVE_CORNERS), so the seam curve depends on the seam alone
    out = refine_corner_values(catmull_clark_refinement, off, cor, uv, levels=2,
                               boundary="PRESERVE_CORNERS")
    right = np.repeat(face_right[ref.face_parent], 4)
    P = ref.apply(V)
    on_seam = np.abs(P[ref.corners, 0] - 2.0) < 1e-12
    # per refined vertex and island the corners agree (no tearing inside an island) ...
    for side in (right, ~right):
        key = ref.corners[side]
        spread = np.zeros((ref.n_verts, 2))
        np.maximum.at(spread, key, out[side])
        low = np.full((ref.n_verts, 2), np.inf)
        np.minimum.at(low, key, out[side])
        assert np.abs((spread - low)[np.unique(key)]).max() < 1e-12
    # ... and across the seam the two islands keep the offset exactly: the seam stays a seam
    left_at = np.zeros((ref.n_verts, 2))
    left_at[ref.corners[on_seam & ~right]] = out[on_seam & ~right]
    d = out[on_seam & right] - left_at[ref.corners[on_seam & right]]
    np.testing.assert_allclose(d, np.tile([1.0, 0.0], (len(d), 1)), atol=1e-12)
    assert len(d) > 0


# -- stability --------------------------------------------------------------------------------
@pytest.mark.parametrize("scale", [1e-9, 1e9])
def test_scale_invariance(scale):
    m, topo, ec, vc = load_shape("catmark_xord_boundary")
    A = catmull_clark(m.V, m.offsets, m.corners, 2, ec, vc)[0]
    As = catmull_clark(m.V * scale, m.offsets, m.corners, 2, ec, vc)[0]
    assert np.abs(As / scale - A).max() < 1e-12 * diagonal(m.V)


def test_degenerate_faces_and_duplicate_vertices():
    V, off, cor = grid(3, 3)
    V[6] = V[5]                                # a zero-length edge
    V[10, 0] = V[9, 0] + 1e-12                 # needle faces
    V = np.vstack([V, V[5]])                   # a duplicate of vertex 5 that no face uses
    off, cor = faces_from_lists(np.split(cor, off[1:-1]) + [np.array([12, 13, 14])])
    # the extra triangle has zero area (its corners are collinear)
    for levels in (1, 3):
        out = catmull_clark(V, off, cor, levels)[0]
        assert np.isfinite(out).all()
        B, _ = blender_subsurf(V, off, cor, levels)
        assert hausdorff(out, B) / diagonal(V) < TOL


def test_valence_360_pole():
    k = 360
    t = 2 * np.pi * np.arange(k) / k
    ring1 = np.stack([np.cos(t), np.sin(t), np.zeros(k)], 1)
    ring2 = 2 * ring1 + [0, 0, 0.3]
    V = np.vstack([[0, 0, 1.0], ring1, ring2])
    i = np.arange(k)
    j = (i + 1) % k
    quads = np.stack([np.zeros(k, int), 1 + i, 1 + k + i, 1 + j], 1)  # a fan of quads
    off, cor = faces_from_lists(quads)
    out = catmull_clark(V, off, cor, 2)[0]
    B, _ = blender_subsurf(V, off, cor, 2)
    assert np.isfinite(out).all()
    assert hausdorff(out, B) / diagonal(V) < TOL
    # a 360-gon refines as well
    off, cor = faces_from_lists([np.arange(1, k + 1)])
    out = catmull_clark(V, off, cor, 2)[0]
    B, _ = blender_subsurf(V, off, cor, 2)
    assert hausdorff(out, B) / diagonal(V) < TOL


def test_bad_input_is_refused():
    V, off, cor = grid(2, 2)
    V[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        catmull_clark(V, off, cor, 1)
    V[3, 1] = 0
    with pytest.raises(ValueError):
        catmull_clark(V, off, cor, 1, edge_crease=np.zeros(3))
    with pytest.raises(ValueError):
        catmull_clark(V, off, cor, 1, boundary="SMOOTH")
    with pytest.raises(ValueError):
        catmull_clark(V[:4], off, cor, 1)


@pytest.mark.parametrize("name", ALL_SHAPES)
def test_local_limit_offsets_equal_the_assembled_masks(name, ring_sums):
    # the error figure's fast path (summed over corners) against the CSR of the same limit masks,
    # its ring sums in C (advgfx_ls_ring_offsets) and in numpy
    from addon.geometry.subdivision.catmull_clark import _limit_offsets, _limit_operator
    m, topo, ec, vc = load_shape(name)
    ref = catmull_clark_refinement(len(m.V), m.offsets, m.corners, 2, ec, vc, cache=False)
    X = ref.apply(m.V)
    x = ref.extra
    want = _limit_operator(x["topology"], x["edge_sharpness"], x["vertex_sharpness"]) @ X - X
    assert np.abs(_limit_offsets(ref, X) - want).max() <= 1e-12 * max(diagonal(m.V), 1.0)


def test_corner_welding_matches_numpys_unique_rows():
    # value vertices: corners sharing a vertex and an equal value (seams, repeated values,
    # a vertex whose first corner is on the seam) partition the corners as np.unique would
    from addon.geometry.subdivision.refine import corner_topology
    V, off, cor = grid(5, 4)
    rng = np.random.default_rng(4)
    uv = np.round(V[cor, :2] + rng.integers(0, 3, (len(cor), 1)) * (rng.random((len(cor), 1)) < 0.2), 6)
    zero = np.flatnonzero(uv.ravel() == 0)[::2]
    uv.reshape(-1)[zero] = -0.0               # -0.0 welds with 0.0, as numpy compares them
    assert zero.size and np.signbit(uv).any()
    values, index, _ = corner_topology(off, cor, uv)
    _, want = np.unique(np.column_stack([cor, uv + 0.0]), axis=0, return_inverse=True)
    same = want.ravel()[:, None] == want.ravel()[None, :]
    assert np.array_equal(index[:, None] == index[None, :], same)
    assert np.array_equal(values[index], uv + 0.0) and len(values) == want.max() + 1
