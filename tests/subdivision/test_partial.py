"""Subdivision of the selected faces only (issue #20): the kernel, without Blender.

Oracles: the whole-mesh refinement (all faces selected; and, with a patch, every refined vertex
whose whole-mesh stencil sees only selected faces away from the border), invariants (Euler
characteristic, manifold edges, boundary loops, orientation), the held border's straight
segments, and affine invariance for shape keys.
"""

from functools import partial

import numpy as np
import pytest
from scipy.spatial import cKDTree

from addon.geometry.mesh.arrays import Attribute, MeshArrays, ShapeKey
from addon.geometry.mesh.topology import Topology, faces_from_lists
from addon.geometry.subdivision import butterfly as bf
from addon.geometry.subdivision import catmull_clark as cc
from addon.geometry.subdivision import loop as lp
from addon.geometry.subdivision.partial import partial_refinement
from addon.geometry.subdivision.transfer import refine_mesh
from meshes import grid, mesh, torus

WHOLE = {"CATMULL_CLARK": cc.catmull_clark_refinement, "LOOP": lp.loop_refinement,
         "BUTTERFLY": bf.butterfly_refinement}
CORNER_OPTIONS = {"CATMULL_CLARK": {"boundary": "PRESERVE_CORNERS"}, "LOOP": {"boundary": "PRESERVE_CORNERS"},
                  "BUTTERFLY": {}}


def _surface(scheme):
    return torus(12, 8, triangles=scheme != "CATMULL_CLARK")


def _checker(offsets, seed=0, share=0.4):
    """A scattered selection (faces meeting at single vertices included)."""
    return np.random.default_rng(seed).random(offsets.size - 1) < share


def _invariants(n, offsets, corners):
    t = Topology(n, offsets, corners)
    used = np.unique(t.corners).size
    return {"euler": used - t.n_edges + t.n_faces, "boundary_edges": int((t.edge_face_count == 1).sum()),
            "max_edge_faces": int(t.edge_face_count.max()), "oriented": bool(t.is_oriented),
            "boundary_loops": t.n_boundary_loops, "components": t.n_components}


def _held_vertices(offsets, corners, selected):
    face = np.repeat(np.arange(offsets.size - 1), np.diff(offsets))
    on = np.zeros((corners.max() + 1, 2), dtype=bool)
    on[corners, selected[face].astype(int)] = True
    return on.all(axis=1)


@pytest.mark.parametrize("scheme", sorted(WHOLE))
@pytest.mark.parametrize("levels", [1, 2, 3])
def test_all_faces_selected_is_the_whole_mesh(scheme, levels):
    V, o, c = _surface(scheme)
    ref = partial_refinement(len(V), o, c, np.ones(o.size - 1, bool), scheme, levels)
    whole = WHOLE[scheme](len(V), o, c, levels)
    assert np.array_equal(ref.offsets, whole.offsets) and np.array_equal(ref.corners, whole.corners)
    assert np.array_equal(ref.face_parent, whole.face_parent)
    np.testing.assert_allclose(ref.apply(V), whole.apply(V), rtol=0, atol=1e-13)


def test_all_faces_selected_with_creases_and_limit_is_the_whole_mesh():
    V, o, c = torus(10, 6)
    topo = Topology(len(V), o, c)
    rng = np.random.default_rng(3)
    # semi-sharp creases (sharpness 10 c^2 below 2.5: the exact limit refines that many more levels)
    ec = np.where(rng.random(topo.n_edges) < 0.2, rng.choice([0.3, 0.5, 1.0], topo.n_edges), 0.0)
    vc = np.where(rng.random(len(V)) < 0.1, 1.0, 0.0)
    ref = partial_refinement(len(V), o, c, np.ones(o.size - 1, bool), "CATMULL_CLARK", 2, ec, vc, limit=True)
    whole = cc.catmull_clark_refinement(len(V), o, c, 2, ec, vc, limit=True)
    np.testing.assert_allclose(ref.apply(V), whole.apply(V), rtol=0, atol=1e-13)


