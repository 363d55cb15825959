"""``advgfx.subdivide(selected_only=True)`` in background Blender (issue #20): the selected faces
refined, their border held, from Edit Mode as an artist does; against Blender's own Subdivision
Surface modifier on the selection cut out with its border creased 1.0."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

import artist_scene as scene
from artist_scene import MOVE

pytestmark = pytest.mark.bpy


def _report(obj):
    from advanced_graphics_toolkit.addon import reports

    return reports.get(obj, "subdivide")


def _faces(mesh):
    return [tuple(p.vertices) for p in mesh.polygons]


def _select_faces(mesh, chosen):
    for p in mesh.polygons:
        p.select = bool(chosen[p.index])


def _euler(mesh):
    return len(mesh.vertices) - len(mesh.edges) + len(mesh.polygons)


@pytest.mark.parametrize("scheme,options", [("CATMULL_CLARK", {}), ("CATMULL_CLARK", {"limit": True}),
                                            ("LOOP", {"triangulate": True}), ("BUTTERFLY", {"triangulate": True})])
def test_one_face_from_edit_mode(blender, scheme, options):
    import bpy

    obj = scene.cube(bpy)
    expected = scene.positions(obj.data) + MOVE
    scene.enter_edit_mode(bpy, obj, select_face=0)
    assert bpy.ops.advgfx.subdivide(scheme=scheme, levels=2, selected_only=True, **options) == {"FINISHED"}
    assert obj.mode == "EDIT" and bpy.context.mode == "EDIT_MESH"
    bpy.ops.object.mode_set(mode="OBJECT")
    mesh = obj.data
    # the unflushed edit is used, no cube vertex moved, the cube is still closed
    np.testing.assert_allclose(scene.positions(mesh)[:8], expected, atol=1e-6)
    assert _euler(mesh) == 2
    per_face = 16 if scheme == "CATMULL_CLARK" else 32           # (two triangles for Loop, Butterfly)
    assert len(mesh.polygons) == per_face + 5
    # the new faces are selected (as Blender's Subdivide leaves them), nothing else
    f = scene.flags(mesh)
    assert f["select_face"].tolist() == [True] * per_face + [False] * 5
    sides = sorted(len(p.vertices) for p in mesh.polygons[per_face:])
    assert sides == [4, 7, 7, 7, 7]                               # 3 border points on each side face
    report = _report(obj)
    assert report["edit_mode"] is True and report["selected_faces"] == 1
    assert report["scope"] == "the 1 selected face"
    # the error figures are the patch's: a flat square, on its limit surface already or moved there
    figure = "level_change" if scheme == "BUTTERFLY" else "limit_offset" if options.get("limit") else "limit_error"
    assert report[figure] is not None and report[figure] < 1e-6


def _torus_with_a_selection(bpy):
    """A torus with the faces right of x = 0.3 and above z = -0.1 selected: its object, positions,
    faces and selection."""
    scene.object_mode(bpy)
    bpy.ops.mesh.primitive_torus_add(major_segments=16, minor_segments=8)
    obj = bpy.context.object
    mesh = obj.data
    P = scene.positions(mesh)
    faces = _faces(mesh)
    centre = np.array([P[list(f)].mean(0) for f in faces])
    chosen = (centre[:, 0] > 0.3) & (centre[:, 2] > -0.1)
    _select_faces(mesh, chosen)
    return obj, P, faces, chosen


def _subsurf_of_the_cut_out(bpy, mesh, chosen, levels, attributes=()):
    """Blender's Subdivision Surface (``levels``, no limit) of the selected faces of ``mesh`` cut
    out as their own mesh with the border held (edges and vertices shared with an unselected face
    creased 1.0), the ``attributes`` (names of point and edge attributes of ``mesh``) copied
    over: ``(positions, edges, {name: values}, vertices shared with an unselected face)``."""
    P, faces = scene.positions(mesh), _faces(mesh)
    used = sorted({v for f, c in zip(faces, chosen) if c for v in f})
    local = {v: i for i, v in enumerate(used)}
    others = {v for f, c in zip(faces, chosen) if not c for v in f}
    cut = bpy.data.meshes.new("Cut")
    cut.from_pydata(P[used].tolist(), [], [[local[v] for v in f] for f, c in zip(faces, chosen) if c])
    cut.update()
    cut_edges = [tuple(sorted((used[a], used[b]))) for a, b in (e.vertices for e in cut.edges)]
    other_edges = {tuple(sorted(e)) for f, c in zip(faces, chosen) if not c for e in zip(f, f[1:] + f[:1])}
    cut.attributes.new("crease_edge", "FLOAT", "EDGE").data.foreach_set(
        "value", [1.0 if e in other_edges else 0.0 for e in cut_edges])
    cut.attributes.new("crease_vert", "FLOAT", "POINT").data.foreach_set(
        "value", [1.0 if v in others else 0.0 for v in used])
    edge_row = {tuple(sorted(e.vertices)): e.index for e in mesh.edges}
    for name in attributes:
        attr = mesh.attributes[name]
        values = scene.read(attr.data, "value", 1, bool if attr.data_type == "BOOLEAN" else np.int32)
        values = values[used] if attr.domain == "POINT" else values[[edge_row[e] for e in cut_edges]]
        cut.attributes.new(name, attr.data_type, attr.domain).data.foreach_set("value", values)
    cut_obj = bpy.data.objects.new("Cut", cut)
    bpy.context.scene.collection.objects.link(cut_obj)
    mod = cut_obj.modifiers.new("ref", "SUBSURF")
    mod.levels = levels
    mod.use_limit_surface = False
    ev = cut_obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    ref = ev.to_mesh()
    out = (scene.positions(ref), scene.read(ref.edges, "vertices", 2, np.int32),
           {name: scene.read(ref.attributes[name].data, "value", 1,
                             bool if ref.attributes[name].data_type == "BOOLEAN" else np.int32)
            for name in attributes}, others)
    ev.to_mesh_clear()
    return out


def test_the_patch_is_blenders_subsurf_of_the_selection_with_its_border_creased(blender):
    """The independent check: cut the selection out as its own mesh, crease its border edges
    and vertices 1.0, let Blender's Subdivision Surface modifier refine it, and find every one
    of its points among the patch's."""
    import bpy

    obj, P, faces, chosen = _torus_with_a_selection(bpy)
    expected, _, _, others = _subsurf_of_the_cut_out(bpy, obj.data, chosen, 2)

    scene.only(bpy, obj)
    assert bpy.ops.advgfx.subdivide(levels=2, selected_only=True) == {"FINISHED"}
    k = 16 * int(chosen.sum())
    out = scene.positions(obj.data)
    patch = sorted({v for p in obj.data.polygons[:k] for v in p.vertices})
    assert len(patch) == len(expected)
    d, _ = cKDTree(out[patch]).query(expected)
    back, _ = cKDTree(expected).query(out[patch])
    assert max(d.max(), back.max()) < 1e-5
    # the rest of the torus did not move, and it is still closed
    np.testing.assert_allclose(out[sorted(others)], P[sorted(others)], atol=0)
    assert _euler(obj.data) == 0
    report = _report(obj)
    assert report["limit_error"] > 0 and report["selected_faces"] == int(chosen.sum())
    from advanced_graphics_toolkit.operators.subdivide import summary

    assert f"x2 (the {int(chosen.sum())} selected faces): {len(faces)} -> {len(obj.data.polygons)} faces" in summary(report)


