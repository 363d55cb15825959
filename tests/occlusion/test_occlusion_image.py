"""Texture AO kernel: UV rasterization, margin dilation, and the analytic case through the image.

Oracles: the texel centres of a UV triangle are found by brute force (every texel, three edge
signs); the AO of a ground-plane texel under a square occluder is 1 - the square's exact form
factor (Lambert's contour integral, as in test_occlusion.py) at the texel's world position,
which for a plane unwrapped by ``uv = (x, y) / L + 1/2`` is known in closed form.
"""

import math

import numpy as np
import pytest

from addon.geometry.occlusion.texels import corner_triangles, dilate, rasterize_uv
from addon.geometry.occlusion.ao import AOSettings
from addon.geometry.occlusion.targets import ao_image, texel_ambient_occlusion
from test_occlusion import UP, polygon_form_factor, square


def _inside(tri, P):
    """(k,) bool: points ``P`` (k, 2) in the closed triangle ``tri`` (3, 2), either orientation."""
    a, b, c = tri
    cross = lambda o, u: (u[0] - o[0]) * (P[:, 1] - o[1]) - (u[1] - o[1]) * (P[:, 0] - o[0])  # noqa: E731
    d = np.stack([cross(a, b), cross(b, c), cross(c, a)])
    return (d >= 0).all(axis=0) | (d <= 0).all(axis=0)


def _centres(size):
    j, i = np.divmod(np.arange(size * size), size)
    return np.stack([(i + 0.5) / size, (j + 0.5) / size], axis=1)


def test_rasterize_matches_brute_force_and_reconstructs_centres():
    rng = np.random.default_rng(1)
    uv = rng.uniform(-0.1, 1.1, (3 * 60, 2))  # some triangles leave the image: clipped
    T = np.arange(len(uv)).reshape(-1, 3)
    size = 48
    texels = rasterize_uv(uv, T, size)
    C = _centres(size)
    brute = np.zeros(size * size, dtype=bool)
    for tri in uv[T]:
        brute |= _inside(tri, C)
    assert np.array_equal(np.flatnonzero(brute), texels.index)
    assert np.all(np.diff(texels.index) > 0)  # each texel once
    # each texel's triangle holds its centre, and the barycentrics give it back
    P = (uv[T[texels.triangle]] * texels.bary[:, :, None]).sum(axis=1)
    assert np.abs(P - C[texels.index]).max() < 1e-12
    assert np.all(texels.bary >= 0) and np.allclose(texels.bary.sum(axis=1), 1)
    assert texels.overlapping > 0  # random triangles overlap


def test_shared_edges_cover_each_centre_once():
    # the diagonal of the unit square passes through the centres (i + .5, i + .5): found by both
    # triangles, kept once; no centre is lost between the two triangles
    uv = [[0, 0], [1, 0], [1, 1], [0, 1]]
    texels = rasterize_uv(uv, corner_triangles([0, 4]), 16)
    assert np.array_equal(texels.index, np.arange(256)) and texels.overlapping == 0
    # degenerate UV triangles (zero area) cover nothing and raise nothing
    assert len(rasterize_uv([[0.5, 0.5]] * 3, [[0, 1, 2]], 16).index) == 0


def test_dilation_fills_the_margin_and_never_overwrites_islands():
    size = 40
    covered = np.zeros((size, size), dtype=bool)
    covered[5:12, 5:15] = True  # island A
    covered[25:30, 20:36] = True  # island B
    values = np.where(covered, 0.0, np.nan)
    values[5:12, 5:15] = 0.25
    rng = np.random.default_rng(2)
    values[25:30, 20:36] = rng.uniform(0.5, 0.9, (5, 16))
    margin = 3
    out, filled = dilate(values, covered, margin)
    # the margin is every texel within Chebyshev distance `margin` of an island (8-neighbour passes)
    jj, ii = np.nonzero(covered)
    J, I = np.mgrid[:size, :size]
    cheb = np.full((size, size), np.inf)
    for j, i in zip(jj, ii):
        cheb = np.minimum(cheb, np.maximum(abs(J - j), abs(I - i)))
    assert np.array_equal(filled, cheb <= margin)
    assert np.array_equal(out[covered], values[covered])  # islands untouched, bit for bit
    near_a = filled & ~covered & (J < 18)
    assert np.all(out[near_a] == 0.25)  # a constant island extends with its value
    near_b = filled & ~covered & (J > 18)
    assert np.all((out[near_b] >= 0.5) & (out[near_b] <= 0.9))  # means of island values
    assert np.isnan(out[~filled]).all()  # beyond the margin: left alone
    same, f0 = dilate(values, covered, 0)
    assert np.array_equal(f0, covered)
    with pytest.raises(ValueError):
        dilate(values, covered, -1)


