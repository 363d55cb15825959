"""Radiosity sampling: light samples against the closed form of a point under a square lamp,
the reported standard error against the spread of independent runs, and the native closest-hit
packets against embreex ray for ray (no bpy needed)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from meshes import random_rays  # noqa: E402
from scenes import inward_box, quad  # noqa: E402

from addon.geometry import native  # noqa: E402
from addon.geometry.occlusion.closest import closest_hit  # noqa: E402
from addon.geometry.occlusion.raycast import available_engines, make_engine  # noqa: E402
from addon.geometry.radiosity import RadiositySettings, radiosity, split_patches  # noqa: E402
from addon.geometry.radiosity.emitters import EmitterSampler, strata_variance  # noqa: E402


def _corner_factor(a, b):
    """Form factor from a point to an a x b rectangle parallel to it at distance 1, the point
    under one corner (Howell's catalogue, C-12)."""
    p, q = math.sqrt(1 + a * a), math.sqrt(1 + b * b)
    return (a / p * math.atan(b / p) + b / q * math.atan(a / q)) / (2 * math.pi)


@pytest.mark.parametrize("k", [16, 64])
def test_light_samples_match_the_closed_form(k):
    V, T = quad((-0.5, -0.5, 1), (0, 1, 0), (1, 0, 0), 4)  # a unit lamp 1 above, facing down
    P = split_patches(V, T)
    eng = make_engine(P.corners.reshape(-1, 3), np.arange(3 * len(P)).reshape(-1, 3), back_faces=True)
    sampler = EmitterSampler(P, np.ones((len(P), 3)))
    n = 500
    mean, var = sampler.incident(eng, np.zeros((n, 3)), np.tile([0.0, 0.0, 1.0], (n, 1)), k,
                                 np.random.default_rng(1))
    exact = 4 * _corner_factor(0.5, 0.5)  # radiance 1: incident radiance = the form factor
    spread = mean[:, 0].std()
    assert abs(mean[:, 0].mean() - exact) < 4 * spread / math.sqrt(n), (mean[:, 0].mean(), exact)
    # stratified: far below the independent-sample spread, and the reported error bounds it
    one, _ = sampler.incident(eng, np.zeros((4000, 3)), np.tile([0.0, 0.0, 1.0], (4000, 1)), 1,
                              np.random.default_rng(2))  # single samples: their own spread
    assert np.sqrt(var[:, 0]).mean() >= spread
    assert spread < 0.5 * one[:, 0].std() / math.sqrt(k)


def test_strata_variance_on_jittered_strata_of_a_linear_function():
    # one jittered sample per stratum of an 8 x 8 grid: the block contrasts cancel the linear
    # trend, so the estimate is the true variance (the spread of the means over many rounds)
    rng = np.random.default_rng(0)
    k1 = k2 = 8
    s = np.arange(k1 * k2)
    u = (s // k2 + rng.random((4000, k1 * k2))) / k1
    v = (s % k2 + rng.random((4000, k1 * k2))) / k2
    x = (3 * u + v + 0.3 * rng.standard_normal(u.shape))[..., None]
    est = strata_variance(x)[:, 0].mean()
    true = x.mean(axis=1)[:, 0].var()
    assert 0.8 < est / true < 1.25, (est, true)


def test_reported_stderr_against_the_spread_of_independent_runs():
    # an open box with a small lamp (light sampling, crease re-lighting, gather): the reported
    # stderr_mean against the spread of the output over independent seeds
    V, T, owner = inward_box(3)
    keep = owner != 4  # open front
    T, owner = T[keep], owner[keep]
    rho = np.where((owner == 2)[:, None], [0.6, 0.1, 0.1], np.where((owner == 3)[:, None], [0.1, 0.6, 0.1], 0.7))
    c = V[T].mean(axis=1)
    lamp = (owner == 1) & (np.abs(c[:, 0] - 0.5) < 0.17) & (np.abs(c[:, 1] - 0.5) < 0.17)
    emit = np.where(lamp[:, None], 5.0, 0.0) * np.ones(3)
    floor = np.flatnonzero(owner == 0)[::3]
    pts = (c[floor] + [0, 0, 0], np.tile([0.0, 0.0, 1.0], (len(floor), 1)), rho[floor], emit[floor])
    runs, reported = [], []
    for seed in range(6):
        res = radiosity(V, T, rho, emit, RadiositySettings(samples=64, seed=seed), points=pts)
        runs.append(res.radiance)
        reported.append(res.summary()["stderr_mean"])
    actual = np.std(runs, axis=0, ddof=1).mean()
    ratio = np.mean(reported) / actual
    assert 0.5 < ratio < 2.0, (np.mean(reported), actual)


@pytest.mark.parametrize("k", [16, 64])
def test_reported_stderr_under_a_large_lamp_against_the_spread_over_seeds(k):
    # a grey floor under a unit lamp 1 above (an occluder: the floor's light is the lamp's
    # direct light alone, from the Sobol light samples): where the integrand is smooth the
    # block contrast of jittered strata overstated the error 2.7x (16) and 5x (64) on average,
    # the plane fit in the net's own (u1, u2) 1.3x / 1.8x (worst vertex 2.1x / 3.6x: the
    # triangle's square-root map bends the integrand in u1); fitted where the samples fell on
    # the lamp, against the spread of 32 independent runs: the mean 1.00x / 1.33x, the median
    # vertex 0.92x / 1.12x, every vertex within 0.50-2.84x
    from scenes import merge

    V, T, owner = merge([quad((-1, -1, 0), (2, 0, 0), (0, 2, 0), 4), quad((-0.5, -0.5, 1), (0, 1, 0), (1, 0, 0), 1)])
    rho = np.where((owner == 0)[:, None], 0.5, 0.0) * np.ones(3)
    emit = np.where((owner == 1)[:, None], 2.0, 0.0) * np.ones(3)
    g = np.linspace(-1, 1, 5)
    P = np.stack(np.meshgrid(g, g, [0.0], indexing="ij"), axis=-1).reshape(-1, 3)
    pts = (P, np.tile([0.0, 0.0, 1.0], (len(P), 1)), np.full((len(P), 3), 0.5), np.zeros((len(P), 3)))
    runs, reported = [], []
    for seed in range(32):
        res = radiosity(V, T, rho, emit, RadiositySettings(samples=k, seed=seed), reflects=owner == 0, points=pts)
        runs.append(res.radiance[:, 0])
        reported.append(res.stderr[:, 0])
    spread, reported = np.std(runs, axis=0, ddof=1), np.mean(reported, axis=0)
    ratio = reported / spread
    assert 0.6 < reported.mean() / spread.mean() < 1.6, (reported.mean(), spread.mean())
    assert 0.6 < np.median(ratio) < 1.5 and 0.4 < ratio.min() and ratio.max() < 3.0, ratio


@pytest.mark.skipif("embree" not in available_engines(), reason="embreex is not installed")
def test_native_closest_hits_equal_embreex_ray_for_ray():
    if not native.available():
        pytest.skip("advgfx_native (its ABI) is not installed here")
    rng = np.random.default_rng(0)
    k = 300
    C = rng.uniform(-1, 1, (k, 3))
    V = (C[:, None, :] + rng.normal(0, 0.2, (k, 3, 3))).reshape(-1, 3)
    eng = make_engine(V, np.arange(3 * k).reshape(k, 3), "embree", back_faces=True)
    if getattr(eng, "_packets", None) is None:
        pytest.skip("the scene was built through embreex's constructor (no RTCScene for packets)")
    o, d = random_rays(2, 5003)  # not a multiple of the packet width
    tf = rng.uniform(0.5, 3, len(o))
    fast = closest_hit(eng, o, d, tf)
    old = native.use_native(False)
    try:
        slow = closest_hit(eng, o, d, tf)
    finally:
        native.use_native(old)
    assert 0.1 < (slow[0] >= 0).mean() < 0.9
    assert np.array_equal(fast[0], slow[0])
    assert np.array_equal(fast[1], slow[1])


@pytest.mark.skipif("embree" not in available_engines(), reason="embreex is not installed")
def test_native_light_samples_equal_the_numpy_ones():
    # the emitters' light samples made and traced in C (advgfx_rad_light8) against the numpy
    # form, sample for sample, in an open box with a lamp (some shadow rays blocked by a block)
    if not native.available():
        pytest.skip("advgfx_native (its ABI) is not installed here")
    from scenes import merge

    V, T, owner = merge([inward_box(3)[:2], quad((0.3, 0.3, 0.5), (0.3, 0, 0), (0, 0.3, 0), 1)])
    P = split_patches(V, T)
    c = P.corners.mean(axis=1)
    emit = np.where(((c[:, 2] > 0.99) & (np.abs(c[:, 0] - 0.5) < 0.17))[:, None], [4.0, 3.0, 2.0], 0.0)
    eng = make_engine(P.corners.reshape(-1, 3), np.arange(3 * len(P)).reshape(-1, 3), "embree", back_faces=True)
    if getattr(eng, "_packets", None) is None:
        pytest.skip("the scene was built through embreex's constructor (no RTCScene for packets)")
    sampler = EmitterSampler(P, emit)
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(0.05, 0.95, (2100, 2)), np.full(2100, 1e-3)])  # 33,600: two threads
    Nn = np.tile([0.0, 0.0, 1.0], (2100, 1))
    fast = sampler.incident(eng, X, Nn, 16, np.random.default_rng(1))
    old = native.use_native(False)
    try:
        slow = sampler.incident(eng, X, Nn, 16, np.random.default_rng(1))
    finally:
        native.use_native(old)
    assert 0 < (fast[0][:, 0] > 0).mean() and fast[1].max() > 0
    assert np.allclose(fast[0], slow[0], rtol=1e-9, atol=0) and np.allclose(fast[1], slow[1], rtol=1e-6, atol=1e-300)


