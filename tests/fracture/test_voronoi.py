"""Voronoi cells, seeds and the fracture kernel (no bpy needed)."""

import numpy as np
import pytest

import meshes
from addon.geometry import fracture as vo
from addon.geometry.fracture import booleans as _booleans, cells as _cells
from addon.geometry.mesh.topology import Topology
from addon.geometry.mesh.volume import volume, volume_centroid

m3d = pytest.importorskip("manifold3d")

UNIT_CUBE = np.array([[x, y, z] for x in (0.0, 1) for y in (0.0, 1) for z in (0.0, 1)])


def _cow():
    paths = [p for p in meshes.pymeshlab_sample_paths() if p.name == "cow.obj"]
    if not paths:
        pytest.skip("pymeshlab's cow sample is not installed")
    return meshes.read_obj(paths[0])


MESHES = {
    "icosphere": lambda: meshes.icosphere(2),
    "torus": lambda: meshes.torus(),
    "cow": _cow,  # closed and manifold, but 89 of its faces self-intersect (pymeshlab says)
}


def _triangles(V, offsets, corners):
    tc, _ = _cells._triangulate(offsets, corners)
    return corners[tc]


def _closed(shard):
    T = shard.triangles
    topo = Topology(len(shard.positions), np.arange(0, 3 * len(T) + 1, 3), T.ravel())
    return not topo.boundary_edge_mask.any() and topo.is_manifold and topo.is_oriented


# -- volume kernel ---------------------------------------------------------------------------
def test_volume_and_centroid_of_shifted_cube_and_sphere():
    V, o, c = meshes.cube()
    vol, cen = volume_centroid(V + 1e6, o, c)
    assert vol == pytest.approx(1.0, rel=1e-9) and np.allclose(cen, 1e6 + 0.5, rtol=0, atol=1e-6)
    V, o, c = meshes.icosphere(4)
    assert volume(V, o, c) == pytest.approx(4 / 3 * np.pi, rel=5e-3)


# -- cells -----------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [1, 2, 37, 400])
def test_cells_tile_the_region_and_match_the_naive_all_pairs_cells(n):
    rng = np.random.default_rng(n)
    seeds = rng.uniform(0, 1, (n, 3))
    normals, offsets = vo.bounding_planes(UNIT_CUBE, pad=0)
    cells = vo.voronoi_cells(seeds, normals, offsets)
    naive = vo.voronoi_cells(seeds, normals, offsets, neighbours="all")
    vols = np.array([volume(*cells.cell(i)[:3]) for i in range(n)])
    ref = np.array([volume(*naive.cell(i)[:3]) for i in range(n)])
    assert abs(vols.sum() - 1.0) < 1e-12
    assert np.abs(vols - ref).max() < 1e-13
    if n > 2:  # the grid search looks at far fewer planes than all pairs
        assert cells.planes_tested < naive.planes_tested


def test_cells_are_closed_convex_and_hold_the_voronoi_property():
    rng = np.random.default_rng(5)
    seeds = rng.uniform(0, 1, (150, 3))
    normals, offsets = vo.bounding_planes(UNIT_CUBE, pad=0)
    cells = vo.voronoi_cells(seeds, normals, offsets)
    for i in range(0, 150, 7):
        V, o, c, labels = cells.cell(i)
        topo = Topology(len(V), o, c)
        assert not topo.boundary_edge_mask.any() and topo.is_manifold and topo.is_oriented
        # every vertex is at least as close to its own seed as to any other (to rounding)
        d = np.linalg.norm(V[:, None] - seeds[None], axis=2)
        assert (d[:, i] <= d.min(axis=1) + 1e-12).all()
        assert set(labels[labels >= 0]) <= set(range(150)) - {i}


# -- seeds -----------------------------------------------------------------------------------
def test_points_inside_is_exact_for_a_cube_and_watertight_on_grid_points():
    V, o, c = meshes.cube()
    T = _triangles(V, o, c)
    P = np.random.default_rng(0).uniform(-0.5, 1.5, (5000, 3))
    assert (vo.points_inside(P, V, T) == ((P > 0) & (P < 1)).all(axis=1)).all()
    # points on faces and edges whose rays run along edges: each is decided as if moved by
    # (e, e^2) in (y, z), i.e. inside iff 0 <= y < 1 and 0 <= z < 1 (no double counting)
    g = np.array([[0.5, y, z] for y in (0.0, 0.5, 1.0) for z in (0.0, 0.5, 1.0)])
    expect = (g[:, 1] < 1) & (g[:, 2] < 1)
    assert (vo.points_inside(g, V, T) == expect).all()


