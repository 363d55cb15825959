"""The fast paths of Loop (and Butterfly) subdivision agree with their references.

``Refinement.apply`` runs Loop through numpy-only stencils (edge points from four gathers, vertex
points from two ``bincount``s over the edges, other rules from the exact CSR rows);
``Refinement.apply_operators`` runs the same levels through the CSR operators. Both must agree
to 1e-12 relative on every ``loop_*`` shape (creases and corners from the OBJ tags, boundaries,
non-manifold edges and vertices, quads triangulated), both boundary modes, levels 1-3, with and
without the limit step, at extreme scales and on degenerate meshes. The topology shortcuts
(radix sorts, edges derived from the parent, the last level's edges derived on demand) must give
exactly what :class:`Topology` computes. The CSR operators themselves are checked against
pymeshlab, trimesh and igl in test_loop.py.
"""

import glob
import itertools
import os

import numpy as np
import pytest

from addon.geometry.subdivision import sparse
from addon.geometry.subdivision.butterfly import butterfly_refinement
from addon.geometry.subdivision.loop import loop_refinement
from addon.geometry.subdivision.triangles import radix_argsort, triangle_topology
from addon.geometry.subdivision.refine import use_stencils
from addon.geometry.mesh.topology import Topology, faces_from_lists

from tests import meshes

SHAPES = str(meshes.OPENSUBDIV)
ALL_SHAPES = sorted(os.path.basename(p)[:-4] for p in glob.glob(f"{SHAPES}/loop_*.obj"))
REL = 1e-12


pytestmark = pytest.mark.usefixtures("numpy_only")


def load_shape(name):
    m, _, ec, vc = meshes.tagged_shape(name)
    return m.V, m.offsets, m.corners, ec, vc


assert_rel = meshes.assert_rel


def check_paths(ref, V):
    """Every level's stencil against its own CSR, then the whole chain (and the limit)."""
    assert ref.stencils is not None and len(ref.stencils) == len(ref.ops.ops)
    X = np.column_stack([V, np.random.default_rng(len(V)).normal(size=(len(V), 2))])
    for st, op in zip(ref.stencils, ref.ops.ops):
        assert st.shape == op.shape
        assert_rel(st.apply_columns(np.ascontiguousarray(X.T)).T, op @ X)
        X = op @ X
    for limit in (False, True) if ref.limit_op is not None else (False,):
        assert_rel(ref.apply(V, limit=limit), ref.apply_operators(V, limit=limit))
        assert_rel(ref.apply(V[:, 1], limit=limit), ref.apply_operators(V[:, 1], limit=limit))


def check_topology(topo):
    """A derived or shortcut topology equals the one :class:`Topology` computes itself."""
    fresh = Topology(topo.n_verts, topo.offsets, topo.corners)
    np.testing.assert_array_equal(topo.edges, fresh.edges)
    np.testing.assert_array_equal(topo.corner_edge, fresh.corner_edge)
    assert topo.n_edges == fresh.n_edges
    np.testing.assert_array_equal(topo.edge_face_count, fresh.edge_face_count)
    for a, b in zip(topo.edge_corners, fresh.edge_corners):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(topo.vertex_fans, fresh.vertex_fans)


@pytest.mark.parametrize("name", ALL_SHAPES)
def test_stencils_equal_csr_on_every_shape(name):
    V, offsets, corners, ec, vc = load_shape(name)
    tri = bool(np.all(np.diff(offsets) == 3))
    for levels in (1, 2, 3):
        for boundary, limit in (("ALL", False), ("PRESERVE_CORNERS", True)):
            for beta in ("LOOP", "WARREN"):
                ref = loop_refinement(len(V), offsets, corners, levels, beta, ec, vc, boundary,
                                      limit, triangulate=not tri, cache=False)
                check_paths(ref, V)
            check_topology(ref.extra["topology"])
        # without creases, the last level's edges are derived on demand
        ref = loop_refinement(len(V), offsets, corners, levels, triangulate=not tri, cache=False)
        check_paths(ref, V)
        check_topology(ref.extra["topology"])


@pytest.mark.parametrize("make", [
    lambda: meshes.tetrahedron(),                   # valence 3
    lambda: meshes.torus(12, 8, triangles=True),    # all regular
    lambda: meshes.icosphere(2),
    lambda: _triangulated(meshes.grid(5)),          # open boundary
])
def test_stencils_equal_csr_on_generated_meshes(make):
    V, offsets, corners = make()
    for levels in (1, 2, 3):
        ref = loop_refinement(len(V), offsets, corners, levels, cache=False)
        check_paths(ref, V)
        check_topology(ref.extra["topology"])


def _triangulated(mesh):
    from addon.geometry.subdivision.triangles import triangulate_faces

    V, offsets, corners = mesh
    tris, _ = triangulate_faces(offsets, corners)
    return (V, *faces_from_lists(tris))


def test_stencils_with_limit_many_columns_and_switch():
    V, offsets, corners, ec, vc = load_shape("loop_cube_creases1")
    ref = loop_refinement(len(V), offsets, corners, 2, edge_crease=ec, vertex_crease=vc,
                          limit=True, cache=False)
    W = np.random.default_rng(3).random((len(V), 7))
    assert_rel(ref.apply(W), ref.apply_operators(W))
    assert_rel(ref.apply(W, limit=False), ref.apply_operators(W, limit=False))
    assert_rel(ref.apply(W)[:, 4], ref.apply(W[:, 4]))
    assert ref.stencil_nbytes > 0
    old = use_stencils(False)
    try:
        np.testing.assert_array_equal(ref.apply(W), ref.apply_operators(W))
    finally:
        use_stencils(old)


