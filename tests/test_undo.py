"""Undo after every operator family (issue #20): Ctrl+Z brings back the scene as it was before
the call, from Object Mode and from Edit Mode.

Background ``bpy`` has a window and Blender's undo stack: ``bpy.ops.ed.undo_push`` marks the
state before, the operator is called as the UI calls it (``'EXEC_DEFAULT', True``: with its own
undo step, which a plain Python call does not push) and ``bpy.ops.ed.undo`` steps back. Python
references die with an undo (the file is reloaded from memory): objects are found again by name.
What lies outside the .blend (a PNG or EXR written to disk) is not undone, as in Blender.
"""

import numpy as np
import pytest

import artist_scene as scene
from artist_scene import MOVE

pytestmark = pytest.mark.bpy


def _points(obj):
    """The object's points as (shape, bytes): compared exactly."""
    data = obj.data
    if obj.type == "MESH":
        P = scene.positions(data)
    elif obj.type == "CURVE":
        P = np.concatenate([scene.read(s.points, "co", 4) for s in data.splines])
    elif obj.type == "CURVES":
        P = scene.read(data.position_data, "vector", 3)
    elif obj.type == "META":
        P = np.array([e.co[:] for e in data.elements])
    else:
        return None
    P = np.asarray(P, np.float32)
    return P.shape, P.tobytes()


def _state(bpy):
    """Everything an undo must restore, by name: objects (data, users, points, attributes,
    modifiers, shape keys, visibility, shader), images, meshes and collections."""
    objects = {}
    for obj in bpy.data.objects:
        data = obj.data
        attrs = sorted(a.name for a in getattr(data, "attributes", ()))
        keys = scene.key_positions(data) if obj.type == "MESH" else {}
        shader = getattr(getattr(obj, "advgfx_shader", None), "shader", None)
        objects[obj.name] = (obj.type, data.name if data else None, data.users if data else 0,
                             _points(obj), attrs, [m.name for m in obj.modifiers],
                             {k: v.tobytes() for k, v in keys.items()}, obj.hide_get(), shader)
    return {"objects": objects, "images": sorted(i.name for i in bpy.data.images),
            "meshes": sorted(m.name for m in bpy.data.meshes),
            "collections": sorted(c.name for c in bpy.data.collections)}


FIELDS = ("type", "data", "data users", "points", "attributes", "modifiers", "shape keys", "hidden", "shader")


def _assert_same(a, b):
    for what in ("images", "meshes", "collections"):
        assert a[what] == b[what], what
    assert sorted(a["objects"]) == sorted(b["objects"])
    for name, before in a["objects"].items():
        for field, x, y in zip(FIELDS, before, b["objects"][name]):
            assert x == y, f"{name}: {field}"


def _keyed_cube(bpy):
    return scene.add_shape_keys(scene.cube(bpy))


def _lit_cube(bpy):
    obj = scene.cube(bpy)
    light = bpy.data.objects.new("lamp", bpy.data.lights.new("lamp", "POINT"))
    light.location = (0, 0, 3)
    bpy.context.scene.collection.objects.link(light)
    return obj


def _curvature_cube(bpy):
    obj = scene.cube(bpy)
    scene.only(bpy, obj)
    bpy.ops.advgfx.curvature()
    return obj


def _second_heat_map_cube(bpy):
    """A cube whose file has the heat map group already (a second use makes no data block)."""
    obj = _curvature_cube(bpy)
    bpy.ops.advgfx.add_node_group(group="HEAT_MAP")
    obj.modifiers.clear()
    return obj