def _ground_plane(L=6.0, n_side=6):
    """A plane z = 0 of side L unwrapped onto the whole image: uv = (x, y) / L + 1/2."""
    V, T = square(L / 2, 0.0, n_side)
    offsets = np.arange(0, 3 * len(T) + 1, 3)
    corners = T.ravel()
    uv = V[corners, :2] / L + 0.5
    return V, offsets, corners, uv


def _texel_means(texels, uv, corners, L, poly, grid=16):
    """The oracle of a texel bake: the exact AO (1 - the square's form factor) averaged over
    the part of each texel's square inside its UV triangle (``grid`` x ``grid`` midpoints, the
    triangle test by edge signs), as Cycles defines a baked texel; and the AO at the centres."""
    size = texels.size
    j, i = np.divmod(texels.index, size)
    t = (np.arange(grid) + 0.5) / grid - 0.5
    sub = np.stack(np.meshgrid(t, t, indexing="xy"), -1).reshape(-1, 2)
    CT = corner_triangles(np.arange(0, len(corners) + 1, 3))
    ao = lambda q: 1 - polygon_form_factor(np.array([*(q - 0.5) * L, 0.0]), UP, poly)  # noqa: E731
    means, centres = [], []
    for k in range(len(texels.index)):
        c = (np.array([i[k], j[k]]) + 0.5) / size
        q = c + sub / size
        q = q[_inside(uv[CT[texels.triangle[k]]], q)]
        means.append(np.mean([ao(x) for x in q]))
        centres.append(ao(c))
    return np.array(means), np.array(centres)


def test_plane_under_a_square_through_the_image_matches_the_closed_form():
    # a coarse image of a plane under a low square: the AO bends sharply across a texel, so
    # the texel *mean* (Cycles' definition, what we bake) and the value at the texel's centre
    # (what we baked before) are told apart by many standard errors
    L, half, h, size = 6.0, 1.0, 0.3, 8
    V, offsets, corners, uv = _ground_plane(L, 2)  # triangles of 4 x 4 texels
    roof = square(half, h)
    poly = [[-half, -half, h], [half, -half, h], [half, half, h], [-half, half, h]]
    texels, res = texel_ambient_occlusion(V, offsets, corners, uv, size, occluders=[roof],
                                          settings=AOSettings(samples=4096, seed=4))
    assert len(texels.index) == size * size  # the layout covers every texel
    mean, centre = _texel_means(texels, uv, corners, L, poly)
    assert np.all(np.abs(res.ao - mean) <= 4.5 * res.stderr + 2e-3), np.abs(res.ao - mean).max()
    z = (res.ao - mean)[res.stderr > 0] / res.stderr[res.stderr > 0]
    assert np.mean(z ** 2) < 1.5  # and as a whole the errors are as reported (or smaller)
    assert np.abs(centre - mean).max() > 0.03 and np.abs(res.ao - centre).max() > 10 * res.stderr.max()
    # footprint=False: the value at each centre
    _, at = texel_ambient_occlusion(V, offsets, corners, uv, size, occluders=[roof],
                                    settings=AOSettings(samples=4096, seed=4), footprint=False)
    assert np.all(np.abs(at.ao - centre) <= 4.5 * at.stderr + 2e-3), np.abs(at.ao - centre).max()
    ao, stderr, covered, filled = ao_image(texels, res, margin=4)
    assert covered.all() and np.allclose(ao.ravel()[texels.index], res.ao)


def test_reported_texel_error_is_the_spread_over_seeds():
    # the per-texel standard error against the actual spread of 16 independent bakes
    L, half, h, size = 6.0, 1.0, 0.5, 12
    V, offsets, corners, uv = _ground_plane(L)
    for samples in (64, 256):
        runs = [texel_ambient_occlusion(V, offsets, corners, uv, size, occluders=[square(half, h)],
                                        settings=AOSettings(samples=samples, seed=100 + k))[1] for k in range(16)]
        ao = np.array([r.ao for r in runs])
        reported = np.sqrt((np.array([r.stderr for r in runs]) ** 2).mean())
        actual = np.sqrt(ao.var(axis=0, ddof=1).mean())
        assert 1 / 1.5 < reported / actual < 1.5, (samples, reported, actual)