DISCRETE = (("sharp_edge", "BOOLEAN", "EDGE"), ("edge_id", "INT", "EDGE"), ("vert_id", "INT", "POINT"),
            ("vert_flag", "BOOLEAN", "POINT"))


@pytest.mark.parametrize("levels", [1, 2])
def test_edge_and_integer_data_of_the_patch_as_blenders_subsurf(blender, levels):
    """Sharp edges, an integer edge attribute and integer / boolean point data: in the patch as
    Blender's Subdivision Surface carries them on the cut-out selection (matched by position),
    on the unselected faces as they were (each piece of a border edge its edge's value)."""
    import bpy

    obj, P, faces, chosen = _torus_with_a_selection(bpy)
    mesh = obj.data
    rng = np.random.default_rng(5)
    before = {}
    for name, kind, domain in DISCRETE:
        size = len(mesh.vertices) if domain == "POINT" else len(mesh.edges)
        values = rng.random(size) < 0.3 if kind == "BOOLEAN" else rng.integers(-9, 10, size)
        mesh.attributes.new(name, kind, domain).data.foreach_set("value", values)
        before[name] = values
    names = [name for name, _, _ in DISCRETE]
    P0, E0, A0, others = _subsurf_of_the_cut_out(bpy, mesh, chosen, levels, names)
    old_edges = {tuple(sorted(e.vertices)): e.index for e in mesh.edges}

    scene.only(bpy, obj)
    assert bpy.ops.advgfx.subdivide(levels=levels, selected_only=True) == {"FINISHED"}
    assert _report(obj)["dropped_attributes"] == []
    mesh = obj.data
    k = 4 ** levels * int(chosen.sum())
    out = scene.positions(mesh)
    patch = np.array(sorted({v for p in mesh.polygons[:k] for v in p.vertices}))
    dist, j = cKDTree(P0).query(out[patch])   # our patch vertex -> Blender's, by position
    assert dist.max() < 1e-5 and len(np.unique(j)) == len(P0)
    to_blender = np.full(len(out), -1)
    to_blender[patch] = j
    E = scene.read(mesh.edges, "vertices", 2, np.int32)
    in_patch = (to_blender[E] >= 0).all(1)
    rest_edges = {tuple(sorted(e)) for p in mesh.polygons[k:] for e in zip(p.vertices, p.vertices[1:] + p.vertices[:1])}
    for name, kind, domain in DISCRETE:
        attr = mesh.attributes[name]
        got = scene.read(attr.data, "value", 1, bool if kind == "BOOLEAN" else np.int32)
        if domain == "POINT":
            np.testing.assert_array_equal(got[patch], A0[name][j], err_msg=name)
            rest = np.setdiff1d(np.arange(len(P)), patch)
            np.testing.assert_array_equal(got[rest], before[name][rest], err_msg=name)
            continue
        theirs = {tuple(sorted(e)): v for e, v in zip(E0.tolist(), A0[name].tolist())}
        ours = {tuple(sorted(e)): v for e, v in zip(to_blender[E[in_patch]].tolist(), got[in_patch].tolist())}
        assert ours == theirs and any(theirs.values()), name
        # edges of the unselected faces that were there before keep their values
        kept = [(i, old_edges[tuple(sorted(e))]) for i, e in enumerate(E.tolist())
                if tuple(sorted(e)) in rest_edges and tuple(sorted(e)) in old_edges]
        assert kept and all(got[i] == before[name][o] for i, o in kept), name


