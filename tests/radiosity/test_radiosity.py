"""Radiosity kernel: closest hits ray for ray across engines, analytic form factors, row sums,
the furnace for ρ from 0 to 0.95, and the energy balance of a closed scene (no bpy needed)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from meshes import random_rays  # noqa: E402
from scenes import inward_box, merge, quad  # noqa: E402

from addon.geometry.occlusion.closest import closest_hit  # noqa: E402
from addon.geometry.occlusion.raycast import available_engines, make_engine  # noqa: E402
from addon.geometry.radiosity import RadiositySettings, form_factors, radiosity, split_patches  # noqa: E402


def _soup(seed=0, k=200):
    rng = np.random.default_rng(seed)
    C = rng.uniform(-1, 1, (k, 3))
    V = (C[:, None, :] + rng.normal(0, 0.2, (k, 3, 3))).reshape(-1, 3)
    return V, np.arange(3 * k).reshape(k, 3)


def test_closest_hit_agrees_ray_for_ray_across_engines():
    V, T = _soup()
    o, d = random_rays(1, 2000)
    hits = {e: closest_hit(make_engine(V, T, e), o, d) for e in available_engines()}
    ref_prim, ref_t = hits["numpy"]
    assert 0.1 < (ref_prim >= 0).mean() < 0.9
    for name, (prim, t) in hits.items():
        assert (prim == ref_prim).all(), name
        met = prim >= 0
        assert np.allclose(t[met], ref_t[met], atol=1e-5), name
        assert np.isinf(t[~met]).all()


def test_closest_hit_respects_tfar():
    V, T = quad((-1, -1, 1), (2, 0, 0), (0, 2, 0))
    eng = make_engine(V, T, "numpy")
    o = np.zeros((2, 3))
    d = np.tile([0.0, 0.0, 1.0], (2, 1))
    prim, t = closest_hit(eng, o, d, np.array([0.5, 2.0]))
    assert prim[0] == -1 and prim[1] >= 0 and abs(t[1] - 1) < 1e-12


def test_split_patches_keeps_area_and_normals():
    V, T, _ = inward_box(2)
    P = split_patches(V, T, 0.2)
    assert len(P) == len(T) * 16  # longest edge sqrt(2)/2 = 0.71: 4 x 4
    assert np.isclose(P.area.sum(), 6.0)
    assert np.allclose(np.linalg.norm(P.normal, axis=1), 1)


def _factor(a, b, samples):
    """Form factor from the two-triangle square ``a`` to ``b`` by the kernel's rays."""
    V, T, owner = merge([a, b])
    P = split_patches(V, T)
    eng = make_engine(P.corners.reshape(-1, 3), np.arange(3 * len(P)).reshape(-1, 3), back_faces=True)
    links = form_factors(eng, P, samples, seed=3)
    src_a = owner[P.triangle[links.src]] == 0
    dst_b = owner[P.triangle[links.dst]] == 1
    area = P.area[links.src]
    F = (links.weight * area)[src_a & dst_b].sum() / P.area[owner[P.triangle] == 0].sum()
    return F, np.sqrt(F * (1 - F) / (2 * samples))


@pytest.mark.parametrize("geometry, exact", [("parallel", 0.199825), ("perpendicular", 0.200044)])
def test_analytic_form_factors(geometry, exact):
    a = quad((0, 0, 0), (1, 0, 0), (0, 1, 0))  # unit square, normal +z
    b = quad((0, 0, 1), (0, 1, 0), (1, 0, 0)) if geometry == "parallel" else quad((0, 0, 0), (0, 1, 0), (0, 0, 1))
    F, se = _factor(a, b, 1 << 15)
    assert abs(F - exact) < 4 * se + 1e-4, (F, exact, se)


def test_closed_box_row_sums_are_one():
    V, T, _ = inward_box(3)
    P = split_patches(V, T, 0.25)
    eng = make_engine(P.corners.reshape(-1, 3), np.arange(3 * len(P)).reshape(-1, 3), back_faces=True)
    links = form_factors(eng, P, 32)
    assert np.allclose(links.row_sums(len(P)), 1.0)
    assert links.miss.max() == 0 and links.back.max() == 0


