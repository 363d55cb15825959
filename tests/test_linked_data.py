"""Linked duplicates and library data through every operator family (issue #20): a shared data
block is processed once and stays shared, the reports say who shares it, library data that
cannot be edited is refused with the data untouched."""

import numpy as np
import pytest

import artist_scene as scene

pytestmark = pytest.mark.bpy


def _report(obj, op):
    from advanced_graphics_toolkit.addon import reports

    return reports.get(obj, op)


def _pair(bpy):
    a = scene.cube(bpy, "A")
    return a, scene.linked_duplicate(bpy, a)


@pytest.mark.parametrize("op,kwargs,report_op,V", [
    ("subdivide", {"levels": 1}, "subdivide", 26),          # V + E + F of the cube
    ("subdivide", {"levels": 1, "limit": True}, "subdivide", 26),
    ("subdivide", {"scheme": "DOO_SABIN"}, "subdivide", 24),  # a vertex per face corner
    ("subdivide", {"scheme": "LOOP", "triangulate": True}, "subdivide", 26),  # V + E, 18 edges
    ("subdivide", {"scheme": "BUTTERFLY", "triangulate": True}, "subdivide", 26),
    ("curvature", {}, "curvature", 8),
    ("bake_ao", {"samples": 4, "occluders": "SELF"}, "bake_ao", 8),
    ("check_invariants", {}, "invariants", 8),
])
def test_shared_mesh_is_processed_once_and_stays_shared(blender, op, kwargs, report_op, V):
    import bpy

    a, b = _pair(bpy)
    assert getattr(bpy.ops.advgfx, op)(**kwargs) == {"FINISHED"}
    assert a.data == b.data and a.data.users == 2 and a.data.name == "A"
    assert len(a.data.vertices) == V
    ra, rb = _report(a, report_op), _report(b, report_op)
    assert ra["shared_with"] == ["A.001"] and rb["shared_with"] == ["A"]
    assert ra["data"] == rb["data"] == "A" and rb["object"] == "A.001"
    assert ra["time_s"] == rb["time_s"]  # one run, two reports


def test_subdividing_one_of_two_users_keeps_the_link(blender):
    import bpy

    a, b = _pair(bpy)
    scene.only(bpy, b)
    bpy.ops.advgfx.subdivide(levels=1)
    assert a.data == b.data and len(a.data.vertices) == 26
    assert _report(b, "subdivide")["shared_with"] == ["A"]


def test_invariants_with_modifiers_are_per_object(blender):
    import bpy

    a, b = _pair(bpy)
    b.modifiers.new("Sub", "SUBSURF").levels = 1
    bpy.ops.advgfx.check_invariants(use_modifiers=True)
    assert _report(a, "invariants")["F"] == 6 and _report(b, "invariants")["F"] == 24
    assert "shared_with" not in _report(b, "invariants")


def test_chaikin_refines_a_shared_curve_once(blender):
    import bpy

    a, _ = scene.poly_curve(bpy)
    curve = a.data
    b = scene.linked_duplicate(bpy, a)
    assert bpy.ops.advgfx.chaikin(iterations=1) == {"FINISHED"}
    assert a.data == b.data and len(curve.splines[0].points) == 10  # once: 5 -> 10, not 20
    assert _report(b, "chaikin")["shared_with"] == ["Zig"]


def test_chaikin_refines_shared_loose_edges_once(blender):
    """A loose edge chain (a mesh) shared by two selected objects: cut once (4 -> 8 points, not
    16), still one mesh for both, and each report names the other."""
    import bpy

    a, _ = scene.loose_chain(bpy)
    b = scene.linked_duplicate(bpy, a)
    assert bpy.ops.advgfx.chaikin(iterations=1) == {"FINISHED"}
    assert a.data == b.data and a.data.users == 2 and len(a.data.vertices) == 8 and len(a.data.edges) == 7
    assert _report(a, "chaikin")["shared_with"] == ["Chain.001"]
    assert _report(b, "chaikin")["shared_with"] == ["Chain"] and _report(b, "chaikin")["data"] == "Chain"


