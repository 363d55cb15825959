"""Doo-Sabin: face/edge/vertex counts and Euler characteristic on closed meshes, convergence to
the biquadratic B-spline surface on a regular grid (evaluated analytically), the boundary rule
(exactly Chaikin on the boundary polygon), face-corner data (UVs) through the corner-space
operator, and stability."""

import glob
import os

import numpy as np
import pytest

from addon.geometry.subdivision.chaikin import chaikin
from addon.geometry.subdivision.doo_sabin import (doo_sabin, doo_sabin_corner_values, doo_sabin_refinement,
                                      doo_sabin_weights)
from addon.geometry.mesh.topology import Topology, faces_from_lists

from tests import meshes
from tests.objio import read_obj

SHAPES = str(meshes.OPENSUBDIV)


def closed_shapes():
    out = []
    for p in sorted(glob.glob(f"{SHAPES}/catmark_*.obj")):
        m = read_obj(p)
        t = Topology(len(m.V), m.offsets, m.corners)
        used = np.bincount(m.corners, minlength=len(m.V)) > 0
        if t.is_manifold and t.is_oriented and not t.boundary_edge_mask.any() and used.all():
            out.append(os.path.basename(p)[:-4])
    return out


CLOSED = closed_shapes()


def grid(nx, ny, z):
    x, y = np.meshgrid(np.arange(nx + 1.0), np.arange(ny + 1.0), indexing="xy")
    V = np.stack([x.ravel(), y.ravel(), z(x, y).ravel()], 1)
    i = np.arange(nx)[None, :] + (nx + 1) * np.arange(ny)[:, None]
    return V, *faces_from_lists(np.stack([i, i + 1, i + nx + 2, i + nx + 1], -1).reshape(-1, 4))


def bspline2(t):
    """Centred uniform quadratic B-spline basis."""
    a = np.abs(t)
    return np.where(a <= 0.5, 0.75 - a * a, np.where(a <= 1.5, 0.5 * (1.5 - a) ** 2, 0.0))


def test_weights():
    np.testing.assert_allclose(doo_sabin_weights(4), [9 / 16, 3 / 16, 1 / 16, 3 / 16])
    for n in (3, 5, 8, 100, 360):
        assert doo_sabin_weights(n).sum() == pytest.approx(1.0)


def test_closed_shapes_exist():
    assert len(CLOSED) >= 8, CLOSED


@pytest.mark.parametrize("name", CLOSED)
def test_counts_and_euler_on_closed_meshes(name):
    m = read_obj(f"{SHAPES}/{name}.obj")
    t = Topology(len(m.V), m.offsets, m.corners)
    V, E, F, C = t.n_verts, t.n_edges, t.n_faces, t.n_corners
    V1, off, cor, parent = doo_sabin(m.V, m.offsets, m.corners, 1)
    t1 = Topology(len(V1), off, cor)
    val2 = int((t.vertex_degree == 2).sum())  # their two-sided V-faces are left out
    assert t1.n_faces == F + E + V - val2
    assert t1.n_verts == C
    assert t1.n_edges == 2 * E + C - val2
    assert t1.n_verts - t1.n_edges + t1.n_faces == V - E + F
    assert t1.is_manifold and t1.is_oriented and not t1.boundary_edge_mask.any()
    np.testing.assert_array_equal(parent[:F], np.arange(F))
    assert np.all(parent[F:] == -1)
    # two levels: every vertex of the second level has valence 4
    V2, off2, cor2, _ = doo_sabin(m.V, m.offsets, m.corners, 2)
    assert np.all(Topology(len(V2), off2, cor2).vertex_degree == 4)
    assert np.isfinite(V2).all()


def test_converges_to_biquadratic_bspline():
    def z(x, y):
        return np.sin(0.9 * x) * np.cos(0.7 * y) + 0.1 * x * y

    nx, ny = 8, 7
    V, off, cor = grid(nx, ny, z)
    Z = V[:, 2].reshape(ny + 1, nx + 1)
    errs = []
    for levels in range(1, 6):
        P = doo_sabin(V, off, cor, levels)[0]
        inside = (P[:, 0] > 1.5) & (P[:, 0] < nx - 1.5) & (P[:, 1] > 1.5) & (P[:, 1] < ny - 1.5)
        X, Y = P[inside, 0], P[inside, 1]
        # surface over (x, y): linear precision keeps x and y exact, so compare heights
        S = (bspline2(X[:, None] - np.arange(nx + 1)[None, :])[:, None, :]
             * bspline2(Y[:, None] - np.arange(ny + 1)[None, :])[:, :, None] * Z[None]).sum((1, 2))
        errs.append(np.abs(P[inside, 2] - S).max())
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 3.5) & (ratios < 4.5)), (errs, ratios)
    assert errs[-1] < 1e-3


