"""The texels' local quadratic fit (addon/geometry/occlusion/smoothing.py).

Oracles: fields known in closed form on a flat image (a quadratic, which the fit must keep
exactly; a step, which it must not smooth over), independent Gaussian noise of known variance
(the fitted value's spread over seeds against the reported one), and two islands side by side
in the image but apart in 3-D (never mixed).
"""

import numpy as np

from addon.geometry.occlusion.smoothing import smooth_texels


def _plane(size, z=0.0, x0=0.0):
    """Every texel of a size x size image on a flat surface, one unit a texel: (index, P, N, dP)."""
    j, i = np.divmod(np.arange(size * size), size)
    P = np.stack([x0 + i, j, np.full(i.shape, z)], axis=1).astype(np.float64)
    N = np.tile([0.0, 0.0, 1.0], (size * size, 1))
    dP = np.tile(np.eye(3)[:2], (size * size, 1, 1))
    return np.arange(size * size), P, N, dP


def test_a_quadratic_field_is_kept_and_its_noise_falls_as_reported():
    size, sigma = 24, 0.02
    index, P, N, dP = _plane(size)
    x, y = P[:, 0] / size, P[:, 1] / size
    truth = 0.3 + 0.2 * x - 0.1 * y + 0.3 * x * x - 0.2 * x * y + 0.25 * y * y
    rng = np.random.default_rng(3)
    runs, reported, used = [], [], []
    for _ in range(200):
        ao, var, smoothed = smooth_texels(index, size, truth + rng.normal(0, sigma, truth.shape),
                                          np.full(truth.shape, sigma ** 2), P, N, dP)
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
    full = np.zeros((size, size), dtype=bool)
    full[2:-2, 2:-2] = True
    fitted = used & full.ravel()
    assert np.allclose(reported[fitted], sigma ** 2 * 27 / 175, rtol=1e-9)
    edge = used[:, size // 2]
    assert edge.any() and (reported[edge, size // 2] > sigma ** 2 * 27 / 175 * 1.5).all()
    assert (reported[edge, size // 2] < sigma ** 2).all()


def test_a_step_is_not_smoothed_over():
    size, sigma = 24, 0.005
    index, P, N, dP = _plane(size)
    truth = np.where(P[:, 0] < size / 2, 0.2, 0.8)
    rng = np.random.default_rng(5)
    ao, var, smoothed = smooth_texels(index, size, truth + rng.normal(0, sigma, truth.shape),
                                      np.full(truth.shape, sigma ** 2), P, N, dP)
    near = np.abs(P[:, 0] - (size / 2 - 0.5)) < 2.5  # windows that straddle the step
    assert not smoothed[near].any()
    assert np.abs(ao - truth).max() < 6 * sigma


def test_islands_beside_each_other_in_the_image_are_not_mixed():
    # the image's left half maps to z = 0 and its right half to z = 10: one texel apart in UV
    size, sigma = 16, 0.01
    index, P, N, dP = _plane(size)
    right = P[:, 0] >= size / 2
    P[right, 2] = 10.0
    truth = np.where(right, 0.9, 0.1)
    rng = np.random.default_rng(7)
    noisy = truth + rng.normal(0, sigma, truth.shape)
    ao, _, smoothed = smooth_texels(index, size, noisy, np.full(truth.shape, sigma ** 2), P, N, dP)
    assert np.abs(ao - truth).max() < 6 * sigma
    # the texels next to the seam are smoothed with their own side only (a full window's noise
    # is not reached, but the fit is still used), never with the other island's values
    seam = np.abs(P[:, 0] - (size / 2 - 0.5)) < 1
    assert smoothed[seam].any()


def test_normals_that_disagree_keep_their_texels_apart():
    size, sigma = 16, 0.01
    index, P, N, dP = _plane(size)
    left = P[:, 0] < size / 2
    N[left] = [0.0, np.sin(0.5), np.cos(0.5)]  # 29 degrees: a flat-shaded crease
    truth = np.where(left, 0.3, 0.7)
    rng = np.random.default_rng(9)
    ao, _, _ = smooth_texels(index, size, truth + rng.normal(0, sigma, truth.shape),
                             np.full(truth.shape, sigma ** 2), P, N, dP)
    assert np.abs(ao - truth).max() < 6 * sigma
