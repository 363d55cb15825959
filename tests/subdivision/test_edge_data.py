"""Edge data and integer/boolean point data through Catmull-Clark, Loop and Butterfly
(:mod:`addon.geometry.subdivision.edge_data`): invariants without bpy, then against Blender's
Subdivision Surface modifier on Suzanne and on a real scan with seams."""

import numpy as np
import pytest

import meshes
from addon.geometry.mesh.topology import Topology
from addon.geometry.subdivision import edge_data
from addon.geometry.subdivision.butterfly import butterfly_refinement
from addon.geometry.subdivision.catmull_clark import catmull_clark_refinement
from addon.geometry.subdivision.doo_sabin import doo_sabin_refinement
from addon.geometry.subdivision.loop import loop_refinement

SCHEMES = {
    "catmull-clark": catmull_clark_refinement,
    "loop": lambda n, o, c, levels: loop_refinement(n, o, c, levels, triangulate=True),
    "butterfly": lambda n, o, c, levels: butterfly_refinement(n, o, c, levels, triangulate=True),
}


def _parents(V, offsets, corners, scheme, levels):
    ref = SCHEMES[scheme](len(V), offsets, corners, levels)
    edges_in = Topology(len(V), offsets, corners).edges
    edges = Topology(ref.n_verts if hasattr(ref, "n_verts") else ref.ops.shape[0], ref.offsets, ref.corners).edges
    return edges_in, edges, edge_data.edge_parents(edges_in, edges, edge_data.level_sizes(ref))


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("shape", ["cube", "grid", "icosphere"])
@pytest.mark.parametrize("levels", [1, 2, 3])
def test_every_parent_edge_splits_into_a_chain_of_two_to_the_levels(scheme, shape, levels):
    """Each input edge (closed or open mesh) has exactly 2^levels children, forming one chain from
    one of its ends to the other; no other refined edge has a parent (a triangulation's
    diagonals included)."""
    V, offsets, corners = getattr(meshes, shape)()
    edges_in, edges, parent = _parents(V, offsets, corners, scheme, levels)
    counts = np.bincount(parent[parent >= 0], minlength=len(edges_in))
    assert (counts == 2 ** levels).all()
    n_interior = len(edges) - len(edges_in) * 2 ** levels
    assert (parent < 0).sum() == n_interior
    for e in (0, len(edges_in) // 2, len(edges_in) - 1):
        chain = edges[parent == e]
        ends, times = np.unique(chain, return_counts=True)
        # a path: its two ends (the parent edge's original vertices) once, inner points twice
        assert sorted(ends[times == 1].tolist()) == sorted(edges_in[e].tolist())
        assert (times[times != 1] == 2).all()


def test_flagged_edges_count_and_refused_numbering():
    V, offsets, corners = meshes.torus()
    edges_in, edges, parent = _parents(V, offsets, corners, "catmull-clark", 2)
    flag = np.zeros(len(edges_in), bool)
    flag[::5] = True
    assert flag[parent[parent >= 0]].sum() == 4 * flag.sum()
    # Doo-Sabin numbers its vertices otherwise: the function says so instead of guessing
    ref = doo_sabin_refinement(len(V), offsets, corners, 1)
    refined_edges = Topology(ref.ops.shape[0], ref.offsets, ref.corners).edges
    with pytest.raises(ValueError, match="not a one-point-per-edge refinement"):
        edge_data.edge_parents(edges_in, refined_edges, edge_data.level_sizes(ref))


def test_point_values_are_bilinear():
    """A linear function of the positions is reproduced exactly by the bilinear rule on a flat
    grid (each new point is its edge's midpoint or its quad's centre)."""
    V, offsets, corners = meshes.grid(bump=0.0)
    ref = catmull_clark_refinement(len(V), offsets, corners, 2)
    edges = Topology(ref.ops.shape[0], ref.offsets, ref.corners).edges
    out = edge_data.point_values(V[:, :2], edges, edge_data.level_sizes(ref))
    np.testing.assert_array_equal(out[:len(V)], V[:, :2])
    # the refined grid's points are a regular lattice 4x finer
    step = np.diff(np.unique(V[:, 0]))[0] / 4
    frac = out / step
    np.testing.assert_allclose(frac, np.round(frac), atol=1e-9)
    assert len(np.unique(np.round(frac), axis=0)) == len(out)


def _subsurf(obj, levels):
    """Blender's Subdivision Surface result: positions, edges and the named attributes."""
    import bpy

    mod = obj.modifiers.new("ref", "SUBSURF")
    mod.levels = mod.render_levels = levels
    mod.use_limit_surface = False
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    out = _read(ev.to_mesh())
    ev.to_mesh_clear()
    obj.modifiers.remove(mod)
    return out


def _read(mesh):
    P = np.zeros(3 * len(mesh.vertices), np.float32)
    mesh.vertices.foreach_get("co", P)
    E = np.zeros(2 * len(mesh.edges), np.int32)
    mesh.edges.foreach_get("vertices", E)
    attrs = {}
    for a in mesh.attributes:
        if a.domain in ("POINT", "EDGE") and a.data_type in ("BOOLEAN", "INT") and not a.name.startswith("."):
            v = np.zeros(len(a.data), bool if a.data_type == "BOOLEAN" else np.int32)
            a.data.foreach_get("value", v)
            attrs[a.name] = v
    return P.reshape(-1, 3).astype(np.float64), E.reshape(-1, 2), attrs, mesh.has_custom_normals


def _compare_with_subsurf(obj, levels, names):
    import bpy
    from scipy.spatial import cKDTree
    from advanced_graphics_toolkit.addon import reports

    P0, E0, A0, _ = _subsurf(obj, levels)
    assert bpy.ops.advgfx.subdivide(levels=levels) == {"FINISHED"}  # the default: nothing to opt in
    P, E, A, custom = _read(obj.data)
    diag = np.linalg.norm(np.ptp(P0, axis=0))
    dist, j = cKDTree(P0).query(P)  # ours -> Blender's vertex, by position
    assert dist.max() < 1e-5 * diag and len(np.unique(j)) == len(P0)
    for name in names:
        if A0[name].shape[0] == len(E0):  # edges: the flagged ones as pairs of Blender's vertices
            ours = {tuple(sorted(e)) for e in j[E[A[name] != 0]].tolist()}
            theirs = {tuple(sorted(e)) for e in E0[A0[name] != 0].tolist()}
            assert ours == theirs and len(ours) > 0, name
        else:
            np.testing.assert_array_equal(A[name], A0[name][j], err_msg=name)
    return reports.get(obj, "subdivide"), custom


@pytest.mark.bpy
@pytest.mark.parametrize("levels", [1, 2, 3])
def test_like_blender_subsurf_on_suzanne(blender, levels):
    """sharp_edge, uv_seam, an integer edge attribute and integer/boolean point attributes as
    Blender's modifier carries them (Suzanne: quads, triangles, open boundaries); the custom
    normals dropped as it drops them, and named."""
    import bpy

    bpy.ops.mesh.primitive_monkey_add()
    obj = bpy.context.object
    m = obj.data
    rng = np.random.default_rng(1)
    for name, kind, domain, values in (
            ("sharp_edge", "BOOLEAN", "EDGE", rng.random(len(m.edges)) < 0.2),
            ("uv_seam", "BOOLEAN", "EDGE", rng.random(len(m.edges)) < 0.1),
            ("edge_id", "INT", "EDGE", rng.integers(-5, 6, len(m.edges))),
            ("vert_id", "INT", "POINT", rng.integers(-9, 10, len(m.vertices))),
            ("vert_flag", "BOOLEAN", "POINT", rng.random(len(m.vertices)) < 0.1)):
        m.attributes.new(name, kind, domain).data.foreach_set("value", values)
    m.normals_split_custom_set_from_vertices([(0, 0, 1)] * len(m.vertices))
    assert m.has_custom_normals
    as_attribute = "custom_normal" in m.attributes  # (Blender 4.2 keeps them elsewhere)
    r, custom = _compare_with_subsurf(obj, levels, ["sharp_edge", "uv_seam", "edge_id", "vert_id", "vert_flag"])
    assert r["dropped_attributes"] == ["custom_normal"] * as_attribute and not custom


@pytest.mark.bpy
@pytest.mark.parametrize("levels", [2, 3])
def test_integer_points_exactly_as_blender_on_quads(blender, levels):
    """On quads Blender interpolates integers bilinearly from the corners at every level and
    rounds once (inside triangles and n-gons it rounds its ptex corners first: Suzanne's test)."""
    import bpy

    bpy.ops.mesh.primitive_torus_add()
    obj = bpy.context.object
    m = obj.data
    rng = np.random.default_rng(2)
    m.attributes.new("vert_id", "INT", "POINT").data.foreach_set("value", rng.integers(-9, 10, len(m.vertices)))
    m.attributes.new("sharp_edge", "BOOLEAN", "EDGE").data.foreach_set("value", rng.random(len(m.edges)) < 0.2)
    r, _ = _compare_with_subsurf(obj, levels, ["vert_id", "sharp_edge"])
    assert r["dropped_attributes"] == []


@pytest.mark.bpy
def test_like_blender_subsurf_on_a_scan_with_seams(blender):
    """A textured scan imported from OBJ (custom normals, sharp edges), seams marked from its UV
    islands: no opt-in needed, seams and sharp edges where Blender's modifier puts them."""
    import bpy

    by_name = {p.stem: p for p in meshes.pymeshlab_sample_paths()}
    if "bunny10k_textured" not in by_name:
        pytest.skip("pymeshlab's sample meshes are not installed")
    bpy.ops.wm.obj_import(filepath=str(by_name["bunny10k_textured"]))
    obj = bpy.context.selected_objects[0]
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.uv.seams_from_islands()
    bpy.ops.object.mode_set(mode="OBJECT")
    m = obj.data
    if "uv_seam" not in m.attributes:
        pytest.skip("seams are a public attribute from Blender 5.0 on")
    seams = np.zeros(len(m.edges), bool)
    m.attributes["uv_seam"].data.foreach_get("value", seams)
    assert seams.sum() > 100
    names = ["uv_seam"] + (["sharp_edge"] if "sharp_edge" in m.attributes else [])
    r, custom = _compare_with_subsurf(obj, 1, names)
    assert set(r["dropped_attributes"]) <= {"custom_normal"} and not custom


# One triangle, vertex values 0, 3, 10 and True, False, False, its edge 0-1 sharp. By the rule
# (old vertices keep theirs; a new point the mean of the two points of the edge it splits, the
# levels kept unrounded and rounded once at the end, halves away from zero; a boolean: any):
# level 1 splits 0-1, 1-2, 2-0 at 1.5, 6.5, 5 -> 2, 7, 5; level 2 splits the nine edges of the
# four triangles: 0-(1.5), (1.5)-3, 3-(6.5), (6.5)-10, 10-(5), (5)-0 on the sides and
# (1.5)-(6.5), (6.5)-(5), (5)-(1.5) inside, at 0.75, 2.25, 4.75, 8.25, 7.5, 2.5, 4, 5.75, 3.25
# -> 1, 2, 5, 8, 8, 3, 4, 6, 3. Booleans: level 1 T, F, T; level 2 T, T, F, F, T, T, T, T, T.
TRIANGLE_VALUES = {1: ([2, 5, 7], [False, True, True]),
                   2: ([1, 2, 3, 3, 4, 5, 6, 8, 8], [False] * 2 + [True] * 7)}


@pytest.mark.bpy
@pytest.mark.parametrize("scheme", ["LOOP", "BUTTERFLY"])
@pytest.mark.parametrize("levels", [1, 2])
@pytest.mark.parametrize("selected_only", [False, True])
def test_loop_and_butterfly_carry_integer_points_by_the_stated_rule(blender, scheme, levels, selected_only):
    """Blender has no Loop or Butterfly to compare with: a triangle whose answer is worked out
    by hand from the documented rule (above), through the operator, whole mesh or its one
    face selected. The sharp edge 0-1 becomes a chain of 2**levels edges from vertex 0 to 1."""
    import bpy

    mesh = bpy.data.meshes.new("Tri")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    mesh.attributes.new("vert_id", "INT", "POINT").data.foreach_set("value", [0, 3, 10])
    mesh.attributes.new("vert_flag", "BOOLEAN", "POINT").data.foreach_set("value", [True, False, False])
    sharp = [tuple(sorted(e.vertices)) == (0, 1) for e in mesh.edges]
    mesh.attributes.new("sharp_edge", "BOOLEAN", "EDGE").data.foreach_set("value", sharp)
    mesh.polygons[0].select = True
    obj = bpy.data.objects.new("Tri", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    assert bpy.ops.advgfx.subdivide(scheme=scheme, levels=levels, selected_only=selected_only) == {"FINISHED"}
    P, E, A, _ = _read(obj.data)
    assert len(P) == (6 if levels == 1 else 15)
    assert A["vert_id"][:3].tolist() == [0, 3, 10] and A["vert_flag"][:3].tolist() == [True, False, False]
    ids, flags = TRIANGLE_VALUES[levels]
    new = slice(3, 6) if levels == 1 else slice(6, 15)
    assert sorted(A["vert_id"][new].tolist()) == ids and sorted(A["vert_flag"][new].tolist()) == flags
    if levels == 2:
        assert sorted(A["vert_id"][3:6].tolist()) == TRIANGLE_VALUES[1][0]
    chain = E[A["sharp_edge"]]
    degree = np.bincount(chain.ravel(), minlength=len(P))
    assert len(chain) == 2 ** levels and degree[0] == degree[1] == 1 and set(degree[2:]) <= {0, 2}