def test_random_seeds_are_reproducible_and_inside():
    V, o, c = meshes.torus()
    T = _triangles(V, o, c)
    a, b = vo.random_seeds(V, T, 300, seed=4), vo.random_seeds(V, T, 300, seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, vo.random_seeds(V, T, 300, seed=5))
    assert vo.points_inside(a, V, T).all()
    imp = vo.impact_seeds(V, T, 100, center=(2.0, 0, 0), radius=0.4, seed=1)
    assert (np.linalg.norm(imp - [2.0, 0, 0], axis=1) <= 0.4 + 1e-12).all()


# -- fracture: the guarantees ------------------------------------------------------------------
CASES = [(name, n) for name in MESHES for n in (20, 100)] + [("icosphere", 500)]


@pytest.mark.parametrize("name,n", CASES)
def test_shard_volumes_add_up_and_every_shard_is_closed(name, n):
    V, o, c = MESHES[name]()
    seeds = vo.random_seeds(V, _triangles(V, o, c), n, seed=11)
    res = vo.fracture(V, o, c, seeds)
    assert len(res.shards) == n and res.empty_cells == 0
    assert res.volume_error < 1e-9, res.volume_error
    assert all(_closed(s) and len(s.triangles) >= 4 and s.volume > 0 for s in res.shards)
    # outer faces lie on the source triangles they claim
    src = np.concatenate([s.source_triangle for s in res.shards])
    P = np.concatenate([s.positions[s.triangles] for s in res.shards])[src >= 0]
    A = V[c[res.tri_corner[src[src >= 0]]]]
    n_ = np.cross(A[:, 1] - A[:, 0], A[:, 2] - A[:, 0])
    n_ /= np.linalg.norm(n_, axis=1, keepdims=True)
    assert np.abs(np.einsum("tkj,tj->tk", P - A[:, :1], n_)).max() < 1e-12


def test_shards_do_not_overlap_on_a_sample():
    V, o, c = meshes.torus()
    seeds = vo.random_seeds(V, _triangles(V, o, c), 60, seed=2)
    res = vo.fracture(V, o, c, seeds)
    solids = [_booleans._to_manifold(m3d, s.positions, s.triangles) for s in res.shards]
    rng = np.random.default_rng(0)
    pairs = [tuple(rng.choice(len(solids), 2, replace=False)) for _ in range(40)]
    # neighbours too: the shards of the two closest seeds
    d = np.linalg.norm(res.seeds[:, None] - res.seeds[None], axis=2) + np.eye(len(res.seeds)) * 1e9
    pairs += [(i, int(np.argmin(d[i]))) for i in range(0, len(solids), 3)]
    for i, j in pairs:
        assert (solids[i] ^ solids[j]).volume() < 1e-12 * res.volume


def test_same_seed_same_shards():
    V, o, c = meshes.icosphere(2)
    T = _triangles(V, o, c)
    a = vo.fracture(V, o, c, vo.random_seeds(V, T, 50, seed=9))
    b = vo.fracture(V, o, c, vo.random_seeds(V, T, 50, seed=9))
    assert len(a.shards) == len(b.shards)
    assert all(np.array_equal(x.positions, y.positions) and np.array_equal(x.triangles, y.triangles)
               for x, y in zip(a.shards, b.shards))


# -- extreme seeds -----------------------------------------------------------------------------
def test_one_seed_gives_one_shard_equal_to_the_mesh():
    V, o, c = meshes.torus()
    res = vo.fracture(V, o, c, [[2.0, 0, 0]])
    assert len(res.shards) == 1 and res.volume_error < 1e-12
    assert len(res.shards[0].triangles) == len(_triangles(V, o, c))