@pytest.mark.parametrize("scheme", sorted(WHOLE))
@pytest.mark.parametrize("levels", [1, 2, 3])
def test_a_patch_keeps_the_rest_and_the_surface_closed(scheme, levels):
    V, o, c = _surface(scheme)
    sel = _checker(o, seed=levels)
    ref = partial_refinement(len(V), o, c, sel, scheme, levels)
    X = ref.apply(V)
    # no vertex of an unselected face moves, to the bit
    face = np.repeat(np.arange(o.size - 1), np.diff(o))
    fixed = np.unique(c[~sel[face]])
    np.testing.assert_array_equal(X[fixed], V[fixed])
    # a closed, oriented, manifold torus still: no crack, no T-junction, no boundary
    got = _invariants(len(X), ref.offsets, ref.corners)
    assert got == _invariants(len(V), o, c) == dict(got, euler=0, boundary_edges=0, max_edge_faces=2,
                                                       oriented=True, boundary_loops=0)
    # selected faces became 4**levels faces each; the others stayed, gaining points
    assert ref.n_faces == 4 ** levels * int(sel.sum()) + int((~sel).sum())
    assert np.array_equal(ref.face_parent[4 ** levels * int(sel.sum()):], np.flatnonzero(~sel))


@pytest.mark.parametrize("scheme", sorted(WHOLE))
def test_the_border_points_cut_the_held_edges_evenly(scheme):
    V, o, c = _surface(scheme)
    sel = _checker(o, seed=7)
    levels = 2
    ref = partial_refinement(len(V), o, c, sel, scheme, levels)
    X = ref.apply(V)
    k = 4 ** levels * int(sel.sum())
    for f, parent in enumerate(ref.face_parent[k:], start=k):
        ring = ref.corners[ref.offsets[f]:ref.offsets[f + 1]]
        old = np.flatnonzero(ring < len(V))
        assert np.array_equal(ring[old], c[o[parent]:o[parent + 1]])
        for i, j in zip(old, np.append(old[1:], old[0] + ring.size)):
            between = ring[np.arange(i + 1, j) % ring.size]
            assert between.size in (0, 2 ** levels - 1)
            a, b = X[ring[i]], X[ring[j % ring.size]]
            t = np.arange(1, between.size + 1) / 2 ** levels
            np.testing.assert_allclose(X[between], a + t[:, None] * (b - a), rtol=0, atol=1e-12)


@pytest.mark.parametrize("scheme", sorted(WHOLE))
@pytest.mark.parametrize("levels", [1, 2])
def test_the_patch_away_from_the_border_is_the_whole_mesh_refinement(scheme, levels):
    """Every whole-mesh refined vertex whose stencil holds only patch vertices that are not on
    the border (so its rules see selected faces only) is a vertex of the partial result."""
    V, o, c = _surface(scheme)
    centre = np.add.reduceat(V[c], o[:-1]) / np.diff(o)[:, None]
    sel = centre[:, 0] > 0                                # half the torus: a band
    whole = WHOLE[scheme](len(V), o, c, levels)
    ref = partial_refinement(len(V), o, c, sel, scheme, levels)
    inside = np.zeros(len(V), bool)
    inside[np.unique(c[np.repeat(sel, np.diff(o))])] = True
    inside &= ~_held_vertices(o, c, sel)
    op = whole.operator()
    bad = np.bincount(op.row_of_entry, weights=~inside[op.indices], minlength=op.shape[0]) > 0
    far = np.flatnonzero(~bad)
    assert far.size > 20
    d, _ = cKDTree(ref.apply(V)).query(whole.apply(V)[far])
    assert d.max() < 1e-12


