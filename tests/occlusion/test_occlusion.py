"""Ambient occlusion kernel: analytic answers, error honesty, scale invariance, engines.

Oracles. With cosine-weighted AO, a point sees an occluder through its *form factor*: the
fraction of the cosine-weighted hemisphere it covers, so AO = 1 - F. For a polygon seen from a
differential area with normal n, Lambert's contour integral gives F exactly:
F = (1 / 2 pi) sum_i beta_i n . (R_i x R_i+1) / |R_i x R_i+1|, beta_i the angle between the
vertex rays R_i and R_i+1. For a disk of radius R at height h straight above: F = R^2 / (R^2 + h^2);
with a max distance D > h only directions within acos(h / D) of the normal reach it.

The crease of two perpendicular planes: a point on the floor at the crease line, floor normal
(0, 0, 1), loses every direction with x < 0 to the wall; the cosine-weighted measure of that half
hemisphere is 1/2 by symmetry, so AO = 1/2. With the bisector normal (1, 0, 1)/sqrt 2 (a mesh
vertex on the crease) the open quarter-space {x > 0, z > 0} projects onto the disk
perpendicular to n as the disk minus two segments cut off by half-ellipses of semi-axes 1 and
cos 45 deg, each of area (pi / 2)(1 - cos 45 deg): AO = cos 45 deg = 1/sqrt 2.
"""

import math

import numpy as np
import pytest

from addon.geometry.occlusion.raycast import available_engines, make_engine
from addon.geometry.occlusion.ao import AOSettings, BakeCancelled, ambient_occlusion
from addon.geometry.occlusion.surface import vertex_normals
from addon.geometry.occlusion.targets import vertex_ambient_occlusion
from meshes import cube, icosphere, mesh, random_rays

ENGINES = available_engines()


def polygon_form_factor(p, n, poly):
    """Exact form factor from a differential area at ``p`` (normal ``n``) to a planar polygon."""
    R = np.asarray(poly, dtype=float) - p
    R1 = np.roll(R, -1, axis=0)
    cross = np.cross(R, R1)
    beta = np.arctan2(np.linalg.norm(cross, axis=1), np.einsum("ij,ij->i", R, R1))
    unit = cross / np.linalg.norm(cross, axis=1, keepdims=True)
    return abs(float((beta * (unit @ n)).sum())) / (2 * math.pi)


def rect_corner_form_factor(a, b, h):
    """Closed form: point under a corner of a parallel a x b rectangle at height h."""
    X, Y = a / h, b / h
    sx, sy = math.sqrt(1 + X * X), math.sqrt(1 + Y * Y)
    return (X / sx * math.atan(Y / sx) + Y / sy * math.atan(X / sy)) / (2 * math.pi)


def square(half, z, n_side=1):
    """A square of side 2 * half at height z facing +z, as (V, T)."""
    t = np.linspace(-half, half, n_side + 1)
    X, Y = np.meshgrid(t, t, indexing="ij")
    V = np.stack([X, Y, np.full_like(X, z)], -1).reshape(-1, 3)
    k = n_side + 1
    i, j = np.meshgrid(np.arange(n_side), np.arange(n_side), indexing="ij")
    a = (i * k + j).ravel()
    T = np.concatenate([np.stack([a, a + k, a + k + 1], 1), np.stack([a, a + k + 1, a + 1], 1)])
    return V, T


def disk(radius, z, sides=256):
    t = 2 * np.pi * np.arange(sides) / sides
    V = np.vstack([[0, 0, z], np.stack([radius * np.cos(t), radius * np.sin(t), np.full(sides, z)], 1)])
    T = np.stack([np.zeros(sides, int), 1 + np.arange(sides), 1 + (np.arange(sides) + 1) % sides], 1)
    return V, T


def union(*parts):
    Vs, Ts, base = [], [], 0
    for V, T in parts:
        Vs.append(V)
        Ts.append(T + base)
        base += len(V)
    return np.vstack(Vs), np.vstack(Ts)


