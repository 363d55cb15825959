"""Every operator family called from Edit Mode, as an artist does (issue #20): it sees the
edit-mode state (unflushed edits included), writes where the user sees it, and leaves the user in
Edit Mode with the selection kept (where the topology allows)."""

import numpy as np
import pytest

import artist_scene as scene
import objio
from artist_scene import MOVE

pytestmark = pytest.mark.bpy

CUBE = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


def _moved_cube(bpy):
    obj = scene.cube(bpy)
    before = scene.positions(obj.data)
    scene.enter_edit_mode(bpy, obj)
    return obj, before + MOVE


def _report(obj, op):
    from advanced_graphics_toolkit.addon import reports

    return reports.get(obj, op)


def test_subdivide_sees_the_edits_and_keeps_the_face_selection(blender):
    import bpy

    reference = scene.cube(bpy, "Reference", location=(10, 0, 0))
    scene.only(bpy, reference)
    assert bpy.ops.advgfx.subdivide(levels=1) == {"FINISHED"}
    expected = scene.positions(reference.data) + MOVE
    obj, _ = _moved_cube(bpy)
    assert bpy.ops.advgfx.subdivide(levels=1) == {"FINISHED"}
    assert obj.mode == "EDIT" and bpy.context.mode == "EDIT_MESH"
    bpy.ops.object.mode_set(mode="OBJECT")
    np.testing.assert_allclose(scene.positions(obj.data), expected, atol=1e-6)
    f = scene.flags(obj.data)
    # face 0's four children are selected, with their 9 vertices and 12 edges; nothing is hidden
    assert f["select_face"].sum() == 4 and f["select_vert"].sum() == 9 and f["select_edge"].sum() == 12
    assert not any(f[k].any() for k in ("hide_vert", "hide_edge", "hide_face"))
    assert _report(obj, "subdivide")["edit_mode"] is True


def test_subdivide_keeps_hidden_faces_hidden(blender):
    import bpy
    import bmesh

    obj, _ = _moved_cube(bpy)
    bm = bmesh.from_edit_mesh(obj.data)
    bm.faces.ensure_lookup_table()
    bm.faces[1].hide_set(True)
    bmesh.update_edit_mesh(obj.data)
    assert bpy.ops.advgfx.subdivide(levels=1) == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    f = scene.flags(obj.data)
    assert f["hide_face"].sum() == 4
    assert f["hide_vert"].sum() == 1  # only the face point is inside hidden faces alone
    assert not (f["hide_face"] & f["select_face"]).any()


@pytest.mark.parametrize("op,kwargs,attribute", [
    ("curvature", {}, "gaussian_curvature"),
    ("bake_ao", {"samples": 4, "occluders": "SELF"}, "ao"),
])
def test_attribute_families_write_into_the_edited_mesh(blender, op, kwargs, attribute):
    import bpy

    obj, expected = _moved_cube(bpy)
    selection = None
    assert getattr(bpy.ops.advgfx, op)(**kwargs) == {"FINISHED"}
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")  # what the user gets back when leaving Edit Mode
    mesh = obj.data
    np.testing.assert_allclose(scene.positions(mesh), expected, atol=1e-6)
    assert len(scene.read(mesh.attributes[attribute].data, "value", 1)) == 8
    selection = scene.flags(mesh)
    assert selection["select_face"].tolist() == [True] + [False] * 5
    report = _report(obj, "curvature" if op == "curvature" else "bake_ao")
    assert report["edit_mode"] is True and report["V"] == 8


def test_curvature_values_are_those_of_the_edited_shape(blender):
    import bmesh
    import bpy

    obj, _ = _moved_cube(bpy)
    bm = bmesh.from_edit_mesh(obj.data)
    bm.verts.ensure_lookup_table()
    bm.verts[0].co *= 2.0  # a spike: its angle deficit differs from the cube's pi/2
    bmesh.update_edit_mesh(obj.data)
    bpy.ops.advgfx.curvature()
    bpy.ops.object.mode_set(mode="OBJECT")
    deficit = scene.read(obj.data.attributes["angle_deficit"].data, "value", 1)
    assert not np.allclose(deficit, np.pi / 2)
    assert abs(deficit.sum() - 4 * np.pi) < 1e-5  # Gauss-Bonnet, genus 0