def test_coincident_outside_coplanar_and_collinear_seeds():
    V, o, c = meshes.icosphere(2)
    rng = np.random.default_rng(3)
    base = rng.uniform(-0.4, 0.4, (10, 3))
    seeds = np.concatenate([base, base[:4], base[:3] + 1e-12, [[5.0, 5, 5], [0, 0, -3]]])
    res = vo.fracture(V, o, c, seeds)
    assert (res.seeds_merged, res.seeds_outside, len(res.shards)) == (7, 2, 10)
    assert res.volume_error < 1e-12
    g = np.linspace(-0.6, 0.6, 6)
    coplanar = np.array([[x, y, 0.1] for x in g for y in g])
    collinear = np.stack([np.linspace(-0.8, 0.8, 25), np.zeros(25), np.zeros(25)], axis=1)
    for pts in (coplanar, collinear):
        res = vo.fracture(V, o, c, pts)
        assert len(res.shards) == len(pts) and res.volume_error < 1e-12
        assert all(_closed(s) for s in res.shards)
    with pytest.raises(ValueError, match="inside"):
        vo.fracture(V, o, c, [[3.0, 0, 0]])


def test_five_thousand_seeds():
    V, o, c = meshes.icosphere(2)
    seeds = vo.random_seeds(V, _triangles(V, o, c), 5000, seed=1)
    res = vo.fracture(V, o, c, seeds)
    assert len(res.shards) == 5000 and res.volume_error < 1e-9


# -- options and refusals ----------------------------------------------------------------------
def test_margin_leaves_gaps_and_islands_split():
    V, o, c = meshes.torus()
    T = _triangles(V, o, c)
    seeds = vo.random_seeds(V, T, 30, seed=1)
    gap = vo.fracture(V, o, c, seeds, vo.FractureSettings(margin=0.05))
    assert gap.volume_error > 1e-3 and all(_closed(s) for s in gap.shards)
    # two cubes, one seed: one cell holding two islands
    a, oa, ca = meshes.cube()
    V2, o2, c2 = meshes.disjoint_union((a, oa, ca), (a + [3.0, 0, 0], oa, ca))
    one = vo.fracture(V2, o2, c2, [[0.5, 0.5, 0.5]])
    two = vo.fracture(V2, o2, c2, [[0.5, 0.5, 0.5]], vo.FractureSettings(split_islands=True))
    assert (len(one.shards), len(two.shards)) == (1, 2) and two.volume_error < 1e-12


def test_recursion_refractures_the_largest_shards_and_keeps_the_volume():
    V, o, c = meshes.icosphere(2)
    seeds = vo.random_seeds(V, _triangles(V, o, c), 8, seed=1)
    res = vo.fracture(V, o, c, seeds, vo.FractureSettings(recursion=1, recursion_share=0.25,
                                                            recursion_cells=5))
    assert len(res.shards) == 6 + 2 * 5
    assert abs(sum(s.volume for s in res.shards) - res.volume) < 1e-9 * res.volume


def test_open_mesh_is_refused_with_a_clear_message():
    V, o, c = meshes.grid()
    with pytest.raises(ValueError, match="not closed"):
        vo.fracture(V, o, c, [[1.0, 1.0, 0.0]])


# -- fast paths: interior cells without a boolean, grouped booleans, bulk shard meshes -------
@pytest.mark.parametrize("name,n", [("icosphere", 300), ("torus", 200)])
def test_interior_cells_equal_their_boolean_and_are_closed(name, n):
    V, o, c = MESHES[name]()
    T = _triangles(V, o, c)
    seeds = vo.random_seeds(V, T, n, seed=3)
    res = vo.fracture(V, o, c, seeds)
    normals, offs = vo.bounding_planes(V)
    cells = vo.voronoi_cells(res.seeds, normals, offs)
    interior = _booleans._interior_cells(cells, V, T, 1e-10 * np.linalg.norm(np.ptp(V, axis=0)))
    assert res.interior_cells == interior.sum() >= 5
    solid = _booleans._to_manifold(m3d, V, T)
    by_cell = {s.cell: s for s in res.shards}
    for i in np.flatnonzero(interior):
        shard = by_cell[i]
        # the shortcut is only taken when the cell is wholly inside: all its vertices are
        assert vo.points_inside(cells.cell_points(i), V, T).all()
        assert (shard.source_triangle == -1).all() and _closed(shard)
        ref = (solid ^ m3d.Manifold.hull_points(cells.cell_points(i))).volume()
        assert abs(shard.volume - ref) < 1e-12 * ref
    # and the cells that went to the boolean really meet the surface (or hold a mesh vertex)
    assert res.volume_error < 1e-9