@pytest.mark.parametrize("scale", [1e-9, 1e9])
def test_stencils_at_extreme_scales(scale):
    V, offsets, corners, ec, vc = load_shape("loop_xord_boundary")
    ref = loop_refinement(len(V), offsets, corners, 2, edge_crease=ec, vertex_crease=vc, cache=False)
    check_paths(ref, V * scale + scale)


def test_stencils_on_degenerate_meshes():
    # a pillow (two triangles on the same three vertices: valence 2), a triangle repeating a
    # vertex, a loose vertex, a zero-area triangle, and two fans meeting at one vertex
    pillow = ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2], [2, 1, 0]])
    repeated = ([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 2, 2]], [[0, 1, 1], [0, 2, 3]])
    flat = ([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    bowtie = ([[0, 0, 0], [1, 0, 0], [1, 1, 0], [-1, 0, 0], [-1, -1, 0]], [[0, 1, 2], [0, 3, 4]])
    for V, faces in (pillow, repeated, flat, bowtie):
        offsets, corners = faces_from_lists(faces)
        V = np.asarray(V, float)
        for levels in (1, 2):
            ref = loop_refinement(len(V), offsets, corners, levels, cache=False)
            check_paths(ref, V)
            check_topology(ref.extra["topology"])


def test_radix_argsort_is_a_stable_argsort():
    rng = np.random.default_rng(0)
    for bound in (1, 2, 300, 2 ** 16, 2 ** 16 + 1, 2 ** 33, 2 ** 62):
        keys = rng.integers(0, bound, 5000)
        np.testing.assert_array_equal(radix_argsort(keys, bound), np.argsort(keys, kind="stable"))
    keys = np.repeat(np.arange(7), 300)[::-1].copy()          # many ties
    np.testing.assert_array_equal(radix_argsort(keys, 7), np.argsort(keys, kind="stable"))
    assert radix_argsort(np.zeros(0, np.int64), 10).size == 0


def test_triangle_topology_equals_the_general_one():
    cases = [meshes.icosphere(2), meshes.torus(6, 5, triangles=True), meshes.tetrahedron()]
    for name in ALL_SHAPES:
        V, offsets, corners, _, _ = load_shape(name)
        if np.all(np.diff(offsets) == 3):
            cases.append((V, offsets, corners))
    for V, offsets, corners in cases:
        topo, parent = triangle_topology(len(V), offsets, corners)
        assert parent is None
        check_topology(topo)


@pytest.mark.parametrize("rules", ["MODIFIED", "CLASSIC"])
def test_butterfly_stencils_equal_csr(rules):
    done = 0
    for name in ALL_SHAPES:
        V, offsets, corners, _, _ = load_shape(name)
        tri = bool(np.all(np.diff(offsets) == 3))
        try:
            ref = butterfly_refinement(len(V), offsets, corners, 3, rules=rules,
                                       triangulate=not tri, cache=False)
        except ValueError:      # non-manifold input is refused
            continue
        if ref.stencils is not None:
            check_paths(ref, V)
            done += 1
        check_topology(ref.extra["topology"])
    V, offsets, corners = meshes.icosphere(2)
    ref = butterfly_refinement(len(V), offsets, corners, 2, rules=rules, cache=False)
    check_paths(ref, V)
    np.testing.assert_array_equal(ref.apply(V)[: len(V)], V)   # interpolating, bit for bit
    assert done >= 10


def test_lazy_split_knows_its_degrees_and_corner_counts():
    # a lazily split level's vertex degrees and corner counts, taken from the parent's, are
    # those of a topology that sorts the child's own corners (before and after its edges are
    # derived; with and without the parent's corner counts known)
    from addon.geometry.subdivision.triangles import split_topology, triangulate_faces

    V, offsets, corners = meshes.grid(4)
    tris, _ = triangulate_faces(offsets, corners)
    cases = [meshes.icosphere(2), meshes.torus(6, 5, triangles=True),
             (V, np.arange(0, tris.size + 1, 3), tris.ravel())]
    for (V, offsets, corners), known in itertools.product(cases, (False, True)):
        topo, _ = triangle_topology(len(V), offsets, corners)
        if known:
            topo.vertex_corner_count
        for derive_first in (False, True):
            child = split_topology(topo, lazy=True)
            if derive_first:
                child.edges
            oracle = Topology(child.n_verts, child.offsets, child.corners)
            np.testing.assert_array_equal(child.vertex_degree, oracle.vertex_degree)
            np.testing.assert_array_equal(child.vertex_corner_count,
                                          np.bincount(child.corners, minlength=child.n_verts))


@pytest.mark.parametrize("name", ALL_SHAPES)
def test_fix_rows_alone_are_the_whole_operators_rows(name):
    # without an assembled operator a level lays out only its stencil's fix rows: the very
    # rows (entries, weights, order) the whole CSR gives through take_rows
    from addon.geometry.subdivision.loop import _refine_level
    from addon.geometry.subdivision.sharpness import crease_to_sharpness, sharpen_topological

    V, offsets, corners, ec, vc = load_shape(name)
    if not np.all(np.diff(offsets) == 3):
        return
    topo, _ = triangle_topology(len(V), offsets, corners)
    es = crease_to_sharpness(ec) if ec is not None else np.zeros(topo.n_edges)
    vs = crease_to_sharpness(vc) if vc is not None else np.zeros(len(V))
    for boundary in ("ALL", "PRESERVE_CORNERS"):
        e, v = sharpen_topological(topo, es, vs, boundary)
        for beta in ("LOOP", "WARREN"):
            whole = _refine_level(topo, e, v, beta, csr=True)[4].fix
            alone = _refine_level(topo, e, v, beta, csr=False)[4].fix
            assert whole.shape == alone.shape
            for field in ("indptr", "indices", "data"):
                np.testing.assert_array_equal(getattr(whole, field), getattr(alone, field))