def test_invariants_read_the_edited_mesh(blender):
    import bmesh
    import bpy

    obj, _ = _moved_cube(bpy)
    bm = bmesh.from_edit_mesh(obj.data)
    bm.faces.ensure_lookup_table()
    bm.faces.remove(bm.faces[0])  # an open box: one boundary loop
    bmesh.update_edit_mesh(obj.data)
    assert bpy.ops.advgfx.check_invariants() == {"FINISHED"}
    report = _report(obj, "invariants")
    assert report["F"] == 5 and report["boundary_loops"] == 1 and report["edit_mode"] is True
    assert obj.mode == "EDIT"


def test_fracture_cuts_the_edited_shape(blender):
    import bpy

    from advanced_graphics_toolkit.operators.fracture import voronoi

    if not voronoi.have_manifold():
        pytest.skip("manifold3d missing")
    obj, expected = _moved_cube(bpy)
    assert bpy.ops.advgfx.voronoi_fracture(count=5, seed=1) == {"FINISHED"}
    shards = bpy.data.collections[f"{obj.name}_shards"].objects
    corners = np.concatenate([scene.positions(s.data) + np.array(s.matrix_world.translation) for s in shards])
    np.testing.assert_allclose(corners.min(0), expected.min(0), atol=1e-5)
    np.testing.assert_allclose(corners.max(0), expected.max(0), atol=1e-5)
    assert _report(obj, "fracture")["volume_error"] < 1e-9
    # the original is hidden (it can't be edited): the user is back in Object Mode
    assert not obj.visible_get() and bpy.context.mode == "OBJECT"


def test_node_group_and_shader_from_edit_mode(blender):
    import bpy

    obj, expected = _moved_cube(bpy)
    bpy.ops.advgfx.curvature()
    assert bpy.ops.advgfx.add_node_group(group="HEAT_MAP") == {"FINISHED"}
    assert any(m.type == "NODES" for m in obj.modifiers) and obj.mode == "EDIT"
    assert bpy.ops.advgfx.assign_shader(shader="PHONG") == {"FINISHED"}
    assert obj.advgfx_shader.shader == "PHONG" and obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    np.testing.assert_allclose(scene.positions(obj.data), expected, atol=1e-6)


def test_several_objects_in_edit_mode_come_back_in_edit_mode(blender):
    import bpy

    a = scene.cube(bpy, "A")
    b = scene.cube(bpy, "B", location=(3, 0, 0))
    scene.only(bpy, b, a)
    bpy.ops.object.mode_set(mode="EDIT")
    assert bpy.ops.advgfx.curvature() == {"FINISHED"}
    assert a.mode == b.mode == "EDIT" and bpy.context.view_layer.objects.active == b
    assert a.select_get() and b.select_get()


def test_chaikin_on_a_curve_in_edit_mode(blender):
    import bpy

    from addon.geometry.subdivision.chaikin import chaikin

    obj, P = scene.poly_curve(bpy)
    scene.only(bpy, obj)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.curve.select_all(action="SELECT")
    bpy.ops.transform.translate(value=MOVE)  # lives in the edit copy until Edit Mode ends
    assert bpy.ops.advgfx.chaikin(iterations=2) == {"FINISHED"}
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    (spline,) = obj.data.splines
    co = scene.read(spline.points, "co", 4)[:, :3]
    np.testing.assert_allclose(co, chaikin(P + MOVE, 2, False), atol=1e-5)


def test_chaikin_keeps_the_point_selection_and_hidden_state(blender):
    """Points 1 and 2 selected, end point 4 hidden: a cut point is selected (hidden) when both
    points of its segment are, so the two cuts of segment 1-2 are selected and only the kept
    end point is hidden (Chaikin's open curve: p0, two cuts per segment, p4)."""
    import bpy

    obj, _ = scene.poly_curve(bpy)
    points = obj.data.splines[0].points
    points.foreach_set("select", np.isin(np.arange(5), (1, 2)).astype(np.int32))
    points.foreach_set("hide", (np.arange(5) == 4).astype(np.int32))
    scene.only(bpy, obj)
    bpy.ops.object.mode_set(mode="EDIT")
    assert bpy.ops.advgfx.chaikin(iterations=1) == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    points = obj.data.splines[0].points
    assert np.flatnonzero(scene.read(points, "select", 1, bool)).tolist() == [3, 4]
    assert np.flatnonzero(scene.read(points, "hide", 1, bool)).tolist() == [9]