def test_grouped_booleans_match_one_boolean_per_cell():
    V, o, c = meshes.torus()
    T = _triangles(V, o, c)
    res = vo.fracture(V, o, c, vo.random_seeds(V, T, 80, seed=4))
    normals, offs = vo.bounding_planes(V)
    cells = vo.voronoi_cells(res.seeds, normals, offs)
    solid = _booleans._to_manifold(m3d, V, T)
    for shard in res.shards:
        piece = solid ^ m3d.Manifold.hull_points(cells.cell_points(shard.cell))
        assert abs(shard.volume - piece.volume()) < 1e-12 * res.volume
        assert len(shard.triangles) >= 4 and _closed(shard)


def test_box_pairs_and_groups_against_brute_force():
    rng = np.random.default_rng(2)
    lo = rng.uniform(0, 1, (300, 3))
    hi = lo + rng.uniform(0, 0.15, (300, 3))
    i, j = _booleans._box_pairs(lo, hi, lo, hi, 0.1, same=True)
    brute = np.all((lo[:, None] <= hi[None]) & (lo[None] <= hi[:, None]), axis=2)
    ref = {(a, b) for a, b in zip(*np.nonzero(np.triu(brute, 1)))}
    assert set(zip(i.tolist(), j.tolist())) == ref and len(i) == len(ref)
    g = _booleans._groups(lo, hi, 1e-3)
    for a, b in ref:
        assert g[a] != g[b]


def test_shard_meshes_in_bulk_and_closed_shards():
    from addon.geometry.mesh.arrays import MeshArrays

    V, o, c = meshes.torus()
    res = vo.fracture(V, o, c, vo.random_seeds(V, _triangles(V, o, c), 25, seed=6))
    src = MeshArrays(V, o, c)
    bulk, corner_edges = vo.shard_meshes(res.shards, src, res.tri_corner, res.tri_face, 1,
                                         with_corner_edge=True)
    for shard, m, ce in zip(res.shards, bulk, corner_edges):
        ref = MeshArrays(m.positions, m.offsets, m.corners)
        assert np.array_equal(m.edges, ref.edges)
        assert np.array_equal(ce, ref.corner_edge_in_mesh_order())
        assert np.allclose(m.positions + shard.centroid, shard.positions, rtol=0, atol=1e-12)
        mat = m.attributes["material_index"].values
        assert ((mat == 1) == (shard.source_triangle < 0)).all()
    assert vo.closed_shards(res.shards).all()
    open_shard = vo.Shard(res.shards[0].positions, res.shards[0].triangles[1:],
                          res.shards[0].source_triangle[1:], 0)
    assert not vo.closed_shards([open_shard, res.shards[1]])[0]
    assert vo.closed_shards([open_shard, res.shards[1]])[1]


# -- the manifold3d version gate -----------------------------------------------------------------
@pytest.mark.parametrize("found,ok", [("3.5.5", True), ("3.5.9", True), ("4.0.0", True),
                                      ("4.0.3", True), ("3.5.4", False), ("3.4.1", False),
                                      ("4.1.0", False), ("5.0.0", False), (None, False)])
def test_unverified_manifold3d_releases_are_refused(monkeypatch, found, ok):
    import importlib.metadata

    def metadata_version(name):
        if found is None:
            raise importlib.metadata.PackageNotFoundError(name)
        return found

    monkeypatch.setattr(importlib.metadata, "version", metadata_version)
    if found is None or found < "4":  # 3.x tells its version only through the metadata
        monkeypatch.delattr(m3d, "version", raising=False)
    else:  # 4.0+ also reports it itself
        monkeypatch.setattr(m3d, "version", lambda: tuple(map(int, found.split("."))),
                            raising=False)
    if ok:
        assert _booleans._manifold() is m3d
        return
    with pytest.raises(ValueError, match=r"manifold3d (%s|of unknown version) is not a release"
                       % (found or "").replace(".", r"\.")) as err:
        vo.fracture(*meshes.icosphere(1), np.zeros((1, 3)))
    assert "3.5.5 to 3.5.x and 4.0.x" in str(err.value)
