"""The reported surface error is the distance of the mesh (its faces, between vertices) from the
surface: held against independent measures on analytic surfaces, within 2x either way."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from addon.geometry.implicit.distance import mesh_distance
from addon.geometry.implicit.metaballs import metaball_field
from addon.geometry.implicit.polygonize import polygonize
from addon.geometry.implicit.sdf import Sphere, Torus, sdf_field


def _dense_points(p, order=6):
    """Points of a barycentric grid of ``order`` on every face (vertices and edges included)."""
    w = np.array([(i, j, order - i - j) for i in range(order + 1) for j in range(order + 1 - i)],
                 float) / order
    T = p.positions[p.corners.reshape(-1, 3)]
    return np.einsum("kj,mjd->mkd", w, T).reshape(-1, 3)


def _within_2x(reported, true):
    assert true / 2 <= reported <= 2 * true, (reported, true)


def _check(p, distance):
    d = distance(_dense_points(p))
    _within_2x(p.error["max_abs"], d.max())
    _within_2x(p.error["mean_abs"], d.mean())
    assert p.error["max"] == pytest.approx(p.error["max_abs"] / p.error["diagonal"])
    assert p.vertex_error["max_abs"] < 1e-9 < p.error["max_abs"]  # vertices on the surface


@pytest.mark.parametrize("h", [0.4, 0.2, 0.1])
def test_sphere_distance_field(h):
    p = polygonize(sdf_field(Sphere(radius=2.0)), h)
    _check(p, lambda P: np.abs(np.linalg.norm(P, axis=1) - 2.0))


@pytest.mark.parametrize("h", [0.1, 0.05])
def test_torus_distance_field(h):
    R, r = 1.0, 0.3
    p = polygonize(sdf_field(Torus(major=R, minor=r)), h)
    _check(p, lambda P: np.abs(np.hypot(np.hypot(P[:, 0], P[:, 1]) - R, P[:, 2]) - r))


def test_one_metaball_is_a_sphere():
    f = metaball_field([[0, 0, 0]], radius=2.0, stiffness=2.0, threshold=0.6)
    radius = 2.0 * math.sqrt(1 - (0.6 / 2.0) ** (1 / 3))
    p = polygonize(f, 0.2)
    _check(p, lambda P: np.abs(np.linalg.norm(P, axis=1) - radius))


def _profile_distance(field, x_range, n=4001):
    """Distance to an axially symmetric (about x) surface from its dense profile rho(x)."""
    x = np.linspace(*x_range, n)
    lo, hi = np.zeros(n), np.full(n, 5.0)
    for _ in range(60):  # F falls with rho at fixed x (every ball's term does): bisection
        mid = 0.5 * (lo + hi)
        up = field.values(np.column_stack([x, mid, 0 * x])) > field.threshold
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    rho = 0.5 * (lo + hi)
    keep = np.flatnonzero(lo > 0)  # an inside point was found at this x
    # the tips on the axis (where the profile is steep), then the polyline densified so that a
    # nearest-point query is within 1e-5 of the distance to the curve
    tips = []
    for a, b in ((x[keep[0] - 1], x[keep[0]]), (x[keep[-1] + 1], x[keep[-1]])):
        for _ in range(60):
            m = 0.5 * (a + b)
            a, b = (a, m) if field.values(np.array([[m, 0, 0]]))[0] > field.threshold else (m, b)
        tips.append([0.5 * (a + b), 0.0])
    curve = np.vstack([tips[0], np.column_stack([x[keep], rho[keep]]), tips[1]])
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    k = np.maximum(1, np.ceil(seg / 1e-4).astype(int))
    t = np.concatenate([np.arange(m) / m for m in k])
    i = np.repeat(np.arange(len(seg)), k)
    dense = curve[i] + t[:, None] * (curve[i + 1] - curve[i])
    tree = cKDTree(np.vstack([dense, curve[-1]]))
    return lambda P: tree.query(np.column_stack([P[:, 0], np.hypot(P[:, 1], P[:, 2])]))[0]


@pytest.mark.parametrize("gap", [1.5, 2.0])
def test_two_ball_blend_against_its_profile(gap):
    f = metaball_field([[0, 0, 0], [gap, 0, 0]], radius=1.5, stiffness=2.0, threshold=0.6)
    lo, hi = f.bounds()
    p = polygonize(f, 0.1)
    _check(p, _profile_distance(f, (lo[0] - 0.5, hi[0] + 0.5)))


def test_a_sample_without_a_root_in_reach_counts_as_the_reach():
    f = sdf_field(Sphere(radius=1.0))
    V = np.array([[3.0, 0, 0], [0, 3.0, 0], [0, 0, 3.0]])  # far outside
    d = mesh_distance(f, V, np.array([[0, 1, 2]]), reach=0.5)
    assert d["max_abs"] == 0.5 and d["unbracketed"] == d["samples"]


def test_distance_is_first_order_exact_off_a_plane_of_vertices():
    f = sdf_field(Sphere(radius=1.0))
    V = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    d = mesh_distance(f, V, np.array([[0, 1, 2]]), reach=1.0)
    assert d["max_abs"] == pytest.approx(1 - 1 / math.sqrt(3), rel=1e-9)  # at the centroid


@pytest.mark.parametrize("centers", [[[0, 0, 0], [2.04, 0, 0]],
                                     [[x, y, 0] for x in (0, 2.0) for y in (0, 2.0)]],
                         ids=["thin neck", "square of 4"])
def test_target_error_is_met_by_the_measured_distance(centers):
    f = metaball_field(centers, radius=1.5, stiffness=2.0, threshold=0.6)
    p = polygonize(f, target_error=5e-4)
    assert p.error["max"] <= 5e-4
    assert p.cells > 0 and p.time_s > 0


def _reference_distance(field, h_ref):
    """Distance to a reference surface: skimage's Lewiner marching cubes of the field at cell
    ``h_ref`` (its own error ~(h_ref / h)^2 of a mesh at cell h), queried by libigl."""
    import igl
    from skimage.measure import marching_cubes

    lo, hi = (np.asarray(b) for b in field.bounds())
    lo, hi = lo - 2 * h_ref, hi + 2 * h_ref
    n = np.ceil((hi - lo) / h_ref).astype(int) + 1
    axes = [lo[a] + h_ref * np.arange(n[a]) for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    vol = field.values(grid).reshape(tuple(n))
    verts, faces, _, _ = marching_cubes(vol, level=field.threshold, spacing=(h_ref,) * 3)
    V, Fc = np.ascontiguousarray(verts + lo), np.ascontiguousarray(faces, dtype=np.int64)
    return lambda P: np.sqrt(igl.point_mesh_squared_distance(np.ascontiguousarray(P), V, Fc)[0])


# scenes where gradient lines turn: saddles, negative elements (also test_refine's)
near_saddles = pytest.mark.parametrize("centers, negative", [
    ([[x, y, z] for x in (0, 2.0) for y in (0, 2.0) for z in (0, 2.0)], None),
    (np.random.default_rng(1).uniform(0, 5, (12, 3)), [True, True] + [False] * 10)],
    ids=["cube of 8 (saddles)", "12 balls, 2 negative"])


@near_saddles
def test_reported_maximum_is_the_true_maximum_near_saddles(centers, negative):
    # where gradient lines turn (saddles, negative elements) the line distance overshoots and a
    # line may miss the surface within a cell: the reported maximum must still be the distance
    # of the mesh from the surface (here against a mesh 6x finer), not the cell size
    f = metaball_field(centers, radius=1.5, stiffness=2.0, negative=negative, threshold=0.6)
    p = polygonize(f, 0.2)
    d = _reference_distance(f, 0.2 / 6)(_dense_points(p, order=4))
    assert p.error["unbracketed"] == 0
    assert d.max() / 1.25 <= p.error["max_abs"] <= 1.25 * d.max()
    _within_2x(p.error["mean_abs"], d.mean())


def test_benchmark_scene_has_no_sample_without_a_root():
    # the 100-ball benchmark: every sample finds its surface point (before: two samples near a
    # saddle counted as the cell size, and were the maximum)
    f = metaball_field(np.random.default_rng(1).uniform(0, 10, (100, 3)), radius=2.0,
                       stiffness=2.0, threshold=0.6)
    p = polygonize(f, 0.2)
    assert p.error["unbracketed"] == 0
    assert p.error["max_abs"] < 0.75 * 0.2
    # one evaluation more, mostly, or none (the normals' second-order estimate, C only)
    assert p.error["first_order"] + p.error["second_order"] > 0.98 * p.error["samples"]