def test_keys_groups_uvs_and_materials_are_carried(blender):
    import bpy

    scene.object_mode(bpy)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=2)
    obj = bpy.context.object
    scene.add_shape_keys(obj)
    mesh = obj.data
    for name in ("A", "B"):
        obj.data.materials.append(bpy.data.materials.new(name))
    mats = np.arange(len(mesh.polygons)) % 2
    mesh.polygons.foreach_set("material_index", mats.astype(np.int32))
    mesh.attributes.new("crease_edge", "FLOAT", "EDGE").data.foreach_set("value", [0.25] * len(mesh.edges))
    P = scene.positions(mesh)
    uv_before = scene.read(mesh.uv_layers.active.uv, "vector", 2)
    chosen = np.zeros(len(mesh.polygons), bool)
    chosen[[7, 8, 13, 14]] = True
    _select_faces(mesh, chosen)
    rest_before = [f for f, c in zip(_faces(mesh), chosen) if not c]
    rest_uv = [uv_before[p.loop_start:p.loop_start + p.loop_total] for p, c in zip(mesh.polygons, chosen) if not c]
    scene.only(bpy, obj)
    assert bpy.ops.advgfx.subdivide(levels=1, selected_only=True) == {"FINISHED"}
    mesh = obj.data
    keys = scene.key_positions(mesh)
    np.testing.assert_allclose(keys["Basis"], scene.positions(mesh), atol=1e-6)
    np.testing.assert_allclose(keys["Up"] - keys["Basis"], np.tile([0, 0, 0.5], (len(mesh.vertices), 1)), atol=1e-5)
    np.testing.assert_allclose(scene.positions(mesh)[:len(P)], P, atol=0)
    group = obj.vertex_groups["top"].index
    w = [next(g.weight for g in v.groups if g.group == group) for v in mesh.vertices]
    np.testing.assert_allclose(w, 0.5, atol=1e-6)
    k = 4 * int(chosen.sum())
    got = np.zeros(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("material_index", got)
    assert got.tolist() == np.repeat(mats[chosen], 4).tolist() + mats[~chosen].tolist()
    # the unselected faces: their corners and UVs as they were, the new border corners between
    uv = scene.read(mesh.uv_layers.active.uv, "vector", 2)
    for p, before, before_uv in zip(mesh.polygons[k:], rest_before, rest_uv):
        old = [i for i, v in enumerate(p.vertices) if v < len(P)]
        assert [p.vertices[i] for i in old] == list(before)
        np.testing.assert_allclose(uv[p.loop_start + np.array(old)], before_uv, atol=0)
    # the creases of the unselected faces' edges are theirs still; used up in the patch
    crease = scene.read(mesh.attributes["crease_edge"].data, "value", 1)
    rest_edges = {tuple(sorted(e)) for p in mesh.polygons[k:] for e in zip(p.vertices, p.vertices[1:] + p.vertices[:1])}
    in_rest = np.array([tuple(sorted(e.vertices)) in rest_edges for e in mesh.edges])
    np.testing.assert_allclose(crease[in_rest], 0.25)
    assert in_rest.sum() < len(crease) and not crease[~in_rest].any()
    assert _report(obj)["dropped_attributes"] == []
    # one UV island: every vertex has one UV on all its corners, across the border too
    corner_vertex = scene.read(mesh.loops, "vertex_index", 1, np.int32)
    spread = np.zeros((len(mesh.vertices), 2))
    first = np.full((len(mesh.vertices), 2), np.nan)
    for v, t in zip(corner_vertex, uv):
        first[v] = t if np.isnan(first[v, 0]) else first[v]
        spread[v] = np.maximum(spread[v], np.abs(t - first[v]))
    assert spread.max() < 1e-6


@pytest.mark.parametrize("setup", ["doo_sabin", "nothing_selected"])
def test_refusals_leave_the_data_as_it_was(blender, setup):
    import bpy

    obj = scene.cube(bpy)
    expected = scene.positions(obj.data) + MOVE
    scene.enter_edit_mode(bpy, obj, select_face=0)
    kwargs = {"scheme": "DOO_SABIN"} if setup == "doo_sabin" else {}
    if setup == "nothing_selected":
        import bmesh

        bm = bmesh.from_edit_mesh(obj.data)
        for elem in (*bm.verts, *bm.edges, *bm.faces):
            elem.select = False
        bmesh.update_edit_mesh(obj.data)
    message = "Doo-Sabin can't subdivide the selected faces only" if setup == "doo_sabin" else "no face is selected"
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.advgfx.subdivide(levels=1, selected_only=True, **kwargs)
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    np.testing.assert_allclose(scene.positions(obj.data), expected, atol=1e-6)   # the edit, kept
    assert len(obj.data.polygons) == 6 and scene.flags(obj.data)["select_face"].sum() == int(setup == "doo_sabin")


def test_hidden_faces_stay_hidden_and_are_never_refined(blender):
    import bmesh
    import bpy

    obj = scene.cube(bpy)
    scene.enter_edit_mode(bpy, obj, select_face=0)
    bm = bmesh.from_edit_mesh(obj.data)
    bm.faces.ensure_lookup_table()
    neighbour = next(f for f in bm.faces if f.index != 0 and set(f.verts) & set(bm.faces[0].verts))
    hidden = neighbour.index
    neighbour.hide_set(True)
    bmesh.update_edit_mesh(obj.data)
    assert bpy.ops.advgfx.subdivide(levels=1, selected_only=True) == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    f = scene.flags(obj.data)
    assert len(obj.data.polygons) == 4 + 5 and f["select_face"].sum() == 4
    assert f["hide_face"].tolist() == [False] * 4 + [i == hidden for i in range(6) if i != 0]
    assert len(obj.data.polygons[4 + hidden - 1].vertices) == 5    # it gained the border point


WHOLE_AND_SELECTED = [(scheme, options, selected_only) for scheme, options in
                      [("CATMULL_CLARK", {}), ("CATMULL_CLARK", {"limit": True}), ("DOO_SABIN", {}),
                       ("LOOP", {"triangulate": True}), ("BUTTERFLY", {"triangulate": True})]
                      for selected_only in (False, True) if not (selected_only and scheme == "DOO_SABIN")]


def _normals(mesh):
    return scene.read(mesh.polygons, "normal", 3).astype(np.float64)


@pytest.mark.parametrize("scheme,options,selected_only", WHOLE_AND_SELECTED)
def test_selection_and_hidden_state_kept_by_every_scheme(blender, scheme, options, selected_only):
    """From Edit Mode, face 0 selected and the opposite face hidden, the vertices moved: the
    result is that of the same cube unmoved in Object Mode, moved; the selected faces are
    face 0's children (as many as the scheme makes of a quad, facing its way), the hidden ones
    the opposite face's, and the vertex and edge flags agree with the faces as Blender keeps
    them (selected: on a selected face; hidden: every face around hidden)."""
    import bmesh
    import bpy

    options = dict(options, scheme=scheme, levels=1, selected_only=selected_only)
    reference = scene.cube(bpy, "Reference")  # the same flags set in Object Mode, not moved
    n0 = _normals(reference.data)[0]
    opposite = int(np.argmin(_normals(reference.data) @ n0))
    reference.data.polygons.foreach_set("select", np.arange(6) == 0)
    reference.data.polygons.foreach_set("hide", np.arange(6) == opposite)
    scene.only(bpy, reference)
    assert bpy.ops.advgfx.subdivide(**options) == {"FINISHED"}
    obj = scene.cube(bpy)
    scene.enter_edit_mode(bpy, obj, select_face=0)
    bm = bmesh.from_edit_mesh(obj.data)
    bm.faces.ensure_lookup_table()
    bm.faces[opposite].hide_set(True)
    bmesh.update_edit_mesh(obj.data)
    assert bpy.ops.advgfx.subdivide(**options) == {"FINISHED"}
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    mesh = obj.data
    # the unflushed edit was subdivided: the reference's result moved by it (affine invariance)
    np.testing.assert_allclose(scene.positions(mesh), scene.positions(reference.data) + MOVE, atol=1e-5)
    f = scene.flags(mesh)
    # children of one quad at one level: Doo-Sabin its one F-face, Loop and Butterfly the 4 of
    # each of its 2 triangles; the hidden face is never refined by a selected-only run
    children = {"DOO_SABIN": 1, "LOOP": 8, "BUTTERFLY": 8}.get(scheme, 4)
    assert f["select_face"].sum() == children
    assert f["hide_face"].sum() == (1 if selected_only else children)
    normals = _normals(mesh)
    assert (normals[f["select_face"]] @ n0 > 0.5).all() and (normals[f["hide_face"]] @ n0 < -0.5).all()
    assert not (f["select_face"] & f["hide_face"]).any()
    corner_vert = scene.read(mesh.loops, "vertex_index", 1, np.int32)
    corner_face = np.repeat(np.arange(len(mesh.polygons)), scene.read(mesh.polygons, "loop_total", 1, np.int32))
    on_selected = np.zeros(len(mesh.vertices), bool)
    on_selected[corner_vert[f["select_face"][corner_face]]] = True
    np.testing.assert_array_equal(f["select_vert"], on_selected)
    visible_face = np.zeros(len(mesh.vertices), bool)
    visible_face[corner_vert[~f["hide_face"][corner_face]]] = True
    np.testing.assert_array_equal(f["hide_vert"], ~visible_face)
    np.testing.assert_array_equal(f["select_edge"], _edge_on(mesh, f["select_face"]))
    np.testing.assert_array_equal(f["hide_edge"], ~_edge_on(mesh, ~f["hide_face"]))


def _edge_on(mesh, faces):
    """(E,) bool: the edge belongs to one of ``faces`` ((F,) bool)."""
    corner_edge = scene.read(mesh.loops, "edge_index", 1, np.int32)
    corner_face = np.repeat(np.arange(len(mesh.polygons)), scene.read(mesh.polygons, "loop_total", 1, np.int32))
    out = np.zeros(len(mesh.edges), bool)
    out[corner_edge[faces[corner_face]]] = True
    return out