def within(res, expected, k=4.5, floor=2e-3):
    """|ao - expected| within k standard errors (plus a floor for the reference's own error)."""
    return np.abs(res.ao - expected) <= k * res.stderr + floor


UP = np.array([0.0, 0.0, 1.0])


def test_closed_form_square_matches_contour_integral():
    a, h = 0.7, 0.9
    poly = [[-a, -a, h], [a, -a, h], [a, a, h], [-a, a, h]]
    assert polygon_form_factor(np.zeros(3), UP, poly) == pytest.approx(4 * rect_corner_form_factor(a, a, h), rel=1e-12)
    assert polygon_form_factor(np.zeros(3), UP, disk(1.0, 1.0, 4096)[0][1:]) == pytest.approx(0.5, abs=1e-5)


@pytest.mark.parametrize("engine", ENGINES)
def test_sphere_alone_is_fully_open(engine):
    V, offsets, corners = icosphere(level=3 if engine != "numpy" else 1)
    res = vertex_ambient_occlusion(V, offsets, corners, settings=AOSettings(samples=64, engine=engine))
    assert res.engine == engine
    assert np.all(res.ao == 1.0) and np.all(res.stderr == 0.0)


@pytest.mark.parametrize("engine", ENGINES)
def test_points_under_a_parallel_square_on_a_ground_plane(engine):
    # receivers on a ground plane that is itself an occluder (coplanar: no acne allowed)
    half, h = 1.0, 0.8
    scene = union(square(half, h), square(20.0, 0.0, n_side=4))
    P = np.array([[0, 0, 0], [0.5, 0.3, 0], [1.0, 1.0, 0], [2.5, -1.0, 0], [0.2, -0.9, 0.0]])
    poly = [[-half, -half, h], [half, -half, h], [half, half, h], [-half, half, h]]
    expected = np.array([1 - polygon_form_factor(p, UP, poly) for p in P])
    samples = 1024 if engine == "numpy" else 16384
    res = ambient_occlusion(P, np.tile(UP, (len(P), 1)), *scene, AOSettings(samples=samples, seed=3, engine=engine))
    assert within(res, expected).all(), (res.ao, expected, res.stderr)
    assert expected[0] == pytest.approx(1 - 4 * rect_corner_form_factor(half, half, h))


def test_point_under_a_disk_with_and_without_max_distance():
    R, h = 1.0, 0.5
    scene = disk(R, h)
    theta_R = math.atan2(R, h)
    P = np.zeros((1, 3))
    for D in (math.inf, 2.0, 0.8, 0.6, 0.4):
        theta = theta_R if D == math.inf else min(theta_R, math.acos(min(1.0, h / D)))
        expected = 1 - math.sin(theta) ** 2
        # the inscribed 256-gon covers slightly less than the disk: use its own contour integral
        if D == math.inf:
            expected = 1 - polygon_form_factor(P[0], UP, scene[0][1:])
        res = ambient_occlusion(P, [UP], *scene, AOSettings(samples=16384, max_distance=D, seed=1))
        assert within(res, expected, floor=1e-3).all(), (D, res.ao, expected)
    # nothing within reach: the occluder is never hit
    res = ambient_occlusion(P, [UP], *scene, AOSettings(samples=256, max_distance=0.49))
    assert res.ao[0] == 1.0


def test_inside_a_closed_box_is_fully_occluded():
    V, offsets, corners = cube()
    from addon.geometry.occlusion.surface import fan_triangles

    rng = np.random.default_rng(0)
    P = 0.1 + 0.8 * rng.random((50, 3))
    N = rng.standard_normal((50, 3))
    res = ambient_occlusion(P, N, V, fan_triangles(offsets, corners), AOSettings(samples=64))
    assert np.all(res.ao == 0.0)