def test_fracture_fractures_every_linked_duplicate_where_it_stands(blender):
    import bpy

    from advanced_graphics_toolkit.operators.fracture import voronoi

    if not voronoi.have_manifold():
        pytest.skip("manifold3d missing")
    a, b = _pair(bpy)
    assert bpy.ops.advgfx.voronoi_fracture(count=3) == {"FINISHED"}
    for obj in (a, b):
        shards = bpy.data.collections[f"{obj.name}_shards"].objects
        centre = np.mean([s.matrix_world.translation for s in shards], axis=0)
        assert np.linalg.norm(centre - np.array(obj.location)) < 1.0
    assert a.data == b.data and len(a.data.vertices) == 8


@pytest.mark.parametrize("op,kwargs", [("subdivide", {}), ("subdivide", {"scheme": "DOO_SABIN"}),
                                       ("subdivide", {"limit": True}),
                                       ("subdivide", {"scheme": "LOOP", "triangulate": True}),
                                       ("subdivide", {"scheme": "BUTTERFLY", "triangulate": True}),
                                       ("curvature", {}), ("bake_ao", {"samples": 4, "occluders": "SELF"}),
                                       ("bake_ao", {"samples": 4, "target": "IMAGE", "image_size": 16}),
                                       ("chaikin", {})])
def test_library_data_is_refused_untouched(blender, tmp_path, op, kwargs):
    import bpy

    obj = scene.library_object(bpy, tmp_path)
    before = scene.positions(obj.data)
    names = sorted(a.name for a in obj.data.attributes)
    with pytest.raises(RuntimeError, match="linked from .*library.blend"):
        getattr(bpy.ops.advgfx, op)(**kwargs)
    assert obj.data.library is not None and obj.data == bpy.data.objects["LibCube"].data
    np.testing.assert_array_equal(scene.positions(obj.data), before)
    assert sorted(a.name for a in obj.data.attributes) == names
    assert not bpy.data.images and not obj.data.materials  # the image target made nothing either


@pytest.mark.parametrize("how", ["data", "object"])
@pytest.mark.parametrize("kind", ["curve", "curves"])
def test_chaikin_refuses_library_curves_untouched(blender, tmp_path, kind, how):
    """A curve or Curves from a library (its data on this file's object, or the object too):
    Chaikin would rewrite the data, so it is refused by name, the points as they were."""
    import bpy

    made, P = scene.poly_curve(bpy) if kind == "curve" else scene.hair(bpy)
    data = made.data
    bpy.data.objects.remove(made)
    obj = scene.from_library(bpy, tmp_path, data, how, name="LibCurve")
    assert obj.data.library is not None and (obj.library is not None) == (how == "object")
    with pytest.raises(RuntimeError, match=r"LibCurve: its (object|data) .* is linked from .*\.blend"):
        bpy.ops.advgfx.chaikin(iterations=1)
    if kind == "curve":
        co = scene.read(obj.data.splines[0].points, "co", 4)[:, :3]
    else:
        co = scene.read(obj.data.position_data, "vector", 3)
    np.testing.assert_array_equal(co, P.astype(np.float32))


def test_library_data_can_be_read(blender, tmp_path):
    import bpy

    obj = scene.library_object(bpy, tmp_path)
    assert bpy.ops.advgfx.check_invariants() == {"FINISHED"}
    assert _report(obj, "invariants")["F"] == 5


def test_cli_keeps_linked_duplicates_linked(blender, tmp_path):
    import bpy

    from test_cli import run

    _pair(bpy)
    path, out = tmp_path / "linked.blend", tmp_path / "out.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    code, lines, err = run("subdivide", path, "-o", out)
    assert code == 0, err
    assert [(r["object"], r["V"], r["shared_with"]) for r in lines] == [("A", 26, ["A.001"]),
                                                                        ("A.001", 26, ["A"])]
    bpy.ops.wm.open_mainfile(filepath=str(out))
    a, b = bpy.data.objects["A"], bpy.data.objects["A.001"]
    assert a.data == b.data and len(a.data.vertices) == 26


