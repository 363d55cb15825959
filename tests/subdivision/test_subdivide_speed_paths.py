"""The fast paths of the refinement operators agree with the CSR reference.

``Refinement.apply`` runs Catmull-Clark through structured numpy stencils (face points by face
means, vertex and edge points by ``bincount`` and gathers, other rules from exact CSR rows);
``Refinement.apply_operators`` runs the same levels through the CSR operators. Both must agree to
1e-12 relative on every OpenSubdiv shape (creases, boundaries, non-manifold, n-gons, poles),
both boundary modes, levels 1-3, any number of value columns, at extreme scales, and on
degenerate meshes. The CSR matrices themselves are checked against Blender in
test_catmull_clark.py.
"""

import glob
import os

import numpy as np
import pytest

from addon.geometry.subdivision import sparse
from addon.geometry.subdivision.catmull_clark import catmull_clark_refinement
from addon.geometry.subdivision.refine import use_stencils
from addon.geometry.subdivision.sparse import CSR
from addon.geometry.mesh.topology import Topology, faces_from_lists

from tests import meshes

SHAPES = str(meshes.OPENSUBDIV)
ALL_SHAPES = sorted(os.path.basename(p)[:-4] for p in glob.glob(f"{SHAPES}/catmark_*.obj"))
REL = 1e-12


pytestmark = pytest.mark.usefixtures("numpy_only", "native_or_not")


@pytest.fixture(params=["native", "numpy"])
def native_or_not(request):
    """Every check twice: through the native kernels (the advgfx_native wheel; skipped where
    it is not installed) and through the numpy stencils."""
    from addon.geometry import native

    if request.param == "native" and not native.available():
        pytest.skip("advgfx_native is not installed here")
    old = native.use_native(request.param == "native")
    yield request.param
    native.use_native(old)


def load_shape(name):
    m, _, ec, vc = meshes.tagged_shape(name)
    return m.V, m.offsets, m.corners, ec, vc


assert_rel = meshes.assert_rel


def check_paths(V, offsets, corners, levels, **options):
    ref = catmull_clark_refinement(len(V), offsets, corners, levels, cache=False, **options)
    assert ref.stencils is not None and len(ref.stencils) == levels
    # level by level: the stencil against its own CSR
    X = np.column_stack([V, np.random.default_rng(levels).normal(size=(len(V), 2))])
    for st, op in zip(ref.stencils, ref.ops.ops):
        assert st.shape == op.shape
        assert_rel(st.apply_columns(np.ascontiguousarray(X.T)).T, op @ X)
        X = op @ X
    # whole chain, positions and a 1-D attribute
    assert_rel(ref.apply(V), ref.apply_operators(V))
    assert_rel(ref.apply(V[:, 1]), ref.apply_operators(V[:, 1]))
    # level by level in the row-major native form, where it runs
    from addon.geometry import native
    if native.available():
        X = np.column_stack([V, np.random.default_rng(levels).normal(size=(len(V), 2))])
        for st, op in zip(ref.stencils, ref.ops.ops):
            out = np.full(op.shape[:1] + (X.shape[1],), np.nan)
            assert_rel(st.apply_rows(np.ascontiguousarray(X), out), op @ X)
            X = op @ X
    return ref


@pytest.mark.parametrize("boundary", ["ALL", "PRESERVE_CORNERS"])
@pytest.mark.parametrize("name", ALL_SHAPES)
def test_stencils_equal_csr_on_every_shape(name, boundary):
    V, offsets, corners, ec, vc = load_shape(name)
    levels = 3 if len(corners) < 400 else 2
    check_paths(V, offsets, corners, levels, edge_crease=ec, vertex_crease=vc, boundary=boundary)


@pytest.mark.parametrize("make", [
    lambda: meshes.cube(),
    lambda: meshes.prism(40),                       # 40-gons
    lambda: meshes.tetrahedron(),                   # triangles, valence 3
    lambda: meshes.torus(12, 8, triangles=True),
    lambda: meshes.grid(5),                         # open boundary
    lambda: meshes.icosphere(1),
])
@pytest.mark.parametrize("levels", [1, 2, 3])
def test_stencils_equal_csr_on_generated_meshes(make, levels):
    check_paths(*make(), levels)