def test_crease_of_two_perpendicular_planes():
    L = 200.0  # "infinite": what the finite planes miss is below 1e-3 of the hemisphere here
    wall_V = np.array([[0, -L, 0], [0, L, 0], [0, L, L], [0, -L, L]], float)
    wall = (wall_V, np.array([[0, 1, 2], [0, 2, 3]]))
    floor_V = np.array([[0, -L, 0], [L, -L, 0], [L, L, 0], [0, L, 0]], float)
    scene = union((floor_V, np.array([[0, 1, 2], [0, 2, 3]])), wall)
    # on the floor next to the wall (a point exactly on the crease line lies on the wall's plane
    # too, and its ray origins with it): the wall's exact form factor is 1/2 up to O(d / L)
    P = np.array([[1e-3, 0, 0], [0.01, 3, 0], [0.5, -7, 0]], float)
    expected = [1 - polygon_form_factor(p, UP, wall_V) for p in P]
    assert np.allclose(expected, 0.5, atol=2e-3)
    res = ambient_occlusion(P, np.tile(UP, (3, 1)), *scene, AOSettings(samples=4096, seed=5),
                            spacing=np.ones(3))
    assert within(res, expected).all(), res.ao
    P[:, 0] = 0.0  # on the crease line itself, with the bisector normal
    bis = np.tile([1 / math.sqrt(2), 0, 1 / math.sqrt(2)], (3, 1))
    res = ambient_occlusion(P, bis, *scene, AOSettings(samples=4096, seed=6), spacing=np.ones(3))
    assert within(res, 1 / math.sqrt(2)).all(), res.ao


def test_crease_vertex_of_an_L_mesh_gets_the_bisector_answer():
    # an L-shaped strip: floor x in [0, L], wall z in [0, L], both y in [-L, L]; a crease vertex
    # has the bisector normal (equal corner angles), so its AO is 1/sqrt(2)
    L = 200.0
    V = [[0, -L, 0], [0, 0, 0], [0, L, 0], [L, -L, 0], [L, 0, 0], [L, L, 0],
         [0, -L, L], [0, 0, L], [0, L, L]]
    faces = [[0, 3, 4, 1], [1, 4, 5, 2], [0, 1, 7, 6], [1, 2, 8, 7]]
    V, offsets, corners = mesh(V, faces)
    N = vertex_normals(V, offsets, corners)
    assert N[1] == pytest.approx([1 / math.sqrt(2), 0, 1 / math.sqrt(2)])
    res = vertex_ambient_occlusion(V, offsets, corners, settings=AOSettings(samples=4096, seed=2))
    assert abs(res.ao[1] - 1 / math.sqrt(2)) <= 4.5 * res.stderr[1] + 2e-3, res.ao[1]


@pytest.mark.parametrize("sampler, least, most", [("jitter", 0.9, 1.3), ("sobol", 0.9, 1.5)])
def test_standard_error_is_honest_over_repeated_seeds(sampler, least, most):
    # a point with an occluder edge across its hemisphere: many independent estimates (one
    # per seed, and replicas of the point within a run) spread as the reported error says.
    # Measured here: jitter 1.04 / 1.10 / 1.11, sobol 1.34 / 1.39 / 1.38 at 16 / 64 / 256 rays
    # (the block contrast is an upper estimate; Sobol's gain is the least over an edge family).
    scene = union(square(1.0, 0.6), square(4.0, 0.0, n_side=2))
    p = np.array([[0.9, 0.2, 0.0]])
    expected = 1 - polygon_form_factor(p[0], UP, [[-1, -1, .6], [1, -1, .6], [1, 1, .6], [-1, 1, .6]])
    for samples in (16, 64, 256):
        ao, err = [], []
        for seed in range(4):
            res = ambient_occlusion(np.repeat(p, 500, axis=0), np.tile(UP, (500, 1)), *scene,
                                    AOSettings(samples=samples, seed=seed, sampler=sampler))
            ao.append(res.ao)
            err.append(res.stderr)
        ao, err = np.concatenate(ao), np.concatenate(err)
        spread = ao.std(ddof=1)
        reported = math.sqrt(np.mean(err ** 2))
        assert abs(ao.mean() - expected) < 4 * spread / math.sqrt(len(ao))  # unbiased
        assert least <= reported / spread <= most, (samples, reported, spread)


