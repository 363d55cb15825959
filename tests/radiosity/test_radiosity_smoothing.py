"""The radiosity vertex fit (``radiosity.smoothing``): against a closed form across a sharp
shadow, its reported error against the truth, a crease it must not cross, the C kernel against
the numpy form (no bpy needed)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from scenes import merge, quad  # noqa: E402

from addon.geometry import native  # noqa: E402
from addon.geometry.radiosity import RadiositySettings, radiosity  # noqa: E402
from addon.geometry.radiosity.smoothing import sheet_pairs, smooth_vertices  # noqa: E402

LAMP = (-0.5, 0.5, -0.5, 0.5)  # a unit lamp at height 1, facing down
OCCLUDER = (-0.6, 0.1, -0.25, 0.25)  # a black card at height 0.5 under it


def _rect_factor(px, py, x0, x1, y0, y1, height):
    """Form factor from points (px, py) of the floor (normal up) to the rectangle [x0, x1] x
    [y0, y1] parallel to it at ``height`` (Howell's catalogue C-12 for a point under a corner,
    combined by inclusion-exclusion: the corner form is odd in each side)."""
    def corner(a, b):
        a, b = a / height, b / height
        p, q = np.sqrt(1 + a * a), np.sqrt(1 + b * b)
        return (a / p * np.arctan(b / p) + b / q * np.arctan(a / q)) / (2 * math.pi)
    x0, x1, y0, y1 = x0 - px, x1 - px, y0 - py, y1 - py
    return corner(x1, y1) - corner(x0, y1) - corner(x1, y0) + corner(x0, y0)


def _shadowed_floor(P, emit=2.0, rho=0.5, card=0.5):
    """The exact radiance of the floor under the lamp and the card: the lamp's form factor less
    that of its part hidden by the card (the card projected from the point onto the lamp's
    plane is a rectangle; the floor sees no other surface, the lamp and the card are black)."""
    px, py = P[:, 0], P[:, 1]
    k = 1.0 / card
    x0, x1 = np.maximum(px + (OCCLUDER[0] - px) * k, LAMP[0]), np.minimum(px + (OCCLUDER[1] - px) * k, LAMP[1])
    y0, y1 = np.maximum(py + (OCCLUDER[2] - py) * k, LAMP[2]), np.minimum(py + (OCCLUDER[3] - py) * k, LAMP[3])
    hidden = np.where((x1 > x0) & (y1 > y0), _rect_factor(px, py, x0, np.maximum(x1, x0), y0, np.maximum(y1, y0),
                                                          1.0), 0.0)
    return rho * emit * (_rect_factor(px, py, *LAMP, 1.0) - hidden)


def _quads(n):
    """(offsets, corners) of :func:`scenes.quad`'s (n + 1)^2 grid as n^2 quads."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    return np.arange(0, 4 * n * n + 1, 4), np.stack([a, a + n + 1, a + n + 2, a + 1], axis=1).ravel()


def test_the_fit_lowers_the_error_against_a_shadow_closed_form_and_keeps_its_edge():
    # a 2 m floor of 24 x 24 quads under the lamp, a card casting a sharp shadow (penumbra ~3
    # quads wide), 16 rays, 8 seeds. Measured: mean error against the closed form 0.0051 ->
    # 0.0026 (82% of the vertices smoothed); on the tenth of the vertices where the exact
    # field is steepest (the penumbra) 0.0118 -> 0.0054; the mean square error over the
    # reported variance 1.2 overall, 1.0-1.2 on the edge (unsmoothed 0.74: its stderr is the
    # stratified estimate, on the safe side)
    n = 24
    Vf, Tf = quad((-1, -1, 0), (2, 0, 0), (0, 2, 0), n)
    V, T, owner = merge([(Vf, Tf), quad((-0.5, -0.5, 1), (0, 1, 0), (1, 0, 0), 2),
                         quad((OCCLUDER[0], OCCLUDER[2], 0.5), (0, OCCLUDER[3] - OCCLUDER[2], 0),
                              (OCCLUDER[1] - OCCLUDER[0], 0, 0), 1)])
    rho = np.where((owner == 0)[:, None], 0.5, 0.0) * np.ones(3)
    emit = np.where((owner == 1)[:, None], 2.0, 0.0) * np.ones(3)
    k = len(Vf)
    up = np.tile([0.0, 0.0, 1.0], (k, 1))
    pts = (Vf, up, np.full((k, 3), 0.5), np.zeros((k, 3)))
    offsets, corners = _quads(n)
    exact = _shadowed_floor(Vf)[:, None]
    grad = np.gradient(exact[:, 0].reshape(n + 1, n + 1))
    edge = (np.abs(grad[0]) + np.abs(grad[1])).ravel() > np.quantile(np.abs(grad[0]) + np.abs(grad[1]), 0.9)
    raw, fit, raw_err, fit_err, kept = [], [], [], [], []
    for seed in range(8):
        res = radiosity(V, T, rho, emit, RadiositySettings(samples=16, seed=seed), reflects=owner == 0, points=pts)
        L, err, smoothed = smooth_vertices(Vf, offsets, corners, up, res.radiance, res.stderr, pts[2], pts[3])
        raw.append(res.radiance), fit.append(L), raw_err.append(res.stderr), fit_err.append(err)
        kept.append(smoothed.mean())
    raw, fit, raw_err, fit_err = (np.array(x) for x in (raw, fit, raw_err, fit_err))
    assert np.mean(kept) > 0.5, np.mean(kept)
    assert np.abs(fit - exact).mean() < 0.7 * np.abs(raw - exact).mean(), (np.abs(fit - exact).mean(),
                                                                           np.abs(raw - exact).mean())
    # the penumbra is not blurred beyond the error the fit reports (nor beyond the vertices' own)
    on_edge = (fit - exact)[:, edge]
    assert np.abs(on_edge).mean() < np.abs((raw - exact)[:, edge]).mean()
    assert 0.5 < (on_edge**2).mean() / (fit_err[:, edge] ** 2).mean() < 2.0
    assert 0.5 < ((fit - exact) ** 2).mean() / (fit_err**2).mean() < 2.0
    assert 0.3 < ((raw - exact) ** 2).mean() / (raw_err**2).mean() < 2.0  # off: the bare gather's check