def test_footprint_rays_native_and_numpy_agree():
    from addon.geometry import native

    if not native.available():
        pytest.skip(f"native kernels not loaded: {native._STATE['why']}")
    # a flat plane (the centre's frame for every ray) and a smooth-shaded ridge (a frame a ray)
    plane = _ground_plane(6.0)
    ridge = (np.array([[-1, -1, 0], [0, -1, 1], [1, -1, 0], [-1, 1, 0], [0, 1, 1], [1, 1, 0]], float),
             np.array([0, 4, 8]), np.array([0, 1, 4, 3, 1, 2, 5, 4]),
             np.array([[0, 0], [0.5, 0], [0.5, 1], [0, 1], [0.5, 0], [1, 0], [1, 1], [0.5, 1]], float))
    for (V, offsets, corners, uv), sampler in ((plane, "sobol"), (plane, "jitter"), (ridge, "sobol")):
        out = []
        for on in (True, False):
            old = native.use_native(on)
            try:
                out.append(texel_ambient_occlusion(V, offsets, corners, uv, 16, occluders=[square(1.0, 1.4)],
                                                   settings=AOSettings(samples=64, sampler=sampler),
                                                   smoothing=False)[1])  # the rays alone
            finally:
                native.use_native(old)
        # the same rays, up to float rounding of a few of them
        assert np.mean(out[0].ao == out[1].ao) > 0.99 and np.abs(out[0].ao - out[1].ao).max() <= 2 / 64
        assert 0.05 < out[0].ao.std()  # the occluder shades the texels differently


def test_islands_get_a_margin_in_the_image_and_uncovered_texels_stay_open():
    # the plane unwrapped onto the lower-left quarter only: the margin grows beyond it
    V, offsets, corners, uv = _ground_plane(4.0, 2)
    uv = uv * 0.5
    texels, res = texel_ambient_occlusion(V, offsets, corners, uv, 32, occluders=[square(1.0, 0.5)],
                                          settings=AOSettings(samples=64))
    ao, stderr, covered, filled = ao_image(texels, res, margin=5)
    assert covered[:16, :16].all() and not covered[16:, :].any() and not covered[:, 16:].any()
    assert filled[:21, :21].all() and not filled[21:, :].any()
    assert np.all(ao[~filled] == 1.0) and np.all(stderr[~filled] == 0.0)
    edge = ao[15, :16]  # the margin above the island is made of its edge row's values
    assert np.all((ao[16:21, :16] >= edge.min()) & (ao[16:21, :16] <= edge.max()))


def test_bad_image_size_and_uvs_are_refused():
    V, offsets, corners, uv = _ground_plane()
    for size in (0, -4, 16385, 2.5, True):
        with pytest.raises(ValueError, match="image size"):
            texel_ambient_occlusion(V, offsets, corners, uv, size)
    with pytest.raises(ValueError, match="UV map has"):
        texel_ambient_occlusion(V, offsets, corners, uv[:-1], 16)
    bad = uv.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        texel_ambient_occlusion(V, offsets, corners, bad, 16)
    with pytest.raises(ValueError, match="no texel"):
        texel_ambient_occlusion(V, offsets, corners, uv + 5.0, 16)


def test_flat_faces_use_the_face_normal():
    # a roof ridge: two faces at 90 degrees; smooth shading bends texel normals toward the
    # bisector, flat shading keeps each face's own normal, and the AO differs as predicted
    V = np.array([[-1, -1, 0], [0, -1, 1], [1, -1, 0], [-1, 1, 0], [0, 1, 1], [1, 1, 0]], float)
    offsets = np.array([0, 4, 8])
    corners = np.array([0, 1, 4, 3, 1, 2, 5, 4])
    uv = np.array([[0, 0], [0.5, 0], [0.5, 1], [0, 1], [0.5, 0], [1, 0], [1, 1], [0.5, 1]], float)
    _, flat = texel_ambient_occlusion(V, offsets, corners, uv, 8, sharp_faces=np.array([True, True]),
                                      settings=AOSettings(samples=64))
    assert np.allclose(flat.ao, 1.0, rtol=0, atol=1e-8)  # a convex roof alone, each face open over its hemisphere
    assert math.isfinite(flat.stderr.sum())