def test_round_variance_is_never_optimistic_on_visibility_edges():
    # The estimator alone, on the model it is built for: the fraction of a cosine-weighted
    # hemisphere (the unit disk, through the concentric map and a random turn) beyond a
    # straight edge at several offsets, inside and outside a disk. In expectation the block
    # contrast is never below the variance for jittered strata (E c^2 = the strata's variances
    # + a square); for the Sobol net it is after the division by its (least) gain.
    from addon.geometry.occlusion.sampler import _concentric_disk, _round_variance, _square_points

    rng = np.random.default_rng(11)
    for sampler in ("jitter", "sobol"):
        for m in (4, 16, 64, 256):
            ratios = []
            for t in (0.0, 0.45, 0.9):
                ab = _square_points(rng, 3000, m, sampler)
                x, y = np.empty_like(ab)
                _concentric_disk(ab[0], ab[1], (x, y))
                turn = rng.random((3000, 1)) * (2 * np.pi)
                x, y = np.cos(turn) * x - np.sin(turn) * y, np.sin(turn) * x + np.cos(turn) * y
                for f in (x > t, (x - t) ** 2 + y ** 2 > 0.09, (x - t) ** 2 + y ** 2 < 0.64):
                    f = f.astype(np.int8)
                    ratios.append(math.sqrt(_round_variance(f, m, sampler).mean() / f.mean(axis=1).var(ddof=1)))
            # (3000 replicas: the measured ratio itself is good to ~2%)
            assert 0.95 <= min(ratios) and np.median(ratios) <= 1.5, (sampler, m, ratios)


def test_stratification_beats_independent_sampling():
    scene = union(square(1.0, 0.6), square(4.0, 0.0, n_side=2))
    p = np.repeat([[0.9, 0.2, 0.0]], 2000, axis=0)
    exact = 1 - polygon_form_factor(p[0], UP, [[-1, -1, .6], [1, -1, .6], [1, 1, .6], [-1, 1, .6]])
    rms = {}
    for sampler in ("jitter", "sobol"):
        for samples in (16, 64, 256):
            res = ambient_occlusion(p, np.tile(UP, (len(p), 1)), *scene, AOSettings(samples=samples, sampler=sampler))
            rms[sampler, samples] = math.sqrt(np.mean((res.ao - exact) ** 2))
        # independent samples: 16x the rays, 4x less error; stratified does clearly better
        assert rms[sampler, 16] / rms[sampler, 256] > 5.5, rms
    # the Sobol net: less error at equal rays (measured 0.80x, 0.73x, 0.68x here)
    for samples in (16, 64, 256):
        assert rms["sobol", samples] < 0.88 * rms["jitter", samples], rms


def test_sobol_rounds_are_nets_with_pairs_in_one_box():
    from addon.geometry.occlusion.sampler import _grid, _square_points

    rng = np.random.default_rng(4)
    for m in (2, 8, 16, 32, 256, 1024):
        u = (_square_points(rng, 40, m, "sobol").astype(np.float64) + 1) / 2  # (2, points, m)
        assert u.min() > 0 and u.max() < 1
        k = m.bit_length() - 1
        for a in range(k + 1):  # one sample in every elementary box 2^-a x 2^(a-k), at every point
            box = np.floor(u[0] * 2 ** a) * 2 ** (k - a) + np.floor(u[1] * 2 ** (k - a))
            assert all(len(np.unique(row)) == m for row in box), (m, a)
        k1, k2 = _grid(m)  # samples 2q, 2q+1 in the two halves of one box of the variance pairing
        pair = (np.floor(u[0] * k1) * k2 + np.floor(u[1] * k2 / 2)).reshape(40, m // 2, 2)
        assert (pair[..., 0] == pair[..., 1]).all()
    # independent points, each sample uniform: the mean of a coordinate over many points
    u = (_square_points(rng, 20000, 4, "sobol").astype(np.float64) + 1) / 2
    assert abs(u[:, :, 0].mean() - 0.5) < 0.006 and abs(u[:, :, 0].var() - 1 / 12) < 0.003


def test_adaptive_sampling_reaches_the_tolerance_or_the_cap():
    scene = union(square(1.0, 0.6), square(4.0, 0.0, n_side=2))
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-3, 3, 400), rng.uniform(-3, 3, 400), np.zeros(400)])
    tol, cap = 0.01, 2048
    res = ambient_occlusion(P, np.tile(UP, (len(P), 1)), *scene,
                            AOSettings(samples=cap, tolerance=tol, min_samples=16))
    ok = (res.stderr <= tol) | (res.samples >= cap)
    assert ok.all()
    # points well outside the square's reach are open: they stop long before the cap
    open_ = np.abs(P[:, :2]).max(axis=1) > 2.8
    assert res.samples[open_].max() < cap and res.samples.min() >= 16
    exact = np.array([1 - polygon_form_factor(q, UP, [[-1, -1, .6], [1, -1, .6], [1, 1, .6], [-1, 1, .6]])
                      for q in P])
    z = (res.ao - exact)[res.stderr > 0] / res.stderr[res.stderr > 0]
    assert np.mean(np.abs(z) < 3) > 0.97
    assert res.rays == res.samples.sum() < cap * len(P) / 2


