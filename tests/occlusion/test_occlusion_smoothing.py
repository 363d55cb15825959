"""The texels' local quadratic fit (addon/geometry/occlusion/smoothing.py).

Oracles: fields known in closed form on a flat image (a quadratic, which the fit must keep
exactly; a step, which it must not smooth over), independent Gaussian noise of known variance
(the fitted value's spread over seeds against the reported one), two patches side by side in
the image (never mixed), and the patches of small meshes counted by hand.
"""

import numpy as np
import pytest

from addon.geometry.occlusion.smoothing import smooth_texels, surface_patches
from addon.geometry.occlusion.texels import corner_triangles


def _plane(size):
    """Every texel of a size x size image, one patch: (index, P (texel x, y, 0), patch)."""
    j, i = np.divmod(np.arange(size * size), size)
    P = np.stack([i, j, np.zeros_like(i)], axis=1).astype(np.float64)
    return np.arange(size * size), P, np.zeros(size * size, dtype=np.int64)


def test_a_quadratic_field_is_kept_and_its_noise_falls_as_reported():
    size, sigma = 24, 0.02
    index, P, patch = _plane(size)
    x, y = P[:, 0] / size, P[:, 1] / size
    truth = 0.3 + 0.2 * x - 0.1 * y + 0.3 * x * x - 0.2 * x * y + 0.25 * y * y
    rng = np.random.default_rng(3)
    runs, reported, used = [], [], []
    for _ in range(200):
        ao, var, smoothed = smooth_texels(index, size, truth + rng.normal(0, sigma, truth.shape),
                                          np.full(truth.shape, sigma ** 2), patch, radius=2)
        runs.append(ao)
        reported.append(var)
        used.append(smoothed)
    runs, reported, used = np.array(runs), np.array(reported), np.array(used)
    assert used.mean() > 0.95  # the fit passes its residual test almost everywhere
    # unbiased on a quadratic (to the noise of 200 runs), and the spread is the reported one
    err = runs.mean(axis=0) - truth
    assert np.abs(err).max() < 5 * sigma / np.sqrt(200)
    ratio = np.sqrt(reported.mean(axis=0) / runs.var(axis=0, ddof=1))
    assert 0.85 < np.sqrt(np.mean(ratio ** 2)) < 1.15
    # a full 5 x 5 window: the standard error falls to 0.39x (the sum of the squared
    # Savitzky-Golay weights is 27/175 = 0.154), a 3 x 3 corner's more (fewer neighbours)
    full = np.zeros((size, size), dtype=bool)  # (radius 2: 5 x 5 windows)
    full[2:-2, 2:-2] = True
    fitted = used & full.ravel()
    assert np.allclose(reported[fitted], sigma ** 2 * 27 / 175, rtol=1e-9)
    edge = used[:, size // 2]
    assert edge.any() and (reported[edge, size // 2] > sigma ** 2 * 27 / 175 * 1.5).all()
    assert (reported[edge, size // 2] < sigma ** 2).all()


def test_a_step_is_not_smoothed_over():
    size, sigma = 24, 0.005
    index, P, patch = _plane(size)
    truth = np.where(P[:, 0] < size / 2, 0.2, 0.8)
    rng = np.random.default_rng(5)
    ao, var, smoothed = smooth_texels(index, size, truth + rng.normal(0, sigma, truth.shape),
                                      np.full(truth.shape, sigma ** 2), patch)
    near = np.abs(P[:, 0] - (size / 2 - 0.5)) < 2.5  # windows that straddle the step
    assert not smoothed[near].any()
    assert np.abs(ao - truth).max() < 6 * sigma


def test_patches_beside_each_other_in_the_image_are_not_mixed():
    # the image's left and right halves are two islands (or two sides of a crease)
    size, sigma = 16, 0.01
    index, P, patch = _plane(size)
    right = P[:, 0] >= size / 2
    patch[right] = 1
    truth = np.where(right, 0.9, 0.1)
    rng = np.random.default_rng(7)
    noisy = truth + rng.normal(0, sigma, truth.shape)
    ao, _, smoothed = smooth_texels(index, size, noisy, np.full(truth.shape, sigma ** 2), patch)
    assert np.abs(ao - truth).max() < 6 * sigma
    # the texels next to the seam are smoothed with their own side only (a full window's noise
    # is not reached, but the fit is still used), never with the other island's values
    seam = np.abs(P[:, 0] - (size / 2 - 0.5)) < 1
    assert smoothed[seam].any()


def test_surface_patches_follow_uv_seams_and_flat_faces():
    # a row of three quads (vertices 0-7, x = 0..3), fan-split into two triangles each
    offsets = np.array([0, 4, 8, 12])
    corners = np.array([0, 1, 5, 4, 1, 2, 6, 5, 2, 3, 7, 6])
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [1, 0], [2, 0], [2, 1], [1, 1],
                   [2, 0], [3, 0], [3, 1], [2, 1]], dtype=np.float64) / 4
    CT = corner_triangles(offsets)
    assert len(np.unique(surface_patches(offsets, corners, uv, CT))) == 1  # one smooth island
    seam = uv.copy()
    seam[8:] += [0.0, 0.5]  # the third quad is its own island: its edge with the second differs
    label = surface_patches(offsets, corners, seam, CT)
    assert label[0] == label[1] == label[2] == label[3] != label[4] == label[5]
    flat = surface_patches(offsets, corners, uv, CT, sharp_faces=[False, True, False])
    assert flat[0] == flat[1] != flat[2] == flat[3] != flat[4] == flat[5] and flat[0] != flat[4]


def test_native_and_numpy_fits_agree():
    from addon.geometry import native

    if not native.available():
        pytest.skip("advgfx_native not loaded")
    # a smooth field with a step, noise, two patches and holes (partial windows)
    size, rng = 40, np.random.default_rng(11)
    index, P, patch = _plane(size)
    keep = rng.random(len(index)) > 0.1
    patch[P[:, 1] > 25] = 7
    truth = 0.5 + 0.3 * np.sin(P[:, 0] / 6) * np.cos(P[:, 1] / 9) + np.where(P[:, 0] > 30, 0.2, 0.0)
    var = rng.uniform(0.5, 2, len(index)) * 1e-4
    var[::17] = 0.0  # texels whose rays all agreed
    ao = truth + rng.normal(0, np.sqrt(var))
    index, ao, var, patch = index[keep], ao[keep], var[keep], patch[keep]
    fast = smooth_texels(index, size, ao, var, patch)
    old = native.use_native(False)
    try:
        slow = smooth_texels(index, size, ao, var, patch)
    finally:
        native.use_native(old)
    assert 0.3 < fast[2].mean() < 1 and (~fast[2]).sum() > 10  # both branches ran
    np.testing.assert_array_equal(fast[2], slow[2])
    np.testing.assert_allclose(fast[0], slow[0], atol=1e-12)
    np.testing.assert_allclose(fast[1], slow[1], rtol=1e-9, atol=1e-15)