def test_chaikin_on_loose_mesh_edges_in_edit_mode(blender):
    """A mesh's loose edge chain from Edit Mode: the moved chain is cut; its edge attribute
    (the edges are new) is refused until the user opts in, then named (issue #20)."""
    import bpy

    from addon.geometry.subdivision.chaikin import chaikin

    obj, P = scene.loose_chain(bpy)
    obj.data.attributes.new("bevel_weight_edge", "FLOAT", "EDGE")
    scene.only(bpy, obj)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.transform.translate(value=MOVE)
    with pytest.raises(RuntimeError, match=r"bevel_weight_edge \(edge float\) cannot be carried"):
        bpy.ops.advgfx.chaikin(iterations=1)
    assert obj.mode == "EDIT"
    assert bpy.ops.advgfx.chaikin(iterations=1, drop_attributes=True) == {"FINISHED"}
    report = _report(obj, "chaikin")
    assert obj.mode == "EDIT" and report["dropped_attributes"] == ["bevel_weight_edge"]
    assert report["scope"] == "the whole mesh"
    bpy.ops.object.mode_set(mode="OBJECT")
    co = scene.positions(obj.data)
    expected = chaikin(P + MOVE, 1, False)
    distance = np.linalg.norm(co[:, None] - expected[None], axis=2)  # the same points, in any order
    assert len(co) == len(expected) and distance.min(0).max() < 1e-5 and distance.min(1).max() < 1e-5


def test_chaikin_on_loose_edges_keeps_the_selection_and_hidden_state(blender):
    """A selected triangle and a loose chain 3-4-5-6 with 4, 5 and their edge selected and end 6
    hidden: the triangle keeps its flags; of the chain's new points the two cuts of 4-5 are
    selected (and the edge between them), the kept end 6 is hidden and so is its one edge."""
    import bpy

    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [3, 0, 1], [4, 0, 0], [5, 0, 1]], float)
    mesh = bpy.data.meshes.new("Tri")
    mesh.from_pydata(P.tolist(), [(3, 4), (4, 5), (5, 6)], [(0, 1, 2)])
    edges = [tuple(sorted(e.vertices)) for e in mesh.edges]
    mesh.vertices.foreach_set("select", np.isin(np.arange(7), (0, 1, 2, 4, 5)))
    mesh.vertices.foreach_set("hide", np.arange(7) == 6)
    mesh.edges.foreach_set("select", [max(e) <= 2 or e == (4, 5) for e in edges])
    mesh.edges.foreach_set("hide", [e == (5, 6) for e in edges])
    mesh.polygons.foreach_set("select", [True])
    obj = bpy.data.objects.new("Tri", mesh)
    bpy.context.scene.collection.objects.link(obj)
    scene.only(bpy, obj)
    bpy.ops.object.mode_set(mode="EDIT")
    assert bpy.ops.advgfx.chaikin(iterations=1) == {"FINISHED"}
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    mesh = obj.data
    co, f = scene.positions(mesh), scene.flags(mesh)
    assert len(co) == 3 + 8 and f["select_face"].tolist() == [True]

    def at(points):
        return sorted(int(np.argmin(np.linalg.norm(co - p, axis=1))) for p in points)

    cuts = at([0.75 * P[4] + 0.25 * P[5], 0.25 * P[4] + 0.75 * P[5]])
    assert np.flatnonzero(f["select_vert"]).tolist() == sorted(at(P[:3]) + cuts)
    assert np.flatnonzero(f["hide_vert"]).tolist() == at([P[6]])
    E = [tuple(sorted(e.vertices)) for e in mesh.edges]
    triangle = {tuple(sorted(e)) for e in ((0, 1), (1, 2), (0, 2))}
    triangle = {tuple(sorted(at([P[a], P[b]]))) for a, b in triangle}
    assert {e for e, s in zip(E, f["select_edge"]) if s} == triangle | {tuple(cuts)}
    last = tuple(sorted(at([0.25 * P[5] + 0.75 * P[6], P[6]])))
    assert [e for e, h in zip(E, f["hide_edge"]) if h] == [last]