# (setup -> object to select, operator, options); each family, both AO and radiosity targets
CASES = {
    "subdivide_cc": (_keyed_cube, "subdivide", {"levels": 1}),
    "subdivide_cc_limit": (scene.cube, "subdivide", {"levels": 1, "limit": True}),
    "subdivide_cc_selected": (scene.cube, "subdivide", {"levels": 1, "selected_only": True}),
    "subdivide_doo_sabin": (scene.cube, "subdivide", {"scheme": "DOO_SABIN"}),
    "subdivide_loop": (scene.cube, "subdivide", {"scheme": "LOOP", "triangulate": True}),
    "subdivide_butterfly": (scene.cube, "subdivide", {"scheme": "BUTTERFLY", "triangulate": True}),
    "chaikin_curve": (lambda bpy: scene.poly_curve(bpy)[0], "chaikin", {}),
    "chaikin_curves": (lambda bpy: scene.hair(bpy)[0], "chaikin", {}),
    "chaikin_loose_edges": (lambda bpy: scene.loose_chain(bpy)[0], "chaikin", {}),
    "curvature": (scene.cube, "curvature", {}),
    "ao_vertex": (scene.cube, "bake_ao", {"samples": 4, "occluders": "SELF"}),
    "ao_image": (scene.cube, "bake_ao", {"samples": 4, "occluders": "SELF", "target": "IMAGE",
                                         "image_size": 16}),
    "radiosity_vertex": (_lit_cube, "bake_radiosity", {"samples": 4}),
    "radiosity_image": (_lit_cube, "bake_radiosity", {"samples": 4, "target": "IMAGE", "image_size": 16}),
    "polygonize": (scene.metaball, "polygonize", {"resolution": 0.25}),
    "fracture": (scene.cube, "voronoi_fracture", {"count": 3}),
    "node_group": (_curvature_cube, "add_node_group", {"group": "HEAT_MAP"}),
    "node_group_again": (_second_heat_map_cube, "add_node_group", {"group": "HEAT_MAP"}),
    "shader": (scene.cube, "assign_shader", {"shader": "GOOCH"}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_undo_restores_the_scene_before_the_call(blender, tmp_path, case):
    import bpy

    _, call = _setup(bpy, tmp_path, case)
    before = _state(bpy)
    bpy.ops.ed.undo_push(message="before")
    assert call() == {"FINISHED"}
    changed = _state(bpy)
    assert changed != before  # the call did something to undo
    bpy.ops.ed.undo()
    _assert_same(before, _state(bpy))
    bpy.ops.ed.redo()  # and redo gives the result back
    _assert_same(changed, _state(bpy))


def _setup(bpy, tmp_path, case):
    """The case's object, selected, and the operator's call."""
    setup, op, kwargs = CASES[case]
    if op == "voronoi_fracture":
        from advanced_graphics_toolkit.operators.fracture import voronoi

        if not voronoi.have_manifold():
            pytest.skip("manifold3d missing")
    if kwargs.get("target") == "IMAGE" and op == "bake_ao":
        kwargs = dict(kwargs, image_path=str(tmp_path) + "/")
    obj = setup(bpy)
    scene.only(bpy, obj)
    return obj, lambda: getattr(bpy.ops.advgfx, op)("EXEC_DEFAULT", True, **kwargs)


@pytest.mark.parametrize("case", sorted(CASES))
def test_undo_from_edit_mode_restores_the_scene_before_the_call(blender, tmp_path, case):
    """Every family called from Edit Mode (mesh, curve, Curves, metaball): one Ctrl+Z gives
    back the scene as it was (new objects, images, modifiers, settings gone, the data as
    edited), in Edit Mode again."""
    import bpy

    obj, call = _setup(bpy, tmp_path, case)
    name = obj.name
    bpy.ops.object.mode_set(mode="EDIT")
    if obj.type == "MESH" and obj.data.polygons:
        scene.enter_edit_mode(bpy, obj)  # an edit of the user's, flushed next to be read
    bpy.ops.object.mode_set(mode="OBJECT")
    before = _state(bpy)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.ed.undo_push(message="before")
    assert call() == {"FINISHED"}
    bpy.ops.ed.undo()  # at once, in the mode the call left (fracture: Object Mode)
    assert bpy.data.objects[name].mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    _assert_same(before, _state(bpy))
    bpy.ops.ed.redo()  # and redo gives a changed scene back: there was something to undo
    scene.object_mode(bpy)
    assert _state(bpy) != before


@pytest.mark.parametrize("op,kwargs", [("subdivide", {"levels": 1}),
                                       ("subdivide", {"levels": 1, "selected_only": True}),
                                       ("curvature", {}),
                                       ("bake_ao", {"samples": 4, "occluders": "SELF"}),
                                       ("bake_radiosity", {"samples": 4})])
def test_undo_in_edit_mode_restores_the_edited_mesh(blender, op, kwargs):
    import bpy

    obj = scene.cube(bpy)
    expected = scene.positions(obj.data) + MOVE
    names = sorted(a.name for a in obj.data.attributes)
    scene.enter_edit_mode(bpy, obj)
    bpy.ops.ed.undo_push(message="before")
    assert getattr(bpy.ops.advgfx, op)("EXEC_DEFAULT", True, **kwargs) == {"FINISHED"}
    bpy.ops.ed.undo()
    obj = bpy.data.objects["Cube"]
    assert obj.mode == "EDIT"  # Ctrl+Z in Edit Mode stays in Edit Mode
    bpy.ops.object.mode_set(mode="OBJECT")
    np.testing.assert_allclose(scene.positions(obj.data), expected, atol=1e-6)  # the unflushed edit too
    assert sorted(a.name for a in obj.data.attributes) == names
    assert scene.flags(obj.data)["select_face"].tolist() == [True] + [False] * 5


@pytest.mark.parametrize("op", ["check_invariants", "render_shader_image"])
def test_readers_push_no_undo_step_and_change_nothing(blender, tmp_path, op):
    """The two families that only read (a report; a PNG outside the .blend) have no UNDO flag:
    an undo step would hold nothing, and Ctrl+Z then undoes what the user did before."""
    import bpy

    import shader_oracle as oracle

    cls = getattr(bpy.types, getattr(bpy.ops.advgfx, op).idname())
    assert cls.bl_options == {"REGISTER"}
    obj = scene.cube(bpy)
    obj.advgfx_shader.shader = "PHONG"
    kwargs = {}
    if op == "render_shader_image":
        oracle.init_gpu()
        camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
        bpy.context.scene.collection.objects.link(camera)
        camera.location = (0, -8, 0)
        camera.rotation_euler = (1.5708, 0, 0)
        bpy.context.scene.camera = camera
        kwargs = {"shader": "ASSIGNED", "width": 16, "height": 16, "filepath": str(tmp_path / "x.png")}
    scene.only(bpy, obj)
    before = _state(bpy)
    assert getattr(bpy.ops.advgfx, op)(**kwargs) == {"FINISHED"}
    _assert_same(before, _state(bpy))


@pytest.mark.parametrize("op", ["subdivide", "chaikin", "curvature", "bake_ao", "bake_radiosity", "polygonize",
                                "voronoi_fracture", "add_node_group", "assign_shader"])
def test_every_writing_family_has_an_undo_step(blender, op):
    import bpy

    cls = getattr(bpy.types, getattr(bpy.ops.advgfx, op).idname())
    assert cls.bl_options == {"REGISTER", "UNDO"}