@pytest.mark.parametrize("sampler", ["sobol", "jitter"])
def test_adaptive_errors_are_not_optimistic_at_visibility_edges(sampler):
    # points under and around a square's edges: where an edge runs along the strata, every 2 x 2
    # block contrast can be 0 while the estimate is not unanimous; stopping on such a 0 made
    # 12% of these points stop at 16-32 rays with a reported error of 0 (their error 0.04)
    scene = union(square(1.0, 0.6), square(4.0, 0.0, n_side=2))
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-1.5, 1.5, 600), rng.uniform(-1.5, 1.5, 600), np.zeros(600)])
    exact = np.array([1 - polygon_form_factor(q, UP, [[-1, -1, .6], [1, -1, .6], [1, 1, .6], [-1, 1, .6]])
                      for q in P])
    tol = 0.02
    res = ambient_occlusion(P, np.tile(UP, (len(P), 1)), *scene,
                            AOSettings(samples=4096, tolerance=tol, min_samples=16, seed=1, sampler=sampler))
    assert (res.samples[res.stderr == 0] >= 0.5 / tol).all()
    # a mean absolute error is ~0.8 standard errors: honest or conservative on the whole
    assert np.abs(res.ao - exact).mean() <= 1.0 * res.stderr.mean()


@pytest.mark.parametrize("scale", [1e-6, 1e6])
def test_scale_invariance(scale):
    V, T = union(square(1.0, 0.6), square(4.0, 0.0, n_side=3))
    P = np.array([[0, 0, 0], [0.9, 0.2, 0], [2, 2, 0]], float)
    N = np.tile(UP, (3, 1))
    settings = AOSettings(samples=1024, seed=11, max_distance=1.5)
    ref = ambient_occlusion(P, N, V, T, settings)
    shift = np.array([3.0, -2.0, 1.0])  # away from the origin too
    big = ambient_occlusion((P + shift) * scale, N, (V + shift) * scale, T,
                            AOSettings(samples=1024, seed=11, max_distance=1.5 * scale))
    assert np.abs(big.ao - ref.ao).max() <= 2 / 1024
    assert 0 < ref.ao[1] < 1


def test_degenerate_faces_and_loose_vertices_give_no_nan():
    V = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 0, 0], [5, 5, 5],
         [0.5, 0.5, 0.0]]
    # a quad, a zero-area triangle (repeated vertex), a sliver with collinear corners; vertex 6 loose
    faces = [[0, 1, 2, 3], [1, 4, 5], [0, 1, 4], [0, 7, 2]]
    V, offsets, corners = mesh(V, faces)
    res = vertex_ambient_occlusion(V, offsets, corners, settings=AOSettings(samples=64))
    assert np.isfinite(res.ao).all() and np.isfinite(res.stderr).all()
    assert res.ao[6] == 1.0 and res.samples[6] == 0 and res.unshaded >= 1
    assert np.all((0 <= res.ao) & (res.ao <= 1))


