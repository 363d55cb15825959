"""Many-polyline Chaikin operator and edge chains (kernel, no bpy)."""

import numpy as np
import pytest

from addon.geometry.subdivision.chaikin import chaikin
from addon.geometry.subdivision.polylines import chaikin_limit_error, chaikin_polylines_operator, edge_chains


def polylines(rng):
    P = rng.normal(size=(3 + 7 + 2, 3))
    return P, np.array([0, 3, 10, 12]), np.array([True, False, False])


@pytest.mark.parametrize("levels", [0, 1, 3])
@pytest.mark.parametrize("ratio", [0.25, 0.1])
def test_agrees_with_single_curve_kernel(levels, ratio):
    P, offsets, cyclic = polylines(np.random.default_rng(levels))
    S, new = chaikin_polylines_operator(offsets, cyclic, levels, ratio)
    Q = S @ P
    for i in range(3):
        ref = chaikin(P[offsets[i]:offsets[i + 1]], levels, bool(cyclic[i]), ratio)
        np.testing.assert_allclose(Q[new[i]:new[i + 1]], ref, rtol=0, atol=1e-13)


def test_without_end_points_is_chaikins_original_rule():
    P = np.array([[0.0, 0], [4, 0], [4, 4]])
    S, new = chaikin_polylines_operator(np.array([0, 3]), np.array([False]), 1, keep_endpoints=False)
    np.testing.assert_allclose(S @ P, [[1, 0], [3, 0], [4, 1], [4, 3]])
    assert new.tolist() == [0, 4]


def test_limit_error_falls_four_times_per_level():
    t = np.linspace(0, 2 * np.pi, 9, endpoint=False)
    P = np.stack([np.cos(t), np.sin(t), 0.3 * np.cos(3 * t)], 1)
    errors = []
    for levels in range(1, 6):
        S, new = chaikin_polylines_operator(np.array([0, 9]), np.array([True]), levels)
        errors.append(chaikin_limit_error(S @ P, new, np.array([True])))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 3.5) & (ratios < 4.5)), ratios


def test_bad_parameters():
    with pytest.raises(ValueError, match="ratio"):
        chaikin_polylines_operator(np.array([0, 3]), np.array([False]), 1, ratio=0.7)
    with pytest.raises(ValueError, match="too short"):
        chaikin_polylines_operator(np.array([0, 2]), np.array([True]), 1)


def test_edge_chains_paths_loops_and_branches():
    edges = np.array([[0, 1], [1, 2], [2, 3], [5, 6], [6, 7], [7, 5], [3, 8], [3, 9]])
    offsets, points, cyclic = edge_chains(10, edges)
    chains = [points[a:b].tolist() for a, b in zip(offsets[:-1], offsets[1:])]
    assert sorted(map(tuple, chains)) == sorted([(0, 1, 2, 3), (3, 8), (3, 9), (5, 6, 7)])
    assert cyclic.tolist() == [c == [5, 6, 7] for c in chains]
