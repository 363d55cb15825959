"""Tests of the discrete curvature kernel and the diverging colour map (no bpy needed).

Meshes: the OpenSubdiv regression shapes, pymeshlab's sample meshes, and small generated
fixtures with analytic curvature (UV sphere, icosphere, torus, cube, tetrahedron).
"""

import json

import numpy as np
import pytest

import meshes
from addon.geometry.colormap import diverging_colors, symmetric_limit
from addon.geometry.curvature import curvature
from addon.geometry.mesh.topology import Topology, faces_from_lists

try:  # bpy before pymeshlab in one process (both ship Embree); conftest does this too
    import bpy  # noqa: F401
except ImportError:
    pass

OPENSUBDIV = meshes.shared_obj_paths()


# -- fixtures (the shared ones are in tests/meshes.py) ----------------------------------------
def torus(nu, nv, R=1.0, r=0.4, triangles=False):
    """``meshes.torus`` plus the tube angle ``v`` of each vertex."""
    V, offsets, corners = meshes.torus(nu, nv, R, r, triangles)
    v = np.arctan2(V[:, 2], np.hypot(V[:, 0], V[:, 1]) - R)
    return V, offsets, corners, v


def torus_K(v, R=1.0, r=0.4):
    return np.cos(v) / (r * (R + r * np.cos(v)))