def test_chaikin_on_curves_keeps_the_point_selection(blender):
    """Points 1 and 2 of a Curves' 4-point curve selected in Edit Mode: the two cuts of their
    segment are selected, nothing else (Blender would keep the first points' flags on the
    resized curve instead)."""
    import bpy

    obj, _ = scene.hair(bpy)
    scene.only(bpy, obj)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.curves.select_all(action="DESELECT")
    obj.data.attributes[".selection"].data.foreach_set("value", [False, True, True, False])
    assert bpy.ops.advgfx.chaikin(iterations=1) == {"FINISHED"}
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    selection = obj.data.attributes[".selection"]
    assert len(obj.data.points) == 8 and selection.domain == "POINT"
    assert np.flatnonzero(scene.read(selection.data, "value", 1, bool)).tolist() == [3, 4]


def test_chaikin_on_curves_keeps_a_curve_selection(blender):
    """Curve selection mode, the second of two curves selected: still the second one after the
    cut (Blender 4.2 gives the object new data, which had no selection)."""
    import bpy

    curves = bpy.data.hair_curves.new("Two")
    curves.add_curves([3, 4])
    curves.position_data.foreach_set("vector", np.random.default_rng(0).normal(size=21).astype(np.float32))
    obj = bpy.data.objects.new("Two", curves)
    bpy.context.scene.collection.objects.link(obj)
    scene.only(bpy, obj)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.curves.set_selection_domain(domain="CURVE")
    bpy.ops.curves.select_all(action="DESELECT")
    obj.data.attributes[".selection"].data.foreach_set("value", [False, True])
    assert bpy.ops.advgfx.chaikin(iterations=1) == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    selection = obj.data.attributes[".selection"]
    assert len(obj.data.points) == 6 + 8 and selection.domain == "CURVE"
    assert scene.read(selection.data, "value", 1, bool).tolist() == [False, True]


def test_chaikin_on_curves_in_edit_mode(blender):
    import bpy

    from addon.geometry.subdivision.chaikin import chaikin

    obj, P = scene.hair(bpy)
    scene.only(bpy, obj)
    bpy.ops.object.mode_set(mode="EDIT")
    assert bpy.ops.advgfx.chaikin(iterations=1) == {"FINISHED"}
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    out = scene.read(obj.data.position_data, "vector", 3)  # Blender 4.2 gives the object new data
    np.testing.assert_allclose(out, chaikin(P, 1), atol=1e-6)


def test_polygonize_a_metaball_in_edit_mode(blender):
    import bpy

    obj = scene.metaball(bpy)
    scene.only(bpy, obj)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.transform.translate(value=MOVE)  # moves the selected element, in Edit Mode
    assert bpy.ops.advgfx.polygonize(resolution=0.2) == {"FINISHED"}
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    out = bpy.data.objects[_report(obj, "polygonize")["output_object"]]
    centre = scene.positions(out.data).mean(0)
    np.testing.assert_allclose(centre, MOVE, atol=0.02)


def test_cli_on_a_blend_saved_in_edit_mode(blender, tmp_path):
    import bpy

    from test_cli import run

    obj, expected = _moved_cube(bpy)
    path = tmp_path / "edited.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))  # saving flushes the edit
    for command, V in ((("invariants",), 8), (("subdivide", "--levels", "1"), 26)):  # a reader, a writer
        out = tmp_path / f"{command[0]}.obj"
        code, lines, err = run(*command, path, "-o", out)
        assert code == 0, err
        assert lines[0]["V"] == V and lines[0]["edit_mode"] is True
        written = objio.read_obj(out).V
        # the edited shape, moved by MOVE (the subdivided cube's centre is the cube's)
        np.testing.assert_allclose(written.mean(0), expected.mean(0), atol=1e-5)