def test_uvs_are_continuous_across_the_border_and_seams_stay_seams():
    V, o, c = grid(7)
    uv = V[c, :2] / 6.0                                    # one island, no seam
    sel = np.zeros(o.size - 1, bool)
    sel[[7, 8, 13, 14, 20]] = True
    arrays = MeshArrays(V, o, c, attributes={"UVMap": Attribute("CORNER", "FLOAT2", uv)}, uv_maps=["UVMap"])
    for levels in (1, 2):
        ref = partial_refinement(len(V), o, c, sel, "CATMULL_CLARK", levels)
        corner = partial(partial_refinement, selected=sel, scheme="CATMULL_CLARK", levels=levels,
                         geometry=c, boundary="PRESERVE_CORNERS")
        out, dropped, _ = refine_mesh(arrays, ref, corner)
        assert dropped == []
        got = out.attributes["UVMap"].values
        # every refined vertex has one UV, on all its corners
        spread = np.zeros((out.n_verts, 2))
        lo = np.full((out.n_verts, 2), np.inf)
        np.minimum.at(lo, out.corners, got)
        np.maximum.at(spread, out.corners, got - lo[out.corners])
        assert spread.max() < 1e-12
        # the unselected faces' UVs, new border corners included, are the linear map's
        on_rest = ~sel[np.repeat(ref.face_parent, np.diff(out.offsets))]
        np.testing.assert_allclose(got[on_rest], out.positions[out.corners[on_rest], :2] / 6.0, atol=1e-12)

    # a seam along the border: the unselected side keeps its own values, interpolated
    face = np.repeat(np.arange(o.size - 1), np.diff(o))
    uv2 = np.where(sel[face][:, None], uv, uv + 1.0)
    arrays.attributes["UVMap"] = Attribute("CORNER", "FLOAT2", uv2)
    ref = partial_refinement(len(V), o, c, sel, "CATMULL_CLARK", 2)
    corner = partial(partial_refinement, selected=sel, scheme="CATMULL_CLARK", levels=2, geometry=c,
                     boundary="PRESERVE_CORNERS")
    out, _, _ = refine_mesh(arrays, ref, corner)
    got = out.attributes["UVMap"].values
    rest = ~sel[np.repeat(ref.face_parent, np.diff(out.offsets))]
    np.testing.assert_allclose(got[rest], out.positions[out.corners[rest], :2] / 6.0 + 1.0, atol=1e-12)
    np.testing.assert_allclose(got[~rest], out.positions[out.corners[~rest], :2] / 6.0, atol=0.05)


@pytest.mark.parametrize("scheme", sorted(WHOLE))
def test_shape_keys_and_point_data_go_through_the_same_operator(scheme):
    V, o, c = _surface(scheme)
    sel = _checker(o, seed=2)
    twist = V + 0.1 * np.stack([-V[:, 1], V[:, 0], 0 * V[:, 2]], 1)
    arrays = MeshArrays(V, o, c, shape_keys=[ShapeKey("Basis", V), ShapeKey("Twist", twist),
                                             ShapeKey("Moved", V + [0.0, 0.0, 2.0])],
                        attributes={"w": Attribute("POINT", "FLOAT", V[:, 0].copy())})
    ref = partial_refinement(len(V), o, c, sel, scheme, 2)
    out, _, _ = refine_mesh(arrays, ref, None)
    basis, tw, moved = (k.positions for k in out.shape_keys)
    np.testing.assert_array_equal(basis, out.positions)
    np.testing.assert_allclose(tw, ref.apply(twist), atol=0)
    np.testing.assert_allclose(moved, out.positions + [0.0, 0.0, 2.0], atol=1e-12)   # affine
    np.testing.assert_allclose(out.attributes["w"].values, out.positions[:, 0], atol=1e-12)


def test_one_face_of_a_cube():
    V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    V, o, c = mesh(V, [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]])
    sel = np.zeros(6, bool)
    sel[0] = True
    ref = partial_refinement(len(V), o, c, sel, "CATMULL_CLARK", 2)
    X = ref.apply(V)
    np.testing.assert_array_equal(X[:8], V)
    assert ref.n_faces == 16 + 5
    # the four side faces gain 3 points on their edge with face 0; the opposite face none
    assert sorted(np.diff(ref.offsets)[16:].tolist()) == [4, 7, 7, 7, 7]
    assert _invariants(len(X), ref.offsets, ref.corners)["euler"] == 2
    # the patch is a flat square: its border held, its inside stays in the plane x = 0
    patch = np.unique(ref.corners[:ref.offsets[16]])
    np.testing.assert_allclose(X[patch, 0], 0.0, atol=1e-15)


def test_an_empty_selection_is_refused():
    V, o, c = torus(6, 4)
    with pytest.raises(ValueError, match="no face is selected"):
        partial_refinement(len(V), o, c, np.zeros(o.size - 1, bool))


@pytest.mark.parametrize("scheme,options", [("CATMULL_CLARK", {}), ("LOOP", {"triangulate": True}),
                                            ("BUTTERFLY", {"triangulate": True})])