def uv_sphere(segments, rings, radius=1.0):
    """Blender-style UV sphere: quads between latitude rings, triangle fans at the poles."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    V = radius * np.concatenate([[[0.0, 0, 1]], ring, [[0.0, 0, -1]]])
    i, j = np.meshgrid(np.arange(rings - 2), np.arange(segments), indexing="ij")
    j1 = (j + 1) % segments
    a, b = 1 + i * segments + j, 1 + i * segments + j1   # ring vertex (i, j) is 1 + i * segments + j
    quads = np.stack([a, a + segments, b + segments, b], -1).reshape(-1, 4)
    j = np.arange(segments)
    last = 1 + (rings - 2) * segments
    top = np.stack([np.zeros_like(j), 1 + j, 1 + (j + 1) % segments], -1)
    bottom = np.stack([np.full_like(j, len(V) - 1), last + (j + 1) % segments, last + j], -1)
    return (V, *faces_from_lists(list(top) + list(quads) + list(bottom)))


def load_pymeshlab(path):
    pymeshlab = pytest.importorskip("pymeshlab")
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(path))
    m = ms.current_mesh()
    return (m.vertex_matrix().astype(np.float64), *faces_from_lists(m.face_matrix().astype(np.int64)))


def fan_area(V, offsets, corners):
    """Reference total area, one fan triangle at a time."""
    total = 0.0
    for f in range(len(offsets) - 1):
        p = V[corners[offsets[f]:offsets[f + 1]]]
        for i in range(1, len(p) - 1):
            total += 0.5 * np.linalg.norm(np.cross(p[i] - p[0], p[i + 1] - p[0]))
    return total


# -- Gauss-Bonnet --------------------------------------------------------------------------
@pytest.mark.parametrize("path", OPENSUBDIV, ids=lambda p: p.name)
def test_gauss_bonnet_opensubdiv(path):
    V, offsets, corners = meshes.read_obj(path)
    res = curvature(V, offsets, corners)
    topo = Topology(len(V), offsets, corners)
    assert res.euler == len(V) - topo.n_edges + topo.n_faces
    assert abs(res.gauss_bonnet_residual) < 1e-9
    assert abs(res.angle_deficit.sum() - 2 * np.pi * res.euler) < 1e-9
    for name in ("angle_deficit", "gaussian_curvature", "area"):
        assert np.isfinite(getattr(res, name)).all()
    assert np.isclose(res.total_area, fan_area(V, offsets, corners), rtol=1e-12, atol=1e-15)
    assert res.degenerate_vertices == int(res.degenerate.sum())
    assert (res.gaussian_curvature[res.degenerate] == 0).all()


@pytest.mark.parametrize("path", meshes.pymeshlab_sample_paths(), ids=lambda p: p.name)
def test_gauss_bonnet_pymeshlab_samples(path):
    V, offsets, corners = load_pymeshlab(path)
    if len(offsets) == 1:
        pytest.skip("point cloud")
    res = curvature(V, offsets, corners)
    assert abs(res.gauss_bonnet_residual) < 1e-9
    assert np.isfinite(res.gaussian_curvature).all()


def test_cube_and_tetrahedron():
    res = curvature(*meshes.cube())
    np.testing.assert_allclose(res.angle_deficit, np.pi / 2, atol=1e-14)
    assert res.euler == 2 and not res.boundary.any()
    assert np.isclose(res.total_area, 6.0)
    res = curvature(*meshes.tetrahedron())
    np.testing.assert_allclose(res.angle_deficit, np.pi, atol=1e-14)
    # regular tetrahedron: every vertex gets a third of three faces, whatever the area kind
    face = np.sqrt(3) / 4 * 8
    np.testing.assert_allclose(res.area, face, rtol=1e-14)
    np.testing.assert_allclose(res.gaussian_curvature, np.pi / face, rtol=1e-14)


def test_open_mesh_boundary_turning():
    # flat n x n vertex quad grid: interior deficit 0, boundary turning pi/2 at the 4 corners
    n = 5
    V, offsets, corners = meshes.grid(n, bump=0.0)
    res = curvature(V, offsets, corners)
    expected = np.zeros(n * n)
    expected[[0, n - 1, n * (n - 1), n * n - 1]] = np.pi / 2
    np.testing.assert_allclose(res.angle_deficit, expected, atol=1e-14)
    assert res.boundary.sum() == 4 * (n - 1) and res.euler == 1
    assert np.isclose(res.boundary_turning_sum, 2 * np.pi)
    assert res.min == res.max == res.p05 == res.p95 == 0.0  # interior vertices only


# -- oracles --------------------------------------------------------------------------------
def triangle_meshes():
    found = {"icosphere3": meshes.icosphere(3), "torus_tri": meshes.torus(24, 12, triangles=True),
             "tetrahedron": meshes.tetrahedron()}
    for path in OPENSUBDIV:
        V, offsets, corners = meshes.read_obj(path)
        topo = Topology(len(V), offsets, corners)
        if (np.diff(offsets) == 3).all() and topo.is_manifold and len(V) == len(np.unique(corners)):
            found[path.name] = (V, offsets, corners)
    return found


@pytest.mark.parametrize("name", sorted(triangle_meshes()))
def test_angle_deficit_and_area_match_igl(name):
    igl = pytest.importorskip("igl")
    V, offsets, corners = triangle_meshes()[name]
    F = corners.reshape(-1, 3)
    res = curvature(V, offsets, corners)
    ref = igl.gaussian_curvature(V, F) - np.where(res.boundary, np.pi, 0.0)  # igl uses 2*pi everywhere
    np.testing.assert_allclose(res.angle_deficit, ref, rtol=0, atol=1e-12)
    M = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI).diagonal()
    np.testing.assert_allclose(res.area, M, rtol=1e-12, atol=1e-15)
    bary = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_BARYCENTRIC).diagonal()
    np.testing.assert_allclose(curvature(V, offsets, corners, "BARYCENTRIC").area, bary, rtol=1e-12)


def test_at_least_as_accurate_as_igl():
    igl = pytest.importorskip("igl")
    V, offsets, corners = meshes.icosphere(6, radius=3.0)
    F = corners.reshape(-1, 3)
    ref = igl.gaussian_curvature(V, F) / igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI).diagonal()
    ours = np.abs(curvature(V, offsets, corners).gaussian_curvature * 9 - 1).max()
    theirs = np.abs(ref * 9 - 1).max()
    # both are the discretisation error (same Meyer area); they differ only by rounding
    assert ours <= theirs + 1e-9


def test_compare_pymeshlab():
    """Same mixed-area K as pymeshlab where its single precision is adequate (coarse mesh);
    on a fine mesh its float32 ``2*pi - sum`` cancels and ours is far more accurate."""
    pymeshlab = pytest.importorskip("pymeshlab")

    def meshlab_K(V, F):
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(V, F))
        ms.compute_scalar_by_discrete_curvature_per_vertex(curvaturetype="Gaussian Curvature")
        return ms.current_mesh().vertex_scalar_array()

    V, offsets, corners = meshes.icosphere(2, radius=2.0)
    K = curvature(V, offsets, corners).gaussian_curvature
    np.testing.assert_allclose(meshlab_K(V, corners.reshape(-1, 3)), K, rtol=1e-4)

    V, offsets, corners = meshes.icosphere(6)
    ours = np.abs(curvature(V, offsets, corners).gaussian_curvature - 1).max()
    theirs = np.abs(meshlab_K(V, corners.reshape(-1, 3)) - 1).max()
    print(f"\nicosphere level 6 max |K - 1|: ours {ours:.2e}, pymeshlab {theirs:.2e}")
    assert ours < theirs / 10


# -- convergence ------------------------------------------------------------------------------
def _report(title, rows):
    print(f"\n{title}\n| resolution | faces | max error |\n|---|---|---|")
    for label, faces, err in rows:
        print(f"| {label} | {faces} | {err:.3e} |")


def _assert_falling(rows, final):
    errs = [r[2] for r in rows]
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < final


def test_convergence_icosphere():
    r = 2.5
    rows = []
    for level in range(1, 6):
        V, offsets, corners = meshes.icosphere(level, r)
        K = curvature(V, offsets, corners).gaussian_curvature
        rows.append((f"level {level}", len(offsets) - 1, np.abs(K * r * r - 1).max()))
    _report(f"icosphere r = {r}: max |K r^2 - 1|", rows)
    _assert_falling(rows, 1e-3)


def test_convergence_uv_sphere():
    r = 0.5
    rows = []
    for n in (8, 16, 32, 64, 128):
        V, offsets, corners = uv_sphere(2 * n, n, r)
        res = curvature(V, offsets, corners)
        rows.append((f"{2 * n} x {n}", len(offsets) - 1, np.abs(res.gaussian_curvature * r * r - 1).max()))
    _report(f"UV sphere r = {r} (quads + pole triangles): max |K r^2 - 1|", rows)
    _assert_falling(rows, 1e-2)


@pytest.mark.parametrize("triangles", [False, True], ids=["quads", "triangles"])
def test_convergence_torus(triangles):
    R, r = 1.0, 0.4
    rows = []
    for n in (16, 32, 64, 128, 256):
        V, offsets, corners, v = torus(2 * n, n, R, r, triangles)
        K = curvature(V, offsets, corners).gaussian_curvature
        err = np.abs(K - torus_K(v, R, r)).max() / np.abs(torus_K(v, R, r)).max()
        rows.append((f"{2 * n} x {n}", len(offsets) - 1, err))
    _report(f"torus R = {R}, r = {r} ({'triangles' if triangles else 'quads'}): "
            "max |K - K_exact| / max |K_exact|", rows)
    _assert_falling(rows, 2e-3)


# -- invariance ---------------------------------------------------------------------------------
INVARIANCE_MESHES = {"icosphere": lambda: meshes.icosphere(3), "torus_quads": lambda: meshes.torus(20, 10),
                     "uv_sphere": lambda: uv_sphere(16, 8), "grid": lambda: meshes.grid(8),
                     "fvar_bound0": lambda: meshes.read_obj(meshes.OPENSUBDIV / "catmark_fvar_bound0.obj")}


@pytest.mark.parametrize("area", ["MIXED", "BARYCENTRIC"])
@pytest.mark.parametrize("name", sorted(INVARIANCE_MESHES))
def test_invariance(name, area):
    V, offsets, corners = INVARIANCE_MESHES[name]()
    base = curvature(V, offsets, corners, area)
    K0 = base.gaussian_curvature
    scale_K = np.abs(K0).max()
    for s in 10.0 ** np.arange(-9, 10, 3):
        res = curvature(V * s, offsets, corners, area)
        np.testing.assert_allclose(res.angle_deficit, base.angle_deficit, rtol=0, atol=1e-12)
        np.testing.assert_allclose(res.gaussian_curvature * s * s, K0, rtol=1e-9, atol=1e-12 * scale_K)
        assert abs(res.gauss_bonnet_residual) < 1e-9

    rng = np.random.default_rng(5)
    Qm, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    res = curvature(V @ Qm.T + [3.0, -2.0, 7.0], offsets, corners, area)
    np.testing.assert_allclose(res.angle_deficit, base.angle_deficit, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.gaussian_curvature, K0, rtol=1e-9, atol=1e-10 * scale_K)

    perm = rng.permutation(len(V))  # new vertex i is old vertex perm[i]
    inv = np.argsort(perm)
    res = curvature(V[perm], offsets, inv[corners], area)
    np.testing.assert_allclose(res.angle_deficit, base.angle_deficit[perm], rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.gaussian_curvature, K0[perm], rtol=1e-12, atol=1e-12 * scale_K)
    np.testing.assert_array_equal(res.boundary, base.boundary[perm])


# -- degenerate input -----------------------------------------------------------------------
def test_degenerate_input_no_nan_and_exact_gauss_bonnet():
    V = np.array([[0.0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0],
                  [1, 0, 0],            # 4: midpoint of edge 0-1, closed by a sliver (T-junction)
                  [1, -1, 0],           # 5
                  [2, 2, 0],            # 6: coincides with 2 (zero-length edge 2-6)
                  [3, 3, 3]])           # 7: isolated vertex
    faces = [[0, 1, 2, 3],              # square whose edge 0-1 has vertex 4 on it
             [1, 4, 0],                 # zero-area sliver: angles 0, pi, 0
             [0, 5, 4], [4, 5, 1],      # below the sliver
             [2, 6, 3],                 # zero-length edge 2-6
             [6, 6, 6]]                 # fully collapsed
    res = curvature(V, *faces_from_lists(faces))
    for name in ("angle_deficit", "gaussian_curvature", "area"):
        assert np.isfinite(getattr(res, name)).all()
    assert abs(res.gauss_bonnet_residual) < 1e-12
    assert res.degenerate_faces == 3
    assert res.degenerate[[6, 7]].all() and (res.gaussian_curvature[[6, 7]] == 0).all()
    assert res.degenerate_vertices == 2
    # the T-junction vertex is flat (the sliver's pi), not a +pi spike
    assert not res.boundary[4] and abs(res.angle_deficit[4]) < 1e-14 and res.area[4] > 0
    json.dumps(res.summary())


def test_bad_input():
    V, offsets, corners = meshes.tetrahedron()
    with pytest.raises(ValueError, match="area"):
        curvature(V, offsets, corners, area="VORONOI")
    Vn = V.copy()
    Vn[1, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        curvature(Vn, offsets, corners)
    with pytest.raises(ValueError):
        curvature(V[:, :2], offsets, corners)


def test_barycentric_is_a_third_of_fan_triangles():
    V, offsets, corners = uv_sphere(8, 4)
    res = curvature(V, offsets, corners, "BARYCENTRIC")
    expected = np.zeros(len(V))
    for f in range(len(offsets) - 1):
        ids = corners[offsets[f]:offsets[f + 1]]
        for i in range(1, len(ids) - 1):
            tri = ids[[0, i, i + 1]]
            a = 0.5 * np.linalg.norm(np.cross(V[tri[1]] - V[tri[0]], V[tri[2]] - V[tri[0]]))
            expected[tri] += a / 3
    np.testing.assert_allclose(res.area, expected, rtol=1e-13)
    assert np.isclose(curvature(V, offsets, corners, "mixed").total_area, res.total_area)


def test_summary_figures():
    V, offsets, corners, _ = torus(40, 20)
    res = curvature(V, offsets, corners)
    K = res.gaussian_curvature[res.interior]
    assert res.min == K.min() and res.max == K.max()
    assert res.min <= res.p05 <= res.p95 <= res.max
    assert np.isclose(res.p95, np.percentile(K, 95))
    s = res.summary()
    assert set(s) >= {"gauss_bonnet_residual", "min", "max", "p05", "p95", "degenerate_vertices"}
    json.dumps(s)


# -- colour map ---------------------------------------------------------------------------------
def test_diverging_colors():
    c = diverging_colors(np.array([-5.0, -1.0, -0.25, 0.0, 0.25, 1.0, 5.0, np.nan]), 1.0)
    assert c.shape == (8, 4) and c.dtype == np.float32
    np.testing.assert_allclose(c[:, 3], 1.0)
    np.testing.assert_allclose(c[[0, 1], :3], [[0, 0, 1]] * 2)
    np.testing.assert_allclose(c[[3, 7], :3], [[1, 1, 1]] * 2)
    np.testing.assert_allclose(c[[5, 6], :3], [[1, 0, 0]] * 2)
    np.testing.assert_allclose(c[2, :3], [0.75, 0.75, 1.0])
    np.testing.assert_allclose(c[4, :3], [1.0, 0.75, 0.75])
    with pytest.raises(ValueError):
        diverging_colors([1.0], 0.0)


def test_symmetric_limit_ignores_spikes():
    values = np.concatenate([np.linspace(-1, 1, 1001), [1e6]])
    assert symmetric_limit(values) <= 1.0
    assert symmetric_limit(values, percentile=100) == 1e6
    mask = np.ones(values.size, bool)
    mask[:500] = False
    assert symmetric_limit(values, 50, mask) == pytest.approx(0.5, abs=0.01)
    assert symmetric_limit(np.zeros(10)) == 1.0
    assert symmetric_limit([]) == 1.0
    assert symmetric_limit([0, 0, 0, 0, 3.0], 50) == 3.0