def test_back_sides_are_solved_against_the_analytic_form_factor():
    # an emitting unit square (normal +z) and, 1 above, a grey one facing away from it (normal
    # +z too): its back side's mean radiance is ρ E F with F = 0.199825 (parallel squares)
    from scenes import merge

    V, T, owner = merge([quad((0, 0, 0), (1, 0, 0), (0, 1, 0), 2), quad((0, 0, 1), (1, 0, 0), (0, 1, 0), 2)])
    rho = np.where((owner == 1)[:, None], 0.5, 0.0) * np.ones(3)
    emit = np.where((owner == 0)[:, None], 1.0, 0.0) * np.ones(3)
    res = radiosity(V, T, rho, emit, RadiositySettings(samples=2048, patch_size=0.5))
    s = res.summary()
    assert s["back_patches"] == 32 and s["lost_on_backs"] == 0
    backs = slice(len(res.patches) - s["back_patches"], None)
    A = res.patches.area[backs]
    mean = (res.patch_radiance[backs, 0] * A).sum() / A.sum()
    se = np.sqrt((res.patch_stderr[backs, 0] ** 2 * A**2).sum()) / A.sum()
    assert abs(mean - 0.5 * 0.199825) < 4 * se + 1e-4, (mean, se)
    assert abs(s["energy_balance"]) < 0.01
    # one-sided, that light is lost and said so
    one = radiosity(V, T, rho, emit, RadiositySettings(samples=64, patch_size=0.5, two_sided=False)).summary()
    assert one["back_patches"] == 0 and one["lost_on_backs"] > 0.1 * one["emitted"]