def test_thin_gap_and_coplanar_duplicates():
    # two plates 1e-3 of an edge apart: the lower one's upper side is closed (no light leak);
    # a duplicated coplanar plate does not occlude its twin (no acne)
    lower = square(1.0, 0.0, n_side=4)
    upper = square(1.0, 0.5e-3, n_side=4)
    inner = np.abs(lower[0][:, :2]).max(axis=1) < 0.6
    P = lower[0][inner]
    N = np.tile(UP, (len(P), 1))
    spacing = np.full(len(P), 0.5)
    res = ambient_occlusion(P, N, *union(lower, upper), AOSettings(samples=256), spacing=spacing)
    assert res.ao.max() < 0.1
    res = ambient_occlusion(P, N, *union(lower, lower), AOSettings(samples=256), spacing=spacing)
    assert np.all(res.ao == 1.0)


def test_back_faces_option():
    V, T = square(1.0, 0.6)  # faces +z: the point below sees its back
    P, N = np.zeros((1, 3)), [UP]
    with_back = ambient_occlusion(P, N, V, T, AOSettings(samples=256))
    assert with_back.ao[0] < 0.5
    for engine in ENGINES:
        culled = ambient_occlusion(P, N, V, T, AOSettings(samples=256, back_faces=False, engine=engine))
        assert culled.ao[0] == 1.0
        flipped = ambient_occlusion(P, N, V, T[:, ::-1], AOSettings(samples=256, back_faces=False, engine=engine))
        assert flipped.ao[0] == with_back.ao[0]


def test_engines_agree_ray_for_ray():
    V, offsets, corners = icosphere(level=2)
    from addon.geometry.occlusion.surface import fan_triangles

    T = fan_triangles(offsets, corners)
    o, d = random_rays(4, 4000)
    tfar = np.random.default_rng(40).uniform(0.1, 3, 4000)
    hits = {name: make_engine(V, T, name).occluded(o, d, tfar) for name in ENGINES}
    # brute force oracle: the nearest hit of every ray against every triangle
    A, B, C = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    e1, e2 = B - A, C - A
    p = np.cross(d[:, None], e2[None])
    det = (e1[None] * p).sum(-1)
    s = o[:, None] - A[None]
    u = (s * p).sum(-1) / det
    q = np.cross(s, e1[None])
    v = (d[:, None] * q).sum(-1) / det
    t = (e2[None] * q).sum(-1) / det
    brute = ((u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t <= tfar[:, None])).any(axis=1)
    for name, h in hits.items():
        assert (h != brute).mean() < 2e-3, name
    assert 0.2 < brute.mean() < 0.8


def test_progress_and_cancel():
    V, offsets, corners = icosphere(level=3)
    seen = []
    res = vertex_ambient_occlusion(V, offsets, corners,
                                   settings=AOSettings(samples=64, batch_rays=4096),
                                   progress=lambda f: seen.append(f) or True)
    assert len(seen) > 5 and seen == sorted(seen) and seen[-1] == 1.0 and res.rays == 64 * len(V)
    with pytest.raises(BakeCancelled):
        vertex_ambient_occlusion(V, offsets, corners, settings=AOSettings(samples=64, batch_rays=4096),
                                 progress=lambda f: f < 0.3)


def test_bad_settings_raise_value_error():
    for bad in (dict(samples=0), dict(tolerance=-1), dict(max_distance=0), dict(engine="optix"),
                dict(sampler="halton")):
        with pytest.raises(ValueError):
            AOSettings(**bad).validate()
    with pytest.raises(ValueError):
        ambient_occlusion([[0, 0, 0]], [[0, 0, 1]], [[0, 0, 0], [1, 0, 0]], [[0, 1, 2]])