def test_stencils_with_limit_and_many_columns():
    V, offsets, corners, ec, vc = load_shape("catmark_cube_creases1")
    ref = catmull_clark_refinement(len(V), offsets, corners, 2, ec, vc, limit=True, cache=False)
    W = np.random.default_rng(3).random((len(V), 7))
    assert_rel(ref.apply(W), ref.apply_operators(W))
    assert_rel(ref.apply(W, limit=False), ref.apply_operators(W, limit=False))
    assert_rel(ref.apply(W)[:, 4], ref.apply(W[:, 4]))
    old = use_stencils(False)
    try:
        np.testing.assert_array_equal(ref.apply(W), ref.apply_operators(W))
    finally:
        use_stencils(old)


@pytest.mark.parametrize("scale", [1e-9, 1e9])
def test_stencils_at_extreme_scales(scale):
    V, offsets, corners, ec, vc = load_shape("catmark_xord_boundary")
    check_paths(V * scale + scale, offsets, corners, 2, edge_crease=ec, vertex_crease=vc)


def test_stencils_on_degenerate_meshes():
    # a pillow (two quads on the same four vertices: every vertex has valence 2), a face that
    # repeats a vertex, a loose vertex, and a zero-area quad
    pillow = ([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2, 3], [3, 2, 1, 0]])
    repeated = ([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 2, 2]], [[0, 1, 2, 1, 3]])
    flat = ([[0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 0, 0], [0, 1, 0]], [[0, 1, 2, 3], [0, 3, 4]])
    for V, faces in (pillow, repeated, flat):
        offsets, corners = faces_from_lists(faces)
        for levels in (1, 2):
            check_paths(np.asarray(V, float), offsets, corners, levels)


def test_native_path_is_taken_and_equals_numpy(native_or_not):
    from addon.geometry import native

    if native_or_not != "native":
        pytest.skip("the native half of the comparison")
    V, offsets, corners, ec, vc = load_shape("catmark_torus_creases1")
    ref = catmull_clark_refinement(len(V), offsets, corners, 2, ec, vc, limit=True, cache=False)
    W = np.random.default_rng(5).random((len(V), 4))
    calls = []
    original = native.cc_level
    native.cc_level = lambda *a: calls.append(1) or original(*a)
    try:
        fast = ref.apply(W)
    finally:
        native.cc_level = original
    assert len(calls) == 2
    native.use_native(False)
    slow = ref.apply(W)
    native.use_native(True)
    assert_rel(fast, slow)
    assert_rel(ref.apply(W, limit=False), ref.apply_operators(W, limit=False))


def test_row_assembled_operator_is_a_plain_matrix():
    V, offsets, corners, ec, vc = load_shape("catmark_nonquads")
    ref = catmull_clark_refinement(len(V), offsets, corners, 2, ec, vc, cache=False)
    for op in ref.ops.ops:
        dense = op.toarray()
        canon = op.sum_duplicates()
        np.testing.assert_allclose(canon.toarray(), dense, atol=1e-15)
        assert canon.nnz == np.count_nonzero(dense)
        rows = np.array([0, op.shape[0] - 1, 3, 3])
        np.testing.assert_array_equal(op.take_rows(rows).toarray(), dense[rows])
        X = np.random.default_rng(0).normal(size=(op.shape[1], 3))
        assert_rel(op.matmul_columns(np.ascontiguousarray(X.T)).T, dense @ X)
    np.testing.assert_allclose(ref.operator().toarray(),
                               ref.ops.ops[1].toarray() @ ref.ops.ops[0].toarray(), atol=1e-14)


def test_fans_by_walking_equal_the_general_count():
    from addon.geometry.subdivision.sharpness import _vertex_fans_by_walking

    tet = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    bowtie = tet + [[v if v == 0 else v + 3 for v in f] for f in tet]  # two tetrahedra, one apex
    fans = [[0, 1, 2], [0, 2, 3], [0, 4, 5], [0, 5, 6]]                  # two open fans at 0
    cases = [(7, *faces_from_lists(bowtie)), (7, *faces_from_lists(fans))]
    for name in ALL_SHAPES:
        V, offsets, corners, _, _ = load_shape(name)
        cases.append((len(V), offsets, corners))
    walked = 0
    for n, offsets, corners in cases:
        fast = Topology(n, offsets, corners)
        _vertex_fans_by_walking(fast)
        if "vertex_fans" in fast.__dict__:
            walked += 1
            np.testing.assert_array_equal(fast.vertex_fans, Topology(n, offsets, corners).vertex_fans)
    assert walked > len(cases) // 2
    bow = Topology(7, *faces_from_lists(bowtie))
    _vertex_fans_by_walking(bow)
    assert bow.vertex_fans[0] == 2 and not bow.is_manifold