def test_boundary_refines_as_chaikin():
    V, off, cor = grid(4, 3, lambda x, y: 0.2 * x * x - 0.1 * y)
    t = Topology(len(V), off, cor)
    loop = _boundary_loop(t)
    for levels in (1, 2, 3):
        V1, off1, cor1, _ = doo_sabin(V, off, cor, levels)
        t1 = Topology(len(V1), off1, cor1)
        assert t1.n_boundary_loops == 1
        ours = V1[_boundary_loop(t1)]
        expected = chaikin(V[loop], levels, closed=True)
        assert len(ours) == len(expected)
        d = np.linalg.norm(ours[:, None] - expected[None], axis=2).min(1)
        assert d.max() < 1e-12


def _boundary_loop(t):
    be = t.edges[t.boundary_edge_mask]
    nb = {}
    for a, b in be:
        nb.setdefault(a, []).append(b)
        nb.setdefault(b, []).append(a)
    start = be[0, 0]
    loop, prev, cur = [start], None, start
    while True:
        nxt = [w for w in nb[cur] if w != prev][0]
        if nxt == start:
            return np.array(loop)
        loop.append(nxt)
        prev, cur = cur, nxt


@pytest.mark.parametrize("name", ["catmark_cube", "catmark_nonquads", "catmark_pole64",
                                  "catmark_xord_boundary", "catmark_edgeonly"])
def test_operator_is_affine_and_cached(name):
    m = read_obj(f"{SHAPES}/{name}.obj")
    ref = doo_sabin_refinement(len(m.V), m.offsets, m.corners, 2)
    assert doo_sabin_refinement(len(m.V), m.offsets, m.corners, 2) is ref
    for op in ref.ops.ops:
        np.testing.assert_allclose(op.row_sums(), 1.0, atol=1e-12)
    t = Topology(ref.n_verts, ref.offsets, ref.corners)
    assert t.is_manifold and t.is_oriented
    shift = np.array([3.0, 1.0, -2.0])
    np.testing.assert_allclose(ref.apply(m.V + shift), ref.apply(m.V) + shift, atol=1e-12)


@pytest.mark.parametrize("scale", [1e-9, 1e9])
def test_scale(scale):
    m = read_obj(f"{SHAPES}/catmark_pole8.obj")
    a = doo_sabin(m.V, m.offsets, m.corners, 2)[0]
    b = doo_sabin(m.V * scale, m.offsets, m.corners, 2)[0]
    assert np.abs(b / scale - a).max() < 1e-12 * np.abs(a).max()