def test_chaikin_keeps_shared_curves_data_shared(blender):
    import bpy

    a, _ = scene.hair(bpy, seed=4)
    b = scene.linked_duplicate(bpy, a)
    assert bpy.ops.advgfx.chaikin(iterations=1) == {"FINISHED"}
    # Blender 4.2 replaces the Curves data (it cannot resize it): for both users
    assert a.data == b.data and len(a.data.points) == 8
    assert _report(a, "chaikin")["shared_with"] == ["Hair.001"]


def test_ao_image_of_linked_duplicates_is_one_bake(blender, tmp_path):
    import bpy

    a, b = _pair(bpy)
    assert bpy.ops.advgfx.bake_ao(target="IMAGE", samples=4, image_size=16, occluders="SELF",
                                  image_path=str(tmp_path) + "/") == {"FINISHED"}
    assert a.data == b.data and a.data.users == 2
    assert "A_AO" in bpy.data.images and "A.001_AO" not in bpy.data.images
    ra, rb = _report(a, "bake_ao"), _report(b, "bake_ao")
    assert ra["shared_with"] == ["A.001"] and rb["shared_with"] == ["A"] and rb["image"] == "A_AO"
    assert len(a.data.materials) == 1  # one material wired once, shared by both


def test_heat_map_on_linked_duplicates_colours_the_shared_mesh_once(blender, capsys):
    """The heat map gives the mesh its colour attribute (the modifier is each object's): one
    attribute on the shared mesh, which stays shared, and both reports and the message name
    the other user."""
    import bpy

    a, b = _pair(bpy)
    assert bpy.ops.advgfx.curvature() == {"FINISHED"}
    names = sorted(x.name for x in a.data.attributes)
    assert bpy.ops.advgfx.add_node_group(group="HEAT_MAP") == {"FINISHED"}
    assert a.data == b.data and a.data.users == 2 and len(a.modifiers) == len(b.modifiers) == 1
    added = sorted(set(x.name for x in a.data.attributes) - set(names))
    assert len(added) == 1 and a.data.attributes[added[0]].domain == "POINT"
    ra, rb = _report(a, "add_node_group"), _report(b, "add_node_group")
    assert (ra["shared_with"], ra["data"], rb["shared_with"], rb["data"]) == (["A.001"], "A", ["A"], "A")
    assert "A (data 'A' shared with A.001)" in capsys.readouterr().out


def test_heat_map_on_library_mesh_is_refused_untouched(blender, tmp_path):
    import bpy

    obj = scene.library_object(bpy, tmp_path)
    names = sorted(a.name for a in obj.data.attributes)
    with pytest.raises(RuntimeError, match="linked from .*library.blend"):
        bpy.ops.advgfx.add_node_group(group="HEAT_MAP")
    assert sorted(a.name for a in obj.data.attributes) == names and not obj.modifiers


@pytest.mark.parametrize("op,kwargs", [("assign_shader", {"shader": "GOOCH"}),
                                       ("voronoi_fracture", {"count": 3}),
                                       ("add_node_group", {"group": "BLOBS"})])
def test_families_that_change_only_the_object_work_on_library_meshes(blender, tmp_path, op, kwargs):
    """The mesh is read (fracture: the shards are new meshes) or the object gets a setting or
    a modifier: the object is this file's, so nothing of the library is changed."""
    import bpy

    if op == "voronoi_fracture":
        from advanced_graphics_toolkit.operators.fracture import voronoi

        if not voronoi.have_manifold():
            pytest.skip("manifold3d missing")
    obj = scene.library_object(bpy, tmp_path)
    before, names = scene.positions(obj.data), sorted(a.name for a in obj.data.attributes)
    assert getattr(bpy.ops.advgfx, op)(**kwargs) == {"FINISHED"}
    assert obj.data.library is not None
    np.testing.assert_array_equal(scene.positions(obj.data), before)
    assert sorted(a.name for a in obj.data.attributes) == names
    if op == "voronoi_fracture":
        shards = bpy.data.collections["LibCube_shards"].objects
        assert len(shards) == 3 and all(s.data.library is None for s in shards)