def test_ao_of_the_selected_vertices_only(blender):
    import bpy

    obj, _ = _moved_cube(bpy)
    bpy.ops.advgfx.bake_ao(samples=4, occluders="SELF")  # the whole mesh first
    bpy.ops.object.mode_set(mode="OBJECT")
    first = scene.read(obj.data.attributes["ao"].data, "value", 1)
    obj.data.attributes["ao"].data.foreach_set("value", np.full(8, 0.25, np.float32))
    bpy.ops.object.mode_set(mode="EDIT")
    assert bpy.ops.advgfx.bake_ao(samples=4, occluders="SELF", selected_only=True, seed=0) == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    ao = scene.read(obj.data.attributes["ao"].data, "value", 1)
    selected = scene.flags(obj.data)["select_vert"]
    assert selected.sum() == 4
    np.testing.assert_array_equal(ao[~selected], 0.25)  # kept
    np.testing.assert_allclose(ao[selected], first[selected], atol=1e-6)  # same seed, same estimate
    report = _report(obj, "bake_ao")
    assert report["baked_vertices"] == 4 and report["scope"] == "4 selected vertices of 8"


def test_ao_selected_only_without_a_selection_is_refused(blender):
    import bpy

    obj = scene.cube(bpy)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="DESELECT")
    with pytest.raises(RuntimeError, match="no selected vertices"):
        bpy.ops.advgfx.bake_ao(samples=4, selected_only=True)
    assert obj.mode == "EDIT" and "ao" not in obj.data.attributes


def test_render_shader_image_draws_the_edited_shape(blender, tmp_path):
    import math

    import bpy

    import shader_oracle as oracle

    oracle.init_gpu()
    obj, _ = _moved_cube(bpy)
    obj.advgfx_shader.shader = "PHONG"
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(camera)
    camera.location, camera.rotation_euler = (0, -8, 0), (math.radians(90), 0, 0)
    bpy.context.scene.camera = camera
    path = tmp_path / "edited.png"
    assert bpy.ops.advgfx.render_shader_image(shader="ASSIGNED", width=32, height=32,
                                              filepath=str(path)) == {"FINISHED"}
    assert obj.mode == "EDIT" and path.exists()
    pixels = np.array(bpy.data.images.load(str(path)).pixels[:]).reshape(32, 32, 4)
    ys, xs = np.nonzero(np.abs(pixels - pixels[0, 0]).max(-1) > 0.02)  # the cube, not the background
    assert xs.mean() > 16.5  # drawn where the edit moved it (+x: right of the centre)


def _edited(bpy, kind):
    """An object of ``kind`` in Edit Mode (a mesh with the unflushed edit)."""
    if kind == "mesh":
        return _moved_cube(bpy)[0]
    obj = {"curve": lambda: scene.poly_curve(bpy)[0], "curves": lambda: scene.hair(bpy)[0],
           "metaball": lambda: scene.metaball(bpy)}[kind]()
    scene.only(bpy, obj)
    bpy.ops.object.mode_set(mode="EDIT")
    return obj