def test_large_faces_and_bad_input():
    k = 360
    t = 2 * np.pi * np.arange(k) / k
    V = np.stack([np.cos(t), np.sin(t), 0 * t], 1)
    off, cor = faces_from_lists([np.arange(k), np.arange(k)[::-1]])  # a closed two-sided disc
    V1, off1, cor1, _ = doo_sabin(V, off, cor, 2)
    assert np.isfinite(V1).all()
    m = read_obj(f"{SHAPES}/catmark_nonman_edges.obj")
    with pytest.raises(ValueError, match="manifold"):
        doo_sabin(m.V, m.offsets, m.corners, 1)
    W = np.array(V)
    W[5, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        doo_sabin(W, off, cor, 1)


# -- face-corner data -----------------------------------------------------------------------
def islands_uv(offsets):
    """A UV map with a seam around every face: face f's corners on a circle of its own."""
    F = len(offsets) - 1
    sizes = np.diff(offsets)
    f = np.repeat(np.arange(F), sizes)
    k = np.arange(offsets[-1]) - offsets[f]
    t = 2 * np.pi * k / sizes[f]
    return np.stack([3.0 * f + np.cos(t), np.sin(t) + 0.1 * f], 1)


@pytest.mark.parametrize("name", ["catmark_cube", "catmark_nonquads", "catmark_pole8"])
def test_corner_values_of_f_faces_are_doo_sabin_averages(name):
    m = read_obj(f"{SHAPES}/{name}.obj")
    uv = islands_uv(m.offsets)
    out = doo_sabin_corner_values(m.offsets, m.corners, uv, 1, n_verts=len(m.V))
    ref = doo_sabin_refinement(len(m.V), m.offsets, m.corners, 1)
    assert out.shape == (ref.corners.size, 2)
    t = Topology(len(m.V), m.offsets, m.corners)
    on_boundary = t.boundary_edge_mask[t.corner_edge]
    checked = 0
    for f in range(len(m.offsets) - 1):
        a, b = m.offsets[f], m.offsets[f + 1]
        if on_boundary[a:b].any() or on_boundary[t.corner_prev[a:b]].any():
            continue  # Chaikin points there (the boundary rule), checked below
        n = b - a
        w = doo_sabin_weights(n)
        expected = np.array([w[(np.arange(n) - j) % n] @ uv[a:b] for j in range(n)])
        np.testing.assert_allclose(out[ref.offsets[f]:ref.offsets[f + 1]], expected, atol=1e-12)
        checked += 1
    assert checked >= 3
    # every child corner reads its own vertex's value, which comes from one parent face: so
    # corners of one child vertex agree, and an F-face stays inside its parent's island
    for v in range(ref.n_verts):
        vals = out[ref.corners == v]
        assert np.ptp(vals, axis=0).max() < 1e-12
    F = len(m.offsets) - 1
    for f in range(F):
        face = out[ref.offsets[f]:ref.offsets[f + 1]]
        assert np.abs(face[:, 0] - 3.0 * f).max() <= 1.0 + 1e-12


def test_boundary_corner_values_are_chaikin_points():
    V, off, cor = grid(3, 2, lambda x, y: 0 * x)
    uv = islands_uv(off)
    out = doo_sabin_corner_values(off, cor, uv, 1)
    ref = doo_sabin_refinement(len(V), off, cor, 1)
    # face 0 is a corner face: its outgoing boundary sides give 3/4, 1/4 Chaikin points
    face = out[ref.offsets[0]:ref.offsets[1]]
    q = uv[0:4]
    chaikin_pts = [0.75 * q[i] + 0.25 * q[(i + d) % 4] for i in range(4) for d in (1, 3)]
    d = np.linalg.norm(face[:, None] - np.array(chaikin_pts)[None], axis=2).min(1)
    assert face.shape[0] == 5 and np.sum(d < 1e-12) >= 4


@pytest.mark.parametrize("levels", [1, 2, 3])
def test_seamless_corner_values_match_the_vertex_operator(levels):
    """A map without seams (one value per vertex) refines exactly as a vertex attribute, on a
    grid with boundaries and on closed shapes; counts are those of the mesh."""
    V, off, cor = grid(5, 4, lambda x, y: 0.1 * x * y)
    for V, off, cor in ((V, off, cor), tuple(getattr(read_obj(f"{SHAPES}/catmark_pole8.obj"), k)
                                             for k in ("V", "offsets", "corners"))):
        uv = np.stack([V[:, 0] * 0.3 + V[:, 2], V[:, 1] - V[:, 2]], 1)
        ref = doo_sabin_refinement(len(V), off, cor, levels)
        out = doo_sabin_corner_values(off, cor, uv[cor], levels, n_verts=len(V))
        assert out.shape == (ref.corners.size, 2)
        np.testing.assert_allclose(out, ref.apply(uv)[ref.corners], atol=1e-12)


def test_corner_levels_compose():
    m = read_obj(f"{SHAPES}/catmark_nonquads.obj")
    uv = islands_uv(m.offsets)
    two = doo_sabin_corner_values(m.offsets, m.corners, uv, 2, n_verts=len(m.V))
    ref1 = doo_sabin_refinement(len(m.V), m.offsets, m.corners, 1)
    one = doo_sabin_corner_values(m.offsets, m.corners, uv, 1, n_verts=len(m.V))
    again = doo_sabin_corner_values(ref1.offsets, ref1.corners, one, 1, n_verts=ref1.n_verts)
    np.testing.assert_allclose(two, again, atol=1e-12)
    assert np.array_equal(doo_sabin_corner_values(m.offsets, m.corners, uv, 0), uv)
    with pytest.raises(ValueError, match="one value per corner"):
        doo_sabin_corner_values(m.offsets, m.corners, uv[:-1], 1)