@pytest.mark.parametrize("rho", [0.0, 0.3, 0.5, 0.8, 0.9, 0.95])
def test_furnace(rho):
    V, T, _ = inward_box(2)
    P = split_patches(V, T, 0.3)
    k = len(P.centroid[::7])
    pts = (P.centroid[::7], P.normal[::7], np.full((k, 3), rho), np.full((k, 3), 1.5))
    res = radiosity(V, T, rho, 1.5, RadiositySettings(patch_size=0.3, samples=16, tolerance=1e-7,
                                                      max_iterations=2000), points=pts)
    exact = 1.5 / (1 - rho)
    s = res.summary()
    assert s["residual"] <= 1e-7
    # what is left of the geometric series bounds the error: residual ρ / (1 - ρ) of the total
    bound = exact * 1e-7 * (1 + 1 / (1 - rho)) + 1e-12
    assert np.abs(res.patch_radiance - exact).max() <= bound
    assert np.abs(res.radiance - exact).max() <= bound
    assert abs(s["energy_balance"] - s["residual"]) < 1e-9


def test_stiff_furnace_stops_at_max_iterations_and_says_how_far():
    V, T, _ = inward_box(1)
    res = radiosity(V, T, 0.95, 1.0, RadiositySettings(samples=8, tolerance=0, max_iterations=50))
    s = res.summary()
    assert s["iterations"] == 50
    assert np.isclose(s["residual"], 0.95**50, rtol=1e-9)
    assert np.allclose(res.patch_radiance, (1 - 0.95**51) / 0.05)


def test_energy_balance_of_a_closed_coloured_box():
    V, T, owner = inward_box(2)
    rho = np.array([[0.7, 0.7, 0.7], [0.7, 0.7, 0.7], [0.6, 0.1, 0.1], [0.1, 0.6, 0.1], [0.7, 0.7, 0.7],
                    [0.7, 0.7, 0.7]])[owner]
    emit = np.zeros((len(T), 3))
    emit[owner == 1] = 2.0  # the ceiling glows
    bal = []
    for samples in (16, 256):
        s = radiosity(V, T, rho, emit, RadiositySettings(patch_size=0.2, samples=samples, tolerance=1e-6)).summary()
        assert s["escaped"] == 0 and s["lost_on_backs"] == 0
        bal.append(abs(s["energy_balance"] - s["residual"]))
    # emitted = absorbed to the residual, up to the links' Monte Carlo reciprocity error
    assert bal[1] < 0.01 and bal[1] < bal[0] + 1e-3, bal



def test_fast_paths_give_the_plain_numbers_bit_for_bit(monkeypatch):
    """The shortcuts of the fixed costs (one einsum for the samples' mean, the CSR product for
    the sweeps, the patch split at one patch per face) must not change a single bit: the
    16-ray bake is hashed against the code before them, and here each against its plain form."""
    from addon.geometry.radiosity import solve
    from addon.geometry.radiosity.emitters import sample_mean
    from addon.geometry.radiosity.formfactors import form_factors as links_of
    from addon.geometry.radiosity.patches import _template

    rng = np.random.default_rng(3)
    for shape in ((845, 16, 3), (7, 9, 3), (5, 1024, 1), (3, 1, 3), (2, 4096, 3)):
        x = rng.random(shape) * 10.0 ** rng.uniform(-6, 6, (shape[0], 1, 1))
        assert np.array_equal(sample_mean(x), x.mean(axis=1))
    V, T, owner = inward_box(2)
    P = split_patches(V, T, 0.0)
    C = V[T]
    assert np.array_equal(P.corners, np.einsum("qab,mbx->mqax", _template(1), C).reshape(-1, 3, 3))
    assert np.array_equal(P.normal, np.cross(C[:, 1] - C[:, 0], C[:, 2] - C[:, 0]) / (2 * P.area)[:, None])
    links = links_of(make_engine(P.corners.reshape(-1, 3), np.arange(3 * len(P)).reshape(-1, 3), back_faces=True),
                     P, 16, seed=1)
    shuffled = rng.permutation(len(links.src))  # the back sides' links come unsorted
    for k in ("src", "dst", "weight", "count"):
        setattr(links, k, getattr(links, k)[shuffled])
    rho = np.where(owner[:, None] == 2, [0.6, 0.1, 0.1], [0.7, 0.7, 0.7])
    emit = np.where(owner[:, None] == 1, 2.0, 0.0) * np.ones(3)
    got = solve.gather(links, P.area, rho, emit, tolerance=1e-6)
    monkeypatch.setattr(solve, "_sp", None)
    plain = solve.gather(links, P.area, rho, emit, tolerance=1e-6)
    assert got.iterations == plain.iterations > 5
    for k in ("radiance", "incident", "stderr", "absorbed", "escaped"):
        assert np.array_equal(getattr(got, k), getattr(plain, k)), k