def test_polygonize_a_linked_metaball_duplicate_with_its_family(blender):
    """A metaball's linked duplicate 'Blob.001' belongs to the family of 'Blob' (Blender's
    rule): one mesh holds both balls, where they stand, and the report names the family."""
    import bpy

    a = scene.metaball(bpy)
    b = scene.linked_duplicate(bpy, a, offset=(5.0, 0.0, 0.0))
    assert bpy.ops.advgfx.polygonize(resolution=0.25) == {"FINISHED"}
    report = _report(a, "polygonize")
    assert report["family"] == ["Blob.001"] and report["components"] == 2
    out = bpy.data.objects[report["output_object"]]
    M = np.array(out.matrix_world)
    P = scene.positions(out.data) @ M[:3, :3].T + M[:3, 3]
    near_b = np.linalg.norm(P - np.array(b.location), axis=1) < 1.0
    assert 0 < near_b.sum() < len(P)  # both balls, each where its object stands
    assert a.data == b.data and len(a.data.elements) == 1


def _library_blob(bpy, tmp_path, how):
    """A metaball of one ball of radius 1 at (2, 0, 0) from a library (see
    :func:`artist_scene.from_library`)."""
    mb = bpy.data.metaballs.new("LibBlob")
    ball = mb.elements.new()
    ball.radius, ball.co = 1.0, (2.0, 0.0, 0.0)
    return scene.from_library(bpy, tmp_path, mb, how, name="LibBlob")


@pytest.mark.parametrize("how", ["data", "object", "collection"])
def test_polygonize_reads_a_library_metaball_into_a_new_local_object(blender, tmp_path, how):
    """Polygonize only reads its source: a metaball from a library (its data, the object too,
    or in a linked collection, which made new_object fail with a traceback) gives a new mesh
    object of this file around the ball, the library's ball as it was."""
    import bpy

    obj = _library_blob(bpy, tmp_path, how)
    assert (obj.library is not None) == (how != "data") and obj.data.library is not None
    assert bpy.ops.advgfx.polygonize(resolution=0.2) == {"FINISHED"}
    out = bpy.data.objects[_report(obj, "polygonize")["output_object"]]
    assert out.library is None and out.data.library is None and out.name in bpy.context.scene.objects
    co = scene.positions(out.data)
    np.testing.assert_allclose(co.mean(0), (2.0, 0.0, 0.0), atol=0.02)
    # Blender's field s (1 - r^2/R^2)^3 (stiffness s = 2) at its threshold 0.6: r = R sqrt(1 - 0.3^(1/3))
    radius = np.linalg.norm(co - (2.0, 0.0, 0.0), axis=1)
    np.testing.assert_allclose(radius, np.sqrt(1 - 0.3 ** (1 / 3)), atol=0.01)
    (ball,) = obj.data.elements
    assert tuple(ball.co) == (2.0, 0.0, 0.0) and ball.radius == 1.0