@pytest.mark.parametrize("kind,op,kwargs,report_op,scope", [
    ("mesh", "subdivide", {"levels": 1}, "subdivide", "the whole mesh"),
    ("mesh", "subdivide", {"scheme": "DOO_SABIN"}, "subdivide", "the whole mesh"),
    ("mesh", "curvature", {}, "curvature", "the whole mesh"),
    ("mesh", "check_invariants", {}, "invariants", "the whole mesh"),
    ("mesh", "bake_ao", {"samples": 4, "occluders": "SELF"}, "bake_ao", "the whole mesh"),
    ("mesh", "bake_ao", {"samples": 4, "occluders": "SELF", "target": "IMAGE", "image_size": 16}, "bake_ao",
     "the whole mesh"),
    ("mesh", "bake_radiosity", {"samples": 4}, "bake_radiosity", "the whole mesh"),
    ("mesh", "bake_radiosity", {"samples": 4, "target": "IMAGE", "image_size": 16}, "bake_radiosity",
     "the whole mesh"),
    ("mesh", "voronoi_fracture", {"count": 3}, "fracture", "the whole mesh"),
    ("mesh", "add_node_group", {"group": "HEAT_MAP"}, "add_node_group", "the whole object"),
    ("curve", "chaikin", {}, "chaikin", "the whole curve"),
    ("curves", "chaikin", {}, "chaikin", "the whole curves"),
    ("metaball", "polygonize", {"resolution": 0.25}, "polygonize", "the whole metaball"),
])
def test_from_edit_mode_the_report_says_the_whole_data_was_used(blender, tmp_path, kind, op, kwargs, report_op,
                                                                scope):
    """Families that cannot work on the selection only say so (selected-only variants:
    test_ao_of_the_selected_vertices_only, subdivision/test_operators_subdivide_selected.py)."""
    import bpy

    from advanced_graphics_toolkit.operators._common import sharing_note

    if op == "voronoi_fracture":
        from advanced_graphics_toolkit.operators.fracture import voronoi

        if not voronoi.have_manifold():
            pytest.skip("manifold3d missing")
    if op == "bake_ao" and kwargs.get("target") == "IMAGE":
        kwargs = dict(kwargs, image_path=str(tmp_path) + "/")
    obj = _edited(bpy, kind)
    assert getattr(bpy.ops.advgfx, op)(**kwargs) == {"FINISHED"}
    report = _report(obj, report_op)
    assert report["edit_mode"] is True and report["scope"] == scope
    if op != "add_node_group":  # its message is its own (several objects in one line)
        assert sharing_note(report) == f" (Edit Mode: {scope} used)"
    # back in Edit Mode, except fracture, whose original is hidden (tested above)
    assert obj.mode == ("OBJECT" if op == "voronoi_fracture" else "EDIT")


def test_ao_image_from_edit_mode_bakes_the_edited_shape(blender, tmp_path):
    """The image target bakes the evaluated mesh: with the unflushed edit, as the same cube
    placed where the edit moved it (same seed, same texels)."""
    import bpy

    options = {"samples": 8, "occluders": "SCENE", "target": "IMAGE", "image_size": 16, "seed": 2,
               "use_material": False}

    def texels(name):
        img = bpy.data.images[f"{name}_AO"]
        px = np.empty(4 * 16 * 16, np.float32)
        img.pixels.foreach_get(px)
        return px.reshape(16, 16, 4)[..., 0]

    scene.object_mode(bpy)
    bpy.ops.mesh.primitive_plane_add(size=20, location=(0, 0, -1.2))  # something to occlude it
    reference = scene.cube(bpy, "Reference", location=MOVE)
    scene.only(bpy, reference)
    assert bpy.ops.advgfx.bake_ao(image_path=str(tmp_path / "ref.png"), **options) == {"FINISHED"}
    bpy.data.objects.remove(reference)
    obj, _ = _moved_cube(bpy)
    assert bpy.ops.advgfx.bake_ao(image_path=str(tmp_path / "cube.png"), **options) == {"FINISHED"}
    assert obj.mode == "EDIT"
    ao = texels("Cube")
    assert ao.min() < 0.9  # the floor occludes the lower texels: an oracle that can fail
    np.testing.assert_allclose(ao, texels("Reference"), atol=1e-6)


def test_a_refusal_in_edit_mode_leaves_the_edit_as_it_was(blender):
    """Marked sharp edges can't be carried by Doo-Sabin: refused with their name, the user
    still in Edit Mode with the unflushed edit, the selection and the marks (issue #20).
    Catmull-Clark carries them as Blender's Subdivision Surface does: each marked edge's two
    halves are marked, from Edit Mode too."""
    import bpy

    obj, expected = _moved_cube(bpy)
    bpy.ops.mesh.mark_sharp()  # the selected face's four edges
    with pytest.raises(RuntimeError, match=r"sharp_edge \(edge boolean\) cannot be carried"):
        bpy.ops.advgfx.subdivide(scheme="DOO_SABIN", levels=1)
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    np.testing.assert_allclose(scene.positions(obj.data), expected, atol=1e-6)
    assert scene.read(obj.data.attributes["sharp_edge"].data, "value", 1, bool).sum() == 4
    assert scene.flags(obj.data)["select_face"].tolist() == [True] + [False] * 5
    bpy.ops.object.mode_set(mode="EDIT")
    assert bpy.ops.advgfx.subdivide(levels=2) == {"FINISHED"}
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    assert scene.read(obj.data.attributes["sharp_edge"].data, "value", 1, bool).sum() == 4 * 4