@pytest.mark.skipif("embree" not in ENGINES, reason="embreex is not installed")
def test_threaded_tracing_gives_the_same_answer():
    # batches are made, traced and reduced by worker threads, each with its own random
    # stream: any number of threads gives the same answer, ray for ray
    V, offsets, corners = icosphere(level=3)
    scene = union((V + [0, 0, 1.2], fan_triangles_of(offsets, corners)), square(4.0, 0.0, n_side=2))
    P = np.repeat(V[:50] + [0, 0, 1.2], 20, axis=0)
    N = np.repeat(V[:50], 20, axis=0)
    runs = [ambient_occlusion(P, N, *scene, AOSettings(samples=64, threads=t, seed=9, batch_rays=4096))
            for t in (1, 2, 3)]
    for other in runs[1:]:
        assert np.array_equal(runs[0].ao, other.ao) and np.array_equal(runs[0].stderr, other.stderr)
    assert runs[0].ao.min() < 1.0
    adaptive = [ambient_occlusion(P, N, *scene, AOSettings(samples=256, tolerance=0.02, threads=t, seed=9,
                                                           batch_rays=4096)) for t in (1, 2)]
    assert np.array_equal(adaptive[0].ao, adaptive[1].ao)
    assert np.array_equal(adaptive[0].samples, adaptive[1].samples)
    with pytest.raises(ValueError, match="threads"):
        AOSettings(threads=-1).validate()


def test_engine_cache_reuses_a_scene_only_for_the_same_occluders():
    from addon.geometry.occlusion.raycast import clear_engine_cache

    V, offsets, corners = icosphere(level=2)
    T = fan_triangles_of(offsets, corners)
    clear_engine_cache()
    first = make_engine(V, T, ENGINES[0], cache=True)
    assert make_engine(V.copy(), T.copy(), ENGINES[0], cache=True) is first
    moved = V.copy()
    moved[0, 0] += 1e-9  # one coordinate, one ulp-scale change: a new scene
    assert make_engine(moved, T, ENGINES[0], cache=True) is not first
    assert make_engine(V, T, ENGINES[0], back_faces=False, cache=True) is not first
    assert make_engine(V, T, ENGINES[0]) is not first  # cache=False builds
    clear_engine_cache()
    assert make_engine(V, T, ENGINES[0], cache=True) is not first
    # a re-bake (cached scene) gives the same answer as the first
    P = V * 1.5
    cold = ambient_occlusion(P, -V, V, T, AOSettings(samples=32, seed=3))
    warm = ambient_occlusion(P, -V, V, T, AOSettings(samples=32, seed=3))
    assert np.array_equal(cold.ao, warm.ao) and cold.ao.min() < 1


@pytest.mark.skipif("embree" not in ENGINES, reason="embreex not installed")
def test_embree_scene_falls_back_to_embreex_for_an_unverified_release(monkeypatch):
    # the direct C-API fill reads a pointer out of embreex's object: only for a release whose
    # layout was checked; any other takes embreex's own constructor, and traces the same rays
    from addon.geometry.occlusion import raycast as _raycast

    V, offsets, corners = icosphere(level=2)
    T = fan_triangles_of(offsets, corners)
    o, d = random_rays(5, 3000)
    direct = make_engine(V, T, "embree").occluded(o, d, 3.0)
    assert _raycast._embree_c() is not None  # this venv's embreex is the verified one
    monkeypatch.setattr(_raycast, "_EMBREE_C", {})
    monkeypatch.setattr(_raycast, "_embreex_version", lambda: "99.0")
    assert _raycast._embree_c() is None
    built = []
    real = _raycast._EmbreeEngine._build_with_embreex
    monkeypatch.setattr(_raycast._EmbreeEngine, "_build_with_embreex",
                        lambda self, *a: built.append(1) or real(self, *a))
    fallback = make_engine(V, T, "embree").occluded(o, d, 3.0)
    assert built and np.array_equal(direct, fallback) and 0.2 < direct.mean() < 0.8