@pytest.mark.parametrize("how", ["data", "object", "collection"])
def test_fracture_reads_a_library_object_into_local_shards(blender, tmp_path, how):
    """Fracture only reads its source: a library pyramid (its mesh on this file's object, the
    object too, or the object in a linked collection) gives local shards in a local collection
    of the scene, their volumes adding up to the pyramid's 1/3 where it stands, and hides the
    original in this view layer (a linked object's render visibility is the library's: left);
    the library's data as it was."""
    import bpy

    from advanced_graphics_toolkit.operators.fracture import voronoi

    if not voronoi.have_manifold():
        pytest.skip("manifold3d missing")
    obj = scene.from_library(bpy, tmp_path, scene.pyramid(bpy, "LibPyramid"), how, name="LibPyramid")
    assert (obj.library is not None) == (how != "data") and obj.data.library is not None
    before, names = scene.positions(obj.data), sorted(a.name for a in obj.data.attributes)
    M = np.array(obj.matrix_world)
    assert bpy.ops.advgfx.voronoi_fracture(count=3) == {"FINISHED"}
    report = _report(obj, "fracture")
    collection = bpy.data.collections[report["collection"]]
    assert collection.library is None and collection in bpy.context.scene.collection.children_recursive
    shards = list(collection.objects)
    assert len(shards) == report["shards"] == 3
    assert all(s.library is None and s.data.library is None for s in shards)
    assert all(s.name in bpy.context.view_layer.objects and s.visible_get() for s in shards)
    volume = 0.0
    for s in shards:
        W = np.array(s.matrix_world)
        P = scene.positions(s.data) @ W[:3, :3].T + W[:3, 3]
        P = (P - M[:3, 3]) @ np.linalg.inv(M[:3, :3]).T   # back in the pyramid's space
        tris = [(f.vertices[0], f.vertices[i], f.vertices[i + 1]) for f in s.data.polygons
                for i in range(1, len(f.vertices) - 1)]
        volume += sum(np.dot(P[a], np.cross(P[b], P[c])) for a, b, c in tris) / 6.0
        assert (P.min(0) > -1e-5).all() and (P.max(0) < 1 + 1e-5).all()
    np.testing.assert_allclose(volume, 1.0 / 3.0, rtol=1e-5)
    assert obj.hide_get() and obj.hide_render == (how == "data")
    assert obj.data.library is not None and (obj.library is not None) == (how != "data")
    np.testing.assert_array_equal(scene.positions(obj.data), before)
    assert sorted(a.name for a in obj.data.attributes) == names and not obj.modifiers


@pytest.mark.parametrize("op,kwargs", [("add_node_group", {"group": "BLOBS"}),
                                       ("add_node_group", {"group": "HEAT_MAP"}),
                                       ("assign_shader", {"shader": "GOOCH"})])
def test_object_settings_on_a_linked_object_are_refused_untouched(blender, tmp_path, op, kwargs):
    """An object linked from a library can't keep a modifier or a setting (the node group was
    added, then its inputs failed with a traceback; the shader was set, to be lost on saving):
    refused by name before anything changes, a local object in the same selection left as it
    was too."""
    import bpy

    mesh = bpy.data.meshes.new("LibMesh")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = scene.linked_object(bpy, tmp_path, mesh, name="LibTri")
    local = scene.cube(bpy)
    scene.only(bpy, local, obj)
    names = sorted(a.name for a in obj.data.attributes)
    with pytest.raises(RuntimeError, match=r"LibTri: its object 'LibTri' is linked from .*objects.blend"):
        getattr(bpy.ops.advgfx, op)(**kwargs)
    assert not obj.modifiers and not local.modifiers
    assert obj.advgfx_shader.shader == local.advgfx_shader.shader == "NONE"
    assert sorted(a.name for a in obj.data.attributes) == names


def test_chaikin_node_group_on_a_library_curve_refines_this_files_object(blender, tmp_path):
    """The live Chaikin group on a local object whose curve data is a library's: the modifier is
    the object's, so the library curve stays as it was and the evaluated curve is cut."""
    import bpy

    made, P = scene.poly_curve(bpy)
    curve = made.data
    bpy.data.objects.remove(made)
    path = str(tmp_path / "curve.blend")
    bpy.data.libraries.write(path, {curve})
    bpy.data.curves.remove(curve)
    with bpy.data.libraries.load(path, link=True) as (src, dst):
        dst.curves = ["Zig"]
    obj = bpy.data.objects.new("Zig", dst.curves[0])
    bpy.context.scene.collection.objects.link(obj)
    scene.only(bpy, obj)
    assert bpy.ops.advgfx.add_node_group(group="CHAIKIN") == {"FINISHED"}
    assert len(obj.modifiers) == 1 and obj.data.library is not None
    np.testing.assert_array_equal(scene.read(obj.data.splines[0].points, "co", 4)[:, :3], P.astype(np.float32))
    assert _report(obj, "add_node_group")["V"] > 2 * len(P) - 2   # the evaluated curve is cut