def _folded(n=8):
    """One mesh: a floor (z = 0, y <= 0) and a wall (y = 0, z >= 0) of n x n quads each,
    sharing the crease's vertices (normals: up, -y, and their mean on the crease)."""
    s = np.linspace(0, 1, n + 1)
    floor = np.stack(np.meshgrid(s, s - 1, [0.0], indexing="ij"), axis=-1).reshape(-1, 3)  # y from -1 to 0
    wall = np.stack(np.meshgrid(s, [0.0], s[1:], indexing="ij"), axis=-1).reshape(n + 1, n, 3)
    V = np.concatenate([floor, wall.reshape(-1, 3)])
    grid = np.arange((n + 1) * (n + 1)).reshape(n + 1, n + 1)  # floor [x, y]
    wall_ids = np.concatenate([grid[:, -1:], len(floor) + np.arange((n + 1) * n).reshape(n + 1, n)], axis=1)
    quads = []
    for g in (grid, wall_ids):
        a, b, c, d = g[:-1, :-1], g[1:, :-1], g[1:, 1:], g[:-1, 1:]
        quads.append(np.stack([a, b, c, d], axis=-1).reshape(-1, 4))
    quads = np.concatenate(quads)
    N = np.where((V[:, 2] > 0)[:, None], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0])
    crease = (V[:, 1] == 0) & (V[:, 2] == 0)
    N[crease] = [0.0, -math.sqrt(0.5), math.sqrt(0.5)]
    return V, np.arange(0, 4 * len(quads) + 1, 4), quads.ravel(), N, crease


def test_the_fit_does_not_cross_a_crease():
    # incident light 1 on the floor, 0 on the wall, 0.5 on the crease, noise 0.01: every value
    # stays within 4 noise of its own side's after the fit, and none of the sheet's pairs
    # joins the two sides or the crease
    V, offsets, corners, N, crease = _folded()
    indptr, adj = sheet_pairs(offsets, corners, N)
    side = np.where(crease, 2, (V[:, 2] > 0).astype(int))
    owner = np.repeat(np.arange(len(V)), np.diff(indptr))
    assert len(adj) and np.all(side[owner] == side[adj])
    truth = np.select([crease, V[:, 2] > 0], [0.5, 0.0], 1.0)[:, None] * np.ones(3)
    rng = np.random.default_rng(0)
    L = truth + 0.01 * rng.standard_normal(truth.shape)
    err = np.full(truth.shape, 0.01)
    out, out_err, smoothed = smooth_vertices(V, offsets, corners, N, L, err, np.ones_like(L), np.zeros_like(L))
    assert smoothed[~crease].mean() > 0.5 and not smoothed[crease].any()
    assert np.all(np.abs(out - truth) < 0.04) and np.all(out_err[smoothed] < 0.01)


