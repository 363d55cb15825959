"""Chaikin: the limit of corner cutting with ratio 1/4 is the uniform quadratic B-spline of the
control polygon (evaluated analytically here); the distance falls about 4x per level."""

import numpy as np
import pytest

from addon.geometry.subdivision.chaikin import chaikin, chaikin_operator, chaikin_weights


def distance_to_bspline(X, P, closed):
    """Largest distance of the points X to the B-spline: dense samples, then Newton steps."""
    Q = np.vstack([P, P[:2]]) if closed else np.vstack([P[:1], P, P[-1:]])
    A, B, C = Q[:-2], Q[1:-1], Q[2:]
    # curve on segment s: c(t) = A (1-t)^2/2 + B (-2t^2+2t+1)/2 + C t^2/2
    ts = np.linspace(0, 1, 2001)
    curve = (A[:, None] * ((1 - ts) ** 2 / 2)[None, :, None] + B[:, None] * ((-2 * ts ** 2 + 2 * ts + 1) / 2)[None, :, None]
             + C[:, None] * (ts ** 2 / 2)[None, :, None])
    flat = curve.reshape(-1, P.shape[1])
    d2 = ((X[:, None, :] - flat[None, :, :]) ** 2).sum(-1)
    k = d2.argmin(1)
    s, t = k // len(ts), ts[k % len(ts)]
    for _ in range(8):  # Newton on |c(t) - x|^2 within the segment
        c = A[s] * ((1 - t) ** 2 / 2)[:, None] + B[s] * ((-2 * t ** 2 + 2 * t + 1) / 2)[:, None] + C[s] * (t ** 2 / 2)[:, None]
        dc = -A[s] * (1 - t)[:, None] + B[s] * (1 - 2 * t)[:, None] + C[s] * t[:, None]
        ddc = A[s] - 2 * B[s] + C[s]
        r = c - X
        g = (r * dc).sum(1)
        h = (dc * dc).sum(1) + (r * ddc).sum(1)
        t = np.clip(t - g / np.where(np.abs(h) > 1e-300, h, 1.0), 0.0, 1.0)
    c = A[s] * ((1 - t) ** 2 / 2)[:, None] + B[s] * ((-2 * t ** 2 + 2 * t + 1) / 2)[:, None] + C[s] * (t ** 2 / 2)[:, None]
    return np.sqrt(np.minimum(((c - X) ** 2).sum(1), d2.min(1))).max()


def polygon(n=7, seed=3):
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    return np.stack([np.cos(ang), np.sin(ang), 0.3 * rng.normal(size=n)], 1) * rng.uniform(0.5, 1.5, (n, 1))


def test_weights():
    assert chaikin_weights() == ((0.75, 0.25), (0.25, 0.75))
    (a, b), (c, d) = chaikin_weights(0.1)
    assert (a + b, c + d) == (1.0, 1.0)


@pytest.mark.parametrize("closed", [True, False])
def test_counts_and_end_points(closed):
    P = polygon()
    for levels in range(4):
        X = chaikin(P, levels, closed)
        assert len(X) == len(P) * 2 ** levels
    X = chaikin(P, 3, closed)
    if not closed:
        np.testing.assert_array_equal(X[0], P[0])
        np.testing.assert_array_equal(X[-1], P[-1])


@pytest.mark.parametrize("closed", [True, False])
def test_converges_to_quadratic_bspline_4x_per_level(closed):
    P = polygon()
    errs = [distance_to_bspline(chaikin(P, k, closed), P, closed) for k in range(1, 6)]
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 3.5) & (ratios < 4.5)), ratios


def test_operator_composes_and_ratio_is_exposed():
    P = polygon()
    op = chaikin_operator(len(P), 3, True, 0.2)
    np.testing.assert_allclose(op.composed() @ P, chaikin(P, 3, True, 0.2), atol=1e-13)
    np.testing.assert_allclose(op.composed().row_sums(), 1.0, atol=1e-13)
    # r = 1/2 is midpoint subdivision: the points stay on the polygon's edges
    X = chaikin(P, 1, True, 0.5)
    np.testing.assert_allclose(X[0::2], X[1::2])


@pytest.mark.parametrize("scale", [1e-9, 1e9])
def test_scale_and_bad_input(scale):
    P = polygon()
    np.testing.assert_allclose(chaikin(P * scale, 3, True) / scale, chaikin(P, 3, True), atol=1e-13)
    Q = P.copy()
    Q[2, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        chaikin(Q, 1)
    with pytest.raises(ValueError):
        chaikin(P, 1, ratio=0.7)
    with pytest.raises(ValueError):
        chaikin(P[:2], 1, closed=True)
    # duplicate points are harmless
    R = np.repeat(P, 2, axis=0)
    assert np.isfinite(chaikin(R, 3, True)).all()