def test_an_open_grid_with_the_patch_on_its_boundary(scheme, options):
    V, o, c = grid(6)
    sel = np.zeros(o.size - 1, bool)
    sel[[0, 1, 5, 6, 12, 24]] = True         # at a corner of the grid, and one face apart
    for levels in (1, 2):
        ref = partial_refinement(len(V), o, c, sel, scheme, levels, **options)
        X = ref.apply(V)
        face = np.repeat(np.arange(o.size - 1), np.diff(o))
        fixed = np.unique(c[~sel[face]])
        np.testing.assert_array_equal(X[fixed], V[fixed])
        got = _invariants(len(X), ref.offsets, ref.corners)
        want = _invariants(len(V), o, c)
        assert dict(got, boundary_edges=0) == dict(want, boundary_edges=0)
        assert got["euler"] == 1 and got["boundary_loops"] == 1 and got["max_edge_faces"] == 2


@pytest.mark.parametrize("scheme", ["CATMULL_CLARK", "LOOP"])
def test_a_non_manifold_fin(scheme):
    """Three quads on one edge (0-1): the selected one or two are refined, the edge is held."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, -1, 0], [1, -1, 0], [0, 0, 1], [1, 0, 1]],
                 float)
    V, o, c = mesh(V, [[0, 1, 3, 2], [1, 0, 4, 5], [0, 1, 7, 6]])
    options = {"triangulate": True} if scheme == "LOOP" else {}
    for chosen in ([0], [0, 2]):
        sel = np.zeros(3, bool)
        sel[chosen] = True
        ref = partial_refinement(len(V), o, c, sel, scheme, 2, **options)
        X = ref.apply(V)
        np.testing.assert_array_equal(X[:8][[0, 1, 4, 5]], V[[0, 1, 4, 5]])
        t = Topology(len(X), ref.offsets, ref.corners)
        # the fin edge became four edges of three faces each, nothing else is non-manifold
        assert np.bincount(t.edge_face_count).tolist()[3:] == [4]
        got = _invariants(len(X), ref.offsets, ref.corners)
        assert got["euler"] == _invariants(len(V), o, c)["euler"]


def test_the_unselected_faces_keep_their_edge_data_and_creases():
    from addon.geometry.subdivision.partial import keep_rest_attributes

    V, o, c = grid(6)
    sel = np.zeros(o.size - 1, bool)
    sel[[6, 7, 12, 18]] = True
    arrays = MeshArrays(V, o, c)
    rng = np.random.default_rng(5)
    crease = rng.random(len(arrays.edges))
    sharp = rng.random(len(arrays.edges)) < 0.5
    vcrease = rng.random(len(V))
    arrays.attributes = {"crease_edge": Attribute("EDGE", "FLOAT", crease),
                         "sharp_edge": Attribute("EDGE", "BOOLEAN", sharp),
                         "crease_vert": Attribute("POINT", "FLOAT", vcrease)}
    ref = partial_refinement(len(V), o, c, sel, "CATMULL_CLARK", 2, crease, vcrease)
    out, dropped, _ = refine_mesh(arrays, ref, None, exclude=("crease_edge", "crease_vert"))
    assert dropped == ["sharp_edge"]
    assert sorted(keep_rest_attributes(arrays, out, ref, ["sharp_edge", "crease_edge", "crease_vert"])) == [
        "crease_edge", "crease_vert", "sharp_edge"]
    topo_in, topo_out = Topology(len(V), o, c), Topology(out.n_verts, out.offsets, out.corners)
    assert np.array_equal(topo_out.edges, out.edges)
    got_crease = out.attributes["crease_edge"].values
    got_sharp = out.attributes["sharp_edge"].values
    k = 16 * int(sel.sum())
    expected = np.full(len(out.edges), np.nan)
    for f, parent in enumerate(ref.face_parent[k:], start=k):
        ring = out.corners[out.offsets[f]:out.offsets[f + 1]]
        old = np.flatnonzero(ring < len(V))
        for i, j in zip(old, np.append(old[1:], old[0] + ring.size)):
            e = topo_in.edge_index(ring[i], ring[j % ring.size])
            path = ring[np.arange(i, j + 1) % ring.size]
            expected[topo_out.edge_index(path[:-1], path[1:])] = crease[e]
            assert (got_sharp[topo_out.edge_index(path[:-1], path[1:])] == sharp[e]).all()
    rest = ~np.isnan(expected)
    np.testing.assert_array_equal(got_crease[rest], expected[rest])
    assert not got_crease[~rest].any() and not got_sharp[~rest].any()   # used up in the patch
    kept = np.unique(c[~np.repeat(sel, np.diff(o))])
    np.testing.assert_array_equal(out.attributes["crease_vert"].values[kept], vcrease[kept])
    assert not np.delete(out.attributes["crease_vert"].values, kept).any()


@pytest.mark.parametrize("scheme", ["CATMULL_CLARK", "LOOP"])
def test_the_limit_option_keeps_the_border_and_the_rest(scheme):
    """Pushed onto the limit surface, the held border stays straight and the rest in place;
    the patch's refined vertices are those of its refinement's own limit step."""
    V, o, c = _surface(scheme)
    sel = _checker(o, seed=4)
    ref = partial_refinement(len(V), o, c, sel, scheme, 2, limit=True)
    X, X0 = ref.apply(V), ref.apply(V, limit=False)
    face = np.repeat(np.arange(o.size - 1), np.diff(o))
    fixed = np.unique(c[~sel[face]])
    np.testing.assert_array_equal(X[fixed], V[fixed])
    info = ref.extra["patch"]
    np.testing.assert_allclose(X[info.chains], X0[info.chains], atol=1e-12)   # straight, evenly cut
    moved = np.linalg.norm(X - X0, axis=1)
    assert moved.max() > 1e-3
    np.testing.assert_allclose(X[info.vertices_out], info.refinement.apply(V[info.vertices_in], limit=True),
                               atol=1e-13)


def test_butterfly_level_change_is_what_the_next_level_does():
    """The reported figure against one more level of the same selection, measured directly."""
    from addon.geometry.subdivision.partial import level_change

    V, o, c = _surface("BUTTERFLY")
    V = V * [1.0, 1.0, 1.5]
    sel = _checker(o, seed=9, share=0.6)
    for levels in (1, 2):
        ref = partial_refinement(len(V), o, c, sel, "BUTTERFLY", levels)
        nxt = partial_refinement(len(V), o, c, sel, "BUTTERFLY", levels + 1)
        patch = ref.apply(V)[ref.extra["patch"].vertices_out]
        edges = ref.extra["patch"].refinement.extra["topology"].edges
        new = nxt.apply(V)[nxt.extra["patch"].vertices_out[len(patch):]]
        assert len(new) == len(edges)
        d = np.linalg.norm(new - patch[edges].mean(axis=1), axis=1).max()
        expected = d / np.linalg.norm(np.ptp(patch, axis=0))
        assert expected > 1e-4
        assert abs(level_change(ref.apply(V), ref) - expected) < 1e-12


def test_butterfly_on_faces_that_touch_at_a_vertex_only():
    """Two selected fans meeting at one vertex make a pinched patch; Butterfly (which needs a
    manifold mesh) refines it with that held vertex split per fan, fixed where it is."""
    V, o, c = _surface("BUTTERFLY")
    t = Topology(len(V), o, c)
    v = 5
    fan = t.corner_face[c == v]
    tri = c.reshape(-1, 3)
    pair = next((f, g) for f in fan for g in fan if set(tri[f]) & set(tri[g]) == {v})
    sel = np.zeros(o.size - 1, bool)
    sel[list(pair)] = True                   # two triangles around v sharing only v
    ref = partial_refinement(len(V), o, c, sel, "BUTTERFLY", 2)
    patch = ref.extra["patch"]
    assert np.count_nonzero(patch.vertices_in == v) == 2
    X = ref.apply(V)
    np.testing.assert_array_equal(X[:len(V)], V)
    got = _invariants(len(X), ref.offsets, ref.corners)
    assert got == dict(_invariants(len(V), o, c), euler=0) and got["max_edge_faces"] == 2
    assert ref.n_faces == 32 + o.size - 3


def test_butterfly_refuses_a_non_manifold_selection_with_its_reason():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [1, 1, 1]], float)
    V, o, c = mesh(V, [[0, 1, 2], [1, 0, 3], [0, 1, 4], [1, 5, 2]])
    with pytest.raises(ValueError, match="selected faces.*edges with more than two faces"):
        partial_refinement(len(V), o, c, np.array([True, True, True, False]), "BUTTERFLY", 1, what="the surface")