def test_vertex_normals_match_the_angle_kernels():
    # the fused, blocked pass against the plain composition of face_normals and corner_angles
    from addon.geometry.occlusion import surface
    from addon.geometry.mesh.angles import corner_angles, face_normals

    def reference(V, offsets, corners):
        FN = face_normals(V, offsets, corners)
        length = np.linalg.norm(FN, axis=1, keepdims=True)
        FN = np.divide(FN, length, out=np.zeros_like(FN), where=length > 0)
        w = FN[np.repeat(np.arange(len(FN)), np.diff(offsets))] * corner_angles(V, offsets, corners)[:, None]
        acc = np.stack([np.bincount(corners, weights=w[:, k], minlength=len(V)) for k in range(3)], 1)
        length = np.linalg.norm(acc, axis=1, keepdims=True)
        return np.divide(acc, length, out=np.zeros_like(acc), where=length > 1e-300)

    rng = np.random.default_rng(2)
    pentagon = (np.array([[np.cos(a), np.sin(a), 0.1 * np.sin(2 * a)] for a in np.linspace(0, 2 * np.pi, 6)[:-1]]),
                np.array([0, 5]), np.arange(5))
    degenerate = (np.array([[0., 0, 0], [1, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]]),
                  np.array([0, 3, 7]), np.array([0, 1, 2, 0, 2, 1, 3]))  # zero-area and a loose vertex
    V, offsets, corners = icosphere(level=3)
    cases = [cube(), icosphere(level=2), pentagon, degenerate, (V + rng.normal(0, 0.02, V.shape), offsets, corners)]
    for V, offsets, corners in cases:
        offsets, corners = np.asarray(offsets), np.asarray(corners)
        expect = reference(V, offsets, corners)
        for block in (surface.NORMAL_BLOCK, 7):  # many blocks, and blocks of one face
            old, surface.NORMAL_BLOCK = surface.NORMAL_BLOCK, block
            try:
                got = vertex_normals(V, offsets, corners)
            finally:
                surface.NORMAL_BLOCK = old
            assert np.allclose(got, expect, atol=1e-12, rtol=0)


def test_directions_are_cosine_weighted_and_one_per_stratum():
    from addon.geometry.occlusion.sampler import _directions, _frames, _grid

    rng = np.random.default_rng(5)
    N = rng.normal(size=(3000, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    N[:2] = [[0, 0, 1], [0, 0, -1]]  # the poles of the branch-free frame
    m = 16
    d = _directions(np.random.default_rng(1), N, m).T.reshape(len(N), m, 3).astype(np.float64)
    assert np.allclose(np.linalg.norm(d, axis=2), 1, atol=1e-6)
    cos = np.einsum("nsk,nk->ns", d, N)
    assert cos.min() >= 0
    # cosine-weighted: E[n . w] = 2/3, E[(n . w)^2] = 1/2
    assert abs(cos.mean() - 2 / 3) < 0.005 and abs((cos ** 2).mean() - 0.5) < 0.005
    # one sample per stratum: the disk radius (= sin of the angle to n) of stratum s has the
    # range of the concentric map's square ring through that stratum
    k1, k2 = _grid(m)
    s = np.arange(m)
    lo_a, lo_b = 2 * (s // k2) / k1 - 1, 2 * (s % k2) / k2 - 1
    corners_sq = [(lo_a + i * 2 / k1, lo_b + j * 2 / k2) for i in (0, 1) for j in (0, 1)]
    outer = np.max([np.maximum(abs(a), abs(b)) for a, b in corners_sq], axis=0)
    inner = np.where((lo_a < 0) & (lo_a + 2 / k1 > 0) | (lo_b < 0) & (lo_b + 2 / k2 > 0), 0,
                     np.min([np.maximum(abs(a), abs(b)) for a, b in corners_sq], axis=0))
    radius = np.sqrt(np.maximum(0, 1 - cos ** 2))
    assert (radius <= outer + 1e-5).all() and (radius >= inner - 1e-5).all()
    T, B = _frames(N)
    assert np.allclose(np.einsum("nk,nk->n", T, N), 0) and np.allclose(np.einsum("nk,nk->n", T, B), 0)


def fan_triangles_of(offsets, corners):
    from addon.geometry.occlusion.surface import fan_triangles

    return fan_triangles(offsets, corners)