@pytest.mark.skipif(not native.available(), reason="the native library is not installed")
def test_native_fit_equals_the_numpy_one():
    V, offsets, corners, N, crease = _folded(10)
    rng = np.random.default_rng(1)
    x, y, z = V.T
    # a quadratic incident light with noise, under a reflectance and an emission with steps
    light = (0.3 + 0.2 * x - 0.1 * y * y + 0.4 * z)[:, None] * [1.0, 0.5, 2.0]
    sigma = 0.02 * rng.uniform(0.8, 1.2, light.shape)
    rho, emit = rng.uniform(0.2, 0.9, light.shape), np.where((x > 0.5)[:, None], 1.0, 0.0) * np.ones(3)
    L, err = emit + rho * (light + sigma * rng.standard_normal(light.shape)), rho * sigma
    a = smooth_vertices(V, offsets, corners, N, L, err, rho, emit)
    native.use_native(False)
    try:
        b = smooth_vertices(V, offsets, corners, N, L, err, rho, emit)
    finally:
        native.use_native(True)
    assert a[2].mean() > 0.5 and np.array_equal(a[2], b[2])
    assert np.allclose(a[0], b[0], rtol=0, atol=1e-12) and np.allclose(a[1], b[1], rtol=0, atol=1e-12)


def _surface(V, offsets, corners, rho, emission, role, uv=None):
    from addon.geometry.radiosity.scene import Surface, SurfaceMaterial

    return Surface(V=V, offsets=offsets, corners=corners, material_index=np.zeros(len(offsets) - 1, np.int64),
                   materials=[SurfaceMaterial(np.full(3, rho), np.full(3, emission))], uv=uv, role=role)


@pytest.mark.parametrize("target", ["VERTEX", "IMAGE"])
def test_the_scene_bake_smooths_both_targets_against_the_closed_form(target):
    # the shadowed floor as the scene's receiver (lamp and card occluders), 16 rays, 4 seeds:
    # smoothing on lowers the error against the closed form at the vertices and at the texel
    # centres (the image through the AO image target's 7 x 7 fit); off smooths nothing.
    # Measured: vertices 0.0043 -> 0.0020, texels (32 x 32) 0.0045 -> 0.0017
    from addon.geometry.occlusion.ao import drive
    from addon.geometry.radiosity.scene import scene_steps

    n = 24
    Vf, _ = quad((-1, -1, 0), (2, 0, 0), (0, 2, 0), n)
    offsets, corners = _quads(n)
    floor = _surface(Vf, offsets, corners, 0.5, 0.0, "RECEIVER", uv=(Vf[corners, :2] + 1) / 2)
    lamp = _surface(np.array([[-0.5, -0.5, 1], [-0.5, 0.5, 1], [0.5, 0.5, 1], [0.5, -0.5, 1]]), np.array([0, 4]),
                    np.arange(4), 0.0, 2.0, "OCCLUDER")
    x0, x1, y0, y1 = OCCLUDER
    card = _surface(np.array([[x0, y0, 0.5], [x0, y1, 0.5], [x1, y1, 0.5], [x1, y0, 0.5]]), np.array([0, 4]),
                    np.arange(4), 0.0, 0.0, "OCCLUDER")
    errors = {}
    for smoothing in (False, True):
        e, counts = [], []
        for seed in range(4):
            settings = RadiositySettings(samples=16, seed=seed, smoothing=smoothing)
            result, ((L, err, texels, smoothed),) = drive(scene_steps([floor, lamp, card], settings, target=target,
                                                                      image_size=32))
            if texels is None:
                P = Vf
            else:
                row, col = texels.index // 32, texels.index % 32
                P = np.stack([2 * (col + 0.5) / 32 - 1, 2 * (row + 0.5) / 32 - 1], axis=1)
            e.append(np.abs(L - _shadowed_floor(P)[:, None]).mean())
            counts.append(0 if smoothed is None else smoothed.mean())
            assert np.array_equal(result.radiance, L) and ("smoothing" in result.phases) == smoothing
        errors[smoothing] = np.mean(e)
        assert (np.mean(counts) > 0.5) if smoothing else (np.mean(counts) == 0)
    assert errors[True] < 0.7 * errors[False], errors


def test_the_fit_is_the_same_at_every_scale():
    # the window's coordinates are scaled to its own size: a mesh at 1e-9 or 1e9 smooths alike
    V, offsets, corners, N, _crease = _folded()
    rng = np.random.default_rng(2)
    L = 0.5 + 0.01 * rng.standard_normal((len(V), 3))
    args = (np.full(L.shape, 0.01), np.ones_like(L), np.zeros_like(L))
    unit = smooth_vertices(V, offsets, corners, N, L, *args)
    assert unit[2].any()
    for s in (1e-9, 1e9):
        got = smooth_vertices(V * s, offsets, corners, N, L, *args)
        assert np.array_equal(got[2], unit[2]) and np.allclose(got[0], unit[0], rtol=0, atol=1e-12)
